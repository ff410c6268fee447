//! The real (SE-Sync) relaxation, `Relaxation::Matrix`, cross-checked against dense, explicitly
//! formed references: the implicit real data matrix against SE-Sync's
//! $Q = L(\tilde G^\rho) + \tilde\Sigma - \tilde V^TL(W^\tau)^\dagger\tilde V$ formed from the edges,
//! its cost at rotations against the complex cost, the Riemannian gradient and Hessian on
//! $\mathrm{St}(2, r)^n$ against finite differences, the verification against dense eigenvalues
//! of $S = Q - \operatorname{blkdiag}(\Lambda)$ (including non-tight, high-noise problems), the
//! bundled datasets against the complex relaxation, and the tightness of both relaxations on a
//! high-noise simulated city.
//!
//! Every random problem comes from a fixed seed (`common::generate`); measured maxima are printed
//! (`--nocapture`).

mod common;


use common::*;
use cplsync::relaxation::cost::StiefelCost;
use cplsync::relaxation::factors::Factorizations;
use cplsync::relaxation::chordal::chordal_rotations;
use cplsync::linalg::{c64, CMat};
use cplsync::relaxation::manifold::{stiefel, Manifold, Stiefel};
use cplsync::relaxation::optimizer::Objective;
use cplsync::model::problem::DataMatrix;
use cplsync::model::real_problem::{pack, unpack, RealAugmented, RealDataMatrix};
use cplsync::relaxation::RealSdp;
use cplsync::simulate::{kappa_from_angular_rmse, simulate_city, CityOptions};
use cplsync::relaxation::staircase::run;
use cplsync::relaxation::verify::{verify_schur, RealSchur, VerifyOptions};
use cplsync::{solve, Options, PoseGraph, Relaxation};
use faer::Mat;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

// ---------------------------------------------------------------------------------------------
// helpers
// ---------------------------------------------------------------------------------------------

/// The columns of $Y^T$ as a dense real $2n\times r$ matrix (SE-Sync's layout).
fn to_real(y: &CMat) -> Mat<f64> {
    let cols: Vec<Vec<f64>> = (0..y.ncols()).map(|k| unpack(&y.column(k))).collect();
    Mat::from_fn(2 * y.nrows(), y.ncols(), |a, k| cols[k][a])
}

fn from_real(w: &Mat<f64>) -> CMat {
    let n = w.nrows() / 2;
    let cols: Vec<Vec<c64>> = (0..w.ncols()).map(|k| pack(&(0..2 * n).map(|a| w[(a, k)]).collect::<Vec<_>>())).collect();
    CMat::from_rows(n, w.ncols(), (0..n).flat_map(|i| cols.iter().map(move |c| c[i])).collect())
}

fn fro_r(m: &Mat<f64>) -> f64 {
    m.norm_l2()
}

fn real_eigenvalues(a: &Mat<f64>) -> Vec<f64> {
    a.self_adjoint_eigenvalues(faer::Side::Lower).expect("eigenvalues")
}

/// Dense $S = Q - \operatorname{blkdiag}(\Lambda_i)$.
fn dense_s(q: &Mat<f64>, lambda: &[f64]) -> Mat<f64> {
    let mut s = q.clone();
    for (i, l) in lambda.chunks_exact(3).enumerate() {
        s[(2 * i, 2 * i)] -= l[0];
        s[(2 * i + 1, 2 * i)] -= l[1];
        s[(2 * i, 2 * i + 1)] -= l[1];
        s[(2 * i + 1, 2 * i + 1)] -= l[2];
    }
    s
}

fn random_stiefel(rng: &mut StdRng, n: usize, r: usize) -> CMat {
    let mut y = random_block(rng, n, r);
    Stiefel::new(n, r).normalize(&mut y);
    y
}

fn tangent_unit(rng: &mut StdRng, m: &Stiefel, y: &CMat) -> CMat {
    let mut v = random_block(rng, m.n, m.r);
    m.project(y, &mut v);
    let s = v.norm();
    v.scale(1.0 / s);
    v
}

fn real_preconditioner(g: &PoseGraph, q: &DataMatrix, delta: f64) -> Factorizations<RealAugmented> {
    let a = RealAugmented::new(g, q).expect("real augmented");
    Factorizations::new(a, delta, usize::MAX).expect("Q + delta I is positive definite")
}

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

// ---------------------------------------------------------------------------------------------
// 1. the real data matrix
// ---------------------------------------------------------------------------------------------

/// The implicit real Q (apply and the edge-residual evaluate) equals SE-Sync's dense Q formed
/// from the edges; Q is symmetric PSD; at rotations the real cost equals the complex cost and the
/// MLE objective with optimal translations.
#[test]
fn real_q_matches_dense_se_sync_matrix_and_complex_cost_at_rotations() {
    let noises = [(0.0, 0.0), (0.05, 0.01), (0.0, 0.3), (0.5, 0.0), (2.0, 1.0)];
    let mut rng = StdRng::seed_from_u64(0x6a);
    let (mut max_apply, mut max_cost, mut max_qy, mut max_rot, mut max_sym) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let trials = 20;
    for trial in 0..trials {
        let (st, sr) = noises[trial % noises.len()];
        let spec = random_spec(&mut rng, 3..=30, st, sr);
        let seed = 6000 + trial as u64;
        let p = generate(seed, &spec);
        let g = &p.graph;
        let n = g.n();
        let q = DataMatrix::new(g).unwrap();
        let real = RealDataMatrix::new(g, &q);
        let qd = RealDataMatrix::dense_reference(g);
        let sym = fro_r(&(&qd - qd.transpose())) / fro_r(&qd);
        max_sym = max_sym.max(sym);
        assert!(sym < 1e-13, "seed {seed}: Q not symmetric ({sym:e})");
        let ev = real_eigenvalues(&qd);
        assert!(ev[0] > -1e-10 * q.scale(), "seed {seed}: Q not PSD: {:e}", ev[0]);
        for r in 2..=4 {
            for on_manifold in [false, true] {
                let y = if on_manifold { random_stiefel(&mut rng, n, r) } else { random_block(&mut rng, n, r) };
                let w = to_real(&y);
                let want = &qd * &w;
                let mut out = CMat::zeros(n, r);
                real.apply(&y, &mut out);
                let e = fro_r(&(&to_real(&out) - &want)) / fro_r(&want);
                max_apply = max_apply.max(e);
                assert!(e < 1e-12, "seed {seed} r={r}: apply vs dense SE-Sync Q: {e:e}");
                let mut qy = CMat::zeros(n, r);
                let cost = real.evaluate(&y, &mut qy);
                let want_cost: f64 = (0..r).map(|k| (0..2 * n).map(|a| w[(a, k)] * want[(a, k)]).sum::<f64>()).sum();
                let ec = (cost - want_cost).abs() / want_cost.abs();
                max_cost = max_cost.max(ec);
                assert!(ec < 1e-12, "seed {seed} r={r}: evaluate cost {cost} vs tr(W^T Q W) {want_cost}: {ec:e}");
                let eq = fro_r(&(&to_real(&qy) - &want)) / fro_r(&want);
                max_qy = max_qy.max(eq);
                assert!(eq < 1e-12, "seed {seed} r={r}: evaluate QY vs dense: {eq:e}");
            }
        }
        // At rotations (rank 2, Y_i = R_i), real cost == complex cost == MLE objective.
        for x in [random_rotations(&mut rng, n), p.true_rotations()] {
            let y = Stiefel::from_rotations(&x, 2);
            let mut qy = CMat::zeros(n, 2);
            let f_real = real.evaluate(&y, &mut qy);
            let mut qx = CMat::zeros(n, 1);
            let f_complex = q.evaluate(&CMat::from_column(x.clone()), &mut qx);
            let rho = q.translations(&x);
            let f_mle = cplsync::relaxation::rounding::objective(g, &rho, &x);
            let floor = 1e-14 * q.scale() * n as f64;
            let e = (f_real - f_complex).abs() / (f_complex.abs() + floor);
            let e2 = (f_real - f_mle).abs() / (f_mle.abs() + floor);
            max_rot = max_rot.max(e).max(e2);
            assert!(e < 1e-12 && e2 < 1e-10, "seed {seed}: at rotations real {f_real} complex {f_complex} mle {f_mle}");
        }
    }
    println!(
        "real Q: {trials} graphs, r = 2..4, on and off St(2,r)^n; max rel err: apply {max_apply:.2e}, evaluate cost {max_cost:.2e}, \
         evaluate QY {max_qy:.2e}; cost at rotations vs complex/MLE {max_rot:.2e}; asymmetry {max_sym:.1e}"
    );
}

// ---------------------------------------------------------------------------------------------
// 2. derivatives on St(2, r)^n
// ---------------------------------------------------------------------------------------------

/// Gradient and Hessian of F(Y) = tr(Q Y^T Y) on St(2, r)^n: tangent, symmetric, Taylor slopes 2
/// and 3 along the retraction, Hess v == proj D grad [v] by central differences, Lambda ==
/// sym(Y_i^T (QY)_i) densely, the preconditioner == 1/2 proj (Q + delta I)^{-1}, and the escape
/// direction [0, v] at [Y, 0] has curvature 2 v^T S v.
#[test]
fn stiefel_gradient_and_hessian_match_finite_differences() {
    let mut rng = StdRng::seed_from_u64(0x6b);
    let (mut min_s1, mut max_s1, mut min_s2) = (f64::INFINITY, 0.0f64, f64::INFINITY);
    let (mut max_hfd, mut max_lambda, mut max_pre, mut max_curv) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let noises = [(0.0, 0.0), (0.05, 0.02), (0.5, 0.5)];
    let mut tried = 0;
    for trial in 0..9usize {
        let (st, sr) = noises[trial % 3];
        let spec = random_spec(&mut rng, 3..=25, st, sr);
        let seed = 6100 + trial as u64;
        let p = generate(seed, &spec);
        let g = &p.graph;
        let n = g.n();
        let q = DataMatrix::new(g).unwrap();
        let real = RealDataMatrix::new(g, &q);
        let qd = RealDataMatrix::dense_reference(g);
        let delta = 1e-3 * q.scale();
        let pre = real_preconditioner(g, &q, delta);
        let mut shifted = qd.clone();
        for a in 0..2 * n {
            shifted[(a, a)] += delta;
        }
        use faer::linalg::solvers::DenseSolveCore;
        let shifted_inv = shifted.partial_piv_lu().inverse();
        for r in 2..=4usize {
            let cost = StiefelCost::new(&real, r, &pre);
            let m = *cost.manifold();
            for kind in 0..2 {
                tried += 1;
                let y = if kind == 0 {
                    random_stiefel(&mut rng, n, r)
                } else {
                    let mut y = Stiefel::from_rotations(&p.true_rotations(), r);
                    y.axpy(0.05, &random_block(&mut rng, n, r));
                    m.normalize(&mut y);
                    y
                };
                let at = cost.evaluate(y.clone());
                let f0 = at.cost;
                // Lambda_i = sym(Y_i^T (Q W)_i) densely
                let qw = from_real(&(&qd * &to_real(&y)));
                let dl = stiefel::sym_blocks(&y, &qw);
                for (a, b) in at.lambda.iter().zip(&dl) {
                    let e = (a - b).abs() / q.scale();
                    max_lambda = max_lambda.max(e);
                    assert!(e < 1e-11, "seed {seed}: Lambda mismatch");
                }
                // gradient tangent
                let mut pg = at.grad.clone();
                m.project(&y, &mut pg);
                // (round-off of 2(QY - Y Lambda) is relative to |QY| ~ scale |Y|, not to |grad|)
                let tan = cmat_diff(&pg, &at.grad) / (at.grad.norm() + q.scale() * (2.0 * n as f64).sqrt());
                assert!(tan < 1e-13, "seed {seed}: grad not tangent ({tan:e}), feasibility {:e}", m.feasibility_error(&y));
                let v = tangent_unit(&mut rng, &m, &y);
                let u = tangent_unit(&mut rng, &m, &y);
                let (mut hv, mut hu) = (CMat::zeros(n, r), CMat::zeros(n, r));
                cost.hessian(&at, &v, &mut hv);
                cost.hessian(&at, &u, &mut hu);
                let sym = (u.inner(&hv) - hu.inner(&v)).abs() / (hv.norm() + hu.norm());
                assert!(sym < 1e-10, "seed {seed}: Hessian not symmetric ({sym:e})");
                let gv = at.grad.inner(&v);
                let vhv = v.inner(&hv);
                let floor = 100.0 * f64::EPSILON * (f0.abs() + 1e-9 * q.scale());
                let (mut p1, mut p2) = (Vec::new(), Vec::new());
                for k in 0..=20 {
                    let t = 10f64.powf(-1.0 - k as f64 * 0.25);
                    let mut tv = v.clone();
                    tv.scale(t);
                    let ft = cost.evaluate(m.retract(&y, &tv)).cost;
                    let e1 = (ft - f0 - t * gv).abs();
                    let e2 = (ft - f0 - t * gv - 0.5 * t * t * vhv).abs();
                    // (t <= 1e-3: the O(t^3) term can dominate at larger t when v^T Hess v is small)
                    if t <= 1e-3 && e1 > floor {
                        p1.push((t, e1));
                    }
                    if t <= 10f64.powf(-2.5) && e2 > floor {
                        p2.push((t, e2));
                    }
                }
                assert!(p1.len() >= 5 && p2.len() >= 3, "seed {seed}: too few points above round-off");
                let (s1, s2) = (loglog_slope(&p1), loglog_slope(&p2));
                min_s1 = min_s1.min(s1);
                max_s1 = max_s1.max(s1);
                min_s2 = min_s2.min(s2);
                assert!(s1 > 1.9 && s1 < 2.2, "seed {seed} r={r}: gradient slope {s1}; {p1:?} vhv {vhv} gv {gv}");
                assert!(s2 > 2.8, "seed {seed} r={r}: Hessian slope {s2}");
                // Hess v == proj D grad [v]
                let h = 1e-5;
                let (mut vp, mut vm) = (v.clone(), v.clone());
                vp.scale(h);
                vm.scale(-h);
                let mut fd = cost.evaluate(m.retract(&y, &vp)).grad;
                fd.axpy(-1.0, &cost.evaluate(m.retract(&y, &vm)).grad);
                fd.scale(0.5 / h);
                m.project(&y, &mut fd);
                let e = cmat_diff(&fd, &hv) / (hv.norm() + 1e-6 * q.scale());
                max_hfd = max_hfd.max(e);
                assert!(e < 1e-6, "seed {seed} r={r}: Hess v vs FD of grad: {e:e}");
                // preconditioner == 1/2 proj (Q + delta I)^{-1} v, positive
                let mut pv = CMat::zeros(n, r);
                cost.precondition(&at, &v, &mut pv);
                assert!(v.inner(&pv) > 0.0);
                let mut want = from_real(&(&shifted_inv * &to_real(&v)));
                want.scale(0.5);
                m.project(&y, &mut want);
                let e = cmat_diff(&pv, &want) / want.norm();
                max_pre = max_pre.max(e);
                assert!(e < 1e-7, "seed {seed}: preconditioner vs dense: {e:e}");
                // escape direction: at [Y, 0], d = [0, v] with v in R^{2n}: <d, Hess d> = 2 v^T S v
                let up = StiefelCost::new(&real, r + 1, &pre);
                let lifted = up.evaluate(m.lift(&y, 1));
                let vr: Vec<f64> = (0..2 * n).map(|a| ((a * 7919 + seed as usize) % 13) as f64 - 6.0).collect();
                let mut d = CMat::zeros(n, r + 1);
                for (i, z) in pack(&vr).iter().enumerate() {
                    d.row_mut(i)[r] = *z;
                }
                let mut hd = CMat::zeros(n, r + 1);
                up.hessian(&lifted, &d, &mut hd);
                let s = dense_s(&qd, &at.lambda);
                let vm = Mat::from_fn(2 * n, 1, |a, _| vr[a]);
                let vsv = (vm.transpose() * &s * &vm)[(0, 0)];
                let e = (d.inner(&hd) - 2.0 * vsv).abs() / (2.0 * vsv.abs() + q.scale());
                max_curv = max_curv.max(e);
                assert!(e < 1e-10, "seed {seed}: curvature along [0, v]: {} vs 2 v^T S v = {}", d.inner(&hd), 2.0 * vsv);
            }
        }
    }
    println!(
        "Stiefel derivatives: {tried} points (r = 2..4); gradient slope in [{min_s1:.3}, {max_s1:.3}], Hessian slope >= {min_s2:.3}; \
         max: Hess vs FD(grad) {max_hfd:.1e}, Lambda {max_lambda:.1e}, precond {max_pre:.1e}, escape curvature {max_curv:.1e}"
    );
}

// ---------------------------------------------------------------------------------------------
// 3. verification vs dense eigenvalues of the real S
// ---------------------------------------------------------------------------------------------

/// On small random problems, from low to very high rotational noise (where the real relaxation is
/// not tight), at the matrix staircase's final iterate and at the (non-optimal) chordal start:
/// the proven bound never exceeds the dense lambda_min(S) (no false certificate), psd implies
/// lambda_min >= -eta, and the Lanczos estimate agrees with the dense value.
#[test]
fn matrix_verification_matches_dense_eigenvalues() {
    let noises = [(0.02, 0.01), (0.1, 0.1), (0.3, 0.5), (0.5, 1.0), (1.0, 2.0)];
    let mut rng = StdRng::seed_from_u64(0x6c);
    let (mut checks, mut psd_count, mut not_psd, mut max_err) = (0, 0, 0, 0.0f64);
    let o = Options::default();
    for trial in 0..30usize {
        let (st, sr) = noises[trial % noises.len()];
        let spec = random_spec(&mut rng, 4..=30, st, sr);
        let seed = 6200 + trial as u64;
        let p = generate(seed, &spec);
        let g = &p.graph;
        let n = g.n();
        let q = DataMatrix::new(g).unwrap();
        let real = RealDataMatrix::new(g, &q);
        let qd = RealDataMatrix::dense_reference(g);
        let pre = real_preconditioner(g, &q, o.preconditioner_shift * q.mean_scale());
        let x0 = chordal_rotations(g, &q).unwrap();
        let final_point = {
            let mut sdp = RealSdp { q: &real, factors: &pre };
            run(&mut sdp, &x0, &o.staircase_options()).expect("staircase").point
        };
        let chordal = StiefelCost::new(&real, 2, &pre).evaluate(Stiefel::from_rotations(&x0, 2));
        for point in [final_point, chordal] {
            let s = dense_s(&qd, &point.lambda);
            let dense_min = real_eigenvalues(&s)[0];
            let scale = q.scale();
            for eta in [1e-7 * point.cost.abs() / n as f64 + 1e-13 * scale, 1e-4 * scale] {
                checks += 1;
                let w = unpack(&point.y.column(0));
                let nw = w.iter().map(|x| x * x).sum::<f64>().sqrt();
                let seed_v: Vec<c64> = w.iter().map(|x| c64::new(x / nw, 0.0)).collect();
                let v = verify_schur(&mut RealSchur { q: &real, aug: &mut pre.verifier() }, &point.lambda, &seed_v, &VerifyOptions::with_eta(eta))
                    .expect("verify");
                let tol = 1e-9 * scale;
                assert!(
                    v.lambda_min_lower_bound <= dense_min + tol,
                    "seed {seed}: FALSE bound {} > dense lambda_min {dense_min}",
                    v.lambda_min_lower_bound
                );
                if v.psd {
                    psd_count += 1;
                    assert!(dense_min >= -eta - tol, "seed {seed}: FALSE certificate: dense lambda_min {dense_min}, eta {eta}");
                } else {
                    not_psd += 1;
                    assert!(dense_min < -eta + tol, "seed {seed}: missed certificate: dense {dense_min}, eta {eta}");
                }
                let err = (v.lambda_min - dense_min).abs() / scale;
                max_err = max_err.max(err);
                assert!(err < 1e-7, "seed {seed}: lambda_min {} vs dense {dense_min}", v.lambda_min);
                // The eigenvector (packed) is a unit real vector with Rayleigh quotient lambda_min.
                let vr = unpack(&v.eigenvector);
                let vm = Mat::from_fn(2 * n, 1, |a, _| vr[a]);
                let rq = (vm.transpose() * &s * &vm)[(0, 0)];
                assert!((vm.norm_l2() - 1.0).abs() < 1e-12);
                assert!((rq - v.lambda_min).abs() < 1e-7 * scale, "seed {seed}: eigenvector Rayleigh quotient {rq} vs {}", v.lambda_min);
            }
        }
    }
    assert!(psd_count > 0 && not_psd > 0, "both outcomes exercised ({psd_count} psd, {not_psd} not)");
    println!("real verification: {checks} checks ({psd_count} psd, {not_psd} not), max |lambda_min - dense| / scale {max_err:.2e}");
}

/// solve with Relaxation::Matrix never certifies what the complex relaxation proves suboptimal,
/// and its certified objectives are at least the (rigorous) complex dual bound.
#[test]
fn matrix_certificates_are_honest_on_noisy_random_graphs() {
    let noises = [(0.05, 0.02), (0.3, 0.3), (0.5, 1.0), (1.0, 2.0)];
    let mut rng = StdRng::seed_from_u64(0x6d);
    let (mut both, mut only_complex, mut neither, mut only_matrix) = (0, 0, 0, 0);
    for trial in 0..24usize {
        let (st, sr) = noises[trial % noises.len()];
        let spec = random_spec(&mut rng, 5..=60, st, sr);
        let p = generate(6300 + trial as u64, &spec);
        let c = solve(&p.graph, &Options::default()).unwrap().report;
        let m = solve(&p.graph, &Options { relaxation: Relaxation::Matrix, ..Default::default() }).unwrap().report;
        // Every dual bound is a lower bound of f*, which is at most both objectives.
        for (a, b) in [(&c, &m), (&m, &c)] {
            assert!(a.dual_bound <= b.objective * (1.0 + 1e-9) + 1e-12, "trial {trial}: dual bound {} above objective {}", a.dual_bound, b.objective);
        }
        // The complex SDP value is at least the real one: tr X = n vs 2n scale aside,
        // lower_bound(complex) >= SDP_c* >= SDP_r* >= dual_bound(matrix).
        assert!(c.lower_bound >= m.dual_bound - 1e-9 * c.lower_bound.abs(), "trial {trial}: complex SDP value below the real dual bound");
        if m.certified {
            assert!((m.objective - c.objective).abs() <= 1e-6 * c.objective + m.suboptimality_bound + c.suboptimality_bound);
        }
        match (c.certified, m.certified) {
            (true, true) => both += 1,
            (true, false) => only_complex += 1,
            (false, false) => neither += 1,
            (false, true) => only_matrix += 1,
        }
    }
    println!("random graphs: both certified {both}, complex only {only_complex}, matrix only {only_matrix}, neither {neither}");
}

/// Two poses joined by parallel (some reversed) edges: with $Z = [[I, W], [W^T, I]]$ the real SDP
/// is $\min_{\|W\|_2\le 1}$, with the closed-form value
/// $\operatorname{tr}Q_{11} + \operatorname{tr}Q_{22} - 2\|Q_{12}\|_*$, while the optimum over
/// rotations $W = R$ is $\operatorname{tr}Q_{11} + \operatorname{tr}Q_{22} - 2\sqrt{(q_{11}+q_{22})^2 + (q_{21}-q_{12})^2}$
/// (which the complex SDP attains: with $n = 2$ it is always tight). Writing $Q_{12} = P + N$
/// (rotation and reflection parts), $\|Q_{12}\|_* = 2\max(|P|, |N|)$ and the rotation optimum uses
/// $2|P|$: the real relaxation is loose exactly when the translational term (which makes $Q_{12}$
/// not of rotation form) gives a reflection part larger than the rotation part. The staircase
/// must reach the closed-form SDP value either way, and never claim a certificate when loose.
#[test]
fn two_poses_real_sdp_value_has_the_closed_form_and_is_looser() {
    let mut loose = 0;
    let mut rng = StdRng::seed_from_u64(0x6e);
    for case in 0..40u64 {
        let spread = [0.3, 1.0, 2.5][case as usize % 3];
        let mut g = PoseGraph::new(format!("two poses {case}"));
        for _ in 0..2 + case % 5 {
            let (dx, dy) = (1.0 + spread * rng.gen_range(-1.0..1.0), spread * rng.gen_range(-1.0..1.0));
            let dth = wrap(0.7 + spread * rng.gen_range(-1.0..1.0));
            let w = cplsync::Weights::KappaTau {
                kappa: sample_log_uniform(&mut rng, (0.1, 100.0)),
                tau: sample_log_uniform(&mut rng, (0.1, 100.0)),
            };
            let (a, b) = if rng.gen_bool(0.5) { (1, 0) } else { (0, 1) };
            g.add_edge(a, b, dx, dy, dth, w).unwrap();
        }
        let qd = RealDataMatrix::dense_reference(&g);
        let (q11, q12, q22) = (qd[(0, 0)] + qd[(1, 1)], [qd[(0, 2)], qd[(0, 3)], qd[(1, 2)], qd[(1, 3)]], qd[(2, 2)] + qd[(3, 3)]);
        let fro2 = q12.iter().map(|x| x * x).sum::<f64>();
        let det = q12[0] * q12[3] - q12[1] * q12[2];
        let sdp_real = q11 + q22 - 2.0 * (fro2 + 2.0 * det.abs()).sqrt();
        let f_star = q11 + q22 - 2.0 * ((q12[0] + q12[3]).powi(2) + (q12[2] - q12[1]).powi(2)).sqrt();
        let c = solve(&g, &Options::default()).unwrap().report;
        let m = solve(&g, &Options { relaxation: Relaxation::Matrix, ..Default::default() }).unwrap().report;
        println!(
            "two poses {case}: f* {f_star:.10} (complex {:.10}, certified {}), real SDP closed form {sdp_real:.10} \
             (staircase {:.10}, rank {}, certified {}, matrix poses {:.10})",
            c.objective, c.certified, m.lower_bound, m.rank, m.certified, m.objective
        );
        assert!(c.certified && (c.objective - f_star).abs() <= 1e-9 * f_star, "case {case}: complex not at the closed form");
        assert!((m.lower_bound - sdp_real).abs() <= 1e-6 * f_star, "case {case}: real SDP value {} vs closed form {sdp_real}", m.lower_bound);
        assert!(m.dual_bound <= sdp_real + 1e-9 * f_star);
        assert!((m.objective - f_star).abs() <= 1e-9 * f_star, "case {case}: refined matrix poses not optimal");
        if f_star - sdp_real > 1e-4 * f_star {
            loose += 1;
            assert!(!m.certified, "case {case}: a certificate although the real SDP is {} below f*", f_star - sdp_real);
        }
    }
    println!("two poses: the real relaxation is loose in {loose} of 40 cases, the complex one in none");
    assert!(loose > 0, "no case where the real relaxation is loose: the test proves nothing");
}

// ---------------------------------------------------------------------------------------------
// 4. the bundled datasets
// ---------------------------------------------------------------------------------------------

fn data_dir() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data")
}

#[test]
fn every_bundled_dataset_is_certified_at_the_same_optimum_by_both_relaxations() {
    let names = ["CSAIL", "MIT", "intel", "manhattan", "M3500", "kitti_05", "city10000"];
    for name in names {
        let (graph, _) = cplsync::io::read_graph(&data_dir().join(format!("{name}.g2o"))).unwrap();
        let c = solve(&graph, &Options::default()).unwrap();
        let m = solve(&graph, &Options { relaxation: Relaxation::Matrix, ..Default::default() }).unwrap();
        let (rc, rm) = (&c.report, &m.report);
        let rel = (rm.objective - rc.objective).abs() / rc.objective;
        println!(
            "{name}: complex f = {:.10} ({:.3} s, rank {}), matrix f = {:.10} ({:.3} s, rank {}), rel diff {rel:.1e}, \
             matrix lambda_min {:.2e}, matrix bound {:.1e}",
            rc.objective, rc.timings.total, rc.rank, rm.objective, rm.timings.total, rm.rank, rm.lambda_min, rm.relative_suboptimality_bound
        );
        assert!(rm.certified, "{name}: matrix relaxation not certified: {rm:?}");
        assert!(rc.certified);
        assert!(rel < 1e-8, "{name}: objectives differ by {rel:e}");
        assert!((rm.lower_bound - rc.lower_bound).abs() / rc.objective < 1e-8, "{name}: SDP values differ");
        assert!(rm.dual_bound <= rm.lower_bound && rm.lower_bound <= rm.objective * (1.0 + 1e-12));
        assert!(rm.relative_suboptimality_bound < 1e-4);
        // the returned poses evaluate to the reported objective and agree with the complex ones
        let (rho, x) = complex_poses(&m.poses);
        let f = cplsync::relaxation::rounding::objective(&graph, &rho, &x);
        assert!((f - rm.objective).abs() <= 1e-9 * rm.objective);
        let (dt, dr) = aligned_error(&m.poses, &c.poses);
        assert!(dt < 1e-4 && dr < 1e-5, "{name}: poses differ by {dt} m, {dr} rad");
    }
}

// ---------------------------------------------------------------------------------------------
// 5. tightness on a high-noise city
// ---------------------------------------------------------------------------------------------

/// A small simulated city at increasing rotational noise: the complex relaxation is at least as
/// tight as the real one (SDP_c* >= SDP_r*, and whenever the real one certifies, so does the
/// complex one). The measured figures are printed.
#[test]
fn complex_relaxation_is_at_least_as_tight_on_a_high_noise_city() {
    let mut matrix_failed_first = None;
    for (k, rmse) in [0.1, 0.2, 0.3, 0.4, 0.5, 0.6].iter().enumerate() {
        let sim = simulate_city(&CityOptions {
            grid: 10,
            poses: 400,
            loop_probability: 0.3,
            tau: 25.0,
            kappa: kappa_from_angular_rmse(*rmse),
            seed: 11,
        })
        .unwrap();
        let c = solve(&sim.graph, &Options::default()).unwrap().report;
        let m = solve(&sim.graph, &Options { relaxation: Relaxation::Matrix, ..Default::default() }).unwrap().report;
        let gap = |r: &cplsync::Report| (r.rounded_objective - r.lower_bound) / r.rounded_objective;
        println!(
            "city n={} rmse {rmse}: complex f_SDP {:.6} rounded {:.6} gap {:.2e} certified {} rank {} | \
             matrix f_SDP {:.6} rounded {:.6} gap {:.2e} certified {} rank {}",
            sim.graph.n(),
            c.lower_bound,
            c.rounded_objective,
            gap(&c),
            c.certified,
            c.rank,
            m.lower_bound,
            m.rounded_objective,
            gap(&m),
            m.certified,
            m.rank
        );
        // lower_bound(complex) >= SDP_c* >= SDP_r* >= dual_bound(matrix), always.
        assert!(c.lower_bound >= m.dual_bound - 1e-9 * c.lower_bound, "complex SDP value below the real dual bound");
        if m.certified {
            assert!(c.certified, "rmse {rmse}: the real relaxation certified but the complex one did not");
        }
        if !m.certified && matrix_failed_first.is_none() {
            matrix_failed_first = Some(k);
        }
        if c.certified && m.certified {
            assert!((c.objective - m.objective).abs() <= 1e-6 * c.objective);
        }
    }
    println!("first noise level where the real relaxation failed to certify: {matrix_failed_first:?}");
}
