//! Which objective is minimized: the papers' isotropic model, or the file's own chi-square with a
//! certified gap. [`solve`] (re-exported as [`crate::solve`]) dispatches on
//! [`Options::objective`].
//!
//! | module | what |
//! |---|---|
//! | [`minorant`] | isotropic weights $(a_e, b_e)$ with $I_e \succeq \operatorname{diag}(a_e, a_e, b_e)$ |
//! | [`refine`] | Levenberg-Marquardt on $\chi^2$ (sparse, our own factorization) |
//! | [`tls`] | truncated least squares by GNC with certified steps ([`crate::robust`]) |
//!
//! # A certified lower bound on the chi-square (the proof)
//! Let an edge $e = (i, j)$ have information $I_e$, g2o error $(e_t, \phi)$ at poses $p$ (module
//! [`crate::model::chi2`]), and let $I_e \succeq D_e = \operatorname{diag}(a_e, a_e, b_e)$ with
//! $a_e, b_e > 0$. Then, for every $p$:
//! 1. $e^\top I_e e \ge e^\top D_e e = a_e\|e_t\|^2 + b_e\phi^2$ (definition of $\succeq$).
//! 2. $\|e_t\| = \|R_z^\top(R_i^\top(t_j - t_i) - t_z)\| = \|t_j - t_i - R_it_z\| = |\rho_j - \rho_i - x_i\tilde\rho_{ij}|$:
//!    rotations keep lengths.
//! 3. $|x_i\tilde x_{ij} - x_j|^2 = |e^{\mathrm i(\theta_i + \theta_z)} - e^{\mathrm i\theta_j}|^2 = 4\sin^2(\phi/2) \le \phi^2$,
//!    since $|\sin s| \le |s|$ and $\sin^2$ has period $\pi$ (so the wrap of $\phi$ changes nothing).
//!
//! Hence $\chi^2(p) \ge f_m(p) := \sum_e b_e|x_i\tilde x_{ij} - x_j|^2 + a_e|\rho_j - \rho_i - x_i\tilde\rho_{ij}|^2$,
//! the papers' isotropic cost with $\kappa_e = b_e$, $\tau_e = a_e$ (not the default weights:
//! the papers' $\kappa_e = 2I_{33}$ is twice the chi-square's rotation weight). Its certified dual
//! bound $\underline f_m \le \min_p f_m(p)$ (Lemma 3, valid for any iterate) gives
//! $\min_p\chi^2(p) \ge \min_p f_m(p) \ge \underline f_m$. Refining the minorant's optimum on $\chi^2$
//! ([`refine`]) gives poses $\hat p$, and $\chi^2(\hat p) - \underline f_m \ge \chi^2(\hat p) - \min\chi^2$
//! is a certified gap. It splits into the angle term $\sum_e b_e(\phi_e^2 - 4\sin^2(\phi_e/2))$ (about
//! $b_e\phi_e^4/12$), the dropped information $\sum_e e^\top(I_e - D_e)e$ and the minorant's own gap
//! $f_m(\hat p) - \underline f_m$ ([`Chi2Gap`]). For isotropic information $\operatorname{diag}(t, t, w)$,
//! $D_e = I_e$ and only the angle term and the minorant's gap remain.
//!
//! # The weights
//! Without coupling of angle and translation in any information matrix ($I_{13} = I_{23} = 0$),
//! the [`MinorantRule::Scaled`] weights are the frontier's corner, which dominates every other
//! choice. With coupling (then the frontier of feasible $(a, b)$ is a curve), the
//! [`MinorantRule::Adapted`] weights at the chordal start's residuals, floored at half the
//! scaled ones ([`minorant::MIN_FRACTION`]). Either way one certified solve, whose optimum is
//! refined. Bounds measured (scaled / adapted at the chordal start / adapted at the refined
//! poses, which needs a refinement first): intel 30.70 / 40.07 / 40.24, kitti_05 145.41 /
//! 147.77 / 148.03, a City with correlation 0.5 989.5 / 1101.5 / 1116.6, one with anisotropy
//! 10 and correlation 0.5 1010.0 / 1165.8 / 1157.8 (`examples/rule_probe.rs`); a 1 % floor
//! instead of one half lowered the bound to 697 on that City. [`certify_chi2`] solves the
//! scaled minorant and the one adapted to the given poses, and keeps the larger bound.

pub mod minorant;
pub mod refine;
pub mod tls;

use std::time::Instant;

use crate::error::Result;
use crate::model::chi2::{chi2, minorant_split, Chi2Gap, MinorantRule};
use crate::model::graph::{Pose, PoseGraph};
use crate::solver::{Objective, Options, Solution};
use refine::{levenberg_marquardt, RefineOptions};

/// The objective certified by a chi-square solve's report: the minorant's.
pub const MINORANT_MODEL: &str = "isotropic minorant of the file's chi-square: \
    f_m = sum_e b_e |x_i x_ij - x_j|^2 + a_e |rho_j - rho_i - x_i rho_ij|^2 with \
    I_e >= diag(a_e, a_e, b_e), so that chi2 >= f_m everywhere (the poses returned are its \
    optimum refined on chi2; see chi2_gap)";

/// Solves `graph` for [`Options::objective`]: the isotropic model ([`crate::solver::solve`]) or
/// the chi-square ([`solve_chi2`]); with [`Options::robust`], by truncated least squares
/// ([`tls::solve_tls`], whose final problem is solved for the objective).
///
/// # Errors
/// As [`crate::solver::solve`].
pub fn solve(graph: &PoseGraph, options: &Options) -> Result<Solution> {
    if let crate::robust::Robust::Tls(tls) = &options.robust {
        return tls::solve_tls(graph, options, tls);
    }
    match options.objective {
        Objective::Isotropic => crate::solver::solve(graph, options),
        Objective::Chi2 => solve_chi2(graph, options),
    }
}

/// Whether the graph has landmarks, observations or priors (beyond pose-to-pose edges).
pub(crate) fn extended(graph: &PoseGraph) -> bool {
    graph.landmark_count() > 0 || !graph.observations().is_empty() || graph.has_priors()
}

/// The error for the chi-square objective or the robust solve on a graph with landmarks or
/// priors (not supported: their models are of pose-to-pose edges).
pub(crate) fn pose_edges_only() -> crate::error::Error {
    crate::error::Error::InvalidOptions(
        "graphs with landmarks or priors are solved in the isotropic model by least squares only: \
         the chi-square objective and the robust solve support pose-to-pose edges alone"
            .into(),
    )
}

/// The isotropic options of the minorants' solves, with what is left of the time limit
/// counted from `start`.
fn minorant_options(options: &Options, start: Instant) -> Options {
    let time_limit = options.time_limit.map(|t| (t - start.elapsed().as_secs_f64()).max(0.0));
    Options { objective: Objective::Isotropic, time_limit, ..options.clone() }
}

/// Whether some measurement's information couples its angle with its translation.
fn coupled(graph: &PoseGraph) -> bool {
    graph.edges().iter().any(|e| e.information[2] != 0.0 || e.information[4] != 0.0)
}

/// One minorant: its weights, certified solve, and bound.
struct Minorant {
    rule: MinorantRule,
    weights: Vec<(f64, f64)>,
    solution: Solution,
}

impl Minorant {
    /// The minorant of `rule` (adapted at the residuals of `at`), solved warm from `at` if
    /// given, else from its own chordal start.
    fn solve(graph: &PoseGraph, rule: MinorantRule, at: Option<&[Pose]>, options: &Options, start: Instant) -> Result<Minorant> {
        let residuals = at.map(|p| minorant::residuals(graph, p));
        let weights = minorant::weights(graph, rule, residuals.as_deref());
        let g = minorant::minorant_graph(graph, &weights)?;
        let solution = match at {
            Some(p) => crate::solver::solve_from(&g, &minorant_options(options, start), p)?,
            None => crate::solver::solve(&g, &minorant_options(options, start))?,
        };
        Ok(Minorant { rule, weights, solution })
    }

    fn bound(&self) -> f64 {
        self.solution.report.dual_bound
    }
}

/// The file's chi-square minimized from a certified start, with a certified gap (module
/// documentation): the returned poses are the refinement of the minorant's certified optimum,
/// the report is the minorant's with [`crate::Report::chi2_gap`] filled in. [`Options::time_limit`]
/// counts from the start of this call across the minorant's solve and the refinement (which
/// then returns its best poses so far, and the report's `halted` says so; the bound stands).
///
/// # Errors
/// As [`crate::solver::solve`]; [`crate::Error::InvalidOptions`] for a graph with landmarks or
/// priors (the chi-square and its minorants are of pose-to-pose edges).
pub fn solve_chi2(graph: &PoseGraph, options: &Options) -> Result<Solution> {
    let start = Instant::now();
    options.check()?;
    if extended(graph) {
        return Err(pose_edges_only());
    }
    graph.validate()?;
    // Coupled information: the weights adapted at the chordal start's residuals (uncoupled
    // edges keep the scaled corner), solved warm from that start; otherwise the scaled
    // minorant. Its certified optimum, refined.
    let t = Instant::now();
    let (rule, at) = if coupled(graph) {
        (MinorantRule::Adapted, Some(crate::solver::chordal_initialization(graph)?))
    } else {
        (MinorantRule::Scaled, None)
    };
    let chosen = Minorant::solve(graph, rule, at.as_deref(), options, start)?;
    let minorant_seconds = t.elapsed().as_secs_f64();
    let t = Instant::now();
    // The refinement polls the interrupt and the time limit (counted from this call's start).
    let halt = options.halt_check(Some(start));
    let refine_options = RefineOptions {
        lower_bound: Some(chosen.bound()),
        absolute_floor: chosen.solution.report.round_off_level,
        ordering: options.ordering,
        halt: halt.clone(),
        ..Default::default()
    };
    let best = levenberg_marquardt(graph, &chosen.solution.poses, &refine_options)?;
    let refine_seconds = t.elapsed().as_secs_f64();
    interrupted(options)?;
    let halted = (best.stop == refine::RefineStop::Halted).then(|| halt.poll()).flatten();
    let mut gap = gap_of(graph, &best.poses, &chosen, vec![(chosen.rule, chosen.bound())]);
    gap.start_chi2 = best.start_chi2;
    gap.refine_iterations = best.iterations;
    gap.minorant_seconds = minorant_seconds;
    gap.refine_seconds = refine_seconds;
    let mut solution = chosen.solution;
    solution.poses = best.poses;
    solution.report.chi2 = gap.chi2;
    solution.report.chi2_gap = Some(gap);
    // A refinement stopped by the time limit: the bound stands, the poses are the best so far.
    if solution.report.halted.is_none() {
        solution.report.halted = halted;
    }
    solution.report.objective_model = MINORANT_MODEL;
    solution.report.timings.total = start.elapsed().as_secs_f64();
    Ok(solution)
}

fn interrupted(options: &Options) -> Result<()> {
    match options.interrupt_check().poll() {
        Some(crate::base::Halt::Interrupted) => Err(crate::error::Error::Interrupted),
        _ => Ok(()),
    }
}

/// The gap of `poses` against the bound of `minorant`.
fn gap_of(graph: &PoseGraph, poses: &[Pose], minorant: &Minorant, lower_bounds: Vec<(MinorantRule, f64)>) -> Chi2Gap {
    let (chi, f_m, angle_term, dropped_information) = minorant_split(graph, poses, &minorant.weights);
    let lower_bound = minorant.bound();
    // Not `max(0.0)`, which would turn a NaN chi-square into a zero gap.
    let gap = chi - lower_bound;
    let gap = if gap < 0.0 { 0.0 } else { gap };
    Chi2Gap {
        chi2: chi,
        lower_bound,
        gap,
        relative_gap: crate::solver::relative(gap, chi),
        angle_term,
        dropped_information,
        minorant_gap: f_m - lower_bound,
        rule: Some(minorant.rule),
        lower_bounds,
        minorant_certified: minorant.solution.report.certified,
        round_off_level: minorant.solution.report.round_off_level,
        start_chi2: chi,
        ..Default::default()
    }
}

/// The certified chi-square gap of `poses` (by internal index) computed elsewhere: a lower bound
/// from the scaled minorant, and, when the information couples angles with translations, from
/// the minorant adapted to these poses' residuals (solved warm from them); the larger is used.
///
/// # Errors
/// As [`crate::solver::solve`]; [`crate::Error::InvalidGraph`] for poses that do not match the
/// graph, are not finite, or whose chi-square overflows double precision.
pub fn certify_chi2(graph: &PoseGraph, poses: &[Pose], options: &Options) -> Result<Chi2Gap> {
    options.check()?;
    if extended(graph) {
        return Err(pose_edges_only());
    }
    graph.validate()?;
    crate::certify::check_poses(graph, poses)?;
    let chi = crate::model::chi2::chi2(graph, poses);
    if !chi.is_finite() {
        return Err(crate::error::Error::InvalidGraph {
            source_name: graph.name().to_string(),
            message: format!("the chi-square of the poses given is {chi}: coordinates beyond double precision"),
        });
    }
    let t = Instant::now();
    let mut minorants = vec![Minorant::solve(graph, MinorantRule::Scaled, None, options, t)?];
    if coupled(graph) {
        minorants.push(Minorant::solve(graph, MinorantRule::Adapted, Some(poses), options, t)?);
    }
    let lower_bounds: Vec<(MinorantRule, f64)> = minorants.iter().map(|m| (m.rule, m.bound())).collect();
    let k = (0..minorants.len()).max_by(|&a, &b| minorants[a].bound().total_cmp(&minorants[b].bound())).unwrap_or(0);
    let mut gap = gap_of(graph, poses, &minorants[k], lower_bounds);
    gap.minorant_seconds = t.elapsed().as_secs_f64();
    debug_assert!((gap.chi2 - chi2(graph, poses)).abs() <= 1e-9 * gap.chi2.max(1.0));
    Ok(gap)
}
