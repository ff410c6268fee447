//! Certifying poses computed elsewhere (GTSAM, g2o, Ceres, a SLAM front end).
//!
//! For given poses $(\rho_i, x_i)$ with $x_i = e^{\mathrm i\theta_i}$, take
//! $\Lambda = \Re\operatorname{ddiag}(\tilde Q xx^H)$ and $S = \tilde Q - \Lambda$. For **any** real
//! diagonal $\Lambda$ and any feasible $X$ of (SDP),
//! $\operatorname{tr}(\tilde QX) = \operatorname{tr}(SX) + \operatorname{tr}\Lambda \ge n\lambda_{\min}(S) + \operatorname{tr}\Lambda$,
//! so `dual_bound` $= \operatorname{tr}\Lambda + n\min(\underline\lambda, 0) \le f_{\text{SDP}} \le f^*$,
//! whether or not the poses are optimal ($\underline\lambda$ is the proven lower bound on
//! $\lambda_{\min}(S)$ from a Cholesky factorization). The gap `objective - dual_bound` therefore
//! bounds how far the given poses are from optimal. When $x$ is optimal, Lemma 1 gives $Sx = 0$
//! and Lemma 3 $S \succeq 0$, and the gap closes.
//!
//! The objective uses the given translations. The certificate concerns the problem with the
//! translations eliminated (Eq. 12), which is exact: $f^* = \min_x x^H\tilde Qx$; the reported
//! `objective_optimal_translations` is $x^H\tilde Q x$.

use crate::error::{Error, Result};
use crate::model::graph::{Pose, PoseGraph};
use crate::linalg::{c64, CMat};
use crate::model::problem::{Augmented, DataMatrix};
use crate::relaxation::rounding;
use crate::solver::Options;
use crate::relaxation::pinned::{certify_pinned, PinnedCertificate};
use crate::relaxation::verify::{verify, VerifyOptions};

/// The verdict on a set of poses.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CertifyReport {
    /// Poses $n$.
    pub n: usize,
    /// Measurements $m$ (pose-to-pose edges).
    pub m: usize,
    /// Landmarks $K$.
    pub landmarks: usize,
    /// Landmark observations.
    pub observations: usize,
    /// Priors (pose and position priors).
    pub priors: usize,
    /// Whether the poses were taken in the world frame (the graph has priors).
    pub world_frame: bool,
    /// $f$ at the given poses (translations as given; landmarks as given, else the best ones
    /// for the poses).
    pub objective: f64,
    /// $f$ at the given rotations with optimal translations (Eq. 12): $x^H\tilde Qx$.
    pub objective_optimal_translations: f64,
    /// First-order residual $\|Sx\|$ (Lemma 1; zero at a critical point).
    pub stationarity: f64,
    /// `stationarity` relative to $\|\Lambda x\|$.
    pub relative_stationarity: f64,
    /// Estimate of $\lambda_{\min}(S)$.
    pub lambda_min: f64,
    /// Proven lower bound on $\lambda_{\min}(S)$.
    pub lambda_min_lower_bound: f64,
    /// The certificate tolerance $\eta$ (as in `solve`).
    pub eta: f64,
    /// Valid lower bound on the optimum $f^*$:
    /// $\max(\operatorname{tr}\Lambda + n\min(\underline\lambda, 0),\ 0)$ ($f \ge 0$ always).
    pub dual_bound: f64,
    /// `objective - dual_bound` $\ge f(\text{poses}) - f^*$: the certified gap.
    pub suboptimality_bound: f64,
    /// `suboptimality_bound / objective` (0 when the bound is 0); meaningless when the
    /// objective is at or below `round_off_level`.
    pub relative_suboptimality_bound: f64,
    /// The round-off level of the test, as in [`crate::Report::round_off_level`].
    pub round_off_level: f64,
    /// True iff $S \succeq -\eta I$ was proven (the rotations are optimal within $n\eta$) and the
    /// given translations are optimal for them ($f - x^H\tilde Qx \le \epsilon_{\text{gap}} f + n\eta$):
    /// the given poses are globally optimal within `suboptimality_bound`.
    pub certified: bool,
    /// The objective certified ([`crate::solver::OBJECTIVE_MODEL`]).
    pub objective_model: &'static str,
    /// The pinned certificate ([`crate::relaxation::pinned`]), run when the plain test did not
    /// certify; `dual_bound` is the larger of the two bounds.
    pub pinned: Option<PinnedCertificate>,
}

/// Checks that `poses` has one finite pose per pose of `graph`.
///
/// # Errors
/// [`Error::InvalidGraph`] naming the count or the first pose that is not finite.
pub(crate) fn check_poses(graph: &PoseGraph, poses: &[Pose]) -> Result<()> {
    if poses.len() != graph.n() {
        return Err(Error::InvalidGraph {
            source_name: graph.name().to_string(),
            message: format!("{} poses given for a graph of {} poses", poses.len(), graph.n()),
        });
    }
    if let Some(k) = poses.iter().position(|p| !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite())) {
        return Err(Error::InvalidGraph {
            source_name: graph.name().to_string(),
            message: format!(
                "the poses given: pose {} is not finite ({}, {}, {})",
                graph.ids()[k],
                poses[k].x,
                poses[k].y,
                poses[k].theta
            ),
        });
    }
    Ok(())
}

/// Certifies `poses` (by internal index, i.e. in the order of `graph.ids()`). With landmarks,
/// their positions are the best ones for these poses (each the weighted mean of where its
/// observations place it); [`certify_with_landmarks`] takes them given. With priors, `poses`
/// are in the world frame.
///
/// # Errors
/// [`Error::InvalidGraph`] for a graph that cannot be solved, poses of the wrong count or not
/// finite, or an objective beyond double precision at these poses; [`Error::InvalidOptions`]
/// for bad options; [`Error::Numerical`] for data beyond double precision.
pub fn certify(graph: &PoseGraph, poses: &[Pose], options: &Options) -> Result<CertifyReport> {
    certify_with_landmarks(graph, poses, None, options)
}

/// [`certify`] with the landmark positions given (by internal landmark index; `None`: the best
/// ones for `poses`).
///
/// # Errors
/// As [`certify`]; [`Error::InvalidGraph`] for a `landmarks` of the wrong length or not finite.
pub fn certify_with_landmarks(
    graph: &PoseGraph,
    poses: &[Pose],
    landmarks: Option<&[(f64, f64)]>,
    options: &Options,
) -> Result<CertifyReport> {
    options.check()?;
    check_poses(graph, poses)?;
    if let Some(l) = landmarks {
        if l.len() != graph.landmark_count() || l.iter().any(|(x, y)| !(x.is_finite() && y.is_finite())) {
            return Err(Error::InvalidGraph {
                source_name: graph.name().to_string(),
                message: format!(
                    "{} landmark positions (finite) given for a graph of {} landmarks",
                    l.len(),
                    graph.landmark_count()
                ),
            });
        }
    }
    let (user_n, user_m, user_observations) = (graph.n(), graph.m(), graph.observations().len());
    let user_priors = graph.pose_priors().len() + graph.position_priors().len();
    let objective = objective_of(graph, poses, landmarks);
    if !objective.is_finite() {
        return Err(Error::InvalidGraph {
            source_name: graph.name().to_string(),
            message: format!(
                "the objective of the poses{} given is {objective}: coordinates beyond double precision",
                if graph.landmark_count() > 0 { " and landmarks" } else { "" }
            ),
        });
    }
    // The certificate is of the rotations, the world pose's (the identity) included.
    let extended = graph.with_world();
    let graph = &extended;
    let mut x: Vec<c64> = poses.iter().map(|p| p.rotation()).collect();
    if graph.world().is_some() {
        x.push(Pose::IDENTITY.rotation());
    }
    let q = DataMatrix::new(graph)?;
    let n = q.n();

    let y = CMat::from_column(x.clone());
    let mut qy = CMat::zeros(n, 1);
    let f_rot = q.evaluate(&y, &mut qy);
    let lambda: Vec<f64> = (0..n).map(|i| (x[i].conj() * qy.get(i, 0)).re).collect();
    let (mut s2, mut l2) = (0.0, 0.0);
    for i in 0..n {
        s2 += (qy.get(i, 0) - x[i] * lambda[i]).norm_sqr();
        l2 += lambda[i] * lambda[i];
    }
    let stationarity = s2.sqrt();

    let mut aug = Augmented::new(&q)?;
    let seed: Vec<c64> = x.iter().map(|z| z / (n as f64).sqrt()).collect();
    let ver_opts = VerifyOptions::for_cost(&q, f_rot, options.eta_relative, options.eta_floor);
    let eta = ver_opts.eta;
    let ver = verify(&q, &mut aug, &lambda, &seed, &VerifyOptions { halt: options.interrupt_check(), ..ver_opts })?;
    if ver.halted.is_some() {
        return Err(Error::Interrupted);
    }
    // tr(Lambda) = x^H Q x = f_rot in exact arithmetic; f_rot (a sum of squared residuals) is the
    // accurate way to compute it, the sum of the Lambda_ii cancels terms of the data's scale.
    let plain_bound = (f_rot + n as f64 * ver.lambda_min_lower_bound.min(0.0)).max(0.0);
    let round_off = crate::solver::round_off_level(n, q.scale());
    // As in `solve`: S >= -eta I proven, and the given translations optimal for the rotations;
    // else (round-off along long loops) the pinned certificate of the rotations.
    let plain = ver.psd
        && objective - f_rot <= options.gap_tolerance * objective.abs() + n as f64 * eta
        && crate::solver::meaningful((objective - plain_bound).max(0.0), objective, round_off, options);
    let pinned = if plain {
        None
    } else {
        let attempts = if ver.lambda_min >= -100.0 * eta { 4 } else { 1 };
        Some(certify_pinned(&q, &mut aug, &x, eta, attempts, &options.interrupt_check()))
    };
    let dual_bound = plain_bound.max(pinned.as_ref().map_or(f64::NEG_INFINITY, |p| p.dual_bound));
    let suboptimality_bound = (objective - dual_bound).max(0.0);
    let certified = plain
        || pinned.as_ref().is_some_and(|p| {
            p.proven && crate::solver::meaningful((objective - p.dual_bound).max(0.0), objective, round_off, options)
        });
    Ok(CertifyReport {
        n: user_n,
        m: user_m,
        landmarks: graph.landmark_count(),
        observations: user_observations,
        priors: user_priors,
        world_frame: graph.world().is_some(),
        objective,
        objective_optimal_translations: f_rot,
        stationarity,
        relative_stationarity: if l2 > 0.0 { stationarity / l2.sqrt() } else { stationarity },
        lambda_min: ver.lambda_min,
        lambda_min_lower_bound: ver.lambda_min_lower_bound,
        eta,
        dual_bound,
        suboptimality_bound,
        relative_suboptimality_bound: crate::solver::relative(suboptimality_bound, objective),
        round_off_level: round_off,
        certified,
        pinned,
        objective_model: crate::solver::OBJECTIVE_MODEL,
    })
}

/// The landmark positions that minimize the objective for `poses` (by internal landmark index):
/// for each landmark the $\nu$-weighted mean of $\rho_i + x_i\tilde l$ over its observations, the
/// closed-form minimizer of its terms. With priors, `poses` are in the world frame (the
/// observations do not involve the world pose).
///
/// # Panics
/// When `poses` has fewer entries than `graph` has poses (a caller's error, as an index out of
/// range; [`certify`] checks user-given poses first).
pub fn best_landmarks(graph: &PoseGraph, poses: &[Pose]) -> Vec<(f64, f64)> {
    let k = graph.landmark_count();
    let mut sum = vec![c64::new(0.0, 0.0); k];
    let mut weight = vec![0.0; k];
    for o in graph.observations() {
        if let crate::model::graph::Target::Landmark(l) = o.target {
            let p = &poses[o.i];
            sum[l] += (p.translation() + p.rotation() * o.translation()) * o.nu;
            weight[l] += o.nu;
        }
    }
    sum.iter().zip(&weight).map(|(s, w)| if *w > 0.0 { s / w } else { *s }).map(|z| (z.re, z.im)).collect()
}

/// The objective of `poses` and `landmarks` (by internal landmark index; `None`: the
/// [`best_landmarks`]) on the graph as given: with priors, the poses are in the world frame and
/// the priors are measured from the world pose at the identity.
///
/// # Panics
/// When `poses` or `landmarks` has fewer entries than `graph` has poses or landmarks.
pub fn objective_of(graph: &PoseGraph, poses: &[Pose], landmarks: Option<&[(f64, f64)]>) -> f64 {
    let best;
    let landmarks = match landmarks {
        Some(l) => l,
        None => {
            best = best_landmarks(graph, poses);
            &best[..]
        }
    };
    let extended = graph.with_world();
    let (rho, x) = rounding::complex_unknowns(&extended, poses, landmarks);
    rounding::objective(&extended, &rho, &x)
}
