//! The product of Stiefel manifolds $\mathrm{St}(2, r)^n$ of SE-Sync's real relaxation
//! (Rosen et al., Eq. 36: $Y = [Y_1 \cdots Y_n]$, $Y_i \in \mathbb{R}^{r\times 2}$, $Y_i^TY_i = I_2$).
//!
//! # Storage
//! Block $Y_i = [a_i\ b_i]$ is row $i$ of a [`CMat`] as $y_i = a_i - \mathrm i\, b_i \in \mathbb{C}^r$.
//! Then $\Re(y_i^H \dot y_i) = a_i^T\dot a_i + b_i^T\dot b_i$: the real metric of `CMat` is the
//! Frobenius metric of the blocks, so the optimizer's vector operations need no change. The sign
//! is chosen so that right multiplication by a rotation is complex multiplication:
//! $Y_i R(\theta) \leftrightarrow e^{\mathrm i\theta} y_i$, and a rotation $Y_i = R(\theta_i)$
//! ($r = 2$) is $y_i = e^{\mathrm i\theta_i}(1, -\mathrm i)$. The constraints read
//! $\|y_i\|^2 = 2$ and $y_i^Ty_i = \|a_i\|^2 - \|b_i\|^2 - 2\mathrm i\,a_i^Tb_i = 0$.
//!
//! # Geometry
//! $T_Y = \{\dot Y : \operatorname{sym}(Y_i^T\dot Y_i) = 0\}$, of dimension $n(2r - 3)$;
//! $\operatorname{proj}_Y(V)_i = V_i - Y_i\operatorname{sym}(Y_i^TV_i)$; the retraction is the polar
//! factor $R_Y(V)_i = (Y_i + V_i)\big((Y_i + V_i)^T(Y_i + V_i)\big)^{-1/2}$.
//!
//! The symmetric $2\times 2$ blocks $\operatorname{sym}(Y_i^TV_i)$ (the Lagrange multipliers
//! $\Lambda_i$ of the real SDP when $V = QY$) are stored as three reals per pose,
//! $(\Lambda_{i,11}, \Lambda_{i,12}, \Lambda_{i,22})$.

use super::Manifold;
use crate::linalg::{c64, CMat};

/// $\mathrm{St}(2, r)^n$ ($r \ge 2$).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Stiefel {
    /// Number of blocks (poses) $n$.
    pub n: usize,
    /// Rank $r$.
    pub r: usize,
}

/// $Y_i^TV_i$ for blocks stored as $y = a - \mathrm ib$, $v = c - \mathrm id$:
/// $[[a^Tc, a^Td], [b^Tc, b^Td]]$, row-major.
#[inline]
fn block_product(y: &[c64], v: &[c64]) -> [f64; 4] {
    let mut p = [0.0; 4];
    for (y, v) in y.iter().zip(v) {
        p[0] += y.re * v.re;
        p[1] -= y.re * v.im;
        p[2] -= y.im * v.re;
        p[3] += y.im * v.im;
    }
    p
}

/// $\operatorname{sym}(Y_i^TV_i)$ as $(s_{11}, s_{12}, s_{22})$.
#[inline]
pub fn sym_block(y: &[c64], v: &[c64]) -> [f64; 3] {
    let p = block_product(y, v);
    [p[0], 0.5 * (p[1] + p[2]), p[3]]
}

/// $\mathrm{out}_i \leftarrow \mathrm{out}_i - Y_i L$ for a symmetric $L = (l_{11}, l_{12}, l_{22})$:
/// the columns $l_{11}a + l_{12}b$ and $l_{12}a + l_{22}b$, stored as $c - \mathrm id$.
#[inline]
pub fn sub_block(out: &mut [c64], y: &[c64], l: &[f64]) {
    let (l11, l12, l22) = (l[0], l[1], l[2]);
    for (o, y) in out.iter_mut().zip(y) {
        // a = y.re, b = -y.im
        o.re -= l11 * y.re - l12 * y.im;
        o.im -= l22 * y.im - l12 * y.re;
    }
}

/// $\mathrm{out} \leftarrow \mathrm{out} - \operatorname{blkdiag}(\Lambda)$ applied block by block:
/// $\mathrm{out}_i \mathrel{-}= Y_i\Lambda_i$ (`lambda` holds three reals per block).
pub fn sub_block_diag_mul(out: &mut CMat, lambda: &[f64], y: &CMat) {
    for i in 0..y.nrows() {
        sub_block(out.row_mut(i), y.row(i), &lambda[3 * i..3 * i + 3]);
    }
}

/// The multipliers $\Lambda_i = \operatorname{sym}(Y_i^T G_i)$ of all blocks (three reals each).
pub fn sym_blocks(y: &CMat, g: &CMat) -> Vec<f64> {
    let mut out = Vec::with_capacity(3 * y.nrows());
    for i in 0..y.nrows() {
        out.extend_from_slice(&sym_block(y.row(i), g.row(i)));
    }
    out
}

/// Largest eigenvalue of the symmetric block $(l_{11}, l_{12}, l_{22})$.
pub fn block_lambda_max(l: &[f64]) -> f64 {
    let mean = 0.5 * (l[0] + l[2]);
    let half = 0.5 * (l[0] - l[2]);
    mean + half.hypot(l[1])
}

/// Replaces the block in `row` by its polar factor (Gram-Schmidt completed by coordinate vectors
/// when the block is rank deficient). The closed-form $2\times 2$ inverse square root loses
/// accuracy in proportion to the block's condition number, so the (idempotent) polar step is
/// repeated until the block is orthonormal to round-off.
fn orthonormalize(row: &mut [c64]) {
    for _ in 0..4 {
        polar_step(row);
        let g = block_product(row, row);
        if (g[0] - 1.0).abs().max(g[1].abs()).max((g[3] - 1.0).abs()) <= 4.0 * f64::EPSILON {
            return;
        }
    }
}

fn polar_step(row: &mut [c64]) {
    let r = row.len();
    let g = block_product(row, row); // [[a.a, a.b], [b.a, b.b]]
    let (p, q, s) = (g[0], 0.5 * (g[1] + g[2]), g[3]);
    let det = p * s - q * q;
    let tr = p + s;
    if tr.is_finite() && tr > 0.0 && det > 1e-20 * tr * tr {
        // (G)^{-1/2} = t (G + d I)^{-1}, d = sqrt(det G), t = sqrt(tr G + 2 d).
        let d = det.sqrt();
        let t = (tr + 2.0 * d).sqrt();
        let k = t / ((p + d) * (s + d) - q * q);
        let m = [k * (s + d), -k * q, k * (p + d)];
        let old: Vec<c64> = row.to_vec();
        row.fill(c64::new(0.0, 0.0));
        // row = old * M (sub_block subtracts, so negate M)
        sub_block(row, &old, &[-m[0], -m[1], -m[2]]);
        return;
    }
    // Degenerate: Gram-Schmidt on a, b with coordinate vectors as fallbacks.
    let mut a: Vec<f64> = row.iter().map(|z| z.re).collect();
    let mut b: Vec<f64> = row.iter().map(|z| -z.im).collect();
    let unit = |v: &mut Vec<f64>| -> bool {
        let s = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if s > 1e-150 && s.is_finite() {
            v.iter_mut().for_each(|x| *x /= s);
            true
        } else {
            false
        }
    };
    let orth = |v: &mut Vec<f64>, against: &[f64]| {
        let c: f64 = v.iter().zip(against).map(|(x, y)| x * y).sum();
        v.iter_mut().zip(against).for_each(|(x, y)| *x -= c * y);
    };
    if !unit(&mut a) {
        a = vec![0.0; r];
        a[0] = 1.0;
    }
    orth(&mut b, &a);
    if !unit(&mut b) || b.iter().any(|x| !x.is_finite()) {
        // the coordinate vector least aligned with a
        let k = (0..r).min_by(|&i, &j| a[i].abs().total_cmp(&a[j].abs())).unwrap_or(0);
        b = vec![0.0; r];
        b[k] = 1.0;
        orth(&mut b, &a);
        unit(&mut b);
    }
    for ((z, a), b) in row.iter_mut().zip(&a).zip(&b) {
        *z = c64::new(*a, -*b);
    }
}

impl Stiefel {
    /// $\mathrm{St}(2, r)^n$; `r` must be at least 2.
    pub fn new(n: usize, r: usize) -> Self {
        debug_assert!(r >= 2, "St(2, r) needs r >= 2");
        Stiefel { n, r }
    }

    /// The rotations $x_i$ as the rank-$r$ point $Y_i = [R(\theta_i); 0]$,
    /// $y_i = x_i(1, -\mathrm i, 0, \dots)$.
    pub fn from_rotations(x: &[c64], r: usize) -> CMat {
        let mut y = CMat::zeros(x.len(), r);
        for (i, z) in x.iter().enumerate() {
            let row = y.row_mut(i);
            row[0] = *z;
            row[1] = z * c64::new(0.0, -1.0);
        }
        y
    }
}

impl Manifold for Stiefel {
    fn n(&self) -> usize {
        self.n
    }
    fn rank(&self) -> usize {
        self.r
    }
    /// $n\,(2r - 3)$.
    fn dim(&self) -> usize {
        self.n * (2 * self.r - 3)
    }
    fn at_rank(&self, r: usize) -> Box<dyn Manifold> {
        Box::new(Stiefel::new(self.n, r))
    }
    fn project(&self, y: &CMat, v: &mut CMat) {
        for i in 0..self.n {
            let s = sym_block(y.row(i), v.row(i));
            sub_block(v.row_mut(i), y.row(i), &s);
        }
    }
    fn retract(&self, y: &CMat, v: &CMat) -> CMat {
        let mut out = y.clone();
        out.axpy(1.0, v);
        self.normalize(&mut out);
        out
    }
    fn normalize(&self, y: &mut CMat) {
        for i in 0..self.n {
            orthonormalize(y.row_mut(i));
        }
    }
    /// $\max_i \|Y_i^TY_i - I\|_{\max}$.
    fn feasibility_error(&self, y: &CMat) -> f64 {
        (0..self.n)
            .map(|i| {
                let g = block_product(y.row(i), y.row(i));
                (g[0] - 1.0).abs().max(g[1].abs()).max((g[3] - 1.0).abs())
            })
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn stiefel_satisfies_the_manifold_axioms(
            n in 1usize..6, r in 2usize..5,
            seed in prop::collection::vec(-1.0f64..1.0, 16..64)
        ) {
            let m = Stiefel::new(n, r);
            if let Err(e) = crate::relaxation::manifold::axioms::check(&m, &seed) {
                prop_assert!(false, "{}", e);
            }
        }
    }

    #[test]
    fn rotations_are_points_and_right_rotation_is_complex_multiplication() {
        let th: f64 = 0.7;
        let x = [c64::new(th.cos(), th.sin())];
        let y = Stiefel::from_rotations(&x, 3);
        assert!(Stiefel::new(1, 3).feasibility_error(&y) < 1e-15);
        // Y = [[c, -s], [s, c], [0, 0]]: a = (c, s, 0), b = (-s, c, 0).
        let (a, b): (Vec<f64>, Vec<f64>) = y.row(0).iter().map(|z| (z.re, -z.im)).unzip();
        assert!((a[0] - th.cos()).abs() < 1e-15 && (a[1] - th.sin()).abs() < 1e-15);
        assert!((b[0] + th.sin()).abs() < 1e-15 && (b[1] - th.cos()).abs() < 1e-15);
    }

    #[test]
    fn degenerate_blocks_are_completed() {
        let m = Stiefel::new(2, 3);
        let mut y = CMat::zeros(2, 3);
        y.row_mut(1)[0] = c64::new(1.0, 0.0); // b = 0
        m.normalize(&mut y);
        assert!(m.feasibility_error(&y) < 1e-14);
    }
}
