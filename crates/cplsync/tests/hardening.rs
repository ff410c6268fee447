//! Graph kinds that used to be pathological, and the solver's hooks (issue 12): trees and
//! stars solved by composition, noise-free graphs stopping at the first verification, the
//! time limit, interruption, streamed progress, the thread clamp, honest summaries.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use cplsync::base::Halt;
use cplsync::relaxation::staircase::Progress;
use cplsync::simulate::{simulate_city, CityOptions};
use cplsync::{solve, Error, Options, Pose, PoseGraph, Weights};

/// The measurement of `b` in the frame of `a`.
fn relative(a: Pose, b: Pose) -> (f64, f64, f64) {
    let t = a.rotation().conj() * (b.translation() - a.translation());
    let d = (b.theta - a.theta).sin().atan2((b.theta - a.theta).cos());
    (t.re, t.im, d)
}

/// A deterministic pseudo-random number in [0, 1) from an integer.
fn hash01(k: u64) -> f64 {
    let x = k.wrapping_mul(0x9e37_79b9_7f4a_7c15).rotate_left(17).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    (x >> 11) as f64 / (1u64 << 53) as f64
}

/// A tree of `n` poses: each pose `k > 0` hangs off a pseudo-random earlier one, measured
/// with noise (which a tree absorbs completely: $f^* = 0$).
fn noisy_tree(n: u64) -> PoseGraph {
    let mut g = PoseGraph::new("tree");
    for k in 1..n {
        let parent = (hash01(k) * k as f64) as u64;
        let (dx, dy, dth) = (2.0 * hash01(3 * k) - 1.0, 2.0 * hash01(3 * k + 1) - 1.0, hash01(3 * k + 2) - 0.5);
        let info = [100.0, 3.0, 1.0, 50.0, -2.0, 400.0 * (1.0 + hash01(5 * k))];
        g.add_edge(parent, k, 10.0 * dx, 10.0 * dy, dth, Weights::Information(info)).unwrap();
    }
    g
}

/// The largest residual of any measurement at `poses` (translation and angle).
fn max_residual(g: &PoseGraph, poses: &[Pose]) -> f64 {
    g.edges()
        .iter()
        .map(|e| {
            let (dx, dy, dth) = relative(poses[e.i], poses[e.j]);
            let a = (dth - e.dtheta).sin().atan2((dth - e.dtheta).cos());
            (dx - e.dx).abs().max((dy - e.dy).abs()).max(a.abs())
        })
        .fold(0.0, f64::max)
}

#[test]
fn trees_and_stars_are_solved_by_composition() {
    for g in [noisy_tree(5000), {
        // A star: every pose measured from the hub only.
        let mut g = PoseGraph::new("star");
        for k in 1..3000u64 {
            let a = 6.0 * hash01(k);
            g.add_edge(0, k, 40.0 * a.cos(), 40.0 * a.sin(), hash01(k + 7) - 0.5, Weights::KappaTau { kappa: 2e3, tau: 1e2 })
                .unwrap();
        }
        g
    }] {
        let s = solve(&g, &Options::default()).unwrap();
        let r = &s.report;
        assert!(r.certified, "{}: not certified", g.name());
        assert_eq!((r.iterations, r.inner_iterations, r.levels.len()), (0, 0, 0), "{}: optimized", g.name());
        assert_eq!(r.pruned, g.n() - 1);
        assert!(r.objective <= r.round_off_level, "{}: objective {}", g.name(), r.objective);
        assert_eq!(r.dual_bound, 0.0);
        assert!(max_residual(&g, &s.poses) < 1e-9, "{}: residual {}", g.name(), max_residual(&g, &s.poses));
        let text = r.summary(g.name(), false);
        assert!(text.contains("relative bound undefined"), "{text}");
    }
}

/// A City whose measurements are exact (no noise at all).
fn noise_free_city(poses: usize) -> PoseGraph {
    let sim = simulate_city(&CityOptions { poses, seed: 5, ..Default::default() }).unwrap();
    let mut g = PoseGraph::new("noise-free city");
    for e in sim.graph.edges() {
        let (dx, dy, dth) = relative(sim.truth[e.i], sim.truth[e.j]);
        g.add_edge(sim.graph.ids()[e.i], sim.graph.ids()[e.j], dx, dy, dth, Weights::Information(e.information))
            .unwrap();
    }
    g
}

#[test]
fn noise_free_graphs_stop_after_the_first_verification() {
    let g = noise_free_city(3000);
    let r = solve(&g, &Options::default()).unwrap().report;
    assert!(r.certified);
    assert_eq!(r.levels.len(), 1, "levels");
    assert_eq!(r.iterations, 0, "trust-region iterations on an exact chordal start");
    assert!(r.objective <= r.round_off_level, "objective {} above round-off {}", r.objective, r.round_off_level);
}

#[test]
fn branches_change_neither_the_optimum_nor_the_core_poses() {
    // A City with dangling branches (dead ends of 1..40 poses) hung on some of its poses.
    let sim = simulate_city(&CityOptions { poses: 2000, seed: 9, ..Default::default() }).unwrap();
    let mut g = sim.graph.clone();
    let mut next = 10_000u64;
    for b in 0..60u64 {
        let mut at = (hash01(b) * 2000.0) as u64;
        for _ in 0..(1 + (hash01(b + 100) * 40.0) as usize) {
            g.add_edge(at, next, 1.0, 0.1 * hash01(next), 0.2 * hash01(next + 1) - 0.1, Weights::KappaTau { kappa: 800.0, tau: 90.0 })
                .unwrap();
            at = next;
            next += 1;
        }
    }
    let pruned = solve(&g, &Options::default()).unwrap();
    let whole = solve(&g, &Options { prune_trees: false, ..Default::default() }).unwrap();
    let core = solve(&sim.graph, &Options::default()).unwrap();
    assert!(pruned.report.certified && whole.report.certified && core.report.certified);
    assert_eq!(pruned.report.pruned, cplsync::model::reduce::Core::of(&g).unwrap().pruned());
    assert!(pruned.report.pruned >= g.n() - sim.graph.n());
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    assert!(rel(pruned.report.objective, core.report.objective) < 1e-9, "{} vs {}", pruned.report.objective, core.report.objective);
    assert!(rel(pruned.report.objective, whole.report.objective) < 1e-7, "{} vs {}", pruned.report.objective, whole.report.objective);
    // Both place the gauge pose (the first) at the identity: the core's poses agree.
    for k in 0..sim.graph.n() {
        let (a, b) = (pruned.poses[k], core.poses[k]);
        assert!((a.x - b.x).abs() < 1e-6 && (a.y - b.y).abs() < 1e-6 && (a.theta - b.theta).abs() < 1e-6, "pose {k}");
    }
}

#[test]
fn the_time_limit_returns_the_best_poses_uncertified() {
    let g = simulate_city(&CityOptions { poses: 3000, seed: 2, ..Default::default() }).unwrap().graph;
    let r = solve(&g, &Options { time_limit: Some(0.0), ..Default::default() }).unwrap();
    assert_eq!(r.report.halted, Some(Halt::TimeLimit));
    assert!(!r.report.certified);
    assert!(r.poses.iter().all(|p| p.x.is_finite() && p.y.is_finite() && p.theta.is_finite()));
    assert!(r.report.dual_bound <= r.report.objective);
    assert!(r.report.summary("g", false).contains("time limit"));
    let free = solve(&g, &Options::default()).unwrap().report;
    let generous = solve(&g, &Options { time_limit: Some(3600.0), ..Default::default() }).unwrap().report;
    assert_eq!(generous.halted, None);
    assert_eq!(free.objective.to_bits(), generous.objective.to_bits());
}

#[test]
fn an_interrupt_aborts_the_solve() {
    let g = simulate_city(&CityOptions { poses: 3000, seed: 2, ..Default::default() }).unwrap().graph;
    let polls = Arc::new(AtomicUsize::new(0));
    let counter = polls.clone();
    let o = Options::default().with_interrupt(move || counter.fetch_add(1, Ordering::Relaxed) >= 3);
    match solve(&g, &o) {
        Err(Error::Interrupted) => {}
        other => panic!("expected Interrupted, got {:?}", other.map(|s| s.report.certified)),
    }
    assert!(polls.load(Ordering::Relaxed) >= 4);
}

#[test]
fn progress_reports_every_iteration_and_level_as_it_ends() {
    let g = simulate_city(&CityOptions { poses: 2000, seed: 4, ..Default::default() }).unwrap().graph;
    let events = Arc::new(std::sync::Mutex::new(Vec::new()));
    let sink = events.clone();
    let o = Options { threads: Some(1), ..Default::default() }.with_progress(move |p| {
        sink.lock().unwrap().push(match p {
            Progress::Iteration { rank, iteration, .. } => (0, *rank, *iteration),
            Progress::Level(level) => (1, level.rank, level.iterations),
        })
    });
    let r = solve(&g, &o).unwrap().report;
    let events = events.lock().unwrap();
    let iterations: Vec<_> = events.iter().filter(|e| e.0 == 0).collect();
    let levels: Vec<_> = events.iter().filter(|e| e.0 == 1).collect();
    assert_eq!(iterations.len(), r.iterations);
    assert_eq!(levels.len(), r.levels.len());
    // Each level's event comes after its iterations, which are numbered 1, 2, ...
    let mut expected = 1;
    for e in events.iter() {
        if e.0 == 0 {
            assert_eq!(e.2, expected);
            expected += 1;
        } else {
            assert_eq!(e.2, expected - 1);
            expected = 1;
        }
    }
}

#[test]
fn threads_are_clamped_to_the_cores() {
    let cores = cplsync::solver::available_cores();
    assert_eq!(cplsync::solver::effective_threads(Some(100_000)), cores);
    assert_eq!(cplsync::solver::effective_threads(None), cores);
    assert_eq!(cplsync::solver::effective_threads(Some(1)), 1);
    let g = noisy_tree(3);
    let t = std::time::Instant::now();
    let r = solve(&g, &Options { threads: Some(100_000), ..Default::default() }).unwrap().report;
    assert_eq!(r.threads, cores);
    assert!(t.elapsed().as_secs_f64() < 5.0);
}

#[test]
fn summaries_name_the_objective_they_certify() {
    let g = simulate_city(&CityOptions { poses: 500, seed: 1, ..Default::default() }).unwrap().graph;
    let r = solve(&g, &Options::default()).unwrap().report;
    let text = r.summary("city", false);
    assert!(text.contains("isotropic") && text.contains("tau = 2/tr(I_xy^-1)") && text.contains("chi-square"), "{text}");
    assert!(r.objective_model.contains("kappa_e = 2 I33"));
    let c = cplsync::certify(&g, &solve(&g, &Options::default()).unwrap().poses, &Options::default()).unwrap();
    assert!(c.summary("city").contains("isotropic"));
}

/// The graph kinds that used to take minutes (issue 12): one long loop, a long chain with few
/// loop closures, a star and a grid, each certified at rank 1 within a bounded number of
/// trust-region and tCG iterations (one thread, so the counts are reproducible), beside a City
/// of the same size. Measured when written (tCG): City 9, cycles 19 / 15 / 34, chains 25 / 25 /
/// 47, grid 6, star 0.
#[test]
fn long_loops_chains_stars_and_grids_need_few_iterations() {
    use cplsync::simulate::{simulate_shape, Shape, ShapeOptions};
    let one = Options { threads: Some(1), ..Default::default() };
    let shape = |shape, poses, loop_closures, seed| {
        simulate_shape(&ShapeOptions { shape, poses, loop_closures, seed, ..Default::default() }).unwrap().graph
    };
    let cases: Vec<(&str, PoseGraph, usize, usize)> = vec![
        ("city", simulate_city(&CityOptions { poses: 10_000, grid: 45, seed: 0, ..Default::default() }).unwrap().graph, 10, 40),
        ("cycle 10^4 seed 0", shape(Shape::Cycle, 10_000, 1, 0), 20, 80),
        ("cycle 10^4 seed 1", shape(Shape::Cycle, 10_000, 1, 1), 20, 80),
        ("cycle 3*10^4 seed 1", shape(Shape::Cycle, 30_000, 1, 1), 40, 150),
        ("chain 10^4, 1 loop closure", shape(Shape::Chain, 10_000, 1, 0), 20, 100),
        ("chain 10^4, 3 loop closures", shape(Shape::Chain, 10_000, 3, 0), 20, 100),
        ("chain 3*10^4, 1 loop closure", shape(Shape::Chain, 30_000, 1, 0), 40, 150),
        ("grid 10^4", shape(Shape::Grid, 10_000, 1, 0), 10, 40),
        ("star 10^4", shape(Shape::Star, 10_000, 1, 0), 0, 0),
    ];
    for (label, g, max_iterations, max_tcg) in cases {
        let r = solve(&g, &one).unwrap().report;
        assert!(r.certified, "{label}: not certified (relative bound {:e})", r.relative_suboptimality_bound);
        assert_eq!(r.rank, 1, "{label}: rank");
        assert!(
            r.iterations <= max_iterations && r.inner_iterations <= max_tcg,
            "{label}: {} iterations, {} tCG (at most {max_iterations}, {max_tcg})",
            r.iterations,
            r.inner_iterations
        );
    }
}

/// A long loop whose relaxation is not tight (rotation drift of a few radians around it):
/// reported honestly, with a bound that covers the gap to the relaxation's value.
#[test]
fn a_long_loop_whose_relaxation_is_not_tight_is_not_certified() {
    use cplsync::simulate::{simulate_shape, Shape, ShapeOptions};
    let g = simulate_shape(&ShapeOptions { shape: Shape::Cycle, poses: 10_000, seed: 2, ..Default::default() }).unwrap().graph;
    let r = solve(&g, &Options { threads: Some(1), ..Default::default() }).unwrap().report;
    assert!(!r.certified);
    assert!(r.rank >= 2 && r.lower_bound < r.objective * (1.0 - 1e-3), "f {} f_sdp {}", r.objective, r.lower_bound);
    assert!(r.dual_bound <= r.lower_bound && r.suboptimality_bound >= r.objective - r.lower_bound);
    assert!(r.summary("cycle", false).contains("NOT certified"));
}

/// Poses so far out that the objective overflows are refused by `certify` and `certify_chi2`
/// (a certificate was once claimed at an infinite objective, and a zero chi-square gap at a
/// NaN chi-square: `inf <= inf`, and `max` drops NaN).
#[test]
fn poses_whose_objective_overflows_are_refused_not_certified() {
    let mut g = PoseGraph::new("square");
    for k in 0..4u64 {
        g.add_edge(k, (k + 1) % 4, 1.0, 0.0, std::f64::consts::FRAC_PI_2, Weights::Information([1.0, 0.0, 0.0, 1.0, 0.0, 1.0])).unwrap();
    }
    let s = solve(&g, &Options::default()).unwrap();
    assert!(s.report.certified);
    for x in [1e160, 1e300] {
        let mut far = s.poses.clone();
        far[1].x = x;
        let e = cplsync::certify(&g, &far, &Options::default()).map(|_| ()).unwrap_err();
        assert!(matches!(e, Error::InvalidGraph { .. }) && e.to_string().contains("beyond double precision"), "{e}");
        let e = cplsync::certify_chi2(&g, &far, &Options::default()).map(|_| ()).unwrap_err();
        assert!(e.to_string().contains("beyond double precision"), "{e}");
    }
    // Far but finite: answered, and not certified.
    let mut far = s.poses.clone();
    far[1].x = 1e150;
    let c = cplsync::certify(&g, &far, &Options::default()).unwrap();
    assert!(!c.certified && c.objective.is_finite());
}
