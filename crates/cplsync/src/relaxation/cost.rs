//! The cost of (r-SDP), $F(Y) = \operatorname{tr}(\tilde Q Y Y^H)$ on $\mathrm{OB}(r, n)$, with its
//! Riemannian gradient and Hessian (paper, Appendix B.1):
//! $$\operatorname{grad} F(Y) = 2(\tilde Q - \Lambda)Y,\qquad
//!   \operatorname{Hess} F(Y)[\dot Y] = \operatorname{proj}_Y\big(2(\tilde Q - \Lambda)\dot Y\big),\qquad
//!   \Lambda = \Re\operatorname{ddiag}(\tilde Q Y Y^H).$$
//! The preconditioner is $P = \tfrac12\operatorname{proj}_Y(\tilde Q + \delta I)^{-1}$, applied through
//! one Cholesky factorization of the sparse augmented matrix (so it captures the translational
//! part of $\tilde Q$, not only the rotational Laplacian), computed once for all ranks; at rank 1
//! the tangent-coordinate preconditioner of [`crate::relaxation::tangent`] can replace it (Hessians of
//! condition about half as large; [`crate::Options::rank1_preconditioner`]).

use std::cell::{Cell, RefCell};

use crate::linalg::{re_dot, CMat};
use crate::relaxation::manifold::{stiefel, Manifold, Oblique, Stiefel};
use crate::relaxation::optimizer::{Objective, Point};
use crate::relaxation::factors::Factorizations;
use crate::model::problem::{Augmented, DataMatrix};
use crate::model::real_problem::{RealAugmented, RealDataMatrix};
use crate::relaxation::tangent::TangentPreconditioner;
use crate::relaxation::verify::apply_s;

/// More tCG iterations than this in one inner solve with the tangent preconditioner make
/// [`PgoCost`] drop it. Cities of up to $10^6$ poses need at most about 20 with it.
pub const TANGENT_STALL: usize = 60;

/// $F(Y) = \operatorname{tr}(\tilde Q YY^H)$ at a fixed rank.
pub struct PgoCost<'a> {
    q: &'a DataMatrix,
    manifold: Oblique,
    preconditioner: &'a Factorizations<Augmented>,
    tangent: Option<&'a RefCell<Option<TangentPreconditioner>>>,
    /// Set when the tangent preconditioner is refactored ([`Objective::after_accepted_step`]).
    refactored: Option<&'a Cell<bool>>,
}

impl<'a> PgoCost<'a> {
    /// The cost on $\mathrm{OB}(r, n)$, preconditioned by the factorization of
    /// $K(\delta\mathbf 1)$, i.e. of $\tilde Q + \delta I$.
    pub fn new(q: &'a DataMatrix, r: usize, preconditioner: &'a Factorizations<Augmented>) -> Self {
        PgoCost { q, manifold: Oblique::new(q.n(), r), preconditioner, tangent: None, refactored: None }
    }

    /// At rank 1, preconditions with `tangent` ([`crate::relaxation::tangent`]) while it holds one
    /// (and with $K(\delta\mathbf 1)$ once it is emptied); `refactored` is set should it be
    /// refactored at the first accepted iterate.
    pub fn with_tangent(mut self, tangent: &'a RefCell<Option<TangentPreconditioner>>, refactored: &'a Cell<bool>) -> Self {
        if self.manifold.rank() == 1 {
            self.tangent = Some(tangent);
            self.refactored = Some(refactored);
        }
        self
    }

    /// The manifold.
    pub fn manifold(&self) -> &Oblique {
        &self.manifold
    }
}

/// Cost, multipliers and gradient from $Y$, $F(Y)$ and $\tilde Q Y$.
pub fn point_from(y: CMat, cost: f64, mut qy: CMat) -> Point {
    let n = y.nrows();
    let lambda: Vec<f64> = (0..n).map(|i| re_dot(y.row(i), qy.row(i))).collect();
    // grad = 2 (QY - Lambda Y)
    qy.sub_diag_mul(&lambda, &y);
    qy.scale(2.0);
    Point { y, cost, grad: qy, lambda }
}

impl Objective for PgoCost<'_> {
    fn evaluate(&self, y: CMat) -> Point {
        let mut qy = CMat::zeros(y.nrows(), y.ncols());
        let cost = self.q.evaluate(&y, &mut qy);
        point_from(y, cost, qy)
    }

    fn hessian(&self, at: &Point, v: &CMat, out: &mut CMat) {
        apply_s(self.q, &at.lambda, v, out);
        out.scale(2.0);
        self.manifold.project(&at.y, out);
    }

    /// $P^{-1} \approx 2(\tilde Q + \delta I)$, whose typical diagonal is twice the mean data scale.
    fn radius_scale(&self) -> f64 {
        (2.0 * self.q.mean_scale()).sqrt().max(f64::MIN_POSITIVE)
    }

    /// Drops the tangent preconditioner when one inner solve needed more than
    /// [`TANGENT_STALL`] iterations with it (its single-precision factor at the starting
    /// rotations no longer fits, e.g. along long loops): later solves use
    /// $(\tilde Q + \delta I)^{-1}$.
    fn after_inner_solve(&self, iterations: usize) -> bool {
        match self.tangent {
            Some(tangent) if iterations > TANGENT_STALL && tangent.borrow().is_some() => {
                tangent.borrow_mut().take();
                true
            }
            _ => false,
        }
    }

    /// At the first accepted iterate, refactors the tangent preconditioner there with the
    /// multipliers, if it was asked to ([`TangentPreconditioner::refactor_pending`]); drops it
    /// should that fail.
    fn after_accepted_step(&self, at: &Point) {
        if let Some(tangent) = self.tangent {
            let mut slot = tangent.borrow_mut();
            if let Some(t) = slot.as_mut() {
                match t.refactor_pending(&self.preconditioner.matrix(), at.y.as_slice(), &at.lambda) {
                    Ok(true) => {
                        if let Some(r) = self.refactored {
                            r.set(true);
                        }
                    }
                    Ok(false) => {}
                    Err(_) => drop(slot.take()),
                }
            }
        }
    }

    fn precondition(&self, at: &Point, v: &CMat, out: &mut CMat) {
        if let Some(tangent) = self.tangent {
            if let Some(t) = tangent.borrow_mut().as_mut() {
                t.apply(&at.y, v, out);
                return;
            }
        }
        out.copy_from(v);
        if let Some(mut k) = self.preconditioner.preconditioner() {
            k.solve(out);
        }
        out.scale(0.5);
        self.manifold.project(&at.y, out);
    }
}

/// The cost of SE-Sync's rank-$r$ problem, $F(Y) = \operatorname{tr}(QY^TY)$ on
/// $\mathrm{St}(2, r)^n$ ($Q$ the real data matrix of [`RealDataMatrix`]), with (Rosen et al.,
/// Eq. 39-41)
/// $$\operatorname{grad}F(Y) = 2(QY - Y\Lambda),\qquad
///   \operatorname{Hess}F(Y)[\dot Y] = \operatorname{proj}_Y\big(2(Q\dot Y - \dot Y\Lambda)\big),\qquad
///   \Lambda_i = \operatorname{sym}(Y_i^T(QY)_i),$$
/// $Y\Lambda$ acting block by block. The preconditioner is
/// $\tfrac12\operatorname{proj}_Y(Q + \delta I)^{-1}$ through the real augmented matrix.
pub struct StiefelCost<'a> {
    q: &'a RealDataMatrix<'a>,
    manifold: Stiefel,
    preconditioner: &'a Factorizations<RealAugmented>,
}

impl<'a> StiefelCost<'a> {
    /// The cost on $\mathrm{St}(2, r)^n$, preconditioned by the factorization of
    /// $Q + \delta I$.
    pub fn new(q: &'a RealDataMatrix<'a>, r: usize, preconditioner: &'a Factorizations<RealAugmented>) -> Self {
        StiefelCost { q, manifold: Stiefel::new(q.n(), r), preconditioner }
    }

    /// The manifold.
    pub fn manifold(&self) -> &Stiefel {
        &self.manifold
    }
}

impl Objective for StiefelCost<'_> {
    fn evaluate(&self, y: CMat) -> Point {
        let mut qy = CMat::zeros(y.nrows(), y.ncols());
        let cost = self.q.evaluate(&y, &mut qy);
        let lambda = stiefel::sym_blocks(&y, &qy);
        stiefel::sub_block_diag_mul(&mut qy, &lambda, &y);
        qy.scale(2.0);
        Point { y, cost, grad: qy, lambda }
    }

    fn hessian(&self, at: &Point, v: &CMat, out: &mut CMat) {
        self.q.apply(v, out);
        stiefel::sub_block_diag_mul(out, &at.lambda, v);
        out.scale(2.0);
        self.manifold.project(&at.y, out);
    }

    fn radius_scale(&self) -> f64 {
        (2.0 * self.q.complex().mean_scale()).sqrt().max(f64::MIN_POSITIVE)
    }

    fn precondition(&self, at: &Point, v: &CMat, out: &mut CMat) {
        out.copy_from(v);
        if let Some(mut k) = self.preconditioner.preconditioner() {
            k.solve(out);
        }
        out.scale(0.5);
        self.manifold.project(&at.y, out);
    }
}
