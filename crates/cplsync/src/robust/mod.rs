//! Robust estimation against wrong loop closures: the truncated-least-squares (TLS) cost, its
//! options and report. The algorithm, graduated non-convexity with every weighted step solved
//! by the certified solver, is [`crate::objective::tls`] (one stage up: it calls the solver).
//!
//! | module | what |
//! |---|---|
//! | [`residual`] | each edge's whitened residual $r_e^2$, the $\chi^2_3$ inlier threshold |
//! | [`gnc`] | the TLS weight update and the $\mu$ schedule of Yang et al. (RA-L 2020) |
//! | [`innovation`] | the predicted cost of adding an edge to a least-squares optimum |

pub mod gnc;
pub mod innovation;
pub mod residual;

use crate::error::{Error, Result};
use crate::model::graph::PoseGraph;

/// The robust cost [`crate::solve`] minimizes. Default [`Robust::None`] (least squares).
#[derive(Clone, Debug, Default, PartialEq)]
pub enum Robust {
    /// Least squares: every measurement is trusted.
    #[default]
    None,
    /// Truncated least squares by GNC ([`crate::objective::tls::solve_tls`]).
    Tls(TlsOptions),
}

/// Which edges are known to be inliers (weight 1 throughout, never truncated).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum KnownInliers {
    /// Edges between consecutive ids ($|id_j - id_i| = 1$): the odometry. Default.
    #[default]
    Odometry,
    /// None: every edge may be rejected.
    None,
    /// These edge indices (0-based, the graph's edge order).
    Edges(Vec<usize>),
}

/// Options of the truncated-least-squares solve.
#[derive(Clone, Debug, PartialEq)]
pub struct TlsOptions {
    /// The threshold $\bar c^2$ on the whitened residual $r_e^2$ (module [`residual`]).
    /// Default [`residual::default_threshold`]: the $\chi^2_3$ quantile at 0.99, 11.3449.
    pub threshold: f64,
    /// Edges that are never rejected. Default [`KnownInliers::Odometry`].
    pub known_inliers: KnownInliers,
    /// At most this many weighted solves after the first (plain) one; then edges with weight
    /// at least 1/2 are accepted. Default 100 (GTSAM's `maxIterations`).
    pub max_iterations: usize,
    /// Edges whose GNC weight is at most this leave the step's weighted problem (counted as 0
    /// there). Default $10^{-9}$.
    pub weight_floor: f64,
    /// A second, strict start at the threshold scaled to the noise of the accepted loop
    /// closures (module documentation of [`crate::objective::tls`]). Default `true`.
    pub calibrate: bool,
    /// A speed knob: once a GNC step's staircase climbed and still was not certified, the later
    /// steps of its pass stay at the first rank. The weighted problems of a pass that still
    /// carries outliers are often not tight at any rank, and each failed climb costs a rank-2
    /// solve (city10000 with random outliers at rate 0.2: 282 s climbing, 499 s along
    /// $\lambda_{\min}$'s eigenvector (session 15), 140 s latched (session 14); GNC's steps climb from a
    /// perturbation instead, without $\lambda_{\min}$). But climbing moves a step's poses off a
    /// rank-1 point that is not its problem's optimum, and GNC's path with them: M3500 with
    /// random outliers at rate 0.5, 10 seeds, latched: three answers with 22-24 inliers
    /// rejected and the map 103-359 times its clean optimum (TLS objectives 1.6 % above the
    /// truth's: search failures), in half the time; climbing: none. Default `false`.
    pub latch_climbing: bool,
}

impl Default for TlsOptions {
    fn default() -> Self {
        TlsOptions {
            threshold: residual::default_threshold(),
            known_inliers: KnownInliers::Odometry,
            max_iterations: 100,
            weight_floor: 1e-9,
            calibrate: true,
            latch_climbing: false,
        }
    }
}

impl TlsOptions {
    /// Checks the options against `graph` (edge indices in range).
    ///
    /// # Errors
    /// [`Error::InvalidOptions`] for a threshold or floor that is not finite and positive, a
    /// floor not below 1, zero iterations, or a known-inlier index out of range.
    pub fn check(&self, graph: &PoseGraph) -> Result<()> {
        if !(self.threshold.is_finite() && self.threshold > 0.0) {
            return Err(Error::InvalidOptions(format!("the inlier threshold must be finite and positive (got {})", self.threshold)));
        }
        if !(self.weight_floor > 0.0 && self.weight_floor < 1.0) {
            return Err(Error::InvalidOptions(format!("weight_floor must be in (0, 1) (got {})", self.weight_floor)));
        }
        if self.max_iterations == 0 {
            return Err(Error::InvalidOptions("the GNC iteration limit must be positive".into()));
        }
        if let KnownInliers::Edges(list) = &self.known_inliers {
            if let Some(&k) = list.iter().find(|&&k| k >= graph.m()) {
                return Err(Error::InvalidOptions(format!("known inlier edge {k} out of range (the graph has {} edges)", graph.m())));
            }
        }
        Ok(())
    }

    /// Per edge, whether it is a known inlier.
    pub fn known(&self, graph: &PoseGraph) -> Vec<bool> {
        match &self.known_inliers {
            KnownInliers::Odometry => graph.odometry(),
            KnownInliers::None => vec![false; graph.m()],
            KnownInliers::Edges(list) => {
                let mut known = vec![false; graph.m()];
                for &k in list {
                    known[k] = true;
                }
                known
            }
        }
    }
}

/// One weighted least-squares solve of GNC.
#[derive(Clone, Debug, serde::Serialize)]
pub struct GncStep {
    /// The $\mu$ of the weights solved for (0 for the first, plain, solve).
    pub mu: f64,
    /// Edges with weight 1 (within [`gnc::WEIGHT_TOLERANCE`]).
    pub accepted: usize,
    /// Edges with a fractional weight.
    pub fractional: usize,
    /// Edges with weight 0.
    pub rejected: usize,
    /// The weighted problem's certified optimum (its objective).
    pub objective: f64,
    /// Whether the weighted problem's optimum was certified.
    pub certified: bool,
    /// The TLS objective at the step's poses.
    pub tls_objective: f64,
    /// Staircase rank and Riemannian trust-region iterations of the solve.
    pub rank: usize,
    /// Trust-region iterations of the solve.
    pub iterations: usize,
    /// Seconds of the solve.
    pub seconds: f64,
}

/// What a robust solve adds to [`crate::Report`].
#[derive(Clone, Debug, serde::Serialize)]
pub struct RobustReport {
    /// `"tls"`.
    pub kind: &'static str,
    /// The threshold $\bar c^2$ on $r_e^2$ as given ([`TlsOptions::threshold`]).
    pub threshold: f64,
    /// The noise scale $s$ of the strict start when its answer was kept, else 1
    /// (module documentation of [`crate::objective::tls`]).
    pub noise_scale: f64,
    /// The threshold of the GNC pass whose answer was kept: $s\bar c^2$.
    pub detection_threshold: f64,
    /// The threshold of the final acceptance, the local search and the reported TLS objective:
    /// $\bar c^2$.
    pub acceptance_threshold: f64,
    /// Per edge: used in the final least-squares problem.
    pub inlier: Vec<bool>,
    /// Per edge: the final GNC weight in $[0, 1]$ (1 for known inliers; 1 for an edge the
    /// local search re-admitted, 0 for one the swap search rejected: at least 1/2 exactly for
    /// the edges in `inlier`).
    pub weights: Vec<f64>,
    /// Edges known to be inliers.
    pub known_inliers: usize,
    /// Edges accepted (in the final problem) and rejected.
    pub accepted: usize,
    /// Edges rejected.
    pub rejected: usize,
    /// Edges kept only to keep the graph connected (module documentation).
    pub reconnected: Vec<usize>,
    /// Rejected edges re-admitted because their residual at the final problem's optimum was
    /// below the acceptance threshold.
    pub readmitted: usize,
    /// Moves of the local search after GNC, each re-admitting one rejected edge or a batch of
    /// them (with what re-admission brought back after it; module documentation of
    /// [`crate::objective::tls`]).
    pub local_moves: usize,
    /// Moves of the swap search after it, each rejecting one accepted loop closure and
    /// searching again without it (on graphs with few loop closures; module documentation of
    /// [`crate::objective::tls`]).
    pub swap_moves: usize,
    /// The TLS objective $\sum_e \min(r_e^2, \bar c^2)$ (known inliers untruncated) at the
    /// returned poses.
    pub tls_objective: f64,
    /// Weighted solves after the first (plain) one.
    pub iterations: usize,
    /// Whether the last pass's weights became binary within [`TlsOptions::max_iterations`].
    pub converged: bool,
    /// Whether every intermediate weighted problem's optimum was certified.
    pub steps_certified: bool,
    /// Accepted (not known) edges whose residual at the returned poses exceeds the threshold.
    pub accepted_above_threshold: usize,
    /// Rejected edges whose residual at the returned poses is below the threshold.
    pub rejected_below_threshold: usize,
    /// Every solve of GNC, the first (plain least squares) included.
    pub steps: Vec<GncStep>,
    /// Seconds of GNC (all steps) and of the final solve.
    pub gnc_seconds: f64,
    /// Seconds of the final solve on the accepted edges.
    pub final_seconds: f64,
    /// Seconds of the local searches (every start's) and of the swap search, each included in
    /// `gnc_seconds` or `final_seconds`.
    pub search_seconds: f64,
}
