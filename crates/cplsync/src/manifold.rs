//! The complex oblique manifold
//! $\mathrm{OB}(r, n) = \{Y \in \mathbb{C}^{n\times r} : \operatorname{diag}(YY^H) = \mathbf 1\}$,
//! a product of $n$ unit spheres in $\mathbb{C}^r \cong \mathbb{R}^{2r}$, with the real metric
//! $\langle A, B\rangle = \Re\operatorname{tr}(A^H B)$.
//!
//! Axioms (checked by the property tests below and in `tests/manifold.rs`):
//! 1. $\operatorname{proj}_Y$ is an orthogonal projection onto $T_Y = \{\dot Y : \Re(y_i^H \dot y_i) = 0\ \forall i\}$:
//!    idempotent, self-adjoint, and its range is tangent.
//! 2. $R_Y(0) = Y$, $R_Y(\dot Y) \in \mathrm{OB}(r,n)$, and $\frac{d}{dt}R_Y(t\dot Y)|_{t=0} = \dot Y$
//!    for tangent $\dot Y$ (first-order agreement with the exponential map).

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
        for i in 0..self.n {
            let yi = y.row(i);
            let c = re_dot(yi, v.row(i));
            for (vk, yk) in v.row_mut(i).iter_mut().zip(yi) {
                *vk -= yk * c;
            }
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn point(n: usize, r: usize, seed: &[f64]) -> CMat {
        let data = (0..n * r)
            .map(|k| c64::new(seed[(2 * k) % seed.len()] + 0.1, seed[(2 * k + 1) % seed.len()]))
            .collect();
        let mut y = CMat::from_rows(n, r, data);
        Oblique::new(n, r).normalize_rows(&mut y);
        y
    }

    fn vector(n: usize, r: usize, seed: &[f64]) -> CMat {
        let data = (0..n * r)
            .map(|k| c64::new(seed[(3 * k + 1) % seed.len()], seed[(3 * k + 2) % seed.len()]))
            .collect();
        CMat::from_rows(n, r, data)
    }

    proptest! {
        #[test]
        fn projection_is_orthogonal_idempotent_and_tangent(
            n in 1usize..8, r in 1usize..4,
            seed in prop::collection::vec(-1.0f64..1.0, 16..64)
        ) {
            let m = Oblique::new(n, r);
            let y = point(n, r, &seed);
            let u = vector(n, r, &seed);
            let w = vector(n, r, &seed.iter().rev().cloned().collect::<Vec<_>>());
            let mut pu = u.clone();
            m.project(&y, &mut pu);
            // tangent
            for i in 0..n {
                prop_assert!(re_dot(y.row(i), pu.row(i)).abs() < 1e-12);
            }
            // idempotent
            let mut ppu = pu.clone();
            m.project(&y, &mut ppu);
            let mut d = ppu.clone();
            d.axpy(-1.0, &pu);
            prop_assert!(d.norm() < 1e-12);
            // self-adjoint: <P u, w> = <u, P w>
            let mut pw = w.clone();
            m.project(&y, &mut pw);
            prop_assert!((pu.inner(&w) - u.inner(&pw)).abs() < 1e-12);
        }

        #[test]
        fn retraction_is_first_order(
            n in 1usize..8, r in 1usize..4,
            seed in prop::collection::vec(-1.0f64..1.0, 16..64)
        ) {
            let m = Oblique::new(n, r);
            let y = point(n, r, &seed);
            let mut v = vector(n, r, &seed);
            m.project(&y, &mut v);
            // R_Y(0) = Y
            let r0 = m.retract(&y, &CMat::zeros(n, r));
            let mut d0 = r0.clone();
            d0.axpy(-1.0, &y);
            prop_assert!(d0.norm() < 1e-14);
            // on the manifold
            let r1 = m.retract(&y, &v);
            prop_assert!(m.feasibility_error(&r1) < 1e-14);
            // derivative at 0 equals v (central difference, O(h^2) error)
            let h = 1e-5;
            let mut vp = v.clone(); vp.scale(h);
            let mut vm = v.clone(); vm.scale(-h);
            let mut diff = m.retract(&y, &vp);
            diff.axpy(-1.0, &m.retract(&y, &vm));
            diff.scale(0.5 / h);
            diff.axpy(-1.0, &v);
            prop_assert!(diff.norm() <= 1e-7 * (1.0 + v.norm()));
        }
    }
}
