//! The file's own chi-square (issue 13): the minorant inequality, the chi-square's derivatives,
//! the refinement, and the certified lower bound against every set of poses we can produce.

mod common;

use std::path::PathBuf;

use common::{generate, Spec, WeightKind};
use cplsync::model::chi2::{chi2, chi2_gradient, edge_chi2, information_matrix, residual, residual_jacobians};
use cplsync::objective::minorant::{adapted_weights, minorant_graph, scaled_weights, weights, MinorantRule};
use cplsync::objective::refine::{levenberg_marquardt, RefineOptions};
use cplsync::{Edge, Objective, Options, Pose, PoseGraph, Weights};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn data(name: &str) -> PoseGraph {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data").join(name);
    cplsync::io::read_graph(&path).unwrap().0
}

fn chi2_options() -> Options {
    Options { objective: Objective::Chi2, ..Default::default() }
}

/// A random symmetric positive definite information matrix: `B B^T + eps I` scaled per axis,
/// so that anisotropy, correlations and angle-translation coupling all occur; as an edge.
fn random_edge(rng: &mut StdRng) -> Edge {
    let mut b = [[0.0; 3]; 3];
    for row in &mut b {
        for v in row.iter_mut() {
            *v = rng.gen_range(-1.0..1.0);
        }
    }
    let scale = [10f64.powf(rng.gen_range(-1.0..3.0)), 10f64.powf(rng.gen_range(-1.0..3.0)), 10f64.powf(rng.gen_range(-1.0..3.0))];
    let mut m = [[0.0; 3]; 3];
    for k in 0..3 {
        for l in 0..3 {
            let bb: f64 = (0..3).map(|c| b[k][c] * b[l][c]).sum::<f64>() + if k == l { 1e-3 } else { 0.0 };
            m[k][l] = bb * (scale[k] * scale[l]).sqrt();
        }
    }
    // Sometimes no coupling, sometimes isotropic.
    match rng.gen_range(0..4) {
        0 => {
            m[0][2] = 0.0;
            m[1][2] = 0.0;
            m[2][0] = 0.0;
            m[2][1] = 0.0;
        }
        1 => {
            let t = m[0][0];
            m = [[t, 0.0, 0.0], [0.0, t, 0.0], [0.0, 0.0, m[2][2]]];
        }
        _ => {}
    }
    let info = [m[0][0], m[0][1], m[0][2], m[1][1], m[1][2], m[2][2]];
    let mut g = PoseGraph::new("<edge>");
    let (dx, dy, dth) = (rng.gen_range(-3.0..3.0), rng.gen_range(-3.0..3.0), rng.gen_range(-3.0..3.0));
    g.add_edge(0, 1, dx, dy, dth, Weights::Information(info)).expect("positive definite");
    g.edges()[0]
}

fn random_pose(rng: &mut StdRng) -> Pose {
    Pose { x: rng.gen_range(-5.0..5.0), y: rng.gen_range(-5.0..5.0), theta: rng.gen_range(-4.0..4.0) }
}

/// The isotropic term of the papers' cost with weights (tau, kappa) = (a, b).
fn minorant_term(edge: &Edge, pi: &Pose, pj: &Pose, a: f64, b: f64) -> f64 {
    let rot = (pi.rotation() * edge.rotation() - pj.rotation()).norm_sqr();
    let tr = (pj.translation() - pi.translation() - pi.rotation() * edge.translation()).norm_sqr();
    b * rot + a * tr
}

/// Smallest eigenvalue of a symmetric 3x3 matrix (dense, faer).
fn min_eigenvalue(m: [[f64; 3]; 3]) -> f64 {
    let a = faer::Mat::<f64>::from_fn(3, 3, |i, j| m[i][j]);
    let values = a.self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
    values[0]
}

#[test]
fn the_minorant_never_exceeds_an_edges_chi_square() {
    let mut rng = StdRng::seed_from_u64(13);
    let mut worst = f64::NEG_INFINITY;
    for _ in 0..3000 {
        let edge = random_edge(&mut rng);
        let info = information_matrix(&edge);
        let (u, v) = (rng.gen_range(0.0..2.0), rng.gen_range(0.0..2.0));
        for (a, b) in [scaled_weights(&edge), adapted_weights(&edge, u, v), adapted_weights(&edge, 1.0, 0.0), adapted_weights(&edge, 0.0, 1.0)] {
            assert!(a > 0.0 && b > 0.0, "weights must stay positive: {a} {b}");
            // I - diag(a, a, b) is positive semidefinite (dense eigenvalues, relative round-off).
            let mut d = info;
            d[0][0] -= a;
            d[1][1] -= a;
            d[2][2] -= b;
            let scale = info[0][0].max(info[1][1]).max(info[2][2]);
            assert!(min_eigenvalue(d) >= -1e-12 * scale, "I - diag(a,a,b) has eigenvalue {} (scale {scale})", min_eigenvalue(d));
            for _ in 0..5 {
                let (pi, pj) = (random_pose(&mut rng), random_pose(&mut rng));
                let full = edge_chi2(&edge, &pi, &pj);
                let minor = minorant_term(&edge, &pi, &pj, a, b);
                worst = worst.max((minor - full) / full.max(1e-300));
                assert!(minor <= full * (1.0 + 1e-12), "minorant {minor} > chi2 {full}");
            }
        }
    }
    assert!(worst < 0.0, "never reached: {worst}");
}

#[test]
fn isotropic_information_makes_the_minorant_exact_up_to_the_chord() {
    // diag(t, t, w): (a, b) = (t, w) up to the safety shrink, and with zero angle residual the
    // minorant equals the chi-square.
    let mut g = PoseGraph::new("<iso>");
    g.add_edge(0, 1, 1.0, 0.5, 0.3, Weights::Information([40.0, 0.0, 0.0, 40.0, 0.0, 90.0])).unwrap();
    let e = g.edges()[0];
    let (a, b) = scaled_weights(&e);
    assert!((a / 40.0 - 1.0).abs() < 1e-9 && (b / 90.0 - 1.0).abs() < 1e-9);
    let pi = Pose { x: 0.2, y: -0.1, theta: 0.7 };
    // pj with angle residual exactly zero and some translation residual.
    let pj = Pose { x: 3.0, y: 1.0, theta: 0.7 + 0.3 };
    let full = edge_chi2(&e, &pi, &pj);
    let minor = minorant_term(&e, &pi, &pj, a, b);
    assert!(((full - minor) / full).abs() < 1e-9, "{full} vs {minor}");
    // With an angle residual phi the difference is b (phi^2 - 4 sin^2(phi/2)).
    let phi: f64 = 0.4;
    let pj2 = Pose { theta: pj.theta + phi, ..pj };
    let diff = edge_chi2(&e, &pi, &pj2) - minorant_term(&e, &pi, &pj2, a, b);
    let expected = b * (phi * phi - 4.0 * (phi / 2.0).sin().powi(2)) + (40.0 - a) * 0.0;
    let tr2 = {
        let r = residual(&e, &pi, &pj2);
        r[0] * r[0] + r[1] * r[1]
    };
    assert!((diff - expected - (40.0 - a) * tr2 - (90.0 - b) * phi * phi).abs() < 1e-9 * full, "{diff} vs {expected}");
}

#[test]
fn chi_square_gradient_and_jacobians_match_finite_differences() {
    let problem = generate(5, &Spec::new(12).extra(8, 2).noise(0.2, 0.2).weights(WeightKind::Information));
    let graph = &problem.graph;
    let mut rng = StdRng::seed_from_u64(7);
    let poses: Vec<Pose> = problem
        .truth
        .iter()
        .map(|p| Pose { x: p.x + rng.gen_range(-0.3..0.3), y: p.y + rng.gen_range(-0.3..0.3), theta: p.theta + rng.gen_range(-0.3..0.3) })
        .collect();
    let g = chi2_gradient(graph, &poses);
    let h = 1e-6;
    let f = |p: &[Pose]| chi2(graph, p);
    for k in 0..graph.n() {
        for d in 0..3 {
            let bump = |s: f64| {
                let mut p = poses.clone();
                match d {
                    0 => p[k].x += s,
                    1 => p[k].y += s,
                    _ => p[k].theta += s,
                }
                p
            };
            let fd = (f(&bump(h)) - f(&bump(-h))) / (2.0 * h);
            assert!((fd - g[k][d]).abs() <= 1e-5 * (1.0 + fd.abs()), "pose {k} coord {d}: {fd} vs {}", g[k][d]);
        }
    }
    // Jacobians of one edge's residual.
    for edge in graph.edges().iter().take(6) {
        let (pi, pj) = (poses[edge.i], poses[edge.j]);
        let (_, ji, jj) = residual_jacobians(edge, &pi, &pj);
        for (which, jac) in [(0, ji), (1, jj)] {
            for d in 0..3 {
                let moved = |s: f64| {
                    let (mut a, mut b) = (pi, pj);
                    let p = if which == 0 { &mut a } else { &mut b };
                    match d {
                        0 => p.x += s,
                        1 => p.y += s,
                        _ => p.theta += s,
                    }
                    residual(edge, &a, &b)
                };
                let (rp, rm) = (moved(h), moved(-h));
                for row in 0..3 {
                    let fd = (rp[row] - rm[row]) / (2.0 * h);
                    assert!((fd - jac[row][d]).abs() <= 1e-6 * (1.0 + fd.abs()), "J{which}[{row}][{d}]: {fd} vs {}", jac[row][d]);
                }
            }
        }
    }
}

#[test]
fn the_residual_is_g2os_error() {
    // g2o: e = t2v(Z^-1 X_i^-1 X_j), computed here by composing SE(2) matrices.
    let mut rng = StdRng::seed_from_u64(3);
    for _ in 0..200 {
        let edge = random_edge(&mut rng);
        let (pi, pj) = (random_pose(&mut rng), random_pose(&mut rng));
        let m = |x: f64, y: f64, t: f64| [[t.cos(), -t.sin(), x], [t.sin(), t.cos(), y], [0.0, 0.0, 1.0]];
        let inv = |a: [[f64; 3]; 3]| {
            // [R t; 0 1]^-1 = [R^T -R^T t; 0 1]
            let (r00, r01, r10, r11) = (a[0][0], a[1][0], a[0][1], a[1][1]);
            [[r00, r01, -(r00 * a[0][2] + r01 * a[1][2])], [r10, r11, -(r10 * a[0][2] + r11 * a[1][2])], [0.0, 0.0, 1.0]]
        };
        let mul = |a: [[f64; 3]; 3], b: [[f64; 3]; 3]| {
            let mut c = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
                }
            }
            c
        };
        let z = m(edge.dx, edge.dy, edge.dtheta);
        let e = mul(inv(z), mul(inv(m(pi.x, pi.y, pi.theta)), m(pj.x, pj.y, pj.theta)));
        let expected = [e[0][2], e[1][2], e[1][0].atan2(e[0][0])];
        let got = residual(&edge, &pi, &pj);
        for k in 0..3 {
            assert!((got[k] - expected[k]).abs() < 1e-9, "{got:?} vs {expected:?}");
        }
    }
}

#[test]
fn the_refinement_never_increases_chi_square_and_reaches_a_stationary_point() {
    for seed in 0..6 {
        let problem = generate(seed, &Spec::new(40).extra(25, 3).noise(0.1, 0.1).weights(WeightKind::Information).initial(true));
        let graph = &problem.graph;
        let start: Vec<Pose> = graph.initial().iter().map(|p| p.unwrap()).collect();
        let r = levenberg_marquardt(graph, &start, &RefineOptions::default()).unwrap();
        assert!(r.chi2 <= r.start_chi2, "seed {seed}: {} > {}", r.chi2, r.start_chi2);
        assert!((r.chi2 - chi2(graph, &r.poses)).abs() <= 1e-9 * r.chi2.max(1.0));
        // The gauge pose stays where it was.
        assert_eq!(r.poses[0], Pose { theta: cplsync::model::chi2::wrap_angle(start[0].theta), ..start[0] });
        // Stationary: the gradient (gauge pose excluded) is tiny against the data's scale.
        let g = chi2_gradient(graph, &r.poses);
        let norm: f64 = g.iter().skip(1).flat_map(|v| v.iter()).map(|v| v * v).sum::<f64>().sqrt();
        let scale: f64 = graph.edges().iter().map(|e| e.information[0] + e.information[3] + e.information[5]).sum();
        assert!(norm <= 1e-4 * scale.sqrt() * (1.0 + r.chi2.sqrt()), "seed {seed}: |grad| {norm}");
        // A start that does not fit the graph is refused (a short one was indexed out of range).
        let err = levenberg_marquardt(graph, &start[..2], &RefineOptions::default()).map(|_| ()).unwrap_err();
        assert!(err.to_string().contains("2 poses given"), "{err}");
        let mut nan = start.clone();
        nan[3].theta = f64::NAN;
        assert!(levenberg_marquardt(graph, &nan, &RefineOptions::default()).is_err());
    }
    // Its chi-square is of pose-to-pose edges: a graph with landmarks is refused.
    let mut g = PoseGraph::new("landmark");
    g.add_edge(0, 1, 1.0, 0.0, 0.0, Weights::KappaTau { kappa: 1.0, tau: 1.0 }).unwrap();
    g.add_observation(1, 0, 1.0, 1.0, [1.0, 0.0, 1.0]).unwrap();
    let err = levenberg_marquardt(&g, &[Pose::IDENTITY; 2], &RefineOptions::default()).map(|_| ()).unwrap_err();
    assert!(matches!(err, cplsync::Error::InvalidOptions(_)), "{err}");
}

#[test]
fn the_lower_bound_never_exceeds_the_chi_square_of_any_poses() {
    for seed in 0..4 {
        let problem = generate(seed, &Spec::new(60).extra(40, 4).noise(0.15, 0.15).weights(WeightKind::Information).initial(true));
        let graph = &problem.graph;
        let sol = cplsync::solve(graph, &chi2_options()).unwrap();
        let gap = sol.report.chi2_gap.clone().expect("chi2 solve fills chi2_gap");
        assert!(gap.lower_bound > 0.0 && gap.lower_bound <= gap.chi2, "seed {seed}: {gap:?}");
        assert!((gap.chi2 - chi2(graph, &sol.poses)).abs() <= 1e-9 * gap.chi2);
        assert!((gap.gap - (gap.angle_term + gap.dropped_information + gap.minorant_gap)).abs() <= 1e-9 * gap.chi2, "split");
        assert!(gap.angle_term >= 0.0 && gap.dropped_information >= -1e-9 * gap.chi2 && gap.minorant_gap >= -1e-9 * gap.chi2);
        // Poses of every kind: the truth, random ones, local minima from the odometry, the
        // isotropic model's optimum, and the returned ones.
        let mut rng = StdRng::seed_from_u64(seed);
        let mut tries: Vec<Vec<Pose>> = vec![problem.truth.clone(), sol.poses.clone()];
        tries.push(graph.initial().iter().map(|p| p.unwrap()).collect());
        let odometry: Vec<Pose> = graph.initial().iter().map(|p| p.unwrap()).collect();
        tries.push(levenberg_marquardt(graph, &odometry, &RefineOptions::default()).unwrap().poses);
        tries.push(cplsync::solve(graph, &Options::default()).unwrap().poses);
        for _ in 0..20 {
            tries.push((0..graph.n()).map(|_| random_pose(&mut rng)).collect());
        }
        for (k, p) in tries.iter().enumerate() {
            let c = chi2(graph, p);
            assert!(gap.lower_bound <= c * (1.0 + 1e-12), "seed {seed} try {k}: bound {} > chi2 {c}", gap.lower_bound);
            // And the bound certify_chi2 computes for those poses too.
            if k < 5 {
                let other = cplsync::certify_chi2(graph, p, &Options::default()).unwrap();
                assert!(other.lower_bound <= c * (1.0 + 1e-12) && (other.chi2 - c).abs() <= 1e-9 * c.max(1.0));
                assert!(other.lower_bound <= sol.report.chi2 * (1.0 + 1e-12));
            }
        }
        // The refined chi2 is no worse than the isotropic optimum's.
        assert!(sol.report.chi2 <= cplsync::solve(graph, &Options::default()).unwrap().report.chi2 * (1.0 + 1e-12));
    }
}

#[test]
fn an_isotropic_graphs_chi_square_optimum_is_certified_to_within_1e_3() {
    // M3500: information diag(t, t, t) on every edge; the isotropic minorant is exact but for
    // the angle term, and the gap closes.
    let graph = data("M3500.g2o");
    let sol = cplsync::solve(&graph, &chi2_options()).unwrap();
    let gap = sol.report.chi2_gap.as_ref().unwrap();
    assert!(sol.report.certified, "the minorant is certified");
    assert!(gap.relative_gap <= 1e-3, "relative gap {}", gap.relative_gap);
    assert!(gap.dropped_information <= 1e-6 * gap.chi2, "nothing dropped: {}", gap.dropped_information);
    assert_eq!(gap.lower_bounds.len(), 1, "no coupling: one minorant");
    // certify_chi2 of the returned poses gives the same bound.
    let again = cplsync::certify_chi2(&graph, &sol.poses, &Options::default()).unwrap();
    assert!((again.lower_bound - gap.lower_bound).abs() <= 1e-6 * gap.lower_bound);
    assert!(again.relative_gap <= 1e-3);
}

#[test]
fn coupled_information_solves_an_adapted_minorant_with_a_better_bound() {
    // intel: information with angle-translation coupling; the solve certifies one minorant,
    // adapted to the refined poses, whose bound beats the scaled minorant's (30.7 -> 39.7 when
    // measured); certify_chi2 solves both and keeps the larger.
    let graph = data("intel.g2o");
    let sol = cplsync::solve(&graph, &chi2_options()).unwrap();
    let gap = sol.report.chi2_gap.as_ref().unwrap();
    assert_eq!(gap.lower_bounds.len(), 1);
    assert_eq!(gap.lower_bounds[0].0, MinorantRule::Adapted);
    assert!(sol.report.certified && gap.minorant_certified);
    let scaled = cplsync::solver::solve(&minorant_graph(&graph, &weights(&graph, MinorantRule::Scaled, None)).unwrap(), &Options::default()).unwrap();
    assert!(gap.lower_bound > scaled.report.dual_bound * 1.1, "{} vs {}", gap.lower_bound, scaled.report.dual_bound);
    assert!(gap.lower_bound <= gap.chi2 && gap.chi2 < cplsync::solve(&graph, &Options::default()).unwrap().report.chi2);
    let again = cplsync::certify_chi2(&graph, &sol.poses, &Options::default()).unwrap();
    assert_eq!(again.lower_bounds.len(), 2);
    assert!((again.lower_bounds[0].1 - scaled.report.dual_bound).abs() <= 1e-9 * scaled.report.dual_bound);
    assert!(again.lower_bound >= again.lower_bounds[0].1 && again.lower_bound <= gap.chi2);
}

#[test]
fn minorant_weights_build_a_valid_isotropic_graph() {
    let graph = data("kitti_05.g2o");
    let w = weights(&graph, MinorantRule::Scaled, None);
    let g = minorant_graph(&graph, &w).unwrap();
    assert_eq!((g.n(), g.m()), (graph.n(), graph.m()));
    for (e, &(a, b)) in g.edges().iter().zip(&w) {
        assert_eq!((e.tau, e.kappa), (a, b));
    }
}

#[test]
fn bad_information_is_still_rejected_with_file_and_line() {
    let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 2 0 1 0 1\n";
    let err = cplsync::io::parse_str(text, "bad.g2o").unwrap_err().to_string();
    assert!(err.starts_with("bad.g2o:3:") && err.contains("not positive definite"), "{err}");
}

#[test]
fn solver_solve_refuses_the_chi_square_objective() {
    let graph = data("intel.g2o");
    let err = cplsync::solver::solve(&graph, &chi2_options()).unwrap_err();
    assert!(matches!(err, cplsync::Error::InvalidOptions(_)));
}

#[test]
fn a_tree_needs_no_refinement_and_its_gap_is_at_round_off() {
    use cplsync::simulate::{simulate_shape, Shape, ShapeOptions};
    let sim = simulate_shape(&ShapeOptions { shape: Shape::Star, poses: 500, ..Default::default() }).unwrap();
    let sol = cplsync::solve(&sim.graph, &chi2_options()).unwrap();
    let gap = sol.report.chi2_gap.as_ref().unwrap();
    // Every measurement is met exactly by composition: chi2 ~ 0, no Levenberg-Marquardt step.
    assert_eq!(gap.refine_iterations, 0);
    assert!(gap.chi2 <= gap.round_off_level && gap.lower_bound >= 0.0, "{gap:?}");
    let text = sol.report.summary("star", false);
    assert!(text.contains("relative bound undefined"), "{text}");
}

#[test]
fn reweighting_checks_every_weight() {
    let graph = data("intel.g2o");
    assert!(graph.reweighted(&[(1.0, 1.0)]).is_err(), "wrong length");
    let mut w = vec![(2.0, 3.0); graph.m()];
    let g = graph.reweighted(&w).unwrap();
    assert!(g.edges().iter().all(|e| e.kappa == 2.0 && e.tau == 3.0 && e.information == [3.0, 0.0, 0.0, 3.0, 0.0, 1.0]));
    assert_eq!((g.ids(), g.initial()), (graph.ids(), graph.initial()));
    w[7] = (f64::NAN, 1.0);
    let err = graph.reweighted(&w).unwrap_err().to_string();
    assert!(err.starts_with("edge 7:"), "{err}");
}

#[test]
fn a_time_limit_stops_the_chi_square_solve_with_a_valid_bound() {
    let graph = data("CSAIL.g2o");
    let options = Options { objective: Objective::Chi2, time_limit: Some(0.0), ..Default::default() };
    let sol = cplsync::solve(&graph, &options).unwrap();
    let gap = sol.report.chi2_gap.as_ref().unwrap();
    assert_eq!(sol.report.halted, Some(cplsync::base::Halt::TimeLimit));
    assert!(!sol.report.certified);
    assert_eq!(gap.refine_iterations, 0, "the refinement polls the limit first");
    assert!((gap.chi2 - chi2(&graph, &sol.poses)).abs() <= 1e-9 * gap.chi2);
    assert!(gap.lower_bound >= 0.0 && gap.lower_bound <= gap.chi2);
    assert!(sol.report.summary("CSAIL", false).contains("time limit"));
}
