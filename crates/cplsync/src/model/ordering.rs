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

/// Nested dissection of the undirected pose graph (parallel edges merged); `fwd[new] = old`.
/// `None` if METIS fails (then AMD is used).
///
/// Pose graphs are mostly odometry chains: about half the poses of a City have degree 2. Those
/// (and dangling poses of degree 1) are ordered first, chain by chain from one end, which
/// creates no fill beyond one edge between the chain's two ends; METIS then orders only the
/// *core* (poses of degree at least 3) with the chains contracted to such edges. This is the
/// ordering METIS would aim for on the whole graph, in about half its time.
pub(crate) fn nested_dissection(graph: &PoseGraph) -> Option<Vec<usize>> {
    // The graph of the translation nodes (poses and landmarks), whose Laplacian is factored.
    let n = graph.translation_nodes();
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
    let is_core = |v: usize| adj[v].len() >= 3;
    let core: Vec<usize> = (0..n).filter(|&v| is_core(v)).collect();
    let mut fwd = Vec::with_capacity(n);
    let mut placed = vec![false; n];
    if core.is_empty() {
        // A path or a cycle: its own order from an end (or anywhere) has no fill.
        let start = (0..n).find(|&v| adj[v].len() <= 1).unwrap_or(0);
        walk(&adj, usize::MAX, start, &mut placed, &mut fwd, &is_core);
        return (fwd.len() == n).then_some(fwd);
    }
    // Chains between core poses, eliminated first; their ends become core edges.
    let mut core_adj: Vec<Vec<usize>> = vec![Vec::new(); n];
    for &c in &core {
        for &w in &adj[c] {
            let end = if is_core(w) { Some(w) } else { walk(&adj, c, w, &mut placed, &mut fwd, &is_core) };
            if let Some(d) = end.filter(|&d| d != c) {
                core_adj[c].push(d);
                core_adj[d].push(c);
            }
        }
    }
    drop(adj);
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

/// Appends the non-core poses of the chain entered from `from` at `start` to `fwd`, in order,
/// and returns the core pose that ends it (`None` for a dangling chain or one already placed).
fn walk(
    adj: &[Vec<usize>],
    from: usize,
    start: usize,
    placed: &mut [bool],
    fwd: &mut Vec<usize>,
    is_core: &dyn Fn(usize) -> bool,
) -> Option<usize> {
    let (mut prev, mut cur) = (from, start);
    loop {
        if is_core(cur) {
            return Some(cur);
        }
        if placed[cur] {
            return None;
        }
        placed[cur] = true;
        fwd.push(cur);
        let next = adj[cur].iter().copied().find(|&w| w != prev);
        match next {
            Some(w) => (prev, cur) = (cur, w),
            None => return None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
