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
    /// Measured rotation $\tilde x_{ij} = e^{\mathrm i\,d\theta}$.
    pub fn rotation(&self) -> c64 {
        c64::new(self.dtheta.cos(), self.dtheta.sin())
    }

    /// Measured translation $\tilde\rho_{ij} = dx + \mathrm i\,dy$.
    pub fn translation(&self) -> c64 {
        c64::new(self.dx, self.dy)
    }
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
            check_magnitude(dx, dy, kappa, tau)?;
            Ok((info, kappa, tau))
        }
        Weights::KappaTau { kappa, tau } => {
            if !(kappa.is_finite() && kappa > 0.0 && tau.is_finite() && tau > 0.0) {
                return Err(format!("weights must be finite and positive: kappa={kappa:e} tau={tau:e}"));
            }
            check_magnitude(dx, dy, kappa, tau)?;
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
/// their products underflow ($\kappa$ or $\tau$ below [`MIN_WEIGHT`]).
fn check_magnitude(dx: f64, dy: f64, kappa: f64, tau: f64) -> std::result::Result<(), String> {
    let term = tau * (dx * dx + dy * dy);
    if !(term.is_finite() && term < MAX_TERM && kappa < MAX_TERM) {
        return Err(format!(
            "measurement too large for double precision: tau*|t|^2 = {term:e}, kappa = {kappa:e} \
             (limit {MAX_TERM:e})"
        ));
    }
    if !(kappa >= MIN_WEIGHT && tau >= MIN_WEIGHT) {
        return Err(format!(
            "measurement weights too small for double precision: kappa = {kappa:e}, tau = {tau:e} \
             (limit {MIN_WEIGHT:e})"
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
                index,
                message: format!("self-loop on pose {from}"),
            });
        }
        let (information, kappa, tau) = edge_weights(dx, dy, dtheta, weights)
            .map_err(|message| Error::InvalidEdge { index, message })?;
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
            return Err(Error::InvalidEdge { index: self.m(), message: format!("{} weights for {} edges", weights.len(), self.m()) });
        }
        let mut out = self.clone();
        for (index, (e, &(kappa, tau))) in out.edges.iter_mut().zip(weights).enumerate() {
            let (information, kappa, tau) = edge_weights(e.dx, e.dy, e.dtheta, Weights::KappaTau { kappa, tau })
                .map_err(|message| Error::InvalidEdge { index, message })?;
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
            return Err(Error::InvalidEdge { index: self.m(), message: format!("{} flags for {} edges", keep.len(), self.m()) });
        }
        Ok(PoseGraph {
            name: self.name.clone(),
            ids: self.ids.clone(),
            index: self.index.clone(),
            initial: self.initial.clone(),
            edges: self.edges.iter().zip(keep).filter(|(_, &k)| k).map(|(e, _)| *e).collect(),
            fixed: self.fixed.clone(),
        })
    }

    /// Appends a measurement that is already checked and weighted (an edge of another graph,
    /// re-indexed): no validation, weights kept bitwise.
    pub(crate) fn push_edge(&mut self, edge: Edge) {
        debug_assert!(edge.i < self.n() && edge.j < self.n() && edge.i != edge.j);
        self.edges.push(edge);
    }

    /// Checks that the graph can be solved: at least one edge, at most one fixed pose, no
    /// [`PoseDefect`] (a fixed pose that does not exist, a pose without measurements), weights
    /// within [`MAX_WEIGHT_RATIO`] of each other, and connected. Runs in $O(n + m)$.
    ///
    /// # Errors
    /// [`Error::InvalidGraph`] naming the first problem found, in that order: for a
    /// disconnected graph, one pose from each of two components.
    pub fn validate(&self) -> Result<()> {
        if self.edges.is_empty() {
            return Err(self.graph_error(format!(
                "the graph has no measurements ({} poses, 0 edges); nothing to optimize",
                self.n()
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
        let kappas = self.edges.iter().map(|e| e.kappa);
        let taus = self.edges.iter().map(|e| e.tau);
        let spread = |w: &mut dyn Iterator<Item = f64>| w.fold((f64::INFINITY, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
        for (what, (lo, hi)) in [("kappa", spread(&mut kappas.clone())), ("tau", spread(&mut taus.clone()))] {
            if hi / lo > MAX_WEIGHT_RATIO {
                return Err(self.graph_error(format!(
                    "the {what} weights span {lo:e} to {hi:e}, more than {MAX_WEIGHT_RATIO:e} apart: \
                     beyond what double precision can solve"
                )));
            }
        }
        let component = self.component_labels();
        if let Some(other) = component.iter().position(|&c| c != component[0]) {
            let components = count_components(&component);
            return Err(self.graph_error(format!(
                "the graph is disconnected: pose {} and pose {} are not connected by any chain of \
                 measurements ({components} connected components, {} poses, {} edges); the relative \
                 placement of the components is unobservable",
                self.ids[0],
                self.ids[other],
                self.n(),
                self.m()
            )));
        }
        Ok(())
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
    fn component_labels(&self) -> Vec<usize> {
        component_labels(self.n(), self.edges.iter().map(|e| (e.i, e.j)))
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
