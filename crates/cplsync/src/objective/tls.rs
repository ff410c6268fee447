//! Truncated least squares by graduated non-convexity (GNC), every weighted least-squares step
//! solved to a certified global optimum (the cost, weights and schedule: [`crate::robust`]).
//!
//! # The steps
//! 1. The first step: least squares on the known inliers when they reach every pose, else on
//!    the odometry (edges between consecutive ids), else on every edge.
//! 2. GNC ([`gnc`]): weighted least squares with the TLS weights at the previous step's
//!    residuals, $\mu$ growing by 1.4 from $\mu_0$, until the weights are binary or
//!    [`gnc::settled`]. Each weighted problem is solved by the certified solver, warm-started
//!    from the previous step's poses; its certificate is recorded ([`GncStep::certified`]).
//!    Edges of weight at most [`TlsOptions::weight_floor`] leave the step's problem (and its
//!    sparsity pattern: an outlier's fill disappears with it).
//! 3. The final problem: least squares on the accepted edges (weight at least 1/2), solved
//!    warm; rejected edges whose residual at its optimum is below the threshold are
//!    re-admitted and the problem solved again, at most [`MAX_READMISSIONS`] times.
//! 4. The local search: a move re-admits the [`LOCAL_SEARCH_CANDIDATES`] rejected loop
//!    closures of smallest residual together, else one of them, and settles as in 3; a move
//!    that lowers the TLS objective and whose problem is certified is kept. Re-admission by
//!    residual misses inliers that close long loops: at the optimum without such an edge its
//!    residual can be far above the threshold while adding it costs far less, as the loop
//!    absorbs most of its error (MIT's came back at residuals up to 800 times the threshold).
//!    So on a problem of few loop closures ([`INNOVATION_MAX_ACCEPTED`]) the candidates are
//!    ranked by their innovation instead, the predicted cost of adding each
//!    ([`crate::robust::innovation`]: the residual against its noise plus the poses' relative
//!    uncertainty), and those predicted above [`INNOVATION_MARGIN`] times the threshold are
//!    not tried ([`Gnc::rank`]); on larger problems, after a failed batch, only the
//!    candidates so predicted to pay are tried alone ([`Gnc::paying_alone`]).
//! 5. The swap search ([`Gnc::swap`]), on the answer of the two starts: a move rejects
//!    accepted loop closures and runs the local search without them; kept as in 4. The
//!    accepted loop closures are ranked by their deletion cost, the predicted fall of the
//!    objective without each ([`crate::robust::innovation::deletion_costs`]); on a problem of
//!    at most [`SWAP_MAX_ACCEPTED`] loop closures a move first rejects each alone, then (on
//!    every problem) the [`SWAP_BATCH`] costliest together. An outlier that the map bends to fits
//!    at a small residual and blocks the inliers it contradicts, which no single addition
//!    brings back; what it costs the rest of the map gives it away.
//!
//! # Two starts ([`TlsOptions::calibrate`])
//! Real files' information matrices are rarely right (intel's residuals sit at about 1/45 of
//! what its information says: $\sum_e r_e^2 / (3(m - n + 1)) = 0.022$ at the clean optimum).
//! With that much slack GNC at $\bar c^2$ can bend the map until an outlier fits, and on a
//! graph with few, long loops (MIT) it stops in a local minimum with inliers rejected. So a
//! second, strict start: the median residual of the loop closures the first start accepted
//! gives a noise scale $s$ (biased low by leverage: `Gnc::noise_scale`); when $s$ is below
//! [`CALIBRATION_BELOW`], GNC runs again at $s\bar c^2$, which rejects nearly every doubtful
//! edge, and steps 3 and 4 at $\bar c^2$ grow its answer back. Of the two answers the one of
//! lower TLS objective at $\bar c^2$ is kept: the problem the caller stated. (Running the
//! whole answer at $s\bar c^2$ instead, with $s$ from the residual sum, lost 6 of CSAIL's
//! inliers: real residuals have heavy tails.) TLS itself can prefer a wrong answer in such
//! slack: intel with 785 random outliers (seed 3) has an outlier that fits at a TLS objective
//! of 8952.0, below the truth's 8958.1, with the clean objective 1.07 times its optimum; the
//! local search finds it.
//!
//! # The work (what makes it fast; only the last item is known to change answers)
//! - One thread pool for every solve ([`crate::solver::with_threads`]).
//! - Every solve of GNC and of the search starts from the previous poses and only *decides* its
//!   certificate ([`Options::decide_only`]: one factorization of $S + \eta I$, no estimate of
//!   $\lambda_{\min}$); the answer's problem is solved once more at the end, warm from its
//!   optimum, with the caller's verification, so the report's certificate, bounds and
//!   $\lambda_{\min}$ are as from a plain solve.
//! - A step's preconditioner leaves out the edges of weight below
//!   [`PRECONDITIONER_OMITS_BELOW`] ([`Options::preconditioner_omits`]); its problem keeps them.
//! - The local search's trials never climb the staircase (an outlier added to a certified
//!   problem rarely leaves it tight), nor do the swap search's single rejections (its batch
//!   rejection does: the map moves far). With [`TlsOptions::latch_climbing`] (not the default),
//!   neither do a pass's steps after one climbed and still was not certified. Both *can* change
//!   the answer: the poses a step hands on are then a rank-1 point, not the rounded optimum of
//!   a higher rank (M3500 with random outliers at rate 0.5, 10 seeds: latched, three maps
//!   103-359 times their clean optimum; climbing, none, at twice the time).
//!
//! # What is certified, and what is not
//! The returned poses are the certified global optimum of the final problem (the report's
//! `certified`, bounds and $\lambda_{\min}$ are that problem's). That is the claim. Whether the
//! accepted set is the TLS problem's optimal set is *not* certified (TLS is combinatorial); the
//! report says how the final poses sit against the threshold
//! ([`RobustReport::accepted_above_threshold`], [`RobustReport::rejected_below_threshold`]).
//!
//! # Known inliers
//! Edges known to be inliers ([`crate::KnownInliers`]: by default the odometry, edges between
//! consecutive ids, as GTSAM's `GncParams::setKnownInliers`) keep weight 1 throughout and are
//! never truncated. Should the weighted graph fall apart (a pose whose every edge lost its
//! weight: possible with [`crate::KnownInliers::None`]), the edges that join the pieces again, known
//! ones first, then odometry, then the smallest residuals, keep weight 1
//! ([`RobustReport::reconnected`]).

use std::time::Instant;

use crate::error::Result;
use crate::model::graph::{component_labels, find, PoseGraph};
use crate::robust::{gnc, innovation, residual, GncStep, Robust, RobustReport, TlsOptions};
use crate::solver::{Objective, Options, Solution};

/// Truncated least squares by GNC with certified steps (module documentation). The returned
/// poses are the certified optimum of least squares on the accepted edges (for
/// [`Options::objective`]: the isotropic model or the file's chi-square); the report is that
/// problem's, with [`crate::Report::robust`] filled in and `m` the number of all edges.
///
/// # Errors
/// As [`crate::solve`]; [`crate::Error::InvalidOptions`] for bad [`TlsOptions`] and for a graph
/// with landmarks or priors (the robust model is of pose-to-pose edges).
pub fn solve_tls(graph: &PoseGraph, options: &Options, tls: &TlsOptions) -> Result<Solution> {
    options.check()?;
    if super::extended(graph) {
        return Err(super::pose_edges_only());
    }
    // One thread pool for every solve below (crate::solver::with_threads).
    crate::solver::with_threads(crate::solver::effective_threads(options.threads), || solve_tls_here(graph, options, tls))
}

fn solve_tls_here(graph: &PoseGraph, options: &Options, tls: &TlsOptions) -> Result<Solution> {
    let start = Instant::now();
    tls.check(graph)?;
    graph.validate()?;
    let c2 = tls.threshold;
    let known = tls.known(graph);
    let m = graph.m();
    // Every solve of GNC and of the search only decides its certificate (Options::decide_only);
    // the answer's problem is solved once more at the end with the caller's verification.
    let options_gnc = Options { robust: Robust::None, objective: Objective::Isotropic, decide_only: true, ..options.clone() };
    let gnc = Gnc { graph, known: &known, tls, options: options_gnc, start, solves: std::cell::Cell::new(0) };

    // Two starts (module documentation): GNC at the threshold as given, and with calibration,
    // when the loop closures it accepted put the noise scale s below CALIBRATION_BELOW, a
    // strict GNC at s c^2. Each start's accepted edges are settled (re-admission at c^2) and
    // improved by the local search; the one of lower TLS objective at c^2 is kept.
    let first = gnc.first_step()?;
    let nominal = gnc.pass(&first, c2, gnc::MU_FACTOR, c2)?;
    let (mut steps, mut iterations) = (nominal.steps.clone(), nominal.iterations);
    let nominal = gnc.accept(nominal, c2)?;
    // Nothing rejected: no outlier to calibrate against (and on exact data the scale is 0).
    let scale = if tls.calibrate && nominal.inlier.iter().any(|&a| !a) { gnc.noise_scale(&nominal) } else { None };
    let mut starts = vec![(nominal, 1.0)];
    if let Some(s) = scale.filter(|&s| s < CALIBRATION_BELOW) {
        let strict = gnc.pass(&first, c2 * s, gnc::MU_FACTOR, c2)?;
        steps.extend(strict.steps.iter().skip(1).cloned());
        iterations += strict.iterations;
        starts.push((gnc.accept(strict, c2)?, s));
    }
    let tls_at = |x: &Accepted| gnc::tls_objective(&x.r2, &known, c2);
    let mut best: Option<(Accepted, f64)> = None;
    // A start whose accepted set another start had, or reached by its search, would search
    // the same way (the settled optimum is unique): skipped.
    let mut searched: Vec<Vec<bool>> = Vec::new();
    let mut search_seconds = 0.0;
    for (start, s) in starts {
        if searched.contains(&start.inlier) {
            continue;
        }
        searched.push(start.inlier.clone());
        let t = Instant::now();
        let improved = gnc.improve(start, c2)?;
        search_seconds += t.elapsed().as_secs_f64();
        searched.push(improved.inlier.clone());
        if best.as_ref().is_none_or(|(b, _)| tls_at(&improved) < tls_at(b)) {
            best = Some((improved, s));
        }
    }
    let (chosen, noise_scale) = best.expect("the nominal start");
    // The swap search, on the answer only (from the other start it would mostly repeat it).
    let t = Instant::now();
    let chosen = gnc.swap(chosen, c2, SWAP_SOLVES_PER_GNC_SOLVE * iterations.max(1))?;
    search_seconds += t.elapsed().as_secs_f64();
    let acceptance_threshold = c2;
    let detection_threshold = c2 * noise_scale;
    let gnc_seconds = start.elapsed().as_secs_f64() - chosen.seconds;
    let t = Instant::now();
    let Accepted { inlier, solution, r2: _, reconnected, readmitted, local_moves, swap_moves, converged, mut weights, seconds } = chosen;
    let caller = gnc.remaining(&Options { robust: Robust::None, ..options.clone() });
    let solution = match options.objective {
        Objective::Chi2 => crate::objective::solve(&graph.with_edges(&inlier)?, &caller)?,
        // Warm from its optimum: the same poses, with the caller's verification.
        Objective::Isotropic => crate::solver::solve_from(&graph.with_edges(&inlier)?, &caller, &solution.poses)?,
    };
    let r2 = residual::residuals(graph, &solution.poses);
    let mut final_solution = solution;
    let final_seconds = seconds + t.elapsed().as_secs_f64();
    let above = (0..m).filter(|&e| inlier[e] && !known[e] && r2[e] > acceptance_threshold).count();
    let below = (0..m).filter(|&e| !inlier[e] && r2[e] <= acceptance_threshold).count();
    // The searches change labels after GNC: a re-admitted edge gets weight 1, an edge the swap
    // search rejected weight 0, so that weight >= 1/2 is the label.
    for (w, (&k, &a)) in weights.iter_mut().zip(known.iter().zip(&inlier)) {
        if k || (a && *w < 0.5) {
            *w = 1.0;
        } else if !a && *w >= 0.5 {
            *w = 0.0;
        }
    }
    let accepted = inlier.iter().filter(|&&a| a).count();
    let report = &mut final_solution.report;
    report.m = m;
    report.chi2 = crate::model::chi2::chi2(&graph.with_edges(&inlier)?, &final_solution.poses);
    report.timings.total = start.elapsed().as_secs_f64();
    report.robust = Some(RobustReport {
        kind: "tls",
        threshold: c2,
        noise_scale,
        detection_threshold,
        acceptance_threshold,
        tls_objective: gnc::tls_objective(&r2, &known, acceptance_threshold),
        known_inliers: known.iter().filter(|&&k| k).count(),
        accepted,
        rejected: m - accepted,
        reconnected,
        readmitted,
        local_moves,
        swap_moves,
        iterations,
        converged,
        steps_certified: steps.iter().all(|s| s.certified),
        accepted_above_threshold: above,
        rejected_below_threshold: below,
        inlier,
        weights,
        steps,
        gnc_seconds,
        final_seconds,
        search_seconds,
    });
    Ok(final_solution)
}

/// The strict start runs when the noise scale is below this ([`TlsOptions::calibrate`]).
pub const CALIBRATION_BELOW: f64 = 0.5;

/// The median of $\chi^2_3$ ([`residual::chi2_3_quantile`] of 1/2): what the median whitened
/// residual of inliers is when the information matrices are right.
pub const CHI2_3_MEDIAN: f64 = 2.365973884375338;

/// At most this many final solves (each re-admitting the rejected edges below the acceptance
/// threshold at the previous one's optimum).
pub const MAX_READMISSIONS: usize = 5;

/// One GNC run's result.
struct Pass {
    /// Final weights (binary when converged).
    weights: Vec<f64>,
    /// The last weighted problem's solution and its residuals.
    solution: Solution,
    r2: Vec<f64>,
    steps: Vec<GncStep>,
    iterations: usize,
    converged: bool,
}

/// Least squares on a set of accepted edges, with re-admission ([`Gnc::settle`]).
struct Settled {
    inlier: Vec<bool>,
    solution: Solution,
    r2: Vec<f64>,
    readmitted: usize,
}

/// At most this many moves of the local search (module documentation, step 4).
pub const MAX_LOCAL_MOVES: usize = 100;

/// A move of the local search tries this many rejected loop closures (module documentation,
/// step 4).
pub const LOCAL_SEARCH_CANDIDATES: usize = 10;

/// The local search ranks its candidates by innovation ([`Gnc::rank`]) when the problem it
/// moves from accepts at most this many loop closures (a graph of few, long loops, where a
/// residual says little about the cost of adding an edge; with many short loops the poses'
/// relative uncertainty is small and the two rankings nearly agree).
pub const INNOVATION_MAX_ACCEPTED: usize = 32;

/// ... and when the number of candidates times the number of unknowns is at most this (the
/// ranking makes four solves per candidate: MIT's 88 candidates at 2424 unknowns are 2e5).
pub const INNOVATION_MAX_WORK: usize = 20_000_000;

/// Ranked by innovation, the local search tries only candidates predicted to cost at most
/// this many times the threshold ([`Gnc::rank`]).
pub const INNOVATION_MARGIN: f64 = 2.0;

/// The swap search ([`Gnc::swap`]) also tries rejecting each accepted loop closure alone when
/// at most this many are accepted.
pub const SWAP_MAX_ACCEPTED: usize = 32;

/// The swap search's batch move rejects this many accepted loop closures together, the
/// costliest by deletion cost ([`Gnc::swap`]).
pub const SWAP_BATCH: usize = 10;

/// At most this many moves of the swap search ([`Gnc::swap`]).
pub const MAX_SWAP_MOVES: usize = 10;

/// The swap search ([`Gnc::swap`]) makes at most this many least-squares solves per GNC solve
/// of the two passes (each move it tries: a settle and a local search, about 12 solves).
pub const SWAP_SOLVES_PER_GNC_SOLVE: usize = 4;

/// A move is kept when it lowers the TLS objective by more than this (relative).
pub const MOVE_TOLERANCE: f64 = 1e-9;

/// Sorts `edges` by increasing residual `r2`, ties by index (the searches' order when nothing
/// is predicted).
fn by_residual(edges: &mut [usize], r2: &[f64]) {
    edges.sort_by(|&x, &y| r2[x].total_cmp(&r2[y]).then(x.cmp(&y)));
}

/// Whether a local-search move is kept: it lowers the TLS objective `current` to `value` by
/// more than [`MOVE_TOLERANCE`] (relative), and its least-squares problem is `certified`.
fn move_kept(value: f64, current: f64, certified: bool) -> bool {
    value < current * (1.0 - MOVE_TOLERANCE) && certified
}

/// A pass's final problem: least squares on its accepted edges.
struct Accepted {
    inlier: Vec<bool>,
    weights: Vec<f64>,
    solution: Solution,
    /// The residuals at `solution`'s poses.
    r2: Vec<f64>,
    reconnected: Vec<usize>,
    readmitted: usize,
    /// Moves the local search made ([`Gnc::improve`]).
    local_moves: usize,
    /// Moves the swap search made ([`Gnc::swap`]).
    swap_moves: usize,
    converged: bool,
    /// Seconds of the final solves.
    seconds: f64,
}

/// What every GNC pass of one solve shares.
struct Gnc<'a> {
    graph: &'a PoseGraph,
    known: &'a [bool],
    tls: &'a TlsOptions,
    /// The weighted problems' options (least squares, isotropic).
    options: Options,
    start: Instant,
    /// Least-squares solves of the searches so far ([`Gnc::settle_without`]).
    solves: std::cell::Cell<usize>,
}

impl Gnc<'_> {
    /// `options` with what is left of the time limit.
    fn remaining(&self, options: &Options) -> Options {
        let time_limit = options.time_limit.map(|t| (t - self.start.elapsed().as_secs_f64()).max(0.0));
        Options { time_limit, ..options.clone() }
    }

    /// The first step: least squares on the known inliers when they reach every pose, else on
    /// the odometry (edges between consecutive ids) when it does, else on every edge; its
    /// weights (1 on the edges solved, 0 elsewhere) and solution. The odometry is only a start
    /// here: unless known, its weights follow the residuals from the next step on.
    fn first_step(&self) -> Result<(Vec<f64>, Solution)> {
        let graph = self.graph;
        let odometry = graph.odometry();
        // The first subset whose graph reaches every pose (every edge does: the input is valid).
        let mut candidates = [self.known.to_vec(), odometry].into_iter().filter(|edges| edges.iter().any(|&k| k));
        let (subset, first) = loop {
            match candidates.next() {
                Some(edges) => {
                    let g = graph.with_edges(&edges)?;
                    if g.validate().is_ok() {
                        break (edges, g);
                    }
                }
                None => break (vec![true; graph.m()], graph.clone()),
            }
        };
        let solution = crate::solver::solve(&first, &self.options)?;
        Ok((subset.iter().map(|&k| f64::from(u8::from(k))).collect(), solution))
    }

    /// GNC at threshold `c2` ([`crate::robust::gnc`]) from a first step (weights and their
    /// solution), $\mu$ growing by `factor` per step.
    /// Stops when the weights are binary, or [`gnc::settled`] against `acceptance` (then the
    /// edges with residual below it get weight 1, the others 0).
    fn pass(&self, (first_weights, first): &(Vec<f64>, Solution), c2: f64, factor: f64, acceptance: f64) -> Result<Pass> {
        let (graph, known, tls) = (self.graph, self.known, self.tls);
        let mut weights = first_weights.clone();
        let mut solution = first.clone();
        let mut r2 = residual::residuals(graph, &solution.poses);
        let mut steps = vec![step_record(0.0, &weights, &solution, &r2, known, c2, 0.0)];
        let r2_max = (0..graph.m()).filter(|&e| !known[e]).map(|e| r2[e]).fold(0.0, f64::max);
        let mut mu = gnc::initial_mu(r2_max, c2);
        let (mut iterations, mut converged) = (0, mu.is_none());
        let mut climb_failed = false;
        while let Some(mu_k) = mu {
            for (w, (&r, &k)) in weights.iter_mut().zip(r2.iter().zip(known)) {
                *w = if k { 1.0 } else { gnc::tls_weight(r, mu_k, c2) };
            }
            if gnc::binary(&weights) {
                converged = true;
                break;
            }
            if gnc::settled(&weights, &r2, known, acceptance) {
                for (w, (&r, &k)) in weights.iter_mut().zip(r2.iter().zip(known)) {
                    *w = if k || r <= acceptance { 1.0 } else { 0.0 };
                }
                converged = true;
                break;
            }
            if iterations == tls.max_iterations {
                break;
            }
            let t = Instant::now();
            let weighted = weighted_graph(graph, &weights, known, &r2, tls.weight_floor)?;
            // With TlsOptions::latch_climbing, after a step that climbed the staircase and still
            // was not certified, no later step of the pass climbs (a weighted problem that still
            // carries outliers is often not tight: city10000's first 13 steps climbed to rank 2-3
            // for 452 s and certified none).
            let mut step_options = self.remaining(&self.options);
            if climb_failed && tls.latch_climbing {
                step_options.max_rank = step_options.initial_rank;
            }
            step_options.preconditioner_omits = Some(light_edges(graph, &weights, known));
            solution = crate::solver::solve_from(&weighted, &step_options, &solution.poses)?;
            climb_failed |= !solution.report.certified && solution.report.rank > step_options.initial_rank;
            r2 = residual::residuals(graph, &solution.poses);
            steps.push(step_record(mu_k, &weights, &solution, &r2, known, c2, t.elapsed().as_secs_f64()));
            iterations += 1;
            mu = Some(mu_k * factor);
        }
        Ok(Pass { weights, solution, r2, steps, iterations, converged })
    }

    /// The final problem of `pass`: least squares on the edges of weight at least 1/2 (kept
    /// connected), solved warm from the pass's poses, with re-admission ([`Gnc::settle`]).
    fn accept(&self, pass: Pass, threshold: f64) -> Result<Accepted> {
        let t = Instant::now();
        let mut inlier: Vec<bool> = pass.weights.iter().map(|&w| w >= 0.5).collect();
        let reconnected = reconnect(self.graph, &mut inlier, self.known, &pass.r2);
        let Settled { inlier, solution, r2, readmitted } = self.settle(inlier, &pass.solution.poses, threshold, true)?;
        let seconds = t.elapsed().as_secs_f64();
        Ok(Accepted { inlier, weights: pass.weights, solution, r2, reconnected, readmitted, local_moves: 0, swap_moves: 0, converged: pass.converged, seconds })
    }

    /// The local search on a final problem: a move re-admits the first
    /// [`LOCAL_SEARCH_CANDIDATES`] rejected loop closures of [`Gnc::rank`] (smallest residual,
    /// or smallest innovation on a problem of few loop closures) together, else one of them
    /// (in that order), and settles; the first move that lowers the TLS objective
    /// at `threshold` and whose problem is certified ([`move_kept`]) is kept, at most
    /// [`MAX_LOCAL_MOVES`] times. (One edge per move, a start that had rejected many inliers
    /// grew back by one solve per edge: the strict start of a City of 2000 poses with 561
    /// random outliers made the 100 moves allowed, 1.75 s of 3.0.) Re-admission by residual
    /// misses such edges: an inlier
    /// closing a long loop can have a residual far above the threshold at the optimum without
    /// it while adding it costs far less (the loop absorbs most of its error; MIT's loop
    /// closures came back at residuals up to 800 times the threshold).
    fn improve(&self, best: Accepted, threshold: f64) -> Result<Accepted> {
        self.improve_without(best, threshold, None, usize::MAX)
    }

    /// [`Gnc::improve`], never re-admitting the edge `tabu`, and making no move once the
    /// searches' solves reach `until` ([`Gnc::solves`]).
    fn improve_without(&self, mut best: Accepted, threshold: f64, tabu: Option<usize>, until: usize) -> Result<Accepted> {
        let t = Instant::now();
        let (graph, known) = (self.graph, self.known);
        let tls = |r2: &[f64]| gnc::tls_objective(r2, known, threshold);
        let mut current = tls(&best.r2);
        while best.local_moves < MAX_LOCAL_MOVES && self.solves.get() < until {
            let mut candidates: Vec<usize> = (0..graph.m()).filter(|&e| !best.inlier[e] && !known[e] && Some(e) != tabu).collect();
            let predicted = self.rank(&best, &mut candidates, threshold)?;
            candidates.truncate(LOCAL_SEARCH_CANDIDATES);
            let try_move = |trial_edges: &[usize]| -> Result<Option<(Settled, f64)>> {
                let mut inlier = best.inlier.clone();
                for &e in trial_edges {
                    inlier[e] = true;
                }
                // A trial does not climb the staircase: one edge added to a certified problem is
                // rarely tight once it is an outlier, and M3500's 489 random outliers made every
                // such trial climb to rank 2 and fail there (0.15 s each, 0.04 s at rank 1).
                let trial = self.settle_without(inlier, &best.solution.poses, threshold, false, tabu)?;
                let value = tls(&trial.r2);
                // A move must keep the accepted set's problem certified: the answer's certificate
                // is the product, and an accepted set whose least squares is not tight carries
                // an outlier (M3500 with 1954 random outliers, seed 2: a batch with outliers
                // lowered the TLS objective, left the final problem uncertified at rank 2 and
                // the map 42 times its clean optimum).
                Ok(move_kept(value, current, trial.solution.report.certified).then_some((trial, value)))
            };
            // First all candidates at once, then each alone: a start that rejected many
            // inliers (the strict start at a noise scale below 1) grows back by batches,
            // one solve for up to LOCAL_SEARCH_CANDIDATES edges.
            let mut moved = None;
            if candidates.len() > 1 {
                moved = try_move(&candidates)?.map(|(trial, value)| (trial, value, candidates.len()));
            }
            if moved.is_none() {
                let singles = if predicted { candidates.clone() } else { self.paying_alone(&best, &candidates, threshold)? };
                for &e in &singles {
                    if let Some((trial, value)) = try_move(&[e])? {
                        moved = Some((trial, value, 1));
                        break;
                    }
                }
            }
            let Some((trial, value, added)) = moved else { break };
            current = value;
            best.readmitted += trial.readmitted + added;
            best = Accepted { inlier: trial.inlier, solution: trial.solution, r2: trial.r2, local_moves: best.local_moves + 1, ..best };
        }
        best.seconds += t.elapsed().as_secs_f64();
        Ok(best)
    }

    /// Orders the local search's `candidates` (rejected loop closures); returns whether they
    /// were predicted. When `best`'s problem accepts at most [`INNOVATION_MAX_ACCEPTED`] loop
    /// closures and the ranking's work (candidates times unknowns) is at most
    /// [`INNOVATION_MAX_WORK`], by their innovation, the predicted cost of adding each alone to
    /// `best`'s problem ([`crate::robust::innovation`]), and a candidate predicted to cost more
    /// than [`INNOVATION_MARGIN`] times `threshold` is left out: adding it alone would not
    /// lower the TLS objective (it saves `threshold`), by a margin for the first-order
    /// prediction. Else (or when the information at `best` is not positive definite) by
    /// residual, none left out. Ties by index.
    fn rank(&self, best: &Accepted, candidates: &mut Vec<usize>, threshold: f64) -> Result<bool> {
        let (graph, known) = (self.graph, self.known);
        by_residual(candidates, &best.r2);
        let accepted = (0..graph.m()).filter(|&e| best.inlier[e] && !known[e]).count();
        let work = candidates.len().saturating_mul(3 * (graph.n() + graph.landmark_count()));
        if accepted > INNOVATION_MAX_ACCEPTED || work > INNOVATION_MAX_WORK {
            return Ok(false);
        }
        let Some(innovations) = self.innovations(best, candidates)? else { return Ok(false) };
        let limit = INNOVATION_MARGIN * threshold;
        let mut order: Vec<(f64, usize)> = innovations.into_iter().zip(candidates.iter().copied()).filter(|&(k, _)| k <= limit).collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        *candidates = order.into_iter().map(|(_, e)| e).collect();
        Ok(true)
    }

    /// The local search's `candidates` ranked by residual ([`Gnc::rank`] did not predict
    /// them) that are worth a trial alone, in their order: those whose innovation is at most
    /// [`INNOVATION_MARGIN`] times `threshold` (all when the information at `best` is not
    /// positive definite). Predicted only once the move's batch failed: most moves on graphs
    /// of many loop closures are batches (a start that rejected many inliers grows back), and
    /// on those graphs a move that finds nothing tried every candidate alone (CSAIL with 128
    /// random outliers: 10 solves per failed move, none of which could pay).
    fn paying_alone(&self, best: &Accepted, candidates: &[usize], threshold: f64) -> Result<Vec<usize>> {
        let limit = INNOVATION_MARGIN * threshold;
        Ok(match self.innovations(best, candidates)? {
            Some(innovations) => candidates.iter().zip(&innovations).filter(|&(_, &k)| k <= limit).map(|(&e, _)| e).collect(),
            None => candidates.to_vec(),
        })
    }

    /// The innovations of `candidates` against `best`'s problem at its optimum
    /// ([`innovation::innovations`]).
    fn innovations(&self, best: &Accepted, candidates: &[usize]) -> Result<Option<Vec<f64>>> {
        let problem = self.graph.with_edges(&best.inlier)?;
        Ok(innovation::innovations(self.graph, &problem, &best.solution.poses, &best.solution.landmarks, candidates))
    }

    /// The swap search after [`Gnc::improve`]: a move rejects accepted loop closures, settles
    /// without them and runs the local search ([`Gnc::improve_without`]); it is kept when the
    /// TLS objective at `threshold` falls and the problem is certified ([`move_kept`]), at most
    /// [`MAX_SWAP_MOVES`] times and while the search has made fewer than `budget` solves. The
    /// accepted loop closures are ranked by deletion cost ([`Gnc::swap_order`]: what the rest
    /// of the map pays for each); when at most [`SWAP_MAX_ACCEPTED`] are accepted a move first
    /// rejects each alone (barred from coming back), then the [`SWAP_BATCH`] costliest together
    /// (settled with the staircase allowed to climb, as the map then moves far; re-admission
    /// brings back those that fit). This is the move GNC and re-admission cannot make: an
    /// outlier the map bent to fits at a small residual, so no residual or weight singles it
    /// out, while the inliers it contradicts stay rejected, each too expensive to add alone
    /// (MIT with 9 random outliers, seed 7: one outlier accepted at $r^2 \approx 0$, five
    /// inliers rejected; rejecting it and then re-admitting them reaches the truth's TLS
    /// objective, 163.26 against 183.75; intel with 7065, seed 1: five outliers kept, the
    /// 2nd-6th costliest of 785 accepted loop closures; the batch move reaches the truth's
    /// TLS objective, 80203.8 against 80438.5).
    fn swap(&self, mut best: Accepted, threshold: f64, budget: usize) -> Result<Accepted> {
        let t = Instant::now();
        let (graph, known) = (self.graph, self.known);
        let tls = |r2: &[f64]| gnc::tls_objective(r2, known, threshold);
        let accepted = |a: &Accepted| (0..graph.m()).filter(|&e| a.inlier[e] && !known[e]).collect::<Vec<usize>>();
        let until = self.solves.get().saturating_add(budget);
        let mut current = tls(&best.r2);
        'moves: while best.swap_moves < MAX_SWAP_MOVES {
            let edges = accepted(&best);
            let few = edges.len() <= SWAP_MAX_ACCEPTED;
            let (order, by_cost) = self.swap_order(&best, edges)?;
            // On a problem of few loop closures each alone first (barred from coming back), then
            // the SWAP_BATCH costliest together (ranked by deletion cost): a batch that is the
            // first improving move can lead elsewhere (MIT with 180 random outliers, seed 1:
            // exact with singles first, 4198x its clean optimum with the batch first).
            let batch = (by_cost && order.len() > 1).then(|| order[..SWAP_BATCH.min(order.len())].to_vec());
            let singles = if few { order } else { Vec::new() };
            let trials = singles.into_iter().map(|f| (vec![f], Some(f))).chain(batch.into_iter().map(|b| (b, None)));
            for (dropped_edges, tabu) in trials {
                if self.solves.get() >= until {
                    break 'moves;
                }
                let mut inlier = best.inlier.clone();
                for &f in &dropped_edges {
                    inlier[f] = false;
                }
                // Not connected without them (a loop closure that reconnected the graph): skipped.
                if graph.with_edges(&inlier)?.validate().is_err() {
                    continue;
                }
                // A batch leaves the map far from the new optimum: its first solve may climb the
                // staircase (intel with 7065 random outliers, seed 1: at rank 1 the warm solve
                // stopped in a local minimum, uncertified, 267 above the true inliers' TLS).
                let climb = tabu.is_none();
                let Settled { inlier, solution, r2, readmitted } = self.settle_without(inlier, &best.solution.poses, threshold, climb, tabu)?;
                let dropped = Accepted {
                    inlier,
                    solution,
                    r2,
                    weights: best.weights.clone(),
                    reconnected: best.reconnected.clone(),
                    readmitted: 0,
                    local_moves: 0,
                    swap_moves: 0,
                    converged: best.converged,
                    seconds: 0.0,
                };
                let trial = self.improve_without(dropped, threshold, tabu, until)?;
                let value = tls(&trial.r2);
                if move_kept(value, current, trial.solution.report.certified) {
                    current = value;
                    best = Accepted {
                        inlier: trial.inlier,
                        solution: trial.solution,
                        r2: trial.r2,
                        readmitted: best.readmitted + readmitted + trial.readmitted,
                        local_moves: best.local_moves + trial.local_moves,
                        swap_moves: best.swap_moves + 1,
                        ..best
                    };
                    continue 'moves;
                }
            }
            break;
        }
        best.seconds += t.elapsed().as_secs_f64();
        Ok(best)
    }

    /// The order in which the swap search tries rejecting the accepted loop closures `edges`,
    /// and whether it is by cost: by decreasing deletion cost ([`innovation::deletion_costs`]:
    /// what the rest of the map pays for each, its own residual included) when the information
    /// at `best` is positive definite; else by increasing residual. Ties by index. An outlier
    /// the map bent to fits at a small residual and costs the rest much (intel with 7065
    /// random outliers, seed 1: the five kept are the 2nd-6th costliest of 785 accepted loop
    /// closures; MIT with 180, seed 2: outliers 877 and 895 at residuals 0.42 and 1.74, the 12th
    /// and 17th of 18 by residual).
    fn swap_order(&self, best: &Accepted, mut edges: Vec<usize>) -> Result<(Vec<usize>, bool)> {
        let problem = self.graph.with_edges(&best.inlier)?;
        match innovation::deletion_costs(self.graph, &problem, &best.solution.poses, &best.solution.landmarks, &edges) {
            Some(costs) => {
                let mut order: Vec<(f64, usize)> = costs.into_iter().zip(edges.iter().copied()).collect();
                order.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
                Ok((order.into_iter().map(|(_, e)| e).collect(), true))
            }
            None => {
                by_residual(&mut edges, &best.r2);
                Ok((edges, false))
            }
        }
    }

    /// Least squares on the edges `inlier`, solved warm from `poses`, then with the rejected
    /// edges below `threshold` at its optimum re-admitted, until none is left
    /// (at most [`MAX_READMISSIONS`] solves). Without `climb`, every solve stays at the first
    /// rank of the staircase.
    fn settle(&self, inlier: Vec<bool>, poses: &[crate::Pose], threshold: f64, climb: bool) -> Result<Settled> {
        self.settle_without(inlier, poses, threshold, climb, None)
    }

    /// [`Gnc::settle`], never re-admitting the edge `tabu`.
    fn settle_without(&self, mut inlier: Vec<bool>, poses: &[crate::Pose], threshold: f64, climb: bool, tabu: Option<usize>) -> Result<Settled> {
        let (graph, m) = (self.graph, self.graph.m());
        let mut options = self.remaining(&self.options);
        if !climb {
            options.max_rank = options.initial_rank;
        }
        let (mut readmitted, mut poses) = (0, poses.to_vec());
        let mut last = None;
        for _ in 0..MAX_READMISSIONS {
            let solution = crate::solver::solve_from(&graph.with_edges(&inlier)?, &options, &poses)?;
            self.solves.set(self.solves.get() + 1);
            let r2 = residual::residuals(graph, &solution.poses);
            let back: Vec<usize> = (0..m).filter(|&e| !inlier[e] && r2[e] <= threshold && Some(e) != tabu).collect();
            poses.clone_from(&solution.poses);
            last = Some((solution, r2));
            if back.is_empty() {
                break;
            }
            readmitted += back.len();
            for e in back {
                inlier[e] = true;
            }
        }
        let (solution, r2) = last.expect("MAX_READMISSIONS >= 1");
        Ok(Settled { inlier, solution, r2, readmitted })
    }

    /// The noise scale $s$ of a settled start: the median whitened residual of the loop closures
    /// (edges not known to be inliers) it accepted, over [`CHI2_3_MEDIAN`] (1 when the
    /// information matrices are right and the loop closures' residuals at the optimum were
    /// their noise). `None` when no loop closure was accepted. The known inliers are left out:
    /// the odometry's residuals are small whatever the noise. This scale is biased low by
    /// leverage (an optimum absorbs most of a long loop's error, so its loop closure's residual
    /// is smaller than its noise: MIT's median says 0.04 where the residual sum over the
    /// degrees of freedom, $\sum_e r_e^2 / (3(m - n + 1))$, says 1.0), which is why it only
    /// sets the strict start and never the threshold of the answer.
    fn noise_scale(&self, start: &Accepted) -> Option<f64> {
        let mut r2: Vec<f64> = (0..start.r2.len()).filter(|&e| start.inlier[e] && !self.known[e]).map(|e| start.r2[e]).collect();
        if r2.is_empty() {
            return None;
        }
        let mid = r2.len() / 2;
        let (_, median, _) = r2.select_nth_unstable_by(mid, f64::total_cmp);
        let s = *median / CHI2_3_MEDIAN;
        (s.is_finite() && s > 0.0).then_some(s)
    }
}

fn step_record(mu: f64, weights: &[f64], solution: &Solution, r2: &[f64], known: &[bool], c2: f64, seconds: f64) -> GncStep {
    let tol = gnc::WEIGHT_TOLERANCE;
    let accepted = weights.iter().filter(|&&w| w >= 1.0 - tol).count();
    let rejected = weights.iter().filter(|&&w| w == 0.0).count();
    GncStep {
        mu,
        accepted,
        fractional: weights.len() - accepted - rejected,
        rejected,
        objective: solution.report.objective,
        certified: solution.report.certified,
        tls_objective: gnc::tls_objective(r2, known, c2),
        rank: solution.report.rank,
        iterations: solution.report.iterations,
        seconds,
    }
}

/// A GNC step's preconditioner leaves out the edges of weight below this
/// ([`Options::preconditioner_omits`]): in the first steps every loop closure, outliers
/// included, carries a tiny weight, and random outliers make the factor nearly dense. Only the
/// work changes: the step's problem and certificate keep every edge. M3500 with 489 random
/// outliers, interleaved CPU (2 runs): 12.7 s without, 10.0 s at $10^{-3}$, 11.2 s at
/// $10^{-2}$ (more tCG iterations).
pub const PRECONDITIONER_OMITS_BELOW: f64 = 1e-3;

/// The pose pairs of the edges (not known inliers) whose weight is below
/// [`PRECONDITIONER_OMITS_BELOW`], for [`Options::preconditioner_omits`].
fn light_edges(graph: &PoseGraph, weights: &[f64], known: &[bool]) -> std::sync::Arc<std::collections::HashSet<(u64, u64)>> {
    let ids = graph.ids();
    let pairs = graph.edges().iter().enumerate().filter(|&(k, _)| !known[k] && weights[k] < PRECONDITIONER_OMITS_BELOW).map(|(_, e)| {
        let (a, b) = (ids[e.i], ids[e.j]);
        (a.min(b), a.max(b))
    });
    std::sync::Arc::new(pairs.collect())
}

/// The weighted problem of one GNC step: the edges with weight above `floor`, scaled to
/// $w_e(\kappa_e, \tau_e)$, and the edges needed to keep them connected at weight 1
/// ([`reconnect`]); the other edges leave the problem (and its sparsity pattern).
fn weighted_graph(graph: &PoseGraph, weights: &[f64], known: &[bool], r2: &[f64], floor: f64) -> Result<PoseGraph> {
    let mut kept: Vec<bool> = weights.iter().map(|&w| w > floor).collect();
    let added = reconnect(graph, &mut kept, known, r2);
    let scaled: Vec<(f64, f64)> = graph
        .edges()
        .iter()
        .enumerate()
        .map(|(k, e)| {
            let w = if added.binary_search(&k).is_ok() { 1.0 } else { weights[k].max(floor) };
            (w * e.kappa, w * e.tau)
        })
        .collect();
    graph.reweighted(&scaled)?.with_edges(&kept)
}

/// Makes the graph of the edges `keep` connected by adding rejected edges (setting `keep`):
/// first known inliers, then odometry (consecutive ids), then the rest by increasing residual
/// `r2`, each only when it joins two pieces (Kruskal). Returns the edges added, ascending.
fn reconnect(graph: &PoseGraph, keep: &mut [bool], known: &[bool], r2: &[f64]) -> Vec<usize> {
    let edges = graph.edges();
    let mut parent = component_labels(graph.n(), edges.iter().zip(keep.iter()).filter(|(_, &k)| k).map(|(e, _)| (e.i, e.j)));
    let root = find(&mut parent, 0);
    if (0..graph.n()).all(|v| find(&mut parent, v) == root) {
        return Vec::new();
    }
    let class = |k: usize| {
        let e = &edges[k];
        if known[k] {
            0
        } else if graph.is_odometry(e) {
            1
        } else {
            2
        }
    };
    let mut candidates: Vec<usize> = (0..edges.len()).filter(|&k| !keep[k]).collect();
    candidates.sort_by(|&a, &b| class(a).cmp(&class(b)).then(r2[a].total_cmp(&r2[b])).then(a.cmp(&b)));
    let mut added = Vec::new();
    for k in candidates {
        let (a, b) = (find(&mut parent, edges[k].i), find(&mut parent, edges[k].j));
        if a != b {
            parent[a] = b;
            keep[k] = true;
            added.push(k);
        }
    }
    added.sort_unstable();
    added
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Weights;

    /// A straight chain whose odometry turns `delta` too much per step, closed by a loop closure
    /// from its first pose to its last that measures the truth.
    fn bent_loop(n: u64, delta: f64) -> PoseGraph {
        let w = Weights::KappaTau { kappa: 100.0, tau: 100.0 };
        let mut g = PoseGraph::new("bent loop");
        for k in 0..n - 1 {
            g.add_edge(k, k + 1, 1.0, 0.0, delta, w).unwrap();
        }
        g.add_edge(0, n - 1, (n - 1) as f64, 0.0, 0.0, w).unwrap();
        g
    }

    /// The loop closure of [`bent_loop`] is far above the threshold at the odometry's optimum,
    /// so re-admission by residual leaves it out, while adding it costs less than the threshold
    /// (the loop absorbs its error): the local search brings it back, at a lower TLS objective,
    /// and ends at least squares on every edge.
    #[test]
    fn the_local_search_readmits_a_loop_closure_whose_loop_absorbs_it() {
        let g = bent_loop(40, 0.002);
        let tls = TlsOptions::default();
        let (known, c2) = (tls.known(&g), tls.threshold);
        let options = Options::default();
        let gnc = Gnc { graph: &g, known: &known, tls: &tls, options: options.clone(), start: Instant::now(), solves: std::cell::Cell::new(0) };
        let lc = g.m() - 1;
        let mut inlier = vec![true; g.m()];
        inlier[lc] = false;
        let odometry = crate::solver::solve(&g.with_edges(&inlier).unwrap(), &options).unwrap();
        let Settled { inlier, solution, r2, readmitted } = gnc.settle(inlier, &odometry.poses, c2, true).unwrap();
        let all = crate::solver::solve(&g, &options).unwrap().report.objective;
        assert!(!inlier[lc] && r2[lc] > 5.0 * c2 && readmitted == 0, "residual {} at the odometry's optimum", r2[lc]);
        assert!(all < c2, "least squares on every edge costs {all}");
        let before = gnc::tls_objective(&r2, &known, c2);
        let start = Accepted { inlier, weights: vec![1.0; g.m()], solution, r2, reconnected: Vec::new(), readmitted, local_moves: 0, swap_moves: 0, converged: true, seconds: 0.0 };
        let improved = gnc.improve(start, c2).unwrap();
        assert!(improved.inlier[lc]);
        assert_eq!((improved.local_moves, improved.readmitted), (1, 1));
        let after = gnc::tls_objective(&improved.r2, &known, c2);
        assert!(after < before && (after - all).abs() <= 1e-6 * all, "TLS {before} -> {after}, least squares {all}");
        // Nothing left to add: a second search makes no move.
        assert_eq!(gnc.improve(improved, c2).unwrap().local_moves, 1);
    }

    /// Twelve loop closures from pose 0 to the far end of a bent chain (each measures the
    /// truth), all rejected at the start and far above the threshold there: the search brings
    /// ten back in one move (one edge per move would take ten), after which the last two are
    /// below the threshold and re-admitted by residual; it ends at least squares on every edge.
    #[test]
    fn the_local_search_readmits_batches() {
        let w = Weights::KappaTau { kappa: 100.0, tau: 100.0 };
        let n = 40u64;
        let mut g = PoseGraph::new("bent fan");
        for k in 0..n - 1 {
            g.add_edge(k, k + 1, 1.0, 0.0, 0.002, w).unwrap();
        }
        for k in 0..12u64 {
            let j = n - 1 - k;
            g.add_edge(0, j, j as f64, 0.0, 0.0, w).unwrap();
        }
        let tls = TlsOptions::default();
        let (known, c2) = (tls.known(&g), tls.threshold);
        let options = Options::default();
        let gnc = Gnc { graph: &g, known: &known, tls: &tls, options: options.clone(), start: Instant::now(), solves: std::cell::Cell::new(0) };
        let inlier: Vec<bool> = (0..g.m()).map(|e| known[e]).collect();
        let odometry = crate::solver::solve(&g.with_edges(&inlier).unwrap(), &options).unwrap();
        let Settled { inlier, solution, r2, readmitted } = gnc.settle(inlier, &odometry.poses, c2, true).unwrap();
        assert_eq!(inlier.iter().filter(|&&a| a).count(), g.m() - 12, "re-admission by residual brings none back");
        let start = Accepted { inlier, weights: vec![1.0; g.m()], solution, r2, reconnected: Vec::new(), readmitted, local_moves: 0, swap_moves: 0, converged: true, seconds: 0.0 };
        let improved = gnc.improve(start, c2).unwrap();
        assert!(improved.inlier.iter().all(|&a| a));
        assert_eq!(improved.readmitted, 12);
        assert_eq!(improved.local_moves, 1, "one batch of ten");
        let all = crate::solver::solve(&g, &options).unwrap().report.objective;
        assert!((gnc::tls_objective(&improved.r2, &known, c2) - all).abs() <= 1e-6 * all);
    }

    /// A chain like [`bent_loop`]'s with more than [`INNOVATION_MAX_ACCEPTED`] short loop
    /// closures that agree with its odometry, its long loop closure (the truth, far above the
    /// threshold at the odometry's optimum, cheap to add) and `outliers` loop closures 25 m
    /// off, those two kinds rejected at the start. Returns the graph, the long loop closure
    /// and the start.
    fn many_loops_with_outliers(outliers: u64) -> (PoseGraph, usize, Vec<bool>) {
        let w = Weights::KappaTau { kappa: 100.0, tau: 100.0 };
        let (n, delta) = (40u64, 0.002);
        let mut g = PoseGraph::new("many loops");
        for k in 0..n - 1 {
            g.add_edge(k, k + 1, 1.0, 0.0, delta, w).unwrap();
        }
        // Two odometry steps composed, at weight 1: loop closures that agree with the chain (they
        // fit at the start) and barely stiffen it.
        let short = Weights::KappaTau { kappa: 1.0, tau: 1.0 };
        for k in 0..n - 2 {
            g.add_edge(k, k + 2, 1.0 + delta.cos(), delta.sin(), 2.0 * delta, short).unwrap();
        }
        let long = g.add_edge(0, n - 1, (n - 1) as f64, 0.0, 0.0, w).unwrap();
        let bad: Vec<usize> = (0..outliers).map(|k| g.add_edge(k, k + 20, 20.0, 25.0, 1.0, w).unwrap()).collect();
        let mut inlier = vec![true; g.m()];
        inlier[long] = false;
        for e in bad {
            inlier[e] = false;
        }
        (g, long, inlier)
    }

    /// On a problem of many loop closures the candidates are ranked by residual and a failed
    /// batch is followed by single trials only of candidates whose innovation pays
    /// ([`Gnc::paying_alone`]): with only outliers rejected, a move tries the batch and stops
    /// (one solve instead of one per candidate), and a cheap long loop closure among them is
    /// still tried alone and brought back.
    #[test]
    fn the_local_search_tries_alone_only_the_candidates_that_can_pay() {
        let tls = TlsOptions::default();
        let options = Options::default();
        for with_long in [false, true] {
            let outliers = 4;
            let (g, long, mut inlier) = many_loops_with_outliers(outliers);
            if !with_long {
                inlier[long] = true;
            }
            let (known, c2) = (tls.known(&g), tls.threshold);
            let gnc = Gnc { graph: &g, known: &known, tls: &tls, options: options.clone(), start: Instant::now(), solves: std::cell::Cell::new(0) };
            let first = crate::solver::solve(&g.with_edges(&inlier).unwrap(), &options).unwrap();
            let Settled { inlier, solution, r2, readmitted } = gnc.settle(inlier, &first.poses, c2, true).unwrap();
            let accepted = (0..g.m()).filter(|&e| inlier[e] && !known[e]).count();
            assert!(accepted > INNOVATION_MAX_ACCEPTED, "{accepted} accepted loop closures");
            assert_eq!(inlier[long], !with_long, "residual {}", r2[long]);
            let start = Accepted { inlier, weights: vec![1.0; g.m()], solution, r2, reconnected: Vec::new(), readmitted, local_moves: 0, swap_moves: 0, converged: true, seconds: 0.0 };
            let before = gnc.solves.get();
            let improved = gnc.improve(start, c2).unwrap();
            if with_long {
                assert!(improved.inlier[long] && improved.local_moves == 1, "the long loop closure comes back alone");
                assert_eq!(improved.inlier.iter().filter(|&&a| a).count(), g.m() - outliers as usize, "the outliers stay out");
            } else {
                assert_eq!(improved.local_moves, 0);
                assert_eq!(gnc.solves.get() - before, 1, "the batch only: no outlier is tried alone");
            }
        }
    }

    /// A straight 60-pose chain (exact odometry), four loop closures from poses 50..53 back to
    /// 0..3 that measure the truth, and one outlier from 5 to 45 (2 rad and 25 m off) that the
    /// chain bends to (its residual there: 0.05). Started from the outlier accepted and the four rejected (far above the
    /// threshold at that bent optimum), the local search cannot move (each addition fights the
    /// outlier); the swap search rejects the outlier, after which the four fit again, and ends
    /// at least squares on the truth's edges (TLS objective: the outlier's $\bar c^2$ alone).
    #[test]
    fn the_swap_search_rejects_an_outlier_that_blocks_a_group_of_inliers() {
        let w = Weights::KappaTau { kappa: 100.0, tau: 100.0 };
        let mut g = PoseGraph::new("blocked group");
        for k in 0..59u64 {
            g.add_edge(k, k + 1, 1.0, 0.0, 0.0, w).unwrap();
        }
        let group: Vec<usize> = (0..4u64).map(|k| g.add_edge(k, 50 + k, 50.0, 0.0, 0.0, w).unwrap()).collect();
        let outlier = g.add_edge(5, 45, 20.0, 15.0, 2.0, w).unwrap();
        let tls = TlsOptions::default();
        let (known, c2) = (tls.known(&g), tls.threshold);
        let options = Options::default();
        let gnc = Gnc { graph: &g, known: &known, tls: &tls, options: options.clone(), start: Instant::now(), solves: std::cell::Cell::new(0) };
        let mut inlier = vec![true; g.m()];
        for &e in &group {
            inlier[e] = false;
        }
        let bent = crate::solver::solve(&g.with_edges(&inlier).unwrap(), &options).unwrap();
        let Settled { inlier, solution, r2, readmitted } = gnc.settle(inlier, &bent.poses, c2, true).unwrap();
        assert!(inlier[outlier] && group.iter().all(|&e| !inlier[e] && r2[e] > c2), "the bent start: {:?}", group.iter().map(|&e| r2[e]).collect::<Vec<_>>());
        let before = gnc::tls_objective(&r2, &known, c2);
        let start = Accepted { inlier, weights: vec![1.0; g.m()], solution, r2, reconnected: Vec::new(), readmitted, local_moves: 0, swap_moves: 0, converged: true, seconds: 0.0 };
        let improved = gnc.improve(start, c2).unwrap();
        assert_eq!(improved.local_moves, 0, "adding inliers alone or together never pays while the outlier is accepted");
        let swapped = gnc.swap(improved, c2, usize::MAX).unwrap();
        assert_eq!(swapped.swap_moves, 1);
        assert!(!swapped.inlier[outlier] && group.iter().all(|&e| swapped.inlier[e]));
        assert!(swapped.solution.report.certified);
        let after = gnc::tls_objective(&swapped.r2, &known, c2);
        assert!(after < before && (after - c2).abs() <= 1e-6 * c2, "TLS {before} -> {after}");
    }

    /// A move is kept when it lowers the TLS objective by more than the tolerance and its
    /// problem is certified, never otherwise.
    #[test]
    fn a_move_needs_a_lower_objective_and_a_certificate() {
        assert!(move_kept(99.0, 100.0, true));
        assert!(!move_kept(99.0, 100.0, false));
        assert!(!move_kept(100.0, 100.0, true));
        assert!(!move_kept(100.0 * (1.0 - 0.5 * MOVE_TOLERANCE), 100.0, true));
        assert!(!move_kept(101.0, 100.0, true));
    }

    /// Poses 0..5 in a chain with a loop closure 0-4, and pose 9 joined to 5 by odometry (5-6 is
    /// not: ids 5 and 9) and two loop closures. With every edge of pose 9 dropped, the
    /// odometry-like edge between consecutive ids comes back first, then the smallest residual.
    #[test]
    fn reconnect_prefers_known_then_odometry_then_small_residuals() {
        let w = Weights::KappaTau { kappa: 1.0, tau: 1.0 };
        let mut g = PoseGraph::new("r");
        for k in 0..4u64 {
            g.add_edge(k, k + 1, 1.0, 0.0, 0.0, w).unwrap(); // edges 0..3
        }
        g.add_edge(0, 4, 4.0, 0.0, 0.0, w).unwrap(); // 4
        g.add_edge(4, 9, 1.0, 0.0, 0.0, w).unwrap(); // 5: not consecutive ids
        g.add_edge(2, 9, 3.0, 0.0, 0.0, w).unwrap(); // 6
        g.add_edge(9, 10, 1.0, 0.0, 0.0, w).unwrap(); // 7: odometry of pose 10
        let r2 = [0.0, 0.0, 0.0, 0.0, 0.0, 5.0, 2.0, 9.0];
        let known = [false; 8];
        // Pose 9 and 10 cut off: 6 (smaller residual than 5) joins 9; 7 (odometry) joins 10.
        let mut keep = [true, true, true, true, true, false, false, false];
        assert_eq!(reconnect(&g, &mut keep, &known, &r2), vec![6, 7]);
        assert_eq!(keep, [true, true, true, true, true, false, true, true]);
        // A known inlier goes first, whatever its residual.
        let mut keep = [true, true, true, true, true, false, false, false];
        let known = [false, false, false, false, false, true, false, false];
        assert_eq!(reconnect(&g, &mut keep, &known, &r2), vec![5, 7]);
        // Connected: nothing added.
        let mut keep = [true; 8];
        assert!(reconnect(&g, &mut keep, &known, &r2).is_empty());
    }
}
