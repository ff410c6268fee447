//! Graduated non-convexity for truncated least squares: the weight update and the schedule of
//! Yang, Antonante, Tzoumas, Carlone, "Graduated non-convexity for robust spatial perception:
//! from non-minimal solvers to global outlier rejection", RA-L 2020 (Section V-B and
//! Algorithm 1, the TLS surrogate), exactly as published.
//!
//! # Truncated least squares
//! $$\min_p \sum_e \min(r_e^2(p), \bar c^2)$$
//! with $r_e^2$ the whitened residual ([`super::residual`]). GNC replaces $\min(r^2, \bar c^2)$ by
//! the surrogate $\rho_\mu$, which is convex for $\mu \to 0$ and the TLS cost for $\mu \to \infty$.
//! Its Black-Rangarajan duality turns each surrogate problem into weighted least squares
//! $\min_p \sum_e w_e r_e^2(p)$, with the weights of [`tls_weight`] at the current residuals.
//!
//! # The schedule
//! Start with $w = \mathbf 1$ (plain least squares), then $\mu_0 = \bar c^2/(2r_{\max}^2 - \bar c^2)$ for the
//! largest residual $r_{\max}$ of that solution ([`initial_mu`]), and after every weight update
//! $\mu \leftarrow 1.4\,\mu$ ([`MU_FACTOR`]). GNC stops when every weight is within
//! [`WEIGHT_TOLERANCE`] of 1 or exactly 0 ([`binary`]); the weighted problem is then least squares on
//! the accepted edges. A robust solve also stops it as soon as the weights are [`settled`]
//! (every edge rejected or below the acceptance threshold), which at a calibrated threshold
//! below the acceptance one saves the slow last part of the schedule.

/// The factor of the schedule $\mu \leftarrow 1.4\mu$ (the paper's value, also GTSAM's default).
pub const MU_FACTOR: f64 = 1.4;

/// Weights within this distance of 1 count as 1 (GTSAM's `weightsTol` default). Rejection needs
/// an exact 0 ([`tls_weight`] is exactly 0 for $r^2 \ge \frac{\mu+1}{\mu}\bar c^2$): at the small
/// $\mu$ of the schedule's start every weight is tiny, and a tolerance near 0 would count the
/// whole graph as rejected.
pub const WEIGHT_TOLERANCE: f64 = 1e-4;

/// The TLS weight of a residual $r^2$ at $\mu$ (threshold $\bar c^2$):
/// $$w = \begin{cases} 1 & r^2 \le \frac{\mu}{\mu+1}\bar c^2 \\
///   \frac{\bar c}{r}\sqrt{\mu(\mu+1)} - \mu & \frac{\mu}{\mu+1}\bar c^2 < r^2 < \frac{\mu+1}{\mu}\bar c^2 \\
///   0 & r^2 \ge \frac{\mu+1}{\mu}\bar c^2 \end{cases}$$
/// (continuous: the middle expression is 1 and 0 at the two ends).
pub fn tls_weight(r2: f64, mu: f64, c2: f64) -> f64 {
    if r2 <= mu / (mu + 1.0) * c2 {
        1.0
    } else if r2 >= (mu + 1.0) / mu * c2 {
        0.0
    } else {
        ((c2 / r2).sqrt() * (mu * (mu + 1.0)).sqrt() - mu).clamp(0.0, 1.0)
    }
}

/// $\mu_0 = \bar c^2/(2r_{\max}^2 - \bar c^2)$, or `None` when $r_{\max}^2 \le \bar c^2$ (every residual
/// below the threshold: nothing to reject, least squares is the TLS optimum's candidate).
pub fn initial_mu(r2_max: f64, c2: f64) -> Option<f64> {
    (r2_max > c2).then(|| c2 / (2.0 * r2_max - c2))
}

/// Whether every weight is 0 or within [`WEIGHT_TOLERANCE`] of 1.
pub fn binary(weights: &[f64]) -> bool {
    weights.iter().all(|&w| w == 0.0 || w >= 1.0 - WEIGHT_TOLERANCE)
}

/// Whether the weights are *settled* against an acceptance threshold $\bar a^2$: every edge not
/// known to be an inlier either has weight 0 or a residual
/// $r_e^2 \le \bar a^2$. Then accepting exactly the edges with $r_e^2 \le \bar a^2$ is consistent
/// at the current poses (every rejected edge is above the threshold, every accepted one below):
/// the point further GNC steps would round to, unless the poses still move. A robust solve stops
/// GNC there ([`crate::objective::tls`]); with $\bar a^2 = \bar c^2$ it is reached no later than
/// [`binary`] weights whose accepted residuals are below $\bar c^2$.
pub fn settled(weights: &[f64], r2: &[f64], known: &[bool], acceptance: f64) -> bool {
    weights.iter().zip(r2.iter().zip(known)).all(|(&w, (&r, &k))| k || w == 0.0 || r <= acceptance)
}

/// The TLS objective $\sum_e \min(r_e^2, \bar c^2)$ over the edges not known to be inliers, plus
/// $r_e^2$ of the known ones (which are never truncated).
pub fn tls_objective(r2: &[f64], known: &[bool], c2: f64) -> f64 {
    r2.iter().zip(known).map(|(&r, &k)| if k { r } else { r.min(c2) }).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_follow_the_formula_and_are_continuous() {
        let c2 = 4.0;
        for mu in [1e-3, 0.1, 1.0, 10.0, 1e3] {
            let (lo, hi) = (mu / (mu + 1.0) * c2, (mu + 1.0) / mu * c2);
            assert_eq!(tls_weight(0.0, mu, c2), 1.0);
            assert_eq!(tls_weight(lo, mu, c2), 1.0);
            assert_eq!(tls_weight(hi, mu, c2), 0.0);
            assert!((tls_weight(lo * (1.0 + 1e-12), mu, c2) - 1.0).abs() < 1e-6);
            assert!(tls_weight(hi * (1.0 - 1e-12), mu, c2) < 1e-6);
            let mid = 0.5 * (lo + hi);
            let w = 2.0 / mid.sqrt() * (mu * (mu + 1.0)).sqrt() - mu;
            assert!((tls_weight(mid, mu, c2) - w).abs() < 1e-15);
            // Non-increasing in the residual.
            let mut last = 1.0;
            for k in 0..200 {
                let w = tls_weight(k as f64 * hi / 150.0, mu, c2);
                assert!(w <= last + 1e-15);
                last = w;
            }
        }
    }

    #[test]
    fn settled_weights() {
        let known = [false, false, true];
        // Rejected above, accepted below, known ignored: settled.
        assert!(settled(&[0.0, 0.3, 0.2], &[50.0, 2.0, 99.0], &known, 3.0));
        // A fractional weight above the acceptance threshold: not yet.
        assert!(!settled(&[0.1, 0.3, 1.0], &[50.0, 2.0, 0.0], &known, 3.0));
        assert!(!settled(&[1e-9, 0.3, 1.0], &[50.0, 2.0, 0.0], &known, 3.0));
        assert!(!settled(&[0.0, 0.3, 1.0], &[50.0, 4.0, 0.0], &known, 3.0));
    }

    #[test]
    fn initial_mu_puts_the_largest_residual_inside_the_band() {
        let c2 = 11.3;
        let mu = initial_mu(500.0, c2).unwrap();
        assert_eq!(mu, c2 / (1000.0 - c2));
        // (mu + 1) / mu * c2 = 2 r_max^2: the largest residual keeps a positive weight.
        assert!(((mu + 1.0) / mu * c2 - 1000.0).abs() < 1e-9);
        assert!(tls_weight(500.0, mu, c2) > 0.0);
        assert_eq!(initial_mu(c2, c2), None);
    }

    /// The two-edge problem: a scalar $p$ measured as 0 by two edges and as $d$ by a third with
    /// unit weights, $r_1 = r_2 = p$, $r_3 = p - d$. Weighted least squares gives
    /// $p = w_3 d/(2 + w_3)$; GNC's iterations follow the formulas above step by step, and the
    /// outlier's weight reaches 0 while the inliers keep 1.
    #[test]
    fn gnc_on_a_scalar_problem_rejects_the_outlier() {
        let (c2, d) = (1.0, 10.0);
        let known = [false; 3];
        let mut w = [1.0; 3];
        let mut p = w[2] * d / (w[0] + w[1] + w[2]);
        let r2 = |p: f64| [p * p, p * p, (p - d) * (p - d)];
        let mut mu = initial_mu(r2(p).iter().cloned().fold(0.0, f64::max), c2).unwrap();
        let mut steps = 0;
        while !binary(&w) || steps == 0 {
            let r = r2(p);
            for k in 0..3 {
                w[k] = tls_weight(r[k], mu, c2);
            }
            p = w[2] * d / (w[0] + w[1] + w[2]);
            mu *= MU_FACTOR;
            steps += 1;
            assert!(steps < 100);
        }
        assert_eq!(w, [1.0, 1.0, 0.0]);
        assert_eq!(p, 0.0);
        assert_eq!(tls_objective(&r2(p), &known, c2), c2);
        assert_eq!(tls_objective(&r2(p), &[false, false, true], c2), d * d);
    }
}
