//! Landmarks and priors (CPL-SLAM): the implicit data matrix against a dense one built from the
//! definition, the elimination of positions and landmarks against a dense least-squares solve,
//! exact recovery without noise, priors in the world frame, and a soundness harness (no
//! certificate without a dense proof of $S \succeq -\eta I$ within the reference's resolution).
//!
//! The dense references here are built from the terms of the objective alone (every term is
//! $w|a^Hz|^2$ in $z = (\rho, l, x)$), independently of `cplsync::model::problem`.

mod common;

use common::landmarks::{in_frame, make_case, objective, rel};

use common::cz;
use cplsync::linalg::{c64, CMat};
use cplsync::model::problem::DataMatrix;
use cplsync::{Options, Pose, PoseGraph, Weights};
use faer::Mat;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// The terms of the objective of a solver-level graph (priors already turned into a world
/// pose) as $(w, [(\text{variable}, a)])$ with the term $w|\sum a\,z_{\text{var}}|^2$; variables:
/// translation nodes $0..n_t$, then rotations $n_t..n_t+n$.
fn terms(g: &PoseGraph) -> Vec<(f64, Vec<(usize, c64)>)> {
    let nt = g.translation_nodes();
    let mut out = Vec::new();
    for e in g.edges() {
        let xt = c64::new(e.dtheta.cos(), e.dtheta.sin());
        let t = c64::new(e.dx, e.dy);
        out.push((e.kappa, vec![(nt + e.i, xt), (nt + e.j, cz(-1.0))]));
        out.push((e.tau, vec![(e.j, cz(1.0)), (e.i, cz(-1.0)), (nt + e.i, -t)]));
    }
    for o in g.observations() {
        let h = g.node(o.target);
        out.push((o.nu, vec![(h, cz(1.0)), (o.i, cz(-1.0)), (nt + o.i, -o.translation())]));
    }
    out
}

/// The dense quadratic form $W$ of (P) ($f = z^HWz$) from [`terms`].
fn dense_w(g: &PoseGraph) -> Mat<c64> {
    let dim = g.translation_nodes() + g.n();
    let mut w = Mat::<c64>::zeros(dim, dim);
    for (weight, a) in terms(g) {
        for &(p, ap) in &a {
            for &(q, aq) in &a {
                w[(p, q)] += ap.conj() * aq * weight;
            }
        }
    }
    w
}

/// $\tilde Q$ as the Schur complement of the translation block of $W$ (pseudo-inverse through
/// the anchored last node, whose position the objective does not need: a shift of all
/// positions changes nothing).
fn dense_q(g: &PoseGraph) -> Mat<c64> {
    use faer::linalg::solvers::DenseSolveCore;
    let (nt, n) = (g.translation_nodes(), g.n());
    let w = dense_w(g);
    let m = nt - 1;
    let a = Mat::<c64>::from_fn(m, m, |i, j| w[(i, j)]);
    let b = Mat::<c64>::from_fn(m, n, |i, j| w[(i, nt + j)]);
    let c = Mat::<c64>::from_fn(n, n, |i, j| w[(nt + i, nt + j)]);
    let inv = a.partial_piv_lu().inverse();
    &c - b.adjoint() * &inv * &b
}

fn implicit_q(q: &DataMatrix) -> Mat<c64> {
    common::implicit_q_dense(q)
}

fn fro(m: &Mat<c64>) -> f64 {
    let mut s = 0.0;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            s += m[(i, j)].norm_sqr();
        }
    }
    s.sqrt()
}

#[test]
fn the_implicit_q_with_landmarks_and_priors_equals_the_dense_one_from_the_definition() {
    for seed in 0..12u64 {
        let chain = seed % 3 != 0; // every third: poses connected only through landmarks
        let c = make_case(seed, 3 + seed as usize % 7, 2 + seed as usize % 5, (seed % 3) as usize, 3, (seed % 2) as usize * 2, 0.1, chain);
        let Ok(()) = c.graph.validate() else { continue };
        let g = c.graph.with_world();
        let q = DataMatrix::new(&g).unwrap();
        let (qi, qd) = (implicit_q(&q), dense_q(&g));
        let err = fro(&(&qi - &qd)) / fro(&qd);
        assert!(err < 1e-10, "seed {seed}: implicit vs dense Q differ by {err:e} (relative)");
        // And the library's own dense reference (Eq. 13 with the extended Laplacian).
        let qr = DataMatrix::dense_reference(&g);
        assert!(fro(&(&qr - &qd)) / fro(&qd) < 1e-10, "seed {seed}: dense_reference differs");
    }
}

#[test]
fn eliminated_positions_and_landmarks_solve_the_dense_least_squares_problem() {
    for seed in 0..8u64 {
        let c = make_case(100 + seed, 6, 4, 1, 3, 0, 0.2, true);
        let g = &c.graph;
        let q = DataMatrix::new(g).unwrap();
        let mut rng = StdRng::seed_from_u64(seed);
        let x: Vec<c64> = (0..g.n()).map(|_| {
            let t: f64 = rng.gen_range(-3.0..3.0);
            c64::new(t.cos(), t.sin())
        }).collect();
        let rho = q.translations(&x);
        assert_eq!(rho.len(), g.n() + g.landmark_count());
        // Dense: minimize over the translation nodes (last anchored at 0) with x fixed.
        use faer::linalg::solvers::DenseSolveCore;
        let nt = g.translation_nodes();
        let w = dense_w(g);
        let m = nt - 1;
        let a = Mat::<c64>::from_fn(m, m, |i, j| w[(i, j)]);
        let bx = Mat::<c64>::from_fn(m, 1, |i, _| (0..g.n()).map(|j| w[(i, nt + j)] * x[j]).sum::<c64>());
        let sol = a.partial_piv_lu().inverse() * &bx;
        for i in 0..m {
            let want = -sol[(i, 0)];
            assert!((rho[i] - want).norm() < 1e-9 * (1.0 + want.norm()), "seed {seed} node {i}: {} vs {want}", rho[i]);
        }
        assert_eq!(rho[nt - 1], cz(0.0));
        // The objective at (rho, x) is x^H Q x.
        let y = CMat::from_column(x.clone());
        let mut qy = CMat::zeros(g.n(), 1);
        let fq = q.evaluate(&y, &mut qy);
        let poses: Vec<Pose> = (0..g.n()).map(|i| Pose::from_complex(rho[i], x[i])).collect();
        let lm: Vec<(f64, f64)> = rho[g.n()..].iter().map(|r| (r.re, r.im)).collect();
        let fd = objective(g, &poses, &lm);
        assert!((fq - fd).abs() < 1e-9 * fd, "seed {seed}: x^H Q x = {fq} but f(rho*, x) = {fd}");
    }
}

#[test]
fn noise_free_landmark_slam_recovers_the_truth_and_certifies() {
    for (seed, chain) in [(7u64, true), (8, true), (9, true)] {
        let c = make_case(seed, 25, 12, 3, 6, 0, 0.0, chain);
        c.graph.validate().unwrap();
        let s = cplsync::solve(&c.graph, &Options::default()).unwrap();
        assert!(s.report.certified, "seed {seed}: not certified: {:?}", s.report.objective);
        assert!(s.report.objective < 1e-12, "seed {seed}: objective {} on exact data", s.report.objective);
        assert_eq!((s.report.landmarks, s.report.observations), (12, 72));
        // The solution is in the gauge of the first pose (identity): move the truth there.
        let t0 = c.truth[0];
        let to_frame = |p: (f64, f64)| in_frame(&t0, p);
        for (est, tru) in s.poses.iter().zip(&c.truth) {
            let (dx, dy, dt) = rel(&t0, tru);
            assert!((est.x - dx).abs() < 1e-7 && (est.y - dy).abs() < 1e-7, "seed {seed}: pose {est:?} vs ({dx}, {dy})");
            assert!((cplsync::model::chi2::wrap_angle(est.theta - dt)).abs() < 1e-7);
        }
        for (est, tru) in s.landmarks.iter().zip(&c.landmarks) {
            let want = to_frame(*tru);
            assert!((est.0 - want.0).abs() < 1e-7 && (est.1 - want.1).abs() < 1e-7, "seed {seed}: landmark {est:?} vs {want:?}");
        }
    }
}

#[test]
fn position_priors_put_the_optimum_in_the_world_frame() {
    // GPS-like priors on 1% of the poses of a 300-pose chain with landmarks.
    let c = make_case(42, 300, 30, 5, 4, 3, 0.02, true);
    let g = &c.graph;
    let s = cplsync::solve(g, &Options::default()).unwrap();
    let r = &s.report;
    assert!(r.certified && r.world_frame && r.priors == 3, "{r:?}");
    assert_eq!(s.poses.len(), 300);
    // The reported objective is the objective with the world at the identity: the poses are in
    // the world frame (any other rigid motion changes the priors' terms).
    let f = objective(g, &s.poses, &s.landmarks);
    assert!((f - r.objective).abs() < 1e-9 * f, "objective {} vs {f} of the returned poses", r.objective);
    // Close to the truth, which is in the world frame too (no alignment).
    let err = s.poses.iter().zip(&c.truth).map(|(a, b)| (a.x - b.x).hypot(a.y - b.y)).fold(0.0, f64::max);
    assert!(err < 0.5, "largest position error {err}");
    // Moving the answer by a small rigid motion increases the objective (a strict minimum in the
    // world frame, not up to a gauge).
    let moved: Vec<Pose> = s.poses.iter().map(|p| Pose { x: p.x + 1e-3, ..*p }).collect();
    let ml: Vec<(f64, f64)> = s.landmarks.iter().map(|l| (l.0 + 1e-3, l.1)).collect();
    assert!(objective(g, &moved, &ml) > f);
    // certify agrees, with the landmarks given or found.
    let cr = cplsync::certify(g, &s.poses, &Options::default()).unwrap();
    assert!(cr.certified && (cr.objective - f).abs() < 1e-9 * f);
    let cr = cplsync::certify_with_landmarks(g, &s.poses, Some(&s.landmarks), &Options::default()).unwrap();
    assert!(cr.certified && (cr.objective - f).abs() < 1e-12 * f);
}

#[test]
fn a_pose_prior_fixes_the_frame_exactly_on_exact_data() {
    let mut c = make_case(5, 40, 10, 2, 4, 0, 0.0, true);
    let p = c.truth[3];
    c.graph.add_pose_prior(c.graph.ids()[3], p.x, p.y, p.theta, Weights::KappaTau { kappa: 10.0, tau: 10.0 }).unwrap();
    let s = cplsync::solve(&c.graph, &Options::default()).unwrap();
    assert!(s.report.certified && s.report.world_frame);
    for (a, b) in s.poses.iter().zip(&c.truth) {
        assert!((a.x - b.x).abs() < 1e-7 && (a.y - b.y).abs() < 1e-7, "{a:?} vs {b:?}");
    }
    for (a, b) in s.landmarks.iter().zip(&c.landmarks) {
        assert!((a.0 - b.0).abs() < 1e-7 && (a.1 - b.1).abs() < 1e-7);
    }
}

#[test]
fn a_landmark_seen_once_and_poses_joined_only_by_landmarks_work() {
    // Two poses, no edge between them, three landmarks seen from both, plus one seen once.
    let truth = [Pose { x: 0.0, y: 0.0, theta: 0.3 }, Pose { x: 2.0, y: 1.0, theta: -0.7 }];
    let lms = [(1.0, 3.0), (-2.0, 1.0), (3.0, -1.0), (5.0, 5.0)];
    let mut g = PoseGraph::new("two");
    for (k, l) in lms.iter().enumerate() {
        for (i, p) in truth.iter().enumerate() {
            if k == 3 && i == 1 {
                continue;
            }
            let (dx, dy) = in_frame(p, *l);
            g.add_observation(i as u64, k as u64, dx, dy, [1.0, 0.0, 1.0]).unwrap();
        }
    }
    assert_eq!(g.m(), 0);
    let s = cplsync::solve(&g, &Options::default()).unwrap();
    assert!(s.report.certified);
    assert!(s.report.objective < 1e-20);
    let (dx, dy, dt) = rel(&truth[0], &truth[1]);
    assert!((s.poses[1].x - dx).abs() < 1e-9 && (s.poses[1].y - dy).abs() < 1e-9);
    assert!((s.poses[1].theta - dt).abs() < 1e-9);
    let want = in_frame(&truth[0], lms[3]);
    assert!((s.landmarks[3].0 - want.0).abs() < 1e-9 && (s.landmarks[3].1 - want.1).abs() < 1e-9);
}

/// Graphs in which no measurement constrains a rotation (no pose edges, every observation and
/// prior at offset zero) have $\tilde Q = 0$: every rotation is optimal at $f^* = 0$, and the
/// certificate $S = 0 \succeq 0$ holds. (Their zero scale once made every shift zero: "not
/// positive definite".)
#[test]
fn graphs_without_rotational_information_solve_at_zero() {
    let mut seen = PoseGraph::new("one pose sees a landmark where it stands");
    seen.add_observation(0, 0, 0.0, 0.0, [1.0, 0.0, 1.0]).unwrap();
    let mut priors = PoseGraph::new("two position priors at the origin");
    priors.add_position_prior(0, 0.0, 0.0, [1.0, 0.0, 1.0]).unwrap();
    priors.add_position_prior(1, 0.0, 0.0, [1.0, 0.0, 1.0]).unwrap();
    let mut three = PoseGraph::new("three poses at one landmark");
    for i in [0, 2, 3] {
        three.add_observation(i, 1, 0.0, 0.0, [1.0, 0.0, 1.0]).unwrap();
    }
    for g in [&seen, &priors, &three] {
        for relaxation in [cplsync::Relaxation::Complex, cplsync::Relaxation::Matrix] {
            let s = cplsync::solve(g, &Options { relaxation, ..Options::default() }).unwrap();
            assert!(s.report.certified && s.report.objective.abs() < 1e-20, "{}: {:?}", g.name(), s.report.objective);
            // Every position coincides with the landmark (or the prior's origin).
            assert!(s.poses.iter().all(|p| p.x.abs() < 1e-12 && p.y.abs() < 1e-12), "{}", g.name());
            let c = cplsync::certify(g, &s.poses, &Options::default()).unwrap();
            assert!(c.certified, "{}", g.name());
        }
    }
}

/// Two poses held by position priors see one landmark: the headings that place it consistently
/// come in two mirror-image pairs, both at $f = 0$; the rank-2 optimum mixes them and its
/// rounding is the saddle between them. The refinement at rank 1 starts there with a zero
/// gradient and, from a small perturbation, reaches one of the optima (it once returned the
/// saddle, f = 0.0858, uncertified).
#[test]
fn two_optima_mixed_at_rank_two_round_to_one_of_them() {
    let mut g = PoseGraph::new("mirror");
    g.add_position_prior(0, 0.0, 0.0, [1.0, 0.0, 1.0]).unwrap();
    g.add_position_prior(1, 1.0, 0.0, [1.0, 0.0, 1.0]).unwrap();
    g.add_observation(0, 0, 1.0, 1.0, [1.0, 0.0, 1.0]).unwrap();
    g.add_observation(1, 0, 0.0, 1.0, [1.0, 0.0, 1.0]).unwrap();
    let s = cplsync::solve(&g, &Options::default()).unwrap();
    assert!(s.report.certified && s.report.objective < 1e-20, "objective {}", s.report.objective);
    assert!(s.report.rank == 2 && s.report.polished);
    assert!((s.poses[1].x - 1.0).abs() < 1e-9 && s.poses[1].y.abs() < 1e-9 && s.poses[0].x.abs() < 1e-9);
}

/// The chordal rotations of a landmark graph come from its pose-to-pose edges alone (the data
/// matrix's symbolic analysis is of the larger translational Laplacian, which once made
/// `chordal_rotations` panic); a graph whose poses meet only through landmarks, or an analysis of
/// the wrong size, is an error.
#[test]
fn the_chordal_rotations_of_a_landmark_graph_are_those_of_its_pose_edges() {
    use cplsync::relaxation::chordal::{chordal_rotations, chordal_rotations_of_edges, chordal_rotations_with};
    let c = make_case(3, 12, 4, 3, 3, 0, 0.05, true);
    c.graph.validate().unwrap();
    let q = DataMatrix::new(&c.graph).unwrap();
    assert!(q.translation_nodes() > c.graph.n());
    let x = chordal_rotations(&c.graph, &q).unwrap();
    let want = chordal_rotations_of_edges(&c.graph, None).unwrap().unwrap();
    assert_eq!(x.len(), c.graph.n());
    for (a, b) in x.iter().zip(&want) {
        assert!((a - b).norm() < 1e-9 && (a.norm() - 1.0).abs() < 1e-12);
    }
    let wrong = chordal_rotations_with(&c.graph, q.laplacian_symbolic());
    assert!(matches!(wrong, Err(cplsync::Error::InvalidOptions(_))), "{wrong:?}");

    // Two poses joined only through landmarks: no pose edges to take rotations from.
    let mut g = PoseGraph::new("joined by landmarks");
    for (k, l) in [(1.0, 3.0), (-2.0, 1.0), (3.0, -1.0)].iter().enumerate() {
        for (i, p) in [Pose { x: 0.0, y: 0.0, theta: 0.3 }, Pose { x: 2.0, y: 1.0, theta: -0.7 }].iter().enumerate() {
            let (dx, dy) = in_frame(p, *l);
            g.add_observation(i as u64, k as u64, dx, dy, [1.0, 0.0, 1.0]).unwrap();
        }
    }
    let q = DataMatrix::new(&g).unwrap();
    let none = chordal_rotations(&g, &q);
    assert!(matches!(none, Err(cplsync::Error::InvalidGraph { .. })), "{none:?}");
}

#[test]
fn graphs_that_cannot_be_solved_are_rejected_with_a_reason() {
    let mut g = PoseGraph::new("lm");
    g.add_edge(0, 1, 1.0, 0.0, 0.0, Weights::KappaTau { kappa: 1.0, tau: 1.0 }).unwrap();
    g.add_landmark_vertex(7, 1.0, 1.0).unwrap();
    let e = g.validate().unwrap_err().to_string();
    assert!(e.contains("landmark 7 is never observed"), "{e}");
    // A landmark component apart from the poses.
    let mut g = PoseGraph::new("lm");
    g.add_edge(0, 1, 1.0, 0.0, 0.0, Weights::KappaTau { kappa: 1.0, tau: 1.0 }).unwrap();
    g.add_observation(2, 5, 1.0, 0.0, [1.0, 0.0, 1.0]).unwrap();
    let e = g.validate().unwrap_err().to_string();
    assert!(e.contains("disconnected"), "{e}");
    // Non-positive-definite or non-finite observations.
    let mut g = PoseGraph::new("lm");
    assert!(g.add_observation(0, 1, 1.0, 0.0, [1.0, 2.0, 1.0]).unwrap_err().to_string().contains("not positive definite"));
    assert!(g.add_observation(0, 1, f64::NAN, 0.0, [1.0, 0.0, 1.0]).is_err());
    assert!(g.add_position_prior(0, 0.0, 0.0, [0.0, 0.0, 1.0]).is_err());
    // Each error names the kind of measurement (they all said "edge").
    let named = |r: cplsync::Result<usize>| r.unwrap_err().to_string();
    assert!(named(g.add_observation(0, 1, f64::NAN, 0.0, [1.0, 0.0, 1.0])).starts_with("observation 0: "));
    assert!(named(g.add_position_prior(0, f64::NAN, 0.0, [1.0, 0.0, 1.0])).starts_with("position prior 0: "));
    let w = Weights::KappaTau { kappa: 1.0, tau: 1.0 };
    assert!(named(g.add_pose_prior(0, 0.0, 0.0, f64::NAN, w)).starts_with("pose prior 0: "));
    assert!(named(g.add_edge(0, 0, 1.0, 0.0, 0.0, w)).starts_with("edge 0: self-loop"));
    // FIX with priors.
    let mut g = PoseGraph::new("lm");
    g.add_edge(0, 1, 1.0, 0.0, 0.0, Weights::KappaTau { kappa: 1.0, tau: 1.0 }).unwrap();
    g.add_position_prior(0, 0.0, 0.0, [1.0, 0.0, 1.0]).unwrap();
    g.fix(1);
    assert!(g.validate().unwrap_err().to_string().contains("priors"));
    // The chi-square objective and robust mode refuse landmarks and priors, through the
    // dispatcher and called directly (solve_chi2 once returned a "certified" chi-square below
    // its own lower bound on such a graph: its minorants have no landmark terms).
    let c = make_case(3, 5, 2, 0, 2, 0, 0.1, true);
    let mut p = PoseGraph::new("prior");
    p.add_edge(0, 1, 1.0, 0.0, 0.0, Weights::KappaTau { kappa: 1.0, tau: 1.0 }).unwrap();
    p.add_position_prior(1, 5.0, 5.0, [1.0, 0.0, 1.0]).unwrap();
    let chi2 = Options { objective: cplsync::Objective::Chi2, ..Options::default() };
    let tls = cplsync::TlsOptions::default();
    let robust = Options { robust: cplsync::Robust::Tls(tls.clone()), ..Options::default() };
    // The data matrix of a graph with priors is that of its world-pose graph (it silently
    // dropped the priors, or panicked on a single pose with a prior).
    let mut one = PoseGraph::new("one prior");
    one.add_position_prior(0, 1.0, 2.0, [1.0, 0.0, 1.0]).unwrap();
    for g in [&p, &one] {
        let e = DataMatrix::new(g).map(|_| ()).unwrap_err();
        assert!(matches!(e, cplsync::Error::InvalidGraph { .. }) && e.to_string().contains("with_world"), "{e}");
    }
    assert_eq!(DataMatrix::new(&p.with_world()).unwrap().n(), 3);
    for g in [&c.graph, &p] {
        for e in [
            cplsync::solve(g, &chi2).unwrap_err(),
            cplsync::solve(g, &robust).unwrap_err(),
            cplsync::objective::solve_chi2(g, &chi2).unwrap_err(),
            cplsync::objective::tls::solve_tls(g, &Options::default(), &tls).unwrap_err(),
        ] {
            assert!(matches!(e, cplsync::Error::InvalidOptions(_)) && e.to_string().contains("landmarks or priors"), "{e}");
        }
    }
}

/// Soundness: on many small random landmark problems (some with priors, some with poses joined
/// only through landmarks, noise from none to large so that some relaxations are not tight),
/// a certificate is never claimed unless the dense $S = \tilde Q - \Lambda$ at the returned
/// rotations has $\lambda_{\min} \ge -\eta$ within the dense reference's resolution, and the
/// reported bound holds against the dense dual value.
#[test]
fn no_false_certificate_with_landmarks_and_priors() {
    let (mut certified, mut total, mut not_certified) = (0, 0, 0);
    for seed in 0..150u64 {
        let mut rng = StdRng::seed_from_u64(9000 + seed);
        let n = rng.gen_range(3..16);
        let k = rng.gen_range(1..8);
        let sigma = [0.0, 0.01, 0.1, 0.5, 1.5][seed as usize % 5];
        let chain = seed % 4 != 0;
        let c = make_case(9000 + seed, n, k, rng.gen_range(0..4), rng.gen_range(1..4), (seed % 3) as usize, sigma, chain);
        if c.graph.validate().is_err() {
            continue;
        }
        total += 1;
        let s = cplsync::solve(&c.graph, &Options::default()).unwrap();
        let r = &s.report;
        // The objective of the returned poses, from the definition.
        let f = objective(&c.graph, &s.poses, &s.landmarks);
        assert!((f - r.objective).abs() <= 1e-9 * f.abs() + 1e-12, "seed {seed}: objective {} vs {f}", r.objective);
        let g = c.graph.with_world();
        let qd = dense_q(&g);
        let qi = implicit_q(&DataMatrix::new(&g).unwrap());
        let band = 2.0 * fro(&(&qd - &qi)) + 1e-14 * fro(&qd);
        let mut x: Vec<c64> = s.poses.iter().map(|p| p.rotation()).collect();
        if g.world().is_some() {
            x.push(cz(1.0));
        }
        let xm = Mat::<c64>::from_fn(x.len(), 1, |i, _| x[i]);
        let qx = &qd * &xm;
        let mut smat = qd.clone();
        let mut trace = 0.0;
        for i in 0..x.len() {
            let l = (x[i].conj() * qx[(i, 0)]).re;
            trace += l;
            smat[(i, i)] -= cz(l);
        }
        let lmin = smat.self_adjoint_eigenvalues(faer::Side::Lower).unwrap()[0];
        // Lower bound on f*: tr(Lambda) + n min(lambda_min, 0), any rotations (Lemma 3's dual).
        let nn = x.len() as f64;
        let dense_bound = (trace + nn * lmin.min(0.0)).max(0.0);
        if r.certified {
            certified += 1;
            let slack = 1e-6 * f.abs() + nn * (band + 10.0 * r.eta) + 1e-12;
            assert!(lmin >= -10.0 * r.eta - band, "seed {seed}: certified but dense lambda_min(S) = {lmin:e} (eta {:e})", r.eta);
            assert!(
                f - dense_bound <= r.suboptimality_bound + slack,
                "seed {seed}: certified bound {:e} but the dense dual leaves {:e}",
                r.suboptimality_bound,
                f - dense_bound
            );
        } else {
            not_certified += 1;
        }
        // The proven dual bound never exceeds a feasible objective (the truth's: the objective
        // is gauge invariant without priors, and the truth is in the world frame with them).
        let ft = objective(&c.graph, &c.truth, &c.landmarks);
        assert!(r.dual_bound <= ft.min(f) + 1e-9 * ft + nn * band + 1e-12, "seed {seed}: dual bound {:e} above {:e}", r.dual_bound, ft.min(f));
    }
    assert!(total >= 100, "only {total} valid cases");
    assert!(certified >= total / 2, "{certified} of {total} certified ({not_certified} not)");
}

#[test]
fn the_matrix_relaxation_certifies_the_same_landmark_optimum() {
    for seed in [21u64, 22, 23] {
        let c = make_case(seed, 60, 15, 4, 4, (seed % 2) as usize * 2, 0.05, true);
        let complex = cplsync::solve(&c.graph, &Options::default()).unwrap();
        let o = Options { relaxation: cplsync::Relaxation::Matrix, ..Options::default() };
        let matrix = cplsync::solve(&c.graph, &o).unwrap();
        assert!(complex.report.certified && matrix.report.certified, "seed {seed}");
        let (a, b) = (complex.report.objective, matrix.report.objective);
        assert!((a - b).abs() <= 1e-7 * a, "seed {seed}: complex {a} vs matrix {b}");
        assert_eq!(matrix.landmarks.len(), 15);
        let f = objective(&c.graph, &matrix.poses, &matrix.landmarks);
        assert!((f - b).abs() <= 1e-9 * f);
    }
}

/// Chain-only landmark graphs (an odometry chain whose loops close through the landmarks, the
/// kind of Victoria Park) start from their coarse graph, with the observations moved to the
/// junctions: the solve certifies the same optimum as from the linear relaxation's start.
#[test]
fn the_coarse_start_of_a_landmark_chain_certifies_the_same_optimum() {
    use cplsync::simulate::{simulate_city_with_landmarks, CityLandmarks, CityNoise, CityOptions};
    use cplsync::Start;
    for seed in [1u64, 2] {
        let opts = CityOptions { grid: 12, poses: 2500, loop_probability: 0.0, seed, ..CityOptions::default() };
        let sim = simulate_city_with_landmarks(&opts, CityNoise::Paper, &CityLandmarks { landmarks: 30, landmark_range: 2.0 }).unwrap();
        let g = &sim.graph;
        assert_eq!(g.m(), g.n() - 1, "an odometry chain");
        let coarse = cplsync::solve(g, &Options::default()).unwrap();
        let linear = cplsync::solve(g, &Options { coarse_start: false, ..Options::default() }).unwrap();
        assert_eq!((coarse.report.start, linear.report.start), (Some(Start::Coarse), Some(Start::Linear)));
        assert!(coarse.report.certified && linear.report.certified, "seed {seed}");
        let (a, b) = (coarse.report.objective, linear.report.objective);
        assert!((a - b).abs() <= 1e-9 * b, "seed {seed}: {a} vs {b}");
        for (p, q) in coarse.poses.iter().zip(&linear.poses) {
            assert!((p.x - q.x).abs() < 1e-5 && (p.y - q.y).abs() < 1e-5, "seed {seed}: {p:?} vs {q:?}");
        }
    }
}
