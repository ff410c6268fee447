//! Local refinement of poses on the chi-square: Levenberg-Marquardt with our sparse Cholesky.
//!
//! Gauss-Newton model of $\chi^2$ around poses $p$ (module [`crate::model::chi2`]):
//! $\chi^2(p + \delta) \approx \chi^2(p) + 2g^\top\delta + \delta^\top H\delta$ with $g = \sum_e J_e^\top I_e e$ and
//! $H = \sum_e J_e^\top I_e J_e$, where $J_e$ stacks the residual's Jacobians with respect to the
//! two poses' $(x, y, \theta)$. One pose (the gauge pose: the fixed one, else the first) stays put,
//! which removes the three-dimensional null space of $H$ (a rigid motion of all poses changes no
//! residual) and keeps the output in the graph's gauge. Each step solves
//! $(H + \mu\,\operatorname{diag}(H))\,\delta = -g$ (Marquardt's scaling: invariant to the units of
//! positions and angles) by a sparse Cholesky factorization whose symbolic analysis is done once;
//! a step is taken only when it lowers $\chi^2$, so the refinement never increases it, and $\mu$
//! follows Nielsen's rule (shrink by $\max(1/3, 1 - (2\varrho - 1)^3)$ on success, double the
//! growth factor on failure; $\varrho$ the ratio of actual to predicted decrease).

use crate::base::HaltCheck;
use crate::error::{Error, Result};
use crate::linalg::{LowerCsc, SparseLlt};
use crate::model::chi2::{information_matrix, jacobians, mat_vec, quadratic_form, residual_from, wrap_angle};
use crate::model::graph::{Pose, PoseGraph};
use crate::model::ordering::{orderings, OrderingChoice, Permutation};

/// Options of [`levenberg_marquardt`].
#[derive(Clone, Debug)]
pub struct RefineOptions {
    /// Maximum Levenberg-Marquardt iterations (steps tried). Default 100.
    pub max_iterations: usize,
    /// Stop when an accepted step lowers $\chi^2$ by less than this fraction of it (Gauss-Newton
    /// converges quadratically near a minimum: the next step would gain about the square of
    /// this). Default `1e-10`.
    pub relative_decrease: f64,
    /// A certified lower bound on the chi-square minimum, if known: then the refinement also stops
    /// once the next decrease would change the gap $\chi^2 - $ `lower_bound` by less than
    /// [`RefineOptions::gap_fraction`] of it (further steps cannot change the reported gap
    /// visibly). Default `None`.
    pub lower_bound: Option<f64>,
    /// See [`RefineOptions::lower_bound`]. Default `1e-5`.
    pub gap_fraction: f64,
    /// Stop at once when $\chi^2$ is at or below this (its round-off level: a tree's, a
    /// noise-free graph's). Default 0.
    pub absolute_floor: f64,
    /// Fill-reducing ordering of the factorization (as [`crate::Options::ordering`]).
    pub ordering: OrderingChoice,
    /// Polled once per iteration; a halt stops the refinement with the best poses so far.
    pub halt: HaltCheck,
}

impl Default for RefineOptions {
    fn default() -> Self {
        RefineOptions {
            max_iterations: 100,
            relative_decrease: 1e-10,
            lower_bound: None,
            gap_fraction: 1e-5,
            absolute_floor: 0.0,
            ordering: OrderingChoice::Auto,
            halt: HaltCheck::default(),
        }
    }
}

/// The outcome of [`levenberg_marquardt`].
#[derive(Clone, Debug, serde::Serialize)]
pub struct Refined {
    /// The refined poses (by internal index), angles wrapped to $(-\pi, \pi]$.
    #[serde(skip)]
    pub poses: Vec<Pose>,
    /// $\chi^2$ at the start.
    pub start_chi2: f64,
    /// $\chi^2$ at the refined poses ($\le$ `start_chi2`).
    pub chi2: f64,
    /// Steps tried (factorizations).
    pub iterations: usize,
    /// Steps taken.
    pub accepted: usize,
    /// $\|\nabla\chi^2\|$ at the refined poses (the gauge pose excluded).
    pub gradient_norm: f64,
    /// Why it stopped.
    pub stop: RefineStop,
}

/// Why [`levenberg_marquardt`] stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RefineStop {
    /// An accepted step lowered $\chi^2$ by less than [`RefineOptions::relative_decrease`] of it
    /// or [`RefineOptions::gap_fraction`] of the gap (or the next step would: extrapolated from
    /// the last three decreases, or estimated with the last factor).
    Converged,
    /// No step lowers $\chi^2$ any more (the damping grew beyond any use).
    NoDecrease,
    /// [`RefineOptions::max_iterations`] reached.
    IterationLimit,
    /// [`RefineOptions::halt`] asked to stop.
    Halted,
}

/// The constants of one measurement that every evaluation of its residual needs (module
/// [`crate::model::chi2`] computes the same residual from scratch).
struct Measurement {
    i: usize,
    j: usize,
    /// $\cos\theta_z$, $\sin\theta_z$.
    cz: f64,
    sz: f64,
    dtheta: f64,
    /// $R(-\theta_z)t_z$.
    tz: [f64; 2],
    info: [[f64; 3]; 3],
}

/// The chi-square and its Gauss-Newton model, with one `sin_cos` per pose (not per edge) per
/// evaluation: $\theta_i + \theta_z$ by the angle-sum formulas.
struct Chi2Kernel {
    measurements: Vec<Measurement>,
}

impl Chi2Kernel {
    fn new(graph: &PoseGraph) -> Chi2Kernel {
        let measurements = graph
            .edges()
            .iter()
            .map(|e| {
                let (sz, cz) = e.dtheta.sin_cos();
                Measurement {
                    i: e.i,
                    j: e.j,
                    cz,
                    sz,
                    dtheta: e.dtheta,
                    tz: [cz * e.dx + sz * e.dy, -sz * e.dx + cz * e.dy],
                    info: information_matrix(e),
                }
            })
            .collect();
        Chi2Kernel { measurements }
    }

    fn angles(poses: &[Pose]) -> Vec<(f64, f64)> {
        poses.iter().map(|p| p.theta.sin_cos()).collect()
    }

    /// Residual, $(\sin, \cos)(\theta_i + \theta_z)$ and the lever $w$ ([`residual_from`]).
    fn residual(m: &Measurement, poses: &[Pose], angles: &[(f64, f64)]) -> ([f64; 3], (f64, f64), [f64; 2]) {
        let (si, ci) = angles[m.i];
        let sc = (si * m.cz + ci * m.sz, ci * m.cz - si * m.sz);
        let (e, w) = residual_from(m.tz, m.dtheta, sc, &poses[m.i], &poses[m.j]);
        (e, sc, w)
    }

    fn chi2(&self, poses: &[Pose]) -> f64 {
        let angles = Self::angles(poses);
        self.measurements.iter().map(|m| quadratic_form(&m.info, &Self::residual(m, poses, &angles).0)).sum()
    }
}

/// The Gauss-Newton system's sparse pattern: 3 unknowns per pose but the gauge pose, and for each
/// edge the positions of its Hessian entries in the lower triangle.
struct System {
    /// Slot of each pose (its unknowns are `3 slot .. 3 slot + 3`), `None` for the gauge pose.
    slot: Vec<Option<usize>>,
    matrix: LowerCsc<f64>,
    /// Per edge: positions of the blocks (i, i), (j, j) (lower triangle, row-major k >= l) and
    /// (i, j) (all nine entries, as rows of i's unknowns against j's), `usize::MAX` when absent.
    positions: Vec<[usize; 21]>,
    diagonal: Vec<usize>,
}

impl System {
    fn new(graph: &PoseGraph, anchor: usize) -> System {
        let n = graph.n();
        let mut slot = vec![None; n];
        let mut next = 0;
        for (k, s) in slot.iter_mut().enumerate() {
            if k != anchor {
                *s = Some(next);
                next += 1;
            }
        }
        let dim = 3 * next;
        let mut triplets = Vec::with_capacity(6 * dim + 9 * graph.m());
        for s in 0..next {
            for k in 0..3 {
                for l in 0..=k {
                    triplets.push((3 * s + k, 3 * s + l, 0.0));
                }
            }
        }
        for e in graph.edges() {
            if let (Some(si), Some(sj)) = (slot[e.i], slot[e.j]) {
                for k in 0..3 {
                    for l in 0..3 {
                        let (r, c) = (3 * si + k, 3 * sj + l);
                        triplets.push((r.max(c), r.min(c), 0.0));
                    }
                }
            }
        }
        let matrix = LowerCsc::from_triplets(dim, triplets);
        let at = |r: usize, c: usize| matrix.position(r.max(c), r.min(c)).expect("entry in the pattern");
        let positions = graph
            .edges()
            .iter()
            .map(|e| {
                let mut p = [usize::MAX; 21];
                let mut t = 0;
                for s in [slot[e.i], slot[e.j]] {
                    for k in 0..3 {
                        for l in 0..=k {
                            if let Some(s) = s {
                                p[t] = at(3 * s + k, 3 * s + l);
                            }
                            t += 1;
                        }
                    }
                }
                for k in 0..3 {
                    for l in 0..3 {
                        if let (Some(si), Some(sj)) = (slot[e.i], slot[e.j]) {
                            p[t] = at(3 * si + k, 3 * sj + l);
                        }
                        t += 1;
                    }
                }
                p
            })
            .collect();
        let diagonal = (0..dim).map(|d| at(d, d)).collect();
        System { slot, matrix, positions, diagonal }
    }

    /// Fills the Hessian $H$ into the matrix and returns the half-gradient $g$.
    fn assemble(&mut self, kernel: &Chi2Kernel, poses: &[Pose]) -> Vec<f64> {
        let mut g = vec![0.0; self.matrix.n()];
        let val = &mut self.matrix.val;
        val.iter_mut().for_each(|v| *v = 0.0);
        let angles = Chi2Kernel::angles(poses);
        for (e, p) in kernel.measurements.iter().zip(&self.positions) {
            let (r, sc, w) = Chi2Kernel::residual(e, poses, &angles);
            let (ji, jj) = jacobians(sc, w);
            let info = e.info;
            // I J_i and I J_j (3x3 each), and I r.
            let ij = |j: &[[f64; 3]; 3]| -> [[f64; 3]; 3] {
                let mut out = [[0.0; 3]; 3];
                for a in 0..3 {
                    for b in 0..3 {
                        out[a][b] = (0..3).map(|c| info[a][c] * j[c][b]).sum();
                    }
                }
                out
            };
            let (iji, ijj) = (ij(&ji), ij(&jj));
            let ir = mat_vec(&info, &r);
            // J_a^T I J_b entry (k, l) = sum_c J_a[c][k] (I J_b)[c][l].
            let block = |ja: &[[f64; 3]; 3], ijb: &[[f64; 3]; 3], k: usize, l: usize| -> f64 {
                (0..3).map(|c| ja[c][k] * ijb[c][l]).sum()
            };
            let mut t = 0;
            for (ja, ija) in [(&ji, &iji), (&jj, &ijj)] {
                for k in 0..3 {
                    for l in 0..=k {
                        if p[t] != usize::MAX {
                            val[p[t]] += block(ja, ija, k, l);
                        }
                        t += 1;
                    }
                }
            }
            for k in 0..3 {
                for l in 0..3 {
                    if p[t] != usize::MAX {
                        val[p[t]] += block(&ji, &ijj, k, l);
                    }
                    t += 1;
                }
            }
            for (pose, j) in [(e.i, &ji), (e.j, &jj)] {
                if let Some(s) = self.slot[pose] {
                    for k in 0..3 {
                        g[3 * s + k] += (0..3).map(|c| j[c][k] * ir[c]).sum::<f64>();
                    }
                }
            }
        }
        g
    }

    /// The order of the unknowns: an order of the poses expanded to their three unknowns
    /// (minimum degree on the pose graph is several times faster than on the $3\times$ larger
    /// scalar pattern, for the same fill): nested dissection from [`orderings`] for large
    /// graphs, else faer's AMD of the slots' pattern. `None` if neither is available.
    fn order(&self, graph: &PoseGraph, choice: OrderingChoice) -> Option<Permutation> {
        let n = graph.n();
        let slots = self.matrix.n() / 3;
        let poses: Vec<usize> = match orderings(graph, choice).laplacian {
            // The Laplacian's order omits pose n - 1: it goes last.
            Some(p) => p.fwd.iter().copied().chain(std::iter::once(n - 1)).filter_map(|p| self.slot[p]).collect(),
            None => {
                let mut triplets: Vec<(usize, usize, f64)> = (0..slots).map(|s| (s, s, 0.0)).collect();
                for e in graph.edges() {
                    if let (Some(a), Some(b)) = (self.slot[e.i], self.slot[e.j]) {
                        triplets.push((a.max(b), a.min(b), 0.0));
                    }
                }
                let pattern = LowerCsc::from_triplets(slots, triplets);
                let symbolic = SparseLlt::<f64>::analyze(&pattern, None).ok()?;
                match SparseLlt::<f64>::with_symbolic(symbolic).order() {
                    Some(order) => order.to_vec(),
                    None => (0..slots).collect(),
                }
            }
        };
        let fwd: Vec<usize> = poses.iter().flat_map(|&s| [3 * s, 3 * s + 1, 3 * s + 2]).collect();
        (fwd.len() == self.matrix.n()).then(|| Permutation::from_fwd(fwd))
    }
}

/// Refines `start` (poses by internal index) on the chi-square of `graph` (module
/// documentation), keeping the gauge pose (the fixed pose, else the first) where it is.
///
/// # Errors
/// [`Error::InvalidGraph`] when `start` does not have one finite pose per pose of `graph`;
/// [`Error::InvalidOptions`] for a graph with landmarks or priors (the chi-square here is of
/// pose-to-pose edges); [`Error::Numerical`] if the symbolic analysis fails (a bug).
pub fn levenberg_marquardt(graph: &PoseGraph, start: &[Pose], options: &RefineOptions) -> Result<Refined> {
    if super::extended(graph) {
        return Err(super::pose_edges_only());
    }
    crate::certify::check_poses(graph, start)?;
    let kernel = Chi2Kernel::new(graph);
    let mut poses = start.to_vec();
    let mut f = kernel.chi2(&poses);
    let start_chi2 = f;
    let finish = |poses: Vec<Pose>, f: f64, iterations, accepted, gradient_norm, stop| {
        let poses = poses.into_iter().map(|p| Pose { theta: wrap_angle(p.theta), ..p }).collect();
        Refined { poses, start_chi2, chi2: f, iterations, accepted, gradient_norm, stop }
    };
    // Nothing to refine at the round-off level (a tree's exact poses): no system to build.
    if f <= options.absolute_floor {
        return Ok(finish(poses, f, 0, 0, 0.0, RefineStop::Converged));
    }
    let mut system = System::new(graph, graph.fixed().unwrap_or(0));
    let dim = system.matrix.n();
    if dim == 0 {
        return Ok(finish(poses, f, 0, 0, 0.0, RefineStop::Converged));
    }
    let order = system.order(graph, options.ordering);
    // faer's own choice of a simplicial or supernodal factor: forcing supernodal (3x3 blocks)
    // was slower on CSAIL (6.2 -> 8.4 ms per refinement) and intel (7.0 -> 7.6 ms).
    let symbolic = SparseLlt::<f64>::analyze(&system.matrix, order.as_ref()).map_err(Error::Numerical)?;
    let mut llt = SparseLlt::<f64>::with_symbolic(symbolic);
    let mut g = system.assemble(&kernel, &poses);
    let hessian_diag: Vec<f64> = system.diagonal.iter().map(|&p| system.matrix.val[p]).collect();
    let mut diag = hessian_diag;
    let mut mu = 1e-8;
    let mut nu = 2.0;
    // The previous two accepted decreases (0: none yet).
    let mut last_decreases = [0.0f64; 2];
    let (mut iterations, mut accepted) = (0, 0);
    let norm = |g: &[f64]| 2.0 * g.iter().map(|v| v * v).sum::<f64>().sqrt();
    let mut stop = RefineStop::IterationLimit;
    while iterations < options.max_iterations {
        if f <= options.absolute_floor {
            stop = RefineStop::Converged;
            break;
        }
        if options.halt.poll().is_some() {
            stop = RefineStop::Halted;
            break;
        }
        iterations += 1;
        let floor = 1e-12 * diag.iter().cloned().fold(0.0, f64::max);
        // Damped matrix H + mu diag(H) (the undamped values are restored after the solve).
        let undamped: Vec<f64> = system.diagonal.iter().map(|&p| system.matrix.val[p]).collect();
        for (d, &p) in system.diagonal.iter().enumerate() {
            system.matrix.val[p] += mu * diag[d].max(floor);
        }
        let factored = llt.factor(&system.matrix).is_ok();
        for (d, &p) in system.diagonal.iter().enumerate() {
            system.matrix.val[p] = undamped[d];
        }
        if !factored {
            mu *= nu;
            nu *= 2.0;
            if mu > 1e20 {
                stop = RefineStop::NoDecrease;
                break;
            }
            continue;
        }
        let mut delta: Vec<f64> = g.iter().map(|v| -v).collect();
        llt.solve_in_place(faer::MatMut::from_column_major_slice_mut(&mut delta, dim, 1));
        // Predicted decrease of the model: -2 g.d - d.H d = -g.d + mu d.D d.
        let gd: f64 = g.iter().zip(&delta).map(|(a, b)| a * b).sum();
        let ddd: f64 = delta.iter().enumerate().map(|(d, v)| v * v * diag[d].max(floor)).sum();
        let predicted = -gd + mu * ddd;
        let candidate = step(&poses, &delta, &system.slot);
        let f_new = kernel.chi2(&candidate);
        if f_new.is_finite() && f_new < f {
            let decrease = f - f_new;
            let rho = if predicted > 0.0 { decrease / predicted } else { 1.0 };
            poses = candidate;
            f = f_new;
            accepted += 1;
            mu *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
            nu = 2.0;
            g = system.assemble(&kernel, &poses);
            diag = system.diagonal.iter().map(|&p| system.matrix.val[p]).collect();
            // Converged when this decrease, or the next one extrapolated from the last three
            // (d_k times the larger of the last two ratios of successive decreases: far from
            // the minimum one ratio can be tiny and the next one large, as on CSAIL), is below
            // the tolerance: saves the factorization that would only confirm it.
            let [d1, d2] = last_decreases;
            let next = if d1 > 0.0 && d2 > 0.0 { decrease * (decrease / d1).max(d1 / d2) } else { f64::INFINITY };
            last_decreases = [decrease, d1];
            let gap_tolerance = options.lower_bound.map_or(0.0, |lb| options.gap_fraction * (f - lb).max(0.0));
            let tolerance = (options.relative_decrease * f).max(gap_tolerance);
            if decrease <= tolerance || next <= tolerance {
                stop = RefineStop::Converged;
                break;
            }
            // The next step's decrease estimated with the factor just used (one triangular
            // solve, no factorization): -g.d for (H + mu D) d = -g. Below the tolerance, that
            // step is taken when it lowers chi2, and the refinement ends, saving the
            // factorization that would only confirm convergence.
            let mut chord: Vec<f64> = g.iter().map(|v| -v).collect();
            llt.solve_in_place(faer::MatMut::from_column_major_slice_mut(&mut chord, dim, 1));
            let estimate = -g.iter().zip(&chord).map(|(a, b)| a * b).sum::<f64>();
            if estimate <= tolerance {
                let candidate = step(&poses, &chord, &system.slot);
                let f_chord = kernel.chi2(&candidate);
                if f_chord < f {
                    poses = candidate;
                    f = f_chord;
                    accepted += 1;
                    g = system.assemble(&kernel, &poses);
                }
                stop = RefineStop::Converged;
                break;
            }
        } else {
            // A step below the resolution of chi-square: nothing more to gain.
            if predicted <= 1e-15 * f {
                stop = RefineStop::Converged;
                break;
            }
            mu *= nu;
            nu *= 2.0;
            if mu > 1e20 {
                stop = RefineStop::NoDecrease;
                break;
            }
        }
    }
    Ok(finish(poses, f, iterations, accepted, norm(&g), stop))
}

/// The poses moved by `delta` (three unknowns per slot).
fn step(poses: &[Pose], delta: &[f64], slot: &[Option<usize>]) -> Vec<Pose> {
    poses
        .iter()
        .zip(slot)
        .map(|(p, s)| match s {
            Some(s) => Pose { x: p.x + delta[3 * s], y: p.y + delta[3 * s + 1], theta: p.theta + delta[3 * s + 2] },
            None => *p,
        })
        .collect()
}
