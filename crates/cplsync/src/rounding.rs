//! Rounding (Algorithm 2), translations (Eq. 12), the gauge of the output, and the objective.

use crate::graph::{Pose, PoseGraph};
use crate::linalg::{c64, CMat};
use crate::problem::DataMatrix;

/// Algorithm 2: the left singular vector of $Y$ for its largest singular value, each entry
/// normalized to $|x_i| = 1$. Computed as $x = Yu$ with $u$ the top eigenvector of the
/// $r\times r$ Gram matrix $Y^HY$.
pub fn round_rotations(y: &CMat) -> Vec<c64> {
    let r = y.ncols();
    let g = y.gram();
    let gm = faer::Mat::<c64>::from_fn(r, r, |a, b| g[a * r + b]);
    let u: Vec<c64> = match gm.self_adjoint_eigen(faer::Side::Lower) {
        Ok(evd) => (0..r).map(|a| evd.U()[(a, r - 1)]).collect(),
        Err(_) => {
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

/// The MLE objective of REFERENCE.tsv evaluated edge by edge:
/// $f = \sum_e \kappa_e|x_i\tilde x_{ij} - x_j|^2 + \tau_e|\rho_j - \rho_i - x_i\tilde\rho_{ij}|^2$.
pub fn objective(graph: &PoseGraph, rho: &[c64], x: &[c64]) -> f64 {
    graph
        .edges()
        .iter()
        .map(|e| {
            let (i, j) = (e.i, e.j);
            let rot = (x[i] * e.rotation() - x[j]).norm_sqr();
            let tr = (rho[j] - rho[i] - x[i] * e.translation()).norm_sqr();
            e.kappa * rot + e.tau * tr
        })
        .sum()
}

/// Optimal translations (Eq. 12) for rotations `x`, then both moved by one rigid motion so that
/// the gauge pose (the fixed pose, else the first pose) sits at its initial estimate (identity
/// when it has none). The objective is invariant under this motion.
pub fn poses(graph: &PoseGraph, data: &DataMatrix, x: &[c64]) -> (Vec<c64>, Vec<c64>) {
    let mut rho = data.translations(x);
    let mut x = x.to_vec();
    let k = graph.fixed().unwrap_or(0);
    let target = graph.initial()[k].unwrap_or(Pose::IDENTITY);
    let xg = target.rotation() * x[k].conj();
    let rg = target.translation() - xg * rho[k];
    for (r, z) in rho.iter_mut().zip(x.iter_mut()) {
        *r = xg * *r + rg;
        *z *= xg;
    }
    (rho, x)
}

/// Poses from complex translations and rotations.
pub fn to_poses(rho: &[c64], x: &[c64]) -> Vec<Pose> {
    rho.iter().zip(x).map(|(r, z)| Pose::from_complex(*r, *z)).collect()
}
