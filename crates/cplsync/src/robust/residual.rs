//! Each measurement's residual in its own whitened units, and the inlier threshold.
//!
//! # The whitened residual
//! Edge $e = (i, j)$ contributes to the papers' objective (module [`crate::model::graph`])
//! $$r_e^2 = \kappa_e|x_i\tilde x_{ij} - x_j|^2 + \tau_e|\rho_j - \rho_i - x_i\tilde\rho_{ij}|^2 .$$
//! In the papers' noise model (Eq. 10: rotation noise von Mises with concentration $\kappa_e$,
//! translation noise complex normal with precision $\tau_e$, i.e. each axis variance $1/\tau_e$),
//! at the true poses $\tau_e|\epsilon|^2 \sim \chi^2_2$ exactly and
//! $\kappa_e|e^{\mathrm i\phi} - 1|^2 = 4\kappa_e\sin^2(\phi/2) \approx \kappa_e\phi^2 \sim \chi^2_1$
//! for large $\kappa_e$. So an inlier's $r_e^2$ is (approximately) $\chi^2_3$, whatever the graph
//! and its units, and one threshold on $r_e^2$ serves every graph.
//!
//! # The threshold
//! The default $\bar c^2$ is the $\chi^2_3$ quantile at probability [`DEFAULT_INLIER_PROBABILITY`]
//! (0.99: $\bar c^2 = 11.3449$): an inlier drawn from the model exceeds it with probability 1 %.
//! (A file whose information follows g2o's convention, $I_{33}$ the inverse angle variance,
//! has $\kappa_e = 2I_{33}$ twice the angle's precision: its inliers' rotation terms are
//! $2\chi^2_1$, and a few more of them cross the threshold.)

use crate::model::graph::{Pose, PoseGraph};

/// The default probability whose $\chi^2_3$ quantile is the inlier threshold $\bar c^2$.
pub const DEFAULT_INLIER_PROBABILITY: f64 = 0.99;

/// $r_e^2$ of every edge at `poses` (by internal index), module documentation.
///
/// # Panics
/// When `poses` has fewer entries than `graph` has poses (a caller's error, as an index out of
/// range).
pub fn residuals(graph: &PoseGraph, poses: &[Pose]) -> Vec<f64> {
    let rotation: Vec<_> = poses.iter().map(|p| p.rotation()).collect();
    graph
        .edges()
        .iter()
        .map(|e| {
            let (xi, xj) = (rotation[e.i], rotation[e.j]);
            let rot = (xi * e.rotation() - xj).norm_sqr();
            let tr = (poses[e.j].translation() - poses[e.i].translation() - xi * e.translation()).norm_sqr();
            e.kappa * rot + e.tau * tr
        })
        .collect()
}

/// The cumulative distribution function of $\chi^2_3$ at $x \ge 0$: the regularized lower
/// incomplete gamma function $P(\tfrac32, \tfrac x2)$ by its power series
/// $P(a, z) = \frac{z^a e^{-z}}{\Gamma(a + 1)}\sum_{k\ge0}\frac{z^k}{(a+1)\cdots(a+k)}$,
/// which converges for every $z$ (used here for $z \le 200$, where it needs under 600 terms).
pub fn chi2_3_cdf(x: f64) -> f64 {
    if x.is_nan() || x <= 0.0 {
        return 0.0;
    }
    let (a, z) = (1.5, 0.5 * x);
    if z > 200.0 {
        return 1.0;
    }
    // Gamma(5/2) = 3 sqrt(pi) / 4.
    let gamma_a1 = 0.75 * std::f64::consts::PI.sqrt();
    let (mut term, mut sum, mut k) = (1.0f64, 1.0f64, 1.0f64);
    while term > 1e-17 * sum {
        term *= z / (a + k);
        sum += term;
        k += 1.0;
    }
    (z.powf(a) * (-z).exp() / gamma_a1 * sum).min(1.0)
}

/// The $\chi^2_3$ quantile: the $x$ with [`chi2_3_cdf`]$(x) = p$, by bisection to double
/// precision; `None` unless $0 < p < 1$.
pub fn chi2_3_quantile(p: f64) -> Option<f64> {
    if !(p > 0.0 && p < 1.0) {
        return None;
    }
    let (mut lo, mut hi) = (0.0f64, 400.0f64);
    if chi2_3_cdf(hi) < p {
        return Some(hi);
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi2_3_cdf(mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 4.0 * f64::EPSILON * hi {
            break;
        }
    }
    Some(0.5 * (lo + hi))
}

/// The default inlier threshold $\bar c^2$ ([`chi2_3_quantile`] of [`DEFAULT_INLIER_PROBABILITY`]).
pub fn default_threshold() -> f64 {
    chi2_3_quantile(DEFAULT_INLIER_PROBABILITY).unwrap_or(11.344866730144373)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// $F_3(x) = \operatorname{erf}(\sqrt{x/2}) - \sqrt{2x/\pi}\,e^{-x/2}$ at points where the
    /// tables give it: the quantiles 0.95 (7.814728), 0.99 (11.344867), 0.999 (16.266236).
    #[test]
    fn quantiles_match_the_tables() {
        for (p, x) in [(0.5, 2.365973884375338), (0.95, 7.814727903251178), (0.99, 11.344866730144373), (0.999, 16.26623619623813)] {
            let q = chi2_3_quantile(p).unwrap();
            assert!((q - x).abs() < 1e-9 * x, "p = {p}: {q} against {x}");
            assert!((chi2_3_cdf(x) - p).abs() < 1e-12);
        }
        assert_eq!(chi2_3_quantile(1.0), None);
        assert_eq!(chi2_3_quantile(0.0), None);
        assert_eq!(chi2_3_quantile(f64::NAN), None);
    }

    #[test]
    fn residuals_sum_to_the_objective() {
        let mut g = PoseGraph::new("t");
        g.add_edge(0, 1, 1.0, 0.5, 0.3, crate::Weights::KappaTau { kappa: 4.0, tau: 9.0 }).unwrap();
        g.add_edge(1, 2, -1.0, 0.2, -0.1, crate::Weights::KappaTau { kappa: 2.0, tau: 3.0 }).unwrap();
        let poses = [Pose { x: 0.1, y: -0.2, theta: 0.4 }, Pose { x: 1.0, y: 0.3, theta: 0.1 }, Pose { x: 0.5, y: 1.0, theta: -0.7 }];
        let r = residuals(&g, &poses);
        let rho: Vec<_> = poses.iter().map(|p| p.translation()).collect();
        let x: Vec<_> = poses.iter().map(|p| p.rotation()).collect();
        let f = crate::relaxation::rounding::objective(&g, &rho, &x);
        assert!((r.iter().sum::<f64>() - f).abs() < 1e-12 * f);
        // By hand, edge 0: 4 * |e^{i 0.7} - e^{i 0.1}|^2 + 9 * |(0.9, 0.5) - R(0.4)(1, 0.5)|^2.
        let rot = 4.0 * (4.0 * (0.3f64).sin().powi(2));
        let (c, s) = (0.4f64.cos(), 0.4f64.sin());
        let (ex, ey) = (0.9 - (c - 0.5 * s), 0.5 - (s + 0.5 * c));
        assert!((r[0] - (rot + 9.0 * (ex * ex + ey * ey))).abs() < 1e-12);
    }
}
