//! The incremental solver (`cplsync::Incremental`): after every update its answer is the batch
//! solve's of the same graph; bad calls get clear errors; a planted large loop closure, which
//! makes the warm start a poor basin, still ends certified.

mod common;

use cplsync::{Incremental, IncrementalOptions, Options, Pose, PoseGraph, Target, Weights};

/// Feeds `graph` pose by pose in id order (each pose with its edges to earlier poses) and
/// updates after every pose whose edges include a loop closure and at the end; calls `check`
/// after every update.
fn replay(graph: &PoseGraph, options: IncrementalOptions, mut check: impl FnMut(&Incremental, &cplsync::Update)) -> Incremental {
    let mut order: Vec<usize> = (0..graph.n()).collect();
    order.sort_by_key(|&k| graph.ids()[k]);
    let mut rank = vec![0; graph.n()];
    for (r, &k) in order.iter().enumerate() {
        rank[k] = r;
    }
    let mut inc = Incremental::new(graph.name(), options);
    for (r, &k) in order.iter().enumerate() {
        inc.add_pose(graph.ids()[k], if r == 0 { graph.initial()[k] } else { None }).unwrap();
        let mut loop_closure = false;
        let mut any = false;
        for e in graph.edges().iter().filter(|e| rank[e.i].max(rank[e.j]) == r) {
            inc.add_edge(graph.ids()[e.i], graph.ids()[e.j], e.dx, e.dy, e.dtheta, e.weights()).unwrap();
            loop_closure |= rank[e.i].abs_diff(rank[e.j]) != 1;
            any = true;
        }
        if any && (loop_closure || r + 1 == order.len()) {
            let update = inc.update().unwrap();
            check(&inc, &update);
        }
    }
    inc
}

#[test]
fn every_update_equals_the_batch_solve_of_the_graph_so_far() {
    for seed in 0..4u64 {
        let city = cplsync::simulate::CityOptions { grid: 6, poses: 80, loop_probability: 0.3, seed, ..Default::default() };
        let p = cplsync::simulate::simulate_city(&city).unwrap();
        let mut updates = 0;
        let inc = replay(&p.graph, IncrementalOptions::default(), |inc, update| {
            let batch = cplsync::solve(inc.graph(), &Options::default()).unwrap();
            let (a, b) = (update.report.objective, batch.report.objective);
            assert!(update.report.certified && batch.report.certified, "seed {seed}: update {updates}");
            assert!((a - b).abs() <= 1e-9 * b.max(1e-300), "seed {seed} update {updates}: {a} vs batch {b}");
            assert_eq!((update.n, update.m), (inc.graph().n(), inc.graph().m()));
            // The estimate is the update's answer, in the batch solve's gauge (the first pose).
            for (est, pose) in inc.estimate().iter().zip(&batch.poses) {
                let est = est.expect("every pose has an estimate after an update");
                assert!((est.x - pose.x).abs() < 1e-5 && (est.y - pose.y).abs() < 1e-5, "seed {seed}: {est:?} vs {pose:?}");
            }
            assert_eq!(inc.pending_edges(), 0);
            updates += 1;
        });
        assert!(updates >= 5, "seed {seed}: only {updates} updates");
        assert_eq!(inc.graph().m(), p.graph.m());
    }
}

#[test]
fn new_poses_are_composed_from_odometry_onto_the_estimate() {
    let mut inc = Incremental::new("chain", IncrementalOptions::default());
    let w = Weights::KappaTau { kappa: 10.0, tau: 5.0 };
    inc.add_pose(0, Some(Pose { x: 1.0, y: 2.0, theta: 0.5 })).unwrap();
    inc.add_pose(1, None).unwrap();
    assert_eq!(inc.pose(1), None);
    inc.add_edge(0, 1, 2.0, 0.0, 0.25, w).unwrap();
    let p1 = inc.pose(1).unwrap();
    assert!((p1.x - (1.0 + 2.0 * 0.5f64.cos())).abs() < 1e-15 && (p1.y - (2.0 + 2.0 * 0.5f64.sin())).abs() < 1e-15);
    assert!((p1.theta - 0.75).abs() < 1e-15);
    // An edge given backwards (the new pose in the frame of... the new pose is `from`).
    inc.add_pose(2, None).unwrap();
    inc.add_edge(2, 1, -1.0, 0.0, 0.0, w).unwrap();
    let p2 = inc.pose(2).unwrap();
    assert!((p2.x - (p1.x + p1.theta.cos())).abs() < 1e-12 && (p2.theta - p1.theta).abs() < 1e-15);
    // On exact odometry the update changes nothing and certifies.
    let update = inc.update().unwrap();
    assert!(update.report.certified && update.report.objective < 1e-20 && !update.fallback);
    assert!((inc.pose(2).unwrap().x - p2.x).abs() < 1e-9);
    assert_eq!(inc.pose(0), Some(Pose { x: 1.0, y: 2.0, theta: 0.5 }), "the first pose's guess is the gauge");
}

#[test]
fn bad_calls_get_clear_errors() {
    let w = Weights::KappaTau { kappa: 1.0, tau: 1.0 };
    let mut inc = Incremental::new("bad", IncrementalOptions::default());
    inc.add_pose(0, None).unwrap();
    let e = inc.add_pose(0, None).unwrap_err().to_string();
    assert!(e.contains("pose 0 was added before"), "{e}");
    let e = inc.add_edge(0, 7, 1.0, 0.0, 0.0, w).unwrap_err().to_string();
    assert!(e.contains("edge 0 -> 7: pose 7 was not added"), "{e}");
    let e = inc.add_edge(9, 0, 1.0, 0.0, 0.0, w).unwrap_err().to_string();
    assert!(e.contains("pose 9 was not added"), "{e}");
    let e = inc.add_pose(1, Some(Pose { x: f64::NAN, y: 0.0, theta: 0.0 })).unwrap_err().to_string();
    assert!(e.contains("not finite"), "{e}");
    inc.add_pose(1, None).unwrap();
    let e = inc.add_edge(1, 1, 1.0, 0.0, 0.0, w).unwrap_err().to_string();
    assert!(e.contains("self-loop"), "{e}");
    // Pose 2 has no guess and no edge: no estimate to start from.
    inc.add_edge(0, 1, 1.0, 0.0, 0.0, w).unwrap();
    inc.add_pose(2, None).unwrap();
    let e = inc.update().unwrap_err().to_string();
    assert!(e.contains("pose 2 has no measurements"), "{e}");
    // With a guess but no edge, the graph is not solvable: the batch solver's reason.
    let mut inc = Incremental::new("lonely", IncrementalOptions::default());
    inc.add_pose(0, None).unwrap();
    inc.add_pose(1, None).unwrap();
    inc.add_edge(0, 1, 1.0, 0.0, 0.0, w).unwrap();
    inc.add_pose(2, Some(Pose::IDENTITY)).unwrap();
    let e = inc.update().unwrap_err().to_string();
    assert!(e.contains("2"), "{e}");
}

#[test]
fn a_planted_large_loop_closure_ends_certified() {
    // A circle of 400 poses with strongly biased odometry: composing it puts the last pose far
    // from the first, and the one loop closure back to the start moves every pose.
    let n = 400;
    let mut g = PoseGraph::new("circle");
    let step = 2.0 * std::f64::consts::PI / n as f64;
    let radius = 20.0;
    let chord = 2.0 * radius * (step / 2.0).sin();
    let w = Weights::KappaTau { kappa: 50.0, tau: 10.0 };
    let mut noise = 0.3f64;
    for k in 0..n - 1 {
        noise = (noise * 7.3).fract();
        g.add_edge(k as u64, k as u64 + 1, chord, 0.0, step + 0.02 * (noise - 0.3), w).unwrap();
    }
    g.add_edge(n as u64 - 1, 0, chord, 0.0, step, w).unwrap();
    // Fed with an update at the end only: the warm start is odometry composed around the
    // whole circle.
    let mut inc = Incremental::new("circle", IncrementalOptions::default());
    for k in 0..n as u64 {
        inc.add_pose(k, None).unwrap();
    }
    for e in g.edges() {
        inc.add_edge(g.ids()[e.i], g.ids()[e.j], e.dx, e.dy, e.dtheta, e.weights()).unwrap();
    }
    let start: Vec<Pose> = inc.estimate().iter().map(|p| p.unwrap()).collect();
    let start_objective = cplsync::objective_of(inc.graph(), &start, None);
    let update = inc.update().unwrap();
    let batch = cplsync::solve(inc.graph(), &Options::default()).unwrap();
    assert!(update.report.certified && batch.report.certified, "{:?}", update.report.objective);
    assert!((update.report.objective - batch.report.objective).abs() <= 1e-9 * batch.report.objective);
    assert!(start_objective > 100.0 * batch.report.objective, "start {start_objective} vs optimum {}", batch.report.objective);
}

#[test]
fn a_warm_start_in_a_wrong_basin_falls_back_to_the_chordal_start() {
    // Guesses with scrambled headings on a noisy City (0.3 rad), and a staircase held at rank 1
    // (no escape):
    // the warm-started solve stops at a point the certificate rejects; the cold fallback from the
    // chordal initialization is certified, as the batch solve is.
    let city = cplsync::simulate::CityOptions {
        grid: 6,
        poses: 120,
        loop_probability: 0.4,
        kappa: cplsync::simulate::kappa_from_angular_rmse(0.3),
        tau: 10.0,
        seed: 5,
        ..Default::default()
    };
    let g = cplsync::simulate::simulate_city(&city).unwrap().graph;
    let solve = Options { max_rank: 1, ..Options::default() };
    let mut fallbacks = 0;
    for seed in 0..12u64 {
        let mut inc = Incremental::new("scrambled", IncrementalOptions { solve: solve.clone(), ..Default::default() });
        let mut state = seed + 1;
        for k in 0..g.n() as u64 {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let theta = (state >> 11) as f64 / (1u64 << 53) as f64 * 6.28;
            inc.add_pose(k, Some(Pose { x: 0.0, y: 0.0, theta })).unwrap();
        }
        for e in g.edges() {
            inc.add_edge(g.ids()[e.i], g.ids()[e.j], e.dx, e.dy, e.dtheta, e.weights()).unwrap();
        }
        let update = inc.update().unwrap();
        let batch = cplsync::solve(inc.graph(), &solve).unwrap();
        assert!(update.report.certified && batch.report.certified, "seed {seed}");
        assert!((update.report.objective - batch.report.objective).abs() <= 1e-9 * batch.report.objective);
        if update.fallback {
            assert!(update.cold, "seed {seed}: the cold answer is kept when it is certified");
            fallbacks += 1;
        }
    }
    assert!(fallbacks >= 1, "no scrambled start needed the fallback (3 of the 12 did when written)");
}

#[test]
fn landmarks_and_priors_are_fed_too_and_every_update_equals_the_batch_solve() {
    // A chain of 60 poses with landmarks and GPS-like position priors (CPL-SLAM's model).
    for (seed, priors) in [(11u64, 0usize), (12, 3)] {
        let c = common::landmarks::make_case(seed, 60, 8, 2, 4, priors, 0.02, true);
        let g = &c.graph;
        let mut inc = Incremental::new("slam", IncrementalOptions::default());
        let mut updates = 0;
        for k in 0..g.n() {
            let id = g.ids()[k];
            inc.add_pose(id, None).unwrap();
            for e in g.edges().iter().filter(|e| e.i.max(e.j) == k) {
                inc.add_edge(g.ids()[e.i], g.ids()[e.j], e.dx, e.dy, e.dtheta, e.weights()).unwrap();
            }
            for o in g.observations().iter().filter(|o| o.i == k) {
                let Target::Landmark(l) = o.target else { unreachable!() };
                inc.add_observation(id, g.landmark_ids()[l], o.dx, o.dy, o.information).unwrap();
            }
            for p in g.position_priors().iter().filter(|p| p.pose == k) {
                inc.add_position_prior(id, p.x, p.y, p.information).unwrap();
            }
            if (k % 10 == 9 || k + 1 == g.n()) && inc.graph().observations().len() + inc.graph().m() > 0 {
                let update = inc.update().unwrap();
                let batch = cplsync::solve(inc.graph(), &Options::default()).unwrap();
                assert!(update.report.certified && batch.report.certified, "seed {seed} at pose {k}");
                let (a, b) = (update.report.objective, batch.report.objective);
                // (While the graph is a tree both are 0 up to round-off.)
                assert!((a - b).abs() <= 1e-9 * b + 1e-12, "seed {seed} at pose {k}: {a} vs {b}");
                assert_eq!(update.report.world_frame, inc.graph().has_priors());
                assert_eq!(inc.landmarks().len(), inc.graph().landmark_count());
                updates += 1;
            }
        }
        assert_eq!(updates, 6);
        assert_eq!((inc.graph().observations().len(), inc.graph().landmark_count()), (g.observations().len(), g.landmark_count()));
    }
    // Measurements of poses not added are refused.
    let mut inc = Incremental::new("bad", IncrementalOptions::default());
    let e = inc.add_observation(3, 0, 1.0, 0.0, [1.0, 0.0, 1.0]).unwrap_err().to_string();
    assert!(e.contains("pose 3 was not added"), "{e}");
    let e = inc.add_position_prior(3, 1.0, 0.0, [1.0, 0.0, 1.0]).unwrap_err().to_string();
    assert!(e.contains("pose 3 was not added"), "{e}");
}

/// Poses joined to the rest only through landmarks (an odometry chain broken in the middle,
/// the two halves seeing the same landmarks) have no estimate until an update: that update is
/// a cold solve, the later ones warm again; each equals the batch solve.
#[test]
fn poses_joined_only_through_landmarks_get_a_cold_update() {
    use cplsync::simulate::{simulate_city_with_landmarks, CityLandmarks, CityNoise, CityOptions};
    let opts = CityOptions { grid: 6, poses: 300, loop_probability: 0.0, seed: 5, ..CityOptions::default() };
    let sim = simulate_city_with_landmarks(&opts, CityNoise::Paper, &CityLandmarks { landmarks: 12, landmark_range: 2.0 }).unwrap();
    let g = &sim.graph;
    let broken = 150; // the odometry edge 149 -> 150 is left out
    let mut inc = Incremental::new("broken", IncrementalOptions::default());
    let mut kinds = Vec::new();
    for k in 0..g.n() {
        let id = g.ids()[k];
        inc.add_pose(id, if k == 0 { g.initial()[k] } else { None }).unwrap();
        for e in g.edges().iter().filter(|e| e.i.max(e.j) == k && !(e.i.min(e.j) == broken - 1 && k == broken)) {
            inc.add_edge(g.ids()[e.i], g.ids()[e.j], e.dx, e.dy, e.dtheta, e.weights()).unwrap();
        }
        for o in g.observations().iter().filter(|o| o.i == k) {
            let Target::Landmark(l) = o.target else { unreachable!() };
            inc.add_observation(id, g.landmark_ids()[l], o.dx, o.dy, o.information).unwrap();
        }
        if k % 50 == 49 {
            assert_eq!(inc.estimate().iter().all(Option::is_some), !(broken..broken + 50).contains(&k), "estimates at pose {k}");
            let update = inc.update().unwrap();
            let batch = cplsync::solve(inc.graph(), &Options::default()).unwrap();
            assert!(update.report.certified && batch.report.certified, "at pose {k}");
            let (a, b) = (update.report.objective, batch.report.objective);
            assert!((a - b).abs() <= 1e-9 * b, "at pose {k}: {a} vs {b}");
            kinds.push(update.cold);
        }
    }
    assert_eq!(inc.graph().m(), g.m() - 1);
    // Updates at poses 49, 99, 149 warm; at 199 cold (poses 150.. had no estimate); then warm.
    assert_eq!(kinds, [false, false, false, true, false, false]);
}

#[test]
fn a_single_pose_with_a_prior_at_the_origin_updates_certified() {
    // No measurement constrains its rotation (Q = 0): every rotation is optimal at f = 0.
    let mut inc = Incremental::new("one", IncrementalOptions::default());
    inc.add_pose(0, None).unwrap();
    inc.add_position_prior(0, 0.0, 0.0, [1.0, 0.0, 1.0]).unwrap();
    let update = inc.update().unwrap();
    assert!(update.report.certified && update.report.objective.abs() < 1e-20, "{:?}", update.report.objective);
    let p = inc.estimate()[0].unwrap();
    assert!(p.x.abs() < 1e-12 && p.y.abs() < 1e-12);
}
