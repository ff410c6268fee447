//! The City simulator's landmarks ("trees", CPL-SLAM's cityTrees): without landmarks the graphs
//! are bitwise those of before; with them the poses and edges are unchanged, the simulation is
//! deterministic per seed, every landmark is observed by exactly the poses within range, the
//! measurements are the true relative positions plus noise of variance 1/tau per axis
//! (information diag(tau, tau)), impossible requests fail cleanly, and a solve recovers the
//! landmarks, certified.

mod common;

use common::checksum;
use cplsync::simulate::{
    kappa_from_angular_rmse, simulate_city, simulate_city_with_landmarks, simulate_city_with_noise, CityLandmarks,
    CityNoise, CityOptions, Simulation, MAX_LANDMARK_DRAWS,
};
use cplsync::{Error, LandmarkIds, Options, Pose, Target};

fn trees(landmarks: usize, landmark_range: f64) -> CityLandmarks {
    CityLandmarks { landmarks, landmark_range }
}

fn small_default() -> CityOptions {
    CityOptions { poses: 500, seed: 3, ..Default::default() }
}

fn small_custom() -> CityOptions {
    CityOptions { grid: 10, poses: 400, loop_probability: 0.3, tau: 25.0, kappa: kappa_from_angular_rmse(0.5), seed: 11 }
}

/// The true position of landmark `l` in the frame of `pose`.
fn relative(pose: Pose, l: (f64, f64)) -> (f64, f64) {
    let (c, s) = (pose.theta.cos(), pose.theta.sin());
    let (dx, dy) = (l.0 - pose.x, l.1 - pose.y);
    (c * dx + s * dy, -s * dx + c * dy)
}

fn landmark_of(target: Target) -> usize {
    match target {
        Target::Landmark(k) => k,
        Target::Pose(j) => panic!("a simulated observation of pose {j}"),
    }
}

/// The checksums of `simulate_anisotropy.rs`, computed with the simulator before the Gaussian
/// noise (and long before landmarks) existed: no landmarks, and the pose part with landmarks,
/// are these graphs bit for bit.
#[test]
fn poses_and_edges_are_bitwise_those_without_landmarks() {
    for (opts, sum) in [(small_default(), 0xf975_531a_4fbb_dcc3u64), (small_custom(), 0x1e5c_3185_eb2f_d8bd)] {
        let none = simulate_city_with_landmarks(&opts, CityNoise::Paper, &CityLandmarks::default()).unwrap();
        assert_eq!(checksum(&none), sum, "{opts:?}");
        assert_eq!(none.graph.landmark_count(), 0);
        assert!(none.graph.observations().is_empty() && none.truth_landmarks.is_empty());
        assert_eq!(none.graph.landmark_style(), LandmarkIds::Shared, "no landmarks: the graph is untouched");
        // A range given without landmarks changes nothing either (and is not checked).
        let none = simulate_city_with_landmarks(&opts, CityNoise::Paper, &trees(0, f64::NAN)).unwrap();
        assert_eq!(checksum(&none), sum);
        let with = simulate_city_with_landmarks(&opts, CityNoise::Paper, &trees(20, 2.0)).unwrap();
        assert_eq!(checksum(&with), sum, "landmarks moved the poses' random stream");
        assert_eq!(with.graph.ids(), none.graph.ids());
        assert_eq!(with.graph.landmark_count(), 20);
    }
    // The Gaussian noise too: the same graph with and without landmarks.
    let noise = CityNoise::Gaussian { anisotropy: 4.0, correlation: 0.3 };
    let opts = small_default();
    let a = simulate_city_with_noise(&opts, noise).unwrap();
    let b = simulate_city_with_landmarks(&opts, noise, &trees(10, 3.0)).unwrap();
    assert_eq!(checksum(&a), checksum(&b));
    assert_eq!(a.graph.edges(), b.graph.edges());
    // Default: no landmarks, range 2 grid cells.
    assert_eq!(CityLandmarks::default(), trees(0, 2.0));
    assert_eq!(checksum(&simulate_city(&opts).unwrap()), 0xf975_531a_4fbb_dcc3);
}

#[test]
fn landmarks_are_deterministic_per_seed() {
    let opts = small_default();
    let a = simulate_city_with_landmarks(&opts, CityNoise::Paper, &trees(15, 2.0)).unwrap();
    let b = simulate_city_with_landmarks(&opts, CityNoise::Paper, &trees(15, 2.0)).unwrap();
    assert_eq!(a.graph.observations(), b.graph.observations());
    assert_eq!(a.graph.landmark_initial(), b.graph.landmark_initial());
    assert_eq!(a.truth_landmarks, b.truth_landmarks);
    let c = simulate_city_with_landmarks(&CityOptions { seed: 4, ..opts.clone() }, CityNoise::Paper, &trees(15, 2.0)).unwrap();
    assert_ne!(a.truth_landmarks, c.truth_landmarks);
    // More landmarks: the first ones are where they were (placement draws come first, in order),
    // though their noise differs (drawn after all placements).
    let d = simulate_city_with_landmarks(&opts, CityNoise::Paper, &trees(30, 2.0)).unwrap();
    assert_eq!(a.truth_landmarks[..], d.truth_landmarks[..15]);
}

#[test]
fn every_landmark_is_observed_by_exactly_the_poses_within_range() {
    for (opts, k, range) in [(small_default(), 20, 2.0), (small_custom(), 12, 1.3), (small_default(), 8, 0.4), (small_custom(), 5, 4.5)] {
        let sim = simulate_city_with_landmarks(&opts, CityNoise::Paper, &trees(k, range)).unwrap();
        let g = &sim.graph;
        g.validate().unwrap();
        assert_eq!(g.landmark_count(), k, "exactly K landmarks");
        assert_eq!(sim.truth_landmarks.len(), k);
        assert_eq!(g.landmark_style(), LandmarkIds::Own);
        assert_eq!(g.landmark_ids(), (0..k as u64).collect::<Vec<_>>(), "ids 0..K, internal index = id");
        let extent = (opts.grid - 1) as f64;
        for &(x, y) in &sim.truth_landmarks {
            assert!((0.0..=extent).contains(&x) && (0.0..=extent).contains(&y), "({x}, {y}) off the grid");
        }
        // The observed (pose, landmark) pairs, in time order, are exactly those within range.
        let pairs: Vec<(usize, usize)> = g.observations().iter().map(|o| (o.i, landmark_of(o.target))).collect();
        let mut expected = Vec::new();
        for (i, p) in sim.truth.iter().enumerate() {
            for (l, &(x, y)) in sim.truth_landmarks.iter().enumerate() {
                if (p.x - x).powi(2) + (p.y - y).powi(2) <= range * range {
                    expected.push((i, l));
                }
            }
        }
        assert_eq!(pairs, expected, "{opts:?}, K {k}, range {range}");
        for l in 0..k {
            assert!(pairs.iter().any(|&(_, m)| m == l), "landmark {l} is not observed");
        }
        // Each vertex is the first observer's estimate composed with its observation.
        for (l, initial) in g.landmark_initial().iter().enumerate() {
            let o = g.observations().iter().find(|o| landmark_of(o.target) == l).unwrap();
            let at = g.initial()[o.i].unwrap();
            let v = at.translation() + at.rotation() * o.translation();
            assert_eq!(initial.unwrap(), (v.re, v.im));
        }
    }
}

#[test]
fn a_range_wider_than_the_grid_makes_every_pose_see_every_landmark() {
    let opts = CityOptions { poses: 200, grid: 10, seed: 2, ..Default::default() };
    for range in [30.0, 1e6, 1e300] {
        let sim = simulate_city_with_landmarks(&opts, CityNoise::Paper, &trees(3, range)).unwrap();
        assert_eq!(sim.graph.observations().len(), 200 * 3, "range {range}");
        let pairs: Vec<(usize, usize)> = sim.graph.observations().iter().map(|o| (o.i, landmark_of(o.target))).collect();
        let expected: Vec<(usize, usize)> = (0..200).flat_map(|i| (0..3).map(move |l| (i, l))).collect();
        assert_eq!(pairs, expected);
    }
}

#[test]
fn noise_free_measurements_are_the_true_relative_positions() {
    let opts = CityOptions { poses: 600, tau: 1e12, kappa: 1e12, seed: 5, ..Default::default() };
    let sim = simulate_city_with_landmarks(&opts, CityNoise::Paper, &trees(25, 2.5)).unwrap();
    assert!(sim.graph.observations().len() > 100);
    for o in sim.graph.observations() {
        let (dx, dy) = relative(sim.truth[o.i], sim.truth_landmarks[landmark_of(o.target)]);
        // sd 1e-6 per axis
        assert!((o.dx - dx).abs() < 1e-5 && (o.dy - dy).abs() < 1e-5, "({}, {}) vs ({dx}, {dy})", o.dx, o.dy);
        assert!(dx.hypot(dy) <= 2.5 + 1e-12, "observed from {} m", dx.hypot(dy));
        assert_eq!(o.information, [1e12, 0.0, 1e12]);
        assert_eq!(o.nu, 1e12);
    }
}

/// Information diag(tau, tau) (nu = tau, the edges' translational weight) and per-axis errors
/// of mean 0, variance 1/tau, uncorrelated: the odometry's convention.
#[test]
fn noise_has_variance_one_over_tau_per_axis() {
    for noise in [CityNoise::Paper, CityNoise::Gaussian { anisotropy: 9.0, correlation: 0.5 }] {
        let opts = CityOptions { poses: 3000, tau: 40.0, seed: 9, ..Default::default() };
        let sim = simulate_city_with_landmarks(&opts, noise, &trees(100, 2.0)).unwrap();
        let obs = sim.graph.observations();
        let n = obs.len() as f64;
        assert!(n > 5000.0, "{n} observations");
        let (mut mx, mut my, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for o in obs {
            assert_eq!(o.information, [40.0, 0.0, 40.0]);
            assert!((o.nu - 40.0).abs() < 1e-12);
            let (dx, dy) = relative(sim.truth[o.i], sim.truth_landmarks[landmark_of(o.target)]);
            let (ex, ey) = (o.dx - dx, o.dy - dy);
            mx += ex;
            my += ey;
            sxx += ex * ex;
            syy += ey * ey;
            sxy += ex * ey;
        }
        let var = 1.0 / 40.0;
        // standard errors: mean sqrt(var / n), variance var sqrt(2 / n): 5 of them
        for m in [mx / n, my / n] {
            assert!(m.abs() < 5.0 * (var / n).sqrt(), "mean {m}");
        }
        for v in [sxx / n, syy / n] {
            assert!((v / var - 1.0).abs() < 5.0 * (2.0 / n).sqrt(), "variance {v} vs {var}");
        }
        assert!((sxy / n / var).abs() < 5.0 / n.sqrt(), "covariance {}", sxy / n);
    }
}

#[test]
fn impossible_or_invalid_landmarks_are_errors() {
    let invalid = |opts: &CityOptions, l: CityLandmarks| match simulate_city_with_landmarks(opts, CityNoise::Paper, &l) {
        Err(Error::InvalidOptions(message)) => message,
        other => panic!("expected invalid options, got {:?}", other.map(|s| s.graph.landmark_count())),
    };
    let opts = small_default();
    for range in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let m = invalid(&opts, trees(3, range));
        assert!(m.starts_with("landmark range must be finite and positive"), "{m}");
    }
    assert!(invalid(&opts, trees(usize::MAX, 2.0)).starts_with("landmarks must be at most"));
    // 50 poses on a 10^5 x 10^5 grid cover a vanishing part of it: no position is within range.
    let sparse = CityOptions { poses: 50, grid: 100_000, ..Default::default() };
    let m = invalid(&sparse, trees(1, 2.0));
    assert!(m.starts_with(&format!("landmark 0: no pose within range 2 of {MAX_LANDMARK_DRAWS} random positions")), "{m}");
    // Their poses are fine without landmarks.
    simulate_city_with_landmarks(&sparse, CityNoise::Paper, &CityLandmarks::default()).unwrap();
}

#[test]
fn the_written_file_reads_back_with_its_landmarks() {
    let sim = simulate_city_with_landmarks(&small_custom(), CityNoise::Paper, &trees(7, 2.0)).unwrap();
    let initial: Vec<Pose> = sim.graph.initial().iter().map(|p| p.unwrap()).collect();
    let mut bytes = Vec::new();
    cplsync::io::write_g2o(&sim.graph, &initial, &mut bytes).unwrap();
    let text = String::from_utf8(bytes).unwrap();
    assert_eq!(text.lines().filter(|l| l.starts_with("LANDMARK2 ")).count(), sim.graph.observations().len());
    assert_eq!(text.lines().filter(|l| l.starts_with("VERTEX_XY ")).count(), 7);
    let (back, _) = cplsync::io::parse_graph(text.as_bytes(), "<simulated>").unwrap();
    assert_eq!(back.observations(), sim.graph.observations());
    assert_eq!(back.landmark_initial(), sim.graph.landmark_initial());
    assert_eq!(back.landmark_style(), LandmarkIds::Own);
    assert_eq!(back.edges(), sim.graph.edges());
}

fn rms(e: &[f64]) -> f64 {
    (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt()
}

/// Errors of a solution against the truth: of the poses' positions, of the landmarks, and of
/// every observed landmark in its observer's frame (the local error, free of the drift).
fn errors(sim: &Simulation, sol: &cplsync::Solution) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let poses = sol.poses.iter().zip(&sim.truth).map(|(p, t)| (p.x - t.x).hypot(p.y - t.y)).collect();
    let landmarks = sol.landmarks.iter().zip(&sim.truth_landmarks).map(|(l, t)| (l.0 - t.0).hypot(l.1 - t.1)).collect();
    let local = sim
        .graph
        .observations()
        .iter()
        .map(|o| {
            let k = landmark_of(o.target);
            let (a, b) = (relative(sol.poses[o.i], sol.landmarks[k]), relative(sim.truth[o.i], sim.truth_landmarks[k]));
            (a.0 - b.0).hypot(a.1 - b.1)
        })
        .collect();
    (poses, landmarks, local)
}

/// A 500-pose City with 20 landmarks solves certified, and its landmarks are where the truth
/// is: the solver's gauge puts pose 0 at its vertex (the identity), which is also the true
/// pose 0, so no alignment is needed. With the default noise the estimate drifts from the truth
/// (poses and landmarks alike, by about a metre at the far end); in the observers' frames the
/// landmarks are within centimetres; with little noise they are the truth.
#[test]
fn a_solve_is_certified_and_recovers_the_landmarks() {
    for (tau, kappa) in [(88.89, kappa_from_angular_rmse(0.05)), (1e8, 1e8)] {
        let opts = CityOptions { poses: 500, seed: 1, tau, kappa, ..Default::default() };
        let sim = simulate_city_with_landmarks(&opts, CityNoise::Paper, &trees(20, 2.0)).unwrap();
        assert_eq!(sim.truth[0], Pose::IDENTITY);
        assert_eq!(sim.graph.initial()[0], Some(Pose::IDENTITY));
        let sol = cplsync::solver::solve(&sim.graph, &Options::default()).unwrap();
        let r = &sol.report;
        assert!(r.certified, "not certified: {r:?}");
        assert_eq!((r.landmarks, r.observations), (20, sim.graph.observations().len()));
        assert_eq!(sol.landmark_ids, (0..20).collect::<Vec<u64>>());
        let (poses, landmarks, local) = errors(&sim, &sol);
        let worst = landmarks.iter().cloned().fold(0.0, f64::max);
        let (pose_rms, landmark_rms, local_rms) = (rms(&poses), rms(&landmarks), rms(&local));
        eprintln!(
            "tau {tau}: pose RMSE {pose_rms:.3e} m, landmark RMSE {landmark_rms:.3e} m (worst {worst:.3e} m), \
             in the observers' frames {local_rms:.3e} m"
        );
        let sd = (1.0 / tau).sqrt();
        if tau > 1e6 {
            // drift of the poses and landmarks alike: 2.3e-3 m RMSE, locally the noise (1e-4)
            assert!(worst < 100.0 * sd && landmark_rms < 2.0 * pose_rms, "landmark error {worst} at noise {sd}");
            assert!(local_rms < 3.0 * sd, "landmark RMSE in the observers' frames {local_rms} at noise {sd}");
        } else {
            // The landmarks are about as well placed as the poses that see them.
            assert!(landmark_rms < 2.0 * pose_rms + 0.05, "landmark RMSE {landmark_rms} vs pose RMSE {pose_rms}");
            assert!(local_rms < 0.15, "landmark RMSE in the observers' frames {local_rms}");
        }
        // Far better than their dead-reckoned vertices.
        let initial: Vec<f64> = sim
            .graph
            .landmark_initial()
            .iter()
            .zip(&sim.truth_landmarks)
            .map(|(l, t)| (l.unwrap().0 - t.0).hypot(l.unwrap().1 - t.1))
            .collect();
        assert!(landmark_rms < rms(&initial), "{landmark_rms} vs initial {}", rms(&initial));
    }
}
