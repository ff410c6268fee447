//! The Riemannian trust-region method (Absil, Baker, Gallivan 2007) with a truncated,
//! preconditioned conjugate-gradient inner solver (Steihaug-Toint), on any [`Manifold`]
//! ($\mathrm{OB}(r, n)$ for the complex relaxation, $\mathrm{St}(2, r)^n$ for the real one).
//!
//! At iterate $Y$ with gradient $g$ and Hessian $H$, the model
//! $m(\eta) = F(Y) + \langle g, \eta\rangle + \tfrac12\langle\eta, H\eta\rangle$ is minimized
//! approximately over $\|\eta\|_{P^{-1}} \le \Delta$ by tCG; the step is accepted when
//! $\rho = \frac{F(Y) - F(R_Y(\eta))}{m(0) - m(\eta)} > \rho'$, and $\Delta$ is adapted to $\rho$.

use std::sync::Arc;
use std::time::Instant;

use crate::base::{Halt, HaltCheck};
use crate::linalg::CMat;
use crate::relaxation::manifold::Manifold;

/// A point with everything the optimizer needs: cost, Riemannian gradient, and the Lagrange
/// multipliers $\Lambda = \Re\operatorname{ddiag}(\tilde Q Y Y^H)$ on which the Hessian depends.
#[derive(Clone, Debug)]
pub struct Point {
    /// The iterate $Y$ on the manifold.
    pub y: CMat,
    /// $F(Y)$.
    pub cost: f64,
    /// $\operatorname{grad} F(Y)$.
    pub grad: CMat,
    /// The multipliers $\Lambda(Y)$ in the cost's layout: the diagonal for $\mathrm{OB}(r, n)$,
    /// three reals per symmetric $2\times 2$ block for $\mathrm{St}(2, r)^n$.
    pub lambda: Vec<f64>,
}

/// A smooth cost on a [`Manifold`] as the trust-region method sees it.
pub trait Objective {
    /// Evaluates cost, gradient and multipliers at `y` (on the manifold).
    fn evaluate(&self, y: CMat) -> Point;
    /// $\mathrm{out} \leftarrow \operatorname{Hess} F(Y)\[v\]$ for tangent `v`.
    fn hessian(&self, at: &Point, v: &CMat, out: &mut CMat);
    /// $\mathrm{out} \leftarrow P v$: a symmetric positive-definite approximation of the inverse
    /// Hessian on the tangent space (the result must be tangent).
    fn precondition(&self, at: &Point, v: &CMat, out: &mut CMat);
    /// Typical ratio $\|\eta\|_{P^{-1}} / \|\eta\|$, so that trust-region radii (in the
    /// preconditioned norm) do not depend on the scale of the cost. Default 1.
    fn radius_scale(&self) -> f64 {
        1.0
    }
    /// Told how many tCG iterations the last inner solve took; returns `true` when the cost
    /// changed its preconditioner in response (the steps recorded with the old one are then
    /// dropped). Default: never.
    fn after_inner_solve(&self, _iterations: usize) -> bool {
        false
    }
    /// Told the new iterate after each accepted step (the cost may adapt its preconditioner
    /// to it). Default: nothing.
    fn after_accepted_step(&self, _at: &Point) {}
}

/// Receives each outer iteration's record as soon as it is done: `(iteration, record)`,
/// iterations counted from 1.
pub type IterationObserver = Arc<dyn Fn(usize, &IterationRecord) + Send + Sync>;

/// Parameters of the trust-region method.
#[derive(Clone)]
pub struct TrustRegionOptions {
    /// Stop when $\|\operatorname{grad} F\|_F$ is at most this absolute floor or
    /// [`Self::relative_gradient_tolerance`]$\cdot|F(Y)|/\sqrt n$ at the current iterate,
    /// whichever is larger ([`Self::tolerance_at`]; the staircase sets the floor at the
    /// round-off level of the gradient).
    pub gradient_tolerance: f64,
    /// The relative part of the stopping rule above (relative to the *current* cost, so that a
    /// start far above the optimum does not loosen it). Default 0.
    pub relative_gradient_tolerance: f64,
    /// Stop when an accepted step decreases the cost by less than this fraction of $|F|$.
    /// Default `1e-14`.
    pub relative_decrease_tolerance: f64,
    /// Maximum outer iterations. Default 500.
    pub max_iterations: usize,
    /// Maximum tCG iterations per outer iteration. Default 1000.
    pub max_inner_iterations: usize,
    /// Initial trust-region radius (in the preconditioned norm). Default:
    /// $\sqrt{n}$ times [`Objective::radius_scale`] (every row of $Y$ moving by about 1).
    pub initial_radius: Option<f64>,
    /// Accept a step when $\rho$ exceeds this. Default 0.05.
    pub acceptance_ratio: f64,
    /// tCG stops when $\|r\| \le \max(\|r_0\|\min(\kappa, (\|r_0\|/g_-)^\theta),\ g_{\text{tol}}/2)$,
    /// $r_0$ the gradient at the iterate and $g_-$ the gradient norm at the previous accepted
    /// iterate ($g_- = \|r_0\|$ at the first): the forcing term of Eisenstat and Walker's
    /// "choice 2" ($\gamma = 1$, $\alpha = \theta$), which asks for as much accuracy as the
    /// observed rate of convergence can use (at a rate $\|g_+\| \approx C\|g\|^2$, the
    /// linearization error $C\|g\|^2 \approx \|g\|(\|g\|/g_-)^2$). This is $\kappa$. Default 0.1.
    pub inner_kappa: f64,
    /// The $\theta$ above. Default 2.
    pub inner_theta: f64,
    /// Polled before every outer and every tCG iteration: when it asks to halt, the run
    /// returns its current (accepted) iterate with [`StopReason::Interrupted`] or
    /// [`StopReason::TimeLimit`]. Default: never.
    pub halt: HaltCheck,
    /// Called after every outer iteration. Default: none.
    pub observer: Option<IterationObserver>,
}

impl TrustRegionOptions {
    /// The gradient tolerance at a point of cost `cost` on a manifold of `n` rows:
    /// $\max(\epsilon_{\text{abs}},\ \epsilon_{\text{rel}}|F|/\sqrt n)$.
    pub fn tolerance_at(&self, cost: f64, n: usize) -> f64 {
        self.gradient_tolerance.max(self.relative_gradient_tolerance * cost.abs() / (n as f64).sqrt())
    }
}

impl std::fmt::Debug for TrustRegionOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrustRegionOptions")
            .field("gradient_tolerance", &self.gradient_tolerance)
            .field("relative_gradient_tolerance", &self.relative_gradient_tolerance)
            .field("relative_decrease_tolerance", &self.relative_decrease_tolerance)
            .field("max_iterations", &self.max_iterations)
            .field("max_inner_iterations", &self.max_inner_iterations)
            .field("initial_radius", &self.initial_radius)
            .field("acceptance_ratio", &self.acceptance_ratio)
            .field("inner_kappa", &self.inner_kappa)
            .field("inner_theta", &self.inner_theta)
            .field("halt", &self.halt)
            .field("observer", &self.observer.as_ref().map(|_| "<observer>"))
            .finish()
    }
}

impl Default for TrustRegionOptions {
    fn default() -> Self {
        TrustRegionOptions {
            gradient_tolerance: 1e-8,
            relative_gradient_tolerance: 0.0,
            relative_decrease_tolerance: 1e-14,
            max_iterations: 500,
            max_inner_iterations: 1000,
            initial_radius: None,
            acceptance_ratio: 0.05,
            inner_kappa: 0.1,
            inner_theta: 2.0,
            halt: HaltCheck::default(),
            observer: None,
        }
    }
}

/// Why the trust-region method stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The gradient norm reached the tolerance.
    GradientTolerance,
    /// Accepted steps no longer decrease the cost measurably.
    RelativeDecrease,
    /// The trust region collapsed: no step can be taken in double precision.
    RadiusCollapsed,
    /// The iteration limit was reached.
    MaxIterations,
    /// The caller interrupted the run ([`Halt::Interrupted`]).
    Interrupted,
    /// The time limit passed ([`Halt::TimeLimit`]).
    TimeLimit,
}

impl From<Halt> for StopReason {
    fn from(h: Halt) -> Self {
        match h {
            Halt::Interrupted => StopReason::Interrupted,
            Halt::TimeLimit => StopReason::TimeLimit,
        }
    }
}

/// Why tCG stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum InnerStop {
    /// Residual small enough.
    Converged,
    /// Negative curvature found; step to the boundary.
    NegativeCurvature,
    /// The step reached the trust-region boundary.
    Boundary,
    /// Inner iteration limit.
    MaxIterations,
    /// Halted ([`TrustRegionOptions::halt`]); the step is discarded.
    Halted,
}

/// One outer iteration, for the trace.
#[derive(Clone, Debug, serde::Serialize)]
pub struct IterationRecord {
    /// Cost after the iteration.
    pub cost: f64,
    /// Gradient norm after the iteration.
    pub gradient_norm: f64,
    /// Trust-region radius used.
    pub radius: f64,
    /// tCG iterations.
    pub inner_iterations: usize,
    /// Why tCG stopped.
    pub inner_stop: InnerStop,
    /// Actual over predicted decrease.
    pub rho: f64,
    /// Whether the step was accepted.
    pub accepted: bool,
    /// Seconds since the start of this run.
    pub elapsed: f64,
}

/// Result of one trust-region run.
#[derive(Clone, Debug)]
pub struct TrustRegionResult {
    /// Final point.
    pub point: Point,
    /// Outer iterations performed.
    pub iterations: usize,
    /// Total tCG iterations.
    pub inner_iterations: usize,
    /// Why it stopped.
    pub stop: StopReason,
    /// Per-iteration records.
    pub trace: Vec<IterationRecord>,
}

struct TcgResult {
    eta: CMat,
    h_eta: CMat,
    iterations: usize,
    stop: InnerStop,
}

/// The scalars of one CG step: step length $\alpha$, curvature $\langle\delta, H\delta\rangle$, and
/// $\langle\eta,\eta\rangle_P$, $\langle\eta,\delta\rangle_P$, $\langle\delta,\delta\rangle_P$ before it.
#[derive(Clone, Copy)]
struct CgScalars {
    alpha: f64,
    d_hd: f64,
    e_pe: f64,
    e_pd: f64,
    d_pd: f64,
}

impl CgScalars {
    /// $\langle\eta + \alpha\delta, \eta + \alpha\delta\rangle_P$.
    fn e_pe_next(&self) -> f64 {
        self.e_pe + 2.0 * self.alpha * self.e_pd + self.alpha * self.alpha * self.d_pd
    }

    /// When the step leaves the trust region of squared radius `radius2` (negative curvature,
    /// or beyond the boundary): the step $\tau$ to the boundary along $\delta$,
    /// $\|\eta + \tau\delta\|_P = \Delta$, and why tCG stops.
    fn exit(&self, radius2: f64) -> Option<(f64, InnerStop)> {
        if self.d_hd <= 0.0 || !self.alpha.is_finite() || self.e_pe_next() >= radius2 {
            let stop = if self.d_hd <= 0.0 { InnerStop::NegativeCurvature } else { InnerStop::Boundary };
            Some((boundary_step(self.e_pe, self.e_pd, self.d_pd, radius2), stop))
        } else {
            None
        }
    }
}

/// One recorded CG step of a tCG run: the direction $\delta$, $H\delta$ and the step's scalars.
struct CgStep {
    delta: CMat,
    hd: CMat,
    scalars: CgScalars,
}

/// The CG steps of the last tCG run at the current iterate. Until they leave the trust region
/// the CG iterates do not depend on its radius, so after a rejected step the tCG result for the
/// smaller radius is recomputed from them ([`TcgRecord::replay`]) with no Hessian or
/// preconditioner application.
struct TcgRecord {
    radius: f64,
    steps: Vec<CgStep>,
    stop: InnerStop,
}

/// Matrices of the iterate's shape kept between trust-region iterations, so that tCG and its
/// record allocate no large buffer per iteration (on large graphs fresh pages cost more system
/// time than the arithmetic on them).
#[derive(Default)]
struct Spare(Vec<CMat>);

impl Spare {
    /// An `n x r` matrix with unspecified contents.
    fn take(&mut self, n: usize, r: usize) -> CMat {
        match self.0.iter().rposition(|m| m.nrows() == n && m.ncols() == r) {
            Some(k) => self.0.swap_remove(k),
            None => CMat::zeros(n, r),
        }
    }
    /// An `n x r` zero matrix.
    fn zeros(&mut self, n: usize, r: usize) -> CMat {
        let mut m = self.take(n, r);
        m.fill_zero();
        m
    }
    /// A copy of `a`.
    fn copy(&mut self, a: &CMat) -> CMat {
        let mut m = self.take(a.nrows(), a.ncols());
        m.copy_from(a);
        m
    }
    /// Returns the buffers of a finished record.
    fn recycle(&mut self, record: Option<TcgRecord>) {
        if let Some(rec) = record {
            for step in rec.steps {
                self.0.push(step.delta);
                self.0.push(step.hd);
            }
        }
    }
}

/// Memory allowed for a [`TcgRecord`] (beyond it, rejected steps are recomputed).
const RECORD_BYTES: usize = 256 << 20;

impl TcgRecord {
    /// The tCG result of the recorded run for `radius` (smaller than the recorded one).
    fn replay(&self, radius: f64, spare: &mut Spare) -> TcgResult {
        let (n, r) = (self.steps[0].delta.nrows(), self.steps[0].delta.ncols());
        let mut eta = spare.zeros(n, r);
        let mut h_eta = spare.zeros(n, r);
        let radius2 = radius * radius;
        for CgStep { delta, hd, scalars } in &self.steps {
            if let Some((tau, stop)) = scalars.exit(radius2) {
                if tau.is_finite() {
                    eta.axpy(tau, delta);
                    h_eta.axpy(tau, hd);
                }
                return TcgResult { eta, h_eta, iterations: 0, stop };
            }
            eta.axpy(scalars.alpha, delta);
            h_eta.axpy(scalars.alpha, hd);
        }
        TcgResult { eta, h_eta, iterations: 0, stop: self.stop }
    }
}

/// The factor by which a step that failed ($\rho < 1/4$) shrinks the trust region: the
/// minimizer $t^*$ of the quadratic through $F(0)$, the slope $\langle g, \eta\rangle$ and the
/// observed $F(1)$ along the step, $t^* = -\langle g,\eta\rangle / (2(F(1) - F(0) - \langle g,\eta\rangle))$,
/// kept in $[1/16, 1/4]$ (1/4, the classical factor, when the interpolation says nothing, and
/// 1/16 for a non-finite cost). A step that raised the cost far beyond its slope's prediction
/// then needs one rejection instead of two or three (each costs an evaluation of the cost).
fn shrink_factor(slope: f64, actual_decrease: f64, finite: bool) -> f64 {
    if !finite {
        return 1.0 / 16.0;
    }
    let curvature = -actual_decrease - slope; // F(1) - F(0) - slope
    if slope < 0.0 && curvature > 0.0 {
        (-slope / (2.0 * curvature)).clamp(1.0 / 16.0, 0.25)
    } else {
        0.25
    }
}

/// $\tau \ge 0$ with $\|\eta + \tau\delta\|_P = \Delta$, from $\langle\eta,\eta\rangle_P$,
/// $\langle\eta,\delta\rangle_P$, $\langle\delta,\delta\rangle_P$ and $\Delta^2$.
fn boundary_step(e_pe: f64, e_pd: f64, d_pd: f64, radius2: f64) -> f64 {
    let disc = (e_pd * e_pd + d_pd * (radius2 - e_pe)).max(0.0);
    (-e_pd + disc.sqrt()) / d_pd
}

/// Truncated preconditioned conjugate gradients for the trust-region subproblem; the steps
/// are recorded in `record` while they fit in [`RECORD_BYTES`].
fn truncated_cg(
    f: &dyn Objective,
    manifold: &dyn Manifold,
    at: &Point,
    radius: f64,
    opts: &TrustRegionOptions,
    grad_ref: f64,
    record: &mut Option<TcgRecord>,
    spare: &mut Spare,
) -> TcgResult {
    let (n, r) = (at.y.nrows(), at.y.ncols());
    let step_bytes = 2 * n * r * std::mem::size_of::<crate::linalg::c64>();
    spare.recycle(record.take());
    *record = Some(TcgRecord { radius, steps: Vec::new(), stop: InnerStop::MaxIterations });
    let mut eta = spare.zeros(n, r);
    let mut h_eta = spare.zeros(n, r);
    let mut residual = spare.copy(&at.grad);
    let mut z = spare.zeros(n, r);
    f.precondition(at, &residual, &mut z);
    let mut z_r = z.inner(&residual);
    let mut delta = spare.copy(&z);
    delta.scale(-1.0);
    let mut hd = spare.zeros(n, r);
    let (mut e_pe, mut e_pd, mut d_pd) = (0.0f64, 0.0f64, z_r);
    let r0 = residual.norm();
    // Eisenstat-Walker forcing, but never more accurate than the outer tolerance needs: the
    // gradient at the new point is about the tCG residual.
    let forcing = opts.inner_kappa.min((r0 / grad_ref.max(f64::MIN_POSITIVE)).powf(opts.inner_theta));
    let target = (r0 * forcing).max(0.5 * opts.tolerance_at(at.cost, n));
    let radius2 = radius * radius;
    let mut stop = InnerStop::MaxIterations;
    let mut iterations = 0;
    for _ in 0..opts.max_inner_iterations {
        if opts.halt.poll().is_some() {
            stop = InnerStop::Halted;
            break;
        }
        iterations += 1;
        f.hessian(at, &delta, &mut hd);
        let d_hd = delta.inner(&hd);
        let alpha = z_r / d_hd;
        let scalars = CgScalars { alpha, d_hd, e_pe, e_pd, d_pd };
        if let Some(rec) = record {
            if (rec.steps.len() + 1) * step_bytes <= RECORD_BYTES {
                let (delta, hd) = (spare.copy(&delta), spare.copy(&hd));
                rec.steps.push(CgStep { delta, hd, scalars });
            } else {
                spare.recycle(record.take());
            }
        }
        if let Some((tau, exit)) = scalars.exit(radius2) {
            // Go to the boundary along delta: ||eta + tau delta||_P = radius.
            if tau.is_finite() {
                eta.axpy(tau, &delta);
                h_eta.axpy(tau, &hd);
            }
            stop = exit;
            break;
        }
        e_pe = scalars.e_pe_next();
        eta.axpy(alpha, &delta);
        h_eta.axpy(alpha, &hd);
        residual.axpy(alpha, &hd);
        manifold.project(&at.y, &mut residual);
        if residual.norm() <= target {
            stop = InnerStop::Converged;
            break;
        }
        f.precondition(at, &residual, &mut z);
        let z_r_old = z_r;
        z_r = z.inner(&residual);
        let beta = z_r / z_r_old;
        delta.scale(beta);
        delta.axpy(-1.0, &z);
        manifold.project(&at.y, &mut delta);
        e_pd = beta * (e_pd + alpha * d_pd);
        d_pd = z_r + beta * beta * d_pd;
    }
    if let Some(rec) = record {
        rec.stop = stop;
        if rec.steps.is_empty() {
            *record = None;
        }
    }
    for m in [residual, z, delta, hd] {
        spare.0.push(m);
    }
    TcgResult { eta, h_eta, iterations, stop }
}

/// Minimizes `f` on `manifold` from `start` with the Riemannian trust-region method.
pub fn trust_region(
    f: &dyn Objective,
    manifold: &dyn Manifold,
    start: Point,
    opts: &TrustRegionOptions,
) -> TrustRegionResult {
    let clock = Instant::now();
    let mut x = start;
    let unit = f.radius_scale() * (manifold.n() as f64).sqrt();
    let mut radius = opts.initial_radius.unwrap_or(unit);
    let max_radius = 16.0 * unit;
    let mut trace = Vec::new();
    let mut inner_total = 0;
    let mut grad_norm = x.grad.norm();
    // Gradient norm at the previous accepted iterate (the forcing term's reference).
    let mut grad_ref = grad_norm;
    let mut record: Option<TcgRecord> = None;
    let mut spare = Spare::default();
    let mut stop = StopReason::MaxIterations;
    let mut iterations = 0;
    let mut small_decreases = 0;
    let n = manifold.n();
    while iterations < opts.max_iterations {
        if grad_norm <= opts.tolerance_at(x.cost, n) {
            stop = StopReason::GradientTolerance;
            break;
        }
        if let Some(halt) = opts.halt.poll() {
            stop = halt.into();
            break;
        }
        iterations += 1;
        let tcg = match &record {
            Some(rec) if radius < rec.radius => rec.replay(radius, &mut spare),
            _ => truncated_cg(f, manifold, &x, radius, opts, grad_ref, &mut record, &mut spare),
        };
        inner_total += tcg.iterations;
        if f.after_inner_solve(tcg.iterations) {
            spare.recycle(record.take());
        }
        if tcg.stop == InnerStop::Halted {
            // Whatever asked tCG to stop asks the outer loop too (polled again next round).
            spare.0.push(tcg.eta);
            spare.0.push(tcg.h_eta);
            stop = opts.halt.poll().map_or(StopReason::Interrupted, StopReason::from);
            break;
        }
        let model_decrease = -(x.grad.inner(&tcg.eta) + 0.5 * tcg.eta.inner(&tcg.h_eta));
        let candidate = f.evaluate(manifold.retract(&x.y, &tcg.eta));
        // Regularized ratio (guards against round-off when both decreases are tiny).
        // Relative to |F| only: an absolute floor would accept cost increases when F* = 0.
        let reg = 1e3 * f64::EPSILON * x.cost.abs();
        let actual = x.cost - candidate.cost;
        let rho = (actual + reg) / (model_decrease + reg);
        let step_norm = tcg.eta.norm();
        if !(rho >= 0.25) || !candidate.cost.is_finite() {
            radius *= shrink_factor(x.grad.inner(&tcg.eta), actual, candidate.cost.is_finite());
        } else if rho > 0.75
            && matches!(tcg.stop, InnerStop::Boundary | InnerStop::NegativeCurvature)
        {
            radius = (2.0 * radius).min(max_radius);
        }
        let accepted = rho > opts.acceptance_ratio && candidate.cost.is_finite() && model_decrease > 0.0;
        if accepted {
            let relative = actual / x.cost.abs().max(f64::MIN_POSITIVE);
            grad_ref = grad_norm;
            spare.recycle(record.take());
            x = candidate;
            f.after_accepted_step(&x);
            grad_norm = x.grad.norm();
            if relative < opts.relative_decrease_tolerance {
                small_decreases += 1;
            } else {
                small_decreases = 0;
            }
        }
        trace.push(IterationRecord {
            cost: x.cost,
            gradient_norm: grad_norm,
            radius,
            inner_iterations: tcg.iterations,
            inner_stop: tcg.stop,
            rho,
            accepted,
            elapsed: clock.elapsed().as_secs_f64(),
        });
        if let (Some(observe), Some(record)) = (&opts.observer, trace.last()) {
            observe(iterations, record);
        }
        spare.0.push(tcg.eta);
        spare.0.push(tcg.h_eta);
        if small_decreases >= 3 {
            stop = StopReason::RelativeDecrease;
            break;
        }
        if radius < 1e-14 * unit || step_norm == 0.0 && !accepted {
            stop = StopReason::RadiusCollapsed;
            break;
        }
    }
    if iterations >= opts.max_iterations && grad_norm <= opts.tolerance_at(x.cost, n) {
        stop = StopReason::GradientTolerance;
    }
    TrustRegionResult { point: x, iterations, inner_iterations: inner_total, stop, trace }
}
