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
/// Returns a human-readable reason on failure.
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
            if let Some(v) = info.iter().find(|v| !v.is_finite()) {
                return Err(format!("information matrix has a non-finite entry ({v})"));
            }
            let [a, b, c, d, e, f] = info;
            // Sylvester's criterion on the full 3x3 matrix [[a b c] [b d e] [c e f]].
            let m2 = a * d - b * b;
            let m3 = a * (d * f - e * e) - b * (b * f - e * c) + c * (b * e - d * c);
            if !(a > 0.0 && m2 > 0.0 && m3 > 0.0) {
                return Err(format!(
                    "information matrix is not positive definite: \
                     [{a:e} {b:e} {c:e}; {b:e} {d:e} {e:e}; {c:e} {e:e} {f:e}]"
                ));
            }
            // trace of the inverse of [[a b] [b d]] is (a + d) / (a d - b^2).
            let tau = 2.0 * m2 / (a + d);
            let kappa = 2.0 * f;
            if !(tau.is_finite() && tau > 0.0 && kappa.is_finite()) {
                return Err("information matrix gives non-finite weights".to_string());
            }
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

/// Rejects measurements whose terms of the objective overflow double precision
/// ($\tau|t|^2$ or $\kappa$ beyond $10^{150}$, leaving room for sums over many edges).
fn check_magnitude(dx: f64, dy: f64, kappa: f64, tau: f64) -> std::result::Result<(), String> {
    const LIMIT: f64 = 1e150;
    let term = tau * (dx * dx + dy * dy);
    if !(term.is_finite() && term < LIMIT && kappa < LIMIT && tau < LIMIT) {
        return Err(format!(
            "measurement too large for double precision: tau*|t|^2 = {term:e}, kappa = {kappa:e} \
             (limit {LIMIT:e})"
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
    fixed: Option<usize>,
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

    /// Internal index of the first pose declared fixed (`FIX id`), if any. It does not change the
    /// optimum; the output is expressed in the gauge where this pose keeps its initial estimate.
    pub fn fixed(&self) -> Option<usize> {
        self.fixed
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

    /// Declares a pose fixed (gauge anchor). Adds the id if it is new.
    pub fn fix(&mut self, id: u64) -> usize {
        let k = self.add_id(id);
        if self.fixed.is_none() {
            self.fixed = Some(k);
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

    /// Appends a measurement that is already checked and weighted (an edge of another graph,
    /// re-indexed): no validation, weights kept bitwise.
    pub(crate) fn push_edge(&mut self, edge: Edge) {
        debug_assert!(edge.i < self.n() && edge.j < self.n() && edge.i != edge.j);
        self.edges.push(edge);
    }

    /// Checks that the graph can be solved: at least one edge, weights within
    /// [`MAX_WEIGHT_RATIO`] of each other, and connected.
    pub fn validate(&self) -> Result<()> {
        if self.edges.is_empty() {
            return Err(self.graph_error(format!(
                "the graph has no measurements ({} poses, 0 edges); nothing to optimize",
                self.n()
            )));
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
        let components = self.connected_components();
        if components > 1 {
            return Err(self.graph_error(format!(
                "the graph is disconnected: {components} connected components \
                 ({} poses, {} edges); the relative placement of the components is unobservable",
                self.n(),
                self.m()
            )));
        }
        Ok(())
    }

    /// Number of connected components of the undirected graph.
    pub fn connected_components(&self) -> usize {
        let n = self.n();
        let mut parent: Vec<usize> = (0..n).collect();
        fn find(parent: &mut [usize], mut a: usize) -> usize {
            while parent[a] != a {
                parent[a] = parent[parent[a]];
                a = parent[a];
            }
            a
        }
        let mut components = n;
        for e in &self.edges {
            let (a, b) = (find(&mut parent, e.i), find(&mut parent, e.j));
            if a != b {
                parent[a] = b;
                components -= 1;
            }
        }
        components
    }

    fn graph_error(&self, message: String) -> Error {
        Error::InvalidGraph { source_name: self.name.clone(), message }
    }
}
