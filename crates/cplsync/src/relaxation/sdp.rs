//! The two semidefinite relaxations of planar PGO as the staircase, the rounding and the
//! certificate see them: one [`Sdp`] trait, so that Algorithm 1 and the report are written once.
//!
//! | | [`ComplexSdp`] (CPL-Sync) | [`RealSdp`] (SE-Sync) |
//! |---|---|---|
//! | variable | $X \in \mathbb{H}^n_+$, $X_{ii} = 1$ | $Z \in \mathbb{S}^{2n}_+$, $Z_{ii} = I_2$ |
//! | factor $Y$ | $\mathrm{OB}(r, n)$, $r \ge 1$ | $\mathrm{St}(2, r)^n$, $r \ge 2$ |
//! | multipliers | $\Lambda = \Re\operatorname{ddiag}(\tilde QYY^H)$ | $\Lambda_i = \operatorname{sym}(Y_i^T(QY)_i)$ |
//! | $\operatorname{tr}X$ | $n$ | $2n$ |
//!
//! The dual bound: for any multipliers $\Lambda$ and any feasible $X$,
//! $\operatorname{tr}(QX) = \operatorname{tr}(SX) + \operatorname{tr}(\Lambda X) \ge
//! \lambda_{\min}(S)\operatorname{tr}X + \operatorname{tr}\Lambda$ (for the real SDP
//! $\operatorname{tr}(\Lambda Z) = \sum_i\operatorname{tr}(\Lambda_iZ_{ii}) = \operatorname{tr}\Lambda$),
//! so $\operatorname{tr}\Lambda + \operatorname{tr}X\cdot\min(\underline\lambda, 0)$ bounds the
//! relaxation's optimum, hence $f^*$, from below; $\operatorname{tr}\Lambda = F(Y)$.

use std::cell::RefCell;

use crate::base::HaltCheck;
use crate::relaxation::cost::{PgoCost, StiefelCost};
use crate::relaxation::pinned::{certify_pinned, PinnedCertificate};
use crate::error::Result;
use crate::relaxation::factors::Factorizations;
use crate::linalg::{c64, CMat};
use crate::relaxation::manifold::{Manifold, Oblique, Stiefel};
use crate::relaxation::optimizer::{Objective, Point};
use crate::model::problem::{Augmented, DataMatrix};
use crate::model::real_problem::{unpack, RealAugmented, RealDataMatrix};
use crate::relaxation::rounding;
use crate::relaxation::tangent::TangentPreconditioner;
use crate::relaxation::verify::{verify, verify_schur, RealSchur, Verification, VerifyOptions};

/// Which convex relaxation of planar PGO is solved.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Relaxation {
    /// CPL-Sync's complex SDP: rotations as unit complex numbers, staircase on the complex
    /// oblique manifold $\mathrm{OB}(r, n)$ (the paper's method). The default.
    #[default]
    Complex,
    /// SE-Sync's real SDP: rotations as $2\times 2$ matrices, the $2n\times 2n$ real data
    /// matrix, staircase on $\mathrm{St}(2, r)^n$. A baseline: its relaxation is looser.
    Matrix,
}

/// A relaxation solved by the Riemannian staircase.
pub trait Sdp {
    /// The complex data matrix (tolerances, translations and the objective are defined by it).
    fn data(&self) -> &DataMatrix;
    /// Smallest rank of the factorization.
    fn min_rank(&self) -> usize;
    /// One more than the size of the relaxation's matrix $X$ ($n + 1$; $2n + 1$ for the matrix
    /// relaxation): at that rank every factor $Y$ is rank-deficient, so every second-order
    /// critical point is optimal (Burer and Monteiro; Boumal, Voroninski and Bandeira), and no
    /// higher rank is ever needed.
    fn full_rank(&self) -> usize;
    /// The search space at rank `r`.
    fn manifold(&self, r: usize) -> Box<dyn Manifold>;
    /// The cost at rank `r`.
    fn cost(&self, r: usize) -> Box<dyn Objective + '_>;
    /// Rotations $x$ as a point of rank `r`.
    fn embed(&self, x: &[c64], r: usize) -> CMat;
    /// Rounding of a factor $Y$ to rotations.
    fn round(&self, y: &CMat) -> Vec<c64>;
    /// Verification of $S = Q - \Lambda$ at `at`.
    fn verify(&self, at: &Point, opts: &VerifyOptions) -> Result<Verification>;
    /// $\operatorname{tr}X$ of every feasible point: the factor of $\min(\underline\lambda, 0)$ in
    /// the dual bound.
    fn trace(&self) -> f64;
    /// Nonzeros of the verification's Cholesky factor.
    fn factor_nnz(&self) -> usize;
    /// Whether preconditioner and certificate share one factor storage, and how often the
    /// preconditioner was refactored because of it (module [`crate::relaxation::factors`]).
    fn factor_sharing(&self) -> (bool, usize);

    /// Which relaxation this is (for the report).
    fn relaxation(&self) -> Relaxation;

    /// Called when the trust-region solve at rank `r` has ended, before its verification: a
    /// preconditioner used only for that level can be freed here. Default: nothing.
    fn end_level(&self, _r: usize) {}

    /// The pinned certificate of rotations `x` ([`crate::relaxation::pinned`]) with at most
    /// `attempts` shifts from `eta`, where the relaxation supports it. Default: none.
    fn certify_pinned(&self, _x: &[c64], _eta: f64, _attempts: usize, _halt: &HaltCheck) -> Option<PinnedCertificate> {
        None
    }
}

/// CPL-Sync's complex relaxation.
pub struct ComplexSdp<'a> {
    /// The data matrix.
    pub q: &'a DataMatrix,
    /// $K(\delta\mathbf 1)$ factored (preconditioner) and the certificate's factor storage.
    pub factors: &'a Factorizations<Augmented>,
    /// The tangent preconditioner of the first rank-1 level ([`crate::relaxation::tangent`]), if built;
    /// emptied when that level ends ([`Sdp::end_level`]), which frees its factor before the
    /// certificate's is allocated, or earlier when an inner solve stalls with it
    /// ([`crate::relaxation::cost::TANGENT_STALL`]).
    pub tangent: RefCell<Option<TangentPreconditioner>>,
    /// Set when the first level ends: whether the tangent preconditioner lasted until then.
    pub tangent_lasted: std::cell::Cell<Option<bool>>,
    /// Whether the tangent preconditioner was refactored at the first accepted iterate
    /// ([`TangentPreconditioner::refactor_pending`]).
    pub tangent_refactored: std::cell::Cell<bool>,
}

impl<'a> ComplexSdp<'a> {
    /// The complex relaxation of `q`, with the tangent preconditioner for its first level.
    pub fn new(q: &'a DataMatrix, factors: &'a Factorizations<Augmented>, tangent: Option<TangentPreconditioner>) -> Self {
        ComplexSdp { q, factors, tangent: RefCell::new(tangent), tangent_lasted: Default::default(), tangent_refactored: Default::default() }
    }
}

impl Sdp for ComplexSdp<'_> {
    fn data(&self) -> &DataMatrix {
        self.q
    }
    fn min_rank(&self) -> usize {
        1
    }
    fn full_rank(&self) -> usize {
        self.q.n() + 1
    }
    fn manifold(&self, r: usize) -> Box<dyn Manifold> {
        Box::new(Oblique::new(self.q.n(), r))
    }
    fn cost(&self, r: usize) -> Box<dyn Objective + '_> {
        Box::new(PgoCost::new(self.q, r, self.factors).with_tangent(&self.tangent, &self.tangent_refactored))
    }
    fn embed(&self, x: &[c64], r: usize) -> CMat {
        CMat::from_column(x.to_vec()).pad_columns(r - 1)
    }
    fn round(&self, y: &CMat) -> Vec<c64> {
        rounding::round_rotations(y)
    }
    /// Seeded by the rounded rotations (the null vector of $S$ at a tight optimum).
    fn verify(&self, at: &Point, opts: &VerifyOptions) -> Result<Verification> {
        let mut seed = rounding::round_rotations(&at.y);
        let s = (self.q.n() as f64).sqrt();
        for z in &mut seed {
            *z /= s;
        }
        verify(self.q, &mut self.factors.verifier(), &at.lambda, &seed, opts)
    }
    fn trace(&self) -> f64 {
        self.q.n() as f64
    }
    fn factor_nnz(&self) -> usize {
        self.factors.factor_nnz()
    }
    fn factor_sharing(&self) -> (bool, usize) {
        (self.factors.shared(), self.factors.refactorizations())
    }

    fn relaxation(&self) -> Relaxation {
        Relaxation::Complex
    }

    fn end_level(&self, _r: usize) {
        if let Some(t) = self.tangent.borrow_mut().take() {
            drop(t);
            self.tangent_lasted.set(Some(true));
        } else if self.tangent_lasted.get().is_none() {
            self.tangent_lasted.set(Some(false));
        }
    }

    fn certify_pinned(&self, x: &[c64], eta: f64, attempts: usize, halt: &HaltCheck) -> Option<PinnedCertificate> {
        Some(certify_pinned(self.q, &mut self.factors.verifier(), x, eta, attempts, halt))
    }
}

/// SE-Sync's real relaxation of the same problem.
pub struct RealSdp<'a> {
    /// The real data matrix.
    pub q: &'a RealDataMatrix<'a>,
    /// The real augmented matrix at shift $\delta$ (preconditioner) and the certificate's
    /// factor storage.
    pub factors: &'a Factorizations<RealAugmented>,
}

impl Sdp for RealSdp<'_> {
    fn data(&self) -> &DataMatrix {
        self.q.complex()
    }
    fn min_rank(&self) -> usize {
        2
    }
    fn full_rank(&self) -> usize {
        2 * self.data().n() + 1
    }
    fn manifold(&self, r: usize) -> Box<dyn Manifold> {
        Box::new(Stiefel::new(self.q.n(), r))
    }
    fn cost(&self, r: usize) -> Box<dyn Objective + '_> {
        Box::new(StiefelCost::new(self.q, r, self.factors))
    }
    fn embed(&self, x: &[c64], r: usize) -> CMat {
        Stiefel::from_rotations(x, r)
    }
    fn round(&self, y: &CMat) -> Vec<c64> {
        rounding::round_stiefel(y)
    }
    /// Seeded by the longest column of $Y^T$ (every column is a null vector of $S$ at a
    /// critical point, since $SY^T = 0$ is the first-order condition).
    fn verify(&self, at: &Point, opts: &VerifyOptions) -> Result<Verification> {
        let best = (0..at.y.ncols())
            .map(|k| at.y.column(k))
            .max_by(|a, b| norm2(a).total_cmp(&norm2(b)))
            .unwrap_or_default();
        let w = unpack(&best);
        let s = w.iter().map(|x| x * x).sum::<f64>().sqrt().max(f64::MIN_POSITIVE);
        let seed: Vec<c64> = w.iter().map(|x| c64::new(x / s, 0.0)).collect();
        verify_schur(&mut RealSchur { q: self.q, aug: &mut self.factors.verifier() }, &at.lambda, &seed, opts)
    }
    fn trace(&self) -> f64 {
        2.0 * self.q.n() as f64
    }
    fn factor_nnz(&self) -> usize {
        self.factors.factor_nnz()
    }
    fn factor_sharing(&self) -> (bool, usize) {
        (self.factors.shared(), self.factors.refactorizations())
    }

    fn relaxation(&self) -> Relaxation {
        Relaxation::Matrix
    }
}

fn norm2(v: &[c64]) -> f64 {
    v.iter().map(|z| z.norm_sqr()).sum()
}
