//! `simulate::outliers`: counts, determinism, the truth of the labels, where each kind puts its
//! outliers, and the options it rejects.

use std::path::PathBuf;

use cplsync::robust::residual::{default_threshold, residuals};
use cplsync::simulate::outliers::{add_outliers, is_odometry, outlier_count, Corrupted, OutlierKind, OutlierOptions};
use cplsync::{Error, Options, Pose, PoseGraph, Weights};

fn intel() -> PoseGraph {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/intel.g2o");
    cplsync::io::read_graph(&path).unwrap().0
}

fn city(poses: usize, seed: u64) -> PoseGraph {
    let opts = cplsync::simulate::CityOptions { poses, grid: 10, seed, ..Default::default() };
    cplsync::simulate::simulate_city(&opts).unwrap().graph
}

/// The certified optimum of a clean graph.
fn clean(graph: &PoseGraph) -> Vec<Pose> {
    let solution = cplsync::solve(graph, &Options::default()).unwrap();
    assert!(solution.report.certified);
    solution.poses
}

fn loop_closures(graph: &PoseGraph) -> usize {
    graph.edges().iter().filter(|e| !is_odometry(graph, e)).count()
}

fn corrupt(graph: &PoseGraph, poses: &[Pose], kind: OutlierKind, rate: f64, seed: u64) -> Corrupted {
    add_outliers(graph, poses, &OutlierOptions { rate, kind, seed, ..Default::default() }).unwrap()
}

/// $A^{-1}$ in SE(2).
fn inverse(a: Pose) -> Pose {
    let (c, s) = (a.theta.cos(), a.theta.sin());
    Pose { x: -(c * a.x + s * a.y), y: s * a.x - c * a.y, theta: wrap(-a.theta) }
}

/// $AB$ in SE(2).
fn compose(a: Pose, b: Pose) -> Pose {
    let (c, s) = (a.theta.cos(), a.theta.sin());
    Pose { x: a.x + c * b.x - s * b.y, y: a.y + s * b.x + c * b.y, theta: wrap(a.theta + b.theta) }
}

fn wrap(a: f64) -> f64 {
    let t = a.rem_euclid(2.0 * std::f64::consts::PI);
    if t > std::f64::consts::PI {
        t - 2.0 * std::f64::consts::PI
    } else {
        t
    }
}

#[test]
fn the_count_follows_the_rate() {
    let g = intel();
    let poses = clean(&g);
    let l = loop_closures(&g);
    assert!(l > 500, "{l}");
    for (rate, expected) in [(0.0, 0), (0.5, l), (0.9, 9 * l), (0.75, 3 * l)] {
        let c = corrupt(&g, &poses, OutlierKind::Random, rate, 1);
        assert_eq!((c.outliers, c.loop_closures), (expected, l), "rate {rate}");
        assert_eq!(c.graph.m(), g.m() + expected);
        // The rate is the outliers' share of the corrupted graph's loop closures.
        if expected > 0 {
            assert!((c.outliers as f64 / loop_closures(&c.graph) as f64 - rate).abs() < 1e-3, "rate {rate}");
        }
    }
    assert_eq!(outlier_count(0.5, 17).unwrap(), 17);
    assert_eq!(outlier_count(0.75, 4).unwrap(), 12);
}

#[test]
fn deterministic_per_seed() {
    let g = city(400, 3);
    let poses = clean(&g);
    for kind in [OutlierKind::Random, OutlierKind::Local, OutlierKind::Grouped] {
        let a = corrupt(&g, &poses, kind, 0.5, 7);
        let b = corrupt(&g, &poses, kind, 0.5, 7);
        let c = corrupt(&g, &poses, kind, 0.5, 8);
        assert_eq!(a.graph.edges(), b.graph.edges(), "{kind:?}");
        assert_eq!(a.inlier, b.inlier);
        assert_eq!(a.outliers, c.outliers);
        assert_ne!(a.graph.edges(), c.graph.edges(), "{kind:?}");
    }
}

/// Every labelled outlier is wrong at the clean optimum ($r^2$ by `robust::residual`, above the
/// threshold), is a loop closure, and measures like a loop closure of the input (length and
/// information of one); every original edge is kept bitwise at its index and labelled inlier.
#[test]
fn labels_are_true() {
    let g = intel();
    let poses = clean(&g);
    let lengths: Vec<f64> = g.edges().iter().filter(|e| !is_odometry(&g, e)).map(|e| e.dx.hypot(e.dy)).collect();
    for kind in [OutlierKind::Random, OutlierKind::Local, OutlierKind::Grouped] {
        let c = corrupt(&g, &poses, kind, 0.5, 11);
        assert_eq!(c.inlier.len(), c.graph.m());
        assert_eq!(&c.graph.edges()[..g.m()], g.edges(), "{kind:?}");
        assert_eq!(c.graph.ids(), g.ids());
        let r2 = residuals(&c.graph, &poses);
        for (k, e) in c.graph.edges().iter().enumerate() {
            assert_eq!(c.inlier[k], k < g.m(), "{kind:?} edge {k}");
            if k < g.m() {
                continue;
            }
            assert!(r2[k] > default_threshold(), "{kind:?} edge {k}: r^2 = {}", r2[k]);
            assert!(!is_odometry(&c.graph, e) && e.i.abs_diff(e.j) > 1, "{kind:?} edge {k}: {} {}", e.i, e.j);
            assert!(g.edges().iter().any(|o| !is_odometry(&g, o) && o.information == e.information), "{kind:?} edge {k}");
            if kind != OutlierKind::Grouped {
                let length = e.dx.hypot(e.dy);
                assert!(lengths.iter().any(|&l| (l - length).abs() <= 1e-12 * l.max(1.0)), "{kind:?} edge {k}: {length}");
                assert!(e.dtheta > -std::f64::consts::PI && e.dtheta <= std::f64::consts::PI);
            }
        }
    }
}

#[test]
fn local_outliers_join_poses_at_most_20_apart() {
    let g = intel();
    let poses = clean(&g);
    let c = corrupt(&g, &poses, OutlierKind::Local, 0.5, 2);
    let gaps: Vec<usize> = c.graph.edges()[g.m()..].iter().map(|e| e.i.abs_diff(e.j)).collect();
    assert!(gaps.iter().all(|d| (2..=20).contains(d)), "{gaps:?}");
    // Both ends of the window are drawn.
    assert!(gaps.contains(&2) && gaps.contains(&20));
    // Random pairs are mostly far apart.
    let r = corrupt(&g, &poses, OutlierKind::Random, 0.5, 2);
    let far = r.graph.edges()[g.m()..].iter().filter(|e| e.i.abs_diff(e.j) > 20).count();
    assert!(far as f64 > 0.9 * r.outliers as f64, "{far} of {}", r.outliers);
}

/// A group's measurements all agree with one transform between the regions:
/// $X_{a+k} Z_k X_{b+k}^{-1} = M$ for its members $k$, and the regions are consecutive poses
/// more than the local window apart.
#[test]
fn grouped_outliers_are_mutually_consistent() {
    let g = city(600, 5);
    let poses = clean(&g);
    for group_size in [10, 7] {
        let c = add_outliers(&g, &poses, &OutlierOptions { rate: 0.5, kind: OutlierKind::Grouped, group_size, seed: 4, ..Default::default() }).unwrap();
        let outliers = &c.graph.edges()[g.m()..];
        assert_eq!(outliers.len(), c.outliers);
        assert!(c.outliers > 2 * group_size);
        let mut different_groups = Vec::new();
        for group in outliers.chunks(group_size) {
            let transform = |e: &cplsync::Edge| {
                let z = Pose { x: e.dx, y: e.dy, theta: e.dtheta };
                // M = X_i Z X_j^{-1}: the motion that takes X_j where the measurement puts it.
                compose(compose(poses[e.i], z), inverse(poses[e.j]))
            };
            let m = transform(&group[0]);
            for (k, e) in group.iter().enumerate() {
                assert_eq!((e.i, e.j), (group[0].i + k, group[0].j + k));
                assert!(group[0].i.abs_diff(group[0].j) > 20);
                let mk = transform(e);
                let d = (mk.x - m.x).hypot(mk.y - m.y) + wrap(mk.theta - m.theta).abs();
                assert!(d < 1e-9 * (1.0 + m.x.hypot(m.y)), "member {k}: {mk:?} against {m:?}");
                assert_eq!(e.information, group[0].information);
            }
            different_groups.push(m);
        }
        // The last group holds the remainder.
        assert_eq!(outliers.chunks(group_size).last().unwrap().len(), (c.outliers - 1) % group_size + 1);
        // Groups differ from each other.
        let (a, b) = (different_groups[0], different_groups[1]);
        assert!((a.x - b.x).abs() + (a.y - b.y).abs() > 1e-6);
    }
}

#[test]
fn a_graph_without_loop_closures_gets_none() {
    let mut g = PoseGraph::new("chain");
    for k in 0..5u64 {
        g.add_edge(k, k + 1, 1.0, 0.0, 0.1, Weights::KappaTau { kappa: 100.0, tau: 100.0 }).unwrap();
    }
    let poses = clean(&g);
    let c = corrupt(&g, &poses, OutlierKind::Random, 0.9, 0);
    assert_eq!((c.outliers, c.loop_closures, c.graph.m()), (0, 0, 5));
}

#[test]
fn bad_options_are_rejected() {
    let g = city(300, 1);
    let poses = clean(&g);
    let invalid = |opts: OutlierOptions, graph: &PoseGraph, poses: &[Pose]| match add_outliers(graph, poses, &opts) {
        Err(Error::InvalidOptions(m)) => m,
        other => panic!("{opts:?}: {:?}", other.map(|c| c.outliers)),
    };
    let base = OutlierOptions { rate: 0.5, ..Default::default() };
    for rate in [1.0, 1.5, -0.1, f64::NAN, f64::INFINITY] {
        let m = invalid(OutlierOptions { rate, ..base.clone() }, &g, &poses);
        assert!(m.contains("outlier rate must be in [0, 1)"), "{m}");
    }
    assert!(invalid(OutlierOptions { group_size: 0, ..base.clone() }, &g, &poses).contains("group size"));
    assert!(invalid(OutlierOptions { local_window: 1, ..base.clone() }, &g, &poses).contains("local window"));
    assert!(invalid(OutlierOptions { threshold: f64::NAN, ..base.clone() }, &g, &poses).contains("threshold"));
    assert!(invalid(base.clone(), &g, &poses[1..]).contains("clean poses"));
    // A threshold no measurement can pass: a clear error after the bounded attempts.
    let m = invalid(OutlierOptions { threshold: 1e300, ..base.clone() }, &g, &poses);
    assert!(m.contains("no outlier with r^2 above the threshold"), "{m}");
    // Two poses.
    let mut two = PoseGraph::new("two");
    two.add_edge(0, 1, 1.0, 0.0, 0.0, Weights::KappaTau { kappa: 1.0, tau: 1.0 }).unwrap();
    let m = invalid(base.clone(), &two, &[Pose { x: 0.0, y: 0.0, theta: 0.0 }; 2]);
    assert!(m.contains("at least 3 poses"), "{m}");
    // Groups that do not fit: 30 poses, groups of 10 more than 20 apart need 31.
    let opts = cplsync::simulate::CityOptions { poses: 30, grid: 3, loop_probability: 0.5, ..Default::default() };
    let small = cplsync::simulate::simulate_city(&opts).unwrap().graph;
    assert!(loop_closures(&small) > 0);
    let small_poses = clean(&small);
    let m = invalid(OutlierOptions { kind: OutlierKind::Grouped, ..base.clone() }, &small, &small_poses);
    assert!(m.contains("need at least 31 poses"), "{m}");
    assert!("foo".parse::<OutlierKind>().is_err());
}
