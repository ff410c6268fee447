//! Verification (Lemmas 1-3): is $S = \tilde Q - \Lambda \succeq 0$ for
//! $\Lambda = \Re\operatorname{ddiag}(\tilde Q Y Y^H)$?
//!
//! # How the certificate is decided
//! $S$ is dense, but it is the Schur complement of the sparse augmented matrix $K(d)$ of
//! [`crate::model::problem::Augmented`] with $d = \sigma\mathbf 1 - \operatorname{diag}\Lambda$. Because the
//! translational block $L_\circ$ is positive definite, $K(d) \succ 0 \iff S + \sigma I \succ 0$
//! exactly (no loss from tiny translational eigenvalues, since the translational block is not
//! shifted). So a successful sparse Cholesky factorization of $K(d)$ at $\sigma = \eta$ **proves**
//! $\lambda_{\min}(S) > -\eta$, up to the backward error of Cholesky (a perturbation of relative
//! size $O(\varepsilon)$ of the entries, far below the default $\eta$). A failed factorization
//! means $S + \eta I$ is not numerically positive definite: no certificate.
//!
//! # How $\lambda_{\min}$ and its eigenvector are computed
//! With a factorization at a shift $\sigma$ where $S + \sigma I \succ 0$ (found by geometric
//! bisection when $\eta$ fails, starting from $\sigma = \max_i\Lambda_{ii} + \eta$ for which
//! $S + \sigma I \succeq \tilde Q + \eta I \succ 0$), Lanczos on $(S + \sigma I)^{-1}$ (shift-invert)
//! converges in a few steps to the eigenvalue of $S$ nearest $-\sigma$, which is $\lambda_{\min}$.
//! The reported value is the Rayleigh quotient of the Ritz vector, with its residual
//! $\|Sv - \lambda v\|$.
//!
//! # Both relaxations
//! The procedure only needs "factor $S + \sigma I$", "solve with it" and "apply $S$": the
//! [`ShiftedSchur`] trait. [`ComplexSchur`] implements it for the complex $S$ (Hermitian,
//! $n\times n$); [`RealSchur`] for the real $S = Q - \operatorname{blkdiag}(\Lambda)$ of SE-Sync's
//! relaxation ($2n\times 2n$, through [`crate::model::real_problem::RealAugmented`]), on whose
//! complexification $\mathbb{C}^{2n}$ the same Hermitian Lanczos iteration runs unchanged.

use crate::base::{Halt, HaltCheck};
use crate::error::{Error, Result};
use crate::linalg::{c64, CMat, NotPositiveDefinite};
use crate::relaxation::manifold::stiefel;
use crate::model::problem::{Augmented, DataMatrix};
use crate::model::real_problem::{pack, unpack, RealAugmented, RealDataMatrix};

/// Outcome of verifying one iterate.
#[derive(Clone, Debug)]
pub struct Verification {
    /// True iff the Cholesky factorization proved $S + \eta I \succ 0$.
    pub psd: bool,
    /// The tolerance $\eta$ used.
    pub eta: f64,
    /// Estimate of $\lambda_{\min}(S)$ (Rayleigh quotient of the computed eigenvector).
    pub lambda_min: f64,
    /// A proven lower bound on $\lambda_{\min}(S)$: $-\sigma$ for the smallest shift $\sigma$ at
    /// which the factorization succeeded (at most $\eta$ when `psd`).
    pub lambda_min_lower_bound: f64,
    /// Residual $\|S v - \lambda v\|$ of the eigenpair (unit $v$).
    pub residual: f64,
    /// The (unit) eigenvector of $\lambda_{\min}$, in the layout of one column of $Y$ (for the
    /// real relaxation: $v \in \mathbb{R}^{2n}$ packed by [`crate::model::real_problem::pack`]).
    pub eigenvector: Vec<c64>,
    /// Numeric factorizations performed.
    pub factorizations: usize,
    /// Lanczos iterations performed.
    pub lanczos_iterations: usize,
    /// Set when the verification was skipped or cut short ([`VerifyOptions::halt`]): nothing
    /// is proven then (`psd` false, `lambda_min_lower_bound` $-\infty$).
    pub halted: Option<Halt>,
}

impl Verification {
    /// The verification of a point that was not verified (time limit): nothing proven.
    pub fn skipped(eta: f64, why: Halt) -> Self {
        Verification {
            psd: false,
            eta,
            lambda_min: f64::NAN,
            lambda_min_lower_bound: f64::NEG_INFINITY,
            residual: f64::NAN,
            eigenvector: Vec::new(),
            factorizations: 0,
            lanczos_iterations: 0,
            halted: Some(why),
        }
    }
}

/// Parameters of the verification.
#[derive(Clone, Debug)]
pub struct VerifyOptions {
    /// $\eta$: certify iff $\lambda_{\min}(S) \ge -\eta$ (absolute; the solver derives it from
    /// the problem's scale).
    pub eta: f64,
    /// Relative accuracy for the eigenvalue of the shift-inverted operator. Default 1e-10.
    pub lanczos_tolerance: f64,
    /// Maximum Lanczos basis size before a restart. Default 40.
    pub lanczos_max_basis: usize,
    /// Maximum restarts. Default 20.
    pub lanczos_max_restarts: usize,
    /// After a successful test at $\eta$, how many times to try a 1000 times smaller shift to
    /// prove a tighter lower bound on $\lambda_{\min}$ (stops at the first failure, or when
    /// the shift would fall below `min_shift` or below $10|\lambda_{\min}|$). Default 0: each step
    /// costs a factorization, and the bound at $\eta$ already means a relative suboptimality of
    /// about $\epsilon_\eta$.
    pub tightening_steps: usize,
    /// Smallest shift worth testing: below it the backward error of the factorization is not
    /// negligible. Default 0 (the solver sets $\epsilon_{\text{floor}}$ times the data scale).
    pub min_shift: f64,
    /// Only decide the certificate: stop after the factorization at $\eta$ (`lambda_min` NaN;
    /// the proven bound $-\eta$ when it succeeds, $-\infty$ when it fails; no eigenvector). For
    /// solves whose caller needs only the yes/no. Default `false`.
    pub decide_only: bool,
    /// Polled before every factorization after the first: when it asks to halt, the
    /// verification stops with nothing proven beyond what the first test showed
    /// ([`Verification::halted`]). Default: never.
    pub halt: HaltCheck,
}

impl VerifyOptions {
    /// The documented certificate tolerance for a point of cost `f`:
    /// $\eta = \max(\epsilon_\eta f/n,\ \epsilon_{\text{floor}} s)$, and no bound tightening below
    /// the round-off floor $\epsilon_{\text{floor}} s$ ($s$ = [`DataMatrix::scale`]).
    pub fn for_cost(q: &DataMatrix, f: f64, eta_relative: f64, eta_floor: f64) -> Self {
        let floor = eta_floor * q.scale();
        let eta = (eta_relative * f.abs() / q.n() as f64).max(floor);
        VerifyOptions { min_shift: floor, ..VerifyOptions::with_eta(eta) }
    }

    /// Defaults with the given $\eta$.
    pub fn with_eta(eta: f64) -> Self {
        VerifyOptions {
            eta,
            lanczos_tolerance: 1e-10,
            lanczos_max_basis: 40,
            lanczos_max_restarts: 20,
            tightening_steps: 0,
            min_shift: 0.0,
            decide_only: false,
            halt: HaltCheck::default(),
        }
    }
}

/// $\mathrm{out} = S v = \tilde Q v - \Lambda v$.
pub fn apply_s(q: &DataMatrix, lambda: &[f64], v: &CMat, out: &mut CMat) {
    q.apply(v, out);
    out.sub_diag_mul(lambda, v);
}

fn shifts(lambda: &[f64], sigma: f64) -> Vec<f64> {
    lambda.iter().map(|l| sigma - l).collect()
}

/// $S = Q - \Lambda$ as verification needs it: shifted factorizations, solves and products on
/// vectors of $\mathbb{C}^{\text{dim}}$ with the Hermitian inner product.
pub trait ShiftedSchur {
    /// Dimension of the vectors (of $S$).
    fn dim(&self) -> usize;
    /// Scale of the data (largest diagonal entry), for the round-off floor of shifts.
    fn scale(&self) -> f64;
    /// Factors $S + \sigma I$ for the multipliers `lambda`; `Err` if not positive definite.
    fn factor(&mut self, lambda: &[f64], sigma: f64) -> std::result::Result<(), NotPositiveDefinite>;
    /// $\max(0, \lambda_{\max}(\Lambda))$: for $\sigma \ge$ this $+\,\eta$,
    /// $S + \sigma I \succeq Q + \eta I \succ 0$.
    fn multiplier_max(&self, lambda: &[f64]) -> f64;
    /// $(S + \sigma I)^{-1}v$ with the last successful factorization.
    fn solve(&mut self, v: &[c64]) -> Vec<c64>;
    /// $Sv$.
    fn apply_s(&self, lambda: &[f64], v: &[c64]) -> Vec<c64>;
    /// The eigenvector in the layout of a column of $Y$ (identity by default).
    fn to_column(&self, v: Vec<c64>) -> Vec<c64> {
        v
    }
}

/// The complex $S = \tilde Q - \operatorname{diag}(\Lambda)$ through [`Augmented`].
pub struct ComplexSchur<'a> {
    /// The data matrix.
    pub q: &'a DataMatrix,
    /// The augmented matrix, refactored at every shift.
    pub aug: &'a mut Augmented,
}

impl ShiftedSchur for ComplexSchur<'_> {
    fn dim(&self) -> usize {
        self.q.n()
    }
    fn scale(&self) -> f64 {
        self.q.scale()
    }
    fn factor(&mut self, lambda: &[f64], sigma: f64) -> std::result::Result<(), NotPositiveDefinite> {
        self.aug.factor(&shifts(lambda, sigma))
    }
    fn multiplier_max(&self, lambda: &[f64]) -> f64 {
        lambda.iter().cloned().fold(0.0, f64::max)
    }
    fn solve(&mut self, v: &[c64]) -> Vec<c64> {
        let mut w = CMat::from_column(v.to_vec());
        self.aug.solve(&mut w);
        w.as_slice().to_vec()
    }
    fn apply_s(&self, lambda: &[f64], v: &[c64]) -> Vec<c64> {
        let vm = CMat::from_column(v.to_vec());
        let mut sv = CMat::zeros(v.len(), 1);
        apply_s_accurate(self.q, lambda, &vm, &mut sv);
        sv.as_slice().to_vec()
    }
}

/// $\mathrm{out} = Sv$ as [`apply_s`], with $\tilde Qv$ from the edge residuals
/// ([`DataMatrix::evaluate`], which holds for any $v$): no cancellation of terms of the size of
/// the positions' lever arms, so Rayleigh quotients on long loops are accurate to the
/// measurements' round-off. About twice the cost of [`apply_s`]; used where $\lambda_{\min}$ is
/// reported, not in inner iterations.
pub fn apply_s_accurate(q: &DataMatrix, lambda: &[f64], v: &CMat, out: &mut CMat) {
    q.evaluate(v, out);
    out.sub_diag_mul(lambda, v);
}


/// The real $S = Q - \operatorname{blkdiag}(\Lambda_i) \in \mathbb{S}^{2n}$ of SE-Sync's relaxation
/// (`lambda`: three reals per block), acting on $\mathbb{C}^{2n}$ by real and imaginary parts.
pub struct RealSchur<'a> {
    /// The real data matrix.
    pub q: &'a RealDataMatrix<'a>,
    /// The real augmented matrix, refactored at every shift.
    pub aug: &'a mut RealAugmented,
}

impl ShiftedSchur for RealSchur<'_> {
    fn dim(&self) -> usize {
        2 * self.q.n()
    }
    fn scale(&self) -> f64 {
        self.q.complex().scale()
    }
    fn factor(&mut self, lambda: &[f64], sigma: f64) -> std::result::Result<(), NotPositiveDefinite> {
        self.aug.factor(lambda, sigma)
    }
    fn multiplier_max(&self, lambda: &[f64]) -> f64 {
        lambda.chunks_exact(3).map(stiefel::block_lambda_max).fold(0.0, f64::max)
    }
    fn solve(&mut self, v: &[c64]) -> Vec<c64> {
        self.aug.solve_complexified(v)
    }
    fn apply_s(&self, lambda: &[f64], v: &[c64]) -> Vec<c64> {
        let n = self.q.n();
        // Columns: Re v and Im v, each packed into C^n.
        let re: Vec<f64> = v.iter().map(|z| z.re).collect();
        let im: Vec<f64> = v.iter().map(|z| z.im).collect();
        let (pr, pi) = (pack(&re), pack(&im));
        let x = CMat::from_rows(n, 2, pr.iter().zip(&pi).flat_map(|(a, b)| [*a, *b]).collect());
        let mut out = CMat::zeros(n, 2);
        self.q.apply(&x, &mut out);
        stiefel::sub_block_diag_mul(&mut out, lambda, &x);
        let (sr, si) = (unpack(&out.column(0)), unpack(&out.column(1)));
        sr.iter().zip(&si).map(|(a, b)| c64::new(*a, *b)).collect()
    }
    /// An eigenvector $v \in \mathbb{C}^{2n}$ of the real $S$ is $e^{\mathrm i\phi}u$ with $u$ real
    /// (or, for a multiple eigenvalue, has real and imaginary parts in the eigenspace): the real
    /// vector $\Re(e^{-\mathrm i\phi}v)$, $\phi = \tfrac12\arg\sum_k v_k^2$, has norm at least
    /// $1/\sqrt2$; normalized and packed.
    fn to_column(&self, v: Vec<c64>) -> Vec<c64> {
        let s: c64 = v.iter().map(|z| z * z).sum();
        let phase = c64::from_polar(1.0, -0.5 * s.arg());
        let mut w: Vec<f64> = v.iter().map(|z| (z * phase).re).collect();
        let norm = w.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm > 0.0 {
            w.iter_mut().for_each(|x| *x /= norm);
        }
        pack(&w)
    }
}

/// Verifies $S = \tilde Q - \Lambda$ for the multipliers `lambda` of an iterate $Y$.
/// `start` seeds the eigenvector search (e.g. a column of $Y$); `aug` is reused for every shift.
///
/// # Errors
/// [`Error::Numerical`] when no shift makes $S + \sigma I$ factor (data beyond double precision).
pub fn verify(
    q: &DataMatrix,
    aug: &mut Augmented,
    lambda: &[f64],
    start: &[c64],
    opts: &VerifyOptions,
) -> Result<Verification> {
    verify_schur(&mut ComplexSchur { q, aug }, lambda, start, opts)
}

/// The verification of the module documentation for any [`ShiftedSchur`] operator:
/// Cholesky test at $\eta$, geometric bisection when it fails, shift-invert Lanczos.
/// `start` (length `op.dim()`) seeds the eigenvector search.
///
/// # Errors
/// [`Error::Numerical`] when no shift makes $S + \sigma I$ factor (data beyond double precision).
pub fn verify_schur(
    op: &mut dyn ShiftedSchur,
    lambda: &[f64],
    start: &[c64],
    opts: &VerifyOptions,
) -> Result<Verification> {
    let eta = opts.eta;
    let mut factorizations = 1;
    let psd = op.factor(lambda, eta).is_ok();
    if opts.decide_only {
        return Ok(Verification {
            psd,
            eta,
            lambda_min: f64::NAN,
            lambda_min_lower_bound: if psd { -eta } else { f64::NEG_INFINITY },
            residual: f64::NAN,
            eigenvector: Vec::new(),
            factorizations,
            lanczos_iterations: 0,
            halted: None,
        });
    }
    let sigma = if psd {
        eta
    } else {
        // S + hi I = Q + (hi I - Lambda) >= Q + eta I > 0.
        let mut hi = op.multiplier_max(lambda) + eta;
        let mut lo = eta;
        let mut hi_factored = false;
        while hi / lo > 1.25 && factorizations < 64 {
            if let Some(why) = opts.halt.poll() {
                return Ok(Verification { factorizations, ..Verification::skipped(eta, why) });
            }
            let mid = (hi * lo).sqrt();
            factorizations += 1;
            if op.factor(lambda, mid).is_ok() {
                hi = mid;
                hi_factored = true;
            } else {
                lo = mid;
                hi_factored = false;
            }
        }
        while !hi_factored {
            factorizations += 1;
            if op.factor(lambda, hi).is_ok() {
                hi_factored = true;
            } else {
                // Only reachable through round-off in Q + eta I itself: widen.
                hi *= 2.0;
                if factorizations > 200 || !hi.is_finite() {
                    return Err(Error::Numerical(
                        "no shift sigma makes S + sigma I numerically positive definite: \
                         the data are beyond double precision"
                            .into(),
                    ));
                }
            }
        }
        hi
    };
    let (lambda_min, residual, eigenvector, iters) = shift_invert_lanczos(op, lambda, start, opts);
    // Tighten the proven bound: when lambda_min is far above -sigma, smaller shifts also factor.
    let mut proven = sigma;
    if psd {
        for _ in 0..opts.tightening_steps {
            let trial = proven * 1e-3;
            // Never below the scale of the factorization's backward error.
            let floor = opts.min_shift.max(1e3 * f64::EPSILON * op.scale());
            if trial < floor || trial < 10.0 * (-lambda_min).max(0.0) {
                break;
            }
            factorizations += 1;
            if op.factor(lambda, trial).is_err() {
                break;
            }
            proven = trial;
        }
    }
    Ok(Verification {
        psd,
        eta,
        lambda_min,
        lambda_min_lower_bound: -proven,
        residual,
        eigenvector: op.to_column(eigenvector),
        factorizations,
        lanczos_iterations: iters,
        halted: None,
    })
}

/// Lanczos with full reorthogonalization on $T = (S + \sigma I)^{-1}$ (`aug` holds the
/// factorization at some $\sigma$ with $S + \sigma I \succ 0$), returning $(\lambda, \|Sv - \lambda v\|, v, \text{iterations})$ for the largest
/// eigenvalue of $T$, i.e. the smallest of $S$.
fn shift_invert_lanczos(
    op: &mut dyn ShiftedSchur,
    lambda: &[f64],
    start: &[c64],
    opts: &VerifyOptions,
) -> (f64, f64, Vec<c64>, usize) {
    let n = op.dim();
    let kmax = opts.lanczos_max_basis.min(n).max(1);
    // Deterministic start: the given vector plus a small deterministic perturbation so that it
    // is not orthogonal to the wanted eigenvector.
    let mut v0: Vec<c64> = start
        .iter()
        .enumerate()
        .map(|(i, z)| *z + crate::linalg::jitter(i) * 1e-3)
        .collect();
    normalize(&mut v0);
    let mut total = 0;
    let mut best = (f64::INFINITY, f64::INFINITY, v0.clone());
    for _restart in 0..=opts.lanczos_max_restarts {
        let mut basis: Vec<Vec<c64>> = vec![v0.clone()];
        let mut alpha: Vec<f64> = Vec::new();
        let mut beta: Vec<f64> = Vec::new();
        let mut ritz = (0.0, vec![1.0]);
        let mut converged = false;
        for k in 0..kmax {
            total += 1;
            let mut w = op.solve(&basis[k]);
            let a = dot(&basis[k], &w).re;
            alpha.push(a);
            // full reorthogonalization (twice is enough)
            for _ in 0..2 {
                for b in &basis {
                    let c = dot(b, &w);
                    for (wi, bi) in w.iter_mut().zip(b) {
                        *wi -= bi * c;
                    }
                }
            }
            let bnorm = norm(&w);
            ritz = top_ritz(&alpha, &beta);
            // Ritz residual of T: |beta_k s_k| relative to the Ritz value; the eigenvalue error
            // is about its square over the gap, so this is ample for lambda_min.
            converged = (bnorm * ritz.1.last().copied().unwrap_or(0.0)).abs()
                <= opts.lanczos_tolerance * ritz.0.abs()
                || bnorm <= 1e-300;
            if converged || k + 1 == kmax {
                break;
            }
            beta.push(bnorm);
            for wi in &mut w {
                *wi /= bnorm;
            }
            basis.push(w);
        }
        // Ritz vector
        let mut v = vec![c64::new(0.0, 0.0); n];
        for (b, &s) in basis.iter().zip(&ritz.1) {
            for (vi, bi) in v.iter_mut().zip(b) {
                *vi += bi * s;
            }
        }
        normalize(&mut v);
        let (rq, res) = rayleigh_of(op, lambda, &v);
        if res < best.1 || rq < best.0 - best.1 {
            best = (rq, res, v.clone());
        }
        if converged {
            return (rq, res, v, total);
        }
        v0 = v;
    }
    (best.0, best.1, best.2, total)
}

/// Rayleigh quotient $v^H S v$ (unit $v$) and residual $\|Sv - (v^HSv) v\|$.
pub fn rayleigh(q: &DataMatrix, lambda: &[f64], v: &[c64]) -> (f64, f64) {
    let vm = CMat::from_column(v.to_vec());
    let mut sv = CMat::zeros(v.len(), 1);
    apply_s_accurate(q, lambda, &vm, &mut sv);
    quotient(v, sv.as_slice())
}

/// Rayleigh quotient and residual for any [`ShiftedSchur`] operator.
pub fn rayleigh_of(op: &dyn ShiftedSchur, lambda: &[f64], v: &[c64]) -> (f64, f64) {
    quotient(v, &op.apply_s(lambda, v))
}

/// $(v^H s, \|s - (v^Hs)v\|)$ for $s = Sv$.
fn quotient(v: &[c64], sv: &[c64]) -> (f64, f64) {
    let rq = dot(v, sv).re;
    let res = sv.iter().zip(v).map(|(s, x)| (s - x * rq).norm_sqr()).sum::<f64>().sqrt();
    (rq, res)
}

/// Largest eigenpair of the symmetric tridiagonal matrix with diagonal `alpha` and
/// off-diagonal `beta`: (eigenvalue, eigenvector).
fn top_ritz(alpha: &[f64], beta: &[f64]) -> (f64, Vec<f64>) {
    let k = alpha.len();
    let t = faer::Mat::<f64>::from_fn(k, k, |i, j| {
        if i == j {
            alpha[i]
        } else if i == j + 1 {
            beta[j]
        } else if j == i + 1 {
            beta[i]
        } else {
            0.0
        }
    });
    match crate::linalg::small_self_adjoint_eigen(t.as_ref()) {
        Some((s, u)) => {
            let top = k - 1;
            (s[top], (0..k).map(|i| u[(i, top)]).collect())
        }
        None => (alpha[0], {
            let mut e = vec![0.0; k];
            e[0] = 1.0;
            e
        }),
    }
}

fn dot(a: &[c64], b: &[c64]) -> c64 {
    a.iter().zip(b).map(|(x, y)| x.conj() * y).sum()
}

fn norm(a: &[c64]) -> f64 {
    a.iter().map(|z| z.norm_sqr()).sum::<f64>().sqrt()
}

fn normalize(a: &mut [c64]) {
    let s = norm(a);
    if s > 0.0 {
        for z in a {
            *z /= s;
        }
    }
}
