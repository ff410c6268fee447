//! Integration tests that cross-check the numerical core against dense, independently built
//! references: the implicit data matrix (Eq. 13) against dense Eq. 13 and Eq. 16, the objective
//! and Eq. 12, Riemannian gradient/Hessian against finite differences, the Cholesky/Lanczos
//! certificate against dense eigenvalues, and `solve` against ground truth.
//!
//! Every random problem is generated from a fixed seed (`common::generate`), so failures are
//! reproducible; each test prints the seeds and the measured error maxima (`--nocapture`).

mod common;


use common::*;
use cplsync::relaxation::cost::PgoCost;
use cplsync::relaxation::factors::Factorizations;
use cplsync::relaxation::chordal::chordal_rotations;
use cplsync::linalg::{c64, re_dot, CMat};
use cplsync::relaxation::manifold::Oblique;
use cplsync::relaxation::optimizer::{trust_region, Objective, TrustRegionOptions};
use cplsync::model::problem::{Augmented, DataMatrix};
use cplsync::relaxation::rounding;
use cplsync::relaxation::staircase::StaircaseResult;
use cplsync::relaxation::verify::{verify, VerifyOptions};
use cplsync::{solve, Error, Options, PoseGraph, Weights};
use faer::linalg::solvers::DenseSolveCore;
use faer::Mat;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

// ---------------------------------------------------------------------------------------------
// helpers
// ---------------------------------------------------------------------------------------------

/// Preconditioner factored at delta * 1, as `solve` does.
fn preconditioner(q: &DataMatrix, delta: f64) -> Factorizations<Augmented> {
    let a = Augmented::new(q).expect("augmented");
    Factorizations::new(a, delta, usize::MAX).expect("Q + delta I is positive definite")
}

/// Runs the staircase exactly as `solve` does (same inputs, same options), to get at the final
/// iterate Y that `solve` does not return.
fn run_staircase(g: &PoseGraph, q: &DataMatrix, o: &Options) -> StaircaseResult {
    cplsync::solver::replay_staircase(g, q, o).expect("staircase")
}

/// Local refinement at rank 1 (on C_1^n) from rotations `x0`: returns (rotations, objective).
fn refine_rank1(g: &PoseGraph, q: &DataMatrix, x0: &[c64]) -> (Vec<c64>, f64) {
    let pre = preconditioner(q, 1e-4 * q.mean_scale());
    let cost = PgoCost::new(q, 1, &pre);
    let start = cost.evaluate(CMat::from_column(x0.to_vec()));
    let opts = TrustRegionOptions {
        gradient_tolerance: 1e-10 * (start.cost.abs() + q.scale()),
        ..Default::default()
    };
    let res = trust_region(&cost, cost.manifold(), start, &opts);
    let x = res.point.y.column(0);
    let rho = q.translations(&x);
    let f = rounding::objective(g, &rho, &x);
    (x, f)
}

/// Least-squares slope of log(e) against log(t).
fn loglog_slope(pts: &[(f64, f64)]) -> f64 {
    let k = pts.len() as f64;
    let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
    for &(t, e) in pts {
        let (x, y) = (t.ln(), e.ln());
        sx += x;
        sy += y;
        sxx += x * x;
        sxy += x * y;
    }
    (k * sxy - sx * sy) / (k * sxx - sx * sx)
}

fn tangent_unit(rng: &mut StdRng, m: &Oblique, y: &CMat) -> CMat {
    let mut v = random_block(rng, m.n, m.r);
    m.project(y, &mut v);
    let s = v.norm();
    v.scale(1.0 / s);
    v
}

/// Tolerance for comparing two evaluations of the objective at (nearly) the same poses:
/// relative 1e-9, plus an absolute floor for (nearly) zero objectives (tree-like graphs).
fn obj_tol(f: f64, g: &PoseGraph) -> f64 {
    1e-9 * f.abs() + 1e-16 * g.edges().iter().map(|e| e.kappa + e.tau).sum::<f64>()
}

fn objective_of_poses(g: &PoseGraph, poses: &[cplsync::Pose]) -> f64 {
    let (rho, x) = complex_poses(poses);
    rounding::objective(g, &rho, &x)
}

// ---------------------------------------------------------------------------------------------
// 1. the generator itself
// ---------------------------------------------------------------------------------------------

/// The generator produces what the other tests assume: connected graphs, noise-free measurements
/// equal to the relative ground-truth poses, parallel and reversed edges, and the documented
/// weight mapping kappa = 2 I33, tau = 2 / tr(I_xy^{-1}).
#[test]
fn generator_is_consistent() {
    let mut parallel_seen = 0;
    let mut info_offdiag_seen = 0;
    let mut kt_seen = 0;
    for seed in 0..30u64 {
        let mut rng = StdRng::seed_from_u64(seed);
        let spec = random_spec(&mut rng, 3..=40, 0.0, 0.0);
        let p = generate(seed, &spec);
        let g = &p.graph;
        g.validate().expect("connected");
        assert_eq!(g.n(), spec.n);
        assert_eq!(g.m(), spec.n - 1 + spec.extra + spec.parallel);
        let mut pairs = std::collections::HashSet::new();
        for e in g.edges() {
            let (dx, dy, dth) = relative(&p.truth[e.i], &p.truth[e.j]);
            assert!((dx - e.dx).abs() < 1e-12 && (dy - e.dy).abs() < 1e-12);
            assert!(wrap(dth - e.dtheta).abs() < 1e-12);
            let [a, b, c, d, _f, i33] = e.information;
            let det = a * d - b * b;
            let tr_inv = (a + d) / det;
            assert!((e.tau - 2.0 / tr_inv).abs() <= 1e-12 * e.tau, "tau mapping");
            assert!((e.kappa - 2.0 * i33).abs() <= 1e-12 * e.kappa, "kappa mapping");
            if b != 0.0 && c != 0.0 {
                info_offdiag_seen += 1;
            } else {
                kt_seen += 1;
            }
            let key = (e.i.min(e.j), e.i.max(e.j));
            if !pairs.insert(key) {
                parallel_seen += 1;
            }
        }
        if spec.initial {
            assert!(g.initial().iter().all(|p| p.is_some()));
        }
    }
    assert!(parallel_seen > 10 && info_offdiag_seen > 100 && kt_seen > 100);
    println!("generator: 30 graphs, {parallel_seen} parallel edges, {info_offdiag_seen} full-information edges, {kt_seen} kappa/tau edges");
}

// ---------------------------------------------------------------------------------------------
// 2. implicit Q == dense Q (Eq. 13) == dense Q (Eq. 16)
// ---------------------------------------------------------------------------------------------

#[test]
fn implicit_q_matches_dense_eq13_and_eq16() {
    let noises = [(0.0, 0.0), (0.05, 0.01), (0.0, 0.3), (0.5, 0.0), (2.0, 1.0)];
    let mut rng = StdRng::seed_from_u64(0x51);
    let (mut max_apply, mut max_cost, mut max_qy, mut max_eq16, mut max_herm) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut max_neg_eig = 0.0f64;
    let mut blocks = 0;
    let trials = 20;
    for trial in 0..trials {
        let (st, sr) = noises[trial % noises.len()];
        let spec = random_spec(&mut rng, 3..=40, st, sr);
        let seed = 2000 + trial as u64;
        let p = generate(seed, &spec);
        let g = &p.graph;
        let n = g.n();
        let q = DataMatrix::new(g).unwrap();
        let qd = DataMatrix::dense_reference(g);
        let q16 = dense_q_eq16(g);
        let e16 = fro_diff(&qd, &q16) / fro(&q16);
        assert!(e16 < 1e-10, "seed {seed}: dense_reference differs from Eq. 16: {e16:e}");
        max_eq16 = max_eq16.max(e16);
        // Hermitian, PSD.
        let herm = fro_diff(&qd, &qd.adjoint().to_owned()) / fro(&qd);
        max_herm = max_herm.max(herm);
        assert!(herm < 1e-12, "seed {seed}: Q not Hermitian ({herm:e})");
        let ev = eigenvalues(&q16);
        let neg = (-ev[0]).max(0.0) / q.scale();
        max_neg_eig = max_neg_eig.max(neg);
        assert!(neg < 1e-10, "seed {seed}: Q not PSD: lambda_min = {:e}", ev[0]);
        // scale() is the largest diagonal of M = L(G^x) + Sigma.
        let m_dense = q.rotation_block().to_dense();
        let max_diag = (0..n).map(|i| m_dense[i][i].re).fold(0.0, f64::max);
        assert_eq!(q.scale(), max_diag);
        for r in 1..=4 {
            blocks += 1;
            let y = random_block(&mut rng, n, r);
            let ym = to_mat(&y);
            let want = &qd * &ym;
            let mut out = CMat::zeros(n, r);
            q.apply(&y, &mut out);
            let e = fro_diff(&to_mat(&out), &want) / fro(&want);
            max_apply = max_apply.max(e);
            assert!(e < 1e-10, "seed {seed} r={r}: apply vs dense: {e:e}");
            // evaluate: cost == Re tr(Y^H Q Y), qy == Q Y (also for Y off the manifold).
            let mut qy = CMat::zeros(n, r);
            let cost = q.evaluate(&y, &mut qy);
            let want_cost = re_inner(&ym, &want);
            let ec = (cost - want_cost).abs() / want_cost.abs();
            max_cost = max_cost.max(ec);
            assert!(ec < 1e-10, "seed {seed} r={r}: evaluate cost {cost} vs {want_cost}: {ec:e}");
            let eq = fro_diff(&to_mat(&qy), &want) / fro(&want);
            max_qy = max_qy.max(eq);
            assert!(eq < 1e-10, "seed {seed} r={r}: evaluate QY vs dense: {eq:e}");
            // and on the manifold
            let yo = random_point(&mut rng, n, r);
            let yom = to_mat(&yo);
            let want = &qd * &yom;
            let cost = q.evaluate(&yo, &mut qy);
            let want_cost = re_inner(&yom, &want);
            let ec = (cost - want_cost).abs() / want_cost.abs();
            max_cost = max_cost.max(ec);
            assert!(ec < 1e-10, "seed {seed} r={r}: evaluate cost on OB: {ec:e}");
            let eq = fro_diff(&to_mat(&qy), &want) / fro(&want);
            max_qy = max_qy.max(eq);
            assert!(eq < 1e-10, "seed {seed} r={r}: evaluate QY on OB: {eq:e}");
        }
    }
    println!(
        "implicit Q: {trials} graphs, {blocks} blocks x 2; max rel err: apply {max_apply:.2e}, evaluate cost {max_cost:.2e}, \
         evaluate QY {max_qy:.2e}, Eq.16 vs Eq.13 {max_eq16:.2e}, hermitian {max_herm:.2e}, -lambda_min/scale {max_neg_eig:.2e}"
    );
}

/// Proposition 4: for noise-free data, Q x_true = 0 and lambda_2(Q) > 0 (the paper's
/// conventions for the measurement direction and the T matrix are consistent with the code).
#[test]
fn noise_free_q_annihilates_true_rotations() {
    let mut max_res = 0.0f64;
    for seed in 0..12u64 {
        let mut rng = StdRng::seed_from_u64(300 + seed);
        let spec = random_spec(&mut rng, 3..=40, 0.0, 0.0);
        let p = generate(300 + seed, &spec);
        let q = DataMatrix::new(&p.graph).unwrap();
        let x = CMat::from_column(p.true_rotations());
        let mut qx = CMat::zeros(p.graph.n(), 1);
        q.apply(&x, &mut qx);
        let res = qx.norm() / (q.scale() * (p.graph.n() as f64).sqrt());
        max_res = max_res.max(res);
        assert!(res < 1e-12, "seed {}: ||Q x_true|| / scale = {res:e}", 300 + seed);
        let cost = q.evaluate(&x, &mut qx);
        assert!(cost <= 1e-20 * q.scale() * p.graph.n() as f64 + 1e-24, "seed {}: F(x_true) = {cost:e}", 300 + seed);
        let ev = eigenvalues(&dense_q_eq16(&p.graph));
        assert!(ev[0].abs() < 1e-10 * q.scale());
        assert!(ev[1] > 1e-9 * q.scale(), "seed {}: lambda_2 = {:e}", 300 + seed, ev[1]);
    }
    println!("Prop. 4: 12 noise-free graphs, max ||Q x_true||/(scale sqrt n) = {max_res:.2e}");
}

// ---------------------------------------------------------------------------------------------
// 3. objective (MLE) == x^H Q x at the translations of Eq. 12, which are optimal
// ---------------------------------------------------------------------------------------------

#[test]
fn objective_equals_quadratic_form_and_translations_are_optimal() {
    let noises = [(0.0, 0.0), (0.1, 0.05), (1.0, 0.5)];
    let mut rng = StdRng::seed_from_u64(0x33);
    let (mut max_err, mut max_shift, mut max_first) = (0.0f64, 0.0f64, 0.0f64);
    let mut tried = 0;
    for trial in 0..15usize {
        let (st, sr) = noises[trial % 3];
        let spec = random_spec(&mut rng, 3..=40, st, sr);
        let seed = 3000 + trial as u64;
        let p = generate(seed, &spec);
        let g = &p.graph;
        let n = g.n();
        let q = DataMatrix::new(g).unwrap();
        let qd = dense_q_eq16(g);
        for k in 0..4 {
            tried += 1;
            let x = if k == 0 { p.true_rotations() } else { random_rotations(&mut rng, n) };
            let rho = q.translations(&x);
            assert!(rho[n - 1].norm() == 0.0, "documented gauge: last translation is 0");
            let f = rounding::objective(g, &rho, &x);
            let xqx = quad(&qd, &x);
            // The dense quadratic form cancels terms of size scale: its round-off is ~eps scale n.
            let floor = 1e-13 * q.scale() * n as f64;
            if xqx > 1e3 * floor {
                max_err = max_err.max((f - xqx).abs() / xqx);
            }
            let e = (f - xqx).abs() / (xqx.abs() + floor);
            assert!((f - xqx).abs() <= 1e-9 * xqx.abs() + floor, "seed {seed}: objective {f} vs x^H Q x {xqx}: {e:e}");
            // Gauge invariance: a common shift of all translations changes nothing.
            let c = c64::new(rng.gen_range(-3.0..3.0), rng.gen_range(-3.0..3.0));
            let shifted: Vec<c64> = rho.iter().map(|r| r + c).collect();
            let fs = rounding::objective(g, &shifted, &x);
            let es = (fs - f).abs() / (f + q.scale() * 1e-12);
            max_shift = max_shift.max(es);
            assert!(es < 1e-9, "seed {seed}: objective not translation invariant");
            // Optimality of Eq. 12: every perturbation increases f, and the first-order term
            // vanishes: (f(+h d) - f(-h d)) / 2 is tiny compared with the curvature term.
            for h in [1e-3, 1e-1, 1.0] {
                let d: Vec<c64> = (0..n).map(|_| c64::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0))).collect();
                let plus: Vec<c64> = rho.iter().zip(&d).map(|(r, d)| r + d * h).collect();
                let minus: Vec<c64> = rho.iter().zip(&d).map(|(r, d)| r - d * h).collect();
                let (fp, fm) = (rounding::objective(g, &plus, &x), rounding::objective(g, &minus, &x));
                assert!(fp >= f * (1.0 - 1e-12) && fm >= f * (1.0 - 1e-12), "seed {seed}: perturbing rho decreased f");
                let curvature = fp + fm - 2.0 * f;
                assert!(curvature > 0.0, "seed {seed}: no curvature");
                let first = (fp - fm).abs() / curvature;
                if h >= 1e-1 {
                    max_first = max_first.max(first);
                    assert!(first < 1e-6, "seed {seed} h={h}: first-order term of f in rho: {first:e}");
                }
            }
        }
    }
    println!("objective: {tried} (graph, x) pairs; max rel err vs x^H Q x {max_err:.2e} (where x^H Q x > 1e-10 n scale), shift invariance {max_shift:.2e}, first-order/curvature {max_first:.2e}");
}

// ---------------------------------------------------------------------------------------------
// 4. gradient, Hessian, preconditioner
// ---------------------------------------------------------------------------------------------

#[test]
fn gradient_and_hessian_match_finite_differences() {
    let mut rng = StdRng::seed_from_u64(0x44);
    let (mut min_s1, mut max_s1, mut min_s2) = (f64::INFINITY, 0.0f64, f64::INFINITY);
    let (mut max_tan, mut max_sym, mut max_hfd, mut max_pre, mut max_pre_sym, mut max_lambda) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut tried = 0;
    let noises = [(0.0, 0.0), (0.05, 0.02), (0.5, 0.5)];
    for trial in 0..9usize {
        let (st, sr) = noises[trial % 3];
        let spec = random_spec(&mut rng, 3..=30, st, sr);
        let seed = 4000 + trial as u64;
        let p = generate(seed, &spec);
        let g = &p.graph;
        let n = g.n();
        let q = DataMatrix::new(g).unwrap();
        let qd = DataMatrix::dense_reference(g);
        let delta = 1e-3 * q.scale();
        let pre = preconditioner(&q, delta);
        let mut shifted = qd.clone();
        for i in 0..n {
            shifted[(i, i)] += cz(delta);
        }
        let shifted_inv = shifted.partial_piv_lu().inverse();
        for r in 1..=3usize {
            let cost = PgoCost::new(&q, r, &pre);
            let m = *cost.manifold();
            assert_eq!((m.n, m.r), (n, r));
            for kind in 0..2 {
                tried += 1;
                let y = if kind == 0 {
                    random_point(&mut rng, n, r)
                } else {
                    // near the truth: [x_true + noise, small], normalized
                    let mut y = CMat::from_column(p.true_rotations()).pad_columns(r - 1);
                    y.axpy(0.05, &random_block(&mut rng, n, r));
                    m.normalize_rows(&mut y);
                    y
                };
                let at = cost.evaluate(y.clone());
                let f0 = at.cost;
                // lambda == Re ddiag(Q Y Y^H)
                let dl = dense_lambda(&qd, &y);
                for (a, b) in at.lambda.iter().zip(&dl) {
                    let e = (a - b).abs() / q.scale();
                    max_lambda = max_lambda.max(e);
                    assert!(e < 1e-10, "seed {seed}: lambda mismatch");
                }
                // grad is tangent
                for i in 0..n {
                    let t = re_dot(y.row(i), at.grad.row(i)).abs() / (at.grad.norm() + q.scale() * 1e-12);
                    max_tan = max_tan.max(t);
                    assert!(t < 1e-10, "seed {seed}: gradient not tangent ({t:e})");
                }
                let v = tangent_unit(&mut rng, &m, &y);
                let u = tangent_unit(&mut rng, &m, &y);
                let mut hv = CMat::zeros(n, r);
                cost.hessian(&at, &v, &mut hv);
                let mut hu = CMat::zeros(n, r);
                cost.hessian(&at, &u, &mut hu);
                // symmetric
                let sym = (u.inner(&hv) - hu.inner(&v)).abs() / (hv.norm() + hu.norm());
                max_sym = max_sym.max(sym);
                assert!(sym < 1e-10, "seed {seed}: Hessian not symmetric ({sym:e})");
                // Hess v tangent
                for i in 0..n {
                    assert!(re_dot(y.row(i), hv.row(i)).abs() < 1e-10 * hv.norm().max(1e-300));
                }
                // Taylor expansions along the retraction.
                let gv = at.grad.inner(&v);
                let vhv = v.inner(&hv);
                // Round-off of F (a sum of non-negative residual terms) is about eps * F.
                let floor = 100.0 * f64::EPSILON * (f0.abs() + 1e-9 * q.scale());
                let (mut p1, mut p2) = (Vec::new(), Vec::new());
                let mut table = Vec::new();
                for k in 0..=20 {
                    let t = 10f64.powf(-1.0 - k as f64 * 0.25); // 1e-1 .. 1e-6
                    let mut tv = v.clone();
                    tv.scale(t);
                    let ft = cost.evaluate(m.retract(&y, &tv)).cost;
                    let e1 = (ft - f0 - t * gv).abs();
                    let e2 = (ft - f0 - t * gv - 0.5 * t * t * vhv).abs();
                    table.push((t, e1, e2));
                    if t <= 1e-2 && e1 > floor {
                        p1.push((t, e1));
                    }
                    if t <= 10f64.powf(-2.5) && e2 > floor {
                        p2.push((t, e2));
                    }
                }
                let show = |table: &[(f64, f64, f64)]| {
                    table
                        .iter()
                        .map(|(t, e1, e2)| format!("  t={t:.3e} e1/t^2={:.4e} e2/t^3={:.4e}", e1 / t / t, e2 / t.powi(3)))
                        .collect::<Vec<_>>()
                        .join("\n")
                };
                assert!(p1.len() >= 5, "seed {seed}: too few points above round-off for the gradient check\n{}", show(&table));
                assert!(p2.len() >= 3, "seed {seed}: too few points above round-off for the Hessian check ({})\n{}", p2.len(), show(&table));
                let s1 = loglog_slope(&p1);
                let s2 = loglog_slope(&p2);
                min_s1 = min_s1.min(s1);
                max_s1 = max_s1.max(s1);
                min_s2 = min_s2.min(s2);
                assert!(s1 > 1.9 && s1 < 2.2, "seed {seed} r={r}: gradient check slope {s1} (expected 2)\n{}", show(&table));
                assert!(s2 > 2.8, "seed {seed} r={r}: Hessian check slope {s2} (expected 3)\n{}", show(&table));
                // Hess v == proj_Y (D grad(Y)[v]) by central differences of the gradient.
                let h = 1e-5;
                let mut hvp = v.clone();
                hvp.scale(h);
                let mut hvm = v.clone();
                hvm.scale(-h);
                let gp = cost.evaluate(m.retract(&y, &hvp)).grad;
                let gm = cost.evaluate(m.retract(&y, &hvm)).grad;
                let mut fd = gp.clone();
                fd.axpy(-1.0, &gm);
                fd.scale(0.5 / h);
                m.project(&y, &mut fd);
                let e = cmat_diff(&fd, &hv) / (hv.norm() + 1e-6 * q.scale());
                max_hfd = max_hfd.max(e);
                assert!(e < 1e-6, "seed {seed} r={r}: Hess v vs FD of grad: {e:e}");
                // Preconditioner: tangent, positive, symmetric, == 1/2 proj (Q + delta I)^{-1} v.
                let mut pv = CMat::zeros(n, r);
                cost.precondition(&at, &v, &mut pv);
                let mut pu = CMat::zeros(n, r);
                cost.precondition(&at, &u, &mut pu);
                for i in 0..n {
                    assert!(re_dot(y.row(i), pv.row(i)).abs() <= 1e-10 * pv.norm(), "seed {seed}: Pv not tangent");
                }
                assert!(v.inner(&pv) > 0.0, "seed {seed}: <v, Pv> <= 0");
                assert!(u.inner(&pu) > 0.0, "seed {seed}: <u, Pu> <= 0");
                let psym = (u.inner(&pv) - pu.inner(&v)).abs() / (pv.norm() + pu.norm());
                max_pre_sym = max_pre_sym.max(psym);
                assert!(psym < 1e-9, "seed {seed}: preconditioner not symmetric ({psym:e})");
                let mut want = from_mat(&(&shifted_inv * &to_mat(&v)));
                want.scale(0.5);
                m.project(&y, &mut want);
                let e = cmat_diff(&pv, &want) / want.norm();
                max_pre = max_pre.max(e);
                assert!(e < 1e-7, "seed {seed}: preconditioner vs dense 1/2 proj (Q + dI)^-1 v: {e:e}");
            }
        }
    }
    println!(
        "derivatives: {tried} points (r = 1..3); gradient slope in [{min_s1:.3}, {max_s1:.3}], Hessian slope >= {min_s2:.3}; \
         max: grad tangency {max_tan:.1e}, Hess asym {max_sym:.1e}, Hess vs FD(grad) {max_hfd:.1e}, \
         precond vs dense {max_pre:.1e}, precond asym {max_pre_sym:.1e}, lambda {max_lambda:.1e}"
    );
}

// ---------------------------------------------------------------------------------------------
// 5. verification vs dense eigendecomposition
// ---------------------------------------------------------------------------------------------

#[derive(Default)]
struct VerifyStats {
    problems: usize,
    checks: usize,
    ambiguous: usize,
    false_certificates: usize,
    false_negatives: usize,
    psd_true: usize,
    psd_false: usize,
    max_lambda_err: f64,
    max_bound_violation: f64,
    max_bound_gap: f64,
    worst_bound: String,
    failures: Vec<String>,
}

fn check_verification(
    stats: &mut VerifyStats,
    label: &str,
    q: &DataMatrix,
    aug: &mut Augmented,
    qd: &Mat<c64>,
    y: &CMat,
    lambda: &[f64],
    etas: &[f64],
) {
    let scale = q.scale();
    let s = s_matrix(qd, lambda);
    let dense_min = eigenvalues(&s)[0];
    let start = y.column(0);
    for &eta in etas {
        if !(eta > 0.0) {
            continue;
        }
        stats.checks += 1;
        let v = verify(q, aug, lambda, &start, &VerifyOptions::with_eta(eta)).expect("verify");
        assert_eq!(v.eta, eta);
        // Documented: when psd, the proven bound is -sigma with sigma <= eta (tightened).
        if v.psd && !(v.lambda_min_lower_bound >= -eta && v.lambda_min_lower_bound < 0.0) {
            stats.failures.push(format!(
                "{label}: psd with eta {eta:.6e} but lambda_min_lower_bound = {:.6e}",
                v.lambda_min_lower_bound
            ));
        }
        if !v.psd && !(v.lambda_min_lower_bound < -eta) {
            stats.failures.push(format!(
                "{label}: not psd at eta {eta:.6e} but lambda_min_lower_bound = {:.6e} >= -eta",
                v.lambda_min_lower_bound
            ));
        }
        let lerr = (v.lambda_min - dense_min).abs() / (dense_min.abs() + scale);
        stats.max_lambda_err = stats.max_lambda_err.max(lerr);
        if lerr >= 1e-8 {
            stats.failures.push(format!(
                "{label}: lambda_min {:.12e} vs dense {:.12e} (rel {lerr:.1e}, residual {:.1e}, eta {eta:.1e}, psd {})",
                v.lambda_min, dense_min, v.residual, v.psd
            ));
        }
        // A proven lower bound (up to Cholesky backward error).
        let viol = (v.lambda_min_lower_bound - dense_min) / scale;
        if viol > stats.max_bound_violation {
            stats.max_bound_violation = viol;
            stats.worst_bound = format!(
                "{label}: eta {eta:.3e}, psd {}, lower bound {:.6e}, dense lambda_min {dense_min:.6e}, scale {scale:.3e}",
                v.psd, v.lambda_min_lower_bound
            );
        }
        if viol > 1e-12 {
            stats.failures.push(format!(
                "{label}: lambda_min_lower_bound {:.6e} > dense lambda_min {:.6e} (eta {eta:.1e})",
                v.lambda_min_lower_bound, dense_min
            ));
        }
        stats.max_bound_gap = stats.max_bound_gap.max((dense_min - v.lambda_min_lower_bound) / (dense_min.abs() + eta));
        // The Rayleigh quotient of a unit vector is >= lambda_min; residual is honest.
        if v.lambda_min < dense_min - 1e-10 * scale {
            stats.failures.push(format!("{label}: Rayleigh quotient {:.6e} below lambda_min {:.6e}", v.lambda_min, dense_min));
        }
        let (rq, res) = cplsync::relaxation::verify::rayleigh(q, lambda, &v.eigenvector);
        if (rq - v.lambda_min).abs() > 1e-10 * scale || (res - v.residual).abs() > 1e-8 * scale {
            stats.failures.push(format!("{label}: reported eigenpair inconsistent with its vector"));
        }
        if v.psd {
            stats.psd_true += 1;
        } else {
            stats.psd_false += 1;
        }
        let expected = dense_min >= -eta;
        if (dense_min + eta).abs() < 1e-9 * scale {
            stats.ambiguous += 1;
            continue;
        }
        if v.psd && !expected {
            stats.false_certificates += 1;
            stats.failures.push(format!("{label}: FALSE CERTIFICATE: dense lambda_min {dense_min:.6e} < -eta = {:.6e}", -eta));
        }
        if !v.psd && expected {
            stats.false_negatives += 1;
            stats.failures.push(format!("{label}: false negative: dense lambda_min {dense_min:.6e} >= -eta = {:.6e}", -eta));
        }
    }
}

fn etas_for(q: &DataMatrix, cost: f64, dense_min: f64) -> Vec<f64> {
    let scale = q.scale();
    let so = Options::default().staircase_options();
    let mut etas = vec![cplsync::relaxation::staircase::eta(q, cost, &so), 1e-6 * scale, 1e-2 * scale];
    if dense_min < 0.0 {
        // on either side of the boundary, outside the ambiguous band
        etas.push(-dense_min + 1e-7 * scale);
        etas.push(-dense_min * 1.01 + 1e-8 * scale);
        let below = -dense_min - 1e-7 * scale;
        if below > 0.0 {
            etas.push(below);
        }
        if -dense_min * 0.99 > 0.0 {
            etas.push(-dense_min * 0.99);
        }
    }
    etas
}

fn verification_sweep(
    name: &str,
    rng_seed: u64,
    seed0: u64,
    trials: usize,
    n_range: std::ops::RangeInclusive<usize>,
    weight_range: (f64, f64),
) {
    let noises = [(0.01, 0.005), (0.1, 0.05), (0.3, 0.2), (0.5, 0.5), (1.0, 0.8), (2.0, 1.0), (0.0, 1.0)];
    let mut rng = StdRng::seed_from_u64(rng_seed);
    let mut stats = VerifyStats::default();
    let options = Options::default();
    for trial in 0..trials {
        let (st, sr) = noises[trial % noises.len()];
        let mut spec = random_spec(&mut rng, n_range.clone(), st, sr);
        spec.weight_range = weight_range;
        let seed = seed0 + trial as u64;
        let p = generate(seed, &spec);
        let g = &p.graph;
        let n = g.n();
        stats.problems += 1;
        let q = DataMatrix::new(g).unwrap();
        // Eq. 16 (SVD-based projection) is the more accurate dense reference when the weights
        // are ill-conditioned (the LU-based Eq. 13 reference loses ~1e-13 scale).
        let qd = dense_q_eq16(g);
        let mut aug = Augmented::new(&q).unwrap();
        let pre = preconditioner(&q, 1e-4 * q.mean_scale());
        let mut points: Vec<(String, CMat)> = Vec::new();
        for r in 1..=3 {
            points.push((format!("seed {seed} n={n} random r={r}"), random_point(&mut rng, n, r)));
        }
        points.push((format!("seed {seed} n={n} truth"), CMat::from_column(p.true_rotations())));
        let st_res = run_staircase(g, &q, &options);
        points.push((format!("seed {seed} n={n} staircase r={}", st_res.point.y.ncols()), st_res.point.y.clone()));
        let sol = solve(g, &options).unwrap();
        let (_, xs) = complex_poses(&sol.poses);
        points.push((format!("seed {seed} n={n} solve-rounded"), CMat::from_column(xs)));
        for (label, y) in points {
            let cost = PgoCost::new(&q, y.ncols(), &pre);
            let at = cost.evaluate(y.clone());
            let dense_min = eigenvalues(&s_matrix(&qd, &at.lambda))[0];
            let etas = etas_for(&q, at.cost, dense_min);
            check_verification(&mut stats, &label, &q, &mut aug, &qd, &y, &at.lambda, &etas);
        }
    }
    println!(
        "{name}: {} problems (n in {:?}, weights in {:?}), {} verify calls ({} psd, {} not), {} in the ambiguous band; \
         false certificates {}, false negatives {}; max lambda_min rel err {:.2e}, \
         max (lower_bound - lambda_min)/scale {:.2e}, max bound looseness {:.2e}",
        stats.problems, n_range, weight_range, stats.checks, stats.psd_true, stats.psd_false, stats.ambiguous, stats.false_certificates,
        stats.false_negatives, stats.max_lambda_err, stats.max_bound_violation, stats.max_bound_gap
    );
    if stats.max_bound_violation > 0.0 {
        println!("  largest lower-bound excess: {}", stats.worst_bound);
    }
    for f in &stats.failures {
        println!("  {f}");
    }
    assert_eq!(stats.false_certificates, 0, "false certificates");
    assert!(stats.failures.is_empty(), "{} verification mismatches (see output)", stats.failures.len());
}

#[test]
fn verification_matches_dense_eigenvalues() {
    verification_sweep("verification", 0x55, 5000, 60, 3..=40, (0.5, 100.0));
}

/// n > 40: the Lanczos basis (40) no longer spans the whole space, so restarts matter.
#[test]
fn verification_matches_dense_eigenvalues_large_n() {
    verification_sweep("verification (large n)", 0x56, 5500, 16, 41..=250, (0.5, 100.0));
}

/// Weights spanning seven orders of magnitude: ill-conditioned translational Laplacian.
#[test]
fn verification_matches_dense_eigenvalues_wide_weights() {
    verification_sweep("verification (wide weights)", 0x57, 5800, 24, 3..=60, (1e-3, 1e4));
}

// ---------------------------------------------------------------------------------------------
// 6. noise-free solve recovers the ground truth
// ---------------------------------------------------------------------------------------------

#[test]
fn solve_noise_free_recovers_ground_truth() {
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    let mut tried = 0;
    let mut failures = Vec::new();
    for (k, &n) in [3usize, 4, 6, 10, 17, 25, 40].iter().enumerate() {
        for initial in [false, true] {
            for kind in [WeightKind::Information, WeightKind::KappaTau] {
                tried += 1;
                let seed = 6000 + 10 * k as u64 + initial as u64 * 2 + (kind == WeightKind::KappaTau) as u64;
                let spec = Spec::new(n).extra(n, 2).weights(kind).initial(initial).chain(k % 2 == 0);
                let p = generate(seed, &spec);
                let g = &p.graph;
                let sol = solve(g, &Options::default()).unwrap();
                let rep = &sol.report;
                let rel_obj = rep.objective / p.weight_sum();
                let (et, er) = aligned_error(&sol.poses, &p.truth);
                worst = (worst.0.max(rel_obj), worst.1.max(et), worst.2.max(er));
                if !rep.certified {
                    failures.push(format!(
                        "seed {seed} n={n} initial={initial} {kind:?}: not certified (lambda_min {:.3e}, lower bound {:.3e}, eta {:.3e}, rank {}, objective {:.3e})",
                        rep.lambda_min, rep.lambda_min_lower_bound, rep.eta, rep.rank, rep.objective
                    ));
                }
                if !(rel_obj < 1e-9) {
                    failures.push(format!("seed {seed} n={n}: objective {:.3e} (weights {:.3e})", rep.objective, p.weight_sum()));
                }
                if !(et < 1e-6 && er < 1e-6) {
                    failures.push(format!("seed {seed} n={n}: pose error after alignment: {et:.3e} m, {er:.3e} rad"));
                }
                // Documented gauge: pose 0 sits at its initial estimate, or at the identity.
                let target = g.initial()[0].unwrap_or(cplsync::Pose::IDENTITY);
                let p0 = sol.poses[0];
                let gauge = ((p0.x - target.x).abs() + (p0.y - target.y).abs()).max(wrap(p0.theta - target.theta).abs());
                if gauge > 1e-9 * (1.0 + target.x.abs() + target.y.abs()) {
                    failures.push(format!("seed {seed} n={n}: gauge pose at {p0:?}, expected {target:?}"));
                }
                // The report's objective is the objective of the returned poses.
                let f = objective_of_poses(g, &sol.poses);
                if (f - rep.objective).abs() > 1e-9 * p.weight_sum() * 1e-3 + 1e-9 * rep.objective {
                    failures.push(format!("seed {seed} n={n}: report.objective {:.3e} != objective of returned poses {f:.3e}", rep.objective));
                }
                assert_eq!(sol.ids, g.ids());
            }
        }
    }
    println!("noise-free solve: {tried} problems; max objective/sum(weights) {:.2e}, max aligned error {:.2e} m, {:.2e} rad", worst.0, worst.1, worst.2);
    for f in &failures {
        println!("  {f}");
    }
    assert!(failures.is_empty(), "{} failures (see output)", failures.len());
}

/// The smallest problem: two poses, one edge (and two poses with parallel edges).
#[test]
fn solve_two_poses() {
    for parallel in [0usize, 2] {
        let p = generate(61 + parallel as u64, &Spec::new(2).extra(0, parallel));
        let sol = solve(&p.graph, &Options::default()).unwrap();
        assert!(sol.report.certified, "n = 2, parallel = {parallel}: not certified: {:?}", sol.report.lambda_min);
        assert!(sol.report.objective < 1e-9 * p.weight_sum());
        let (et, er) = aligned_error(&sol.poses, &p.truth);
        assert!(et < 1e-6 && er < 1e-6, "n = 2: error {et} {er}");
    }
}

// ---------------------------------------------------------------------------------------------
// 7. low noise: certified, bounds consistent, globally optimal
// ---------------------------------------------------------------------------------------------

#[test]
fn solve_low_noise_is_certified_and_bounds_are_consistent() {
    let noises = [(0.01, 0.005), (0.05, 0.01), (0.1, 0.03), (0.0, 0.02), (0.1, 0.0)];
    let mut rng = StdRng::seed_from_u64(0x77);
    let mut failures = Vec::new();
    let (mut max_rel_sub, mut max_vs_truth, mut max_vs_local) = (0.0f64, f64::NEG_INFINITY, f64::NEG_INFINITY);
    let tried = 40;
    for trial in 0..tried {
        let (st, sr) = noises[trial % noises.len()];
        let spec = random_spec(&mut rng, 3..=40, st, sr);
        let seed = 7000 + trial as u64;
        let p = generate(seed, &spec);
        let g = &p.graph;
        let o = Options::default();
        let sol = solve(g, &o).unwrap();
        let r = &sol.report;
        let f = r.objective;
        // relative 1e-9, plus the certificate's own resolution n*eta for (nearly) zero optima
        // (tree-like graphs, where f* = 0 and every value is round-off).
        let tol = 1e-9 * f.abs() + g.n() as f64 * r.eta;
        let meaningful = f > 1e3 * g.n() as f64 * r.eta;
        let q = DataMatrix::new(g).unwrap();
        let lab = format!("seed {seed} n={} noise=({st},{sr})", g.n());
        if !r.certified {
            failures.push(format!("{lab}: not certified (lambda_min {:.3e}, eta {:.3e}, f {f:.6e}, lb {:.6e})", r.lambda_min, r.eta, r.lower_bound));
        }
        if !(f >= r.dual_bound - tol) {
            failures.push(format!("{lab}: objective {f:.9e} < dual bound {:.9e}", r.dual_bound));
        }
        if !(r.lower_bound <= f + tol) {
            failures.push(format!("{lab}: lower_bound {:.9e} > objective {f:.9e}", r.lower_bound));
        }
        if !((r.suboptimality_bound - (f - r.dual_bound)).abs() <= 1e-12 * f.abs().max(r.dual_bound.abs())) {
            failures.push(format!("{lab}: suboptimality_bound {:.6e} != objective - dual_bound {:.6e}", r.suboptimality_bound, f - r.dual_bound));
        }
        if f > 0.0 && !((r.relative_suboptimality_bound - r.suboptimality_bound / f).abs() <= 1e-12) {
            failures.push(format!("{lab}: relative_suboptimality_bound inconsistent"));
        }
        if meaningful {
            max_rel_sub = max_rel_sub.max(r.relative_suboptimality_bound);
        }
        // Certified => suboptimality is within the documented tolerances.
        if r.certified && r.suboptimality_bound > o.gap_tolerance * f + 2.0 * g.n() as f64 * r.eta + r.round_off_level + tol {
            failures.push(format!("{lab}: certified but suboptimality bound {:.3e} is large", r.suboptimality_bound));
        }
        // The optimum is at most the cost of any feasible point: the ground truth, and a local
        // refinement started at the ground truth.
        let (rho_t, x_t) = (p.true_translations(), p.true_rotations());
        let f_truth = rounding::objective(g, &rho_t, &x_t);
        if meaningful {
            max_vs_truth = max_vs_truth.max((f - f_truth) / f_truth);
        }
        if f > f_truth + tol {
            failures.push(format!("{lab}: objective {f:.9e} above the ground truth's {f_truth:.9e}"));
        }
        let (_, f_loc) = refine_rank1(g, &q, &x_t);
        if meaningful {
            max_vs_local = max_vs_local.max((f - f_loc) / f_loc);
        }
        if f > f_loc + tol {
            failures.push(format!("{lab}: objective {f:.12e} above a local refinement's {f_loc:.12e}"));
        }
        if r.dual_bound > f_loc + tol || r.dual_bound > f_truth + tol {
            failures.push(format!("{lab}: dual bound {:.9e} above a feasible objective", r.dual_bound));
        }
        // The report's objective is the objective of the returned poses.
        let fp = objective_of_poses(g, &sol.poses);
        if (fp - f).abs() > obj_tol(f, g) {
            failures.push(format!("{lab}: objective of returned poses {fp:.12e} != report {f:.12e}"));
        }
    }
    println!(
        "low-noise solve: {tried} problems; max relative suboptimality bound {max_rel_sub:.2e}; \
         max (f - f_truth)/f_truth {max_vs_truth:.2e}; max (f - f_local)/f_local {max_vs_local:.2e}"
    );
    for f in &failures {
        println!("  {f}");
    }
    assert!(failures.is_empty(), "{} failures (see output)", failures.len());
}

// ---------------------------------------------------------------------------------------------
// 8. high noise: whatever happens, certificates and bounds are honest
// ---------------------------------------------------------------------------------------------

#[test]
fn solve_high_noise_certificates_are_honest() {
    let noises = [(0.3, 0.3), (0.5, 0.6), (1.0, 0.8), (1.0, 1.0), (2.0, 1.2), (0.1, 1.5)];
    let mut rng = StdRng::seed_from_u64(0x88);
    let mut failures = Vec::new();
    let (mut certified, mut uncertified, mut polished) = (0, 0, 0);
    let mut min_margin = f64::INFINITY;
    let tried = 60;
    for trial in 0..tried {
        let (st, sr) = noises[trial % noises.len()];
        let spec = random_spec(&mut rng, 3..=40, st, sr);
        let seed = 8000 + trial as u64;
        let p = generate(seed, &spec);
        let g = &p.graph;
        let n = g.n();
        // Alternate the staircase configuration: default (2..10), from rank 1, a single rank.
        let o = match trial % 4 {
            0 | 1 => common::replayable(),
            2 => Options { initial_rank: 1, max_rank: 4, ..common::replayable() },
            _ => Options { initial_rank: 2, max_rank: 2, ..common::replayable() },
        };
        let sol = solve(g, &o).unwrap();
        let r = &sol.report;
        let f = r.objective;
        let tol = 1e-9 * f.abs() + n as f64 * r.eta;
        let lab = format!("seed {seed} n={n} noise=({st},{sr}) ranks {}..{}", o.initial_rank, o.max_rank);
        if !(r.rank >= o.initial_rank && r.rank <= o.max_rank) {
            failures.push(format!("{lab}: final rank {} outside the allowed range", r.rank));
        }
        let q = DataMatrix::new(g).unwrap();
        let qd = DataMatrix::dense_reference(g);
        // Re-run the staircase exactly as solve did, to get the final iterate.
        let st_res = run_staircase(g, &q, &o);
        if st_res.point.cost != r.lower_bound || st_res.point.y.ncols() != r.rank {
            failures.push(format!("{lab}: staircase replay differs from solve ({} vs {})", st_res.point.cost, r.lower_bound));
            continue;
        }
        let s_min = eigenvalues(&s_matrix(&qd, &st_res.point.lambda))[0];
        if r.certified {
            certified += 1;
            min_margin = min_margin.min((s_min + r.eta) / q.scale());
            if s_min < -r.eta - 1e-9 * q.scale() {
                failures.push(format!("{lab}: CERTIFIED but dense lambda_min(S) = {s_min:.6e} < -eta = {:.6e}", -r.eta));
            }
        } else {
            uncertified += 1;
            let gap = f - r.lower_bound;
            let reason = if s_min < -r.eta { "S(Y) not PSD" } else { "PSD but rounding gap" };
            println!(
                "  uncertified {lab}: rank {} dense lambda_min(S(Y)) {s_min:.3e} (eta {:.3e}, reported {:.3e}), f - f_sdp {gap:.3e} (f {f:.6e}): {reason}",
                r.rank, r.eta, r.lambda_min
            );
            // Algorithm 1 climbs while S(Y) is not PSD: stopping below max_rank with a clearly
            // negative lambda_min means the staircase gave up early (or the escape failed).
            if s_min < -r.eta - 1e-9 * q.scale() && r.rank < o.max_rank {
                failures.push(format!(
                    "{lab}: staircase stopped at rank {} < max_rank {} with lambda_min(S(Y)) = {s_min:.3e} < -eta",
                    r.rank, o.max_rank
                ));
            }
            if s_min >= -r.eta + 1e-9 * q.scale() && gap <= o.gap_tolerance * f.abs() + n as f64 * r.eta {
                failures.push(format!("{lab}: not certified although S(Y) >= -eta (dense {s_min:.3e}) and the gap is small"));
            }
        }
        if !(r.lambda_min_lower_bound <= s_min + 1e-12 * q.scale()) {
            failures.push(format!("{lab}: lambda_min_lower_bound {:.6e} > dense {s_min:.6e}", r.lambda_min_lower_bound));
        }
        if !(r.dual_bound <= f + tol) {
            failures.push(format!("{lab}: dual bound {:.9e} > objective {f:.9e}", r.dual_bound));
        }
        // The dual bound is a lower bound on every feasible objective.
        let f_truth = rounding::objective(g, &p.true_translations(), &p.true_rotations());
        let (_, f_loc) = refine_rank1(g, &q, &p.true_rotations());
        if r.dual_bound > f_truth + tol || r.dual_bound > f_loc + tol {
            failures.push(format!("{lab}: dual bound {:.9e} above a feasible objective (truth {f_truth:.9e}, local {f_loc:.9e})", r.dual_bound));
        }
        // ... and no better than the exact dual bound at the same multipliers.
        let exact_dual: f64 = st_res.point.lambda.iter().sum::<f64>() + n as f64 * s_min.min(0.0);
        if r.dual_bound > exact_dual + 1e-9 * (f.abs() + q.scale()) {
            failures.push(format!("{lab}: dual bound {:.9e} above tr(Lambda) + n min(lambda_min, 0) = {exact_dual:.9e}", r.dual_bound));
        }
        if r.certified {
            // certified => globally optimal up to the bound
            if f - r.suboptimality_bound > f_loc + tol || f - r.suboptimality_bound > f_truth + tol {
                failures.push(format!("{lab}: certified objective {f:.9e} - bound not below feasible objectives"));
            }
        }
        let fp = objective_of_poses(g, &sol.poses);
        if (fp - f).abs() > obj_tol(f, g) {
            failures.push(format!("{lab}: objective of returned poses {fp:.12e} != report {f:.12e}"));
        }
        // Uncertified or not, the returned rotations are (at least) a first-order critical point
        // of (QP) when the rounding was refined: ||S(x) x|| small (Lemma 1).
        if r.polished {
            polished += 1;
            let (_, xs) = complex_poses(&sol.poses);
            let lam = dense_lambda(&qd, &CMat::from_column(xs.clone()));
            let sx = &s_matrix(&qd, &lam) * &to_mat(&CMat::from_column(xs));
            let stat = fro(&sx);
            if stat > 1e-5 * f / (n as f64).sqrt() + 1e-9 * q.scale() {
                failures.push(format!("{lab}: polished poses are not critical: ||S x|| = {stat:.3e} (f {f:.3e})"));
            }
        }
    }
    println!("high-noise solve: {tried} problems, {certified} certified, {uncertified} not, {polished} polished; min (lambda_min(S) + eta)/scale over certified {min_margin:.2e}");
    for f in &failures {
        println!("  {f}");
    }
    assert!(failures.is_empty(), "{} failures (see output)", failures.len());
}

// ---------------------------------------------------------------------------------------------
// 9. chordal initialization on noise-free graphs
// ---------------------------------------------------------------------------------------------

#[test]
fn chordal_initialization_is_exact_without_noise() {
    let mut rng = StdRng::seed_from_u64(0x99);
    let mut max_err = 0.0f64;
    let tried = 20;
    for trial in 0..tried {
        let spec = random_spec(&mut rng, 2..=40, 0.0, 0.0);
        let seed = 9000 + trial as u64;
        let p = generate(seed, &spec);
        let q = DataMatrix::new(&p.graph).unwrap();
        let x = chordal_rotations(&p.graph, &q).unwrap();
        let xt = p.true_rotations();
        assert_eq!(x.len(), xt.len());
        let phase = x[0] * xt[0].conj();
        for (a, b) in x.iter().zip(&xt) {
            assert!((a.norm() - 1.0).abs() < 1e-12);
            let e = (a - phase * b).norm();
            max_err = max_err.max(e);
            assert!(e < 1e-9, "seed {seed}: chordal rotation off by {e:e}");
        }
        // With translation noise only, rotations are still exact.
        let p2 = generate(seed, &Spec { sigma_t: 0.5, ..spec.clone() });
        let q2 = DataMatrix::new(&p2.graph).unwrap();
        let x2 = chordal_rotations(&p2.graph, &q2).unwrap();
        let phase = x2[0] * p2.true_rotations()[0].conj();
        for (a, b) in x2.iter().zip(&p2.true_rotations()) {
            assert!((a - phase * b).norm() < 1e-9, "seed {seed}: chordal with translation noise");
        }
    }
    println!("chordal: {tried} noise-free graphs (+{tried} with translation noise only); max error {max_err:.2e}");
}

// ---------------------------------------------------------------------------------------------
// 10. options validation, and invariance to the scale of the weights
// ---------------------------------------------------------------------------------------------

#[test]
fn invalid_options_are_rejected() {
    let p = generate(10, &Spec::new(5));
    let bad = [
        Options { max_rank: 1, initial_rank: 2, ..Default::default() },
        Options { initial_rank: 0, max_rank: 0, ..Default::default() },
        Options { gradient_tolerance: 0.0, ..Default::default() },
        Options { eta_relative: f64::NAN, ..Default::default() },
        Options { eta_floor: -1.0, ..Default::default() },
        Options { gap_tolerance: f64::INFINITY, ..Default::default() },
        Options { preconditioner_shift: 0.0, ..Default::default() },
        Options { max_iterations: 0, ..Default::default() },
        Options { max_inner_iterations: 0, ..Default::default() },
    ];
    for (k, o) in bad.iter().enumerate() {
        match solve(&p.graph, o) {
            Err(Error::InvalidOptions(msg)) => assert!(!msg.is_empty()),
            Err(e) => panic!("case {k}: wrong error {e:?}"),
            Ok(_) => panic!("case {k}: invalid options accepted: {o:?}"),
        }
    }
    // and valid edge cases are accepted
    let ok = Options { initial_rank: 1, max_rank: 1, ..Default::default() };
    solve(&p.graph, &ok).unwrap();
    let ok = Options { initial_rank: 3, max_rank: 3, ..Default::default() };
    solve(&p.graph, &ok).unwrap();
}

/// "Every tolerance is relative to the problem's scale, so that scaling all weights by a
/// constant changes nothing" (solver.rs). Scaling the weights by 1e-4 and 1e4 must give the same
/// poses and the same certificate, and objectives scaled by the same factor.
#[test]
fn solution_is_invariant_to_weight_scale() {
    let mut worst = 0.0f64;
    for trial in 0..6u64 {
        let mut rng = StdRng::seed_from_u64(100 + trial);
        let spec = random_spec(&mut rng, 5..=30, 0.05, 0.02);
        let p = generate(100 + trial, &spec);
        let g = &p.graph;
        let base = solve(g, &Options::default()).unwrap();
        for c in [1e-4, 1e4] {
            let mut h = PoseGraph::new("scaled");
            for (k, init) in g.initial().iter().enumerate() {
                if let Some(pose) = init {
                    h.add_vertex(g.ids()[k], *pose).unwrap();
                }
            }
            for e in g.edges() {
                let info = e.information.map(|v| v * c);
                h.add_edge(g.ids()[e.i], g.ids()[e.j], e.dx, e.dy, e.dtheta, Weights::Information(info)).unwrap();
            }
            let s = solve(&h, &Options::default()).unwrap();
            assert_eq!(s.ids, base.ids);
            assert_eq!(s.report.certified, base.report.certified, "seed {}: certificate depends on weight scale {c}", 100 + trial);
            let ro = (s.report.objective / c - base.report.objective).abs() / base.report.objective;
            assert!(ro < 1e-6, "seed {}: objective does not scale with the weights ({ro:e})", 100 + trial);
            for (a, b) in s.poses.iter().zip(&base.poses) {
                let e = (a.x - b.x).abs().max((a.y - b.y).abs()).max(wrap(a.theta - b.theta).abs());
                worst = worst.max(e);
                assert!(e < 1e-5, "seed {}: poses depend on the weight scale {c}: {e:e}", 100 + trial);
            }
        }
    }
    println!("weight-scale invariance: 6 problems x 2 scales; max pose difference {worst:.2e}");
}


// ---------------------------------------------------------------------------------------------
// more: gauge of a fixed pose, large noise-free graphs, certify()
// ---------------------------------------------------------------------------------------------

/// `FIX id`: the output is expressed in the gauge where the fixed pose keeps its initial
/// estimate (identity without one); the optimum itself does not change.
#[test]
fn fixed_pose_sets_the_gauge() {
    let mut tried = 0;
    for seed in 0..8u64 {
        let n = 4 + 4 * seed as usize;
        for initial in [false, true] {
            tried += 1;
            let p = generate(1100 + seed, &Spec::new(n).initial(initial).noise(0.0, 0.0));
            let mut g = p.graph.clone();
            let k = (seed as usize * 7 + 1) % n;
            let id = g.ids()[k];
            assert_eq!(g.fix(id), k);
            assert_eq!(g.fixed(), Some(k));
            let sol = solve(&g, &Options::default()).unwrap();
            assert!(sol.report.certified, "seed {}: not certified", 1100 + seed);
            let target = g.initial()[k].unwrap_or(cplsync::Pose::IDENTITY);
            let pk = sol.pose(id).unwrap();
            let e = (pk.x - target.x).abs().max((pk.y - target.y).abs()).max(wrap(pk.theta - target.theta).abs());
            assert!(e < 1e-9, "seed {}: fixed pose at {pk:?}, expected {target:?}", 1100 + seed);
            let (et, er) = aligned_error(&sol.poses, &p.truth);
            assert!(et < 1e-6 && er < 1e-6, "seed {}: aligned error {et:e} {er:e}", 1100 + seed);
            let base = solve(&p.graph, &Options::default()).unwrap();
            assert!((base.report.objective - sol.report.objective).abs() <= obj_tol(base.report.objective, &g));
        }
    }
    println!("fixed gauge: {tried} problems");
}

/// Larger noise-free and low-noise graphs (Lanczos restarts, deeper trees).
#[test]
fn solve_large_graphs() {
    let mut worst = (0.0f64, 0.0f64);
    let cases = [(80usize, 0.0, 0.0), (200, 0.0, 0.0), (120, 0.02, 0.01), (300, 0.05, 0.02)];
    for (k, &(n, st, sr)) in cases.iter().enumerate() {
        let seed = 1200 + k as u64;
        let p = generate(seed, &Spec::new(n).extra(n, 5).noise(st, sr).chain(k % 2 == 0));
        let g = &p.graph;
        let sol = solve(g, &Options::default()).unwrap();
        let r = &sol.report;
        assert!(r.certified, "seed {seed} n={n}: not certified (lambda_min {:e}, eta {:e})", r.lambda_min, r.eta);
        let tol = obj_tol(r.objective, g) + n as f64 * r.eta;
        assert!(r.dual_bound <= r.objective + tol);
        let f_truth = rounding::objective(g, &p.true_translations(), &p.true_rotations());
        assert!(r.objective <= f_truth + tol, "seed {seed}: objective {:e} above the ground truth's {f_truth:e}", r.objective);
        if st == 0.0 && sr == 0.0 {
            let (et, er) = aligned_error(&sol.poses, &p.truth);
            worst = (worst.0.max(et), worst.1.max(er));
            assert!(r.objective < 1e-9 * p.weight_sum(), "seed {seed}: objective {:e}", r.objective);
            assert!(et < 1e-6 && er < 1e-6, "seed {seed} n={n}: aligned error {et:e} {er:e}");
        }
    }
    println!("large graphs: {} problems (n up to 300); noise-free max aligned error {:.2e} m, {:.2e} rad", cases.len(), worst.0, worst.1);
}

/// `certify` (poses computed elsewhere) against dense references.
#[test]
fn certify_matches_dense_references() {
    let noises = [(0.0, 0.0), (0.02, 0.01), (0.1, 0.05), (0.5, 0.5), (1.0, 1.0)];
    let mut rng = StdRng::seed_from_u64(0xCE);
    let o = Options::default();
    let (mut certified_solve, mut solve_certified, mut max_lerr, mut max_stat) = (0, 0, 0.0f64, 0.0f64);
    let tried = 25;
    for trial in 0..tried {
        let (st, sr) = noises[trial % noises.len()];
        let spec = random_spec(&mut rng, 3..=40, st, sr);
        let seed = 1300 + trial as u64;
        let p = generate(seed, &spec);
        let g = &p.graph;
        let n = g.n();
        let q = DataMatrix::new(g).unwrap();
        let qd = dense_q_eq16(g);
        let scale = q.scale();
        let sol = solve(g, &o).unwrap();
        // Certifying solve's own output agrees with solve.
        let c = cplsync::certify(g, &sol.poses, &o).unwrap();
        assert!((c.objective - sol.report.objective).abs() <= obj_tol(c.objective, g), "seed {seed}: objective");
        assert!(c.dual_bound <= c.objective + obj_tol(c.objective, g), "seed {seed}: dual bound above objective");
        // (solve certified => certify certifies is checked by
        // certify_accepts_exact_optimum_of_noise_free_graphs; here only counted.)
        if sol.report.certified {
            solve_certified += 1;
            if c.certified {
                certified_solve += 1;
            }
        }
        // Certifying other poses: the truth, and random rotations with optimal translations.
        let xr = random_rotations(&mut rng, n);
        let rr = q.translations(&xr);
        let others = [p.truth.clone(), rounding::to_poses(&rr, &xr)];
        for poses in others.iter() {
            let c = cplsync::certify(g, poses, &o).unwrap();
            let (rho, x) = complex_poses(poses);
            let lambda = dense_lambda(&qd, &CMat::from_column(x.clone()));
            let s = s_matrix(&qd, &lambda);
            let ev = eigenvalues(&s);
            let lerr = (c.lambda_min - ev[0]).abs() / (ev[0].abs() + scale);
            max_lerr = max_lerr.max(lerr);
            assert!(lerr < 1e-8, "seed {seed}: certify lambda_min {:e} vs dense {:e}", c.lambda_min, ev[0]);
            assert!(c.lambda_min_lower_bound <= ev[0] + 1e-12 * scale, "seed {seed}: lower bound above dense lambda_min");
            let xqx = quad(&qd, &x);
            assert!((c.objective_optimal_translations - xqx).abs() <= 1e-9 * xqx + 1e-13 * scale * n as f64);
            assert!((c.objective - rounding::objective(g, &rho, &x)).abs() <= obj_tol(c.objective, g));
            assert!(c.objective_optimal_translations <= c.objective + obj_tol(c.objective, g));
            // stationarity = ||S x||
            let xm = to_mat(&CMat::from_column(x.clone()));
            let sx = &s * &xm;
            let st_dense = fro(&sx);
            let floor = 1e-12 * scale * (n as f64).sqrt();
            if st_dense > 1e3 * floor {
                max_stat = max_stat.max((c.stationarity - st_dense).abs() / st_dense);
            }
            assert!(
                (c.stationarity - st_dense).abs() <= 1e-6 * st_dense + floor,
                "seed {seed}: stationarity {:e} vs dense {st_dense:e}",
                c.stationarity
            );
            // the dual bound is below every feasible objective
            assert!(c.dual_bound <= sol.report.objective + obj_tol(sol.report.objective, g), "seed {seed}: certify dual bound above solve's objective");
            if c.certified {
                assert!(ev[0] >= -c.eta - 1e-9 * scale, "seed {seed}: certified poses with dense lambda_min(S) {:e} < -eta", ev[0]);
                assert!(c.objective <= sol.report.objective + c.suboptimality_bound + obj_tol(c.objective, g));
            }
        }
    }
    // Input validation.
    let p = generate(1399, &Spec::new(6));
    assert!(matches!(cplsync::certify(&p.graph, &p.truth[..5], &o), Err(Error::InvalidGraph { .. })));
    let mut bad = p.truth.clone();
    bad[2].theta = f64::NAN;
    assert!(matches!(cplsync::certify(&p.graph, &bad, &o), Err(Error::InvalidGraph { .. })));
    println!("certify: {tried} problems x 3 pose sets; certify accepted {certified_solve} of {solve_certified} outputs certified by solve; max lambda_min rel err {max_lerr:.2e}, stationarity rel err {max_stat:.2e}");
}

/// The ground truth of a noise-free graph is the global optimum (f = 0, S = Q >= 0, Q x = 0), so
/// `certify` must certify it; likewise `solve`'s own certified output on noise-free graphs.
#[test]
fn certify_accepts_exact_optimum_of_noise_free_graphs() {
    let o = Options::default();
    let mut failures = Vec::new();
    let tried = 24;
    for trial in 0..tried {
        let mut rng = StdRng::seed_from_u64(1400 + trial as u64);
        let spec = random_spec(&mut rng, 3..=40, 0.0, 0.0);
        let seed = 1400 + trial as u64;
        let p = generate(seed, &spec);
        let g = &p.graph;
        let q = DataMatrix::new(g).unwrap();
        let c = cplsync::certify(g, &p.truth, &o).unwrap();
        let f_rot = c.objective_optimal_translations;
        let trace: f64 = dense_lambda(&dense_q_eq16(g), &CMat::from_column(p.true_rotations())).iter().sum();
        if !c.certified {
            failures.push(format!(
                "seed {seed} n={}: truth not certified: objective {:.3e}, x^H Q x {f_rot:.3e}, dual bound {:.3e}, \
                 suboptimality bound {:.6e} vs n*eta {:.6e} (eta {:.3e}, lambda_min {:.3e}, lower bound {:.3e}); \
                 tr(Lambda) (dense) {trace:.3e}, scale {:.3e}",
                g.n(), c.objective, c.dual_bound, c.suboptimality_bound, g.n() as f64 * c.eta, c.eta,
                c.lambda_min, c.lambda_min_lower_bound, q.scale()
            ));
        }
        let sol = solve(g, &o).unwrap();
        let c2 = cplsync::certify(g, &sol.poses, &o).unwrap();
        if sol.report.certified && !c2.certified {
            failures.push(format!(
                "seed {seed}: solve certified its output but certify rejects it (suboptimality bound {:.6e} vs n*eta {:.6e})",
                c2.suboptimality_bound,
                g.n() as f64 * c2.eta
            ));
        }
    }
    println!("certify noise-free: {tried} graphs, {} failures", failures.len());
    for f in &failures {
        println!("  {f}");
    }
    assert!(failures.is_empty(), "{} of {} exact optima not certified (see output)", failures.len(), 2 * tried);
}

/// The first rank of the staircase with default options.
fn base_rank(relaxation: cplsync::Relaxation) -> usize {
    match relaxation {
        cplsync::Relaxation::Complex => Options::default().initial_rank,
        cplsync::Relaxation::Matrix => Options::default().initial_rank.max(2),
    }
}

/// One factor storage for preconditioner and certificate (`shared_factor_nnz = 0`) gives
/// bitwise the same solve as two storages, for both relaxations, on a noisy city whose
/// staircase climbs ranks and polishes (so the preconditioner is refactored after verifications).
#[test]
fn shared_factor_storage_changes_nothing_but_memory() {
    let sim = cplsync::simulate::simulate_city(&cplsync::simulate::CityOptions {
        grid: 10,
        poses: 400,
        loop_probability: 0.3,
        tau: 25.0,
        kappa: cplsync::simulate::kappa_from_angular_rmse(0.5),
        seed: 11,
    })
    .unwrap();
    for relaxation in [cplsync::Relaxation::Complex, cplsync::Relaxation::Matrix] {
        let base = Options { relaxation, threads: Some(1), ..Default::default() };
        let two = solve(&sim.graph, &Options { shared_factor_nnz: usize::MAX, ..base.clone() }).unwrap();
        let one = solve(&sim.graph, &Options { shared_factor_nnz: 0, ..base }).unwrap();
        let (a, b) = (&two.report, &one.report);
        assert!(!a.factor_shared && b.factor_shared);
        assert_eq!(a.preconditioner_refactorizations, 0);
        // The staircase climbed (from rank 1, or 2 for the real relaxation), so verifications
        // overwrote the shared preconditioner.
        let first = base_rank(relaxation);
        assert!(b.rank > first && b.preconditioner_refactorizations >= b.rank - first, "{relaxation:?}: rank {}", b.rank);
        assert_eq!(a.objective.to_bits(), b.objective.to_bits(), "{relaxation:?}");
        assert_eq!(a.lower_bound.to_bits(), b.lower_bound.to_bits());
        assert_eq!(a.inner_iterations, b.inner_iterations);
        for (p, q) in two.poses.iter().zip(&one.poses) {
            assert_eq!((p.x.to_bits(), p.y.to_bits(), p.theta.to_bits()), (q.x.to_bits(), q.y.to_bits(), q.theta.to_bits()));
        }
    }
}
