//! The predicted cost of adding a measurement to a least-squares optimum: its innovation.
//!
//! Near the optimum $p^\star$ of a least-squares problem the objective is
//! $f^\star + \xi^{\mathsf T}\Lambda\xi$ with $\Lambda = \tfrac12\nabla^2 f$ the information
//! ([`crate::uncertainty::information`], body-frame coordinates, the gauge pose fixed). An edge
//! added to the problem has the whitened residual $r + J\xi$ to first order ($r \in \mathbb{R}^4$:
//! the real and imaginary parts of $\sqrt{\kappa_e}(x_i\tilde x_{ij} - x_j)$ and of
//! $\sqrt{\tau_e}(\rho_j - \rho_i - x_i\tilde\rho_{ij})$, so $|r|^2 = r_e^2$ of [`super::residual`]),
//! and the new optimum's objective exceeds $f^\star$ by
//! $$\min_\xi\;\xi^{\mathsf T}\Lambda\xi + |r + J\xi|^2 = r^{\mathsf T}(I + J\Lambda^{-1}J^{\mathsf T})^{-1}r,$$
//! the innovation of a Kalman update: the residual against its own noise *plus* the
//! uncertainty of the two poses relative to each other. The raw residual $r_e^2$ is the case
//! $\Lambda^{-1} = 0$. An inlier that closes a long, soft loop has a large residual at the
//! optimum without it, but the loop lets its poses move: its innovation is small (MIT with
//! random outliers at rate 0.8, seed 1: lost inliers at $r_e^2 \approx 10^4$ whose exact cost
//! of addition is $0.4\bar c^2$, ranked 24th-75th of 88 by residual).
//!
//! The prediction is first order in the poses (the rotation term is a chord, not an angle), so
//! it ranks candidates; the exact cost is always measured by a solve.
//!
//! Cost: one sparse factorization of $\Lambda$ and four solves per candidate
//! ($\Lambda^{-1}J^{\mathsf T}$, in blocks of [`BLOCK`] candidates); for the edges of the
//! problem ([`deletion_costs`]) one factorization and a selected inversion.

use crate::base::c64;
use crate::linalg::selinv::SelectedInverse;
use crate::linalg::{LowerCsc, SparseLlt};
use crate::model::graph::{Edge, Pose, PoseGraph};
use crate::relaxation::rounding::{complex_unknowns, gauge_pose};
use crate::uncertainty::information::{information_matrix, Unknowns};

/// Candidates whose $\Lambda^{-1}J^{\mathsf T}$ is solved at once (4 right-hand sides each).
pub const BLOCK: usize = 32;

/// Whether the arguments of [`innovations`] and [`deletion_costs`] fit together: `problem` on
/// the poses and landmarks of `graph`, one pose per pose and one position per landmark, every
/// edge index within `graph.edges()`.
fn fits(graph: &PoseGraph, problem: &PoseGraph, poses: &[Pose], landmarks: &[(f64, f64)], edges: &[usize]) -> bool {
    problem.n() == graph.n()
        && problem.landmark_count() == graph.landmark_count()
        && poses.len() == problem.n()
        && landmarks.len() == problem.landmark_count()
        && edges.iter().all(|&e| e < graph.edges().len())
}

/// The innovation of each edge `candidates` (indices into `graph.edges()`) against the
/// least-squares problem `accepted` (a graph on the same poses and landmarks, e.g.
/// [`PoseGraph::with_edges`]) at its optimum `poses`, `landmarks`. `None` when $\Lambda$ is not
/// positive definite there (the poses are not a strict minimum of `accepted`), and when the
/// arguments do not fit together ([`fits`]).
pub fn innovations(graph: &PoseGraph, accepted: &PoseGraph, poses: &[Pose], landmarks: &[(f64, f64)], candidates: &[usize]) -> Option<Vec<f64>> {
    if !fits(graph, accepted, poses, landmarks, candidates) {
        return None;
    }
    let Linearization { rho, x, unknowns, lambda } = Linearization::at(accepted, poses, landmarks);
    let mut llt = SparseLlt::<f64>::with_symbolic(SparseLlt::<f64>::analyze(&lambda, None).ok()?);
    llt.factor(&lambda).ok()?;
    let n = unknowns.count;
    let mut out = Vec::with_capacity(candidates.len());
    for block in candidates.chunks(BLOCK) {
        let rows: Vec<Linearized> = block.iter().map(|&e| Linearized::new(&graph.edges()[e], &rho, &x, &unknowns)).collect();
        // Column 4k + a of the right-hand side: row a of candidate k's J, as a vector of unknowns.
        let mut z = faer::Mat::<f64>::zeros(n, 4 * rows.len());
        for (k, lin) in rows.iter().enumerate() {
            for (a, row) in lin.jacobian.iter().enumerate() {
                for (&v, &value) in lin.vars.iter().zip(row) {
                    if let Some(v) = v {
                        z[(v, 4 * k + a)] += value;
                    }
                }
            }
        }
        llt.solve_in_place(z.as_mut());
        for (k, lin) in rows.iter().enumerate() {
            // M = I + J Lambda^-1 J^T, from the rows of Z = Lambda^-1 J^T at the edge's unknowns.
            let mut m = [[0.0; 4]; 4];
            for (a, row) in lin.jacobian.iter().enumerate() {
                for (b, entry) in m[a].iter_mut().enumerate() {
                    *entry = f64::from(u8::from(a == b)) + lin.vars.iter().zip(row).filter_map(|(v, &j)| v.map(|v| j * z[(v, 4 * k + b)])).sum::<f64>();
                }
            }
            out.push(quadratic_inverse(&m, &lin.residual)?);
        }
    }
    Some(out)
}

/// The predicted fall of the objective of `problem` (at its optimum `poses`, `landmarks`) when
/// each edge `members` (indices into `graph.edges()`, edges *of* `problem`) leaves it:
/// $r^{\mathsf T}(I - J\Lambda^{-1}J^{\mathsf T})^{-1}r$ with $\Lambda$ the information of `problem`,
/// which includes the edge (the deletion formula: what the other measurements pay for it,
/// its own residual included). An edge the map bends to fits at a small residual but costs
/// the rest of the map: this is large for it. The edge joins two poses of the problem, so its
/// $6\times6$ block of $\Lambda^{-1}$ lies on the factor's pattern: one factorization and a
/// selected inversion ([`crate::linalg::selinv`]) serve every edge. `None` as for
/// [`innovations`]; an edge whose removal would leave a pose unconstrained (a bridge) gets
/// `f64::INFINITY`.
pub fn deletion_costs(graph: &PoseGraph, problem: &PoseGraph, poses: &[Pose], landmarks: &[(f64, f64)], members: &[usize]) -> Option<Vec<f64>> {
    if !fits(graph, problem, poses, landmarks, members) {
        return None;
    }
    let Linearization { rho, x, unknowns, lambda } = Linearization::at(problem, poses, landmarks);
    let lambda = with_edge_blocks(&lambda, graph, members, &unknowns);
    let sigma = SelectedInverse::of(&lambda, None).ok()?;
    let mut out = Vec::with_capacity(members.len());
    for &e in members {
        let lin = Linearized::new(&graph.edges()[e], &rho, &x, &unknowns);
        let vars: Vec<(usize, usize)> = lin.vars.iter().enumerate().filter_map(|(c, v)| v.map(|v| (c, v))).collect();
        let block = sigma.block(&vars.iter().map(|&(_, v)| v).collect::<Vec<_>>())?;
        let k = vars.len();
        // M = I - J Sigma J^T over the edge's unknowns: positive semidefinite (Sigma contains
        // the edge), singular for a bridge.
        let mut m = [[0.0; 4]; 4];
        for (a, row_a) in lin.jacobian.iter().enumerate() {
            for (b, row_b) in lin.jacobian.iter().enumerate() {
                let mut jsj = 0.0;
                for (p, &(cp, _)) in vars.iter().enumerate() {
                    for (q, &(cq, _)) in vars.iter().enumerate() {
                        jsj += row_a[cp] * block[p * k + q] * row_b[cq];
                    }
                }
                m[a][b] = f64::from(u8::from(a == b)) - jsj;
            }
        }
        out.push(quadratic_inverse(&m, &lin.residual).unwrap_or(f64::INFINITY));
    }
    Some(out)
}

/// A least-squares problem's unknowns at given poses and its information there.
struct Linearization {
    /// Every translation node (poses, the world pose of a graph with priors, landmarks).
    rho: Vec<c64>,
    x: Vec<c64>,
    unknowns: Unknowns,
    /// $\Lambda$ (lower triangle, [`information_matrix`]).
    lambda: LowerCsc<f64>,
}

impl Linearization {
    /// `problem` (with its world pose when it has priors) at `poses`, `landmarks`, the gauge
    /// pose held fixed.
    fn at(problem: &PoseGraph, poses: &[Pose], landmarks: &[(f64, f64)]) -> Self {
        let extended = problem.with_world();
        let (rho, x) = complex_unknowns(&extended, poses, landmarks);
        let unknowns = Unknowns::new(&extended, gauge_pose(&extended));
        let lambda = information_matrix(&extended, &rho, &x, &unknowns);
        Linearization { rho, x, unknowns, lambda }
    }
}

/// `lambda` with explicit zeros on the whole $6\times6$ block of each edge `members`' two poses
/// (the rotation term couples only the angles, so a pose's position and the other pose's angle
/// need not share an entry), so that selected inversion computes every entry the deletion
/// formula reads.
fn with_edge_blocks(lambda: &LowerCsc<f64>, graph: &PoseGraph, members: &[usize], unknowns: &Unknowns) -> LowerCsc<f64> {
    let f = lambda.as_faer();
    let mut triplets: Vec<(usize, usize, f64)> = Vec::with_capacity(f.compute_nnz() + 21 * members.len());
    for j in 0..lambda.n() {
        triplets.extend(f.row_idx_of_col(j).zip(f.val_of_col(j)).map(|(i, &v)| (i, j, v)));
    }
    for &e in members {
        let edge = &graph.edges()[e];
        let vars: Vec<usize> = [edge.i, edge.j].iter().filter_map(|&p| unknowns.pose[p]).flat_map(|v| v..v + 3).collect();
        for &a in &vars {
            triplets.extend(vars.iter().filter(|&&b| b <= a).map(|&b| (a, b, 0.0)));
        }
    }
    LowerCsc::from_triplets(lambda.n(), triplets)
}

/// An edge's whitened residual and its Jacobian in the unknowns of its two poses.
struct Linearized {
    residual: [f64; 4],
    /// Rows: rotation (real, imaginary), translation (real, imaginary); columns: `vars`.
    jacobian: [[f64; 6]; 4],
    /// The unknowns $(a_i, b_i, \alpha_i, a_j, b_j, \alpha_j)$ (`None` for the gauge pose).
    vars: [Option<usize>; 6],
}

impl Linearized {
    /// With $\xi_i$ acting as $x_i \mapsto x_ie^{\mathrm i\alpha_i}$,
    /// $\rho_i \mapsto \rho_i + x_i(a_i + \mathrm ib_i)$ (module [`crate::uncertainty::information`]):
    /// the chord $c = x_i\tilde x_{ij} - x_j$ has $\partial c/\partial\alpha_i = \mathrm ix_i\tilde x_{ij}$,
    /// $\partial c/\partial\alpha_j = -\mathrm ix_j$; the translation residual $u$ has the columns
    /// $-x_i, -\mathrm ix_i, -\mathrm ix_i\tilde\rho_{ij}$ and $x_j, \mathrm ix_j$.
    fn new(e: &Edge, rho: &[c64], x: &[c64], unknowns: &Unknowns) -> Self {
        let i_unit = c64::new(0.0, 1.0);
        let zero = c64::new(0.0, 0.0);
        let (xi, xj, s) = (x[e.i], x[e.j], e.translation());
        let chord = xi * e.rotation() - xj;
        let u = rho[e.j] - rho[e.i] - xi * s;
        let rotation = [zero, zero, i_unit * xi * e.rotation(), zero, zero, -i_unit * xj];
        let translation = [-xi, -i_unit * xi, -i_unit * xi * s, xj, i_unit * xj, zero];
        let (k, t) = (e.kappa.sqrt(), e.tau.sqrt());
        let mut jacobian = [[0.0; 6]; 4];
        for c in 0..6 {
            jacobian[0][c] = k * rotation[c].re;
            jacobian[1][c] = k * rotation[c].im;
            jacobian[2][c] = t * translation[c].re;
            jacobian[3][c] = t * translation[c].im;
        }
        let at = |p: usize, d: usize| unknowns.pose[p].map(|v| v + d);
        Linearized {
            residual: [k * chord.re, k * chord.im, t * u.re, t * u.im],
            jacobian,
            vars: [at(e.i, 0), at(e.i, 1), at(e.i, 2), at(e.j, 0), at(e.j, 1), at(e.j, 2)],
        }
    }
}

/// $r^{\mathsf T}M^{-1}r$ for a symmetric positive definite $4\times4$ $M$ (dense Cholesky);
/// `None` if a pivot is not positive (relative to its diagonal entry, beyond round-off).
fn quadratic_inverse(m: &[[f64; 4]; 4], r: &[f64; 4]) -> Option<f64> {
    let mut l = [[0.0; 4]; 4];
    for j in 0..4 {
        let d = m[j][j] - (0..j).map(|k| l[j][k] * l[j][k]).sum::<f64>();
        // Relative to the diagonal: a pivot at round-off is a singular matrix (a bridge).
        if !(d > 1e-9 * m[j][j]) {
            return None;
        }
        l[j][j] = d.sqrt();
        for i in j + 1..4 {
            l[i][j] = (m[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>()) / l[j][j];
        }
    }
    // |L^-1 r|^2.
    let mut y = [0.0; 4];
    for i in 0..4 {
        y[i] = (r[i] - (0..i).map(|k| l[i][k] * y[k]).sum::<f64>()) / l[i][i];
    }
    Some(y.iter().map(|v| v * v).sum())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::graph::Weights;

    /// A ring of `n` poses, each odometry edge `(1, 0, 2 pi / n)` with weights (kappa, tau),
    /// with the ring's closing edge left out of the accepted graph.
    fn ring(n: u64, closing: (f64, f64, f64)) -> PoseGraph {
        let mut g = PoseGraph::new("ring");
        for id in 0..n {
            g.add_vertex(id, Pose::IDENTITY).unwrap();
        }
        let step = std::f64::consts::TAU / n as f64;
        for id in 0..n - 1 {
            g.add_edge(id, id + 1, 1.0, 0.0, step, Weights::KappaTau { kappa: 50.0, tau: 20.0 }).unwrap();
        }
        g.add_edge(n - 1, 0, closing.0, closing.1, closing.2, Weights::KappaTau { kappa: 50.0, tau: 20.0 }).unwrap();
        g
    }

    /// The chain's optimum without the closing edge: the odometry composed.
    fn chain_poses(n: u64) -> Vec<Pose> {
        let step = std::f64::consts::TAU / n as f64;
        let mut poses = vec![Pose::IDENTITY];
        for _ in 1..n {
            let p = *poses.last().unwrap();
            poses.push(Pose { x: p.x + p.theta.cos(), y: p.y + p.theta.sin(), theta: p.theta + step });
        }
        poses
    }

    #[test]
    fn the_innovation_is_the_exact_cost_of_a_linear_measurement_and_below_the_residual() {
        // A chain whose closing edge is off by a small translation: the cost of adding it is
        // nearly quadratic, so the innovation must match the exact increase of the optimum
        // (measured by solving), and lie far below the raw residual (a long, soft loop).
        let n = 12;
        let graph = ring(n, (1.0 + 0.3, 0.2, std::f64::consts::TAU / n as f64 + 0.01));
        let m = graph.m();
        let mut keep = vec![true; m];
        keep[m - 1] = false;
        let accepted = graph.with_edges(&keep).unwrap();
        let poses = chain_poses(n);
        let r2 = crate::robust::residual::residuals(&graph, &poses)[m - 1];
        let predicted = innovations(&graph, &accepted, &poses, &[], &[m - 1]).unwrap()[0];
        let exact = crate::solve(&graph, &crate::Options::default()).unwrap();
        let f_exact: f64 = crate::robust::residual::residuals(&graph, &exact.poses).iter().sum();
        // The chain alone fits its odometry exactly (objective 0).
        assert!(exact.report.certified);
        assert!((predicted - f_exact).abs() < 0.02 * f_exact, "predicted {predicted}, exact {f_exact}");
        assert!(predicted < 0.5 * r2, "predicted {predicted} vs residual {r2}");
        // Arguments that do not fit together are refused, not indexed out of range.
        assert!(innovations(&graph, &accepted, &poses, &[], &[m]).is_none());
        assert!(innovations(&graph, &accepted, &poses[..2], &[], &[m - 1]).is_none());
        assert!(deletion_costs(&graph, &graph, &poses, &[], &[m]).is_none());
        assert!(deletion_costs(&graph, &graph, &poses[..2], &[], &[0]).is_none());
    }

    #[test]
    fn the_innovation_matches_a_dense_formula() {
        // J and Lambda written out densely on a five-pose chain (gauge pose 0), against the
        // sparse computation, for a non-consecutive edge at a non-zero residual.
        let graph = ring(5, (0.5, -0.7, 0.4));
        let m = graph.m();
        let mut keep = vec![true; m];
        keep[m - 1] = false;
        let accepted = graph.with_edges(&keep).unwrap();
        let poses = chain_poses(5);
        let Linearization { rho, x, unknowns, lambda } = Linearization::at(&accepted, &poses, &[]);
        let lambda = dense(&lambda);
        let lin = Linearized::new(&graph.edges()[m - 1], &rho, &x, &unknowns);
        let d = unknowns.count;
        let mut jd = vec![vec![0.0; d]; 4];
        for a in 0..4 {
            for (v, &value) in lin.vars.iter().zip(&lin.jacobian[a]) {
                if let Some(v) = v {
                    jd[a][*v] += value;
                }
            }
        }
        // Lambda^-1 J^T by dense Gaussian elimination.
        let mut mm = [[0.0; 4]; 4];
        let inv_cols: Vec<Vec<f64>> = (0..4).map(|a| dense_solve(&lambda, &jd[a])).collect();
        for a in 0..4 {
            for b in 0..4 {
                mm[a][b] = f64::from(u8::from(a == b)) + (0..d).map(|v| jd[a][v] * inv_cols[b][v]).sum::<f64>();
            }
        }
        let dense = quadratic_inverse(&mm, &lin.residual).unwrap();
        let sparse = innovations(&graph, &accepted, &poses, &[], &[m - 1]).unwrap()[0];
        assert!((dense - sparse).abs() < 1e-9 * dense, "dense {dense}, sparse {sparse}");
        // r is the whitened residual of residual::residuals.
        let r2 = crate::robust::residual::residuals(&graph, &poses)[m - 1];
        assert!((lin.residual.iter().map(|v| v * v).sum::<f64>() - r2).abs() < 1e-9 * r2);
    }

    /// The symmetric matrix whose lower triangle `a` holds.
    fn dense(a: &crate::linalg::LowerCsc<f64>) -> Vec<Vec<f64>> {
        let f = a.as_faer();
        let mut d = vec![vec![0.0; a.n()]; a.n()];
        for j in 0..a.n() {
            for (i, &v) in f.row_idx_of_col(j).zip(f.val_of_col(j)) {
                d[i][j] = v;
                d[j][i] = v;
            }
        }
        d
    }

    /// Solves the dense system `a z = b` by Gaussian elimination with partial pivoting.
    fn dense_solve(a: &[Vec<f64>], b: &[f64]) -> Vec<f64> {
        let n = b.len();
        let mut m: Vec<Vec<f64>> = a.iter().zip(b).map(|(row, &v)| row.iter().copied().chain([v]).collect()).collect();
        for c in 0..n {
            let p = (c..n).max_by(|&i, &j| m[i][c].abs().total_cmp(&m[j][c].abs())).unwrap();
            m.swap(c, p);
            for r in 0..n {
                if r != c {
                    let f = m[r][c] / m[c][c];
                    for k in c..=n {
                        m[r][k] -= f * m[c][k];
                    }
                }
            }
        }
        (0..n).map(|r| m[r][n] / m[r][r]).collect()
    }

    #[test]
    fn the_deletion_cost_is_the_exact_fall_of_the_objective() {
        // The ring with its closing edge in the problem: removing it lets the chain relax to
        // its odometry (objective 0), so the fall is the whole optimum's objective.
        let n = 12;
        let graph = ring(n, (1.0 + 0.3, 0.2, std::f64::consts::TAU / n as f64 + 0.01));
        let m = graph.m();
        let full = crate::solve(&graph, &crate::Options::default()).unwrap();
        let f: f64 = crate::robust::residual::residuals(&graph, &full.poses).iter().sum();
        let costs = deletion_costs(&graph, &graph, &full.poses, &[], &[m - 1, 0]).unwrap();
        assert!((costs[0] - f).abs() < 0.02 * f, "predicted {}, exact {f}", costs[0]);
        // An odometry edge of the ring is no bridge either: removing it also frees the ring.
        assert!((costs[1] - f).abs() < 0.02 * f, "predicted {}, exact {f}", costs[1]);
        // A bridge: a pose hanging off the ring by one edge.
        let mut g = graph.clone();
        g.add_vertex(99, Pose { x: 5.0, y: 5.0, theta: 0.3 }).unwrap();
        g.add_edge(3, 99, 1.0, 0.0, 0.0, Weights::KappaTau { kappa: 50.0, tau: 20.0 }).unwrap();
        let s = crate::solve(&g, &crate::Options::default()).unwrap();
        let bridge = deletion_costs(&g, &g, &s.poses, &[], &[g.m() - 1]).unwrap();
        assert_eq!(bridge[0], f64::INFINITY);
    }

    #[test]
    fn the_same_residual_costs_less_across_a_longer_loop() {
        // The closing edge off by the same 0.5 m: the longer the chain, the more its poses can
        // absorb, so the smaller the innovation (while the raw residual stays the same).
        let costs: Vec<f64> = [6u64, 24].iter().map(|&n| {
            let graph = ring(n, (1.0 + 0.5, 0.0, std::f64::consts::TAU / n as f64));
            let m = graph.m();
            let mut keep = vec![true; m];
            keep[m - 1] = false;
            innovations(&graph, &graph.with_edges(&keep).unwrap(), &chain_poses(n), &[], &[m - 1]).unwrap()[0]
        }).collect();
        assert!(costs[1] < costs[0], "{costs:?}");
    }
}
