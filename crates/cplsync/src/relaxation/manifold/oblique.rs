//! The complex oblique manifold
//! $\mathrm{OB}(r, n) = \{Y \in \mathbb{C}^{n\times r} : \operatorname{diag}(YY^H) = \mathbf 1\}$,
//! a product of $n$ unit spheres in $\mathbb{C}^r \cong \mathbb{R}^{2r}$, with the real metric
//! $\langle A, B\rangle = \Re\operatorname{tr}(A^H B)$.
//!
//! The tangent space is $T_Y = \{\dot Y : \Re(y_i^H \dot y_i) = 0\ \forall i\}$; the axioms of
//! [`super::axioms`] are checked by the property test below.

use super::Manifold;
use crate::linalg::{c64, re_dot, CMat};

/// $\mathrm{OB}(r, n)$.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Oblique {
    /// Number of rows (poses) $n$.
    pub n: usize,
    /// Rank $r$ (columns).
    pub r: usize,
}

impl Oblique {
    /// $\mathrm{OB}(r, n)$.
    pub fn new(n: usize, r: usize) -> Self {
        Oblique { n, r }
    }

    /// Real dimension $n(2r - 1)$.
    pub fn dim(&self) -> usize {
        self.n * (2 * self.r - 1)
    }

    /// Orthogonal projection onto the tangent space in place:
    /// $\dot y_i \leftarrow \dot y_i - \Re(y_i^H \dot y_i)\, y_i$.
    pub fn project(&self, y: &CMat, v: &mut CMat) {
        let r = v.ncols();
        let y = y.as_slice();
        crate::linalg::for_row_chunks(v.as_mut_slice(), r, |first, chunk| {
            for (vi, yi) in chunk.chunks_exact_mut(r).zip(y[first * r..].chunks_exact(r)) {
                let c = re_dot(yi, vi);
                for (vk, yk) in vi.iter_mut().zip(yi) {
                    *vk -= yk * c;
                }
            }
        });
    }

    /// Retraction by row normalization: $R_Y(\dot Y)_i = (y_i + \dot y_i)/\|y_i + \dot y_i\|$.
    pub fn retract(&self, y: &CMat, v: &CMat) -> CMat {
        let mut out = y.clone();
        out.axpy(1.0, v);
        self.normalize_rows(&mut out);
        out
    }

    /// Scales each row to unit norm; a zero row becomes $e_1$.
    pub fn normalize_rows(&self, y: &mut CMat) {
        for i in 0..self.n {
            let row = y.row_mut(i);
            let norm = row.iter().map(|z| z.norm_sqr()).sum::<f64>().sqrt();
            if norm > 0.0 && norm.is_finite() {
                for z in row.iter_mut() {
                    *z /= norm;
                }
            } else {
                row.fill(c64::new(0.0, 0.0));
                row[0] = c64::new(1.0, 0.0);
            }
        }
    }

    /// Largest deviation of a row norm from 1 (0 on the manifold).
    pub fn feasibility_error(&self, y: &CMat) -> f64 {
        (0..self.n)
            .map(|i| (y.row(i).iter().map(|z| z.norm_sqr()).sum::<f64>().sqrt() - 1.0).abs())
            .fold(0.0, f64::max)
    }

    /// Embeds a point of $\mathrm{OB}(r, n)$ into $\mathrm{OB}(r + k, n)$ as $[Y, 0]$.
    pub fn lift(&self, y: &CMat, k: usize) -> CMat {
        y.pad_columns(k)
    }
}

impl Manifold for Oblique {
    fn n(&self) -> usize {
        self.n
    }
    fn rank(&self) -> usize {
        self.r
    }
    fn dim(&self) -> usize {
        Oblique::dim(self)
    }
    fn at_rank(&self, r: usize) -> Box<dyn Manifold> {
        Box::new(Oblique::new(self.n, r))
    }
    fn project(&self, y: &CMat, v: &mut CMat) {
        Oblique::project(self, y, v)
    }
    fn retract(&self, y: &CMat, v: &CMat) -> CMat {
        Oblique::retract(self, y, v)
    }
    fn normalize(&self, y: &mut CMat) {
        self.normalize_rows(y)
    }
    fn feasibility_error(&self, y: &CMat) -> f64 {
        Oblique::feasibility_error(self, y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn oblique_satisfies_the_manifold_axioms(
            n in 1usize..6, r in 1usize..4,
            seed in prop::collection::vec(-1.0f64..1.0, 16..64)
        ) {
            let m = Oblique::new(n, r);
            if let Err(e) = crate::relaxation::manifold::axioms::check(&m, &seed) {
                prop_assert!(false, "{}", e);
            }
        }
    }
}
