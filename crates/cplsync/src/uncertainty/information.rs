//! The information matrix of the model at given poses, $\Lambda = \tfrac12\nabla^2 f$, in the
//! poses' body-frame coordinates (g2o's and GTSAM's).
//!
//! # Coordinates
//! A pose $(\rho_i, x_i)$ moves by $\xi_i = (a_i, b_i, \alpha_i)$ as
//! $\rho_i \mapsto \rho_i + x_i(a_i + \mathrm i\,b_i)$, $x_i \mapsto x_i e^{\mathrm i\alpha_i}$
//! (the pose composed on the right with the small motion $(a_i, b_i, \alpha_i)$: g2o's
//! `VertexSE2::oplus`, and to first order GTSAM's `Pose2::retract`); a landmark moves by
//! $(c_k, d_k)$ in the world frame, $l_k \mapsto l_k + c_k + \mathrm i\,d_k$. The gauge pose
//! ([`crate::relaxation::rounding::gauge_pose`]: the world pose, else the fixed pose, else the
//! first) does not move, which fixes the gauge.
//!
//! # Terms
//! With $u_0$ a translation residual and $c = x_i\tilde x_{ij}\bar x_j$, to second order in $\xi$:
//! - rotation, $\kappa|x_i\tilde x_{ij} - x_j|^2 = \kappa(2 - 2\Re(c\,e^{\mathrm i(\alpha_i-\alpha_j)}))$:
//!   $\tfrac12\nabla^2 = \kappa\Re(c)\begin{pmatrix}1&-1\\-1&1\end{pmatrix}$ on $(\alpha_i, \alpha_j)$;
//! - translation, $\tau|u|^2$ with $u = \rho_j - \rho_i - x_i\tilde\rho_{ij}$ (and the same for an
//!   observation $\nu|l - \rho_i - x_i\tilde l|^2$ with the target $l$ a landmark or, for a position
//!   prior, a pose's position): $u = u_0 + J\xi + x_i\tilde\rho_{ij}\alpha_i^2/2 + O(\xi^3)$, so
//!   $\tfrac12\nabla^2 = \tau\big(J^{\mathsf T}J + \Re(\bar u_0 x_i\tilde\rho_{ij})\,e_{\alpha_i}e_{\alpha_i}^{\mathsf T}\big)$,
//!   where the columns of $J$ (as complex numbers) are $-x_i$, $-\mathrm i x_i$, $-\mathrm i x_i\tilde\rho_{ij}$
//!   for $(a_i, b_i, \alpha_i)$ and $t$, $\mathrm i t$ for the target's $(a_j, b_j)$ or $(c_k, d_k)$
//!   ($t = x_j$ for a pose, $1$ for a landmark).
//!
//! This is the exact Hessian, not the Gauss-Newton $J^{\mathsf T}J$: at a minimum it is positive
//! semidefinite, and at a strict one (gauge fixed) definite.

use crate::base::c64;
use crate::linalg::LowerCsc;
use crate::model::graph::{PoseGraph, Target};

/// Where each pose's and landmark's unknowns sit in $\Lambda$: poses first (three each:
/// $a, b, \alpha$), then landmarks (two each: $c, d$); the gauge pose has none.
#[derive(Clone, Debug)]
pub struct Unknowns {
    /// First unknown of each pose (internal index), `None` for the gauge pose.
    pub pose: Vec<Option<usize>>,
    /// First unknown of each landmark (internal landmark index).
    pub landmark: Vec<usize>,
    /// Number of unknowns.
    pub count: usize,
}

impl Unknowns {
    /// The layout for `graph` with pose `gauge` held fixed.
    pub fn new(graph: &PoseGraph, gauge: usize) -> Self {
        let mut next = 0;
        let pose = (0..graph.n())
            .map(|p| {
                (p != gauge).then(|| {
                    next += 3;
                    next - 3
                })
            })
            .collect();
        let landmark = (0..graph.landmark_count())
            .map(|_| {
                next += 2;
                next - 2
            })
            .collect();
        Unknowns { pose, landmark, count: next }
    }

    /// The unknowns of pose `p` ($a, b, \alpha$), each `None` for the gauge pose.
    fn of_pose(&self, p: usize) -> [Option<usize>; 3] {
        match self.pose[p] {
            Some(v) => [Some(v), Some(v + 1), Some(v + 2)],
            None => [None; 3],
        }
    }
}

/// $\Lambda = \tfrac12\nabla^2 f$ (lower triangle) of `graph` (already [`PoseGraph::with_world`]
/// if it has priors) at translations `rho` (every translation node: poses, then landmarks) and
/// rotations `x`, in the coordinates of the module docs.
pub fn information_matrix(graph: &PoseGraph, rho: &[c64], x: &[c64], unknowns: &Unknowns) -> LowerCsc<f64> {
    let mut triplets = Vec::with_capacity(36 * graph.m() + 25 * graph.observations().len());
    // Every pose's and landmark's diagonal block is stored, zeros included (a pose that only
    // ever is a target has no coupling of its rotation with its position), so that its marginal
    // lies on the factor's pattern.
    for p in 0..graph.n() {
        push(&mut triplets, &unknowns.of_pose(p), |_, _| 0.0);
    }
    for &v in &unknowns.landmark {
        push(&mut triplets, &[Some(v), Some(v + 1)], |_, _| 0.0);
    }
    let i_unit = c64::new(0.0, 1.0);
    for e in graph.edges() {
        let (vi, vj) = (unknowns.of_pose(e.i), unknowns.of_pose(e.j));
        let k = e.kappa * (x[e.i] * e.rotation() * x[e.j].conj()).re;
        push(&mut triplets, &[vi[2], vj[2]], |a, b| if a == b { k } else { -k });
        let s = e.translation();
        let u0 = rho[e.j] - rho[e.i] - x[e.i] * s;
        let cols = [-x[e.i], -i_unit * x[e.i], -i_unit * x[e.i] * s, x[e.j], i_unit * x[e.j]];
        push_translation(&mut triplets, &[vi[0], vi[1], vi[2], vj[0], vj[1]], &cols, e.tau, (u0.conj() * x[e.i] * s).re);
    }
    for o in graph.observations() {
        let vi = unknowns.of_pose(o.i);
        let (vt, t) = match o.target {
            Target::Landmark(k) => {
                let v = unknowns.landmark[k];
                ([Some(v), Some(v + 1)], c64::new(1.0, 0.0))
            }
            Target::Pose(j) => {
                let v = unknowns.of_pose(j);
                ([v[0], v[1]], x[j])
            }
        };
        let z = o.translation();
        let u0 = rho[graph.node(o.target)] - rho[o.i] - x[o.i] * z;
        let cols = [-x[o.i], -i_unit * x[o.i], -i_unit * x[o.i] * z, t, i_unit * t];
        push_translation(&mut triplets, &[vi[0], vi[1], vi[2], vt[0], vt[1]], &cols, o.nu, (u0.conj() * x[o.i] * z).re);
    }
    LowerCsc::from_triplets(unknowns.count, triplets)
}

/// A translation term: $w(J^{\mathsf T}J + \text{curvature}\; e_2e_2^{\mathsf T})$ over five unknowns
/// (the observer's $a, b, \alpha$, the target's two), $J$'s columns given as complex numbers.
fn push_translation(
    triplets: &mut Vec<(usize, usize, f64)>,
    vars: &[Option<usize>; 5],
    cols: &[c64; 5],
    w: f64,
    curvature: f64,
) {
    push(triplets, vars, |a, b| {
        let jtj = (cols[a].conj() * cols[b]).re;
        w * (jtj + if a == 2 && b == 2 { curvature } else { 0.0 })
    });
}

/// Adds the local symmetric matrix `h(a, b)` over unknowns `vars` (`None`: held fixed) to the
/// lower triangle: every pair with row $\ge$ column (two local unknowns never share a global
/// one except through a self-loop, where both orders then add up, as they must).
fn push(triplets: &mut Vec<(usize, usize, f64)>, vars: &[Option<usize>], h: impl Fn(usize, usize) -> f64) {
    for (a, va) in vars.iter().enumerate() {
        for (b, vb) in vars.iter().enumerate() {
            if let (Some(va), Some(vb)) = (*va, *vb) {
                if va >= vb {
                    triplets.push((va, vb, h(a, b)));
                }
            }
        }
    }
}
