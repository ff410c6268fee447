//! The rank-1 tangent preconditioner (module `tangent`): the operator it applies against the
//! dense formula $\tfrac12\Re(D_0^H(\tilde Q+\delta I)D_0)^{-1}$, its symmetry and definiteness
//! in the manifold's metric, and what it changes in a solve (nothing but the work).

use cplsync::relaxation::chordal::chordal_rotations;
use cplsync::linalg::{c64, CMat};
use cplsync::model::problem::{Augmented, DataMatrix};
use cplsync::simulate::{kappa_from_angular_rmse, simulate_city, CityOptions};
use cplsync::relaxation::tangent::{TangentPattern, TangentPreconditioner};
use cplsync::Rank1Preconditioner::{Auto, Complex, Tangent};
use cplsync::{solve, Options, PoseGraph};
use faer::linalg::solvers::Solve;
use faer::Mat;

fn city(poses: usize, grid: usize, angular_rmse: f64, seed: u64) -> PoseGraph {
    simulate_city(&CityOptions {
        grid,
        poses,
        loop_probability: 0.2,
        tau: 88.89,
        kappa: kappa_from_angular_rmse(angular_rmse),
        seed,
    })
    .unwrap()
    .graph
}

fn bundled(name: &str) -> PoseGraph {
    let path = format!("{}/../../data/{name}", env!("CARGO_MANIFEST_DIR"));
    cplsync::io::read_graph(std::path::Path::new(&path)).unwrap().0
}

/// A point of OB(1, n) near `x`: every entry turned by a different small angle.
fn turned(x: &[c64], by: f64) -> CMat {
    CMat::from_column(x.iter().enumerate().map(|(i, z)| z * c64::from_polar(1.0, by * ((i as f64) * 0.7).sin())).collect())
}

/// A tangent vector at `y`: $i y_i \theta_i$.
fn tangent_at(y: &CMat, seed: f64) -> CMat {
    CMat::from_column(
        (0..y.nrows()).map(|i| y.get(i, 0) * c64::new(0.0, ((i as f64) * seed).cos() + 0.3)).collect(),
    )
}

fn re_inner(a: &CMat, b: &CMat) -> f64 {
    a.as_slice().iter().zip(b.as_slice()).map(|(u, v)| (u.conj() * v).re).sum()
}

fn setup(g: &PoseGraph) -> (DataMatrix, Vec<c64>, f64, TangentPreconditioner) {
    let q = DataMatrix::new(g).unwrap();
    let x0 = chordal_rotations(g, &q).unwrap();
    // A shift of 1e-5 (the default is 1e-7): the formula is the same at any shift, and at this
    // one the backward errors of the mutations below stand out 100-fold from round-off.
    let delta = 1e-5 * q.mean_scale();
    let aug = Augmented::new(&q).unwrap();
    let t = TangentPreconditioner::new(TangentPattern::new(&aug).unwrap(), &aug, &x0, delta, false).unwrap();
    (q, x0, delta, t)
}

/// At a point `y` away from the rotations $x_0$ it was factored at, the preconditioner applied
/// to a tangent vector $v$ is $iY\,\tfrac12\Re(D_0^H(\tilde Q+\delta I)D_0)^{-1}\gamma$ with
/// $\gamma = \Im(\bar y\circ v)$, $\tilde Q$ formed densely from Eq. 13: to the accuracy of its
/// single-precision factor (forward error below 1e-2, normwise backward error below 1e-6);
/// mutations (the iterate's $D$ instead of $D_0$, no $\tfrac12$) have backward errors 100 times
/// larger.
#[test]
fn tangent_preconditioner_matches_the_dense_formula() {
    for (g, label) in [(city(150, 8, 0.05, 3), "city"), (city(120, 6, 0.3, 5), "noisy city"), (bundled("CSAIL.g2o"), "CSAIL")] {
        let (q, x0, delta, mut t) = setup(&g);
        assert_eq!(t.shift(), delta, "{label}: no shift raise needed");
        let n = q.n();
        let qd = DataMatrix::dense_reference(&g);
        let real_form = |x: &[c64]| {
            Mat::<f64>::from_fn(n, n, |i, j| {
                (x[i].conj() * qd[(i, j)] * x[j]).re + if i == j { delta } else { 0.0 }
            })
        };
        let p0 = real_form(&x0);
        let y = turned(&x0, 0.05);
        let v = tangent_at(&y, 0.37);
        let mut out = CMat::zeros(n, 1);
        t.apply(&y, &v, &mut out);
        let gamma = Mat::<f64>::from_fn(n, 1, |i, _| (y.get(i, 0).conj() * v.get(i, 0)).im);
        let expected = |p: &Mat<f64>, half: f64| {
            let theta = p.llt(faer::Side::Lower).unwrap().solve(&gamma);
            CMat::from_column((0..n).map(|i| y.get(i, 0) * c64::new(0.0, half * theta[(i, 0)])).collect())
        };
        let rel = |a: &CMat, b: &CMat| {
            let mut d = a.clone();
            d.axpy(-1.0, b);
            d.norm() / b.norm()
        };
        let want = expected(&p0, 0.5);
        let err = rel(&out, &want);
        assert!(err < 1e-2, "{label}: relative error {err:e} against the dense formula");
        // Backward error, independent of the condition number: theta = 2 Im(conj(y) out)
        // solves P0 theta = gamma up to single-precision round-off.
        let backward = |o: &CMat| {
            let theta = Mat::<f64>::from_fn(n, 1, |i, _| 2.0 * (y.get(i, 0).conj() * o.get(i, 0)).im);
            let res = &p0 * &theta - &gamma;
            res.norm_l2() / (p0.norm_l2() * theta.norm_l2() + gamma.norm_l2())
        };
        let eta = backward(&out);
        assert!(eta < 1e-6, "{label}: backward error {eta:e}");
        // Mutations the comparison must see.
        let yd: Vec<c64> = y.as_slice().to_vec();
        for (what, other) in [("D of the iterate", expected(&real_form(&yd), 0.5)), ("no 1/2", expected(&p0, 1.0))] {
            let off = backward(&other);
            assert!(off > 100.0 * eta.max(1e-9), "{label}: the test cannot tell {what} ({off:e} vs {eta:e})");
        }
    }
}

/// CG needs a symmetric positive-definite preconditioner in the manifold's metric
/// $\langle a, b\rangle = \Re\sum_i\bar a_ib_i$: $\langle u, Pv\rangle = \langle Pu, v\rangle$ to round-off
/// (the single-precision factor is exactly the factor of a nearby matrix) and $\langle v, Pv\rangle > 0$;
/// and $Pv$ is tangent at $y$.
#[test]
fn tangent_preconditioner_is_symmetric_positive_definite_and_tangent() {
    for g in [city(400, 10, 0.1, 7), bundled("intel.g2o")] {
        let (q, x0, _, mut t) = setup(&g);
        let n = q.n();
        let y = turned(&x0, 0.2);
        let (u, v) = (tangent_at(&y, 0.11), tangent_at(&y, 1.3));
        let (mut pu, mut pv) = (CMat::zeros(n, 1), CMat::zeros(n, 1));
        t.apply(&y, &u, &mut pu);
        t.apply(&y, &v, &mut pv);
        let (a, b) = (re_inner(&u, &pv), re_inner(&pu, &v));
        assert!((a - b).abs() <= 1e-12 * (re_inner(&u, &pu) * re_inner(&v, &pv)).sqrt(), "<u,Pv> {a:e} vs <Pu,v> {b:e}");
        assert!(re_inner(&u, &pu) > 0.0 && re_inner(&v, &pv) > 0.0);
        let normal: f64 = (0..n).map(|i| (y.get(i, 0).conj() * pv.get(i, 0)).re.abs()).fold(0.0, f64::max);
        assert!(normal <= 1e-14 * pv.norm(), "P v has a normal component {normal:e}");
    }
}

/// The preconditioner changes the work, never the answer: with and without it the bundled
/// graphs and a noisy City reach the same certified optimum at rank 1 (the reference f* is
/// checked elsewhere); with it, tCG iterations drop on the graphs whose complex
/// preconditioner is worst (M3500, city10000), and $K(\delta\mathbf 1)$ is never factored.
#[test]
fn tangent_preconditioner_changes_only_the_work() {
    let graphs = [
        ("CSAIL", bundled("CSAIL.g2o")),
        ("intel", bundled("intel.g2o")),
        ("M3500", bundled("M3500.g2o")),
        ("city10000", bundled("city10000.g2o")),
        ("noisy city", city(1500, 15, 0.1, 9)),
    ];
    for (label, g) in &graphs {
        let with = solve(g, &Options { threads: Some(1), rank1_preconditioner: Tangent, ..Default::default() }).unwrap().report;
        let without = solve(g, &Options { threads: Some(1), rank1_preconditioner: Complex, ..Default::default() }).unwrap().report;
        assert!(with.tangent_preconditioner && !without.tangent_preconditioner);
        assert!(with.certified && without.certified, "{label}");
        assert_eq!((with.rank, without.rank), (1, 1), "{label}");
        let rel = (with.objective - without.objective).abs() / without.objective;
        assert!(rel < 1e-9, "{label}: objectives {} vs {}", with.objective, without.objective);
        assert_eq!(with.preconditioner_refactorizations, 0);
        if matches!(*label, "M3500" | "city10000") {
            assert!(
                2 * with.inner_iterations <= without.inner_iterations,
                "{label}: tCG {} with vs {} without",
                with.inner_iterations,
                without.inner_iterations
            );
        }
    }
}

/// [`Auto`] picks the tangent preconditioner from `TANGENT_MIN_POSES` poses only.
#[test]
fn auto_uses_the_tangent_preconditioner_on_large_graphs_only() {
    for (g, want) in [(bundled("CSAIL.g2o"), false), (bundled("city10000.g2o"), true)] {
        assert!(cplsync::solver::TANGENT_MIN_POSES > 1045 && cplsync::solver::TANGENT_MIN_POSES <= 10000);
        let r = solve(&g, &Options { rank1_preconditioner: Auto, ..Default::default() }).unwrap().report;
        assert_eq!(r.tangent_preconditioner, want, "n = {}", g.n());
        assert!(r.certified);
    }
}

/// From rank 2 on (and when the staircase starts above rank 1), $K(\delta\mathbf 1)$ preconditions:
/// a high-noise City that climbs the staircase is solved with the tangent preconditioner at
/// rank 1 and the complex one above, and its report says so.
#[test]
fn higher_ranks_use_the_complex_preconditioner() {
    let g = city(300, 8, 0.6, 21);
    let r = solve(&g, &Options { threads: Some(1), rank1_preconditioner: Tangent, ..Default::default() }).unwrap().report;
    assert!(r.tangent_preconditioner);
    assert!(r.levels.len() >= 2, "this City climbs the staircase (levels {})", r.levels.len());
    let from2 = solve(&g, &Options { threads: Some(1), initial_rank: 2, rank1_preconditioner: Tangent, ..Default::default() })
        .unwrap()
        .report;
    assert!(!from2.tangent_preconditioner);
    assert!(r.certified && from2.certified);
    assert!((r.objective - from2.objective).abs() <= 1e-9 * r.objective, "{} vs {}", r.objective, from2.objective);
}

/// Refactored at a point $x_1$ with its multipliers ([`TangentPreconditioner::refactor_pending`]),
/// the preconditioner is $\tfrac12\Re(D_1^H(\tilde Q-\Lambda_1+\delta I)D_1)^{-1}$ with
/// $(\Lambda_1)_{ii} = \Re(\bar x_i(\tilde Qx)_i)$, against the dense formula at the certified
/// optimum (where $\tilde Q - \Lambda_1 \succeq 0$, so the shift is not raised): backward error
/// below 1e-6, while leaving $\Lambda_1$ out, or another $D$, is 20 times off (CSAIL, whose
/// multipliers are smallest: 94 times). It refactors
/// once only, and only when asked.
#[test]
fn refactored_preconditioner_takes_the_multipliers() {
    use cplsync::relaxation::cost::point_from;
    for (g, label) in [(city(150, 8, 0.05, 3), "city"), (city(120, 6, 0.3, 5), "noisy city"), (bundled("CSAIL.g2o"), "CSAIL")] {
        let q = DataMatrix::new(&g).unwrap();
        let n = q.n();
        let x0 = chordal_rotations(&g, &q).unwrap();
        let delta = 1e-5 * q.mean_scale();
        let aug = Augmented::new(&q).unwrap();
        let fresh = |refactor| TangentPreconditioner::new(TangentPattern::new(&aug).unwrap(), &aug, &x0, delta, refactor).unwrap();
        let solution = solve(&g, &Options { threads: Some(1), ..Default::default() }).unwrap();
        assert!(solution.report.certified && solution.report.rank == 1, "{label}");
        let x1: Vec<c64> = solution.poses.iter().map(|p| c64::from_polar(1.0, p.theta)).collect();
        let y = CMat::from_column(x1.clone());
        let mut qy = CMat::zeros(n, 1);
        let cost = q.evaluate(&y, &mut qy);
        let rel_cost = (cost - solution.report.objective).abs() / solution.report.objective;
        assert!(rel_cost < 1e-9, "{label}: the poses' rotations are the iterate ({cost} vs {})", solution.report.objective);
        let lambda = point_from(y.clone(), cost, qy).lambda;
        let mut untouched = fresh(false);
        assert!(!untouched.refactor_pending(&aug, &x1, &lambda).unwrap(), "{label}: refactors only when asked");
        assert!(!untouched.refactored());
        let mut t = fresh(true);
        assert!(t.refactor_pending(&aug, &x1, &lambda).unwrap() && t.refactored());
        assert!(!t.refactor_pending(&aug, &x1, &lambda).unwrap(), "{label}: once only");
        assert_eq!(t.shift(), delta, "{label}: Q - Lambda is positive semidefinite at the optimum");
        let qd = DataMatrix::dense_reference(&g);
        let real_form = |x: &[c64], lam: Option<&[f64]>| {
            Mat::<f64>::from_fn(n, n, |i, j| {
                (x[i].conj() * qd[(i, j)] * x[j]).re + if i == j { delta - lam.map_or(0.0, |l| l[i]) } else { 0.0 }
            })
        };
        let v = tangent_at(&y, 0.37);
        let mut out = CMat::zeros(n, 1);
        t.apply(&y, &v, &mut out);
        let gamma = Mat::<f64>::from_fn(n, 1, |i, _| (y.get(i, 0).conj() * v.get(i, 0)).im);
        let theta = Mat::<f64>::from_fn(n, 1, |i, _| 2.0 * (y.get(i, 0).conj() * out.get(i, 0)).im);
        let backward = |p: &Mat<f64>| {
            let res = p * &theta - &gamma;
            res.norm_l2() / (p.norm_l2() * theta.norm_l2() + gamma.norm_l2())
        };
        let eta = backward(&real_form(&x1, Some(&lambda)));
        assert!(eta < 1e-6, "{label}: backward error {eta:e}");
        for (what, p) in [("no multipliers", real_form(&x1, None)), ("D turned", real_form(turned(&x1, 0.05).as_slice(), Some(&lambda)))] {
            let off = backward(&p);
            assert!(off > 20.0 * eta.max(1e-9), "{label}: the test cannot tell {what} ({off:e} vs {eta:e})");
        }
    }
}

/// The refactorization at the first accepted iterate changes the work, never the answer: with
/// it (`tangent_refactor_poses: 0`) and without (`usize::MAX`), a City, a landmark graph and
/// a noisy City reach the same certified optimum, the report says which ran, and tCG needs
/// fewer iterations with it on the two large graphs.
#[test]
fn refactoring_the_tangent_preconditioner_changes_only_the_work() {
    for (label, g, fewer) in [
        ("city10000", bundled("city10000.g2o"), true),
        ("cityTrees10000", bundled("cityTrees10000.g2o"), true),
        ("noisy city", city(1500, 15, 0.1, 9), false),
    ] {
        let run = |poses| {
            let options = Options { threads: Some(1), rank1_preconditioner: Tangent, tangent_refactor_poses: poses, ..Default::default() };
            solve(&g, &options).unwrap().report
        };
        let (with, without) = (run(0), run(usize::MAX));
        assert!(with.tangent_refactored && !without.tangent_refactored, "{label}");
        assert!(with.certified && without.certified, "{label}");
        let rel = (with.objective - without.objective).abs() / without.objective;
        assert!(rel < 1e-9, "{label}: objectives {} vs {}", with.objective, without.objective);
        if fewer {
            assert!(with.inner_iterations < without.inner_iterations, "{label}: tCG {} with vs {} without", with.inner_iterations, without.inner_iterations);
        }
    }
}
