//! Marginal covariances (`cplsync::uncertainty`): the information matrix against finite
//! differences of the objective (written from its definition in `common::landmarks`), the
//! selected inverse against a dense inverse, a closed form, the world frame of priors, the
//! refusal at a non-minimum, and a bundled graph against sparse solves.

mod common;

use common::landmarks::{make_case, objective};
use cplsync::linalg::{c64, LowerCsc};
use cplsync::uncertainty::information::{information_matrix, Unknowns};
use cplsync::{Options, Pose, PoseGraph, Weights};

/// $\Lambda$ of `graph` at `poses`/`landmarks` as the library builds it, and its unknowns.
fn lambda_of(graph: &PoseGraph, poses: &[Pose], landmarks: &[(f64, f64)]) -> (LowerCsc<f64>, Unknowns, PoseGraph) {
    let extended = graph.with_world();
    let (rho, x) = cplsync::relaxation::rounding::complex_unknowns(&extended, poses, landmarks);
    let gauge = cplsync::relaxation::rounding::gauge_pose(&extended);
    let unknowns = Unknowns::new(&extended, gauge);
    (information_matrix(&extended, &rho, &x, &unknowns), unknowns, extended)
}

fn dense(a: &LowerCsc<f64>) -> Vec<Vec<f64>> {
    let n = a.n();
    let f = a.as_faer();
    let mut d = vec![vec![0.0; n]; n];
    for j in 0..n {
        for (i, v) in f.row_idx_of_col(j).zip(f.val_of_col(j)) {
            d[i][j] = *v;
            d[j][i] = *v;
        }
    }
    d
}

/// The poses and landmarks moved by the unknowns `xi` (body-frame for poses).
fn moved(unknowns: &Unknowns, poses: &[Pose], landmarks: &[(f64, f64)], xi: &[f64]) -> (Vec<Pose>, Vec<(f64, f64)>) {
    let p = poses
        .iter()
        .enumerate()
        .map(|(k, p)| match unknowns.pose[k] {
            Some(v) => {
                let d = p.rotation() * c64::new(xi[v], xi[v + 1]);
                Pose { x: p.x + d.re, y: p.y + d.im, theta: p.theta + xi[v + 2] }
            }
            None => *p,
        })
        .collect();
    let l = landmarks.iter().enumerate().map(|(k, l)| (l.0 + xi[unknowns.landmark[k]], l.1 + xi[unknowns.landmark[k] + 1])).collect();
    (p, l)
}

/// $\tfrac12\nabla^2 f$ by central second differences of the objective's definition.
fn finite_difference_lambda(graph: &PoseGraph, unknowns: &Unknowns, poses: &[Pose], landmarks: &[(f64, f64)]) -> Vec<Vec<f64>> {
    let n = unknowns.count;
    let h = 1e-4;
    let f = |xi: &[f64]| {
        let (p, l) = moved(unknowns, poses, landmarks, xi);
        objective(graph, &p, &l)
    };
    let mut out = vec![vec![0.0; n]; n];
    let mut xi = vec![0.0; n];
    for a in 0..n {
        for b in 0..=a {
            let mut at = |sa: f64, sb: f64| {
                xi[a] += sa * h;
                xi[b] += sb * h;
                let v = f(&xi);
                xi[a] -= sa * h;
                xi[b] -= sb * h;
                v
            };
            let d2 = (at(1.0, 1.0) - at(1.0, -1.0) - at(-1.0, 1.0) + at(-1.0, -1.0)) / (4.0 * h * h);
            out[a][b] = d2 / 2.0;
            out[b][a] = d2 / 2.0;
        }
    }
    out
}

fn max_abs(m: &[Vec<f64>]) -> f64 {
    m.iter().flatten().fold(0.0, |a, v| a.max(v.abs()))
}

fn dense_inverse(a: &[Vec<f64>]) -> Vec<Vec<f64>> {
    use faer::linalg::solvers::DenseSolveCore;
    let n = a.len();
    let m = faer::Mat::<f64>::from_fn(n, n, |i, j| a[i][j]);
    let inv = m.llt(faer::Side::Lower).expect("the information matrix is positive definite").inverse();
    (0..n).map(|i| (0..n).map(|j| inv[(i, j)]).collect()).collect()
}

/// Small problems of every kind: pose graph with loop closures, landmarks, position priors.
fn cases() -> Vec<(&'static str, common::landmarks::Case)> {
    vec![
        ("poses", make_case(1, 10, 0, 6, 0, 0, 0.05, true)),
        ("landmarks", make_case(2, 8, 5, 2, 3, 0, 0.05, true)),
        ("priors", make_case(3, 8, 3, 2, 3, 2, 0.05, true)),
    ]
}

#[test]
fn the_information_matrix_is_half_the_hessian_of_the_objective() {
    for (name, c) in cases() {
        let s = cplsync::solve(&c.graph, &Options::default()).unwrap();
        assert!(s.report.certified, "{name}");
        // At the optimum and at a point away from it (the formula is the exact Hessian anywhere).
        let away: Vec<Pose> = s.poses.iter().enumerate().map(|(k, p)| Pose { x: p.x + 0.1 * (k as f64).sin(), theta: p.theta + 0.2 * (k as f64).cos(), ..*p }).collect();
        for (poses, landmarks) in [(&s.poses, &s.landmarks), (&away, &s.landmarks)] {
            let (lambda, unknowns, _) = lambda_of(&c.graph, poses, landmarks);
            let got = dense(&lambda);
            let want = finite_difference_lambda(&c.graph, &unknowns, poses, landmarks);
            let scale = max_abs(&want);
            for a in 0..unknowns.count {
                for b in 0..unknowns.count {
                    assert!((got[a][b] - want[a][b]).abs() <= 1e-5 * scale, "{name} ({a},{b}): {} vs finite differences {}", got[a][b], want[a][b]);
                }
            }
        }
    }
}

#[test]
fn covariances_are_the_blocks_of_the_dense_inverse() {
    for (name, c) in cases() {
        let s = cplsync::solve(&c.graph, &Options::default()).unwrap();
        let cov = cplsync::covariances(&c.graph, &s.poses, &s.landmarks).unwrap();
        let (lambda, unknowns, extended) = lambda_of(&c.graph, &s.poses, &s.landmarks);
        let inv = dense_inverse(&dense(&lambda));
        let scale = max_abs(&inv);
        for (k, block) in cov.poses.iter().enumerate() {
            match unknowns.pose[k] {
                Some(v) => {
                    for a in 0..3 {
                        for b in 0..3 {
                            assert!((block[a][b] - inv[v + a][v + b]).abs() <= 1e-10 * scale, "{name} pose {k}");
                        }
                    }
                }
                None => assert_eq!(*block, [[0.0; 3]; 3], "{name}: the gauge pose does not move"),
            }
        }
        for (k, block) in cov.landmarks.iter().enumerate() {
            let v = unknowns.landmark[k];
            for a in 0..2 {
                for b in 0..2 {
                    assert!((block[a][b] - inv[v + a][v + b]).abs() <= 1e-10 * scale, "{name} landmark {k}");
                }
            }
        }
        // The gauge: the first pose, or nothing in the world frame of priors.
        assert_eq!(cov.gauge.is_none(), extended.world().is_some(), "{name}");
        assert_eq!(cov.gauge.is_none(), name == "priors");
        assert_eq!(cov.pose(c.graph.ids()[1]), Some(cov.poses[1]));
        assert_eq!(cov.landmark_ids.len(), c.graph.landmark_count());
    }
}

#[test]
fn one_edge_has_the_closed_form_covariance() {
    // Pose 0 fixed, pose 1 at the measurement: f = 2 kappa (1 - cos a) + tau |d|^2 in pose 1's
    // body coordinates, so Sigma = diag(1/tau, 1/tau, 1/kappa) with kappa = 2 I33, tau = I11.
    let mut g = PoseGraph::new("one edge");
    g.add_edge(0, 1, 1.5, -0.5, 0.7, Weights::Information([4.0, 0.0, 0.0, 4.0, 0.0, 10.0])).unwrap();
    let s = cplsync::solve(&g, &Options::default()).unwrap();
    let cov = cplsync::covariances(&g, &s.poses, &s.landmarks).unwrap();
    let c = cov.pose(1).unwrap();
    let want = [[0.25, 0.0, 0.0], [0.0, 0.25, 0.0], [0.0, 0.0, 1.0 / 20.0]];
    for a in 0..3 {
        for b in 0..3 {
            assert!((c[a][b] - want[a][b]).abs() < 1e-12, "{c:?}");
        }
    }
    assert_eq!(cov.gauge, Some(0));
    // In the world frame the position block turns with the pose (isotropic: unchanged) and a
    // chain of two edges adds the rotation's lever arm: Var(y) of pose 2 grows by L^2 Var(theta_1).
    let w = cplsync::uncertainty::to_world_frame(&s.poses[1], &c);
    assert!((w[0][0] - 0.25).abs() < 1e-12 && (w[2][2] - 0.05).abs() < 1e-12);
    let mut g2 = PoseGraph::new("two edges");
    let info = Weights::Information([4.0, 0.0, 0.0, 4.0, 0.0, 10.0]);
    g2.add_edge(0, 1, 1.0, 0.0, 0.0, info).unwrap();
    g2.add_edge(1, 2, 2.0, 0.0, 0.0, info).unwrap();
    let s2 = cplsync::solve(&g2, &Options::default()).unwrap();
    let c2 = cplsync::covariances(&g2, &s2.poses, &s2.landmarks).unwrap().pose(2).unwrap();
    // Pose 2 = pose 1 composed with (2, 0, 0): in pose 2's frame (aligned with pose 1's),
    // y varies by y_1 + 2 theta_1 + y_12: 0.25 + 4 * 0.05 + 0.25.
    assert!((c2[1][1] - (0.25 + 4.0 * 0.05 + 0.25)).abs() < 1e-12, "{c2:?}");
    assert!((c2[0][0] - 0.5).abs() < 1e-12 && (c2[2][2] - 0.1).abs() < 1e-12, "{c2:?}");
    assert!((c2[1][2] - 2.0 * 0.05).abs() < 1e-12, "{c2:?}");
}

#[test]
fn a_point_that_is_not_a_minimum_is_refused() {
    let mut g = PoseGraph::new("one edge");
    g.add_edge(0, 1, 1.0, 0.0, 0.0, Weights::KappaTau { kappa: 2.0, tau: 1.0 }).unwrap();
    let turned = [Pose::IDENTITY, Pose { x: 1.0, y: 0.0, theta: std::f64::consts::PI }];
    let err = cplsync::covariances(&g, &turned, &[]).unwrap_err();
    assert!(err.to_string().contains("not positive definite"), "{err}");
    let err = cplsync::covariances(&g, &turned[..1], &[]).unwrap_err();
    assert!(err.to_string().contains("1 poses"), "{err}");
    // A graph that cannot be solved is refused before anything is indexed (an empty one panicked).
    let err = cplsync::covariances(&PoseGraph::new("empty"), &[], &[]).unwrap_err();
    assert!(matches!(err, cplsync::Error::InvalidGraph { .. }), "{err}");
}

#[test]
fn the_tsv_reads_back_exactly() {
    let c = make_case(2, 8, 5, 2, 3, 0, 0.05, true);
    let s = cplsync::solve(&c.graph, &Options::default()).unwrap();
    let cov = cplsync::covariances(&c.graph, &s.poses, &s.landmarks).unwrap();
    let mut out = Vec::new();
    cplsync::uncertainty::write_tsv(&cov, &mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "kind\tid\txx\txy\txtheta\tyy\tytheta\tthetatheta");
    assert_eq!(lines.len(), 1 + cov.ids.len() + cov.landmark_ids.len());
    for (line, (id, c)) in lines[1..].iter().zip(cov.ids.iter().zip(&cov.poses)) {
        let f: Vec<&str> = line.split('\t').collect();
        assert_eq!((f[0], f[1].parse::<u64>().unwrap()), ("pose", *id));
        let v: Vec<f64> = f[2..].iter().map(|x| x.parse().unwrap()).collect();
        assert_eq!(v, vec![c[0][0], c[0][1], c[0][2], c[1][1], c[1][2], c[2][2]]);
    }
    for (line, (id, c)) in lines[1 + cov.ids.len()..].iter().zip(cov.landmark_ids.iter().zip(&cov.landmarks)) {
        let f: Vec<&str> = line.split('\t').collect();
        assert_eq!((f[0], f[1].parse::<u64>().unwrap(), f.len()), ("landmark", *id, 8));
        assert_eq!((f[2].parse::<f64>().unwrap(), f[3].parse::<f64>().unwrap(), f[5].parse::<f64>().unwrap()), (c[0][0], c[0][1], c[1][1]));
        assert!(f[4].is_empty() && f[6].is_empty() && f[7].is_empty());
    }
}

#[test]
fn a_bundled_graph_agrees_with_sparse_solves() {
    let (g, _) = cplsync::io::read_graph(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/intel.g2o"))).unwrap();
    let s = cplsync::solve(&g, &Options::default()).unwrap();
    assert!(s.report.certified);
    let cov = cplsync::covariances(&g, &s.poses, &s.landmarks).unwrap();
    let (lambda, unknowns, _) = lambda_of(&g, &s.poses, &s.landmarks);
    let mut llt = cplsync::linalg::SparseLlt::<f64>::with_symbolic(cplsync::linalg::SparseLlt::<f64>::analyze(&lambda, None).unwrap());
    llt.factor(&lambda).unwrap();
    for k in [1, 2, 500, 1000, g.n() - 1] {
        let v = unknowns.pose[k].unwrap();
        let mut rhs = faer::Mat::<f64>::zeros(unknowns.count, 3);
        for a in 0..3 {
            rhs[(v + a, a)] = 1.0;
        }
        llt.solve_in_place(rhs.as_mut());
        let c = cov.poses[k];
        for a in 0..3 {
            for b in 0..3 {
                assert!((c[a][b] - rhs[(v + a, b)]).abs() <= 1e-9 * rhs[(v + b, b)].abs().max(1e-300), "pose {k} ({a},{b})");
            }
        }
    }
    // Every block is a covariance: symmetric, positive definite (but the gauge pose's).
    for (k, c) in cov.poses.iter().enumerate().skip(1) {
        let det2 = c[0][0] * c[1][1] - c[0][1] * c[1][0];
        assert!(c[0][0] > 0.0 && det2 > 0.0 && c[2][2] > 0.0 && c[0][1] == c[1][0], "pose {k}: {c:?}");
    }
}
