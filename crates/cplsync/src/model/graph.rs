//! The pose graph: poses identified by the user's ids, and relative measurements between them.
//!
//! # Conventions
//! A measurement of edge $e = (i, j)$ is the pose of $j$ in the frame of $i$:
//! translation $t_{ij} = (dx, dy)$, rotation $\theta_{ij}$, with a $3\times 3$ information matrix
//! $I$ in the order $(x, y, \theta)$. The solver uses the weights of the CPL-Sync / SE-Sync papers
//! (Eq. 10): $\kappa_e = 2 I_{33}$ and $\tau_e = 2 / \operatorname{tr}(I_{xy}^{-1})$ with $I_{xy}$ the
//! top-left $2\times 2$ block; the cross terms $I_{13}, I_{23}$ do not enter the model. The
//! objective (MLE) is
//! $$f = \sum_e \kappa_e |x_i \tilde x_{ij} - x_j|^2 + \tau_e |\rho_j - \rho_i - x_i \tilde\rho_{ij}|^2,$$
//! with $x = e^{\mathrm i\theta}$ and $\rho = p_x + \mathrm i\, p_y$ for the position $(p_x, p_y)$, which equals
//! $\sum_e I_{33}\|R_j - R_i R_{ij}\|_F^2 + \tau_e\|t_j - t_i - R_i t_{ij}\|^2$ in matrix form.
//!
//! # Landmarks and priors (CPL-SLAM)
//! A landmark $l_k$ (a position, no heading) observed from pose $i$ at $\tilde l_{ik}$ (its
//! position in $i$'s frame, $2\times2$ information $I$) adds $\nu_{ik}|l_k - \rho_i - x_i\tilde l_{ik}|^2$
//! with $\nu = 2/\operatorname{tr}(I^{-1})$, the $\tau$ convention ([`Observation`]). Landmark ids
//! are their own namespace here (the g2o reader keeps g2o's shared namespace apart, see
//! [`LandmarkIds`]). A prior on a pose ([`PosePrior`], g2o's `EDGE_PRIOR_SE2`) or on its
//! position ([`PositionPrior`], `EDGE_PRIOR_SE2_XY`) is a measurement from a *world pose* fixed
//! at the identity: [`PoseGraph::with_world`] adds that pose, and the solution is in the world
//! frame. Connectivity counts landmark observations and priors.

use std::collections::HashMap;

use crate::error::{Error, Result};
use crate::base::c64;

/// A planar pose $(x, y, \theta)$: position in metres, heading in radians.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    /// x coordinate.
    pub x: f64,
    /// y coordinate.
    pub y: f64,
    /// heading (radians).
    pub theta: f64,
}

impl Pose {
    /// The identity pose.
    pub const IDENTITY: Pose = Pose { x: 0.0, y: 0.0, theta: 0.0 };

    /// Rotation as a unit complex number $e^{\mathrm i\theta}$ (Eq. 2).
    pub fn rotation(&self) -> c64 {
        c64::new(self.theta.cos(), self.theta.sin())
    }

    /// Translation as a complex number $x + \mathrm i y$ (Eq. 4).
    pub fn translation(&self) -> c64 {
        c64::new(self.x, self.y)
    }

    /// Builds a pose from its complex representation (rotation need not be normalized).
    pub fn from_complex(rho: c64, x: c64) -> Pose {
        Pose { x: rho.re, y: rho.im, theta: x.im.atan2(x.re) }
    }

    /// $AD$ in SE(2): the pose $D$, given in the frame of this pose $A$, in the frame $A$ is given in
    /// ($t_A + R_At_D$, $\theta_A + \theta_D$; the angle is not wrapped).
    pub fn compose(&self, d: &Pose) -> Pose {
        let t = self.translation() + self.rotation() * d.translation();
        Pose { x: t.re, y: t.im, theta: self.theta + d.theta }
    }

    /// $A^{-1}$ in SE(2): $(-R_A^{\mathsf T}t_A, -\theta_A)$.
    pub fn inverse(&self) -> Pose {
        let t = -(self.rotation().conj() * self.translation());
        Pose { x: t.re, y: t.im, theta: -self.theta }
    }
}

/// How the weight of a measurement is given.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Weights {
    /// Upper triangle of the $3\times3$ information matrix in g2o order
    /// `[I11, I12, I13, I22, I23, I33]` (variables x, y, theta).
    Information([f64; 6]),
    /// The concentrations of Eq. 10 directly: rotational $\kappa$ and translational $\tau$.
    /// Equivalent to the information matrix $\operatorname{diag}(\tau, \tau, \kappa/2)$.
    KappaTau {
        /// Rotational concentration $\kappa > 0$.
        kappa: f64,
        /// Translational precision $\tau > 0$.
        tau: f64,
    },
}

impl Weights {
    /// The weights that produced a measurement's stored `information`, `kappa` and `tau`:
    /// [`Weights::KappaTau`] when the information is that of its $\kappa, \tau$ exactly
    /// ($\operatorname{diag}(\tau, \tau, \kappa/2)$: recomputing them from it could round
    /// differently), else the information matrix (from which they are derived exactly as the
    /// first time).
    pub fn as_given(information: [f64; 6], kappa: f64, tau: f64) -> Weights {
        if information == [tau, 0.0, 0.0, tau, 0.0, 0.5 * kappa] {
            Weights::KappaTau { kappa, tau }
        } else {
            Weights::Information(information)
        }
    }
}

/// One relative measurement between two poses (internal indices).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Edge {
    /// Internal index of the first pose (the measurement's frame).
    pub i: usize,
    /// Internal index of the second pose.
    pub j: usize,
    /// Measured translation, x component, in the frame of `i`.
    pub dx: f64,
    /// Measured translation, y component, in the frame of `i`.
    pub dy: f64,
    /// Measured relative heading (radians).
    pub dtheta: f64,
    /// Information matrix, g2o upper-triangle order `[I11, I12, I13, I22, I23, I33]`.
    pub information: [f64; 6],
    /// Rotational weight $\kappa_e = 2 I_{33}$.
    pub kappa: f64,
    /// Translational weight $\tau_e = 2/\operatorname{tr}(I_{xy}^{-1})$.
    pub tau: f64,
}

impl Edge {
    /// The edge's weights as they were given ([`Weights::as_given`]): adding the edge again
    /// with them reproduces it bit for bit.
    pub fn weights(&self) -> Weights {
        Weights::as_given(self.information, self.kappa, self.tau)
    }

    /// Measured rotation $\tilde x_{ij} = e^{\mathrm i\,d\theta}$.
    pub fn rotation(&self) -> c64 {
        c64::new(self.dtheta.cos(), self.dtheta.sin())
    }

    /// Measured translation $\tilde\rho_{ij} = dx + \mathrm i\,dy$.
    pub fn translation(&self) -> c64 {
        c64::new(self.dx, self.dy)
    }
}

/// Where a translation-only measurement ends: a landmark, or the position of a pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    /// A landmark (internal landmark index).
    Landmark(usize),
    /// The position of a pose (internal pose index): a position prior, once the priors are
    /// turned into measurements from the world pose ([`PoseGraph::with_world`]).
    Pose(usize),
}

/// A translation-only measurement (CPL-SLAM's landmark observation): the position of `target`
/// in the frame of pose `i`, $\tilde l = dx + \mathrm i\,dy$, with a $2\times2$ information matrix.
/// Its term of the objective is $\nu\,|l - \rho_i - x_i\tilde l|^2$ with
/// $\nu = 2/\operatorname{tr}(I^{-1})$ (the $\tau$ convention of [`Edge`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Internal index of the observing pose (the measurement's frame).
    pub i: usize,
    /// What is observed.
    pub target: Target,
    /// Measured position, x component, in the frame of `i`.
    pub dx: f64,
    /// Measured position, y component, in the frame of `i`.
    pub dy: f64,
    /// Information matrix, upper triangle `[I11, I12, I22]`.
    pub information: [f64; 3],
    /// Weight $\nu = 2/\operatorname{tr}(I^{-1})$.
    pub nu: f64,
}

impl Observation {
    /// Measured position $\tilde l = dx + \mathrm i\,dy$.
    pub fn translation(&self) -> c64 {
        c64::new(self.dx, self.dy)
    }
}

/// A prior on one pose in the world frame (g2o's `EDGE_PRIOR_SE2`): the measurement of the
/// pose from the world pose, which sits at the identity. Weights as for [`Edge`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PosePrior {
    /// Internal index of the pose.
    pub pose: usize,
    /// Prior position, x.
    pub x: f64,
    /// Prior position, y.
    pub y: f64,
    /// Prior heading (radians).
    pub theta: f64,
    /// Information matrix, g2o upper-triangle order `[I11, I12, I13, I22, I23, I33]`.
    pub information: [f64; 6],
    /// $\kappa = 2I_{33}$.
    pub kappa: f64,
    /// $\tau = 2/\operatorname{tr}(I_{xy}^{-1})$.
    pub tau: f64,
}

/// A prior on the position of one pose in the world frame (g2o's `EDGE_PRIOR_SE2_XY`, a GPS
/// fix): term $\nu|\rho_i - p|^2$, $\nu = 2/\operatorname{tr}(I^{-1})$.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PositionPrior {
    /// Internal index of the pose.
    pub pose: usize,
    /// Prior position, x.
    pub x: f64,
    /// Prior position, y.
    pub y: f64,
    /// Information matrix, upper triangle `[I11, I12, I22]`.
    pub information: [f64; 3],
    /// $\nu = 2/\operatorname{tr}(I^{-1})$.
    pub nu: f64,
}

/// Checks a translation-only measurement (finite, $2\times2$ information positive definite,
/// magnitudes as for edges) and returns $\nu = 2/\operatorname{tr}(I^{-1})$.
pub(crate) fn observation_weight(dx: f64, dy: f64, information: [f64; 3]) -> std::result::Result<f64, String> {
    if !(dx.is_finite() && dy.is_finite()) {
        return Err(format!("measurement is not finite: dx={dx} dy={dy}"));
    }
    if let Some(v) = information.iter().find(|v| !v.is_finite()) {
        return Err(format!("information matrix has a non-finite entry ({v})"));
    }
    let [a, b, d] = information;
    let p2 = 1.0 - (b / a) * (b / d);
    if !(a > 0.0 && d > 0.0 && p2 > 0.0) {
        return Err(format!("information matrix is not positive definite: [{a:e} {b:e}; {b:e} {d:e}]"));
    }
    let (lo, hi) = (a.min(d), a.max(d));
    let nu = 2.0 * p2 * (lo / (1.0 + lo / hi));
    // The rotational weight plays no part: check the translational magnitudes only.
    check_magnitude(dx, dy, None, nu)?;
    Ok(nu)
}

/// Checks a measurement and derives $(\kappa, \tau)$ and the information matrix from its weights.
/// On success the measurement is finite, the information matrix positive definite (tested
/// scale-free, see [`information_weights`]), $\kappa$ and $\tau$ are at least [`MIN_WEIGHT`], and
/// $\kappa$ and $\tau|t|^2$ are below [`MAX_TERM`]. Returns a human-readable reason on failure.
pub(crate) fn edge_weights(
    dx: f64,
    dy: f64,
    dtheta: f64,
    weights: Weights,
) -> std::result::Result<([f64; 6], f64, f64), String> {
    if !(dx.is_finite() && dy.is_finite() && dtheta.is_finite()) {
        return Err(format!("measurement is not finite: dx={dx} dy={dy} dtheta={dtheta}"));
    }
    match weights {
        Weights::Information(info) => {
            let (kappa, tau) = information_weights(info)?;
            check_magnitude(dx, dy, Some(kappa), tau)?;
            Ok((info, kappa, tau))
        }
        Weights::KappaTau { kappa, tau } => {
            if !(kappa.is_finite() && kappa > 0.0 && tau.is_finite() && tau > 0.0) {
                return Err(format!("weights must be finite and positive: kappa={kappa:e} tau={tau:e}"));
            }
            check_magnitude(dx, dy, Some(kappa), tau)?;
            Ok(([tau, 0.0, 0.0, tau, 0.0, 0.5 * kappa], kappa, tau))
        }
    }
}

/// $(\kappa, \tau) = (2I_{33},\ 2/\operatorname{tr}(I_{xy}^{-1}))$ of an information matrix
/// (g2o order `[I11, I12, I13, I22, I23, I33]`), after checking that its entries are finite and
/// that it is positive definite.
///
/// The test is scale-free: the diagonal must be positive, and the matrix scaled by it,
/// $C = D^{-1/2} I D^{-1/2}$ (unit diagonal, the correlations $r_{kl}$ off the diagonal), must
/// have positive Cholesky pivots $p_2 = 1 - r_{12}^2$ and
/// $p_3 = 1 - r_{13}^2 - (r_{23} - r_{12}r_{13})^2/p_2$. Every term is formed from ratios of
/// entries ($r_{12}^2 = (I_{12}/I_{11})(I_{12}/I_{22})$, no square roots), so an exactly singular
/// matrix gives a zero pivot at any scale. Minors of $I$ itself underflow or overflow for tiny
/// or huge entries ($\operatorname{diag}(10^{-108}, 10^{-108}, 10^{-108})$ has determinant
/// $10^{-324}$, which is 0), while $C$ does not depend on the scale.
/// $\tau = 2 p_2 I_{11} I_{22}/(I_{11} + I_{22})$ is computed without forming the product, so it
/// is finite and positive for every positive definite matrix with normal entries.
fn information_weights(info: [f64; 6]) -> std::result::Result<(f64, f64), String> {
    if let Some(v) = info.iter().find(|v| !v.is_finite()) {
        return Err(format!("information matrix has a non-finite entry ({v})"));
    }
    let [a, b, c, d, e, f] = info;
    let not_positive_definite = || {
        format!(
            "information matrix is not positive definite: \
             [{a:e} {b:e} {c:e}; {b:e} {d:e} {e:e}; {c:e} {e:e} {f:e}]"
        )
    };
    let p2 = 1.0 - (b / a) * (b / d);
    // (r23 - r12 r13)^2 = u^2 / (d f) with u = I23 - I12 I13 / I11.
    let u = e - b * (c / a);
    let p3 = 1.0 - (c / a) * (c / f) - (u / d) * (u / f) / p2;
    // The pivots are NaN or infinite when the diagonal is not positive: checked first.
    if !(a > 0.0 && d > 0.0 && f > 0.0 && p2 > 0.0 && p3 > 0.0) {
        return Err(not_positive_definite());
    }
    // a d / (a + d) as lo / (1 + lo / hi): neither underflows nor overflows.
    let (lo, hi) = (a.min(d), a.max(d));
    let tau = 2.0 * p2 * (lo / (1.0 + lo / hi));
    let kappa = 2.0 * f;
    Ok((kappa, tau))
}

/// Upper limit of $\kappa$ and $\tau|t|^2$ of one measurement: leaves room for sums over many
/// edges in double precision.
pub const MAX_TERM: f64 = 1e150;

/// Lower limit of $\kappa$ and $\tau$: products of two weights stay normal numbers.
pub const MIN_WEIGHT: f64 = 1e-150;

/// Rejects measurements whose terms of the objective overflow double precision
/// ($\tau|t|^2$ or $\kappa$ beyond [`MAX_TERM`]) or whose weights are so small that
/// their products underflow ($\kappa$ or $\tau$ below [`MIN_WEIGHT`]). `kappa`: `None` for a
/// landmark observation or position prior, whose weight $\tau$ is its $\nu$.
fn check_magnitude(dx: f64, dy: f64, kappa: Option<f64>, tau: f64) -> std::result::Result<(), String> {
    let term = tau * (dx * dx + dy * dy);
    let (weight, rotational) = match kappa {
        Some(kappa) => ("tau", format!(", kappa = {kappa:e}")),
        None => ("nu", String::new()),
    };
    if !(term.is_finite() && term < MAX_TERM && kappa.is_none_or(|k| k < MAX_TERM)) {
        return Err(format!(
            "measurement too large for double precision: {weight}*|t|^2 = {term:e}{rotational} (limit {MAX_TERM:e})"
        ));
    }
    if !(kappa.is_none_or(|k| k >= MIN_WEIGHT) && tau >= MIN_WEIGHT) {
        return Err(format!(
            "measurement weights too small for double precision: {weight} = {tau:e}{rotational} (limit {MIN_WEIGHT:e})"
        ));
    }
    Ok(())
}

/// Largest ratio between the largest and smallest rotational (or translational) weight of a
/// graph that [`PoseGraph::validate`] accepts.
pub const MAX_WEIGHT_RATIO: f64 = 1e16;

/// A planar pose graph. Poses carry the user's ids (any `u64`, in any order); internally they are
/// numbered `0..n` in order of first appearance, and every output maps back to the ids.
#[derive(Clone, Debug, Default)]
pub struct PoseGraph {
    name: String,
    ids: Vec<u64>,
    index: HashMap<u64, usize>,
    initial: Vec<Option<Pose>>,
    edges: Vec<Edge>,
    /// The poses declared fixed, distinct, in order of declaration (only one is supported:
    /// [`PoseGraph::validate`] rejects more).
    fixed: Vec<usize>,
    /// Landmark ids by internal landmark index (their own namespace; the reader of g2o files
    /// keeps them apart from the pose ids).
    landmark_ids: Vec<u64>,
    landmark_index: HashMap<u64, usize>,
    /// Initial landmark positions (`VERTEX_XY`), by internal landmark index.
    landmark_initial: Vec<Option<(f64, f64)>>,
    /// Translation-only measurements (landmark observations).
    observations: Vec<Observation>,
    pose_priors: Vec<PosePrior>,
    position_priors: Vec<PositionPrior>,
    /// Internal index of the world pose, in a graph made by [`PoseGraph::with_world`].
    world: Option<usize>,
    /// How the file named its landmarks ([`LandmarkIds`]); the writer keeps it.
    landmark_style: LandmarkIds,
}

/// How a file names landmarks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LandmarkIds {
    /// g2o's `VERTEX_XY` / `EDGE_SE2_XY`: landmark ids share the vertex namespace with poses
    /// (an id is a pose or a landmark, not both). The default.
    #[default]
    Shared,
    /// CPL-SLAM's `LANDMARK2`: landmark ids have their own namespace (landmark 3 and pose 3 are
    /// different vertices).
    Own,
}

/// A pose that makes a graph unsolvable on its own (see [`PoseGraph::pose_defect`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum PoseDefect {
    /// The fixed pose (internal index) has neither a vertex nor a measurement: it does not exist.
    NoSuchFixedPose(usize),
    /// The pose (internal index) has no measurement.
    Isolated(usize),
}

impl PoseGraph {
    /// An empty graph; `name` is used in error messages (e.g. the file name).
    pub fn new(name: impl Into<String>) -> Self {
        PoseGraph { name: name.into(), ..Default::default() }
    }

    /// Name used in error messages.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of poses $n$.
    pub fn n(&self) -> usize {
        self.ids.len()
    }

    /// Number of measurements $m$ (parallel edges counted separately).
    pub fn m(&self) -> usize {
        self.edges.len()
    }

    /// User ids, by internal index.
    pub fn ids(&self) -> &[u64] {
        &self.ids
    }

    /// Internal index of a user id.
    pub fn index_of(&self, id: u64) -> Option<usize> {
        self.index.get(&id).copied()
    }

    /// The measurements, in insertion order.
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// Initial estimates (from `VERTEX_SE2`/`VERTEX2` lines), by internal index.
    pub fn initial(&self) -> &[Option<Pose>] {
        &self.initial
    }

    /// Internal index of the pose declared fixed (`FIX id`), if any: the first one if several
    /// were declared (which [`PoseGraph::validate`] rejects). It does not change the optimum; the
    /// output is expressed in the gauge where this pose keeps its initial estimate.
    pub fn fixed(&self) -> Option<usize> {
        self.fixed.first().copied()
    }

    /// Adds a pose id (no-op if it exists) and returns its internal index.
    pub fn add_id(&mut self, id: u64) -> usize {
        if let Some(&k) = self.index.get(&id) {
            return k;
        }
        let k = self.ids.len();
        self.ids.push(id);
        self.index.insert(id, k);
        self.initial.push(None);
        k
    }

    /// Adds a pose with an initial estimate. Errors if the id already has one or is not finite.
    pub fn add_vertex(&mut self, id: u64, pose: Pose) -> Result<usize> {
        if !(pose.x.is_finite() && pose.y.is_finite() && pose.theta.is_finite()) {
            return Err(self.graph_error(format!("vertex {id}: pose is not finite")));
        }
        let k = self.add_id(id);
        if self.initial[k].is_some() {
            return Err(self.graph_error(format!("vertex {id} is defined twice")));
        }
        self.initial[k] = Some(pose);
        Ok(k)
    }

    /// Declares a pose fixed (the gauge anchor) and returns its internal index. Adds the id if it
    /// is new. Fixing the same pose again changes nothing; fixing a second pose makes
    /// [`PoseGraph::validate`] fail (only one fixed pose is supported).
    pub fn fix(&mut self, id: u64) -> usize {
        let k = self.add_id(id);
        if !self.fixed.contains(&k) {
            self.fixed.push(k);
        }
        k
    }

    /// Adds the measurement of pose `to` in the frame of pose `from`. Unknown ids are added.
    /// Rejects self-loops, non-finite values and information matrices that are not positive
    /// definite. Parallel edges are legitimate.
    pub fn add_edge(
        &mut self,
        from: u64,
        to: u64,
        dx: f64,
        dy: f64,
        dtheta: f64,
        weights: Weights,
    ) -> Result<usize> {
        let index = self.edges.len();
        if from == to {
            return Err(Error::InvalidEdge {
                kind: "edge",
                index,
                message: format!("self-loop on pose {from}"),
            });
        }
        let (information, kappa, tau) = edge_weights(dx, dy, dtheta, weights)
            .map_err(|message| Error::InvalidEdge { kind: "edge", index, message })?;
        let i = self.add_id(from);
        let j = self.add_id(to);
        self.edges.push(Edge { i, j, dx, dy, dtheta, information, kappa, tau });
        Ok(index)
    }

    /// This graph with every measurement's weights replaced by `weights[e] = (kappa, tau)`, as
    /// [`Weights::KappaTau`] would give them (information $\operatorname{diag}(\tau, \tau, \kappa/2)$),
    /// with the same checks of each weight; poses, ids and measurements are copied, not re-read.
    ///
    /// # Errors
    /// [`Error::InvalidEdge`] for a weight that [`PoseGraph::add_edge`] would reject, or a
    /// `weights` of the wrong length.
    pub fn reweighted(&self, weights: &[(f64, f64)]) -> Result<PoseGraph> {
        if weights.len() != self.m() {
            return Err(Error::InvalidEdge { kind: "edge", index: self.m(), message: format!("{} weights for {} edges", weights.len(), self.m()) });
        }
        let mut out = self.clone();
        for (index, (e, &(kappa, tau))) in out.edges.iter_mut().zip(weights).enumerate() {
            let (information, kappa, tau) = edge_weights(e.dx, e.dy, e.dtheta, Weights::KappaTau { kappa, tau })
                .map_err(|message| Error::InvalidEdge { kind: "edge", index, message })?;
            (e.information, e.kappa, e.tau) = (information, kappa, tau);
        }
        Ok(out)
    }

    /// Whether `edge` (one of this graph's) is odometry: its poses have consecutive ids,
    /// $|\mathrm{id}_j - \mathrm{id}_i| = 1$. Every other edge is a loop closure.
    pub fn is_odometry(&self, edge: &Edge) -> bool {
        self.ids[edge.i].abs_diff(self.ids[edge.j]) == 1
    }

    /// Per edge, [`PoseGraph::is_odometry`].
    pub fn odometry(&self) -> Vec<bool> {
        self.edges.iter().map(|e| self.is_odometry(e)).collect()
    }

    /// This graph with only the measurements `keep[e]` (same poses, ids, internal indices,
    /// initial estimates and fixed pose; measurements keep their order and weights). The result
    /// may be disconnected: [`PoseGraph::validate`] says so.
    ///
    /// # Errors
    /// [`Error::InvalidEdge`] for a `keep` of the wrong length.
    pub fn with_edges(&self, keep: &[bool]) -> Result<PoseGraph> {
        if keep.len() != self.m() {
            return Err(Error::InvalidEdge { kind: "edge", index: self.m(), message: format!("{} flags for {} edges", keep.len(), self.m()) });
        }
        let mut out = self.clone();
        out.edges = self.edges.iter().zip(keep).filter(|(_, &k)| k).map(|(e, _)| *e).collect();
        Ok(out)
    }

    /// Appends a measurement that is already checked and weighted (an edge of another graph,
    /// re-indexed): no validation, weights kept bitwise.
    pub(crate) fn push_edge(&mut self, edge: Edge) {
        debug_assert!(edge.i < self.n() && edge.j < self.n() && edge.i != edge.j);
        self.edges.push(edge);
    }

    /// How the landmarks' ids relate to the poses' ([`LandmarkIds`]).
    pub fn landmark_style(&self) -> LandmarkIds {
        self.landmark_style
    }

    /// Sets how the landmarks' ids relate to the poses' (the reader does, from the records).
    pub fn set_landmark_style(&mut self, style: LandmarkIds) {
        self.landmark_style = style;
    }

    /// Number of landmarks $K$.
    pub fn landmark_count(&self) -> usize {
        self.landmark_ids.len()
    }

    /// Landmark ids, by internal landmark index.
    pub fn landmark_ids(&self) -> &[u64] {
        &self.landmark_ids
    }

    /// Internal index of a landmark id.
    pub fn landmark_index_of(&self, id: u64) -> Option<usize> {
        self.landmark_index.get(&id).copied()
    }

    /// Initial landmark positions (`VERTEX_XY`), by internal landmark index.
    pub fn landmark_initial(&self) -> &[Option<(f64, f64)>] {
        &self.landmark_initial
    }

    /// The translation-only measurements (landmark observations; position priors too in a
    /// graph made by [`PoseGraph::with_world`]).
    pub fn observations(&self) -> &[Observation] {
        &self.observations
    }

    /// The pose priors (`EDGE_PRIOR_SE2`).
    pub fn pose_priors(&self) -> &[PosePrior] {
        &self.pose_priors
    }

    /// The position priors (`EDGE_PRIOR_SE2_XY`).
    pub fn position_priors(&self) -> &[PositionPrior] {
        &self.position_priors
    }

    /// Whether the graph has priors: then its solution is expressed in the world frame.
    pub fn has_priors(&self) -> bool {
        !(self.pose_priors.is_empty() && self.position_priors.is_empty())
    }

    /// Internal index of the world pose of a graph made by [`PoseGraph::with_world`].
    pub fn world(&self) -> Option<usize> {
        self.world
    }

    /// Number of translation nodes, $n + K$: every pose's position and every landmark. The
    /// translational Laplacian has this size; landmarks come after the poses.
    pub fn translation_nodes(&self) -> usize {
        self.n() + self.landmark_count()
    }

    /// The translation node of a target: poses are `0..n`, landmark `k` is `n + k`.
    pub fn node(&self, target: Target) -> usize {
        match target {
            Target::Pose(j) => j,
            Target::Landmark(k) => self.n() + k,
        }
    }

    /// Adds a landmark id (no-op if it exists) and returns its internal landmark index.
    pub fn add_landmark_id(&mut self, id: u64) -> usize {
        if let Some(&k) = self.landmark_index.get(&id) {
            return k;
        }
        let k = self.landmark_ids.len();
        self.landmark_ids.push(id);
        self.landmark_index.insert(id, k);
        self.landmark_initial.push(None);
        k
    }

    /// Adds a landmark with an initial position (`VERTEX_XY`). Errors if it already has one or
    /// the position is not finite.
    pub fn add_landmark_vertex(&mut self, id: u64, x: f64, y: f64) -> Result<usize> {
        if !(x.is_finite() && y.is_finite()) {
            return Err(self.graph_error(format!("landmark {id}: position is not finite")));
        }
        let k = self.add_landmark_id(id);
        if self.landmark_initial[k].is_some() {
            return Err(self.graph_error(format!("landmark {id} is defined twice")));
        }
        self.landmark_initial[k] = Some((x, y));
        Ok(k)
    }

    /// Adds the observation of landmark `landmark` from pose `pose`: its position
    /// $(dx, dy)$ in the pose's frame with information `[I11, I12, I22]`. Unknown ids are
    /// added (the pose to the poses, the landmark to the landmarks). Returns the observation's
    /// index.
    ///
    /// # Errors
    /// [`Error::InvalidEdge`] (index: the observation's) for non-finite values, an information
    /// matrix that is not positive definite, or magnitudes beyond double precision.
    pub fn add_observation(&mut self, pose: u64, landmark: u64, dx: f64, dy: f64, information: [f64; 3]) -> Result<usize> {
        let index = self.observations.len();
        let nu = observation_weight(dx, dy, information).map_err(|message| Error::InvalidEdge { kind: "observation", index, message })?;
        let i = self.add_id(pose);
        let k = self.add_landmark_id(landmark);
        self.observations.push(Observation { i, target: Target::Landmark(k), dx, dy, information, nu });
        Ok(index)
    }

    /// Adds a prior on pose `id` in the world frame (`EDGE_PRIOR_SE2`). The pose is added if
    /// it is new.
    ///
    /// # Errors
    /// [`Error::InvalidEdge`] (index: the prior's) as for [`PoseGraph::add_edge`].
    pub fn add_pose_prior(&mut self, id: u64, x: f64, y: f64, theta: f64, weights: Weights) -> Result<usize> {
        let index = self.pose_priors.len();
        let (information, kappa, tau) =
            edge_weights(x, y, theta, weights).map_err(|message| Error::InvalidEdge { kind: "pose prior", index, message })?;
        let pose = self.add_id(id);
        self.pose_priors.push(PosePrior { pose, x, y, theta, information, kappa, tau });
        Ok(index)
    }

    /// Adds a prior on the position of pose `id` in the world frame (`EDGE_PRIOR_SE2_XY`).
    ///
    /// # Errors
    /// [`Error::InvalidEdge`] (index: the prior's) as for [`PoseGraph::add_observation`].
    pub fn add_position_prior(&mut self, id: u64, x: f64, y: f64, information: [f64; 3]) -> Result<usize> {
        let index = self.position_priors.len();
        let nu = observation_weight(x, y, information).map_err(|message| Error::InvalidEdge { kind: "position prior", index, message })?;
        let pose = self.add_id(id);
        self.position_priors.push(PositionPrior { pose, x, y, information, nu });
        Ok(index)
    }

    /// The graph the solver sees for a graph with priors: one more pose, the world pose, at
    /// internal index $n$ (its id is one no pose uses), from which every pose prior is an
    /// edge and every position prior an observation of the pose's position
    /// ([`Target::Pose`]). Its optimum with the world pose moved to the identity is the
    /// optimum of the priors' objective. A graph without priors is returned as it is.
    pub fn with_world(&self) -> PoseGraph {
        if !self.has_priors() || self.world.is_some() {
            return self.clone();
        }
        let mut out = self.clone();
        let id = (0..=u64::MAX).rev().find(|id| !self.index.contains_key(id)).expect("fewer than 2^64 poses");
        let w = out.n();
        out.ids.push(id);
        out.index.insert(id, w);
        out.initial.push(Some(Pose::IDENTITY));
        out.world = Some(w);
        // Landmark nodes come after the poses: their targets are by landmark index, so
        // appending a pose changes nothing for them.
        for p in &self.pose_priors {
            out.edges.push(Edge {
                i: w,
                j: p.pose,
                dx: p.x,
                dy: p.y,
                dtheta: p.theta,
                information: p.information,
                kappa: p.kappa,
                tau: p.tau,
            });
        }
        for p in &self.position_priors {
            out.observations.push(Observation {
                i: w,
                target: Target::Pose(p.pose),
                dx: p.x,
                dy: p.y,
                information: p.information,
                nu: p.nu,
            });
        }
        out.pose_priors.clear();
        out.position_priors.clear();
        out
    }

    /// Checks that the graph can be solved: at least one edge, at most one fixed pose, no
    /// [`PoseDefect`] (a fixed pose that does not exist, a pose without measurements), weights
    /// within [`MAX_WEIGHT_RATIO`] of each other, and connected. Runs in $O(n + m)$.
    ///
    /// # Errors
    /// [`Error::InvalidGraph`] naming the first problem found, in that order: for a
    /// disconnected graph, one pose from each of two components.
    pub fn validate(&self) -> Result<()> {
        if self.edges.is_empty() && self.observations.is_empty() && !self.has_priors() {
            return Err(self.graph_error(format!(
                "the graph has no measurements ({} poses, 0 edges); nothing to optimize",
                self.n()
            )));
        }
        if self.has_priors() && !self.fixed.is_empty() {
            return Err(self.graph_error(format!(
                "FIX {} and priors: the priors place the poses in the world frame, so no pose can be \
                 fixed as well (drop the FIX line or the priors)",
                self.ids[self.fixed[0]]
            )));
        }
        if let [first, second, ..] = self.fixed[..] {
            return Err(self.graph_error(format!(
                "only one fixed pose (the gauge anchor) is supported: pose {} and pose {} are both fixed",
                self.ids[first], self.ids[second]
            )));
        }
        match self.pose_defect() {
            Some(PoseDefect::NoSuchFixedPose(k)) => {
                return Err(self.graph_error(format!("FIX {}: no such pose", self.ids[k])));
            }
            Some(PoseDefect::Isolated(k)) => {
                return Err(self.graph_error(format!(
                    "pose {} has no measurements: it is isolated (the graph is disconnected)",
                    self.ids[k]
                )));
            }
            None => {}
        }
        // Double precision cannot resolve weights spread over more than ~15 orders of magnitude
        // within one graph: eliminating a pose then cancels its small weights entirely.
        if let Some(k) = self.unobserved_landmark() {
            return Err(self.graph_error(format!(
                "landmark {} is never observed: its position is unobservable",
                self.landmark_ids[k]
            )));
        }
        let kappas = self.edges.iter().map(|e| e.kappa).chain(self.pose_priors.iter().map(|p| p.kappa));
        let taus = self
            .edges
            .iter()
            .map(|e| e.tau)
            .chain(self.observations.iter().map(|o| o.nu))
            .chain(self.pose_priors.iter().map(|p| p.tau))
            .chain(self.position_priors.iter().map(|p| p.nu));
        let spread = |w: &mut dyn Iterator<Item = f64>| w.fold((f64::INFINITY, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
        for (what, (lo, hi)) in [("kappa", spread(&mut kappas.clone())), ("tau", spread(&mut taus.clone()))] {
            if lo.is_finite() && hi / lo > MAX_WEIGHT_RATIO {
                return Err(self.graph_error(format!(
                    "the {what} weights span {lo:e} to {hi:e}, more than {MAX_WEIGHT_RATIO:e} apart: \
                     beyond what double precision can solve"
                )));
            }
        }
        let component = self.component_labels();
        if let Some(other) = component.iter().position(|&c| c != component[0]) {
            let components = count_components(&component);
            let landmarks = if self.landmark_count() > 0 {
                format!(", {} landmarks, {} observations", self.landmark_count(), self.observations.len())
            } else {
                String::new()
            };
            return Err(self.graph_error(format!(
                "the graph is disconnected: pose {} and {} are not connected by any chain of \
                 measurements ({components} connected components, {} poses, {} edges{landmarks}); the \
                 relative placement of the components is unobservable",
                self.ids[0],
                self.node_name(other),
                self.n(),
                self.m()
            )));
        }
        Ok(())
    }

    /// "pose 7", "landmark 3" or "the world pose" for a node of [`Self::component_labels`].
    fn node_name(&self, node: usize) -> String {
        let n = self.n();
        if Some(node) == self.world {
            "the world pose (the priors)".to_string()
        } else if node < n {
            format!("pose {}", self.ids[node])
        } else if node < n + self.landmark_count() {
            format!("landmark {}", self.landmark_ids[node - n])
        } else {
            "the world pose (the priors)".to_string()
        }
    }

    /// The first landmark (internal index) that no observation sees.
    fn unobserved_landmark(&self) -> Option<usize> {
        let mut seen = vec![false; self.landmark_count()];
        for o in &self.observations {
            if let Target::Landmark(k) = o.target {
                seen[k] = true;
            }
        }
        seen.iter().position(|&s| !s)
    }

    /// The first pose, in internal index order (the order of first appearance), that makes the
    /// graph unsolvable on its own: the fixed pose if it has neither a vertex nor a measurement,
    /// else any pose without a measurement.
    pub(crate) fn pose_defect(&self) -> Option<PoseDefect> {
        let mut measured = vec![false; self.n()];
        for e in &self.edges {
            measured[e.i] = true;
            measured[e.j] = true;
        }
        for o in &self.observations {
            measured[o.i] = true;
            if let Target::Pose(j) = o.target {
                measured[j] = true;
            }
        }
        for p in self.pose_priors.iter().map(|p| p.pose).chain(self.position_priors.iter().map(|p| p.pose)) {
            measured[p] = true;
        }
        if let Some(k) = self.fixed().filter(|&k| !measured[k] && self.initial[k].is_none()) {
            return Some(PoseDefect::NoSuchFixedPose(k));
        }
        measured.iter().position(|&m| !m).map(PoseDefect::Isolated)
    }

    /// Number of connected components of the undirected graph.
    pub fn connected_components(&self) -> usize {
        count_components(&self.component_labels())
    }

    /// For every pose, a representative of its connected component (poses `a`, `b` are
    /// connected iff their labels are equal; a representative is labelled by itself).
    ///
    /// The nodes are the poses, then the landmarks, then (for a graph with priors not yet
    /// turned into a world pose) one node for the world that the priors connect to.
    fn component_labels(&self) -> Vec<usize> {
        let nt = self.translation_nodes();
        let world = nt; // only used when there are priors
        let priors = self.pose_priors.iter().map(|p| p.pose).chain(self.position_priors.iter().map(|p| p.pose));
        let nodes = nt + usize::from(self.has_priors());
        component_labels(
            nodes,
            self.edges
                .iter()
                .map(|e| (e.i, e.j))
                .chain(self.observations.iter().map(|o| (o.i, self.node(o.target))))
                .chain(priors.map(|p| (world, p))),
        )
    }

    fn graph_error(&self, message: String) -> Error {
        Error::InvalidGraph { source_name: self.name.clone(), message }
    }
}

/// For every one of `n` poses, a representative of its connected component in the graph of
/// `edges` (poses `a`, `b` are connected iff their labels are equal; a representative is
/// labelled by itself). Union-find with path halving.
pub(crate) fn component_labels(n: usize, edges: impl Iterator<Item = (usize, usize)>) -> Vec<usize> {
    let mut parent: Vec<usize> = (0..n).collect();
    for (i, j) in edges {
        let (a, b) = (find(&mut parent, i), find(&mut parent, j));
        if a != b {
            parent[a] = b;
        }
    }
    (0..n).map(|k| find(&mut parent, k)).collect()
}

/// The representative of `a` in a union-find forest, halving the path on the way.
pub(crate) fn find(parent: &mut [usize], mut a: usize) -> usize {
    while parent[a] != a {
        parent[a] = parent[parent[a]];
        a = parent[a];
    }
    a
}

/// The number of components of [`PoseGraph::component_labels`]' labels (the self-labelled
/// representatives).
fn count_components(labels: &[usize]) -> usize {
    labels.iter().enumerate().filter(|&(k, &c)| c == k).count()
}
