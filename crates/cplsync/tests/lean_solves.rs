//! Options that make repeated solves cheaper (GNC's weighted steps use all three) and what
//! they must not change: `Options::decide_only` (the certificate decided by one factorization),
//! `Options::preconditioner_omits` (the preconditioner without some measurements) and
//! `solver::with_threads` (one thread pool for many solves).

use std::collections::HashSet;
use std::sync::Arc;

use cplsync::simulate::outliers::{add_outliers, OutlierKind, OutlierOptions};
use cplsync::simulate::{simulate_city, CityOptions};
use cplsync::{Options, PoseGraph};

fn city(poses: usize, seed: u64) -> PoseGraph {
    simulate_city(&CityOptions {
        grid: 10,
        poses,
        seed,
        ..CityOptions::default()
    })
    .unwrap()
    .graph
}

/// A City with random wrong loop closures: plain least squares on it is not tight.
fn corrupted(poses: usize, seed: u64) -> PoseGraph {
    let clean = city(poses, seed);
    let optimum = cplsync::solve(&clean, &Options::default()).unwrap().poses;
    let options = OutlierOptions {
        rate: 0.5,
        kind: OutlierKind::Random,
        seed,
        ..OutlierOptions::default()
    };
    add_outliers(&clean, &optimum, &options).unwrap().graph
}

/// The same solve with the full verification and deciding only (`Options::decide_only`).
fn full_and_lean(g: &PoseGraph, options: &Options) -> (cplsync::Report, cplsync::Report) {
    let full = cplsync::solve(g, options).unwrap().report;
    let lean = cplsync::solve(g, &Options { decide_only: true, ..options.clone() }).unwrap().report;
    (full, lean)
}

fn relative(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(f64::MIN_POSITIVE)
}

/// Certified: the same decision, objective and proven bound $-\eta$, from one factorization and
/// no eigenvalue estimate.
#[test]
fn deciding_only_certifies_the_same_optimum_with_one_factorization() {
    let g = city(400, 3);
    let (full, lean) = full_and_lean(&g, &Options::default());
    assert!(full.certified && lean.certified);
    assert!(
        relative(lean.objective, full.objective) < 1e-12,
        "{} vs {}",
        lean.objective,
        full.objective
    );
    assert_eq!(lean.verify_factorizations, 1);
    assert!(lean.lambda_min.is_nan() && full.lambda_min.is_finite());
    assert_eq!(lean.lambda_min_lower_bound, -lean.eta);
}

/// Not certified at the last rank: the same "no", from one factorization, without the bisection
/// for $\lambda_{\min}$ and without the pinned certificate; nothing is claimed (the lower bound is
/// only $f^* \ge 0$: `dual_bound` 0).
#[test]
fn deciding_only_refuses_the_same_uncertified_point_with_one_factorization() {
    let g = corrupted(400, 4);
    let at_rank_one = Options {
        max_rank: 1,
        ..Options::default()
    };
    let (full, lean) = full_and_lean(&g, &at_rank_one);
    assert!(
        !full.certified && !lean.certified,
        "the corrupted City is not tight at rank 1"
    );
    assert!(
        full.verify_factorizations > 1,
        "the full verification bisects for lambda_min"
    );
    assert_eq!(lean.verify_factorizations, 1);
    assert_eq!(lean.dual_bound, 0.0);
    assert!(
        full.lambda_min < -full.eta && lean.lambda_min.is_nan(),
        "only the full verification estimates lambda_min"
    );
    assert!(relative(lean.objective, full.objective) < 1e-12);
}

/// Not certified below the last rank: deciding only, the staircase climbs without
/// $\lambda_{\min}$ (one factorization per level, no bisection, no Lanczos) from a perturbation
/// of the saddle, and each level's certificate is still decided; the full verification
/// estimates $\lambda_{\min}$ at every level and escapes along its eigenvector. Both end at a
/// rank above 1.
#[test]
fn deciding_only_climbs_without_the_eigenvector() {
    let g = corrupted(400, 4);
    let climbing = Options {
        max_rank: 3,
        ..Options::default()
    };
    let (full, lean) = full_and_lean(&g, &climbing);
    assert!(lean.rank > 1 && full.rank > 1, "ranks {} and {}", lean.rank, full.rank);
    assert_eq!(lean.verify_factorizations, lean.levels.len(), "one factorization per level");
    assert!(full.levels.iter().all(|l| l.lambda_min.is_finite()), "the full verification estimates lambda_min at every level");
    assert!(lean.levels.iter().all(|l| l.lambda_min.is_nan()));
    // A level whose certificate held ends the climb.
    assert!(lean.levels[..lean.levels.len() - 1].iter().all(|l| !l.psd));
}

/// Leaving measurements out of the preconditioner changes the work, not the problem: the same
/// certified objective (to the solver's tolerance), other tCG counts. A set that would
/// disconnect the poses is ignored.
#[test]
fn a_lighter_preconditioner_changes_only_the_work() {
    let g = corrupted(600, 5);
    let full = cplsync::solve(&g, &Options::default()).unwrap().report;
    let ids = g.ids();
    let loop_closures: HashSet<(u64, u64)> = g
        .edges()
        .iter()
        .filter(|e| !g.is_odometry(e))
        .map(|e| (ids[e.i].min(ids[e.j]), ids[e.i].max(ids[e.j])))
        .collect();
    let lighter = Options {
        preconditioner_omits: Some(Arc::new(loop_closures)),
        ..Options::default()
    };
    let light = cplsync::solve(&g, &lighter).unwrap().report;
    assert_eq!(light.certified, full.certified);
    assert!(
        relative(light.objective, full.objective) < 1e-6,
        "{} vs {}",
        light.objective,
        full.objective
    );
    assert_ne!(
        light.inner_iterations, full.inner_iterations,
        "the preconditioner was not changed"
    );
    assert!(
        light.factor_nnz < full.factor_nnz,
        "the odometry's preconditioner is sparser"
    );
    // Every edge of pose 0 left out: the rest is disconnected, the preconditioner stays whole.
    let first = g.ids()[0];
    let cut: HashSet<(u64, u64)> = g
        .edges()
        .iter()
        .filter(|e| e.i == 0 || e.j == 0)
        .map(|e| (first.min(ids[e.i + e.j]), first.max(ids[e.i + e.j])))
        .collect();
    let cut = cplsync::solve(
        &g,
        &Options {
            preconditioner_omits: Some(Arc::new(cut)),
            ..Options::default()
        },
    )
    .unwrap()
    .report;
    assert_eq!(
        (cut.inner_iterations, cut.factor_nnz),
        (full.inner_iterations, full.factor_nnz)
    );
}

/// Solves inside one pool give bitwise the answers of solves that start their own pool of the
/// same size.
#[test]
fn solves_share_one_thread_pool() {
    let g = city(500, 6);
    let options = Options {
        threads: Some(2),
        ..Options::default()
    };
    let alone = cplsync::solve(&g, &options).unwrap();
    let shared = cplsync::solver::with_threads(cplsync::solver::effective_threads(Some(2)), || {
        let a = cplsync::solve(&g, &options)?;
        let b = cplsync::solve(&g, &options)?;
        Ok((a, b))
    })
    .unwrap();
    for s in [&shared.0, &shared.1] {
        assert_eq!(
            s.report.objective.to_bits(),
            alone.report.objective.to_bits()
        );
        assert_eq!(s.report.threads, alone.report.threads);
    }
}
