//! Issue 5, part 3: valid but degenerate pose graphs. Each is solved and certified with the
//! expected objective:
//!
//! * trees (any noise, rotation noise up to pi): $f^* = 0$ exactly, so the objective must be at
//!   round-off level, below $10^{-20}\sum_e(\kappa_e + \tau_e)$;
//! * two poses with one edge ($f^* = 0$), two poses with parallel edges (closed form for edges in
//!   one direction; an independent one-dimensional minimization when some are reversed), a pose
//!   whose only edges are parallel edges to one neighbour (its closed form);
//! * poses at identical positions (all translations zero);
//! * a graph whose chordal initialization is already optimal (rotation measurements exact,
//!   translation measurements consistent with perturbed positions);
//! * a noise-free ring;
//! * huge and tiny uniform weights: scaling all weights by 1e-6 or 1e6 scales the objective and
//!   changes neither the poses nor the certificate (bitwise for powers of two);
//! * ids spanning 0..=u64::MAX;
//! * determinism: solving twice gives bitwise identical poses and reports (timings excluded)
//!   and identical `write_g2o` bytes, sequentially and with the default thread count.

mod common;

use std::f64::consts::PI;

use common::*;
use cplsync::io::{parse_str, write_g2o};
use cplsync::{certify, solve, Options, PoseGraph, Solution, Weights};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn seq() -> Options {
    Options { threads: Some(1), ..Default::default() }
}

fn weight_sum(g: &PoseGraph) -> f64 {
    g.edges().iter().map(|e| e.kappa + e.tau).sum()
}

/// Certified, or (when f* = 0) the proven bound is at the round-off floor of the certificate,
/// n eta with eta = 1e-13 max diag: graphs whose weights are not uniform are then reported as
/// not certified by design (`Options::max_relative_bound`), yet their bound is round-off.
fn certified_or_at_round_off(g: &PoseGraph, r: &cplsync::Report) -> bool {
    r.certified
        || (r.objective <= 1e-20 * weight_sum(g) && r.suboptimality_bound <= 2.0 * g.n() as f64 * r.eta)
}

/// Solves, checks that the report is certified and self-consistent, that `certify` agrees on the
/// returned poses, and returns the solution.
fn solve_certified(g: &PoseGraph, label: &str) -> Solution {
    let sol = solve(g, &seq()).unwrap_or_else(|e| panic!("{label}: solve failed: {e}"));
    let r = &sol.report;
    assert!(
        certified_or_at_round_off(g, r),
        "{label}: not certified (lambda_min {:e}, eta {:e}, objective {:e}, lower bound {:e}, rank {})",
        r.lambda_min, r.eta, r.objective, r.lower_bound, r.rank
    );
    let f = objective_matrix_form(g, &sol.poses);
    assert!((f - r.objective).abs() <= 1e-9 * f.abs() + 1e-22 * weight_sum(g), "{label}: objective {} vs poses {f}", r.objective);
    assert!(r.dual_bound <= r.objective + 1e-9 * r.objective.abs() + g.n() as f64 * r.eta, "{label}: dual bound");
    assert!(sol.poses.iter().all(|p| p.x.is_finite() && p.y.is_finite() && p.theta.is_finite()));
    matrix_agrees(g, r, label);
    sol
}

/// The matrix (SE-Sync) relaxation of the same degenerate graph: solves without error, its dual
/// bound is sound, and when it certifies it is at the complex optimum. (It need not certify:
/// even two poses with parallel edges can make it loose, see `tests/matrix.rs`.)
fn matrix_agrees(g: &PoseGraph, c: &cplsync::Report, label: &str) {
    let opts = Options { relaxation: cplsync::Relaxation::Matrix, ..seq() };
    let m = solve(g, &opts).unwrap_or_else(|e| panic!("{label}: matrix solve failed: {e}")).report;
    let slack = 1e-9 * c.objective.abs() + 2.0 * g.n() as f64 * m.eta.max(c.eta);
    assert!(m.dual_bound <= c.objective + slack, "{label}: matrix dual bound {} above the optimum {}", m.dual_bound, c.objective);
    if m.certified {
        assert!((m.objective - c.objective).abs() <= 1e-7 * c.objective.abs() + slack, "{label}: matrix {} vs complex {}", m.objective, c.objective);
    }
    assert!(m.objective >= c.objective - slack || !c.certified, "{label}: matrix poses {} below the certified optimum {}", m.objective, c.objective);
}

/// f* = 0: the objective must be at round-off level.
fn assert_zero_objective(g: &PoseGraph, sol: &Solution, label: &str) -> f64 {
    let rel = sol.report.objective / weight_sum(g);
    assert!(rel < 1e-20, "{label}: objective {:e} = {rel:e} x sum of weights (f* = 0)", sol.report.objective);
    rel
}


// ---------------------------------------------------------------------------------------------
// trees
// ---------------------------------------------------------------------------------------------

/// **Fails (bug):** the chordal initialization of a tree is exact ($f \approx 10^{-29}$), but the
/// trust region keeps iterating in the round-off of $F$ (its gradient tolerance
/// $10^{-7}\max(F/\sqrt n, 10^{-12}s\sqrt n)$ is below the gradient's round-off ~ $\epsilon s$,
/// and the ratio's regularization `1e3 eps max(F, 1)` accepts noise steps), often until
/// `MaxIterations` (500), and drifts to $f$ ~ $10^{-16}\sum w$ (25 of 48 trees above
/// $10^{-20}\sum w$). The certificate (within $n\eta$) stays valid. Suggested fix: a round-off
/// floor for the gradient tolerance (~ $10^3\epsilon s\sqrt n$), or stop when the computed
/// decrease is below the round-off of $F$ (~ $\epsilon s n$) instead of relative to $|F|$.
#[test]
fn trees_have_zero_objective_whatever_the_noise() {
    let mut worst = 0.0f64;
    let mut tried = 0;
    let mut failures = Vec::new();
    for seed in 0..48u64 {
        let mut rng = StdRng::seed_from_u64(seed);
        let n = rng.gen_range(2..=40);
        let (st, sr) = [(0.0, 0.0), (0.1, 0.05), (1.0, 1.0), (3.0, 2.0), (0.5, PI), (10.0, PI)][seed as usize % 6];
        let kind = [WeightKind::Information, WeightKind::KappaTau, WeightKind::Mixed][seed as usize % 3];
        let spec = Spec::new(n).extra(0, 0).noise(st, sr).weights(kind).chain(seed % 2 == 0).initial(seed % 4 < 2);
        let p = generate(7000 + seed, &spec);
        let g = &p.graph;
        assert_eq!(g.m(), n - 1);
        tried += 1;
        let label = format!("seed {} tree n={n} noise ({st}, {sr}) {kind:?}", 7000 + seed);
        let sol = solve(g, &seq()).unwrap();
        let rel = sol.report.objective / weight_sum(g);
        worst = worst.max(rel);
        if !certified_or_at_round_off(g, &sol.report) || !(rel < 1e-20) {
            failures.push(format!(
                "{label}: certified {}, objective {:e} = {rel:.2e} x sum of weights, rank {}, iterations {}",
                sol.report.certified, sol.report.objective, sol.report.rank, sol.report.iterations
            ));
        }
    }
    println!("trees: {tried} problems; max objective / sum of weights {worst:.2e}; {} failures", failures.len());
    for f in &failures {
        println!("  {f}");
    }
    assert!(failures.is_empty(), "{} trees not solved to f* = 0 (see output)", failures.len());
}

// ---------------------------------------------------------------------------------------------
// two poses
// ---------------------------------------------------------------------------------------------

#[test]
fn two_poses_one_edge() {
    for (k, w) in [Weights::Information([4.0, 1.0, 0.5, 3.0, 0.25, 7.0]), Weights::KappaTau { kappa: 1e-3, tau: 1e6 }]
        .into_iter()
        .enumerate()
    {
        let mut g = PoseGraph::new("two");
        g.add_edge(10, 20, 1.5, -2.0, 3.0, w).unwrap();
        let label = format!("two poses, weights {k}");
        let sol = solve_certified(&g, &label);
        assert_zero_objective(&g, &sol, &label);
        // The gauge: pose 10 at the identity, pose 20 at the measurement.
        let p = sol.pose(20).unwrap();
        let err = (p.x - 1.5).abs().max((p.y + 2.0).abs()).max(wrap(p.theta - 3.0).abs());
        println!("{label}: pose error {err:.2e}, objective {:.2e}, {} iterations", sol.report.objective, sol.report.iterations);
        assert!(err < 1e-9, "{label}: pose 20 at {p:?}");
    }
}

/// Objective of two poses with parallel edges as a function of the heading of the second pose
/// (the first at the identity), with the translations optimal for it: measurements (dx, dy, dth,
/// kappa, tau, reversed).
fn two_pose_objective(edges: &[(f64, f64, f64, f64, f64, bool)], theta: f64) -> f64 {
    let x1 = cplsync::linalg::c64::new(theta.cos(), theta.sin());
    let one = cplsync::linalg::c64::new(1.0, 0.0);
    let mut f = 0.0;
    // translation targets for d = rho_1 - rho_0
    let (mut wsum, mut target) = (0.0, cplsync::linalg::c64::new(0.0, 0.0));
    let mut targets = Vec::new();
    for &(dx, dy, dth, kappa, tau, reversed) in edges {
        let xt = cplsync::linalg::c64::new(dth.cos(), dth.sin());
        let t = cplsync::linalg::c64::new(dx, dy);
        if !reversed {
            f += kappa * (xt - x1).norm_sqr(); // |x0 xt - x1|^2
            targets.push((t, tau)); // |d - x0 t|^2
        } else {
            f += kappa * (x1 * xt - one).norm_sqr(); // |x1 xt - x0|^2
            targets.push((-(x1 * t), tau)); // |rho0 - rho1 - x1 t|^2 = |d + x1 t|^2
        }
    }
    for &(t, tau) in &targets {
        wsum += tau;
        target += t * tau;
    }
    let d = target / wsum;
    for &(t, tau) in &targets {
        f += tau * (d - t).norm_sqr();
    }
    f
}

/// Global minimum over theta of `two_pose_objective`, by a fine grid and golden sections.
fn two_pose_minimum(edges: &[(f64, f64, f64, f64, f64, bool)]) -> f64 {
    let grid = 20_000;
    let (mut best, mut arg) = (f64::INFINITY, 0.0);
    for k in 0..grid {
        let t = -PI + 2.0 * PI * k as f64 / grid as f64;
        let f = two_pose_objective(edges, t);
        if f < best {
            best = f;
            arg = t;
        }
    }
    let h = 2.0 * PI / grid as f64;
    let (mut a, mut b) = (arg - 2.0 * h, arg + 2.0 * h);
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..200 {
        let c = b - phi * (b - a);
        let d = a + phi * (b - a);
        if two_pose_objective(edges, c) < two_pose_objective(edges, d) {
            b = d;
        } else {
            a = c;
        }
    }
    best.min(two_pose_objective(edges, 0.5 * (a + b)))
}

fn graph_of(edges: &[(f64, f64, f64, f64, f64, bool)]) -> PoseGraph {
    let mut g = PoseGraph::new("parallel");
    for &(dx, dy, dth, kappa, tau, reversed) in edges {
        let (a, b) = if reversed { (1, 0) } else { (0, 1) };
        g.add_edge(a, b, dx, dy, dth, Weights::KappaTau { kappa, tau }).unwrap();
    }
    g
}

#[test]
fn two_poses_with_parallel_edges_attain_the_closed_form_optimum() {
    let mut rng = StdRng::seed_from_u64(42);
    let mut worst = 0.0f64;
    let mut tried = 0;
    for case in 0..24 {
        let k = 2 + case % 5;
        let reversed_ok = case >= 12;
        let spread = [0.01, 0.3, 1.0, 2.5][case % 4];
        let edges: Vec<(f64, f64, f64, f64, f64, bool)> = (0..k)
            .map(|_| {
                (
                    1.0 + spread * rng.gen_range(-1.0..1.0),
                    spread * rng.gen_range(-1.0..1.0),
                    wrap(0.7 + spread * rng.gen_range(-1.0..1.0)),
                    sample_log_uniform(&mut rng, (0.1, 100.0)),
                    sample_log_uniform(&mut rng, (0.1, 100.0)),
                    reversed_ok && rng.gen_bool(0.5),
                )
            })
            .collect();
        let g = graph_of(&edges);
        let label = format!("two poses, {k} parallel edges (reversed allowed: {reversed_ok}), spread {spread}");
        let sol = solve_certified(&g, &label);
        let want = if edges.iter().all(|e| !e.5) {
            // closed form: f_rot = 2 sum kappa - 2 |sum kappa x_k|, f_tr = sum tau |t_k - t_mean|^2
            let (mut sk, mut zx, mut zy) = (0.0, 0.0, 0.0);
            let (mut st, mut mx, mut my) = (0.0, 0.0, 0.0);
            for &(dx, dy, dth, kappa, tau, _) in &edges {
                sk += kappa;
                zx += kappa * dth.cos();
                zy += kappa * dth.sin();
                st += tau;
                mx += tau * dx;
                my += tau * dy;
            }
            let (mx, my) = (mx / st, my / st);
            let f_tr: f64 = edges.iter().map(|&(dx, dy, _, _, tau, _)| tau * ((dx - mx).powi(2) + (dy - my).powi(2))).sum();
            let closed = 2.0 * sk - 2.0 * (zx * zx + zy * zy).sqrt() + f_tr;
            let search = two_pose_minimum(&edges);
            assert!((closed - search).abs() <= 1e-9 * closed.max(1e-12), "{label}: closed form {closed} vs search {search}");
            closed
        } else {
            two_pose_minimum(&edges)
        };
        let f = sol.report.objective;
        let err = (f - want).abs() / want.max(1e-300);
        worst = worst.max(err);
        assert!(err < 1e-7, "{label}: objective {f:.12e}, expected {want:.12e} (rel err {err:.1e})");
        tried += 1;
    }
    println!("two poses with parallel edges: {tried} problems; max relative error vs the closed form {worst:.2e}");
}

/// A leaf whose only edges are parallel edges to one neighbour, hanging off a tree: the tree
/// contributes 0 and the leaf exactly the two-pose optimum of its parallel edges.
#[test]
fn pose_with_only_parallel_edges_to_one_neighbour() {
    let mut worst = 0.0f64;
    for seed in 0..8u64 {
        let mut rng = StdRng::seed_from_u64(900 + seed);
        let n = 3 + 3 * seed as usize;
        let p = generate(900 + seed, &Spec::new(n).extra(0, 0).noise(0.2, 0.3).chain(seed % 2 == 0));
        let mut g = p.graph.clone();
        let anchor = g.ids()[rng.gen_range(0..n)];
        let leaf = u64::MAX - seed;
        let edges: Vec<(f64, f64, f64, f64, f64, bool)> = (0..3 + seed as usize % 3)
            .map(|_| {
                (
                    rng.gen_range(-2.0..2.0),
                    rng.gen_range(-2.0..2.0),
                    rng.gen_range(-PI..PI) * 0.3,
                    sample_log_uniform(&mut rng, (0.5, 50.0)),
                    sample_log_uniform(&mut rng, (0.5, 50.0)),
                    false,
                )
            })
            .collect();
        for &(dx, dy, dth, kappa, tau, _) in &edges {
            g.add_edge(anchor, leaf, dx, dy, dth, Weights::KappaTau { kappa, tau }).unwrap();
        }
        let label = format!("seed {}: tree of {n} + leaf with {} parallel edges", 900 + seed, edges.len());
        let sol = solve_certified(&g, &label);
        let want = two_pose_minimum(&edges);
        let err = (sol.report.objective - want).abs() / want;
        worst = worst.max(err);
        assert!(err < 1e-7, "{label}: objective {:.12e}, expected {want:.12e}", sol.report.objective);
    }
    println!("leaf with only parallel edges: 8 problems; max relative error {worst:.2e}");
}

// ---------------------------------------------------------------------------------------------
// identical positions, chordal already optimal, noise-free ring
// ---------------------------------------------------------------------------------------------

/// Every pose at the same position (headings differ): all translation measurements are zero.
#[test]
fn poses_with_identical_positions() {
    for seed in 0..8u64 {
        let n = 3 + 5 * seed as usize;
        let loopy = seed % 2 == 0;
        // Noise-free with loops, or rotation noise on a tree: f* = 0 either way.
        let spec = if loopy { Spec::new(n).extra(n, 2) } else { Spec::new(n).extra(0, 0).noise(0.0, 1.0) };
        let mut base = generate(1000 + seed, &spec);
        for t in &mut base.truth {
            t.x = 0.25;
            t.y = -4.0;
        }
        let pairs = edge_pairs(&base.graph);
        let sr = spec.sigma_r;
        let p = remeasure(&base, 1000 + seed, &pairs, &mut |rng, _, _| {
            (sample_weights(rng, WeightKind::Mixed, (0.5, 100.0)), 0.0, sr)
        });
        let g = &p.graph;
        assert!(g.edges().iter().all(|e| e.dx.abs() < 1e-15 && e.dy.abs() < 1e-15), "translations are zero");
        let label = format!("seed {}: n={n} identical positions, loopy {loopy}", 1000 + seed);
        let sol = solve_certified(g, &label);
        assert_zero_objective(g, &sol, &label);
        // All optimal positions coincide.
        let p0 = sol.poses[0];
        for q in &sol.poses {
            assert!((q.x - p0.x).abs() < 1e-9 && (q.y - p0.y).abs() < 1e-9, "{label}: positions differ: {q:?} vs {p0:?}");
        }
    }
}

/// Rotation measurements exact and translation measurements consistent with perturbed positions
/// (the "noise" is in the positions, so the rotation set stays consistent): the chordal
/// initialization is the exact optimum, which the solver must keep, and certify.
///
/// **Fails (bug, same cause as `trees_have_zero_objective_whatever_the_noise`):** from the exact
/// initialization ($f \approx 5\cdot10^{-27}$) the trust region runs 500 iterations
/// (`MaxIterations`) and returns $f = 3.6\cdot10^{-15}$ (seed 1104).
#[test]
fn chordal_initialization_already_optimal() {
    for seed in 0..8u64 {
        let n = 4 + 6 * seed as usize;
        let spec = Spec::new(n).extra(n, 3).initial(seed % 2 == 0);
        let mut base = generate(1100 + seed, &spec);
        let mut rng = StdRng::seed_from_u64(seed);
        for t in &mut base.truth {
            t.x += rng.gen_range(-1.0..1.0);
            t.y += rng.gen_range(-1.0..1.0);
        }
        let pairs = edge_pairs(&base.graph);
        let p = remeasure(&base, 1100 + seed, &pairs, &mut |rng, _, _| {
            (sample_weights(rng, WeightKind::Mixed, (0.5, 100.0)), 0.0, 0.0)
        });
        let g = &p.graph;
        let q = cplsync::model::problem::DataMatrix::new(g).unwrap();
        let x0 = cplsync::relaxation::chordal::chordal_rotations(g, &q).unwrap();
        let xt = p.true_rotations();
        let phase = x0[0] * xt[0].conj();
        let init_err = x0.iter().zip(&xt).map(|(a, b)| (a - phase * b).norm()).fold(0.0, f64::max);
        assert!(init_err < 1e-9, "seed {}: chordal rotations off by {init_err:e}", 1100 + seed);
        let label = format!("seed {}: n={n}, chordal exact", 1100 + seed);
        let rho0 = q.translations(&x0);
        let init: Vec<cplsync::Pose> = rho0.iter().zip(&x0).map(|(r, z)| cplsync::Pose::from_complex(*r, *z)).collect();
        let f_init = objective_matrix_form(g, &init);
        let sol = solve_certified(g, &label);
        println!(
            "{label}: f(chordal) {f_init:.2e}, f(solve) {:.2e} after {} trust-region iterations (stops: {:?})",
            sol.report.objective,
            sol.report.iterations,
            sol.report.levels.iter().map(|l| l.stop).collect::<Vec<_>>()
        );
        assert_zero_objective(g, &sol, &label);
        let (et, er) = aligned_error(&sol.poses, &p.truth);
        assert!(et < 1e-8 && er < 1e-9, "{label}: aligned error {et:e} m, {er:e} rad");
        assert_eq!(sol.report.rank, cplsync::Options::default().initial_rank, "{label}: the staircase had to climb");
    }
}

/// **Fails (marginally, same cause as the trees):** seed 1200 ends at $2.2\cdot10^{-20}\sum w$.
#[test]
fn noise_free_ring() {
    for seed in 0..8u64 {
        let n = 3 + 7 * seed as usize;
        let base = generate(1200 + seed, &Spec::new(n).extra(0, 0).chain(true).initial(seed % 2 == 1));
        let mut pairs = edge_pairs(&base.graph);
        let (a, b) = path_ends(&base.graph);
        pairs.push((b, a));
        let p = remeasure(&base, 1200 + seed, &pairs, &mut |rng, _, _| {
            (sample_weights(rng, WeightKind::Information, (0.5, 100.0)), 0.0, 0.0)
        });
        let g = &p.graph;
        assert_eq!(g.m(), n);
        let label = format!("seed {}: noise-free ring of {n}", 1200 + seed);
        let sol = solve_certified(g, &label);
        assert_zero_objective(g, &sol, &label);
        let (et, er) = aligned_error(&sol.poses, &p.truth);
        assert!(et < 1e-8 && er < 1e-9, "{label}: aligned error {et:e} m, {er:e} rad");
    }
}

// ---------------------------------------------------------------------------------------------
// weight scale
// ---------------------------------------------------------------------------------------------

fn scaled(g: &PoseGraph, c: f64) -> PoseGraph {
    let mut h = PoseGraph::new("scaled");
    for (k, init) in g.initial().iter().enumerate() {
        match init {
            Some(pose) => h.add_vertex(g.ids()[k], *pose).unwrap(),
            None => h.add_id(g.ids()[k]),
        };
    }
    for e in g.edges() {
        let info = e.information.map(|v| v * c);
        h.add_edge(g.ids()[e.i], g.ids()[e.j], e.dx, e.dy, e.dtheta, Weights::Information(info)).unwrap();
    }
    h
}

/// Uniform weights (every edge the same information matrix), huge or tiny: scaling all weights
/// by 1e-6 and 1e6 (and to 1e-3 .. 1e12 per information entry) scales the objective, and changes
/// neither the poses (beyond 1e-6) nor the certificate.
///
/// **Fails (bug):** with large weights the trust region crawls: seed 1302 (n = 17, noise
/// (1, 0.6)) takes 8 iterations unscaled, 1262 at x 1e6 (rank 2 stops at `MaxIterations` with
/// lambda_min(S) = -199 c), and at x 5e9 (I33 = 1e12) every rank 2..10 stops at `MaxIterations`
/// and the result is not certified. Cause: the absolute trust-region radius in the
/// preconditioned norm (see `exact_power_of_two_rescaling_changes_no_bit`). Confirmed by
/// replaying the staircase with `initial_radius = sqrt(n) sqrt(2 mean_scale)`: x 1e6 then takes
/// 161 iterations at rank 2, x 5e9 is certified at rank 3; the rest of the gap is the absolute
/// `max_radius = 16 sqrt(n)`, which clamps the first expansion. Suggested fix: scale
/// the initial and maximal radius (and the collapse threshold) by $\sqrt{2\bar s}$ with $\bar s$
/// = `DataMatrix::mean_scale()`, or measure the radius in the Euclidean norm.
#[test]
fn huge_and_tiny_uniform_weights_are_invariant() {
    let mut worst_pose = 0.0f64;
    let mut worst_obj = 0.0f64;
    for seed in 0..6u64 {
        let n = 5 + 6 * seed as usize;
        let base = generate(1300 + seed, &Spec::new(n).extra(n / 2 + 1, 1));
        let pairs = edge_pairs(&base.graph);
        let (st, sr) = [(0.05, 0.02), (0.3, 0.2), (1.0, 0.6)][seed as usize % 3];
        let info = [50.0, 0.0, 0.0, 50.0, 0.0, 200.0];
        let p = remeasure(&base, 1300 + seed, &pairs, &mut |_, _, _| (Weights::Information(info), st, sr));
        let g = &p.graph;
        let reference = solve(g, &seq()).unwrap();
        for c in [1e-6, 1e6, 1e-3 / 50.0, 1e12 / 200.0] {
            let h = scaled(g, c);
            let sol = solve(&h, &seq()).unwrap();
            let label = format!(
                "seed {}: n={n}, noise ({st}, {sr}), weights x {c:e} ({} trust-region iterations, rank {}; unscaled: {}, rank {})",
                1300 + seed,
                sol.report.iterations,
                sol.report.rank,
                reference.report.iterations,
                reference.report.rank
            );
            assert_eq!(sol.report.certified, reference.report.certified, "{label}: certificate changed");
            let ro = (sol.report.objective / c - reference.report.objective).abs() / reference.report.objective;
            worst_obj = worst_obj.max(ro);
            assert!(ro < 1e-6, "{label}: objective does not scale ({ro:e})");
            let mut dp = 0.0f64;
            for (a, b) in sol.poses.iter().zip(&reference.poses) {
                dp = dp.max((a.x - b.x).abs().max((a.y - b.y).abs()).max(wrap(a.theta - b.theta).abs()));
            }
            worst_pose = worst_pose.max(dp);
            assert!(dp < 1e-6, "{label}: poses changed by {dp:e}");
        }
        assert!(reference.report.certified, "seed {}: moderate noise on a uniform graph not certified", 1300 + seed);
    }
    println!("uniform weights x 1e-6 .. 1e12: max pose change {worst_pose:.2e}, max objective scaling error {worst_obj:.2e}");
}

/// **Fails (bug, same cause as `huge_and_tiny_uniform_weights_are_invariant`):** "every tolerance
/// is relative to the problem's scale, so that scaling all weights by a constant changes
/// nothing" (solver.rs). Scaling by a power of four is exact in binary (also under square
/// roots), so a solver whose every constant is relative returns bitwise the same poses. It does
/// not: the trust region's radius is an absolute constant (`sqrt(n)` initially, at most
/// `16 sqrt(n)`, collapse below `1e-14 sqrt(n)`: optimizer.rs, `trust_region`) in the
/// preconditioned norm $\|\eta\|_M$, $M \approx 2(\tilde Q + \delta I)$, which grows like the
/// square root of the weights, so the iterates depend on the weight scale.
#[test]
fn exact_power_of_two_rescaling_changes_no_bit() {
    let bits = |s: &Solution| s.poses.iter().flat_map(|p| [p.x, p.y, p.theta].map(f64::to_bits)).collect::<Vec<_>>();
    let mut differing = Vec::new();
    for seed in 0..6u64 {
        let n = 5 + 6 * seed as usize;
        let base = generate(1300 + seed, &Spec::new(n).extra(n / 2 + 1, 1));
        let pairs = edge_pairs(&base.graph);
        let (st, sr) = [(0.05, 0.02), (0.3, 0.2), (1.0, 0.6)][seed as usize % 3];
        let info = [50.0, 0.0, 0.0, 50.0, 0.0, 200.0];
        let p = remeasure(&base, 1300 + seed, &pairs, &mut |_, _, _| (Weights::Information(info), st, sr));
        let reference = solve(&p.graph, &seq()).unwrap();
        for e in [-40, -20, 20] {
            let sol = solve(&scaled(&p.graph, 2f64.powi(e)), &seq()).unwrap();
            if bits(&sol) != bits(&reference) {
                let d = sol.poses.iter().zip(&reference.poses).map(|(a, b)| (a.x - b.x).abs().max((a.y - b.y).abs())).fold(0.0, f64::max);
                differing.push(format!(
                    "seed {}: weights x 2^{e}: poses differ by up to {d:.1e} (objective {:.3e} vs {:.3e} unscaled; {} vs {} iterations)",
                    1300 + seed, sol.report.objective, reference.report.objective, sol.report.iterations, reference.report.iterations
                ));
            }
        }
    }
    for d in &differing {
        println!("  {d}");
    }
    assert!(differing.is_empty(), "{} exact rescalings changed bits (see output)", differing.len());
}

// ---------------------------------------------------------------------------------------------
// ids, determinism
// ---------------------------------------------------------------------------------------------

#[test]
fn ids_spanning_the_whole_u64_range() {
    let ids = [u64::MAX, 0, 1u64 << 63, u64::MAX - 1, 1, 1u64 << 32, 0x0123_4567_89ab_cdef, (1u64 << 63) - 1];
    let base = generate(1400, &Spec::new(ids.len()).extra(4, 1).noise(0.05, 0.02).initial(true));
    // Re-label: internal index k gets ids[k].
    let g0 = &base.graph;
    let mut g = PoseGraph::new("u64-ids");
    for k in 0..g0.n() {
        g.add_vertex(ids[k], g0.initial()[k].unwrap()).unwrap();
    }
    for e in g0.edges() {
        g.add_edge(ids[e.i], ids[e.j], e.dx, e.dy, e.dtheta, Weights::Information(e.information)).unwrap();
    }
    g.fix(u64::MAX);
    assert_eq!(g.ids(), ids);
    let sol = solve_certified(&g, "u64 ids");
    assert_eq!(sol.ids, ids);
    // The fixed pose keeps its initial estimate.
    let fixed = sol.pose(u64::MAX).unwrap();
    let init = g.initial()[0].unwrap();
    assert!((fixed.x - init.x).abs() < 1e-9 && (fixed.y - init.y).abs() < 1e-9 && wrap(fixed.theta - init.theta).abs() < 1e-9);
    for &id in &ids {
        assert!(sol.pose(id).is_some());
    }
    let c = certify(&g, &sol.poses, &seq()).unwrap();
    assert!(c.certified, "certify rejects solve's output");
    // write -> parse keeps every id exactly.
    let mut out = Vec::new();
    write_g2o(&g, &sol.poses, &mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    assert!(text.contains("VERTEX_SE2 18446744073709551615 ") && text.contains("FIX 18446744073709551615"));
    let (h, _) = parse_str(&text, "<written>").unwrap();
    assert_eq!(h.ids(), ids);
    assert_eq!(h.fixed(), Some(0));
    let sol2 = solve(&h, &seq()).unwrap();
    assert!((sol2.report.objective - sol.report.objective).abs() <= 1e-9 * sol.report.objective);
}

/// The report as JSON without anything measured in seconds.
fn report_without_timings(sol: &Solution) -> serde_json::Value {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(map) => {
                for key in ["timings", "optimize_seconds", "verify_seconds", "elapsed"] {
                    map.remove(key);
                }
                for (_, x) in map.iter_mut() {
                    strip(x);
                }
            }
            serde_json::Value::Array(items) => items.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut v = serde_json::to_value(&sol.report).unwrap();
    strip(&mut v);
    v
}

#[test]
fn solving_twice_is_bitwise_identical() {
    let mut checked = 0;
    for seed in 0..10u64 {
        let mut rng = StdRng::seed_from_u64(1500 + seed);
        let (st, sr) = [(0.0, 0.0), (0.1, 0.05), (0.5, 0.5), (1.0, 1.5), (2.0, PI)][seed as usize % 5];
        let spec = random_spec(&mut rng, 3..=60, st, sr);
        let p = generate(1500 + seed, &spec);
        let g = &p.graph;
        for options in [seq(), Options::default(), Options { threads: Some(2), ..Default::default() }] {
            let a = solve(g, &options).unwrap();
            let b = solve(g, &options).unwrap();
            let label = format!("seed {} n={} threads {:?}", 1500 + seed, g.n(), options.threads);
            let bits = |s: &Solution| s.poses.iter().flat_map(|p| [p.x, p.y, p.theta].map(f64::to_bits)).collect::<Vec<_>>();
            assert_eq!(a.ids, b.ids);
            assert_eq!(bits(&a), bits(&b), "{label}: poses differ between two runs");
            assert_eq!(report_without_timings(&a), report_without_timings(&b), "{label}: reports differ");
            let (mut wa, mut wb) = (Vec::new(), Vec::new());
            write_g2o(g, &a.poses, &mut wa).unwrap();
            write_g2o(g, &b.poses, &mut wb).unwrap();
            assert_eq!(wa, wb, "{label}: written files differ");
            checked += 1;
        }
    }
    println!("determinism: {checked} (graph, thread count) pairs solved twice, bitwise identical");
}

/// The sequential and the multi-threaded solves agree up to round-off (documented), on poses
/// and certificate.
#[test]
fn thread_count_changes_only_round_off() {
    let mut worst = 0.0f64;
    for seed in 0..6u64 {
        let mut rng = StdRng::seed_from_u64(1600 + seed);
        let spec = random_spec(&mut rng, 10..=60, 0.05, 0.02);
        let p = generate(1600 + seed, &spec);
        let a = solve(&p.graph, &seq()).unwrap();
        let b = solve(&p.graph, &Options { threads: Some(2), ..Default::default() }).unwrap();
        assert_eq!(a.report.certified, b.report.certified);
        let ro = (a.report.objective - b.report.objective).abs() / a.report.objective;
        assert!(ro < 1e-8, "seed {}: objectives differ by {ro:e}", 1600 + seed);
        for (x, y) in a.poses.iter().zip(&b.poses) {
            let d = (x.x - y.x).abs().max((x.y - y.y).abs()).max(wrap(x.theta - y.theta).abs());
            worst = worst.max(d);
        }
    }
    assert!(worst < 1e-6, "poses differ by {worst:e} between thread counts");
    println!("1 vs 2 threads: max pose difference {worst:.2e}");
}

/// The same on a City large enough for nested dissection and for the subtree-parallel
/// triangular solves (augmented factor above their threshold of 2^20 entries).
#[test]
fn thread_count_changes_only_round_off_on_a_large_city() {
    let sim = cplsync::simulate::simulate_city(&cplsync::simulate::CityOptions {
        grid: 100,
        poses: 60_000,
        seed: 7,
        ..Default::default()
    })
    .unwrap();
    let a = solve(&sim.graph, &seq()).unwrap();
    let b = solve(&sim.graph, &Options { threads: Some(2), ..Default::default() }).unwrap();
    assert!(b.report.factor_nnz >= 1 << 20, "factor too small for the parallel solves: {}", b.report.factor_nnz);
    assert!(a.report.certified && b.report.certified);
    let ro = (a.report.objective - b.report.objective).abs() / a.report.objective;
    assert!(ro < 1e-10, "objectives differ by {ro:e}");
    let worst = a
        .poses
        .iter()
        .zip(&b.poses)
        .map(|(x, y)| (x.x - y.x).abs().max((x.y - y.y).abs()).max(wrap(x.theta - y.theta).abs()))
        .fold(0.0, f64::max);
    assert!(worst < 1e-6, "poses differ by {worst:e} between thread counts");
    println!("60 000-pose City, 1 vs 2 threads: max pose difference {worst:.2e}, objectives {:e} {:e}, lower bounds {:e} {:e}, factor {} entries", a.report.objective, b.report.objective, a.report.lower_bound, b.report.lower_bound, b.report.factor_nnz);
}




/// A triangle whose rotations do not close (1.5 + 1.5 rad against 0): at rank 1 the staircase
/// meets a saddle and climbs. Started above rank 1 (up to the top rank itself) it must not stay
/// on the rank-one subspace of $[x_0, 0]$ (it once ended there, uncertified, when no rank was
/// left); ranks above $n + 1$ are clamped, and a rank whose iterate cannot be allocated is an
/// error, not an abort.
#[test]
fn any_starting_rank_certifies_and_huge_ranks_are_clamped_or_refused() {
    let mut g = PoseGraph::new("triangle");
    let w = cplsync::Weights::KappaTau { kappa: 2.0, tau: 1.0 };
    g.add_edge(0, 1, 1.0, 0.0, 0.0, w).unwrap();
    g.add_edge(1, 2, 1.0, 0.0, 1.5, w).unwrap();
    g.add_edge(2, 0, 1.0, 0.0, 1.5, w).unwrap();
    let reference = cplsync::solve(&g, &Options::default()).unwrap();
    assert!(reference.report.certified && reference.report.rank > 1, "{:?}", reference.report.rank);
    for (rank, max_rank, ends) in [(2, 2, 2), (3, 3, 3), (3, 10, 3), (4, 4, 4), (100_000, 100_000, 4)] {
        let o = Options { initial_rank: rank, max_rank, ..Options::default() };
        let s = cplsync::solve(&g, &o).unwrap();
        assert!(s.report.certified, "rank {rank}..{max_rank}: not certified");
        assert_eq!(s.report.rank, ends, "rank {rank}..{max_rank}");
        let f = reference.report.objective;
        assert!((s.report.objective - f).abs() <= 1e-9 * f, "rank {rank}: {} vs {f}", s.report.objective);
    }
    // At most 2^30 entries: a ring of 40 001 poses at rank 30 000 (below n + 1, so not clamped:
    // 1.2e9 entries, 19 GB per iterate) is refused.
    let mut chain = PoseGraph::new("chain");
    for i in 0..40_000u64 {
        chain.add_edge(i, i + 1, 1.0, 0.0, 0.01, w).unwrap();
    }
    chain.add_edge(40_000, 0, 1.0, 0.0, 0.0, w).unwrap();
    let o = Options { initial_rank: 30_000, max_rank: 30_000, prune_trees: false, coarse_start: false, ..Options::default() };
    let e = cplsync::solve(&chain, &o).map(|_| ()).unwrap_err();
    assert!(matches!(e, cplsync::Error::InvalidOptions(_)) && e.to_string().contains("GB"), "{e}");
}
