//! The two uses of the augmented matrix's Cholesky factorization, and where they are stored.
//!
//! The optimizer's preconditioner at ranks $r \ge 2$ (and at rank 1 when the tangent
//! preconditioner of [`crate::relaxation::tangent`] is not used) needs $K(\delta\mathbf 1)$, i.e.
//! $(\tilde Q + \delta I)^{-1}$, factored once for all ranks, when first needed; the certificate factors $K(\sigma\mathbf 1 - \operatorname{diag}\Lambda)$
//! at every verification (module [`crate::relaxation::verify`]). Both have the same pattern and share one
//! symbolic analysis. Their numeric factors are the largest objects of a solve (at $10^6$ poses,
//! $10^8$ complex nonzeros, 1.7 GB each), so above [`Options::shared_factor_nnz`] nonzeros
//! ([`crate::Options`]) they share **one** storage: a verification overwrites the
//! preconditioner's factor, which is recomputed, bitwise identical, the next time the optimizer
//! needs it (after a saddle escape, or for the final refinement; never when the first level is
//! certified). Below the threshold a second storage saves those refactorizations.
//!
//! [`Options::shared_factor_nnz`]: crate::Options::shared_factor_nnz

use std::cell::{Cell, RefCell, RefMut};

use crate::linalg::NotPositiveDefinite;
use crate::model::problem::Augmented;
use crate::model::real_problem::RealAugmented;

/// An augmented matrix that can be factored at a uniform rotational shift, for the
/// preconditioner.
pub trait ShiftableFactor: Sized {
    /// Factors the matrix whose Schur complement is $Q + \delta I$.
    fn factor_uniform(&mut self, delta: f64) -> Result<(), NotPositiveDefinite>;
    /// A second factorization object with the same pattern and symbolic analysis.
    fn sibling(&self) -> Self;
    /// Nonzeros of the Cholesky factor.
    fn factor_nnz(&self) -> usize;
}

impl ShiftableFactor for Augmented {
    fn factor_uniform(&mut self, delta: f64) -> Result<(), NotPositiveDefinite> {
        let n = self.n();
        self.factor(&vec![delta; n])
    }
    fn sibling(&self) -> Self {
        Augmented::sibling(self)
    }
    fn factor_nnz(&self) -> usize {
        Augmented::factor_nnz(self)
    }
}

impl ShiftableFactor for RealAugmented {
    fn factor_uniform(&mut self, delta: f64) -> Result<(), NotPositiveDefinite> {
        self.factor(&[], delta)
    }
    fn sibling(&self) -> Self {
        RealAugmented::sibling(self)
    }
    fn factor_nnz(&self) -> usize {
        RealAugmented::factor_nnz(self)
    }
}

/// How often a preconditioner's shift is raised tenfold before giving up ([`factor_raising`]).
pub const MAX_SHIFT_RAISES: usize = 4;

/// Calls `factor(delta)`, raising `delta` tenfold up to [`MAX_SHIFT_RAISES`] times until it
/// succeeds, and returns the shift that worked. For preconditioners of the form
/// $(\tilde Q + \delta I)^{-1}$: when $\tilde Q + \delta I$ is not numerically positive definite
/// (extreme weights: $\tilde Q$ is singular at a noise-free optimum, so only round-off separates
/// it from indefinite), any larger shift still gives a valid preconditioner, only a slower one.
///
/// # Errors
/// When `factor` fails for every shift $10^k\delta$, $k \le$ [`MAX_SHIFT_RAISES`].
pub fn factor_raising(
    mut delta: f64,
    mut factor: impl FnMut(f64) -> Result<(), NotPositiveDefinite>,
) -> Result<f64, NotPositiveDefinite> {
    for raises in 0..=MAX_SHIFT_RAISES {
        if factor(delta).is_ok() {
            return Ok(delta);
        }
        if raises < MAX_SHIFT_RAISES {
            delta *= 10.0;
        }
    }
    Err(NotPositiveDefinite)
}

/// What the preconditioner's storage holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum State {
    /// Nothing yet ([`Factorizations::deferred`]).
    Unfactored,
    /// $K(\delta\mathbf 1)$.
    Ready,
    /// A verification's factor (shared storage).
    Stale,
    /// $K(10^k\delta\mathbf 1)$ failed for every $k \le$ [`MAX_SHIFT_RAISES`]: no preconditioner.
    Failed,
}

/// The preconditioner's factorization of $K(\delta\mathbf 1)$ and the certificate's storage.
pub struct Factorizations<A> {
    active: RefCell<A>,
    verifier: Option<RefCell<A>>,
    delta: Cell<f64>,
    state: Cell<State>,
    refactorizations: Cell<usize>,
}

impl<A: ShiftableFactor> Factorizations<A> {
    /// A preconditioner of another matrix than the certificate's: `preconditioner` (same size,
    /// an approximation of the problem, e.g. with its lightest edges left out: cheaper to
    /// factor and to solve with) factored at $\delta$ when first needed, and `exact`, the
    /// problem's own, as the certificate's storage. Only the work changes, never an answer.
    pub fn split(preconditioner: A, exact: A, delta: f64) -> Self {
        Factorizations {
            active: RefCell::new(preconditioner),
            verifier: Some(RefCell::new(exact)),
            delta: Cell::new(delta),
            state: Cell::new(State::Unfactored),
            refactorizations: Cell::new(0),
        }
    }

    /// Factors $K(\delta\mathbf 1)$ in `aug` now (raising $\delta$ as [`factor_raising`] does);
    /// the certificate gets its own storage unless the factor has more than `shared_above`
    /// nonzeros.
    ///
    /// # Errors
    /// When $\tilde Q + 10^{k}\delta I$ is not numerically positive definite for any $k \le$
    /// [`MAX_SHIFT_RAISES`].
    pub fn new(aug: A, delta: f64, shared_above: usize) -> Result<Self, NotPositiveDefinite> {
        let f = Self::deferred(aug, delta, shared_above);
        f.preconditioner().ok_or(NotPositiveDefinite)?;
        Ok(f)
    }

    /// As [`Self::new`], but $K(\delta\mathbf 1)$ is factored (and its storage allocated) only
    /// when [`Self::preconditioner`] is first called: never, when the rank-1 level uses the
    /// tangent preconditioner ([`crate::relaxation::tangent`]) and is certified there.
    pub fn deferred(aug: A, delta: f64, shared_above: usize) -> Self {
        let verifier = (aug.factor_nnz() <= shared_above).then(|| RefCell::new(aug.sibling()));
        Factorizations {
            active: RefCell::new(aug),
            verifier,
            delta: Cell::new(delta),
            state: Cell::new(State::Unfactored),
            refactorizations: Cell::new(0),
        }
    }

    /// $K(\delta\mathbf 1)$ factored: factored first if it never was, or refactored if a
    /// verification overwrote it. `None` when no shift up to $10^{4}\delta$ gives a positive-definite
    /// factorization; the caller then goes without preconditioner, which costs iterations,
    /// never correctness.
    pub fn preconditioner(&self) -> Option<RefMut<'_, A>> {
        let mut a = self.active.borrow_mut();
        match self.state.get() {
            State::Ready => {}
            State::Failed => return None,
            State::Stale => {
                self.refactorizations.set(self.refactorizations.get() + 1);
                if a.factor_uniform(self.delta.get()).is_err() {
                    self.state.set(State::Failed);
                    return None;
                }
            }
            State::Unfactored => match factor_raising(self.delta.get(), |d| a.factor_uniform(d)) {
                Ok(d) => self.delta.set(d),
                Err(_) => {
                    self.state.set(State::Failed);
                    return None;
                }
            },
        }
        self.state.set(State::Ready);
        Some(a)
    }

    /// Storage for a verification's factorizations (the preconditioner's, when shared).
    pub fn verifier(&self) -> RefMut<'_, A> {
        match &self.verifier {
            Some(v) => v.borrow_mut(),
            None => {
                if self.state.get() == State::Ready {
                    self.state.set(State::Stale);
                }
                self.active.borrow_mut()
            }
        }
    }

    /// The matrix (whatever its factorization's state).
    pub fn matrix(&self) -> std::cell::Ref<'_, A> {
        self.active.borrow()
    }

    /// Whether the preconditioner and the certificate share one factor storage.
    pub fn shared(&self) -> bool {
        self.verifier.is_none()
    }

    /// Times $K(\delta\mathbf 1)$ was refactored after a verification overwrote it.
    pub fn refactorizations(&self) -> usize {
        self.refactorizations.get()
    }

    /// Nonzeros of the Cholesky factor.
    pub fn factor_nnz(&self) -> usize {
        self.active.borrow().factor_nnz()
    }
}
