//! Reductions of a pose graph along its trees: the exact one the solver applies before
//! building the data matrix.
//!
//! # Trees are solved exactly
//! A pose $p$ with exactly one measurement $e$ (a leaf) can take the pose that makes $e$'s
//! residual zero, whatever the other poses are: with $e = (q, p)$, $x_p = x_q\tilde x_{qp}$ and
//! $\rho_p = \rho_q + x_q\tilde\rho_{qp}$ (and the inverse composition for $e = (p, q)$). So removing
//! $p$ and $e$ changes neither the optimal value $f^*$ nor the optimal poses of the rest, and the
//! optimum of the whole graph is the rest's optimum with $p$ placed by that composition.
//! Repeating this (leaves of what remains, until none is left) leaves the graph's *2-core*
//! ([`Core`]): every pose of it has at least two measurements (parallel edges count, since two
//! measurements between the same poses generally disagree). A tree reduces to a single pose
//! with $f^* = 0$; a graph with loops keeps its loops and loses its dangling branches (the
//! dead ends of a trajectory, a star's spokes). Every certificate of the core is therefore a
//! certificate of the whole graph: $f^*(\text{graph}) = f^*(\text{core})$, and the returned
//! poses have the core's objective plus the round-off of the compositions.

use crate::base::c64;
use crate::model::graph::{Edge, PoseGraph};

/// The 2-core of a pose graph, and how to place the pruned poses (module documentation).
pub struct Core {
    /// The core: the poses of the graph that keep at least two measurements after the pruning,
    /// with the graph's ids, in the graph's order, and the measurements among them. A tree's
    /// core is one pose with no measurement.
    pub graph: PoseGraph,
    /// For each pose of the graph (internal index), its index in the core, if it is there.
    pub index: Vec<Option<usize>>,
    /// The pruned poses with the one measurement that places each, in the order they were
    /// pruned (leaves first); [`Core::extend`] places them in the reverse order.
    attachments: Vec<(usize, usize)>,
}

impl Core {
    /// The 2-core of `graph`, or `None` when no pose can be pruned (every pose has at least two
    /// measurements). `graph` must be connected, with at least one edge.
    pub fn of(graph: &PoseGraph) -> Option<Core> {
        let n = graph.n();
        let mut degree = vec![0usize; n];
        let mut incident: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (k, e) in graph.edges().iter().enumerate() {
            degree[e.i] += 1;
            degree[e.j] += 1;
            incident[e.i].push(k);
            incident[e.j].push(k);
        }
        let mut removed_edge = vec![false; graph.m()];
        let mut pruned = vec![false; n];
        let mut stack: Vec<usize> = (0..n).filter(|&v| degree[v] == 1).collect();
        let mut attachments = Vec::new();
        let mut remaining = n;
        while let Some(v) = stack.pop() {
            // The last pose of a tree keeps degree 0 once its last neighbour is pruned: it stays.
            if pruned[v] || degree[v] != 1 || remaining == 1 {
                continue;
            }
            let k = incident[v].iter().copied().find(|&k| !removed_edge[k]).expect("a pose of degree 1 has an edge");
            removed_edge[k] = true;
            pruned[v] = true;
            remaining -= 1;
            attachments.push((v, k));
            let e = &graph.edges()[k];
            let other = if e.i == v { e.j } else { e.i };
            degree[v] = 0;
            degree[other] -= 1;
            if degree[other] == 1 {
                stack.push(other);
            }
        }
        if attachments.is_empty() {
            return None;
        }
        let mut core = PoseGraph::new(graph.name());
        let mut index = vec![None; n];
        for v in (0..n).filter(|&v| !pruned[v]) {
            index[v] = Some(core.add_id(graph.ids()[v]));
        }
        for (k, e) in graph.edges().iter().enumerate().filter(|(k, _)| !removed_edge[*k]) {
            let (i, j) = (index[e.i].expect("kept edge, kept pose"), index[e.j].expect("kept edge, kept pose"));
            core.push_edge(Edge { i, j, ..*e });
            debug_assert!(!removed_edge[k]);
        }
        Some(Core { graph: core, index, attachments })
    }

    /// Poses pruned.
    pub fn pruned(&self) -> usize {
        self.attachments.len()
    }

    /// The poses of the whole graph (complex translations and rotations, by the graph's
    /// internal index) from the core's: each pruned pose is composed from the pose its
    /// measurement attaches it to, which makes that measurement's residual zero.
    pub fn extend(&self, graph: &PoseGraph, rho_core: &[c64], x_core: &[c64]) -> (Vec<c64>, Vec<c64>) {
        let n = graph.n();
        let mut rho = vec![c64::new(0.0, 0.0); n];
        let mut x = vec![c64::new(1.0, 0.0); n];
        for (v, k) in self.index.iter().enumerate() {
            if let Some(k) = *k {
                rho[v] = rho_core[k];
                x[v] = x_core[k];
            }
        }
        for &(v, k) in self.attachments.iter().rev() {
            let e = &graph.edges()[k];
            let (xe, te) = (e.rotation(), e.translation());
            if e.j == v {
                // Measurement of v in the frame of i: x_v = x_i x_e, rho_v = rho_i + x_i t_e.
                x[v] = x[e.i] * xe;
                rho[v] = rho[e.i] + x[e.i] * te;
            } else {
                // Measurement of j in the frame of v: x_v = x_j conj(x_e), rho_v = rho_j - x_v t_e.
                x[v] = x[e.j] * xe.conj();
                rho[v] = rho[e.j] - x[v] * te;
            }
        }
        (rho, x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::graph::Weights;

    fn graph(edges: &[(u64, u64)]) -> PoseGraph {
        let mut g = PoseGraph::new("test");
        for (k, &(a, b)) in edges.iter().enumerate() {
            let t = k as f64 * 0.1;
            g.add_edge(a, b, 1.0 + t, 0.5 - t, 0.3 * t - 0.2, Weights::KappaTau { kappa: 10.0, tau: 3.0 }).unwrap();
        }
        g
    }

    #[test]
    fn a_loop_with_branches_keeps_the_loop() {
        // Triangle 0-1-2 with a branch 2-3-4 and a spoke 1-5.
        let g = graph(&[(0, 1), (1, 2), (2, 0), (2, 3), (3, 4), (5, 1)]);
        let core = Core::of(&g).expect("prunable");
        assert_eq!(core.graph.ids(), &[0, 1, 2]);
        assert_eq!(core.graph.m(), 3);
        assert_eq!(core.pruned(), 3);
    }

    #[test]
    fn parallel_edges_are_a_loop() {
        let g = graph(&[(0, 1), (0, 1), (1, 2)]);
        let core = Core::of(&g).expect("prunable");
        assert_eq!(core.graph.ids(), &[0, 1]);
        assert_eq!(core.graph.m(), 2);
    }

    #[test]
    fn a_tree_reduces_to_one_pose_and_extends_with_zero_residuals() {
        let g = graph(&[(0, 1), (1, 2), (3, 1), (2, 4), (5, 4)]);
        let core = Core::of(&g).expect("prunable");
        assert_eq!(core.graph.n(), 1);
        assert_eq!(core.graph.m(), 0);
        let (rho, x) = core.extend(&g, &[c64::new(0.3, -0.2)], &[c64::from_polar(1.0, 0.7)]);
        let f = crate::relaxation::rounding::objective(&g, &rho, &x);
        assert!(f < 1e-25, "tree residuals {f}");
    }

    #[test]
    fn a_graph_without_leaves_is_not_reduced() {
        assert!(Core::of(&graph(&[(0, 1), (1, 2), (2, 0)])).is_none());
    }
}
