//! The City simulator's anisotropic, correlated Gaussian noise (`CityNoise::Gaussian`): the
//! paper's noise is unchanged bitwise, the information is the inverse covariance, g2o's errors
//! at the true poses are exactly the drawn noise and follow the covariance, and bad options are
//! rejected.

mod common;

use common::checksum;
use cplsync::model::chi2::{information_matrix, residual};
use cplsync::simulate::{
    gaussian_noise_covariance, kappa_from_angular_rmse, measurement_with_g2o_error, simulate_city,
    simulate_city_with_noise, CityNoise, CityOptions, Simulation,
};
use cplsync::{Edge, Error, Pose};
use rand::{Rng, SeedableRng};

fn small_default() -> CityOptions {
    CityOptions { poses: 500, seed: 3, ..Default::default() }
}

fn small_custom() -> CityOptions {
    CityOptions { grid: 10, poses: 400, loop_probability: 0.3, tau: 25.0, kappa: kappa_from_angular_rmse(0.5), seed: 11 }
}

/// The checksums were computed with the simulator before the Gaussian noise existed (commit
/// 89bbded): the paper's noise must keep producing these graphs bit for bit.
#[test]
fn paper_noise_graphs_are_bitwise_those_of_before() {
    for (opts, m, sum) in [(small_default(), 546, 0xf975_531a_4fbb_dcc3u64), (small_custom(), 699, 0x1e5c_3185_eb2f_d8bd)] {
        let old = simulate_city(&opts).unwrap();
        assert_eq!((old.graph.m(), checksum(&old)), (m, sum), "simulate_city changed for {opts:?}");
        let paper = simulate_city_with_noise(&opts, CityNoise::Paper).unwrap();
        assert_eq!(checksum(&paper), sum);
        // The command line's defaults (anisotropy 1, correlation 0) are the paper's noise.
        assert_eq!(CityNoise::from_anisotropy(1.0, 0.0), CityNoise::Paper);
        assert_eq!(CityNoise::default(), CityNoise::Paper);
    }
    assert_eq!(
        CityNoise::from_anisotropy(1.0, 0.5),
        CityNoise::Gaussian { anisotropy: 1.0, correlation: 0.5 }
    );
}

fn matmul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

#[test]
fn information_is_the_inverse_covariance() {
    let opts = CityOptions { poses: 200, seed: 1, ..Default::default() };
    for (a, r) in [(1.0, 0.0), (10.0, 0.5), (100.0, -0.9), (0.25, 0.3), (2.0, 0.999)] {
        let sigma = gaussian_noise_covariance(opts.tau, opts.kappa, a, r).unwrap();
        // The variances as documented: geometric mean 1/tau, ratio A, angle from kappa.
        assert!((sigma[0][0] * sigma[1][1] * opts.tau * opts.tau - 1.0).abs() < 1e-12);
        assert!((sigma[0][0] / sigma[1][1] / a - 1.0).abs() < 1e-12);
        let rmse = cplsync::simulate::angular_rmse(opts.kappa);
        assert!((sigma[2][2] / (rmse * rmse) - 1.0).abs() < 1e-12);
        assert!((sigma[1][2] / (sigma[1][1] * sigma[2][2]).sqrt() - r).abs() < 1e-12);
        let sim = simulate_city_with_noise(&opts, CityNoise::Gaussian { anisotropy: a, correlation: r }).unwrap();
        for e in sim.graph.edges() {
            assert_eq!(e.information, sim.graph.edges()[0].information, "one information for every edge");
        }
        let info = information_matrix(&sim.graph.edges()[0]);
        assert_eq!(info[0][1], 0.0);
        assert_eq!(info[0][2], 0.0);
        assert!(r == 0.0 || info[1][2].signum() == -r.signum(), "I23 has the sign of -R");
        for (p, q) in [(matmul(&info, &sigma), "I Sigma"), (matmul(&sigma, &info), "Sigma I")] {
            for i in 0..3 {
                for j in 0..3 {
                    let want = if i == j { 1.0 } else { 0.0 };
                    assert!((p[i][j] - want).abs() < 1e-9, "{q} at A {a} R {r}: [{i}][{j}] = {}", p[i][j]);
                }
            }
        }
    }
}

fn edge_of(dx: f64, dy: f64, dtheta: f64) -> Edge {
    Edge { i: 0, j: 1, dx, dy, dtheta, information: [1.0, 0.0, 0.0, 1.0, 0.0, 1.0], kappa: 2.0, tau: 1.0 }
}

#[test]
fn the_g2o_error_at_the_true_poses_is_the_drawn_noise() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let pi = std::f64::consts::PI;
    for k in 0..10_000 {
        let mut pose = || Pose { x: rng.gen_range(-50.0..50.0), y: rng.gen_range(-50.0..50.0), theta: rng.gen_range(-pi..pi) };
        let (a, b) = (pose(), pose());
        // Small and large noise, and angles near the wrap.
        let scale: f64 = if k % 2 == 0 { 0.1 } else { 3.0 };
        let mut n = [rng.gen_range(-scale..scale), rng.gen_range(-scale..scale), rng.gen_range(-pi..pi) * scale.min(1.0)];
        if k % 7 == 0 {
            n[2] = pi - 1e-9;
        }
        let (dx, dy, dtheta) = measurement_with_g2o_error(a, b, n);
        assert!(dtheta > -pi && dtheta <= pi);
        let e = residual(&edge_of(dx, dy, dtheta), &a, &b);
        for c in 0..3 {
            assert!((e[c] - n[c]).abs() < 1e-11, "{a:?} {b:?} n {n:?}: e {e:?}");
        }
    }
    // No noise: the exact relative pose, so a zero error.
    let (a, b) = (Pose { x: 1.0, y: 2.0, theta: 3.0 }, Pose { x: -1.0, y: 0.5, theta: -3.0 });
    let (dx, dy, dtheta) = measurement_with_g2o_error(a, b, [0.0; 3]);
    let e = residual(&edge_of(dx, dy, dtheta), &a, &b);
    assert!(e.iter().all(|v| v.abs() < 1e-14), "{e:?}");
}

/// Mean and covariance of g2o's errors at the true poses over every edge.
fn error_moments(sim: &Simulation) -> ([f64; 3], [[f64; 3]; 3], usize) {
    let errors: Vec<[f64; 3]> =
        sim.graph.edges().iter().map(|e| residual(e, &sim.truth[e.i], &sim.truth[e.j])).collect();
    let m = errors.len() as f64;
    let mut mean = [0.0; 3];
    for e in &errors {
        for c in 0..3 {
            mean[c] += e[c] / m;
        }
    }
    let mut cov = [[0.0; 3]; 3];
    for e in &errors {
        for i in 0..3 {
            for j in 0..3 {
                cov[i][j] += (e[i] - mean[i]) * (e[j] - mean[j]) / (m - 1.0);
            }
        }
    }
    (mean, cov, errors.len())
}

#[test]
fn errors_at_the_truth_follow_the_covariance() {
    // About 21000 edges.
    let opts = CityOptions { poses: 20_000, grid: 60, seed: 8, ..Default::default() };
    for (a, r) in [(10.0, 0.5), (30.0, -0.6), (1.0, 0.0)] {
        let sim = simulate_city_with_noise(&opts, CityNoise::Gaussian { anisotropy: a, correlation: r }).unwrap();
        let sigma = gaussian_noise_covariance(opts.tau, opts.kappa, a, r).unwrap();
        let (mean, cov, m) = error_moments(&sim);
        assert!(m > 20_000, "{m} edges");
        let sqrt_m = (m as f64).sqrt();
        for c in 0..3 {
            // Means: 5 standard errors.
            assert!(mean[c].abs() < 5.0 * (sigma[c][c] / m as f64).sqrt(), "A {a} R {r}: mean[{c}] = {}", mean[c]);
            // Variances: the standard error of a normal sample variance is sqrt(2/m); 5 of them.
            assert!((cov[c][c] / sigma[c][c] - 1.0).abs() < 5.0 * (2.0f64).sqrt() / sqrt_m, "A {a} R {r}: var[{c}] {} vs {}", cov[c][c], sigma[c][c]);
        }
        let corr = |i: usize, j: usize| cov[i][j] / (cov[i][i] * cov[j][j]).sqrt();
        // Correlations: standard error (1 - rho^2) / sqrt(m); 5 of them.
        assert!((corr(1, 2) - r).abs() < 5.0 * (1.0 - r * r) / sqrt_m, "A {a} R {r}: corr(e_y, e_theta) = {}", corr(1, 2));
        assert!(corr(0, 1).abs() < 5.0 / sqrt_m && corr(0, 2).abs() < 5.0 / sqrt_m, "A {a} R {r}: e_x correlated");
        if r != 0.0 {
            assert_eq!(corr(1, 2).signum(), r.signum(), "the correlation's sign");
        }
        // The forward axis is A times noisier than the lateral one.
        assert!((cov[0][0] / cov[1][1] / a - 1.0).abs() < 0.05, "A {a}: ratio {}", cov[0][0] / cov[1][1]);
    }
}

#[test]
fn one_seed_gives_one_path_whatever_the_noise() {
    let opts = CityOptions { poses: 800, seed: 5, ..Default::default() };
    let a = simulate_city_with_noise(&opts, CityNoise::Gaussian { anisotropy: 2.0, correlation: 0.0 }).unwrap();
    let b = simulate_city_with_noise(&opts, CityNoise::Gaussian { anisotropy: 50.0, correlation: 0.7 }).unwrap();
    let c = simulate_city_with_noise(&opts, CityNoise::Gaussian { anisotropy: 2.0, correlation: 0.0 }).unwrap();
    assert_eq!(checksum(&a), checksum(&c), "deterministic");
    assert_eq!(a.truth, b.truth);
    let pairs = |s: &Simulation| s.graph.edges().iter().map(|e| (e.i, e.j)).collect::<Vec<_>>();
    assert_eq!(pairs(&a), pairs(&b), "same loop closures");
    assert_ne!(a.graph.edges()[0].dx, b.graph.edges()[0].dx);
    a.graph.validate().unwrap();
    b.graph.validate().unwrap();
    // The paper's noise draws differently, but walks the same path.
    assert_eq!(simulate_city(&opts).unwrap().truth, a.truth);
}

#[test]
fn bad_noise_options_are_rejected() {
    let opts = CityOptions { poses: 100, ..Default::default() };
    let cases = [
        (0.0, 0.0, "anisotropy"),
        (-2.0, 0.0, "anisotropy"),
        (f64::NAN, 0.0, "anisotropy"),
        (f64::INFINITY, 0.0, "anisotropy"),
        (2.0, 1.0, "correlation"),
        (2.0, -1.0, "correlation"),
        (2.0, 1.5, "correlation"),
        (2.0, f64::NAN, "correlation"),
        (2.0, f64::NEG_INFINITY, "correlation"),
    ];
    for (a, r, word) in cases {
        match simulate_city_with_noise(&opts, CityNoise::Gaussian { anisotropy: a, correlation: r }) {
            Err(Error::InvalidOptions(m)) => assert!(m.contains(word), "A {a} R {r}: {m}"),
            Err(e) => panic!("A {a} R {r}: expected invalid options, got {e}"),
            Ok(_) => panic!("A {a} R {r}: accepted"),
        }
        assert!(matches!(gaussian_noise_covariance(opts.tau, opts.kappa, a, r), Err(Error::InvalidOptions(_))));
    }
    // |R| one ulp below 1: Sigma^-1 is at the edge of positive definiteness; accepted or
    // rejected as invalid options, never a panic or another error.
    let r = 1.0 - f64::EPSILON / 2.0;
    assert!(r < 1.0);
    match simulate_city_with_noise(&opts, CityNoise::Gaussian { anisotropy: 1.0, correlation: r }) {
        Ok(sim) => sim.graph.validate().unwrap(),
        Err(Error::InvalidOptions(_)) => {}
        Err(e) => panic!("{e}"),
    }
    // The City's own checks still come first.
    let bad = CityOptions { tau: -1.0, ..opts.clone() };
    assert!(matches!(simulate_city_with_noise(&bad, CityNoise::Gaussian { anisotropy: 2.0, correlation: 0.1 }), Err(Error::InvalidOptions(_))));
    // Extreme but valid values work.
    for (a, r) in [(1e-6, 0.0), (1e6, 0.99), (3.0, -0.999_999)] {
        let sim = simulate_city_with_noise(&opts, CityNoise::Gaussian { anisotropy: a, correlation: r }).unwrap();
        sim.graph.validate().unwrap();
    }
}
