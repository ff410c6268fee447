//! Rounding (Algorithm 2), translations (Eq. 12), the gauge of the output, and the objective.

use crate::model::graph::{Pose, PoseGraph};
use crate::linalg::{c64, CMat};
use crate::model::problem::DataMatrix;

/// Algorithm 2: the left singular vector of $Y$ for its largest singular value, each entry
/// normalized to $|x_i| = 1$. Computed as $x = Yu$ with $u$ the top eigenvector of the
/// $r\times r$ Gram matrix $Y^HY$.
pub fn round_rotations(y: &CMat) -> Vec<c64> {
    let r = y.ncols();
    let g = y.gram();
    let gm = faer::Mat::<c64>::from_fn(r, r, |a, b| g[a * r + b]);
    let u: Vec<c64> = match crate::linalg::small_self_adjoint_eigen(gm.as_ref()) {
        Some((_, vectors)) => (0..r).map(|a| vectors[(a, r - 1)]).collect(),
        None => {
            let mut e = vec![c64::new(0.0, 0.0); r];
            e[0] = c64::new(1.0, 0.0);
            e
        }
    };
    (0..y.nrows())
        .map(|i| {
            let z: c64 = y.row(i).iter().zip(&u).map(|(a, b)| a * b).sum();
            let m = z.norm();
            if m > 0.0 && m.is_finite() {
                z / m
            } else {
                c64::new(1.0, 0.0)
            }
        })
        .collect()
}

/// SE-Sync's rounding (Rosen et al., Algorithm 2) of a factor $Y \in \mathrm{St}(2, r)^n$ in the
/// storage of [`crate::relaxation::manifold::stiefel`]: project onto the top-2 left singular subspace of
/// $Y = [Y_1\cdots Y_n] \in \mathbb{R}^{r\times 2n}$ ($U_2$, top eigenvectors of
/// $YY^T = \sum_i Y_iY_i^T = \Re(Y^HY)$), giving $M_i = U_2^TY_i \in \mathbb{R}^{2\times 2}$;
/// if most $M_i$ have $\det M_i < 0$, reflect them all ($M_i \leftarrow \operatorname{diag}(1, -1)M_i$);
/// then take each nearest rotation, $x_i \propto (m_{11} + m_{22}) + \mathrm i(m_{21} - m_{12})$.
pub fn round_stiefel(y: &CMat) -> Vec<c64> {
    let r = y.ncols();
    let g = y.gram();
    let gm = faer::Mat::<f64>::from_fn(r, r, |a, b| g[a * r + b].re);
    let (u1, u2): (Vec<f64>, Vec<f64>) = match crate::linalg::small_self_adjoint_eigen(gm.as_ref()) {
        Some((_, vectors)) if r >= 2 => (0..r).map(|a| (vectors[(a, r - 1)], vectors[(a, r - 2)])).unzip(),
        _ => ((0..r).map(|a| f64::from(a == 0)).collect(), (0..r).map(|a| f64::from(a == 1)).collect()),
    };
    // M_i = [[u1.a, u1.b], [u2.a, u2.b]] with a = Re y_i, b = -Im y_i.
    let blocks: Vec<[f64; 4]> = (0..y.nrows())
        .map(|i| {
            let mut m = [0.0; 4];
            for ((z, p), q) in y.row(i).iter().zip(&u1).zip(&u2) {
                m[0] += p * z.re;
                m[1] -= p * z.im;
                m[2] += q * z.re;
                m[3] -= q * z.im;
            }
            m
        })
        .collect();
    let negative = blocks.iter().filter(|m| m[0] * m[3] - m[1] * m[2] < 0.0).count();
    let flip = if 2 * negative > blocks.len() { -1.0 } else { 1.0 };
    blocks
        .iter()
        .map(|m| {
            let z = c64::new(m[0] + flip * m[3], flip * m[2] - m[1]);
            let a = z.norm();
            if a > 0.0 && a.is_finite() {
                z / a
            } else {
                c64::new(1.0, 0.0)
            }
        })
        .collect()
}

/// The MLE objective of REFERENCE.tsv evaluated edge by edge:
/// $f = \sum_e \kappa_e|x_i\tilde x_{ij} - x_j|^2 + \tau_e|\rho_j - \rho_i - x_i\tilde\rho_{ij}|^2$,
/// plus $\nu|l - \rho_i - x_i\tilde l|^2$ per observation. `rho` holds every translation node
/// (poses, then landmarks: [`PoseGraph::translation_nodes`]).
pub fn objective(graph: &PoseGraph, rho: &[c64], x: &[c64]) -> f64 {
    let edges: f64 = graph
        .edges()
        .iter()
        .map(|e| {
            let (i, j) = (e.i, e.j);
            let rot = (x[i] * e.rotation() - x[j]).norm_sqr();
            let tr = (rho[j] - rho[i] - x[i] * e.translation()).norm_sqr();
            e.kappa * rot + e.tau * tr
        })
        .sum();
    let observations: f64 = graph
        .observations()
        .iter()
        .map(|o| o.nu * (rho[graph.node(o.target)] - rho[o.i] - x[o.i] * o.translation()).norm_sqr())
        .sum();
    edges + observations
}

/// Optimal translations (Eq. 12) for rotations `x`, then both moved into the graph's gauge
/// ([`gauge`]).
pub fn poses(graph: &PoseGraph, data: &DataMatrix, x: &[c64]) -> (Vec<c64>, Vec<c64>) {
    let mut rho = data.translations(x);
    let mut x = x.to_vec();
    gauge(graph, &mut rho, &mut x);
    (rho, x)
}

/// The complex unknowns of `extended` (a graph after [`PoseGraph::with_world`]) at `poses`
/// (the original graph's) and `landmarks`: the translations of every translation node (the
/// poses, the world pose at the identity if any, then the landmarks) and the rotations.
pub fn complex_unknowns(extended: &PoseGraph, poses: &[Pose], landmarks: &[(f64, f64)]) -> (Vec<c64>, Vec<c64>) {
    let mut x: Vec<c64> = poses.iter().map(|p| p.rotation()).collect();
    let mut rho: Vec<c64> = poses.iter().map(|p| p.translation()).collect();
    if extended.world().is_some() {
        x.push(Pose::IDENTITY.rotation());
        rho.push(Pose::IDENTITY.translation());
    }
    rho.extend(landmarks.iter().map(|&(a, b)| c64::new(a, b)));
    (rho, x)
}

/// The pose that [`gauge`] places: the world pose, else the fixed pose, else the first pose.
pub fn gauge_pose(graph: &PoseGraph) -> usize {
    graph.world().or(graph.fixed()).unwrap_or(0)
}

/// Moves poses (and landmarks: `rho` may hold every translation node) by one rigid motion so
/// that the gauge pose sits at its initial estimate (identity when it has none): the world
/// pose of a graph with priors ([`PoseGraph::with_world`]), else the fixed pose, else the first
/// pose. The objective is invariant under this motion.
pub fn gauge(graph: &PoseGraph, rho: &mut [c64], x: &mut [c64]) {
    let k = gauge_pose(graph);
    let target = graph.initial()[k].unwrap_or(Pose::IDENTITY);
    let xg = target.rotation() * x[k].conj();
    let rg = target.translation() - xg * rho[k];
    for r in rho.iter_mut() {
        *r = xg * *r + rg;
    }
    for z in x.iter_mut() {
        *z *= xg;
    }
}

/// The landmark positions $(x, y)$ in `rho` (every translation node: the $n$ poses first).
pub fn to_landmarks(graph: &PoseGraph, rho: &[c64]) -> Vec<(f64, f64)> {
    rho[graph.n()..].iter().map(|r| (r.re, r.im)).collect()
}

/// Poses from complex translations and rotations.
pub fn to_poses(rho: &[c64], x: &[c64]) -> Vec<Pose> {
    rho.iter().zip(x).map(|(r, z)| Pose::from_complex(*r, *z)).collect()
}
