//! The Riemannian staircase (Algorithm 1): solve (r-SDP) by trust regions at rank $r$, verify
//! $S = \tilde Q - \Lambda \succeq -\eta I$, and when it fails escape the saddle along the
//! eigenvector $v$ of $\lambda_{\min}(S) < 0$ into rank $r + 1$: from $[Y, 0]$, the direction
//! $[0, v]$ is tangent with curvature $2\lambda_{\min} < 0$, so $R_{\[Y,0\]}(\alpha[0, v])$ decreases
//! the cost for small $\alpha$ (backtracking from $\alpha = \sqrt n$).
//!
//! Written once for both relaxations through [`Sdp`] ([`run`]); [`staircase`] is the complex one.

use std::ops::Range;
use std::sync::Arc;
use std::time::Instant;

use crate::base::{Callback, Halt};
use crate::error::{Error, Result};
use crate::relaxation::factors::Factorizations;
use crate::relaxation::manifold::Manifold;
use crate::linalg::{c64, CMat};
use crate::relaxation::optimizer::{trust_region, IterationRecord, Point, StopReason, TrustRegionOptions};
use crate::model::problem::{Augmented, DataMatrix};
use crate::relaxation::sdp::{ComplexSdp, Sdp};
use crate::relaxation::verify::{Verification, VerifyOptions};

/// What the staircase reports while it runs ([`StaircaseOptions::progress`]).
#[derive(Clone, Copy, Debug)]
pub enum Progress<'a> {
    /// A trust-region iteration at `rank` has ended (`iteration` counts from 1 per level).
    Iteration {
        /// The level's rank.
        rank: usize,
        /// Iteration number within the level.
        iteration: usize,
        /// Its record.
        record: &'a IterationRecord,
    },
    /// A level has ended (trust region and verification); its trace is complete.
    Level(&'a Level),
}

/// Receives [`Progress`] events as they happen.
pub type ProgressSink = Callback<dyn Fn(&Progress) + Send + Sync>;

/// The most entries of an iterate $Y$ ($n \times r$ complex numbers, 16 bytes each: about 17 GB) that
/// [`run`] accepts: a larger rank is refused rather than left to abort the process when its
/// allocation fails.
pub const MAX_FACTOR_ENTRIES: usize = 1 << 30;

/// Tolerances of the staircase, all relative to the problem's scale.
#[derive(Clone, Debug)]
pub struct StaircaseOptions {
    /// First rank $r_0$ (at most [`Sdp::full_rank`]: larger ranks are clamped to it).
    pub initial_rank: usize,
    /// Last rank tried (likewise clamped to [`Sdp::full_rank`]).
    pub max_rank: usize,
    /// Relative gradient tolerance: stop a level when
    /// $\|\operatorname{grad}F\|_F \le \max(\epsilon_g F/\sqrt n,\ 100\varepsilon\, s\sqrt n)$ at the
    /// current iterate, $s$ = [`DataMatrix::scale`] (the second term is the round-off level of
    /// the computed gradient: below it no iterate can be told from another, as on a tree or a
    /// noise-free graph whose optimum is 0).
    pub gradient_tolerance: f64,
    /// Relative certificate tolerance $\epsilon_\eta$: $\eta = \max(\epsilon_\eta F/n,\ \epsilon_{\text{floor}} s)$.
    pub eta_relative: f64,
    /// Absolute floor of $\eta$ relative to $s$.
    pub eta_floor: f64,
    /// Trust-region parameters (the gradient tolerance and the observer are set per level;
    /// its `halt` check also stops the staircase and its verifications).
    pub trust_region: TrustRegionOptions,
    /// Receives every iteration and level as it ends. Default: none.
    pub progress: Option<ProgressSink>,
    /// Only decide the certificate ([`VerifyOptions::decide_only`]): no $\lambda_{\min}$, nor its
    /// eigenvector. When the certificate fails below [`StaircaseOptions::max_rank`], the next
    /// rank starts from a fixed small perturbation in the new column ([`lift_without_escape`])
    /// instead of the escape along the eigenvector: the certificate at every rank is decided
    /// as before; only the rank-$(r+1)$ start differs. Default `false`
    /// ([`crate::Options::decide_only`]).
    pub decide_only: bool,
    /// Return freed memory to the operating system after each level ([`crate::Options`]'s
    /// `release_memory`).
    pub release_memory: bool,
}

/// What happened at one rank.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Level {
    /// The rank $r$.
    pub rank: usize,
    /// Cost at the end of the level.
    pub cost: f64,
    /// Gradient norm at the end.
    pub gradient_norm: f64,
    /// The gradient tolerance used.
    pub gradient_tolerance: f64,
    /// Trust-region iterations.
    pub iterations: usize,
    /// tCG iterations.
    pub inner_iterations: usize,
    /// Why the trust region stopped.
    pub stop: StopReason,
    /// $\lambda_{\min}(S)$ estimate.
    pub lambda_min: f64,
    /// Whether $S \succeq -\eta I$ was proven.
    pub psd: bool,
    /// Seconds in the trust-region method.
    pub optimize_seconds: f64,
    /// Seconds in verification.
    pub verify_seconds: f64,
    /// Per-iteration trace.
    pub trace: Vec<IterationRecord>,
}

/// Result of the staircase.
pub struct StaircaseResult {
    /// Final iterate and its data.
    pub point: Point,
    /// Verification of the final iterate.
    pub verification: Verification,
    /// Per-level records.
    pub levels: Vec<Level>,
    /// Total seconds optimizing (trust regions, saddle escapes).
    pub optimize_seconds: f64,
    /// Total seconds verifying.
    pub verify_seconds: f64,
}

/// Runs Algorithm 1 for the complex relaxation from rotations `x0`. `factors` holds
/// $K(\delta\mathbf 1)$ factored and the storage for the shifted factorizations.
pub fn staircase(
    q: &DataMatrix,
    x0: &[c64],
    factors: &Factorizations<Augmented>,
    opts: &StaircaseOptions,
) -> Result<StaircaseResult> {
    run(&mut ComplexSdp::new(q, factors, None), x0, opts)
}

/// Runs Algorithm 1 for any relaxation from rotations `x0` (embedded at the first rank, at least
/// [`Sdp::min_rank`]).
pub fn run(sdp: &mut dyn Sdp, x0: &[c64], opts: &StaircaseOptions) -> Result<StaircaseResult> {
    // Above the full rank the factorization gains nothing but memory (an r x r Gram matrix
    // in the rounding).
    let full = sdp.full_rank().max(sdp.min_rank());
    let max_rank = opts.max_rank.min(full).max(sdp.min_rank());
    let mut r = opts.initial_rank.max(sdp.min_rank()).min(full);
    let rows = sdp.data().n();
    if max_rank.saturating_mul(rows) > MAX_FACTOR_ENTRIES {
        return Err(Error::InvalidOptions(format!(
            "max rank {max_rank} for {rows} poses: an iterate of {:.0} GB (at most {MAX_FACTOR_ENTRIES} entries)",
            (max_rank as f64) * (rows as f64) * 16e-9
        )));
    }
    let mut y = start_at(sdp, x0, r);
    let mut levels = Vec::new();
    let (mut t_opt, mut t_ver) = (0.0, 0.0);
    loop {
        let (result, gradient_tol, optimize_seconds) = {
            let cost = sdp.cost(r);
            let manifold = sdp.manifold(r);
            let start = cost.evaluate(y);
            let t0 = Instant::now();
            let mut tr_opts = opts.trust_region.clone();
            tr_opts.gradient_tolerance = gradient_floor(sdp.data());
            tr_opts.relative_gradient_tolerance = opts.gradient_tolerance;
            if let Some(sink) = &opts.progress {
                let sink = sink.clone();
                tr_opts.observer = Some(Arc::new(move |iteration, record| {
                    (sink.0)(&Progress::Iteration { rank: r, iteration, record })
                }));
            }
            let result = trust_region(cost.as_ref(), manifold.as_ref(), start, &tr_opts);
            let tolerance = tr_opts.tolerance_at(result.point.cost, sdp.data().n());
            (result, tolerance, t0.elapsed().as_secs_f64())
        };
        let point = result.point;
        sdp.end_level(r);
        if result.stop == StopReason::Interrupted {
            return Err(Error::Interrupted);
        }
        // The level's vectors are freed; give their pages back before the verification
        // allocates its factor (the peak of a large solve).
        if opts.release_memory {
            crate::linalg::release_free_memory();
        }
        let t1 = Instant::now();
        let mut ver_opts = VerifyOptions::for_cost(sdp.data(), point.cost, opts.eta_relative, opts.eta_floor);
        ver_opts.halt = opts.trust_region.halt.clone();
        ver_opts.decide_only = opts.decide_only;
        let ver = match result.stop {
            StopReason::TimeLimit => Verification::skipped(ver_opts.eta, Halt::TimeLimit),
            _ => sdp.verify(&point, &ver_opts)?,
        };
        if ver.halted == Some(Halt::Interrupted) {
            return Err(Error::Interrupted);
        }
        let verify_seconds = t1.elapsed().as_secs_f64();
        t_opt += optimize_seconds;
        t_ver += verify_seconds;
        levels.push(Level {
            rank: r,
            cost: point.cost,
            gradient_norm: point.grad.norm(),
            gradient_tolerance: gradient_tol,
            iterations: result.iterations,
            inner_iterations: result.inner_iterations,
            stop: result.stop,
            lambda_min: ver.lambda_min,
            psd: ver.psd,
            optimize_seconds,
            verify_seconds,
            trace: result.trace,
        });
        if let (Some(sink), Some(level)) = (&opts.progress, levels.last()) {
            (sink.0)(&Progress::Level(level));
        }
        // Deciding only, there is no eigenvector to escape along: the next rank starts from a
        // perturbation (M3500 with 1954 random outliers, GNC steps: a failed climb 1-2 s instead
        // of 3.5-5.9 s with lambda_min's bisection and Lanczos, the same answer).
        if opts.decide_only && !ver.psd && r < max_rank && ver.halted.is_none() {
            y = lift_without_escape(sdp, &point, r);
            r += 1;
            continue;
        }
        // An eigenvalue above -eta is round-off, not a saddle: escaping along it gains at most
        // n eta (the plain test can fail there on long loops; the solver's pinned certificate
        // takes over).
        if ver.psd || r >= max_rank || ver.lambda_min >= -ver.eta || ver.halted.is_some() {
            return Ok(StaircaseResult { point, verification: ver, levels, optimize_seconds: t_opt, verify_seconds: t_ver });
        }
        let t2 = Instant::now();
        let next = escape_saddle(sdp, &point, &ver, r, opts);
        t_opt += t2.elapsed().as_secs_f64();
        match next {
            Some(y_next) => {
                y = y_next;
                r += 1;
            }
            None => {
                return Ok(StaircaseResult { point, verification: ver, levels, optimize_seconds: t_opt, verify_seconds: t_ver });
            }
        }
    }
}

/// The gradient tolerance of [`StaircaseOptions::gradient_tolerance`] at cost `f`.
pub fn gradient_tolerance(q: &DataMatrix, f: f64, opts: &StaircaseOptions) -> f64 {
    (opts.gradient_tolerance * f.abs() / (q.n() as f64).sqrt()).max(gradient_floor(q))
}

/// $100\varepsilon\, s\sqrt n$: the round-off level of a computed gradient.
pub fn gradient_floor(q: &DataMatrix) -> f64 {
    1e2 * f64::EPSILON * q.scale() * (q.n() as f64).sqrt()
}

/// The certificate tolerance $\eta$ for cost `f`.
pub fn eta(q: &DataMatrix, f: f64, opts: &StaircaseOptions) -> f64 {
    VerifyOptions::for_cost(q, f, opts.eta_relative, opts.eta_floor).eta
}

/// $Y$ moved by $\epsilon z$ retracted, $\epsilon = 10^{-2}$ (entries of $Y$ have modulus 1), with
/// $z$ zero outside `columns` and the fixed pseudo-random [`crate::linalg::jitter`]`(index(i, c))`
/// at row $i$, column $c$ in them (entries of modulus at most $\sqrt 2$), projected onto the
/// tangent space (which leaves it as it is where those columns of $Y$ are zero). The
/// deterministic perturbation of the decide-only climb, of a first level above the smallest
/// rank, and of the solver's refinement from a critical rounded point.
pub(crate) fn perturbed(manifold: &dyn Manifold, y: &CMat, columns: Range<usize>, index: impl Fn(usize, usize) -> usize) -> CMat {
    let mut direction = CMat::zeros(y.nrows(), y.ncols());
    for i in 0..y.nrows() {
        let row = direction.row_mut(i);
        for c in columns.clone() {
            row[c] = crate::linalg::jitter(index(i, c)) * 1e-2;
        }
    }
    manifold.project(y, &mut direction);
    manifold.retract(y, &direction)
}

/// The first iterate at rank `r`: `x0` embedded, and above the smallest rank moved off the
/// rank-one subspace by a small perturbation of the extra (zero) columns ([`perturbed`]). From
/// $[x_0, 0]$ itself the gradient and every Hessian product keep those columns zero, so the
/// level would end at the best rank-one critical point, a saddle when the relaxation is not
/// tight, with no rank left to escape to when `r` is the last one.
fn start_at(sdp: &dyn Sdp, x0: &[c64], r: usize) -> CMat {
    let y = sdp.embed(x0, r);
    let first = sdp.min_rank();
    if r <= first {
        return y;
    }
    perturbed(sdp.manifold(r).as_ref(), &y, first..r, |i, c| i * r + c)
}

/// The point of rank `r + 1` that [`StaircaseOptions::decide_only`] climbs to from `at`:
/// $[Y, 0]$ perturbed in its new column ([`perturbed`]). Without the eigenvector of
/// $\lambda_{\min}$ the cost need not fall; the trust-region solver at rank $r + 1$ finds the
/// negative curvature from there.
fn lift_without_escape(sdp: &dyn Sdp, at: &Point, r: usize) -> CMat {
    let manifold = sdp.manifold(r + 1);
    perturbed(manifold.as_ref(), &manifold.lift(&at.y, 1), r..r + 1, |i, _| i)
}

/// Moves from the saddle `at` of rank `r` to a point of rank `r + 1` with lower cost, along
/// $[0, v]$ ($v$ the eigenvector of $\lambda_{\min}(S)$ in the layout of a column of $Y$): tangent
/// at $[Y, 0]$ on both manifolds (for $\mathrm{St}(2, r+1)^n$, $\operatorname{sym}([Y_i; 0]^T[0; v_i^T]) = 0$),
/// with curvature $\langle [0,v], \operatorname{Hess}F[0,v]\rangle = 2v^TSv = 2\lambda_{\min} < 0$.
fn escape_saddle(sdp: &dyn Sdp, at: &Point, ver: &Verification, r: usize, opts: &StaircaseOptions) -> Option<CMat> {
    let n = sdp.data().n();
    let manifold = sdp.manifold(r + 1);
    let cost = sdp.cost(r + 1);
    let lifted = manifold.lift(&at.y, 1);
    let mut direction = CMat::zeros(n, r + 1);
    for (i, v) in ver.eigenvector.iter().enumerate() {
        direction.row_mut(i)[r] = *v;
    }
    let tol = gradient_tolerance(sdp.data(), at.cost, opts);
    let mut alpha = (n as f64).sqrt();
    for _ in 0..60 {
        let mut step = direction.clone();
        step.scale(alpha);
        let candidate = manifold.retract(&lifted, &step);
        let p = cost.evaluate(candidate);
        if p.cost < at.cost && p.grad.norm() > tol {
            return Some(p.y);
        }
        alpha *= 0.5;
    }
    None
}
