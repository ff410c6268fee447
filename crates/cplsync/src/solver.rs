//! Algorithm 3 (CPL-Sync) end to end: data matrix, chordal initialization, staircase,
//! verification, rounding and translations, with the certificate and a report.

use std::sync::{Arc, OnceLock};
use std::time::Instant;

pub use crate::base::Callback;
use crate::base::{Halt, HaltCheck};
use crate::error::{Error, Result};
use crate::relaxation::factors::Factorizations;
use crate::model::graph::{Pose, PoseGraph};
use crate::robust::Robust;
use crate::relaxation::chordal::{chordal_rotations, chordal_rotations_of_edges, chordal_rotations_with, linear_rotations};
use crate::linalg::CMat;
use crate::relaxation::optimizer::{trust_region, TrustRegionOptions};
use crate::model::ordering::OrderingChoice;
use crate::base::c64;
use crate::model::problem::{data_scale, Augmented, AugmentedPattern, DataMatrix};
use crate::model::reduce::{Coarse, Core};
use crate::model::real_problem::{RealAugmented, RealDataMatrix};
use crate::relaxation::sdp::{ComplexSdp, RealSdp, Sdp};
pub use crate::relaxation::Relaxation;
use crate::relaxation::rounding;
use crate::relaxation::staircase::{Level, Progress, StaircaseOptions};
use crate::relaxation::tangent::{TangentPattern, TangentPreconditioner};

/// The preconditioner of a first staircase level of rank 1.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rank1Preconditioner {
    /// [`Self::Tangent`] from [`TANGENT_MIN_POSES`] poses, [`Self::Complex`] below. The default.
    #[default]
    Auto,
    /// $\tfrac12\Re(D_0^H(\tilde Q+\delta I)D_0)^{-1}$ in tangent coordinates, factored at the
    /// chordal rotations $x_0$ (module [`crate::relaxation::tangent`]): Hessians of about half the condition
    /// number, for one real factorization of size $3n$ instead of the complex one of size $2n$.
    Tangent,
    /// $\tfrac12\operatorname{proj}(\tilde Q+\delta I)^{-1}$, as at higher ranks.
    Complex,
}

/// From this many poses [`Rank1Preconditioner::Auto`] uses the tangent preconditioner. Below,
/// its extra factorization costs more than its saved iterations (CPU seconds, one thread,
/// tangent vs complex: Cities of 1000/2000/3000/5000 poses 0.0107/0.0214/0.0304/0.0549 vs
/// 0.0093/0.0181/0.0295/0.0615; CSAIL 0.0071 vs 0.0059, M3500 0.0354 vs 0.0421, manhattan
/// 0.0348 vs 0.0286; tCG iterations drop on every graph, e.g. M3500 34 -> 14, city10000 35 -> 6).
pub const TANGENT_MIN_POSES: usize = 4000;

/// Default of [`Options::tangent_refactor_poses`]. Measured on simulated Cities, whole solve,
/// CPU s, one thread, without / with the refactorization (interleaved, medians of 2-3):
/// $10^5$ poses 2.77 / 2.72, with 1000 landmarks 3.48 / 3.32; $4\cdot10^5$ 17.39 / 17.14,
/// with 4000 landmarks 20.59 / 18.36; $10^6$ 50.7 / 49.3, with $10^4$ landmarks 59.0 / 57.4.
/// Below, it loses: $3\cdot10^4$ poses with 300 landmarks, optimize 0.21 -> 0.33 s for
/// 13 -> 6 tCG; city10000 0.22 -> 0.30 s whole solve.
pub const TANGENT_REFACTOR_POSES: usize = 100_000;

/// The objective [`crate::solve`] minimizes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    /// The isotropic model of the CPL-Sync and SE-Sync papers ([`OBJECTIVE_MODEL`]), solved to
    /// a certified global optimum. The default: published optima reproduce.
    #[default]
    Isotropic,
    /// The file's own chi-square with the full information matrices (module
    /// [`crate::model::chi2`]): a certified isotropic minorant's optimum refined on $\chi^2$,
    /// with a certified lower bound and gap (module [`crate::objective`]).
    Chi2,
}

/// Solver options. Every tolerance is relative to the problem's scale, so that scaling all
/// weights by a constant changes nothing.
#[derive(Clone, Debug)]
pub struct Options {
    /// The objective ([`crate::solve`] dispatches on it; [`solve`] of this module solves the
    /// isotropic model only). Default [`Objective::Isotropic`].
    pub objective: Objective,
    /// Least squares, or truncated least squares against wrong loop closures
    /// ([`crate::robust`]; [`crate::solve`] dispatches on it, [`solve`] of this module refuses
    /// it). Default [`Robust::None`].
    pub robust: Robust,
    /// The relaxation solved. Default [`Relaxation::Complex`]. Both give the same kind of
    /// [`Report`]; for [`Relaxation::Matrix`], `lower_bound` is the real SDP's value and
    /// `dual_bound` $= \operatorname{tr}\Lambda + 2n\min(\underline\lambda, 0)$. ([`crate::certify()`]
    /// always uses the complex relaxation, the tighter one.)
    pub relaxation: Relaxation,
    /// First rank of the staircase, $r_0$. Default 1 (the problem (QP) itself; for
    /// [`Relaxation::Matrix`] the staircase starts at its smallest rank, 2). The paper starts
    /// at 2 from $[x_0, 0]$, but from such a point every trust-region iterate keeps a zero
    /// second column (the gradient, every tCG direction and the retraction preserve it), so
    /// rank 2 would retrace rank 1 at twice the cost per iteration; a saddle escape from rank 1
    /// reaches rank 2 as the paper's staircase would. A first rank above the smallest starts
    /// from $[x_0, 0]$ perturbed in its zero columns. Ranks above $n + 1$ ($2n + 1$ for the
    /// matrix relaxation) are clamped to it.
    pub initial_rank: usize,
    /// Highest rank tried before giving up on a certificate (clamped as `initial_rank`; a rank
    /// whose iterate would exceed [`crate::relaxation::staircase::MAX_FACTOR_ENTRIES`] entries
    /// is an error). Default 10.
    pub max_rank: usize,
    /// Relative gradient tolerance $\epsilon_g$ of each trust-region solve: stop when
    /// $\|\operatorname{grad}F(Y)\|_F \le \max(\epsilon_g\, F(Y)/\sqrt n,\ 100\varepsilon\, s\sqrt n)$
    /// at the current iterate (about the relative residual of the first-order condition
    /// $SY = 0$, floored at the round-off level of the gradient). Default `1e-7`.
    pub gradient_tolerance: f64,
    /// Relative certificate tolerance $\epsilon_\eta$: the solution is certified when
    /// $\lambda_{\min}(S) \ge -\eta$ with $\eta = \max(\epsilon_\eta F/n,\ \epsilon_{\text{floor}}\, s)$,
    /// $s$ the largest diagonal entry of the data. Then the relative suboptimality bound is
    /// about $\epsilon_\eta$. Default `1e-7`.
    pub eta_relative: f64,
    /// $\epsilon_{\text{floor}}$ above, so that noise-free problems ($F = 0$) can be certified
    /// above round-off. Default `1e-13`.
    pub eta_floor: f64,
    /// The rounded solution counts as the relaxation's optimum when
    /// $f(\hat x) - f_{\text{SDP}} \le \epsilon_{\text{gap}} f(\hat x) + n\eta$. Default `1e-6`
    /// (the paper's exact-recovery criterion).
    pub gap_tolerance: f64,
    /// A certificate is only claimed when it proves the returned poses within this fraction of
    /// the optimum: `suboptimality_bound` $\le \epsilon_{\text{bound}} f + 10^3\varepsilon\, n s$
    /// ($s$ the data scale: the round-off level of the test, so that noise-free problems
    /// certify). Rejects certificates whose bound is large compared with $f$ (when $n\eta$ sits at
    /// its round-off floor). Known limitation: when $f$ itself is below that round-off level (huge
    /// and tiny weights mixed), the certificate is valid but can be vacuous; read
    /// `suboptimality_bound`. Default `1e-4`.
    pub max_relative_bound: f64,
    /// Shift $\delta$ of the preconditioner $(\tilde Q + \delta I)^{-1}$, relative to the mean
    /// diagonal of the data. Default `1e-7`. The shift only has to keep $\tilde Q + \delta I$
    /// positive definite, but modes of the Hessian below $\delta$ are not preconditioned: on one
    /// long loop (soft modes of curvature $\sim\kappa(2\pi/n)^2$) 1e-5 cost 383 tCG iterations
    /// where 1e-7 needs 25 (a $3\cdot10^4$-pose cycle), while Cities and the bundled datasets
    /// need about the same either way (tCG, 1e-5 / 1e-7: $10^6$-pose City 52 / 48, $10^5$ 17 /
    /// 17, city10000 35 / 35, M3500 35 / 37, kitti_05 9 / 7, CSAIL 6 / 5; session 4 measured
    /// 1e-4 to 1e-8 on more Cities). Raised tenfold (up to four times) when the factorization
    /// fails.
    pub preconditioner_shift: f64,
    /// Preconditioner of the first level when it has rank 1 (higher ranks always use
    /// $\tfrac12\operatorname{proj}(\tilde Q+\delta I)^{-1}$). Default
    /// [`Rank1Preconditioner::Auto`].
    pub rank1_preconditioner: Rank1Preconditioner,
    /// From this many poses the tangent preconditioner, factored at the starting rotations
    /// without the multiplier term, is factored once more at the first accepted iterate
    /// *with* it: the exact Riemannian Hessian there
    /// ([`TangentPreconditioner::refactor_pending`]). About halves the tCG iterations
    /// (Cities of $2\cdot10^5$ poses: 19 -> 8, with 2000 landmarks 33 -> 15), which outweighs
    /// one more factorization only on large graphs. Not after a given start
    /// ([`crate::solve_from`], warm incremental updates). Default [`TANGENT_REFACTOR_POSES`];
    /// `usize::MAX` never.
    pub tangent_refactor_poses: usize,
    /// Above this many nonzeros of the augmented matrix's Cholesky factor, the preconditioner
    /// and the certificate share one factor storage (module [`crate::relaxation::factors`]): half the
    /// memory, at the price of refactoring the preconditioner after a verification that is not
    /// the last. Default $2^{24}$ (268 MB of complex entries; reached near $2\cdot10^5$ City
    /// poses). 0 always shares; `usize::MAX` never does.
    pub shared_factor_nnz: usize,
    /// Fill-reducing ordering of the sparse factorizations. Default
    /// [`OrderingChoice::Auto`]: METIS nested dissection from 50 000 poses, AMD below.
    pub ordering: OrderingChoice,
    /// Threads for the sparse factorizations and solves; `None` = all cores. Results agree
    /// with one thread up to round-off, and are bitwise reproducible for a fixed count.
    /// Default `None`.
    pub threads: Option<usize>,
    /// Maximum trust-region iterations per rank. Default 500.
    pub max_iterations: usize,
    /// Maximum tCG iterations per trust-region iteration. Default 1000.
    pub max_inner_iterations: usize,
    /// Start graphs made of long chains (one long loop, a trajectory with few loop closures)
    /// from the optimum of their coarse graph (chains contracted to composed measurements,
    /// [`crate::model::reduce::Coarse`]) instead of the chordal rotations, which can be far
    /// from the optimum there (a landmark graph's odometry chains too, their observations
    /// moved to the junctions, instead of the linear relaxation's rotations). Only the
    /// starting point changes. Used from
    /// [`COARSE_MIN_POSES`] poses when the coarse graph is at least eight times smaller.
    /// Default `true`.
    pub coarse_start: bool,
    /// Solve the graph's 2-core and place the poses of its trees (dangling branches) by
    /// composition, which is exact ([`crate::model::reduce::Core`]), when at least
    /// [`MIN_PRUNED`] poses can be pruned or the graph is a tree. Default `true`; off, the
    /// whole graph goes through the staircase (as [`replay_staircase`] runs it).
    pub prune_trees: bool,
    /// After each staircase level, return the freed memory to the operating system before the
    /// verification allocates its factor ([`crate::linalg::release_free_memory`]): a lower peak
    /// on large solves. Solves that repeat in one process ([`crate::Incremental`]) turn it
    /// off: the pages would only be faulted in again. Default `true`.
    pub release_memory: bool,
    /// Measurements the optimizer's preconditioner leaves out, by the pose ids they join
    /// (smaller id first; every edge between such a pair): the preconditioner factors the
    /// problem without them, which is cheaper when they are light edges that cause most of the
    /// fill (GNC's early steps, where every loop closure, outliers included, carries a tiny
    /// weight: [`crate::objective::tls`]). The problem, its optimum and its certificate are
    /// unchanged; ignored when the rest does not connect every pose, and by the matrix
    /// relaxation. The report's `factor_nnz` is then the lighter factor's. Default `None`.
    pub preconditioner_omits: Option<std::sync::Arc<std::collections::HashSet<(u64, u64)>>>,
    /// Only decide whether $S + \eta I \succ 0$: one factorization per staircase level (below
    /// the last rank a failed test climbs from a fixed perturbation instead of along
    /// $\lambda_{\min}$'s eigenvector: [`StaircaseOptions::decide_only`]); no estimate of
    /// $\lambda_{\min}$ (reported NaN; the lower bound is
    /// $-\eta$ when certified and $-\infty$, so only $f^* \ge 0$, when not), no bisection for it
    /// and no pinned certificate. The certificate itself is the same test. For callers that
    /// need only the yes/no of many intermediate solves (GNC's weighted steps and trials,
    /// [`crate::objective::tls`]). Default `false`.
    pub decide_only: bool,
    /// Wall-clock budget in seconds for [`solve`], counted from its start. When it runs out
    /// (polled between iterations, tCG steps and factorizations), the solver stops
    /// optimizing, skips the verification it has not done, and returns the best poses so far
    /// with an uncertified report (`halted: time_limit`; the only lower bound then is
    /// $f^* \ge 0$). Default `None` (no limit).
    pub time_limit: Option<f64>,
    /// Polled as often as the time limit: returning `true` aborts [`solve`] with
    /// [`Error::Interrupted`] (Python's Ctrl-C). Set with [`Options::with_interrupt`].
    /// Default `None`.
    pub interrupt: Option<Callback<dyn Fn() -> bool + Send + Sync>>,
    /// Receives every trust-region iteration and staircase level as it ends (the CLI's
    /// `-v` streams them). Set with [`Options::with_progress`]. Default `None`.
    pub progress: Option<Callback<dyn Fn(&Progress) + Send + Sync>>,
}

/// The objective every report certifies, for the summaries and the JSON reports: the
/// isotropic model of the CPL-Sync and SE-Sync papers, not g2o's full-information $\chi^2$.
pub const OBJECTIVE_MODEL: &str = "isotropic model of the CPL-Sync/SE-Sync papers: \
    f = sum_e kappa_e |x_i x_ij - x_j|^2 + tau_e |rho_j - rho_i - x_i rho_ij|^2 with \
    kappa_e = 2 I33, tau_e = 2 / tr(I_xy^-1) (cross terms and anisotropy dropped; \
    not the file's chi-square), plus nu |l_k - rho_i - x_i l_ik|^2 per landmark observation \
    and per prior (measured from the world pose at the identity), nu = 2 / tr(I^-1)";

impl Default for Options {
    fn default() -> Self {
        Options {
            objective: Objective::Isotropic,
            robust: Robust::None,
            relaxation: Relaxation::Complex,
            initial_rank: 1,
            max_rank: 10,
            gradient_tolerance: 1e-7,
            eta_relative: 1e-7,
            eta_floor: 1e-13,
            gap_tolerance: 1e-6,
            max_relative_bound: 1e-4,
            preconditioner_shift: 1e-7,
            rank1_preconditioner: Rank1Preconditioner::Auto,
            tangent_refactor_poses: TANGENT_REFACTOR_POSES,
            shared_factor_nnz: 1 << 24,
            ordering: OrderingChoice::Auto,
            threads: None,
            max_iterations: 500,
            max_inner_iterations: 1000,
            coarse_start: true,
            prune_trees: true,
            release_memory: true,
            preconditioner_omits: None,
            decide_only: false,
            time_limit: None,
            interrupt: None,
            progress: None,
        }
    }
}

impl Options {
    /// These options with an interrupt check ([`Options::interrupt`]).
    pub fn with_interrupt(mut self, f: impl Fn() -> bool + Send + Sync + 'static) -> Self {
        self.interrupt = Some(Callback(Arc::new(f)));
        self
    }

    /// These options with a progress sink ([`Options::progress`]).
    pub fn with_progress(mut self, f: impl Fn(&Progress) + Send + Sync + 'static) -> Self {
        self.progress = Some(Callback(Arc::new(f)));
        self
    }

    /// The staircase's share of these options (what [`solve`] runs Algorithm 1 with), with the
    /// interrupt check but no time limit (see [`Options::staircase_options_from`]).
    pub fn staircase_options(&self) -> StaircaseOptions {
        self.staircase_options_with(self.halt_check(None))
    }

    /// The check that long computations outside [`solve`] poll ([`crate::certify()`]):
    /// [`Options::interrupt`] only (the time limit is [`solve`]'s).
    pub fn interrupt_check(&self) -> HaltCheck {
        self.halt_check(None)
    }

    /// [`Options::staircase_options`] with the time limit counted from `start`.
    pub fn staircase_options_from(&self, start: Instant) -> StaircaseOptions {
        self.staircase_options_with(self.halt_check(Some(start)))
    }

    fn staircase_options_with(&self, halt: HaltCheck) -> StaircaseOptions {
        StaircaseOptions {
            initial_rank: self.initial_rank,
            max_rank: self.max_rank,
            gradient_tolerance: self.gradient_tolerance,
            eta_relative: self.eta_relative,
            eta_floor: self.eta_floor,
            trust_region: TrustRegionOptions {
                max_iterations: self.max_iterations,
                max_inner_iterations: self.max_inner_iterations,
                halt,
                ..Default::default()
            },
            progress: self.progress.clone(),
            decide_only: self.decide_only,
            release_memory: self.release_memory,
        }
    }

    /// The check polled by the solver: [`Halt::Interrupted`] once [`Options::interrupt`]
    /// returned true, [`Halt::TimeLimit`] once [`Options::time_limit`] seconds have passed
    /// since `start` (no limit without a start). The first answer is latched, so that every
    /// later poll sees the same reason.
    pub(crate) fn halt_check(&self, start: Option<Instant>) -> HaltCheck {
        let deadline = start.zip(self.time_limit).map(|(t, limit)| (t, limit));
        let interrupt = self.interrupt.clone();
        if deadline.is_none() && interrupt.is_none() {
            return HaltCheck::default();
        }
        let latched = Arc::new(OnceLock::new());
        HaltCheck::new(move || {
            if let Some(h) = latched.get() {
                return Some(*h);
            }
            let halt = if interrupt.as_ref().is_some_and(|f| (f.0)()) {
                Halt::Interrupted
            } else if deadline.is_some_and(|(t, limit)| t.elapsed().as_secs_f64() >= limit) {
                Halt::TimeLimit
            } else {
                return None;
            };
            Some(*latched.get_or_init(|| halt))
        })
    }

    /// Checks every option against its documented range.
    pub fn check(&self) -> Result<()> {
        let bad = |what: &str| Err(Error::InvalidOptions(what.to_string()));
        if self.initial_rank < 1 {
            return bad("initial_rank must be at least 1");
        }
        if self.max_rank < self.initial_rank {
            return bad("max_rank must be at least initial_rank");
        }
        for (name, v) in [
            ("gradient_tolerance", self.gradient_tolerance),
            ("eta_relative", self.eta_relative),
            ("eta_floor", self.eta_floor),
            ("gap_tolerance", self.gap_tolerance),
            ("max_relative_bound", self.max_relative_bound),
            ("preconditioner_shift", self.preconditioner_shift),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::InvalidOptions(format!("{name} must be finite and positive (got {v})")));
            }
        }
        if self.max_iterations == 0 || self.max_inner_iterations == 0 {
            return bad("iteration limits must be positive");
        }
        if self.threads == Some(0) {
            return bad("threads must be positive");
        }
        if let Some(limit) = self.time_limit {
            if !(limit >= 0.0) {
                return Err(Error::InvalidOptions(format!("time_limit must be non-negative (got {limit})")));
            }
        }
        Ok(())
    }
}

/// Seconds spent per phase.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Timings {
    /// Reading and parsing the input (filled by the caller that read it; 0 otherwise).
    pub read: f64,
    /// Assembling the data matrix and the factorizations.
    pub build: f64,
    /// Chordal initialization.
    pub init: f64,
    /// Trust-region solves and saddle escapes.
    pub optimize: f64,
    /// Certificate checks.
    pub verify: f64,
    /// Rounding, refinement of a non-tight rounding, and translations.
    pub round: f64,
    /// Everything (including `read`).
    pub total: f64,
}

/// The certificate and bounds of a solution. All objective values use the convention of
/// REFERENCE.tsv (module [`crate::model::graph`]).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    /// The relaxation solved.
    pub relaxation: Relaxation,
    /// Poses $n$.
    pub n: usize,
    /// Measurements $m$ (pose-to-pose edges; landmark observations and priors are counted
    /// in `observations` and `priors`).
    pub m: usize,
    /// Landmarks $K$.
    pub landmarks: usize,
    /// Landmark observations.
    pub observations: usize,
    /// Priors (pose and position priors).
    pub priors: usize,
    /// Whether the poses are in the world frame (the graph has priors, which fix the gauge);
    /// else they are in the gauge of the fixed (or first) pose.
    pub world_frame: bool,
    /// $f(\hat x, \hat\rho)$ of the returned poses (and landmarks).
    pub objective: f64,
    /// $f$ of the rounded staircase solution (Algorithm 2) before any refinement: equal to
    /// `objective` (up to round-off) unless `polished`.
    pub rounded_objective: f64,
    /// $f_{\text{SDP}} = \operatorname{tr}(\tilde Q YY^H)$ of the final staircase iterate: the
    /// optimum's lower bound once certified, up to $n\eta$ (`dual_bound` is the rigorous one).
    pub lower_bound: f64,
    /// $\max(\operatorname{tr}(\Lambda) + n\min(\underline\lambda, 0),\ 0)$ with $\underline\lambda$ the
    /// proven lower bound on $\lambda_{\min}(S)$: a lower bound on the optimum that holds for
    /// any iterate, certified or not ($f^* \ge 0$ because $f$ is a sum of squares).
    pub dual_bound: f64,
    /// `objective - dual_bound` $\ge f(\hat x) - f^*$.
    pub suboptimality_bound: f64,
    /// `suboptimality_bound / objective` (0 when the bound is 0). Meaningless when the
    /// objective is at or below `round_off_level`: read `suboptimality_bound` then.
    pub relative_suboptimality_bound: f64,
    /// $10^3\varepsilon\, n s$ ($s$ the largest diagonal entry of the data): the scale below
    /// which the certificate cannot resolve objective values. An objective at or below it (a
    /// tree, a noise-free graph) is optimal up to round-off; its relative bound is undefined.
    pub round_off_level: f64,
    /// $\lambda_{\min}(S)$ (estimate: Rayleigh quotient of the computed eigenvector).
    pub lambda_min: f64,
    /// Proven lower bound on $\lambda_{\min}(S)$ (from a successful Cholesky factorization).
    pub lambda_min_lower_bound: f64,
    /// Residual $\|Sv - \lambda v\|$ of the eigenpair.
    pub lambda_min_residual: f64,
    /// The tolerance $\eta$.
    pub eta: f64,
    /// True iff $S \succeq -\eta I$ was proven, the rounded solution attains the relaxation's
    /// value (within `gap_tolerance`), and the resulting `suboptimality_bound` is within
    /// `max_relative_bound`: the returned poses are globally optimal up to `suboptimality_bound`.
    pub certified: bool,
    /// Final rank of the staircase.
    pub rank: usize,
    /// Trust-region iterations, all levels.
    pub iterations: usize,
    /// tCG iterations, all levels.
    pub inner_iterations: usize,
    /// Norm of the Riemannian gradient at the final iterate.
    pub gradient_norm: f64,
    /// Cholesky factorizations in verification.
    pub verify_factorizations: usize,
    /// Shift-invert Lanczos iterations of the final verification.
    pub lanczos_iterations: usize,
    /// Whether the rounded solution was refined at rank 1 (done when the relaxation was not
    /// tight, so that the returned poses are at least a local optimum).
    pub polished: bool,
    /// Nonzeros of the augmented Cholesky factor.
    pub factor_nnz: usize,
    /// Whether the preconditioner and the certificate shared one factor storage
    /// ([`Options::shared_factor_nnz`]).
    pub factor_shared: bool,
    /// Refactorizations of the preconditioner caused by that sharing.
    pub preconditioner_refactorizations: usize,
    /// Whether the first level (rank 1) was preconditioned in tangent coordinates
    /// ([`Options::rank1_preconditioner`], module [`crate::relaxation::tangent`]).
    pub tangent_preconditioner: bool,
    /// Whether that preconditioner was dropped during the first level because an inner solve
    /// stalled with it ([`crate::relaxation::cost::TANGENT_STALL`]).
    pub tangent_abandoned: bool,
    /// Whether it was refactored at the first accepted iterate with the multipliers there
    /// ([`Options::tangent_refactor_poses`]).
    pub tangent_refactored: bool,
    /// Where the starting rotations came from (`None` for a tree, which needs none).
    pub start: Option<Start>,
    /// `time_limit` when [`Options::time_limit`] stopped the solve early (the poses are then
    /// the best iterate's rounding, not certified, and `dual_bound` is only $f^* \ge 0$ unless
    /// an earlier level's test proved more); `None` otherwise.
    pub halted: Option<Halt>,
    /// Threads used ([`effective_threads`]).
    pub threads: usize,
    /// Poses of the graph's trees (dangling branches), pruned before solving and placed by
    /// composition, which is exact (module [`crate::model::reduce`]): `n - pruned` poses were
    /// solved, and every other field but `n`, `m`, the objective and the bounds describes
    /// that core.
    pub pruned: usize,
    /// The pinned certificate of the returned rotations ([`crate::relaxation::pinned`]), run
    /// when the plain test failed while $\lambda_{\min}(S) \ge -\eta$ (round-off along long loops);
    /// `dual_bound` is the larger of the two bounds.
    pub pinned: Option<crate::relaxation::pinned::PinnedCertificate>,
    /// The objective certified: [`OBJECTIVE_MODEL`], or for [`Objective::Chi2`] the
    /// minorant's ([`crate::objective::MINORANT_MODEL`]).
    pub objective_model: &'static str,
    /// g2o's chi-square $\sum_e e^\top I_e e$ of the returned poses with the file's full
    /// information matrices (module [`crate::model::chi2`]), for comparisons with other tools.
    pub chi2: f64,
    /// For [`Objective::Chi2`]: the certified lower bound on the chi-square minimum and the gap
    /// of the returned poses. Then the returned poses are the refined ones, while `objective`,
    /// the bounds and the certificate above are the minorant's, at its own optimum.
    pub chi2_gap: Option<crate::model::chi2::Chi2Gap>,
    /// For a robust solve ([`Options::robust`]): labels, weights and the GNC trace; then the
    /// certificate above is that of least squares on the accepted edges.
    pub robust: Option<crate::robust::RobustReport>,
    /// Seconds per phase.
    pub timings: Timings,
    /// One record per staircase level, with per-iteration traces.
    pub levels: Vec<Level>,
}

impl Report {
    /// The report of a tree (a connected graph without loops), whose core is one pose: every
    /// measurement is met exactly by composition, $f^* = 0$, and the only "test" is the
    /// trivial $S = 0$ of the one-pose core. [`solve_pruned`] fills in the objective.
    fn of_tree(graph: &PoseGraph) -> Report {
        Report {
            relaxation: Relaxation::Complex,
            n: graph.n(),
            m: graph.m(),
            landmarks: graph.landmark_count(),
            observations: graph.observations().len(),
            priors: 0,
            world_frame: false,
            objective: 0.0,
            rounded_objective: 0.0,
            lower_bound: 0.0,
            dual_bound: 0.0,
            suboptimality_bound: 0.0,
            relative_suboptimality_bound: 0.0,
            round_off_level: 0.0,
            lambda_min: 0.0,
            lambda_min_lower_bound: 0.0,
            lambda_min_residual: 0.0,
            eta: 0.0,
            certified: true,
            rank: 1,
            iterations: 0,
            inner_iterations: 0,
            gradient_norm: 0.0,
            verify_factorizations: 0,
            lanczos_iterations: 0,
            polished: false,
            factor_nnz: 0,
            factor_shared: false,
            preconditioner_refactorizations: 0,
            tangent_preconditioner: false,
            tangent_abandoned: false,
            tangent_refactored: false,
            start: None,
            halted: None,
            threads: crate::linalg::threads(),
            pruned: 0,
            pinned: None,
            objective_model: OBJECTIVE_MODEL,
            chi2: 0.0,
            chi2_gap: None,
            robust: None,
            timings: Timings::default(),
            levels: Vec::new(),
        }
    }
}

/// A solved pose graph.
#[derive(Clone, Debug)]
pub struct Solution {
    /// Pose ids (as given), aligned with `poses`.
    pub ids: Vec<u64>,
    /// Optimized poses, by internal index (the order of `ids`).
    pub poses: Vec<Pose>,
    /// Landmark ids (as given), aligned with `landmarks`.
    pub landmark_ids: Vec<u64>,
    /// Optimized landmark positions $(x, y)$, by internal landmark index, in the poses' frame.
    pub landmarks: Vec<(f64, f64)>,
    /// Certificate, bounds, timings.
    pub report: Report,
}

impl Solution {
    /// The pose of a user id.
    pub fn pose(&self, id: u64) -> Option<Pose> {
        self.ids.iter().position(|&k| k == id).map(|k| self.poses[k])
    }

    /// The position of a landmark id.
    pub fn landmark(&self, id: u64) -> Option<(f64, f64)> {
        self.landmark_ids.iter().position(|&k| k == id).map(|k| self.landmarks[k])
    }
}

/// The number of cores of this machine (at least 1), read once (the standard library reads
/// cgroup files at every call, about 0.1 ms).
pub fn available_cores() -> usize {
    static CORES: OnceLock<usize> = OnceLock::new();
    *CORES.get_or_init(|| std::thread::available_parallelism().map_or(1, |k| k.get()))
}

/// The thread count [`solve`] uses for [`Options::threads`]: the request clamped to
/// [`available_cores`] (more threads than cores only add contention; a huge request would
/// otherwise start that many threads), all cores by default.
pub fn effective_threads(requested: Option<usize>) -> usize {
    let cores = available_cores();
    requested.unwrap_or(cores).clamp(1, cores)
}

/// Runs `f` with `threads` threads for the sparse kernels: on this thread alone for one, else
/// in a rayon pool of that size, or in the current one when it has that size. A caller that
/// solves many problems in a row (GNC's weighted steps, [`crate::objective::tls`]) runs them
/// all inside one call, so that the pool is started once: a pool per solve cost intel's robust
/// solve 50 % more CPU than one thread (3.55 vs 2.33 s), as every new pool's idle workers spin.
///
/// # Errors
/// [`Error::InvalidOptions`] when the pool cannot be started; else what `f` returns.
pub fn with_threads<R: Send>(threads: usize, f: impl FnOnce() -> Result<R> + Send) -> Result<R> {
    let inside = rayon::current_thread_index().is_some() && rayon::current_num_threads() == threads;
    if threads <= 1 {
        crate::linalg::with_parallelism(1, f)
    } else if inside {
        crate::linalg::with_parallelism(threads, f)
    } else {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| Error::InvalidOptions(format!("cannot start {threads} threads: {e}")))?;
        pool.install(|| crate::linalg::with_parallelism(threads, f))
    }
}

/// Solves `graph` to global optimality when the relaxation is tight, and says how far from
/// optimal the returned poses can be in any case.
///
/// # Errors
/// [`Error::InvalidOptions`] for options out of range, [`Error::InvalidGraph`] for a graph
/// that cannot be solved, [`Error::Interrupted`] when [`Options::interrupt`] asked to stop,
/// [`Error::Numerical`] for data beyond double precision.
pub fn solve(graph: &PoseGraph, options: &Options) -> Result<Solution> {
    solve_with(graph, options, None)
}

/// [`solve`] started from the rotations of `start` (poses by internal index) instead of the
/// chordal initialization: a warm start near the optimum (a re-solve with changed weights)
/// needs few iterations. Only the starting point changes: the certificate is the same test.
///
/// # Errors
/// As [`solve`]; [`Error::InvalidGraph`] when `start` does not have one finite pose per pose.
pub fn solve_from(graph: &PoseGraph, options: &Options, start: &[Pose]) -> Result<Solution> {
    if start.len() != graph.n() || start.iter().any(|p| !p.theta.is_finite()) {
        return Err(Error::InvalidGraph {
            source_name: graph.name().to_string(),
            message: format!("the warm start has {} poses (finite angles) for a graph of {} poses", start.len(), graph.n()),
        });
    }
    let x0: Vec<c64> = start.iter().map(|p| p.rotation()).collect();
    solve_with(graph, options, Some(&x0))
}

fn solve_with(graph: &PoseGraph, options: &Options, x0: Option<&[c64]>) -> Result<Solution> {
    let start = Instant::now();
    options.check()?;
    if options.objective != Objective::Isotropic || options.robust != Robust::None {
        return Err(Error::InvalidOptions(
            "solver::solve solves the isotropic model by least squares; cplsync::solve dispatches on \
             Options::objective and Options::robust"
                .into(),
        ));
    }
    graph.validate()?;
    if graph.has_priors() {
        return solve_in_world(graph, options, x0);
    }
    let threads = effective_threads(options.threads);
    let mut solution = with_threads(threads, || solve_pruned(graph, options, start, x0))?;
    solution.report.threads = threads;
    solution.report.chi2 = crate::model::chi2::chi2_with_landmarks(graph, &solution.poses, &solution.landmarks);
    Ok(solution)
}

/// [`solve_with`] for a graph with priors: the graph with its world pose
/// ([`PoseGraph::with_world`]) solved, the poses moved so that the world pose is the identity
/// (the gauge of [`rounding::gauge`]), and the world pose dropped. The certificate is that of
/// the extended graph, whose optimum is the priors' objective's.
fn solve_in_world(graph: &PoseGraph, options: &Options, x0: Option<&[c64]>) -> Result<Solution> {
    let extended = graph.with_world();
    let x0 = x0.map(|x| {
        let mut x = x.to_vec();
        x.push(c64::new(1.0, 0.0));
        x
    });
    let mut solution = solve_with(&extended, options, x0.as_deref())?;
    let w = extended.world().expect("a world pose");
    debug_assert_eq!(w, graph.n());
    solution.ids.truncate(w);
    solution.poses.truncate(w);
    let report = &mut solution.report;
    report.n = graph.n();
    report.m = graph.m();
    report.observations = graph.observations().len();
    report.priors = graph.pose_priors().len() + graph.position_priors().len();
    report.world_frame = true;
    report.chi2 = crate::model::chi2::chi2_with_landmarks(graph, &solution.poses, &solution.landmarks);
    Ok(solution)
}

/// The chordal initialization as poses (the start of [`solve`] without a coarse start): the
/// chordal rotations (relaxation of Eq. 13 to a linear least-squares problem) with their
/// optimal translations (Eq. 12), in the graph's gauge. For comparisons with local solvers
/// started from the same point.
///
/// # Errors
/// [`Error::InvalidGraph`] for a graph that cannot be solved; [`Error::Numerical`] for data
/// beyond double precision.
pub fn chordal_initialization(graph: &PoseGraph) -> Result<Vec<Pose>> {
    graph.validate()?;
    let graph = &graph.with_world();
    let q = DataMatrix::new(graph)?;
    let (x, _) = start_rotations(graph, &q, Options::default().preconditioner_shift)?;
    let (rho, x) = rounding::poses(graph, &q, &x);
    let mut poses = rounding::to_poses(&rho, &x);
    poses.truncate(graph.world().unwrap_or(graph.n()));
    Ok(poses)
}

/// Solves the graph's 2-core ([`Core`]: its trees pruned, which changes neither $f^*$ nor the
/// other poses' optimum) and places the pruned poses by composition; the core's certificate
/// holds for the whole graph.
fn solve_pruned(graph: &PoseGraph, options: &Options, start: Instant, x0: Option<&[c64]>) -> Result<Solution> {
    let t = Instant::now();
    // A handful of pruned poses does not pay for the core's copy of the graph (200 MB at 10^6
    // poses); a tree always does, and a long dangling chain too (its soft modes slow tCG).
    let worth = |c: &Core| c.graph.n() == 1 || c.pruned() >= MIN_PRUNED;
    // Landmark graphs are solved whole (the 2-core and the coarse graph are of pose graphs).
    let prunable = options.prune_trees && graph.observations().is_empty();
    let Some(core) = prunable.then(|| Core::of(graph)).flatten().filter(|c| worth(c)) else {
        return solve_started(graph, options, start, x0.map(|x| x.to_vec()));
    };
    let prune_seconds = t.elapsed().as_secs_f64();
    let core_x0 = x0.map(|x| {
        let mut v = vec![c64::new(1.0, 0.0); core.graph.n()];
        for (k, c) in core.index.iter().enumerate() {
            if let Some(c) = c {
                v[*c] = x[k];
            }
        }
        v
    });
    let core_solution = if core.graph.n() == 1 { None } else { Some(solve_started(&core.graph, options, start, core_x0)?) };
    let (rho_core, x_core): (Vec<c64>, Vec<c64>) = match &core_solution {
        Some(s) => s.poses.iter().map(|p| (p.translation(), p.rotation())).unzip(),
        None => (vec![c64::new(0.0, 0.0)], vec![c64::new(1.0, 0.0)]),
    };
    let t = Instant::now();
    let (mut rho, mut x) = core.extend(graph, &rho_core, &x_core);
    rounding::gauge(graph, &mut rho, &mut x);
    let objective = rounding::objective(graph, &rho, &x);
    let poses = rounding::to_poses(&rho, &x);
    let place_seconds = t.elapsed().as_secs_f64();
    let mut report = match core_solution {
        Some(s) => s.report,
        None => Report::of_tree(graph),
    };
    // The core's objective, bounds and test stand; the pruned measurements add only the
    // round-off of the compositions to the objective.
    report.rounded_objective += objective - report.objective;
    report.objective = objective;
    report.suboptimality_bound = (objective - report.dual_bound).max(0.0);
    report.relative_suboptimality_bound = relative(report.suboptimality_bound, objective);
    report.round_off_level = report.round_off_level.max(round_off_level(graph.n(), data_scale(graph)));
    report.certified = report.certified
        && meaningful(report.suboptimality_bound, objective, report.round_off_level, options);
    report.n = graph.n();
    report.m = graph.m();
    report.pruned = core.pruned();
    report.timings.build += prune_seconds;
    report.timings.round += place_seconds;
    report.timings.total = start.elapsed().as_secs_f64();
    Ok(Solution { ids: graph.ids().to_vec(), poses, landmark_ids: Vec::new(), landmarks: Vec::new(), report })
}

/// The smallest shift of the tangent preconditioner, relative to the mean diagonal: its factor
/// is single precision (relative rounding $6\cdot10^{-8}$), so a smaller shift than this is lost
/// in the factor's rounding. ($10^6$-pose City: 6 iterations / 48 tCG at $10^{-5}$ against 12 /
/// 61 at $10^{-7}$.)
pub const TANGENT_MIN_SHIFT: f64 = 1e-5;

/// [`Options::prune_trees`] solves the core when at least this many poses can be pruned (or
/// the graph is a tree).
pub const MIN_PRUNED: usize = 64;

/// From this many poses, [`Options::coarse_start`] considers a coarse graph.
pub const COARSE_MIN_POSES: usize = 1000;

/// [`solve_here`] from the coarse start when there is one ([`coarse_start`], whose seconds
/// count as `init`).
fn solve_started(graph: &PoseGraph, options: &Options, start: Instant, given: Option<Vec<c64>>) -> Result<Solution> {
    if given.is_some() {
        return solve_here(graph, options, start, given.map(|x| (x, Start::Given)));
    }
    let t = Instant::now();
    let x0 = coarse_start(graph, options, start)?;
    let coarse_seconds = if x0.is_some() { t.elapsed().as_secs_f64() } else { 0.0 };
    let mut solution = solve_here(graph, options, start, x0.map(|x| (x, Start::Coarse)))?;
    solution.report.timings.init += coarse_seconds;
    Ok(solution)
}

/// The starting rotations from the optimum of the coarse graph of `core` (a 2-core;
/// [`Coarse`]), when [`Options::coarse_start`] is on, the core has at least
/// [`COARSE_MIN_POSES`] poses and its chains shrink it at least eightfold; `None` otherwise
/// (the chordal start is used). Chain segments have at most $\max(16, \lceil\sqrt n\rceil)$
/// measurements, half as many in a landmark graph, whose observations move to the segments'
/// junctions. Not for a graph with priors (its position priors are observations of poses).
fn coarse_start(core: &PoseGraph, options: &Options, start: Instant) -> Result<Option<Vec<c64>>> {
    if !options.coarse_start || core.n() < COARSE_MIN_POSES || core.world().is_some() {
        return Ok(None);
    }
    // Landmark graphs: half as long (their observations move along the segments; measured on
    // a simulated 3e4-pose chain with 300 landmarks: 0.38 s at 50, 0.43 s at 174).
    let root = (core.n() as f64).sqrt().ceil() as usize;
    let segment = if core.observations().is_empty() { root } else { root.div_ceil(2) }.max(16);
    let Some(coarse) = Coarse::of(core, segment, 8) else {
        return Ok(None);
    };
    if coarse.graph.validate().is_err() {
        return Ok(None);
    }
    let inner = Options { coarse_start: false, ..options.clone() };
    let solution = match solve_pruned(&coarse.graph, &inner, start, None) {
        Ok(s) => s,
        Err(Error::Interrupted) => return Err(Error::Interrupted),
        Err(_) => return Ok(None),
    };
    let x_coarse: Vec<c64> = solution.poses.iter().map(|p| p.rotation()).collect();
    Ok(Some(coarse.interpolate(&x_coarse)))
}

/// Where the staircase's first iterate (the starting rotations) came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Start {
    /// The chordal rotations (module [`crate::relaxation::chordal`]; of the pose edges alone
    /// in a landmark graph whose pose edges close many loops).
    Chordal,
    /// The linear relaxation of the whole problem (landmark graphs whose loops close through
    /// the landmarks; [`crate::relaxation::chordal::linear_rotations`]).
    Linear,
    /// The coarse graph's optimum, interpolated along the chains ([`Options::coarse_start`]).
    Coarse,
    /// The caller's ([`solve_from`]).
    Given,
}

fn solve_here(graph: &PoseGraph, options: &Options, start: Instant, x0: Option<(Vec<c64>, Start)>) -> Result<Solution> {
    let clock = Instant::now();
    let mut timings = Timings::default();
    let opts = options.staircase_options_from(start);
    let interrupted = || match opts.trust_region.halt.poll() {
        Some(Halt::Interrupted) => Err(Error::Interrupted),
        _ => Ok(()),
    };

    let t = Instant::now();
    let q = DataMatrix::build(graph, options.ordering, options.relaxation == Relaxation::Complex)?;
    let t_q = t.elapsed().as_secs_f64();
    interrupted()?;
    match options.relaxation {
        Relaxation::Complex => {
            let t = Instant::now();
            let start = ComplexStart::new(graph, &q, options, x0)?;
            // The chordal initialization may have run alongside the symbolic analyses: `init`
            // is its own time, `build` the rest, so that the phases add up to the total.
            timings.init = start.init_seconds;
            timings.build = t_q + t.elapsed().as_secs_f64() - start.init_seconds;
            interrupted()?;
            let used = start.tangent.is_some();
            let ComplexStart { x0, kind, factors, tangent, .. } = start;
            let mut sdp = ComplexSdp::new(&q, &factors, tangent);
            let mut solution = solve_relaxation(graph, &mut sdp, &x0, options, &opts, timings, clock)?;
            solution.report.start = Some(kind);
            solution.report.tangent_preconditioner = used;
            solution.report.tangent_abandoned = used && sdp.tangent_lasted.get() == Some(false);
            solution.report.tangent_refactored = sdp.tangent_refactored.get();
            Ok(solution)
        }
        Relaxation::Matrix => {
            let t = Instant::now();
            let (x0, kind) = match x0 {
                Some((x0, kind)) => (x0, kind),
                None => start_rotations(graph, &q, options.preconditioner_shift)?,
            };
            timings.init = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let delta = options.preconditioner_shift * q.mean_scale();
            let real = RealDataMatrix::new(graph, &q);
            let factors = Factorizations::new(RealAugmented::new(graph, &q)?, delta, options.shared_factor_nnz)
                .map_err(|_| Error::Numerical("Q + delta I (real relaxation) is not positive definite".into()))?;
            timings.build = t_q + t.elapsed().as_secs_f64();
            interrupted()?;
            let mut sdp = RealSdp { q: &real, factors: &factors };
            let mut solution = solve_relaxation(graph, &mut sdp, &x0, options, &opts, timings, clock)?;
            solution.report.start = Some(kind);
            Ok(solution)
        }
    }
}

/// The starting rotations of [`solve`] without a coarse start, computed in sequence: the chordal
/// rotations; for a landmark graph those of its pose edges when they close many loops
/// ([`looped_pose_graph`]), else the linear relaxation of the whole problem at the shift
/// `shift` (relative to the mean diagonal). [`ComplexStart::new`] makes the same choice with
/// the work spread over threads.
fn start_rotations(graph: &PoseGraph, q: &DataMatrix, shift: f64) -> Result<(Vec<c64>, Start)> {
    if graph.observations().is_empty() {
        return Ok((chordal_rotations(graph, q)?, Start::Chordal));
    }
    let nodes = q.orderings().laplacian.as_ref().map(|p| &p.fwd[..]);
    if let Some(x) = looped_pose_graph(graph).then(|| chordal_rotations_of_edges(graph, nodes)).transpose()?.flatten() {
        return Ok((x, Start::Chordal));
    }
    let mut aug = AugmentedPattern::of(q).analyze()?;
    Ok((linear_rotations(q, &mut aug, shift * q.mean_scale())?, Start::Linear))
}

/// Whether the pose-to-pose edges of a landmark graph close at least `n / 10` independent loops
/// ($m - n + 1$): then the chordal rotations of those edges alone are a good start (they cost
/// one real factorization of size $n$). Otherwise (a trajectory whose loops close through the
/// landmarks, as Victoria Park's and cityTrees10000's odometry chains) the start is the linear
/// relaxation of the whole problem ([`linear_rotations`]: one factorization of the augmented
/// matrix), which sees the landmarks. Measured (CPU s, one thread): victoriaPark 0.73 chordal
/// vs 0.11 linear (tCG 316 vs 21), cityTrees10000 0.16 vs 0.14, a simulated $10^4$-pose City
/// with 8413 loop closures and 100 landmarks (19643 observations) 1.5-1.9 vs 2.1-2.8.
fn looped_pose_graph(graph: &PoseGraph) -> bool {
    (graph.m() + 1).saturating_sub(graph.n()) >= graph.n() / 10
}

/// The start of the complex relaxation as [`solve`] sets it up: the chordal rotations $x_0$,
/// the tangent preconditioner at $x_0$ for a first level of rank 1 (unless disabled), and
/// $K(\delta\mathbf 1)$, factored only when first needed if the tangent one serves rank 1.
struct ComplexStart {
    x0: Vec<crate::linalg::c64>,
    /// Where `x0` came from.
    kind: Start,
    /// Seconds of the chordal initialization alone.
    init_seconds: f64,
    factors: Factorizations<Augmented>,
    tangent: Option<TangentPreconditioner>,
}

impl ComplexStart {
    /// With more than one thread, the chordal initialization runs alongside the symbolic
    /// analyses of $K$ and $K_\theta$ (which do not depend on it); its factor is freed before
    /// the largest ones are allocated. Should $K_\theta$ fail to be positive definite
    /// (round-off only: $\Re(D^H\tilde QD) \succeq 0$), $K(\delta\mathbf 1)$ serves instead.
    fn new(graph: &PoseGraph, q: &DataMatrix, options: &Options, given: Option<(Vec<c64>, Start)>) -> Result<Self> {
        let landmarks = !graph.observations().is_empty();
        // Auto: not on pose graphs of long chains (a coarse start was given), whose lever arms
        // the single-precision factor cannot resolve; landmark graphs' observations tie the
        // chains down (measured with their coarse start: cityTrees10000 9 tCG with it, 50
        // without; victoriaPark 22 and 43).
        let use_tangent = options.initial_rank == 1
            && match options.rank1_preconditioner {
                Rank1Preconditioner::Auto => {
                    graph.n() >= TANGENT_MIN_POSES
                        && (landmarks || given.as_ref().is_none_or(|(_, s)| *s != Start::Coarse))
                }
                Rank1Preconditioner::Tangent => true,
                Rank1Preconditioner::Complex => false,
            };
        let laplacian = q.laplacian_symbolic();
        // With landmarks the start is the linear relaxation of the whole problem, which needs
        // the augmented matrix's analysis: it runs after it (below).
        // The nested-dissection order of the translation nodes, for the chordal start of a
        // landmark graph (copied: the data matrix cannot cross threads).
        let node_order: Option<Vec<usize>> =
            if landmarks { q.orderings().laplacian.as_ref().map(|p| p.fwd.clone()) } else { None };
        let kind = given.as_ref().map_or(Start::Chordal, |(_, kind)| *kind);
        let chordal = || {
            let t = Instant::now();
            let x0 = match given {
                Some((x0, _)) => Ok(Some(x0)),
                None if landmarks && !looped_pose_graph(graph) => Ok(None),
                None if landmarks => chordal_rotations_of_edges(graph, node_order.as_deref()),
                None => chordal_rotations_with(graph, laplacian).map(Some),
            };
            (x0, t.elapsed().as_secs_f64())
        };
        let pattern = AugmentedPattern::of(q);
        // With measurements left out of the preconditioner (Options::preconditioner_omits), its
        // K is another matrix's, and the tangent preconditioner is built from that one too.
        let analyses = || -> Result<(Augmented, Option<Augmented>, Option<TangentPattern>)> {
            let aug = pattern.analyze()?;
            let lighter = preconditioner_without(graph, options);
            let pattern = if use_tangent { TangentPattern::new(lighter.as_ref().unwrap_or(&aug)).ok() } else { None };
            Ok((aug, lighter, pattern))
        };
        let ((x0, init_seconds), analysed) =
            if crate::linalg::threads() > 1 { rayon::join(chordal, analyses) } else { (chordal(), analyses()) };
        let (x0, (mut aug, lighter, pattern)) = (x0?, analysed?);
        let delta = options.preconditioner_shift * q.mean_scale();
        let (x0, kind, init_seconds) = match x0 {
            Some(x0) => (x0, kind, init_seconds),
            None => {
                let t = Instant::now();
                let x0 = linear_rotations(q, &mut aug, delta)?;
                (x0, Start::Linear, init_seconds + t.elapsed().as_secs_f64())
            }
        };
        // The tangent factor is single precision: a shift below its rounding is lost in it.
        let tangent_delta = delta.max(TANGENT_MIN_SHIFT * q.mean_scale());
        // Not after a given start (a warm start is near the optimum: few tCG to save).
        let refactor = graph.n() >= options.tangent_refactor_poses && kind != Start::Given;
        let tangent = pattern.and_then(|p| TangentPreconditioner::new(p, lighter.as_ref().unwrap_or(&aug), &x0, tangent_delta, refactor).ok());
        let factors = if let Some(pre) = lighter {
            Factorizations::split(pre, aug, delta)
        } else if tangent.is_some() {
            Factorizations::deferred(aug, delta, options.shared_factor_nnz)
        } else {
            Factorizations::new(aug, delta, options.shared_factor_nnz)
                .map_err(|_| Error::Numerical("Q + delta I is not positive definite".into()))?
        };
        Ok(ComplexStart { x0, kind, init_seconds, factors, tangent })
    }
}

/// $K$ of `graph` without the measurements of [`Options::preconditioner_omits`], analysed;
/// `None` when nothing is left out or the rest does not connect every pose.
fn preconditioner_without(graph: &PoseGraph, options: &Options) -> Option<Augmented> {
    let omits = options.preconditioner_omits.as_ref().filter(|o| !o.is_empty())?;
    let ids = graph.ids();
    let keep: Vec<bool> = graph
        .edges()
        .iter()
        .map(|e| {
            let (a, b) = (ids[e.i], ids[e.j]);
            !omits.contains(&(a.min(b), a.max(b)))
        })
        .collect();
    if keep.iter().all(|&k| k) {
        return None;
    }
    let lighter = graph.with_edges(&keep).ok()?;
    lighter.validate().ok()?;
    let q = DataMatrix::build(&lighter, options.ordering, true).ok()?;
    AugmentedPattern::of(&q).analyze().ok()
}

/// Runs the complex relaxation's staircase exactly as [`solve`] does (same data matrix `q`,
/// chordal start, preconditioners and options), for tests and studies that need its final
/// iterate $Y$ and multipliers, which [`Solution`] does not carry. Bitwise the same as
/// [`solve`]'s for the same thread count when [`Options::prune_trees`] and
/// [`Options::coarse_start`] are off (or change nothing: no tree, no coarse start).
pub fn replay_staircase(graph: &PoseGraph, q: &DataMatrix, options: &Options) -> Result<crate::relaxation::staircase::StaircaseResult> {
    let ComplexStart { x0, factors, tangent, .. } = ComplexStart::new(graph, q, options, None)?;
    crate::relaxation::staircase::run(
        &mut ComplexSdp::new(q, &factors, tangent),
        &x0,
        &options.staircase_options(),
    )
}

/// Algorithm 3 after the data are built and the chordal rotations `x0` computed: staircase,
/// rounding (with a local refinement at the smallest rank when the relaxation is not tight),
/// translations, and the certificate, for either relaxation.
#[allow(clippy::too_many_arguments)]
fn solve_relaxation(
    graph: &PoseGraph,
    sdp: &mut dyn Sdp,
    x0: &[crate::linalg::c64],
    options: &Options,
    opts: &StaircaseOptions,
    mut timings: Timings,
    clock: Instant,
) -> Result<Solution> {
    let q = sdp.data();
    let n = q.n();
    let result = crate::relaxation::staircase::run(sdp, x0, opts)?;
    timings.optimize = result.optimize_seconds;
    timings.verify = result.verify_seconds;

    let t = Instant::now();
    let q = sdp.data();
    let ver = &result.verification;
    let f_sdp = result.point.cost;
    let mut x = sdp.round(&result.point.y);
    let mut polished = false;
    let rounded_cost = x_cost(q, &x);
    let base = sdp.min_rank();
    if result.point.y.ncols() > base {
        // When the relaxation is not tight, the rounded point is not even a local optimum of
        // (QP): refine it at the smallest rank, where the feasible points are exactly the
        // rotations (the bounds below stay valid; only the upper bound improves).
        if rounded_cost - f_sdp > options.gap_tolerance * rounded_cost.abs() {
            let cost = sdp.cost(base);
            let manifold = sdp.manifold(base);
            let start = cost.evaluate(sdp.embed(&x, base));
            let tr = TrustRegionOptions {
                gradient_tolerance: crate::relaxation::staircase::gradient_floor(q),
                relative_gradient_tolerance: opts.gradient_tolerance,
                ..opts.trust_region.clone()
            };
            let mut refined = trust_region(cost.as_ref(), manifold.as_ref(), start, &tr);
            if refined.stop == crate::relaxation::optimizer::StopReason::Interrupted {
                return Err(Error::Interrupted);
            }
            // The rounded point itself critical (no step taken: a symmetric problem with two
            // optima whose rank-2 mixture rounds to the saddle between them): once more from a
            // small deterministic perturbation, which leaves a saddle and returns to a minimum.
            if refined.iterations == 0 {
                let (at, cols) = (&refined.point.y, refined.point.y.ncols());
                let moved = crate::relaxation::staircase::perturbed(manifold.as_ref(), at, 0..cols, |i, c| i * cols + c);
                let again = trust_region(cost.as_ref(), manifold.as_ref(), cost.evaluate(moved), &tr);
                if again.stop == crate::relaxation::optimizer::StopReason::Interrupted {
                    return Err(Error::Interrupted);
                }
                if again.point.cost < refined.point.cost {
                    refined = again;
                }
            }
            if refined.point.cost < rounded_cost {
                x = sdp.round(&refined.point.y);
                polished = true;
            }
        }
    }
    let (rho, x_gauged) = rounding::poses(graph, q, &x);
    let objective = rounding::objective(graph, &rho, &x_gauged);
    let poses = rounding::to_poses(&rho, &x_gauged);
    let landmarks = rounding::to_landmarks(graph, &rho);
    timings.round = t.elapsed().as_secs_f64();
    // tr(Lambda) = F(Y) = f_sdp, and tr X = sdp.trace() for every feasible X (module
    // relaxation::sdp); and f* >= 0, since f is a sum of squares.
    let plain_bound = (f_sdp + sdp.trace() * ver.lambda_min_lower_bound.min(0.0)).max(0.0);
    let tight = objective - f_sdp <= options.gap_tolerance * objective.abs() + sdp.trace() * ver.eta;
    let round_off = round_off_level(n, q.scale());
    let plain = ver.psd && tight && meaningful((objective - plain_bound).max(0.0), objective, round_off, options);
    // When the plain test failed (round-off along long loops makes it fail although S is
    // positive semidefinite at the tolerance, and the estimate of lambda_min is then only
    // accurate to about that round-off), certify the rounded rotations with one rotation pinned:
    // up to four shifts from eta when lambda_min looks like round-off, one otherwise.
    let t = Instant::now();
    let pinned = if !plain && ver.halted.is_none() && !options.decide_only {
        let attempts = if ver.lambda_min >= -100.0 * ver.eta { 4 } else { 1 };
        sdp.certify_pinned(&x, ver.eta, attempts, &opts.trust_region.halt)
    } else {
        None
    };
    timings.verify += t.elapsed().as_secs_f64();
    let pinned_bound = pinned.as_ref().map_or(f64::NEG_INFINITY, |p| p.dual_bound);
    let dual_bound = plain_bound.max(pinned_bound);
    let suboptimality_bound = (objective - dual_bound).max(0.0);
    // Either certificate on its own: the plain one with an exact rounding, or the pinned one,
    // whose bound is directly that of the returned rotations.
    let pinned_certifies = pinned
        .as_ref()
        .is_some_and(|p| p.proven && meaningful((objective - p.dual_bound).max(0.0), objective, round_off, options));
    let certified = plain || pinned_certifies;
    timings.total = clock.elapsed().as_secs_f64();
    let (factor_shared, preconditioner_refactorizations) = sdp.factor_sharing();
    let report = Report {
        relaxation: sdp.relaxation(),
        n,
        m: graph.m(),
        landmarks: graph.landmark_count(),
        observations: graph.observations().len(),
        priors: 0,
        world_frame: false,
        objective,
        rounded_objective: rounded_cost,
        lower_bound: f_sdp,
        dual_bound,
        suboptimality_bound,
        relative_suboptimality_bound: relative(suboptimality_bound, objective),
        round_off_level: round_off,
        lambda_min: ver.lambda_min,
        lambda_min_lower_bound: ver.lambda_min_lower_bound,
        lambda_min_residual: ver.residual,
        eta: ver.eta,
        certified,
        rank: result.point.y.ncols(),
        iterations: result.levels.iter().map(|l| l.iterations).sum(),
        inner_iterations: result.levels.iter().map(|l| l.inner_iterations).sum(),
        gradient_norm: result.point.grad.norm(),
        verify_factorizations: result.levels.len() + ver.factorizations - 1,
        lanczos_iterations: ver.lanczos_iterations,
        polished,
        factor_nnz: sdp.factor_nnz(),
        factor_shared,
        preconditioner_refactorizations,
        tangent_preconditioner: false,
        tangent_abandoned: false,
        tangent_refactored: false,
        start: None,
        halted: ver.halted,
        threads: crate::linalg::threads(),
        pruned: 0,
        pinned,
        objective_model: OBJECTIVE_MODEL,
        chi2: 0.0,
        chi2_gap: None,
        robust: None,
        timings,
        levels: result.levels,
    };
    Ok(Solution { ids: graph.ids().to_vec(), poses, landmark_ids: graph.landmark_ids().to_vec(), landmarks, report })
}

/// Whether a proven bound is tight enough to call the poses globally optimal (see
/// [`Options::max_relative_bound`]); `round_off` is [`round_off_level`].
pub(crate) fn meaningful(bound: f64, objective: f64, round_off: f64, options: &Options) -> bool {
    // An objective beyond double precision bounds nothing (inf <= inf would pass).
    objective.is_finite() && bound <= options.max_relative_bound * objective.abs() + round_off
}

/// $10^3\varepsilon\, n s$: the round-off level of the certificate's test for $n$ poses and data
/// scale $s$ ([`DataMatrix::scale`]). Objectives below it cannot be resolved, so a bound
/// relative to them means nothing.
pub(crate) fn round_off_level(n: usize, scale: f64) -> f64 {
    1e3 * f64::EPSILON * n as f64 * scale
}

/// `bound / objective`, 0 when both are 0 and infinite when only the objective is.
pub(crate) fn relative(bound: f64, objective: f64) -> f64 {
    if bound <= 0.0 {
        0.0
    } else if objective > 0.0 {
        bound / objective
    } else {
        f64::INFINITY
    }
}

/// $x^H\tilde Qx$.
fn x_cost(q: &DataMatrix, x: &[crate::linalg::c64]) -> f64 {
    let y = CMat::from_column(x.to_vec());
    let mut qy = CMat::zeros(x.len(), 1);
    q.evaluate(&y, &mut qy)
}
