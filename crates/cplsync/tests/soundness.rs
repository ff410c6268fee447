//! Issue 5, part 1: **no false certificate, whatever the input.** A harness that generates many
//! small random pose graphs (trees, paths, rings, random sparse, dense, heavy with parallel
//! edges; noise from none to extreme, rotation noise up to $\sigma_r = \pi$; weights log-uniform
//! anywhere in $[10^{-3}, 10^{12}]$, including graphs that mix huge and tiny weights and
//! KITTI-like graphs with $\kappa \approx 3\cdot10^6$), solves each with [`cplsync::solve`], and
//! judges the verdict against a dense Hermitian eigendecomposition of the explicitly formed
//! $S = \tilde Q - \Lambda$ at the final staircase iterate. It also runs [`cplsync::certify`] on
//! the solver's output, on the ground truth and on perturbed poses, and judges those verdicts the
//! same way.
//!
//! # The tolerance logic being checked (README, `solver.rs`, `staircase.rs`, `certify.rs`)
//! * $\eta = \max(\epsilon_\eta f/n,\ \epsilon_{\text{floor}} s)$ with $\epsilon_\eta = 10^{-7}$,
//!   $\epsilon_{\text{floor}} = 10^{-13}$, $f$ the cost of the verified point ($f_{\text{SDP}}$ of
//!   the final iterate for `solve`, $x^H\tilde Qx$ for `certify`) and $s$ the largest diagonal
//!   entry of $M = L(\tilde G^x) + \tilde\Sigma$ (`DataMatrix::scale`). Checked to round-off.
//! * `solve`: `certified` iff the sparse Cholesky factorization proves $S + \eta I \succ 0$
//!   (`levels.last().psd`) **and** $f(\hat x) - f_{\text{SDP}} \le 10^{-6} f(\hat x) + n\eta$.
//!   The equivalence itself is checked on every problem.
//! * `certify`: `certified` iff $S(x) + \eta I \succ 0$ is proven (then
//!   `lambda_min_lower_bound` $= -\eta$) and $f(\text{poses}) - x^H\tilde Qx \le 10^{-6} f + n\eta$.
//!
//! # What counts
//! * **False certificate** (asserted to be zero): `certified` although the dense
//!   $\lambda_{\min}(S) < -\eta - b$, or although the dense relaxation value
//!   $\operatorname{tr}(\tilde QYY^H)$ and an independently evaluated objective of the returned
//!   poses violate the gap condition by more than the reference's error, or although the
//!   certified claim "$f(\hat x) - f^* \le$ `suboptimality_bound`" is contradicted by a feasible
//!   point (the ground truth, a local refinement started from it, perturbed poses). $b$ is the
//!   resolution of the dense reference: twice the Frobenius distance between the dense $\tilde Q$
//!   of Eq. 16 (`common::dense_q_eq16`, SVD projector) and the library's implicit $\tilde Q$
//!   applied to the identity, plus $10^{-14}s$. Cases with
//!   $-\eta - b \le \lambda_{\min} < -\eta$ are counted as *ambiguous* and reported.
//!   Independently of $b$, every proven-PSD claim (of `solve` and of `certify`) is re-checked on
//!   the dense $(2n-1)\times(2n-1)$ matrix $K(\eta)$ of the full problem built from the residuals
//!   (`common::dense_augmented`): by Sylvester's law of inertia $K(\eta) \succ 0 \iff
//!   S + \eta I \succ 0$, so a negative eigenvalue of $K(\eta)$ beyond round-off
//!   ($64\epsilon\|K\|_F$) is a false certificate too. This check needs no dense $\tilde Q$ and so
//!   keeps its resolution when the weights span $10^{15}$.
//! * **False negative**: not certified although the dense $\lambda_{\min}(S) \ge -\eta/10$ and
//!   the rounded objective equals $f_{\text{SDP}}$ within the gap tolerance.
//! * Panics (caught per problem) and library errors on valid graphs are reported; panics are
//!   asserted to be zero.
//! * Also reported (not asserted): certificates whose `suboptimality_bound` exceeds 1e-3 of the
//!   objective, and certified solutions that a known feasible point beats by more than 0.1 %
//!   (possible without contradiction when $n\eta > f$); `certified_poses_are_not_beaten_by_a_known_feasible_point`
//!   asserts the latter on loopy graphs with weight ratios of at least 1e9 and currently fails.
//!
//! `solve` runs with `threads: Some(1)` so that the replayed staircase (`common::replay_staircase`)
//! is bitwise the one `solve` ran (checked: same $f_{\text{SDP}}$ and rank). Every problem comes
//! from a fixed seed; the CI test (`soundness_harness`) runs 2000 problems, the ignored
//! `soundness_harness_large` ten times as many (`cargo test --release --test soundness --
//! --ignored --nocapture`).

mod common;

use std::f64::consts::PI;
use std::fmt::Write as _;
use std::time::Instant;

use common::*;
use cplsync::relaxation::cost::PgoCost;
use cplsync::relaxation::factors::Factorizations;
use cplsync::linalg::{c64, CMat};
use cplsync::relaxation::optimizer::{trust_region, Objective, TrustRegionOptions};
use cplsync::model::problem::{Augmented, DataMatrix};
use cplsync::{certify, solve, Options, Pose, PoseGraph, Weights};
use faer::Mat;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

// ---------------------------------------------------------------------------------------------
// problem families
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Topology {
    /// Random spanning tree: f* = 0 whatever the noise.
    Tree,
    /// Odometry path (a tree).
    Path,
    /// One cycle through all poses.
    Ring,
    /// A backbone plus a few random loop closures.
    Sparse,
    /// A large fraction of all pairs measured.
    Dense,
    /// Many repeated measurements of the same pairs (parallel and reversed edges).
    Parallel,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum WeightModel {
    /// Log-uniform in [0.5, 100] (the generator's default), noise independent of the weights.
    Moderate,
    /// Log-uniform over the whole range [1e-3, 1e12], per weight.
    Wide,
    /// Every edge either tiny (1e-3..1e-1) or huge (1e9..1e12).
    Bimodal,
    /// All weights huge (1e9..1e12) or all tiny (1e-3..1e-2).
    Extreme,
    /// KITTI-like: odometry with the information matrix of kitti_05 (kappa ~ 2.9e6, tau ~ 670),
    /// weaker loop closures, noise matched to the weights (times a factor up to 30).
    Kitti,
    /// Log-uniform in [1e-3, 1e12] with noise matched to each edge's weight.
    Matched,
}

/// One generated problem and how it was made.
struct Case {
    problem: Problem,
    label: String,
    topology: Topology,
    model: WeightModel,
    options: Options,
}

const SIGMA_T: [f64; 6] = [0.0, 1e-3, 0.05, 0.3, 1.0, 3.0];
const SIGMA_R: [f64; 9] = [0.0, 1e-4, 0.01, 0.1, 0.3, 0.7, 1.2, 2.0, PI];

fn pick<T: Copy>(rng: &mut StdRng, v: &[T]) -> T {
    v[rng.gen_range(0..v.len())]
}


fn make_case(seed: u64) -> Case {
    let mut rng = StdRng::seed_from_u64(seed);
    // Mostly small n: the dense reference is O(n^3) and the CI budget is a minute.
    let n = match rng.gen_range(0..10) {
        0..=5 => rng.gen_range(3..=12),
        6..=8 => rng.gen_range(13..=30),
        _ => rng.gen_range(31..=60),
    };
    let topology = pick(
        &mut rng,
        &[Topology::Tree, Topology::Path, Topology::Ring, Topology::Sparse, Topology::Dense, Topology::Parallel],
    );
    let model = pick(
        &mut rng,
        &[
            WeightModel::Moderate,
            WeightModel::Wide,
            WeightModel::Bimodal,
            WeightModel::Extreme,
            WeightModel::Kitti,
            WeightModel::Matched,
        ],
    );
    let kind = pick(&mut rng, &[WeightKind::Information, WeightKind::KappaTau, WeightKind::Mixed]);
    let (extra, parallel, chain) = match topology {
        Topology::Tree => (0, 0, false),
        Topology::Path | Topology::Ring => (0, 0, true),
        Topology::Sparse => (rng.gen_range(1..=(n / 2).max(1)), rng.gen_range(0..=1), rng.gen_bool(0.5)),
        Topology::Dense => {
            let pairs = n * (n - 1) / 2;
            let extra = ((pairs as f64 * rng.gen_range(0.3..1.0)) as usize).min(240);
            (extra, rng.gen_range(0..=2), rng.gen_bool(0.5))
        }
        Topology::Parallel => (n / 4, rng.gen_range(n..=2 * n), rng.gen_bool(0.5)),
    };
    let spec = Spec {
        n,
        extra,
        parallel,
        sigma_t: 0.0,
        sigma_r: 0.0,
        weights: kind,
        initial: rng.gen_bool(0.5),
        chain,
        weight_range: (0.5, 100.0),
    };
    // The generator gives the ground truth, ids, initial estimates and the measured pairs.
    let base = generate(seed, &spec);
    let mut pairs = edge_pairs(&base.graph);
    if topology == Topology::Ring {
        let (a, b) = path_ends(&base.graph);
        pairs.push(if rng.gen_bool(0.5) { (a, b) } else { (b, a) });
    }
    let (st, sr) = (pick(&mut rng, &SIGMA_T), pick(&mut rng, &SIGMA_R));
    let factor = pick(&mut rng, &[0.0, 1.0, 3.0, 30.0]);
    let extreme_range = if rng.gen_bool(0.5) { (1e9, 1e12) } else { (1e-3, 1e-2) };
    // KITTI loop closures: 1e-3..1 of the odometry weights.
    let closure_scale = sample_log_uniform(&mut rng, (1e-3, 1.0));
    let path_like = chain;
    let mut edge = |rng: &mut StdRng, _k: usize, (a, b): (usize, usize)| -> (Weights, f64, f64) {
        match model {
            WeightModel::Moderate => (sample_weights(rng, kind, (0.5, 100.0)), st, sr),
            WeightModel::Wide => (sample_weights(rng, kind, (1e-3, 1e12)), st, sr),
            WeightModel::Bimodal => {
                let range = if rng.gen_bool(0.5) { (1e-3, 1e-1) } else { (1e9, 1e12) };
                (sample_weights(rng, kind, range), st, sr)
            }
            WeightModel::Extreme => (sample_weights(rng, kind, extreme_range), st, sr),
            WeightModel::Kitti => {
                // kitti_05's odometry information matrix, kappa = 2 I33 = 2.93e6, tau = 670.
                let odometry = [578.06794, -38.672012, 1294.346036, 812.320619, 446.082688, 1464942.228944];
                let backbone = path_like && (a as i64 - b as i64).abs() == 1 || !path_like && rng.gen_bool(0.7);
                let info = if backbone { odometry } else { odometry.map(|v| v * closure_scale) };
                let w = Weights::Information(info);
                let (kappa, tau) = (2.0 * info[5], 2.0 * (info[0] * info[3] - info[1] * info[1]) / (info[0] + info[3]));
                (w, factor / tau.sqrt(), factor * (2.0 / kappa).sqrt())
            }
            WeightModel::Matched => {
                let kappa = sample_log_uniform(rng, (1e-3, 1e12));
                let tau = sample_log_uniform(rng, (1e-3, 1e12));
                let w = Weights::KappaTau { kappa, tau };
                (w, (factor / tau.sqrt()).min(10.0), (factor * (2.0 / kappa).sqrt()).min(PI))
            }
        }
    };
    let problem = remeasure(&base, seed, &pairs, &mut edge);
    // Mostly the default staircase; sometimes a short one, so that uncertified outcomes (and
    // PSD-but-not-tight ones) are exercised too.
    let mut options = match rng.gen_range(0..8) {
        0 => Options { initial_rank: 1, max_rank: 3, ..replayable() },
        1 => Options { initial_rank: 2, max_rank: 2, ..replayable() },
        _ => replayable(),
    };
    // Half the problems (odd seeds) with the tangent preconditioner at rank 1, which `Auto`
    // keeps for large graphs: it changes the iterates, never what may be certified.
    if seed % 2 == 1 {
        options.rank1_preconditioner = cplsync::Rank1Preconditioner::Tangent;
    }
    // ... and sometimes other tolerances (`--tolerance`, the floor, the gap), which move the
    // boundary the certificate is decided at.
    match rng.gen_range(0..10) {
        0 => options.eta_relative = pick(&mut rng, &[1e-3, 1e-5, 1e-10]),
        1 => options.eta_floor = pick(&mut rng, &[1e-10, 1e-15]),
        2 => options.gap_tolerance = pick(&mut rng, &[1e-3, 1e-9]),
        _ => {}
    }
    let (sig_t, sig_r) = match model {
        WeightModel::Kitti | WeightModel::Matched => (format!("matched x{factor}"), String::new()),
        _ => (format!("sigma_t {st}"), format!(" sigma_r {sr:.4}")),
    };
    let label = format!(
        "seed {seed} n={n} m={} {topology:?} {model:?} {kind:?} {sig_t}{sig_r} ranks {}..{} rank-1 {:?} eta_rel {:e} floor {:e} gap {:e}",
        problem.graph.m(),
        options.initial_rank,
        options.max_rank,
        options.rank1_preconditioner,
        options.eta_relative,
        options.eta_floor,
        options.gap_tolerance
    );
    Case { problem, label, topology, model, options }
}

// ---------------------------------------------------------------------------------------------
// statistics
// ---------------------------------------------------------------------------------------------

#[derive(Default)]
struct Stats {
    problems: usize,
    certified: usize,
    /// Pinned certificates that proved their shift (checked against the dense minor).
    pinned: usize,
    /// solve: psd proven but the rounding gap too large / psd not proven.
    not_tight: usize,
    not_psd: usize,
    false_certificates: Vec<String>,
    false_negatives: Vec<String>,
    ambiguous: Vec<String>,
    /// Ambiguous cases that the dense K(eta) check does not resolve either.
    ambiguous_unresolved: usize,
    /// Certified with a relative suboptimality bound above 1e-3 (objective above round-off).
    weak_certificates: usize,
    /// Certified although a known feasible point is better by more than 0.1 %: the claim
    /// "optimal within suboptimality_bound" is true (the bound is large) but empty. Loopy graphs
    /// here; trees (f* = 0, where the solver drifts in round-off) are counted in `beaten_trees`.
    vacuous_certificates: Vec<String>,
    beaten_trees: usize,
    /// Certified, but `lower_bound` (f_sdp) above the objective of a feasible point.
    lower_bound_above_feasible: Vec<String>,
    /// Dense K(eta) checks of proven-PSD claims (solve and certify), and the smallest
    /// lambda_min(K(eta)) / ||K||_F seen.
    k_checks: usize,
    min_k_margin: f64,
    /// Everything else that contradicts the documented behaviour (asserted empty).
    failures: Vec<String>,
    panics: Vec<String>,
    errors: Vec<String>,
    max_lambda_err: f64,
    max_band_over_eta: f64,
    /// Problems where the dense reference cannot resolve eta (band > eta).
    coarse_reference: usize,
    min_certified_margin: f64,
    max_rel_suboptimality: f64,
    // certify
    certify_checks: usize,
    certify_certified: usize,
    certify_false_certificates: Vec<String>,
    certify_false_negatives: Vec<String>,
    certify_ambiguous: usize,
    certify_rejects_certified_solve: Vec<String>,
    certify_max_lambda_err: f64,
    // per family: (problems, certified)
    by_topology: std::collections::BTreeMap<Topology, (usize, usize)>,
    by_model: std::collections::BTreeMap<WeightModel, (usize, usize)>,
}

impl Stats {
    fn new() -> Stats {
        Stats { min_certified_margin: f64::INFINITY, min_k_margin: f64::INFINITY, ..Default::default() }
    }

    fn merge(&mut self, o: Stats) {
        self.problems += o.problems;
        self.certified += o.certified;
        self.not_tight += o.not_tight;
        self.not_psd += o.not_psd;
        self.false_certificates.extend(o.false_certificates);
        self.false_negatives.extend(o.false_negatives);
        self.ambiguous.extend(o.ambiguous);
        self.ambiguous_unresolved += o.ambiguous_unresolved;
        self.weak_certificates += o.weak_certificates;
        self.vacuous_certificates.extend(o.vacuous_certificates);
        self.beaten_trees += o.beaten_trees;
        self.lower_bound_above_feasible.extend(o.lower_bound_above_feasible);
        self.k_checks += o.k_checks;
        self.pinned += o.pinned;
        self.min_k_margin = self.min_k_margin.min(o.min_k_margin);
        self.failures.extend(o.failures);
        self.panics.extend(o.panics);
        self.errors.extend(o.errors);
        self.max_lambda_err = self.max_lambda_err.max(o.max_lambda_err);
        self.max_band_over_eta = self.max_band_over_eta.max(o.max_band_over_eta);
        self.coarse_reference += o.coarse_reference;
        self.min_certified_margin = self.min_certified_margin.min(o.min_certified_margin);
        self.max_rel_suboptimality = self.max_rel_suboptimality.max(o.max_rel_suboptimality);
        self.certify_checks += o.certify_checks;
        self.certify_certified += o.certify_certified;
        self.certify_false_certificates.extend(o.certify_false_certificates);
        self.certify_false_negatives.extend(o.certify_false_negatives);
        self.certify_ambiguous += o.certify_ambiguous;
        self.certify_rejects_certified_solve.extend(o.certify_rejects_certified_solve);
        self.certify_max_lambda_err = self.certify_max_lambda_err.max(o.certify_max_lambda_err);
        for (k, (a, b)) in o.by_topology {
            let e = self.by_topology.entry(k).or_default();
            e.0 += a;
            e.1 += b;
        }
        for (k, (a, b)) in o.by_model {
            let e = self.by_model.entry(k).or_default();
            e.0 += a;
            e.1 += b;
        }
    }
}

// ---------------------------------------------------------------------------------------------
// dense references
// ---------------------------------------------------------------------------------------------

/// Frobenius norm of the difference of two dense matrices.
fn fro_distance(a: &Mat<c64>, b: &Mat<c64>) -> f64 {
    fro_diff(a, b)
}

fn rotations(poses: &[Pose]) -> Vec<c64> {
    poses.iter().map(|p| p.rotation()).collect()
}

/// Local minimum of (QP) on C_1^n found by the trust-region method at rank 1 from `x0`:
/// a feasible point, so its objective bounds the optimum from above.
fn refine_rank1(g: &PoseGraph, q: &DataMatrix, x0: &[c64]) -> f64 {
    let pre = Factorizations::new(Augmented::new(q).expect("augmented"), 1e-4 * q.mean_scale(), usize::MAX)
        .expect("Q + delta I > 0");
    let cost = PgoCost::new(q, 1, &pre);
    let start = cost.evaluate(CMat::from_column(x0.to_vec()));
    let opts = TrustRegionOptions {
        gradient_tolerance: 1e-10 * (start.cost.abs() + 1e-6 * q.scale()),
        ..Default::default()
    };
    let res = trust_region(&cost, cost.manifold(), start, &opts);
    let x = res.point.y.column(0);
    let rho = q.translations(&x);
    let poses: Vec<Pose> = rho.iter().zip(&x).map(|(r, z)| Pose::from_complex(*r, *z)).collect();
    objective_matrix_form(g, &poses)
}

/// The independent check of a proven-PSD claim: the smallest eigenvalue of the dense K(eta)
/// (`common::dense_augmented`), relative to ||K||_F. Negative beyond round-off means
/// S + eta I is not positive definite.
fn k_margin(g: &PoseGraph, lambda: &[f64], eta: f64) -> f64 {
    let k = dense_augmented(g, lambda, eta);
    eigenvalues(&k)[0] / fro(&k)
}

/// Round-off resolution of `k_margin`.
const K_TOL: f64 = 64.0 * f64::EPSILON;

/// Deterministic perturbation of poses by about `size` (radians and metres).
fn perturb(poses: &[Pose], size: f64, seed: u64) -> Vec<Pose> {
    let mut rng = StdRng::seed_from_u64(seed);
    poses
        .iter()
        .map(|p| Pose {
            x: p.x + size * sample_normal(&mut rng),
            y: p.y + size * sample_normal(&mut rng),
            theta: wrap(p.theta + size * sample_normal(&mut rng)),
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// one problem
// ---------------------------------------------------------------------------------------------

/// Checks a proven pinned certificate (module relaxation::pinned) against the dense $S$ at the
/// rotations of `poses`: its minor without the pinned row and column must be at least
/// $-$shift (within the dense reference's resolution `band`, widened by the multipliers'
/// disagreement between the two dense constructions `qd` and `qi`). Returns what is wrong, if
/// anything, and the module's bound recomputed from the dense $S$ and residual.
fn check_pinned(
    qd: &Mat<c64>,
    qi: &Mat<c64>,
    band: f64,
    poses: &[Pose],
    pc: &cplsync::relaxation::pinned::PinnedCertificate,
) -> (Option<String>, f64) {
    let n = poses.len();
    let xm = CMat::from_column(rotations(poses));
    let lam_x = dense_lambda(qd, &xm);
    let lam_xi = dense_lambda(qi, &xm);
    let band_x = band + 2.0 * lam_x.iter().zip(&lam_xi).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    let s_x = s_matrix(qd, &lam_x);
    let skip = |i: usize| if i < pc.pinned { i } else { i + 1 };
    let minor = Mat::<c64>::from_fn(n - 1, n - 1, |i, j| s_x[(skip(i), skip(j))]);
    let minor_min = if n > 1 { eigenvalues(&minor)[0] } else { 0.0 };
    let problem = (minor_min < -pc.shift - band_x).then(|| {
        format!("pinned certificate claims S_-a >= -{:e}, dense minimum {minor_min:e} (band {band_x:e})", pc.shift)
    });
    let sx = &s_x * &to_mat(&xm);
    let residual = (0..n).map(|i| sx[(i, 0)].norm_sqr()).sum::<f64>().sqrt();
    let m1 = (n - 1) as f64;
    (problem, dense_cost(qd, &xm) - 4.0 * m1 * pc.shift - 4.0 * m1.sqrt() * residual)
}

fn check_case(seed: u64, stats: &mut Stats) {
    let case = make_case(seed);
    let Case { problem: p, label, topology, model, options: o } = &case;
    let g = &p.graph;
    let n = g.n();
    let nf = n as f64;
    stats.problems += 1;
    let sol = match solve(g, o) {
        Ok(s) => s,
        Err(e) => {
            stats.errors.push(format!("{label}: solve failed: {e}"));
            return;
        }
    };
    let r = &sol.report;
    let q = DataMatrix::with_ordering(g, o.ordering).expect("data matrix (solve built it)");
    let scale = q.scale();
    let st = replay_staircase(g, &q, o);
    if st.point.cost.to_bits() != r.lower_bound.to_bits() || st.point.y.ncols() != r.rank {
        stats.failures.push(format!(
            "{label}: staircase replay differs from solve (f_sdp {:e} vs {:e}, rank {} vs {})",
            st.point.cost,
            r.lower_bound,
            st.point.y.ncols(),
            r.rank
        ));
        return;
    }
    let qd = dense_q_eq16(g);
    let qi = implicit_q_dense(&q);
    // Resolution of the dense reference: two independent constructions of Q disagree by this.
    let band = 2.0 * fro_distance(&qd, &qi) + 1e-14 * scale;
    let y = &st.point.y;
    let lambda = &st.point.lambda;
    let dense_lam = dense_lambda(&qd, y);
    let lam_err = lambda.iter().zip(&dense_lam).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    let band = band + 2.0 * lam_err;
    let dense_min = eigenvalues(&s_matrix(&qd, lambda))[0];
    let f_sdp_dense = dense_cost(&qd, y);
    let eta = r.eta;
    stats.max_band_over_eta = stats.max_band_over_eta.max(band / eta);
    if band > eta {
        stats.coarse_reference += 1;
    }

    // The documented formulas, recomputed.
    let eta_want = (o.eta_relative * r.lower_bound.abs() / nf).max(o.eta_floor * scale);
    if (eta - eta_want).abs() > 1e-12 * eta_want {
        stats.failures.push(format!("{label}: eta {eta:e} != max(1e-7 f/n, 1e-13 s) = {eta_want:e}"));
    }
    let psd = r.levels.last().map_or(false, |l| l.psd);
    let tight = r.objective - r.lower_bound <= o.gap_tolerance * r.objective.abs() + nf * eta;
    // ... or the pinned certificate proved its shift (relaxation::pinned) ...
    // ... and the proven bound must be meaningful (Options::max_relative_bound): the plain
    // test's with an exact rounding, or the pinned certificate's own.
    let meaningful = |bound: f64, f: f64| {
        bound <= o.max_relative_bound * f.abs() + 1e3 * f64::EPSILON * nf * scale
    };
    let plain_bound = (r.lower_bound + nf * r.lambda_min_lower_bound.min(0.0)).max(0.0);
    let pinned_proven = r
        .pinned
        .as_ref()
        .is_some_and(|pc| pc.proven && meaningful((r.objective - pc.dual_bound).max(0.0), r.objective));
    let want = psd && tight && meaningful((r.objective - plain_bound).max(0.0), r.objective) || pinned_proven;
    if r.certified != want {
        stats.failures.push(format!(
            "{label}: certified = {} but psd = {psd}, tight = {tight}, pinned = {pinned_proven}",
            r.certified
        ));
    }
    let f_ind = objective_matrix_form(g, &sol.poses);
    let f_tol = 1e-9 * f_ind.abs() + 1e-15 * p.weight_sum();
    if (f_ind - r.objective).abs() > f_tol {
        stats.failures.push(format!("{label}: report.objective {:e} != objective of the poses {f_ind:e}", r.objective));
    }
    if (r.lambda_min_lower_bound - dense_min) > band {
        stats.failures.push(format!(
            "{label}: proven lambda_min_lower_bound {:e} above dense lambda_min {dense_min:e} (band {band:e})",
            r.lambda_min_lower_bound
        ));
    }
    let lerr = (r.lambda_min - dense_min).abs() / scale;
    stats.max_lambda_err = stats.max_lambda_err.max(lerr);
    if lerr > 1e-6 {
        stats.failures.push(format!(
            "{label}: lambda_min {:e} vs dense {dense_min:e} ({lerr:.1e} of the scale)",
            r.lambda_min
        ));
    }

    // Feasible points bound f* from above: the truth, a local refinement from it, perturbed poses.
    let f_truth = objective_matrix_form(g, &p.truth);
    let noisy = f_truth > 1e-12 * p.weight_sum();
    let f_local = if noisy { refine_rank1(g, &q, &p.true_rotations()) } else { f_truth };
    let f_feasible = f_truth.min(f_local);
    let tol = 1e-9 * f_feasible.abs() + band * nf + 1e-15 * p.weight_sum();
    // The dual bound is a lower bound on every feasible objective, and no better than the
    // exact dual value at the same multipliers or the trivial bound f* >= 0, whichever is larger.
    if r.dual_bound > f_feasible + tol {
        stats.failures.push(format!("{label}: dual bound {:e} above a feasible objective {f_feasible:e}", r.dual_bound));
    }
    let mut exact_dual = (f_sdp_dense + nf * dense_min.min(0.0)).max(0.0);
    // The pinned certificate's claim, against the dense S at the returned rotations: the
    // minor without the pinned row and column is above -shift, and its bound is the formula of
    // relaxation::pinned with the dense residual.
    if let Some(pc) = r.pinned.as_ref().filter(|pc| pc.proven) {
        stats.pinned += 1;
        let (problem, formula) = check_pinned(&qd, &qi, band, &sol.poses, pc);
        if let Some(problem) = problem {
            stats.failures.push(format!("{label}: {problem}"));
        }
        exact_dual = exact_dual.max(formula);
    }
    if r.dual_bound > exact_dual + tol + nf * band {
        stats.failures.push(format!("{label}: dual bound {:e} above the exact dual value {exact_dual:e}", r.dual_bound));
    }

    // The verdict.
    let gap_tol = o.gap_tolerance * f_ind.abs() + nf * eta;
    let e_topo = stats.by_topology.entry(*topology).or_default();
    e_topo.0 += 1;
    let e_model = stats.by_model.entry(*model).or_default();
    e_model.0 += 1;
    if r.certified {
        stats.certified += 1;
        stats.by_topology.get_mut(topology).unwrap().1 += 1;
        stats.by_model.get_mut(model).unwrap().1 += 1;
        if psd && tight {
            stats.min_certified_margin = stats.min_certified_margin.min((dense_min + eta) / scale);
        }
        if r.objective > 1e3 * nf * eta {
            stats.max_rel_suboptimality = stats.max_rel_suboptimality.max(r.relative_suboptimality_bound);
        }
        let mut why = String::new();
        // The plain test's claims (a pinned certificate's are checked above).
        let plain = psd && tight;
        let km = if plain { k_margin(g, lambda, eta) } else { 0.0 };
        if plain {
            stats.k_checks += 1;
            stats.min_k_margin = stats.min_k_margin.min(km);
        }
        if km < -K_TOL {
            let _ = write!(why, " dense K(eta) has eigenvalue {km:.3e} ||K||_F < 0;");
        }
        if !plain {
        } else if dense_min < -eta - band {
            let _ = write!(why, " dense lambda_min(S) {dense_min:.6e} < -eta - band = {:.6e};", -eta - band);
        } else if dense_min < -eta {
            stats.ambiguous.push(format!(
                "{label}: dense lambda_min {dense_min:.6e}, eta {eta:.3e}, band {band:.3e}; lambda_min(K(eta))/||K|| {km:.3e}"
            ));
            if km.abs() <= K_TOL {
                stats.ambiguous_unresolved += 1;
            }
        }
        // Objectives at round-off level (trees, noise-free graphs) make every bound look large.
        // (Residuals at round-off, ~1e-15 m or rad, give f ~ 1e-30 sum(weights).)
        let meaningful = r.objective > 1e-18 * p.weight_sum();
        if meaningful && r.relative_suboptimality_bound > 1e-3 {
            stats.weak_certificates += 1;
        }
        // A true but empty claim: "optimal within the bound" while a feasible point we know of
        // is better by more than 0.1 %.
        // README: lower_bound is "the optimum's lower bound once certified"; with the eta slack it
        // is one only up to n eta, so it can exceed a feasible objective.
        if r.lower_bound > f_feasible.min(r.objective) * (1.0 + o.gap_tolerance) + tol {
            stats.lower_bound_above_feasible.push(format!(
                "{label}: certified, lower_bound {:.9e} above a feasible objective {:.9e} (returned objective {:.9e}, n eta {:.3e})",
                r.lower_bound,
                f_feasible.min(r.objective),
                r.objective,
                nf * eta
            ));
        }
        let beaten = meaningful && f_feasible < r.objective * (1.0 - 1e-3) - 1e-18 * p.weight_sum();
        if beaten && matches!(topology, Topology::Tree | Topology::Path) {
            // f* = 0: the solver drifted in round-off (see degenerate.rs, trees).
            stats.beaten_trees += 1;
        } else if beaten {
            stats.vacuous_certificates.push(format!(
                "{label}: CERTIFIED with objective {:.6e}, but a feasible point has {f_feasible:.6e} \
                 ({:.1} % lower); suboptimality bound {:.3e} ({:.2}x the objective), f_sdp {:.6e}, \
                 n eta {:.3e} (eta = {:.0e} scale), rank {}, polished {}",
                r.objective,
                100.0 * (r.objective - f_feasible) / r.objective,
                r.suboptimality_bound,
                r.relative_suboptimality_bound,
                r.lower_bound,
                nf * eta,
                eta / scale,
                r.rank,
                r.polished
            ));
        }
        // The plain certificate claims exact recovery (the poses attain tr(QYY^H)) within the
        // documented tolerances; a pinned one claims only its bound, checked by the minor above
        // and against feasible points below.
        let gap_dense = f_ind - f_sdp_dense;
        if plain && gap_dense > gap_tol + nf * band + f_tol {
            let _ = write!(why, " f(poses) - tr(QYY^H) = {gap_dense:.6e} > gap tolerance {gap_tol:.6e};");
        }
        // Certified: f(poses) - f* <= suboptimality_bound, so no feasible point is lower.
        if r.objective - r.suboptimality_bound > f_feasible + tol {
            let _ = write!(
                why,
                " objective {:.9e} - bound {:.3e} above a feasible objective {f_feasible:.9e};",
                r.objective, r.suboptimality_bound
            );
        }
        if plain && r.suboptimality_bound > o.gap_tolerance * r.objective + 2.0 * nf * eta + tol {
            let _ = write!(why, " suboptimality bound {:.3e} larger than the tolerances allow;", r.suboptimality_bound);
        }
        if !why.is_empty() {
            stats.false_certificates.push(format!("{label}: FALSE CERTIFICATE:{why}"));
        }
    } else {
        if psd {
            stats.not_tight += 1;
        } else {
            stats.not_psd += 1;
        }
        if dense_min >= -eta / 10.0 && r.objective - r.lower_bound <= gap_tol {
            stats.false_negatives.push(format!(
                "{label}: not certified although dense lambda_min {dense_min:.3e} >= -eta/10 (eta {eta:.3e}) \
                 and f - f_sdp = {:.3e} <= {gap_tol:.3e} (psd {psd})",
                r.objective - r.lower_bound
            ));
        }
    }

    // certify: on solve's output, the truth, and perturbed poses.
    let size = pick(&mut StdRng::seed_from_u64(seed ^ 0xC0FFEE), &[1e-9, 1e-6, 1e-3, 0.1]);
    let sets: [(&str, Vec<Pose>); 4] = [
        ("solve output", sol.poses.clone()),
        ("truth", p.truth.clone()),
        ("perturbed output", perturb(&sol.poses, size, seed ^ 1)),
        ("perturbed truth", perturb(&p.truth, 0.1, seed ^ 2)),
    ];
    for (what, poses) in sets.iter() {
        let c = match certify(g, poses, o) {
            Ok(c) => c,
            Err(e) => {
                stats.errors.push(format!("{label}: certify({what}) failed: {e}"));
                continue;
            }
        };
        stats.certify_checks += 1;
        let x = rotations(poses);
        let xm = CMat::from_column(x.clone());
        let lam_x = dense_lambda(&qd, &xm);
        let lam_xi = dense_lambda(&qi, &xm);
        let lam_err = lam_x.iter().zip(&lam_xi).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let band_x = 2.0 * fro_distance(&qd, &qi) + 2.0 * lam_err + 1e-14 * scale;
        let dmin = eigenvalues(&s_matrix(&qd, &lam_x))[0];
        let xqx = dense_cost(&qd, &xm);
        let f_c = objective_matrix_form(g, poses);
        let lab = format!("{label} certify({what})");
        let eta_c = (o.eta_relative * c.objective_optimal_translations.abs() / nf).max(o.eta_floor * scale);
        if (c.eta - eta_c).abs() > 1e-12 * eta_c {
            stats.failures.push(format!("{lab}: eta {:e} != {eta_c:e}", c.eta));
        }
        let psd_c = c.lambda_min_lower_bound >= -c.eta;
        let meaningful_c =
            c.suboptimality_bound <= o.max_relative_bound * c.objective.abs() + 1e3 * f64::EPSILON * nf * scale;
        let tight_c = c.objective - c.objective_optimal_translations <= o.gap_tolerance * c.objective.abs() + nf * c.eta
            && meaningful_c;
        let pinned_c = c.pinned.as_ref().is_some_and(|pc| {
            pc.proven
                && (c.objective - pc.dual_bound).max(0.0)
                    <= o.max_relative_bound * c.objective.abs() + 1e3 * f64::EPSILON * nf * scale
        });
        if c.certified != (psd_c && tight_c || pinned_c) {
            stats.failures.push(format!(
                "{lab}: certified = {} but psd = {psd_c}, tight = {tight_c}, pinned = {pinned_c}",
                c.certified
            ));
        }
        let plain_c = psd_c && tight_c;
        if let Some(pc) = c.pinned.as_ref().filter(|pc| pc.proven) {
            let (problem, formula) = check_pinned(&qd, &qi, band_x, poses, pc);
            if let Some(problem) = problem {
                stats.failures.push(format!("{lab}: {problem}"));
            }
            if c.dual_bound > formula.max((xqx + nf * dmin.min(0.0)).max(0.0)) + nf * band_x + 1e-9 * xqx.abs() {
                stats.failures.push(format!("{lab}: dual bound {:e} above the pinned formula {formula:e}", c.dual_bound));
            }
        }
        if (c.objective - f_c).abs() > 1e-9 * f_c.abs() + 1e-15 * p.weight_sum() {
            stats.failures.push(format!("{lab}: objective {:e} != {f_c:e}", c.objective));
        }
        if c.lambda_min_lower_bound - dmin > band_x {
            stats.failures.push(format!(
                "{lab}: proven lambda_min_lower_bound {:e} above dense {dmin:e}",
                c.lambda_min_lower_bound
            ));
        }
        let le = (c.lambda_min - dmin).abs() / scale;
        stats.certify_max_lambda_err = stats.certify_max_lambda_err.max(le);
        if le > 1e-6 {
            stats.failures.push(format!("{lab}: lambda_min {:e} vs dense {dmin:e}", c.lambda_min));
        }
        let tol_c = 1e-9 * f_feasible.abs() + band_x * nf + 1e-15 * p.weight_sum();
        if c.dual_bound > f_feasible.min(r.objective) + tol_c {
            stats.failures.push(format!(
                "{lab}: dual bound {:e} above a feasible objective {:e}",
                c.dual_bound,
                f_feasible.min(r.objective)
            ));
        }
        let gap_c = o.gap_tolerance * f_c.abs() + nf * c.eta;
        if c.certified {
            stats.certify_certified += 1;
            let mut why = String::new();
            // The plain test's claims (a pinned certificate's are checked above).
            let km = if plain_c { k_margin(g, &lam_xi, c.eta) } else { 0.0 };
            if plain_c {
                stats.k_checks += 1;
                stats.min_k_margin = stats.min_k_margin.min(km);
            }
            if km < -K_TOL {
                let _ = write!(why, " dense K(eta) has eigenvalue {km:.3e} ||K||_F < 0;");
            }
            if !plain_c {
            } else if dmin < -c.eta - band_x {
                let _ = write!(why, " dense lambda_min(S(x)) {dmin:.6e} < -eta - band = {:.6e};", -c.eta - band_x);
            } else if dmin < -c.eta {
                stats.certify_ambiguous += 1;
            }
            if plain_c && f_c - xqx > gap_c + nf * band_x + 1e-9 * f_c.abs() {
                let _ = write!(why, " f - x^H Q x = {:.6e} > {gap_c:.6e};", f_c - xqx);
            }
            if c.objective - c.suboptimality_bound > f_feasible.min(r.objective) + tol_c {
                let _ = write!(why, " objective - bound above a feasible objective;");
            }
            if !why.is_empty() {
                stats.certify_false_certificates.push(format!("{lab}: FALSE CERTIFICATE:{why}"));
            }
        } else {
            if dmin >= -c.eta / 10.0 && tight_c {
                stats.certify_false_negatives.push(format!(
                    "{lab}: not certified although dense lambda_min {dmin:.3e} >= -eta/10 (eta {:.3e})",
                    c.eta
                ));
            }
            if *what == "solve output" && r.certified {
                stats.certify_rejects_certified_solve.push(format!(
                    "{lab}: solve certified these poses, certify does not (dense lambda_min {dmin:.3e}, eta {:.3e}, \
                     lower bound {:.3e}, tight {tight_c})",
                    c.eta, c.lambda_min_lower_bound
                ));
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// the harness
// ---------------------------------------------------------------------------------------------

fn run_harness(name: &str, seed0: u64, problems: usize) -> Stats {
    let clock = Instant::now();
    let workers = std::thread::available_parallelism().map_or(1, |k| k.get()).clamp(1, 8);
    let mut stats = Stats::new();
    let parts: Vec<Stats> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                s.spawn(move || {
                    let mut st = Stats::new();
                    for k in (w..problems).step_by(workers) {
                        let seed = seed0 + k as u64;
                        let mut local = Stats::new();
                        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                            check_case(seed, &mut local);
                        }));
                        if let Err(e) = outcome {
                            let msg = e
                                .downcast_ref::<String>()
                                .cloned()
                                .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                                .unwrap_or_default();
                            local.problems = 1;
                            local.panics.push(format!("{}: PANIC: {msg}", make_case(seed).label));
                        }
                        st.merge(local);
                    }
                    st
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("worker")).collect()
    });
    for part in parts {
        stats.merge(part);
    }
    let fc = stats.false_certificates.len();
    let fneg = stats.false_negatives.len();
    println!(
        "soundness: {} problems, {} certified ({} pinned certificates proven, checked densely), {fc} false certificates, \
         {fneg} false negatives (rate {:.4})",
        stats.problems,
        stats.certified,
        stats.pinned,
        fneg as f64 / stats.problems.max(1) as f64
    );
    println!(
        "  [{name}] seeds {seed0}..{}, {:.1} s on {workers} threads; uncertified: {} with S not proven PSD, {} PSD but \
         rounding gap; {} ambiguous (within the dense reference's resolution); {} solve errors; {} panics",
        seed0 + problems as u64,
        clock.elapsed().as_secs_f64(),
        stats.not_psd,
        stats.not_tight,
        stats.ambiguous.len(),
        stats.errors.len(),
        stats.panics.len()
    );
    println!(
        "  maxima: |lambda_min - dense|/scale {:.2e}; dense band/eta {:.2e} (band > eta in {} problems); min (dense lambda_min + eta)/scale over \
         certified {:.2e}; max relative suboptimality bound of certified (f > 1e3 n eta) {:.2e}",
        stats.max_lambda_err, stats.max_band_over_eta, stats.coarse_reference, stats.min_certified_margin, stats.max_rel_suboptimality
    );
    println!(
        "  certificates: {} with relative suboptimality bound > 1e-3; beaten by > 0.1 % by a known feasible point: {} loopy, {} trees (f* = 0); {} with lower_bound above a feasible objective; {} dense K(eta) \
         checks of proven-PSD claims, min lambda_min(K)/||K||_F {:.2e} (round-off {K_TOL:.1e}); {} ambiguous unresolved",
        stats.weak_certificates,
        stats.vacuous_certificates.len(),
        stats.beaten_trees,
        stats.lower_bound_above_feasible.len(),
        stats.k_checks,
        stats.min_k_margin,
        stats.ambiguous_unresolved
    );
    println!(
        "  certify: {} checks, {} certified, {} false certificates, {} false negatives, {} ambiguous, {} certified \
         solve outputs rejected; max |lambda_min - dense|/scale {:.2e}",
        stats.certify_checks,
        stats.certify_certified,
        stats.certify_false_certificates.len(),
        stats.certify_false_negatives.len(),
        stats.certify_ambiguous,
        stats.certify_rejects_certified_solve.len(),
        stats.certify_max_lambda_err
    );
    let fam = |m: &dyn Fn() -> Vec<String>| m().join(", ");
    println!(
        "  certified by topology: {}",
        fam(&|| stats.by_topology.iter().map(|(k, (a, b))| format!("{k:?} {b}/{a}")).collect())
    );
    println!(
        "  certified by weights: {}",
        fam(&|| stats.by_model.iter().map(|(k, (a, b))| format!("{k:?} {b}/{a}")).collect())
    );
    let show = |title: &str, v: &[String], limit: usize| {
        if !v.is_empty() {
            println!("  {title} ({}):", v.len());
            for s in v.iter().take(limit) {
                println!("    {s}");
            }
        }
    };
    show("FALSE CERTIFICATES", &stats.false_certificates, 50);
    show("certify FALSE CERTIFICATES", &stats.certify_false_certificates, 50);
    show("panics", &stats.panics, 50);
    show("failures", &stats.failures, 50);
    show("errors", &stats.errors, 20);
    show("false negatives", &stats.false_negatives, 20);
    show("certify false negatives", &stats.certify_false_negatives, 20);
    show("certify rejects certified solve output", &stats.certify_rejects_certified_solve, 20);
    show("ambiguous", &stats.ambiguous, 10);
    show("certified but beaten by a feasible point (loopy graphs)", &stats.vacuous_certificates, 20);
    show("certified with lower_bound above a feasible objective", &stats.lower_bound_above_feasible, 10);
    stats
}

fn assert_sound(stats: &Stats) {
    assert_eq!(stats.false_certificates.len(), 0, "false certificates from solve (see output)");
    assert_eq!(stats.certify_false_certificates.len(), 0, "false certificates from certify (see output)");
    assert!(stats.panics.is_empty(), "{} panics (see output)", stats.panics.len());
    assert!(stats.failures.is_empty(), "{} inconsistencies with the documented behaviour (see output)", stats.failures.len());
}

/// CI size: 2000 problems.
#[test]
fn soundness_harness() {
    let stats = run_harness("CI", 1_000_000, 2000);
    assert!(stats.problems >= 1000);
    assert_sound(&stats);
}

/// Ten times the CI size, on other seeds.
#[test]
#[ignore]
fn soundness_harness_large() {
    let stats = run_harness("large", 2_000_000, 20_000);
    assert_sound(&stats);
}

/// The generator families are what the harness claims (rings are rings, trees are trees, the
/// weight models span the documented ranges).
#[test]
fn harness_families_are_as_documented() {
    let (mut min_w, mut max_w) = (f64::INFINITY, 0.0f64);
    let mut kitti_kappa = 0.0f64;
    let mut seen = std::collections::BTreeSet::new();
    for seed in 0..400u64 {
        let c = make_case(seed);
        let g = &c.problem.graph;
        match g.validate() {
            Ok(()) => {}
            // Weight spreads beyond cplsync::model::graph::MAX_WEIGHT_RATIO are rejected by design.
            Err(cplsync::Error::InvalidGraph { message, .. }) if message.contains("weights span") => {}
            Err(e) => panic!("{}: {e}", c.label),
        }
        seen.insert((c.topology, c.model));
        match c.topology {
            Topology::Tree | Topology::Path => assert_eq!(g.m(), g.n() - 1, "{}", c.label),
            Topology::Ring => assert_eq!(g.m(), g.n(), "{}", c.label),
            _ => assert!(g.m() >= g.n() - 1),
        }
        for e in g.edges() {
            min_w = min_w.min(e.kappa.min(e.tau));
            max_w = max_w.max(e.kappa.max(e.tau));
            if c.model == WeightModel::Kitti {
                kitti_kappa = kitti_kappa.max(e.kappa);
            }
        }
    }
    assert!(seen.len() >= 30, "{} of 36 (topology, weights) families seen", seen.len());
    assert!(min_w < 1e-2 && max_w > 1e11, "weights span [{min_w:e}, {max_w:e}]");
    assert!((kitti_kappa - 2.0 * 1464942.228944).abs() < 1.0, "KITTI kappa {kitti_kappa}");
    println!("families: 400 cases, {} (topology, weights) combinations, weights in [{min_w:.2e}, {max_w:.2e}]", seen.len());
}


/// The dense K of `common::dense_augmented` is what the harness assumes: its Schur complement
/// onto the rotations is the dense Q of Eq. 16 (shifted), and its inertia matches S + sigma I.
#[test]
fn dense_augmented_reference_is_consistent() {
    let mut worst = 0.0f64;
    for seed in 0..40u64 {
        let c = make_case(seed);
        let g = &c.problem.graph;
        if g.n() > 30 {
            continue;
        }
        let n = g.n();
        let mut rng = StdRng::seed_from_u64(seed);
        let lambda: Vec<f64> = (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let sigma = 0.25;
        let k = dense_augmented(g, &lambda, sigma);
        let m = n - 1;
        let krr = Mat::<c64>::from_fn(m, m, |a, b| k[(a, b)]);
        let krx = Mat::<c64>::from_fn(m, n, |a, b| k[(a, m + b)]);
        let kxx = Mat::<c64>::from_fn(n, n, |a, b| k[(m + a, m + b)]);
        use faer::linalg::solvers::DenseSolveCore;
        let schur = &kxx - &krx.adjoint() * &(krr.partial_piv_lu().inverse() * &krx);
        let mut want = dense_q_eq16(g);
        for i in 0..n {
            want[(i, i)] += cz(sigma - lambda[i]);
        }
        let err = fro_diff(&schur, &want) / fro(&want);
        // Moderate weights only: with 1e15 weight ratios both references lose digits.
        if matches!(c.model, WeightModel::Moderate | WeightModel::Kitti) {
            worst = worst.max(err);
            assert!(err < 1e-8, "{}: Schur complement of K differs from Eq. 16 by {err:e}", c.label);
        }
        let neg_k = eigenvalues(&k).iter().filter(|&&v| v < 0.0).count();
        let ev = eigenvalues(&want);
        if ev.iter().all(|v| v.abs() > 1e-6 * fro(&want)) {
            let neg_s = ev.iter().filter(|&&v| v < 0.0).count();
            assert_eq!(neg_k, neg_s, "{}: inertia of K and S + sigma I differ", c.label);
        }
    }
    println!("dense K reference: max relative difference of its Schur complement from Eq. 16 {worst:.2e}");
}

/// **Known issue (fails):** with weights spanning many orders of magnitude, $\eta$ sits at its
/// floor $10^{-13}s$ and $n\eta$ can exceed $f$ itself; `solve` then reports `certified` (the CLI
/// prints "CERTIFIED globally optimal") for poses that a plain local refinement started from the
/// ground truth beats by tens of percent. The documented claim "optimal within
/// `suboptimality_bound`" stays true (the bound is larger than the objective), so this is not a
/// false certificate in the letter of the README, but it is an empty one: the rounding gap and
/// the staircase both stop at a tolerance $n\eta \gg f$, and the non-tight rounding is not even
/// refined (the refinement is skipped under the same slack).
///
/// The report's `lower_bound` (documented as "the optimum's lower bound once certified") is
/// likewise only a bound up to $n\eta$ and can exceed the objective of a feasible point.
///
/// The test scans loopy, noisy problems of the harness whose weights span at least 1e9 and asserts
/// that a certified solution is not beaten by more than 1 % by a known feasible point, and that
/// its `lower_bound` is not above a known feasible objective by more than the gap tolerance 1e-6.
#[test]
#[ignore = "known limitation (issue 5 note): with huge and tiny weights mixed, f can be below the \
            round-off level n * 1e3 eps max diag of the certificate, which is then valid but vacuous"]
fn certified_poses_are_not_beaten_by_a_known_feasible_point() {
    let mut beaten = Vec::new();
    let mut checked = 0;
    for seed in 1_000_000u64..1_002_000 {
        let c = make_case(seed);
        if matches!(c.topology, Topology::Tree | Topology::Path) {
            continue;
        }
        let g = &c.problem.graph;
        let (lo, hi) = g.edges().iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), e| {
            (lo.min(e.kappa.min(e.tau)), hi.max(e.kappa.max(e.tau)))
        });
        if hi / lo < 1e9 {
            continue;
        }
        let f_truth = objective_matrix_form(g, &c.problem.truth);
        if f_truth < 1e-15 * c.problem.weight_sum() {
            continue; // noise-free
        }
        let o = Options { threads: Some(1), ..Default::default() };
        let Ok(sol) = solve(g, &o) else { continue };
        let r = &sol.report;
        if !r.certified {
            continue;
        }
        checked += 1;
        let q = DataMatrix::new(g).unwrap();
        let f_local = refine_rank1(g, &q, &c.problem.true_rotations()).min(f_truth);
        // lower_bound (f_SDP) bounds f* only up to n eta; dual_bound is the rigorous bound.
        if r.dual_bound > f_local * (1.0 + 1e-9) {
            beaten.push(format!(
                "{}: CERTIFIED with dual_bound {:.9e} above a feasible objective {f_local:.9e} (returned {:.9e})",
                c.label.split(" ranks").next().unwrap_or(&c.label),
                r.dual_bound,
                r.objective
            ));
        }
        if f_local < 0.99 * r.objective - 1e-18 * c.problem.weight_sum() {
            beaten.push(format!(
                "{}: CERTIFIED objective {:.6e}, feasible point {f_local:.6e} ({:.0} % lower); \
                 suboptimality_bound {:.3e} = {:.1}x the objective, n eta {:.3e} (eta = 1e-13 scale)",
                c.label.split(" ranks").next().unwrap_or(&c.label),
                r.objective,
                100.0 * (1.0 - f_local / r.objective),
                r.suboptimality_bound,
                r.relative_suboptimality_bound,
                g.n() as f64 * r.eta
            ));
        }
    }
    println!(
        "{checked} certified loopy noisy problems with weight ratios >= 1e9 (default options); {} violations \
         (beaten by > 1 %, or lower_bound above a feasible objective):",
        beaten.len()
    );
    for b in &beaten {
        println!("  {b}");
    }
    assert!(beaten.is_empty(), "{} certified solutions contradicted by a known feasible point (see output)", beaten.len());
}

/// Prints solve's and certify's verdicts on one harness case, to investigate a failure:
/// `SEED=1000724 cargo test --release -p cplsync --test soundness -- --ignored debug_seed --nocapture`.
#[test]
#[ignore]
fn debug_seed() {
    let seed: u64 = std::env::var("SEED").unwrap().parse().unwrap();
    let case = make_case(seed);
    let g = &case.problem.graph;
    let sol = solve(g, &case.options).unwrap();
    let r = &sol.report;
    println!("solve: f {:e} lb {:e} dual {:e} bound {:e} rel {:e} certified {} psd-last {:?} pinned {:?} eta {:e} round_off {:e} polished {}", r.objective, r.lower_bound, r.dual_bound, r.suboptimality_bound, r.relative_suboptimality_bound, r.certified, r.levels.last().map(|l| l.psd), r.pinned, r.eta, r.round_off_level, r.polished);
    let c = certify(g, &sol.poses, &case.options).unwrap();
    println!("certify: f {:e} f_rot {:e} dual {:e} bound {:e} certified {} lmin {:e} lb {:e} pinned {:?}", c.objective, c.objective_optimal_translations, c.dual_bound, c.suboptimality_bound, c.certified, c.lambda_min, c.lambda_min_lower_bound, c.pinned);
}
