//! The file's own objective: g2o's chi-square with the full $3\times3$ information matrices.
//!
//! # Convention (g2o's `EdgeSE2`)
//! For a measurement $z = (t_z, \theta_z)$ of edge $(i, j)$ with information $I$, the error is
//! $e = \operatorname{t2v}(Z^{-1} X_i^{-1} X_j)$:
//! $$e_t = R_z^\top\big(R_i^\top(t_j - t_i) - t_z\big),\qquad e_\theta = \operatorname{wrap}(\theta_j - \theta_i - \theta_z),$$
//! the translation residual in the measurement's frame and the angle residual wrapped to
//! $(-\pi, \pi]$, and
//! $$\chi^2 = \sum_e e^\top I_e\, e$$
//! (no factor $\tfrac12$). GTSAM's `NonlinearFactorGraph::error` is half of a slightly different
//! sum: its `BetweenFactor<Pose2>` error is the SE(2) logarithm of $Z^{-1}X_i^{-1}X_j$, whose
//! translation part is $e_t$ rotated and scaled by the angle ($V(e_\theta)^{-1}e_t$), so the two
//! agree to first order only. Compare tools by evaluating every answer with one formula: this one.
//!
//! # Relation to the papers' model
//! $\|e_t\| = |\rho_j - \rho_i - x_i\tilde\rho_{ij}|$ (rotations keep lengths) and
//! $|x_i\tilde x_{ij} - x_j|^2 = 4\sin^2(e_\theta/2) \le e_\theta^2$, so the isotropic cost of
//! [`crate::model::graph`] with weights $(\tau_e, \kappa_e) = (a_e, b_e)$ is a minorant of $\chi^2$
//! whenever $I_e \succeq \operatorname{diag}(a_e, a_e, b_e)$ (module [`crate::objective`]).

use crate::model::graph::{Edge, Pose, PoseGraph};

/// An angle wrapped to $(-\pi, \pi]$ (g2o's `normalize_theta`, which is
/// $\operatorname{atan2}(\sin\theta, \cos\theta)$; here without transcendental functions, and exact
/// for angles already in range).
pub fn wrap_angle(theta: f64) -> f64 {
    use std::f64::consts::PI;
    if theta > -PI && theta <= PI {
        return theta;
    }
    let t = theta - 2.0 * PI * (theta / (2.0 * PI)).round();
    if t <= -PI {
        t + 2.0 * PI
    } else if t > PI {
        t - 2.0 * PI
    } else {
        t
    }
}

/// The full symmetric information matrix of an edge, from g2o's upper triangle
/// `[I11, I12, I13, I22, I23, I33]`.
pub fn information_matrix(edge: &Edge) -> [[f64; 3]; 3] {
    let [a, b, c, d, e, f] = edge.information;
    [[a, b, c], [b, d, e], [c, e, f]]
}

/// $e^\top I e$ for a symmetric $3\times3$ matrix.
pub fn quadratic_form(m: &[[f64; 3]; 3], e: &[f64; 3]) -> f64 {
    let mut s = 0.0;
    for k in 0..3 {
        for l in 0..3 {
            s += e[k] * m[k][l] * e[l];
        }
    }
    s
}

/// g2o's error $e = (e_t, e_\theta)$ of `edge` at poses `pi`, `pj` (module documentation).
pub fn residual(edge: &Edge, pi: &Pose, pj: &Pose) -> [f64; 3] {
    residual_and_lever(edge, pi, pj).0
}

/// The residual and $w = A(t_j - t_i)$ with $A = R(-(\theta_i + \theta_z))$: $e_t = w - R(-\theta_z)t_z$.
fn residual_and_lever(edge: &Edge, pi: &Pose, pj: &Pose) -> ([f64; 3], [f64; 2]) {
    let (sz, cz) = edge.dtheta.sin_cos();
    let tz = [cz * edge.dx + sz * edge.dy, -sz * edge.dx + cz * edge.dy];
    residual_from(tz, edge.dtheta, (pi.theta + edge.dtheta).sin_cos(), pi, pj)
}

/// [`residual_and_lever`] from the measurement's constants: `tz` $= R(-\theta_z)t_z$, the
/// measured angle, and `(s, c)` $= (\sin, \cos)(\theta_i + \theta_z)$ (the refinement computes
/// them once per measurement and pose, module [`crate::objective::refine`]).
pub(crate) fn residual_from(tz: [f64; 2], dtheta: f64, (s, c): (f64, f64), pi: &Pose, pj: &Pose) -> ([f64; 3], [f64; 2]) {
    let (dx, dy) = (pj.x - pi.x, pj.y - pi.y);
    // A d with A = R(-(theta_i + theta_z)).
    let w = [c * dx + s * dy, -s * dx + c * dy];
    let e = [w[0] - tz[0], w[1] - tz[1], wrap_angle(pj.theta - pi.theta - dtheta)];
    (e, w)
}

/// The Jacobians of [`residual_jacobians`] from $(\sin, \cos)(\theta_i + \theta_z)$ and the lever $w$.
pub(crate) fn jacobians((s, c): (f64, f64), w: [f64; 2]) -> ([[f64; 3]; 3], [[f64; 3]; 3]) {
    let ji = [[-c, -s, w[1]], [s, -c, -w[0]], [0.0, 0.0, -1.0]];
    let jj = [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]];
    (ji, jj)
}

/// The residual with its Jacobians with respect to pose $i$ and pose $j$, each $3\times3$ with
/// rows $(e_x, e_y, e_\theta)$ and columns $(x, y, \theta)$ of the pose:
/// $\partial e_t/\partial t_i = -A$, $\partial e_t/\partial\theta_i = (w_y, -w_x)$,
/// $\partial e_t/\partial t_j = A$, $\partial e_\theta/\partial\theta_i = -1$,
/// $\partial e_\theta/\partial\theta_j = 1$.
pub fn residual_jacobians(edge: &Edge, pi: &Pose, pj: &Pose) -> ([f64; 3], [[f64; 3]; 3], [[f64; 3]; 3]) {
    let (e, w) = residual_and_lever(edge, pi, pj);
    let (ji, jj) = jacobians((pi.theta + edge.dtheta).sin_cos(), w);
    (e, ji, jj)
}

/// One edge's term $e^\top I e$.
pub fn edge_chi2(edge: &Edge, pi: &Pose, pj: &Pose) -> f64 {
    quadratic_form(&information_matrix(edge), &residual(edge, pi, pj))
}

/// $\chi^2$ of `poses` (by internal index) on `graph`.
///
/// # Panics
/// When `poses` has fewer entries than `graph` has poses (a caller's error, as an index out of
/// range; [`crate::certify`] checks user-given poses first).
pub fn chi2(graph: &PoseGraph, poses: &[Pose]) -> f64 {
    graph.edges().iter().map(|e| edge_chi2(e, &poses[e.i], &poses[e.j])).sum::<f64>() + priors_chi2(graph, poses)
}

/// The chi-square of the priors at `poses` (world frame): g2o's `EdgeSE2Prior`,
/// $e = \operatorname{t2v}(Z^{-1}X_i)$ (translation in the prior's frame, angle wrapped), and
/// `EdgeSE2XYPrior`, $e = t_i - t_z$.
fn priors_chi2(graph: &PoseGraph, poses: &[Pose]) -> f64 {
    let pose_priors: f64 = graph
        .pose_priors()
        .iter()
        .map(|p| {
            let (s, c) = p.theta.sin_cos();
            let pi = &poses[p.pose];
            let (dx, dy) = (pi.x - p.x, pi.y - p.y);
            let e = [c * dx + s * dy, -s * dx + c * dy, wrap_angle(pi.theta - p.theta)];
            let [a, b, c3, d, e2, f] = p.information;
            quadratic_form(&[[a, b, c3], [b, d, e2], [c3, e2, f]], &e)
        })
        .sum();
    let position_priors: f64 = graph
        .position_priors()
        .iter()
        .map(|p| {
            let pi = &poses[p.pose];
            quadratic_form_2(p.information, [pi.x - p.x, pi.y - p.y])
        })
        .sum();
    pose_priors + position_priors
}

/// $e^\top I e$ for a $2\times2$ information matrix given as `[I11, I12, I22]`.
fn quadratic_form_2([a, b, d]: [f64; 3], e: [f64; 2]) -> f64 {
    a * e[0] * e[0] + 2.0 * b * e[0] * e[1] + d * e[1] * e[1]
}

/// [`chi2`] plus the landmark observations at `landmarks` (by internal landmark index): g2o's
/// `EdgeSE2PointXY`, $e = R_i^\top(l_k - t_i) - \tilde l$, the landmark's position in the pose's
/// frame minus the measurement.
///
/// # Panics
/// When `poses` or `landmarks` has fewer entries than `graph` has poses or landmarks.
pub fn chi2_with_landmarks(graph: &PoseGraph, poses: &[Pose], landmarks: &[(f64, f64)]) -> f64 {
    let observations: f64 = graph
        .observations()
        .iter()
        .map(|o| {
            let pi = &poses[o.i];
            let (lx, ly) = match o.target {
                crate::model::graph::Target::Landmark(k) => landmarks[k],
                crate::model::graph::Target::Pose(j) => (poses[j].x, poses[j].y),
            };
            let (s, c) = pi.theta.sin_cos();
            let (dx, dy) = (lx - pi.x, ly - pi.y);
            quadratic_form_2(o.information, [c * dx + s * dy - o.dx, -s * dx + c * dy - o.dy])
        })
        .sum();
    chi2(graph, poses) + observations
}

/// The gradient of $\chi^2$ with respect to every pose's $(x, y, \theta)$:
/// $\nabla\chi^2 = 2\sum_e J_e^\top I_e e$ (away from the wrap of an angle residual at $\pm\pi$,
/// where $\chi^2$ is not differentiable).
pub fn chi2_gradient(graph: &PoseGraph, poses: &[Pose]) -> Vec<[f64; 3]> {
    let mut g = vec![[0.0; 3]; graph.n()];
    for edge in graph.edges() {
        let (e, ji, jj) = residual_jacobians(edge, &poses[edge.i], &poses[edge.j]);
        let ie = mat_vec(&information_matrix(edge), &e);
        for col in 0..3 {
            for row in 0..3 {
                g[edge.i][col] += 2.0 * ji[row][col] * ie[row];
                g[edge.j][col] += 2.0 * jj[row][col] * ie[row];
            }
        }
    }
    g
}

/// $M v$ for a $3\times3$ matrix.
pub(crate) fn mat_vec(m: &[[f64; 3]; 3], v: &[f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|k| m[k][0] * v[0] + m[k][1] * v[1] + m[k][2] * v[2])
}

/// How the weights of an isotropic minorant of $\chi^2$ are chosen (module
/// [`crate::objective::minorant`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MinorantRule {
    /// The largest multiple of $(\lambda_{\min}(I_{xy}), I_{33})$ that $I$ dominates.
    Scaled,
    /// The frontier point that maximizes the minorant at given residuals.
    Adapted,
}

/// A certified lower bound on the chi-square minimum and the gap of given poses (module
/// [`crate::objective`]).
///
/// `gap = chi2 - lower_bound` splits exactly into `angle_term + dropped_information +
/// minorant_gap`: $\chi^2(p) - f_m(p)$ is the first two (the angle residuals' $\phi^2$ against
/// $4\sin^2(\phi/2)$, and $e^\top(I - \operatorname{diag}(a, a, b))e$), and $f_m(p) - $ `lower_bound`
/// the third (how far the poses are from the minorant's certified optimum, in the minorant).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Chi2Gap {
    /// $\chi^2$ of the poses.
    pub chi2: f64,
    /// Certified: $\chi^2(p) \ge$ `lower_bound` for every set of poses $p$ (the minorant's dual bound).
    pub lower_bound: f64,
    /// `chi2 - lower_bound` (at least 0).
    pub gap: f64,
    /// `gap / chi2` (0 when the gap is 0). Meaningless when `chi2` is at or below
    /// `round_off_level` (a tree, a noise-free graph): read `gap` then.
    pub relative_gap: f64,
    /// The round-off level of the minorant's certificate ([`crate::Report::round_off_level`]).
    pub round_off_level: f64,
    /// $\sum_e b_e(\phi_e^2 - 4\sin^2(\phi_e/2))$ at the poses: what no quadratic minorant in
    /// $x$ avoids (about $b_e\phi_e^4/12$ per edge).
    pub angle_term: f64,
    /// $\sum_e e^\top(I_e - \operatorname{diag}(a_e, a_e, b_e))e$ at the poses: the information
    /// the isotropic minorant drops (anisotropy, cross terms).
    pub dropped_information: f64,
    /// The minorant's value at the poses minus `lower_bound`.
    pub minorant_gap: f64,
    /// The rule whose minorant gave `lower_bound`.
    pub rule: Option<MinorantRule>,
    /// The lower bound of every minorant solved, in order.
    pub lower_bounds: Vec<(MinorantRule, f64)>,
    /// Whether the minorant whose bound is used was certified at its own optimum (its bound is
    /// valid either way; certified, it is the minorant's optimum up to its suboptimality bound).
    pub minorant_certified: bool,
    /// $\chi^2$ where the refinement started (the minorant's optimum; equal to `chi2` for
    /// `certify`).
    pub start_chi2: f64,
    /// Levenberg-Marquardt steps tried (0 for `certify`).
    pub refine_iterations: usize,
    /// Seconds in the minorants' certified solves.
    pub minorant_seconds: f64,
    /// Seconds in the refinement.
    pub refine_seconds: f64,
}

/// The split of $\chi^2(p) - f_m(p)$ (see [`Chi2Gap`]) for minorant weights `weights` $(a_e, b_e)$:
/// `(chi2, minorant, angle_term, dropped_information)` at `poses`.
pub fn minorant_split(graph: &PoseGraph, poses: &[Pose], weights: &[(f64, f64)]) -> (f64, f64, f64, f64) {
    let (mut chi, mut minorant, mut angle, mut dropped) = (0.0, 0.0, 0.0, 0.0);
    for (edge, &(a, b)) in graph.edges().iter().zip(weights) {
        let e = residual(edge, &poses[edge.i], &poses[edge.j]);
        let mut info = information_matrix(edge);
        let full = quadratic_form(&info, &e);
        let chord = 4.0 * (0.5 * e[2]).sin().powi(2);
        let t2 = e[0] * e[0] + e[1] * e[1];
        info[0][0] -= a;
        info[1][1] -= a;
        info[2][2] -= b;
        chi += full;
        minorant += a * t2 + b * chord;
        angle += b * (e[2] * e[2] - chord);
        dropped += quadratic_form(&info, &e);
    }
    (chi, minorant, angle, dropped)
}
