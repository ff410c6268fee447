//! Truncated least squares by GNC (`Options::robust`): planted outliers found with exact
//! recovery, known-inlier semantics, graphs without loop closures, disconnection, the final
//! problem's certificate, bad options.

use cplsync::robust::residual::{default_threshold, residuals};
use cplsync::simulate::outliers::{add_outliers, OutlierKind, OutlierOptions};
use cplsync::simulate::{simulate_city, CityOptions};
use cplsync::{Error, KnownInliers, Options, PoseGraph, Robust, TlsOptions, Weights};

fn robust(tls: TlsOptions) -> Options {
    Options { robust: Robust::Tls(tls), ..Options::default() }
}

/// A simulated City whose information matrices are four times underconfident (as those of the
/// public benchmarks are: intel's residuals at its optimum are ~1/30 of what its information
/// says), so that no inlier's residual at the clean optimum reaches the threshold (asserted
/// where it matters).
fn city(poses: usize, seed: u64) -> PoseGraph {
    let g = simulate_city(&CityOptions { grid: 8, poses, seed, ..CityOptions::default() }).unwrap().graph;
    let weights: Vec<(f64, f64)> = g.edges().iter().map(|e| (e.kappa / 4.0, e.tau / 4.0)).collect();
    g.reweighted(&weights).unwrap()
}

/// Without calibration, exact recovery: every outlier rejected, every inlier accepted, and the
/// poses the certified optimum of the clean graph. With it (the default), every outlier
/// rejected, and an inlier rejected only when its residual at the clean optimum exceeds the
/// calibrated threshold $s\bar c^2$ (the tail of the inliers' own noise: TLS's definition of an
/// outlier in the noise's units).
fn assert_recovery(clean: &PoseGraph, corrupted: &PoseGraph, truth: &[bool], calibrate: bool) {
    let plain = cplsync::solve(clean, &Options::default()).unwrap();
    let clean_r2 = residuals(clean, &plain.poses);
    let worst = clean_r2.iter().cloned().fold(0.0, f64::max);
    assert!(worst < default_threshold(), "an inlier's residual {worst} at the clean optimum is above the threshold");
    let s = cplsync::solve(corrupted, &robust(TlsOptions { calibrate, ..TlsOptions::default() })).unwrap();
    let r = s.report.robust.as_ref().expect("a robust report");
    assert!(s.report.certified, "the final problem is certified");
    // The certificate is the final problem's: certify the poses on the accepted edges.
    let accepted = corrupted.with_edges(&r.inlier).unwrap();
    let check = cplsync::certify(&accepted, &s.poses, &Options::default()).unwrap();
    assert!(check.certified && (check.objective - s.report.objective).abs() < 1e-9 * s.report.objective);
    assert_eq!(s.report.m, corrupted.m());
    assert!(r.converged && r.accepted_above_threshold == 0 && r.rejected_below_threshold == 0);
    assert_eq!(r.weights.len(), corrupted.m());
    for (w, &a) in r.weights.iter().zip(&r.inlier) {
        assert!(if a { *w >= 0.5 } else { *w < 0.5 }, "weight {w} against label {a}");
    }
    if calibrate {
        for (e, (&t, &a)) in truth.iter().zip(&r.inlier).enumerate() {
            assert!(t || !a, "outlier {e} accepted");
            assert!(!t || a || clean_r2[e] > r.detection_threshold, "inlier {e} (r2 {} at the clean optimum) rejected", clean_r2[e]);
        }
    }
    if !calibrate || r.inlier == truth {
        assert_eq!(r.inlier, truth, "labels");
        let rel = (s.report.objective - plain.report.objective).abs() / plain.report.objective;
        assert!(rel < 1e-6, "objective {} against the clean optimum {}", s.report.objective, plain.report.objective);
    }
}

#[test]
fn a_planted_outlier_is_rejected_and_the_clean_optimum_recovered() {
    for seed in 0..3 {
        let clean = city(300, seed);
        let x = cplsync::solve(&clean, &Options::default()).unwrap().poses;
        let mut g = clean.clone();
        // A loop closure claiming poses 40 and 200 are 1 m apart and aligned.
        let (a, b) = (g.ids()[40], g.ids()[200]);
        g.add_edge(a, b, 1.0, 0.0, 0.0, Weights::KappaTau { kappa: g.edges()[0].kappa, tau: g.edges()[0].tau }).unwrap();
        assert!(residuals(&g, &x)[g.m() - 1] > default_threshold());
        let mut truth = vec![true; g.m()];
        truth[g.m() - 1] = false;
        assert_recovery(&clean, &g, &truth, false);
        assert_recovery(&clean, &g, &truth, true);
    }
}

#[test]
fn random_and_local_outliers_at_rate_one_half_are_rejected_exactly() {
    let clean = city(400, 7);
    let x = cplsync::solve(&clean, &Options::default()).unwrap().poses;
    for kind in [OutlierKind::Random, OutlierKind::Local] {
        // Outliers wrong by a margin (residual above 4 c^2 at the clean optimum): one just above
        // c^2 can be met by bending the map slightly, at a lower TLS objective than rejecting it.
        let opts = OutlierOptions { rate: 0.5, kind, seed: 3, threshold: 4.0 * default_threshold(), ..OutlierOptions::default() };
        let c = add_outliers(&clean, &x, &opts).unwrap();
        assert!(c.outliers > 10);
        assert_recovery(&clean, &c.graph, &c.inlier, false);
        assert_recovery(&clean, &c.graph, &c.inlier, true);
    }
}

#[test]
fn known_inliers_are_never_rejected() {
    let clean = city(200, 1);
    let x = cplsync::solve(&clean, &Options::default()).unwrap().poses;
    let opts = OutlierOptions { rate: 0.3, seed: 5, threshold: 4.0 * default_threshold(), ..OutlierOptions::default() };
    let c = add_outliers(&clean, &x, &opts).unwrap();
    let outlier = c.inlier.iter().position(|&i| !i).unwrap();
    // Declared known: kept with weight 1, whatever its residual.
    let tls = TlsOptions { known_inliers: KnownInliers::Edges(vec![outlier]), ..TlsOptions::default() };
    let s = cplsync::solve(&c.graph, &robust(tls)).unwrap();
    let r = s.report.robust.unwrap();
    assert!(r.inlier[outlier] && r.weights[outlier] == 1.0 && r.known_inliers == 1);
    // Odometry (the default): every edge between consecutive ids is kept.
    let s = cplsync::solve(&c.graph, &robust(TlsOptions::default())).unwrap();
    let r = s.report.robust.unwrap();
    let ids = c.graph.ids();
    let odometry: Vec<bool> = c.graph.edges().iter().map(|e| ids[e.i].abs_diff(ids[e.j]) == 1).collect();
    assert_eq!(r.known_inliers, odometry.iter().filter(|&&o| o).count());
    assert!(odometry.iter().zip(&r.inlier).all(|(&o, &i)| !o || i));
    // None: the outliers are still found.
    let s = cplsync::solve(&c.graph, &robust(TlsOptions { known_inliers: KnownInliers::None, ..TlsOptions::default() })).unwrap();
    let r = s.report.robust.unwrap();
    assert_eq!(r.known_inliers, 0);
    assert!(c.inlier.iter().zip(&r.inlier).all(|(&t, &e)| t || !e), "every outlier rejected");
}

#[test]
fn a_graph_without_loop_closures_gets_the_plain_solution() {
    let mut g = PoseGraph::new("chain");
    for k in 0..30u64 {
        g.add_edge(k, k + 1, 1.0, 0.1, 0.05, Weights::KappaTau { kappa: 10.0, tau: 5.0 }).unwrap();
    }
    let plain = cplsync::solve(&g, &Options::default()).unwrap();
    for known in [KnownInliers::Odometry, KnownInliers::None] {
        let s = cplsync::solve(&g, &robust(TlsOptions { known_inliers: known, ..TlsOptions::default() })).unwrap();
        let r = s.report.robust.as_ref().unwrap();
        assert!(r.inlier.iter().all(|&i| i) && r.iterations == 0 && r.rejected == 0);
        assert!((s.report.objective - plain.report.objective).abs() <= 1e-12);
        assert!(s.report.certified);
    }
}

/// Two parallel measurements of pose 20 from pose 8 that disagree by 2 m, nothing known: one
/// of them is rejected (the two cannot both hold), the other keeps pose 20 in the graph, and
/// the final problem is solved and certified with every pose.
#[test]
fn conflicting_measurements_of_a_leaf_keep_it_in_the_graph() {
    let w = Weights::KappaTau { kappa: 100.0, tau: 100.0 };
    let mut g = PoseGraph::new("cut");
    for k in 0..8u64 {
        g.add_edge(k, k + 1, 1.0, 0.0, 0.3, w).unwrap();
    }
    g.add_edge(8, 0, -1.0, 0.5, 0.4, w).unwrap();
    g.add_edge(8, 20, 1.0, 1.0, 0.0, w).unwrap();
    g.add_edge(8, 20, 1.0, -1.0, 0.0, w).unwrap();
    let tls = TlsOptions { known_inliers: KnownInliers::None, calibrate: false, ..TlsOptions::default() };
    let s = cplsync::solve(&g, &robust(tls)).unwrap();
    let r = s.report.robust.unwrap();
    let kept = [g.m() - 2, g.m() - 1].iter().filter(|&&e| r.inlier[e]).count();
    assert_eq!(kept, 1, "one of the two kept: {:?}", r.inlier);
    assert!(s.report.certified);
    assert_eq!(s.poses.len(), g.n());
}

#[test]
fn bad_robust_options_are_rejected() {
    let g = city(60, 0);
    for threshold in [-1.0, 0.0, f64::NAN, f64::INFINITY] {
        let e = cplsync::solve(&g, &robust(TlsOptions { threshold, ..TlsOptions::default() })).unwrap_err();
        assert!(matches!(&e, Error::InvalidOptions(m) if m.contains("threshold")), "{e}");
    }
    let e = cplsync::solve(&g, &robust(TlsOptions { known_inliers: KnownInliers::Edges(vec![g.m()]), ..TlsOptions::default() })).unwrap_err();
    assert!(matches!(&e, Error::InvalidOptions(m) if m.contains("out of range")), "{e}");
    let e = cplsync::solve(&g, &robust(TlsOptions { max_iterations: 0, ..TlsOptions::default() })).unwrap_err();
    assert!(matches!(e, Error::InvalidOptions(_)));
    // The least-squares solver refuses robust options (cplsync::solve dispatches).
    assert!(matches!(cplsync::solver::solve(&g, &robust(TlsOptions::default())), Err(Error::InvalidOptions(_))));
}


/// `TlsOptions::latch_climbing`. A noisy City (0.2 rad angular RMSE, tau 20) with random wrong
/// loop closures at rate 0.3: many of GNC's weighted problems are not tight at rank 1. By
/// default every uncertified step climbs the staircase; latched, a pass stops climbing after
/// its first failed climb, so at most one uncertified step per pass (two passes: the nominal
/// and the strict start) is of rank above 1. Both answers are certified.
#[test]
fn latch_climbing_stops_a_pass_climbing_after_a_failed_climb() {
    let clean = simulate_city(&CityOptions {
        grid: 10,
        poses: 800,
        seed: 1,
        tau: 20.0,
        kappa: cplsync::simulate::kappa_from_angular_rmse(0.2),
        ..CityOptions::default()
    })
    .unwrap()
    .graph;
    let optimum = cplsync::solve(&clean, &Options::default()).unwrap().poses;
    let corrupted = add_outliers(&clean, &optimum, &OutlierOptions { rate: 0.3, kind: OutlierKind::Random, seed: 1, ..OutlierOptions::default() }).unwrap().graph;
    let failed_climbs = |latch_climbing: bool| {
        let solution = cplsync::solve(&corrupted, &robust(TlsOptions { latch_climbing, ..TlsOptions::default() })).unwrap();
        assert!(solution.report.certified, "latch_climbing {latch_climbing}: final problem not certified");
        let robust = solution.report.robust.unwrap();
        robust.steps.iter().filter(|s| s.rank > 1 && !s.certified).count()
    };
    let climbing = failed_climbs(false);
    let latched = failed_climbs(true);
    assert!(latched <= 2, "{latched} failed climbs latched");
    assert!(climbing > 2, "{climbing} failed climbs by default");
}

/// A bundled graph `name` with random outliers at `rate` (seed `seed`, the protocol of
/// `simulate outliers`), solved with `--robust tls`: asserts an exact answer (the true labels,
/// weights that agree with them, the clean graph's certified optimum) and returns the robust
/// report and the number of outliers.
fn exact_recovery(name: &str, rate: f64, seed: u64) -> (cplsync::RobustReport, usize) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data").join(format!("{name}.g2o"));
    let (clean, _) = cplsync::io::read_graph(&path).unwrap();
    let plain = cplsync::solve(&clean, &Options::default()).unwrap();
    let opts = OutlierOptions { rate, kind: OutlierKind::Random, seed, ..OutlierOptions::default() };
    let c = add_outliers(&clean, &plain.poses, &opts).unwrap();
    let s = cplsync::solve(&c.graph, &robust(TlsOptions::default())).unwrap();
    let r = s.report.robust.clone().unwrap();
    assert_eq!(r.inlier, c.inlier, "labels");
    for (w, &a) in r.weights.iter().zip(&r.inlier) {
        assert!(if a { *w >= 0.5 } else { *w < 0.5 }, "weight {w} against label {a}");
    }
    assert!(s.report.certified);
    let rel = (s.report.objective - plain.report.objective).abs() / plain.report.objective;
    assert!(rel < 1e-6, "objective {} against the clean optimum {}", s.report.objective, plain.report.objective);
    (r, c.outliers)
}

/// MIT with 9 random outliers (rate 0.3, seed 7): one outlier closes a long loop at a residual
/// near 0 and keeps five inliers out, which no addition of the local search brings back; the
/// swap search rejects it, and the answer is exact.
#[test]
fn the_swap_search_recovers_mit_from_an_outlier_that_fits_a_long_loop() {
    let (r, outliers) = exact_recovery("MIT", 0.3, 7);
    assert_eq!(outliers, 9);
    assert!(r.swap_moves >= 1, "the swap search made no move");
}

/// MIT with 80 random outliers (rate 0.8, seed 1): the inliers GNC lost close long loops, so
/// at the answer without them their residuals are 9e3-9e4 (ranked 24th-75th of 88 rejected
/// loop closures by residual, behind outliers), while their innovation (the predicted cost of
/// adding one, `robust::innovation`) after the swap search rejects the one outlier kept ranks
/// them first. Ranked by residual the answer lost 9 inliers (clean objective 6300 times its
/// optimum); by innovation it is exact.
#[test]
fn the_innovation_ranking_recovers_mit_at_rate_0_8() {
    let (_, outliers) = exact_recovery("MIT", 0.8, 1);
    assert_eq!(outliers, 80);
}

/// intel with 7065 random outliers (rate 0.9, seed 1): GNC and the local search keep five
/// outliers that bend the map (11.7 times its clean optimum, TLS 0.3 % above the truth's), at
/// residuals 0.15-1.2, among 785 accepted loop closures. By deletion cost (`robust::innovation`)
/// they are the 2nd-6th costliest; the swap search's batch move rejects the ten costliest
/// together, re-admission brings back the inliers among them, and the answer is exact.
#[test]
fn the_batch_swap_recovers_intel_at_rate_0_9() {
    let (r, _) = exact_recovery("intel", 0.9, 1);
    assert!(r.swap_moves >= 1, "the swap search made no move");
}

/// MIT with 180 random outliers (rate 0.9, seed 1): on a problem of at most 32 accepted loop
/// closures the swap search tries single rejections before the batch; with the batch first,
/// it was the first improving move and led to a map 4198 times its clean optimum.
#[test]
fn the_swap_search_tries_singles_before_the_batch_on_few_loop_closures() {
    let (r, outliers) = exact_recovery("MIT", 0.9, 1);
    assert_eq!(outliers, 180);
    assert!(r.swap_moves >= 1, "the swap search made no move");
}
