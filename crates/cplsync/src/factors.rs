//! The two uses of the augmented matrix's Cholesky factorization, and where they are stored.
//!
//! The optimizer's preconditioner needs $K(\delta\mathbf 1)$, i.e. $(\tilde Q + \delta I)^{-1}$,
//! factored once for all ranks; the certificate factors $K(\sigma\mathbf 1 - \operatorname{diag}\Lambda)$
//! at every verification (module [`crate::verify`]). Both have the same pattern and share one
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
use crate::problem::Augmented;
use crate::real_problem::RealAugmented;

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

/// How often [`Factorizations::new`] raises the preconditioner shift tenfold before giving up.
pub const MAX_SHIFT_RAISES: usize = 4;

/// The preconditioner's factorization of $K(\delta\mathbf 1)$ and the certificate's storage.
pub struct Factorizations<A> {
    active: RefCell<A>,
    verifier: Option<RefCell<A>>,
    delta: f64,
    /// `active` holds a verification's factor, not $K(\delta\mathbf 1)$.
    stale: Cell<bool>,
    refactorizations: Cell<usize>,
}

impl<A: ShiftableFactor> Factorizations<A> {
    /// Factors $K(\delta\mathbf 1)$ in `aug`; the certificate gets its own storage unless the
    /// factor has more than `shared_above` nonzeros. When $\tilde Q + \delta I$ is not
    /// numerically positive definite (extreme weights: $\tilde Q$ is singular at a noise-free
    /// optimum, so only round-off separates it from indefinite), $\delta$ is raised tenfold, up
    /// to [`MAX_SHIFT_RAISES`] times: any positive-definite $\tilde Q + \delta I$ is a valid
    /// preconditioner, only a slower one.
    ///
    /// # Errors
    /// When $\tilde Q + 10^{k}\delta I$ is not numerically positive definite for any $k \le$
    /// [`MAX_SHIFT_RAISES`].
    pub fn new(mut aug: A, mut delta: f64, shared_above: usize) -> Result<Self, NotPositiveDefinite> {
        let mut raises = 0;
        while aug.factor_uniform(delta).is_err() {
            if raises == MAX_SHIFT_RAISES {
                return Err(NotPositiveDefinite);
            }
            raises += 1;
            delta *= 10.0;
        }
        let verifier = (aug.factor_nnz() <= shared_above).then(|| RefCell::new(aug.sibling()));
        Ok(Factorizations {
            active: RefCell::new(aug),
            verifier,
            delta,
            stale: Cell::new(false),
            refactorizations: Cell::new(0),
        })
    }

    /// $K(\delta\mathbf 1)$ factored, refactoring it first if a verification overwrote it; `None` only if that refactorization fails (impossible unless
    /// round-off differs from the first time; the caller then goes without preconditioner,
    /// which costs iterations, never correctness).
    pub fn preconditioner(&self) -> Option<RefMut<'_, A>> {
        let mut a = self.active.borrow_mut();
        if self.stale.get() {
            self.refactorizations.set(self.refactorizations.get() + 1);
            if a.factor_uniform(self.delta).is_err() {
                return None;
            }
            self.stale.set(false);
        }
        Some(a)
    }

    /// Storage for a verification's factorizations (the preconditioner's, when shared).
    pub fn verifier(&self) -> RefMut<'_, A> {
        match &self.verifier {
            Some(v) => v.borrow_mut(),
            None => {
                self.stale.set(true);
                self.active.borrow_mut()
            }
        }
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
