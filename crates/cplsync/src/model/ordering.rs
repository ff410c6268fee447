//! Fill-reducing orderings for the sparse Cholesky factorizations.
//!
//! faer's AMD is excellent on small and medium pose graphs, but on large, grid-like graphs
//! nested dissection gives far less fill (a 1M-pose grid: 39M with AMD, 17M with METIS). This
//! module computes a nested-dissection order of the *pose graph* (METIS `NodeND`, vendored
//! through `metis-sys`) and derives from it the orders of the two matrices we factor:
//! the reduced Laplacian $L_\circ$ (the anchor pose removed) and the augmented matrix $K$, whose
//! unknowns are interleaved pose by pose (translation, then rotation).

pub use crate::base::Permutation;
use crate::model::graph::PoseGraph;

/// Which fill-reducing ordering to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OrderingChoice {
    /// Nested dissection when $n \ge$ [`NESTED_DISSECTION_MIN_POSES`], AMD otherwise.
    Auto,
    /// faer's approximate minimum degree.
    Amd,
    /// METIS nested dissection of the pose graph.
    NestedDissection,
}

/// Below this many poses, AMD is used by [`OrderingChoice::Auto`].
pub const NESTED_DISSECTION_MIN_POSES: usize = 50_000;

/// Orders for $L_\circ$ and $K$ (`None`: let faer use AMD).
#[derive(Clone, Debug, Default)]
pub struct Orderings {
    /// Order of the reduced Laplacian (size $n - 1$).
    pub laplacian: Option<Permutation>,
    /// Order of the augmented matrix (size $2n - 1$); with AMD, derived from the Laplacian's
    /// (`augmented_order`) once that is analysed.
    pub augmented: Option<Permutation>,
}

/// Computes the orderings for `graph` according to `choice`.
pub fn orderings(graph: &PoseGraph, choice: OrderingChoice) -> Orderings {
    let n = graph.n();
    let use_nd = match choice {
        OrderingChoice::Amd => false,
        OrderingChoice::NestedDissection => true,
        OrderingChoice::Auto => n >= NESTED_DISSECTION_MIN_POSES,
    };
    if !use_nd || n < 3 {
        return Orderings::default();
    }
    let Some(order) = nested_dissection(graph) else {
        return Orderings::default();
    };
    let nt = graph.translation_nodes();
    let anchor = nt - 1;
    // L: the node order without the anchor.
    let laplacian = Permutation::from_fwd(order.iter().copied().filter(|&p| p != anchor).collect());
    Orderings { laplacian: Some(laplacian), augmented: Some(augmented_order(&order, n, nt)) }
}

/// The order of the augmented matrix $K$ from an elimination order of the translation nodes
/// (`nodes`, new to old: the $n$ poses and the landmarks, $n_t$ in all; the anchor $n_t-1$
/// anywhere or absent: then it comes last): node by node, translation (unknown $p$, absent for
/// the anchor) then, for a pose, its rotation (unknown $n_t-1+p$). With AMD the poses'
/// order is the one faer's AMD chose for $L_\circ$ ([`crate::model::problem::DataMatrix`]): one
/// minimum-degree ordering instead of a second one on $K$ (build of M3500 13.0 -> 10.3 ms,
/// city10000 69 -> 60 ms; factor within 10% of AMD's on $K$).
pub(crate) fn augmented_order(nodes: &[usize], n: usize, nt: usize) -> Permutation {
    let anchor = nt - 1;
    let off = nt - 1;
    let mut fwd = Vec::with_capacity(off + n);
    for &p in nodes {
        if p != anchor {
            fwd.push(p);
        }
        if p < n {
            fwd.push(off + p);
        }
    }
    if nodes.len() < nt && anchor < n {
        fwd.push(off + anchor);
    }
    Permutation::from_fwd(fwd)
}

/// Nested dissection of the undirected graph of the translation nodes (poses and landmarks,
/// parallel edges merged); `fwd[new] = old`. `None` if METIS fails (then AMD is used).
///
/// Pose graphs are mostly odometry chains: about half the poses of a City have degree 2. Those
/// (and dangling poses of degree 1) are ordered first, chain by chain from one end, which
/// creates no fill beyond one edge between the chain's two ends; METIS then orders only the
/// *core* (poses with at least three pose neighbours) with the chains contracted to such
/// edges. This is the ordering METIS would aim for on the whole graph, in about half its time.
///
/// Landmarks are core nodes, and a chain may see them: eliminating a chain from one end then
/// joins its two ends and the landmarks it sees in one clique (each eliminated pose's column
/// holds the next pose, the first end and the landmarks seen so far). Chains are cut so that
/// each sees at most [`CHAIN_LANDMARKS`] distinct landmarks (a cut pose becomes core). Without
/// this, every pose that sees a landmark would be core: a City of $2\cdot10^5$ poses with 2000
/// landmarks had a core of 151k nodes instead of 108k (landmark-free: 102k), for the same fill
/// (22.6M vs 22.9M) — METIS on the core is the largest part of the ordering's time.
pub(crate) fn nested_dissection(graph: &PoseGraph) -> Option<Vec<usize>> {
    let n = graph.translation_nodes();
    let poses = graph.n();
    if n > i32::MAX as usize / 4 {
        return None;
    }
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (i, j) in graph.edges().iter().map(|e| (e.i, e.j)).chain(graph.observations().iter().map(|o| (o.i, graph.node(o.target)))) {
        adj[i].push(j);
        adj[j].push(i);
    }
    for list in &mut adj {
        list.sort_unstable();
        list.dedup();
    }
    let chains = Chains { adj: &adj, poses };
    let core = chains.core();
    let (fwd, placed, core_adj) = chains.contract(&core);
    let core_nodes: Vec<usize> = (0..n).filter(|&v| core[v]).collect();
    if core_nodes.is_empty() {
        // A path: its own order from an end has no fill.
        return (fwd.len() == n).then_some(fwd);
    }
    drop(adj);
    metis_core(core_nodes, core_adj, fwd, placed)
}

/// At most this many distinct landmarks are seen along one chain of [`nested_dissection`]
/// (clique of at most 4 nodes per chain). On that City: 3 gives a core of 105k and 1% more
/// fill at $10^6$ poses; 1 a core of 119k.
pub const CHAIN_LANDMARKS: usize = 2;

/// The chains of [`nested_dissection`]: runs of poses with at most two pose neighbours.
struct Chains<'a> {
    /// Neighbours of each translation node, sorted, poses (`< poses`) first.
    adj: &'a [Vec<usize>],
    poses: usize,
}

impl Chains<'_> {
    fn pose_neighbours(&self, v: usize) -> impl Iterator<Item = usize> + '_ {
        self.adj[v].iter().copied().take_while(|&w| w < self.poses)
    }

    fn landmarks_of(&self, v: usize) -> impl Iterator<Item = usize> + '_ {
        self.adj[v].iter().copied().filter(|&w| w >= self.poses)
    }

    /// The pose after `cur` on its chain, coming from `prev`.
    fn next(&self, prev: usize, cur: usize) -> Option<usize> {
        self.pose_neighbours(cur).find(|&w| w != prev)
    }

    /// Which nodes are core: landmarks, poses with three or more pose neighbours or that see
    /// more than [`CHAIN_LANDMARKS`] landmarks, and the poses where a chain is cut (walking
    /// each chain once from one end, greedily) so that it sees at most that many. A cycle of
    /// chain poses is cut at one pose.
    fn core(&self) -> Vec<bool> {
        let n = self.adj.len();
        let mut core: Vec<bool> = (0..n)
            .map(|v| v >= self.poses || self.pose_neighbours(v).count() >= 3 || self.landmarks_of(v).count() > CHAIN_LANDMARKS)
            .collect();
        let mut seen = vec![false; self.poses];
        let run = |core: &mut [bool], seen: &mut [bool], from: usize, start: usize| {
            let mut set: Vec<usize> = Vec::new();
            let (mut prev, mut cur) = (from, start);
            while !core[cur] && !std::mem::replace(&mut seen[cur], true) {
                let new: Vec<usize> = self.landmarks_of(cur).filter(|l| !set.contains(l)).collect();
                if set.len() + new.len() > CHAIN_LANDMARKS {
                    core[cur] = true;
                    set.clear();
                } else {
                    set.extend(new);
                }
                match self.next(prev, cur) {
                    Some(w) => (prev, cur) = (cur, w),
                    None => break,
                }
            }
        };
        for c in 0..self.poses {
            if core[c] {
                for w in self.pose_neighbours(c) {
                    run(&mut core, &mut seen, c, w);
                }
            }
        }
        for v in 0..self.poses {
            if !core[v] && !seen[v] && self.pose_neighbours(v).count() <= 1 {
                run(&mut core, &mut seen, usize::MAX, v);
            }
        }
        for v in 0..self.poses {
            if !core[v] && !seen[v] {
                core[v] = true;
                for w in self.pose_neighbours(v) {
                    run(&mut core, &mut seen, v, w);
                }
            }
        }
        core
    }

    /// Orders the chain poses (chain by chain, from one end) and returns that order, the
    /// placed flags and the core graph: core edges, plus per chain a clique on its ends and
    /// the landmarks it sees.
    fn contract(&self, core: &[bool]) -> (Vec<usize>, Vec<bool>, Vec<Vec<usize>>) {
        let n = self.adj.len();
        let mut fwd = Vec::with_capacity(n);
        let mut placed = vec![false; n];
        let mut core_adj: Vec<Vec<usize>> = vec![Vec::new(); n];
        let mut walk = |from: Option<usize>, start: usize, placed: &mut [bool], core_adj: &mut [Vec<usize>]| {
            let mut members: Vec<usize> = from.into_iter().collect();
            let (mut prev, mut cur) = (from.unwrap_or(usize::MAX), start);
            loop {
                if core[cur] {
                    members.push(cur);
                    break;
                }
                if std::mem::replace(&mut placed[cur], true) {
                    return;
                }
                fwd.push(cur);
                for l in self.landmarks_of(cur) {
                    if !members.contains(&l) {
                        members.push(l);
                    }
                }
                match self.next(prev, cur) {
                    Some(w) => (prev, cur) = (cur, w),
                    None => break,
                }
            }
            for (a, &u) in members.iter().enumerate() {
                for &w in members[a + 1..].iter().filter(|&&w| w != u) {
                    core_adj[u].push(w);
                    core_adj[w].push(u);
                }
            }
        };
        for c in (0..self.poses).filter(|&c| core[c]) {
            for w in self.pose_neighbours(c) {
                walk(Some(c), w, &mut placed, &mut core_adj);
            }
            for l in self.landmarks_of(c) {
                core_adj[c].push(l);
                core_adj[l].push(c);
            }
        }
        for v in 0..self.poses {
            if !core[v] && !placed[v] && self.pose_neighbours(v).count() <= 1 {
                walk(None, v, &mut placed, &mut core_adj);
            }
        }
        (fwd, placed, core_adj)
    }
}

/// Orders the `core` nodes (graph `core_adj`, lists unsorted) by METIS after the chain nodes
/// already in `fwd` (marked in `placed`).
fn metis_core(core: Vec<usize>, mut core_adj: Vec<Vec<usize>>, mut fwd: Vec<usize>, mut placed: Vec<bool>) -> Option<Vec<usize>> {
    let n = placed.len();
    let index: Vec<usize> = {
        let mut index = vec![usize::MAX; n];
        for (k, &c) in core.iter().enumerate() {
            index[c] = k;
        }
        index
    };
    let mut xadj: Vec<i32> = Vec::with_capacity(core.len() + 1);
    let mut adjncy: Vec<i32> = Vec::new();
    xadj.push(0);
    for &c in &core {
        let list = &mut core_adj[c];
        list.sort_unstable();
        list.dedup();
        adjncy.extend(list.iter().map(|&d| index[d] as i32));
        xadj.push(adjncy.len() as i32);
    }
    drop(core_adj);
    let k = core.len();
    let mut nvtxs = k as i32;
    let mut perm = vec![0i32; k];
    let mut iperm = vec![0i32; k];
    let mut options = [0i32; metis_sys::METIS_NOPTIONS as usize];
    // SAFETY: the arrays have the sizes METIS documents (xadj k+1, adjncy xadj[k], perm and
    // iperm k, options METIS_NOPTIONS); METIS only reads the graph and writes perm/iperm.
    let status = unsafe {
        metis_sys::METIS_SetDefaultOptions(options.as_mut_ptr());
        metis_sys::METIS_NodeND(
            &mut nvtxs,
            xadj.as_mut_ptr(),
            adjncy.as_mut_ptr(),
            std::ptr::null_mut(),
            options.as_mut_ptr(),
            perm.as_mut_ptr(),
            iperm.as_mut_ptr(),
        )
    };
    if status != metis_sys::rstatus_et_METIS_OK as std::os::raw::c_int {
        return None;
    }
    // METIS: row i of the permuted matrix is row perm[i] of the original, i.e. perm = fwd.
    for &p in &perm {
        let v = *core.get(p as usize)?;
        if std::mem::replace(&mut placed[v], true) {
            return None;
        }
        fwd.push(v);
    }
    (fwd.len() == n).then_some(fwd)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The contraction's claim, checked by eliminating the chain poses one by one on the graph
    /// itself: the fill they leave on the remaining nodes is exactly the core graph, every chain
    /// sees at most [`CHAIN_LANDMARKS`] landmarks, and the whole order is a permutation.
    #[test]
    fn chains_with_landmarks_contract_to_small_cliques() {
        use crate::simulate::{simulate_city_with_landmarks, CityLandmarks, CityNoise, CityOptions};
        use std::collections::BTreeSet;
        for (loops, seed) in [(0.0, 3), (0.3, 4)] {
            let opts = CityOptions { grid: 20, poses: 800, loop_probability: loops, seed, ..CityOptions::default() };
            let lm = CityLandmarks { landmarks: 20, landmark_range: 2.0 };
            let graph = simulate_city_with_landmarks(&opts, CityNoise::default(), &lm).unwrap().graph;
            let (n, poses) = (graph.translation_nodes(), graph.n());
            let mut adj: Vec<BTreeSet<usize>> = vec![BTreeSet::new(); n];
            for (i, j) in graph.edges().iter().map(|e| (e.i, e.j)).chain(graph.observations().iter().map(|o| (o.i, graph.node(o.target)))) {
                adj[i].insert(j);
                adj[j].insert(i);
            }
            let lists: Vec<Vec<usize>> = adj.iter().map(|s| s.iter().copied().collect()).collect();
            let chains = Chains { adj: &lists, poses };
            let core = chains.core();
            let (fwd, placed, core_adj) = chains.contract(&core);
            assert!(fwd.iter().all(|&v| v < poses && !core[v] && placed[v]));
            assert_eq!(fwd.len() + core.iter().filter(|&&c| c).count(), n, "every node is a chain pose or core");
            assert!(fwd.len() > poses / 4, "{} chain poses of {poses}", fwd.len());
            // Eliminate the chain poses in order: each column's neighbours become a clique.
            let mut g = adj.clone();
            for &v in &fwd {
                let nb: Vec<usize> = g[v].iter().copied().collect();
                let seen = nb.iter().filter(|&&w| w >= poses).count();
                assert!(seen <= CHAIN_LANDMARKS, "pose {v} eliminated with {seen} landmarks");
                for &a in &nb {
                    g[a].remove(&v);
                    for &b in &nb {
                        if a != b {
                            g[a].insert(b);
                        }
                    }
                }
                g[v].clear();
            }
            for v in (0..n).filter(|&v| core[v]) {
                let mut expected: Vec<usize> = core_adj[v].clone();
                expected.sort_unstable();
                expected.dedup();
                assert_eq!(g[v].iter().copied().collect::<Vec<_>>(), expected, "core node {v}");
            }
            let order = nested_dissection(&graph).unwrap();
            let mut sorted = order.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..n).collect::<Vec<_>>());
        }
    }

    /// From a pose order with or without the anchor: a permutation of the $2n-1$ unknowns of
    /// $K$, each pose's translation right before its rotation, poses in the given order.
    #[test]
    fn augmented_order_interleaves_poses() {
        let n = 6;
        for poses in [vec![3, 0, 5, 1, 4, 2], vec![2, 4, 0, 1, 3]] {
            let p = augmented_order(&poses, n, n);
            let mut seen = p.fwd.clone();
            seen.sort_unstable();
            assert_eq!(seen, (0..2 * n - 1).collect::<Vec<_>>());
            for (new, &old) in p.fwd.iter().enumerate() {
                assert_eq!(p.inv[old], new);
            }
            let mut order: Vec<usize> = poses.clone();
            if !order.contains(&(n - 1)) {
                order.push(n - 1);
            }
            let rotations: Vec<usize> = p.fwd.iter().filter(|&&u| u >= n - 1).map(|&u| u - (n - 1)).collect();
            assert_eq!(rotations, order);
            for k in 0..n - 1 {
                assert_eq!(p.inv[n - 1 + k], p.inv[k] + 1, "translation {k} right before its rotation");
            }
        }
    }
}
