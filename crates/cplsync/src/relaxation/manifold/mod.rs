//! The search spaces of the Riemannian staircase, behind one [`Manifold`] trait so that the
//! optimizer, the staircase and the saddle escape are written once for both relaxations:
//!
//! - [`Oblique`]: $\mathrm{OB}(r, n) = \{Y \in \mathbb{C}^{n\times r} : |y_i| = 1\}$, the complex
//!   relaxation (CPL-Sync, Eq. r-SDP);
//! - [`Stiefel`]: $\mathrm{St}(2, r)^n$, the real relaxation of SE-Sync, stored in the same
//!   $\mathbb{C}^{n\times r}$ container (module [`stiefel`]).
//!
//! Both use the real metric $\langle A, B\rangle = \Re\operatorname{tr}(A^H B)$ of [`CMat`], and
//! both embed rank $r$ into rank $r+1$ as $[Y, 0]$, where every $[0, v]$ is tangent: the saddle
//! escape direction of the staircase.

pub mod oblique;
pub mod stiefel;

pub use oblique::Oblique;
pub use stiefel::Stiefel;

use crate::linalg::CMat;

/// A product manifold $\mathcal M \subset \mathbb{C}^{n\times r}$ (one factor per pose, row $i$)
/// with the metric $\Re\operatorname{tr}(A^H B)$, as the trust-region method and the staircase use
/// it. The axioms are checked, for every implementation, by [`axioms::check`].
pub trait Manifold {
    /// Number of factors (poses) $n$.
    fn n(&self) -> usize;
    /// Rank $r$ (columns of the container).
    fn rank(&self) -> usize;
    /// Real dimension.
    fn dim(&self) -> usize;
    /// The same kind of manifold at rank `r`.
    fn at_rank(&self, r: usize) -> Box<dyn Manifold>;
    /// Orthogonal projection onto $T_Y\mathcal M$, in place.
    fn project(&self, y: &CMat, v: &mut CMat);
    /// A retraction $R_Y(\dot Y)$ (agrees with the exponential map to first order).
    fn retract(&self, y: &CMat, v: &CMat) -> CMat;
    /// Maps an arbitrary $Y$ to a nearby point of $\mathcal M$, in place (degenerate factors get
    /// a fixed valid value).
    fn normalize(&self, y: &mut CMat);
    /// Largest violation of the constraints (0 on the manifold).
    fn feasibility_error(&self, y: &CMat) -> f64;
    /// Embeds $Y$ into rank $r + k$ as $[Y, 0]$.
    fn lift(&self, y: &CMat, k: usize) -> CMat {
        y.pad_columns(k)
    }
}

/// The manifold axioms as one reusable check (run by the property tests of every
/// implementation, Ceres-style), from deterministic pseudo-random data `seed`.
pub mod axioms {
    use super::Manifold;
    use crate::linalg::{c64, CMat};

    fn filled(n: usize, r: usize, seed: &[f64], a: usize, b: usize) -> CMat {
        let data = (0..n * r)
            .map(|k| c64::new(seed[(a * k + b) % seed.len()] + 0.05, seed[(a * k + b + 1) % seed.len()] - 0.03))
            .collect();
        CMat::from_rows(n, r, data)
    }

    fn distance(a: &CMat, b: &CMat) -> f64 {
        let mut d = a.clone();
        d.axpy(-1.0, b);
        d.norm()
    }

    /// Checks, at a point built from `seed`:
    /// 1. `normalize` lands on the manifold;
    /// 2. `project` is idempotent, self-adjoint, its range is tangent (constraints preserved to
    ///    first order: $\operatorname{err}(Y + h\dot Y) = O(h^2)$), and its trace is `dim`;
    /// 3. $R_Y(0) = Y$, $R_Y(\dot Y) \in \mathcal M$ and $\frac{d}{dt}R_Y(t\dot Y)|_0 = \dot Y$;
    /// 4. `lift` gives a point of the rank-$(r+1)$ manifold at which $[0, v]$ is tangent.
    pub fn check(m: &dyn Manifold, seed: &[f64]) -> Result<(), String> {
        let (n, r) = (m.n(), m.rank());
        let mut y = filled(n, r, seed, 2, 0);
        m.normalize(&mut y);
        if m.feasibility_error(&y) > 1e-13 {
            return Err(format!("normalize: off the manifold by {:e}", m.feasibility_error(&y)));
        }
        let u = filled(n, r, seed, 3, 1);
        let w = filled(n, r, &seed.iter().rev().cloned().collect::<Vec<_>>(), 3, 2);
        let mut pu = u.clone();
        m.project(&y, &mut pu);
        let mut ppu = pu.clone();
        m.project(&y, &mut ppu);
        if distance(&ppu, &pu) > 1e-12 * (1.0 + u.norm()) {
            return Err("projection is not idempotent".into());
        }
        let mut pw = w.clone();
        m.project(&y, &mut pw);
        if (pu.inner(&w) - u.inner(&pw)).abs() > 1e-12 * (1.0 + u.norm() * w.norm()) {
            return Err("projection is not self-adjoint".into());
        }
        // Tangent: moving along pu violates the constraints only at second order.
        let h = 1e-5;
        let mut moved = y.clone();
        moved.axpy(h, &pu);
        if m.feasibility_error(&moved) > 10.0 * h * h * (1.0 + pu.norm() * pu.norm()) {
            return Err(format!("projected vector is not tangent (error {:e})", m.feasibility_error(&moved)));
        }
        // Trace of the projection over the real basis of C^{n x r} is the dimension.
        let mut trace = 0.0;
        for k in 0..n * r {
            for unit in [c64::new(1.0, 0.0), c64::new(0.0, 1.0)] {
                let mut e = CMat::zeros(n, r);
                e.as_mut_slice()[k] = unit;
                let mut pe = e.clone();
                m.project(&y, &mut pe);
                trace += pe.inner(&e);
            }
        }
        if (trace - m.dim() as f64).abs() > 1e-9 {
            return Err(format!("trace of the projection {trace} != dim {}", m.dim()));
        }
        // Retraction.
        let r0 = m.retract(&y, &CMat::zeros(n, r));
        if distance(&r0, &y) > 1e-13 {
            return Err("R_Y(0) != Y".into());
        }
        let r1 = m.retract(&y, &pu);
        if m.feasibility_error(&r1) > 1e-13 {
            return Err("retraction leaves the manifold".into());
        }
        let mut vp = pu.clone();
        vp.scale(h);
        let mut vm = pu.clone();
        vm.scale(-h);
        let mut diff = m.retract(&y, &vp);
        diff.axpy(-1.0, &m.retract(&y, &vm));
        diff.scale(0.5 / h);
        if distance(&diff, &pu) > 1e-7 * (1.0 + pu.norm()) {
            return Err("retraction is not first order".into());
        }
        // Lift and the escape direction [0, v].
        let up = m.at_rank(r + 1);
        let lifted = m.lift(&y, 1);
        if up.feasibility_error(&lifted) > 1e-13 {
            return Err("lift leaves the manifold".into());
        }
        let mut e = CMat::zeros(n, r + 1);
        for i in 0..n {
            e.row_mut(i)[r] = u.get(i, 0);
        }
        let mut pe = e.clone();
        up.project(&lifted, &mut pe);
        if distance(&pe, &e) > 1e-13 * (1.0 + e.norm()) {
            return Err("[0, v] is not tangent at [Y, 0]".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A manifold whose projection forgets the constraint: the axioms must reject it.
    struct Broken(Oblique);
    impl Manifold for Broken {
        fn n(&self) -> usize {
            self.0.n
        }
        fn rank(&self) -> usize {
            self.0.r
        }
        fn dim(&self) -> usize {
            Oblique::dim(&self.0)
        }
        fn at_rank(&self, r: usize) -> Box<dyn Manifold> {
            Box::new(Broken(Oblique::new(self.0.n, r)))
        }
        fn project(&self, _: &CMat, _: &mut CMat) {}
        fn retract(&self, y: &CMat, v: &CMat) -> CMat {
            Oblique::retract(&self.0, y, v)
        }
        fn normalize(&self, y: &mut CMat) {
            self.0.normalize_rows(y)
        }
        fn feasibility_error(&self, y: &CMat) -> f64 {
            Oblique::feasibility_error(&self.0, y)
        }
    }

    #[test]
    fn axioms_reject_a_projection_that_is_not_tangent() {
        let seed: Vec<f64> = (0..40).map(|k| ((k * 37) % 17) as f64 / 8.5 - 1.0).collect();
        assert!(axioms::check(&Oblique::new(4, 2), &seed).is_ok());
        assert!(axioms::check(&Stiefel::new(4, 3), &seed).is_ok());
        let err = axioms::check(&Broken(Oblique::new(4, 2)), &seed).unwrap_err();
        assert!(err.contains("not tangent"), "{err}");
    }
}
