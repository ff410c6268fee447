//! Fill-reducing orderings for the sparse Cholesky factorizations.
//!
//! faer's AMD is excellent on small and medium pose graphs, but on large, grid-like graphs
//! nested dissection gives far less fill (a 1M-pose grid: 39M with AMD, 17M with METIS). This
//! module computes a nested-dissection order of the *pose graph* (METIS `NodeND`, vendored
//! through `metis-sys`) and derives from it the orders of the two matrices we factor:
//! the reduced Laplacian $L_\circ$ (the anchor pose removed) and the augmented matrix $K$, whose
//! unknowns are interleaved pose by pose (translation, then rotation).

use crate::graph::PoseGraph;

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

/// A symmetric permutation: `fwd[new] = old`, `inv[old] = new`.
#[derive(Clone, Debug)]
pub struct Permutation {
    /// New index to old index.
    pub fwd: Vec<usize>,
    /// Old index to new index.
    pub inv: Vec<usize>,
}

impl Permutation {
    /// From the new-to-old map.
    pub(crate) fn from_fwd(fwd: Vec<usize>) -> Self {
        let mut inv = vec![0; fwd.len()];
        for (new, &old) in fwd.iter().enumerate() {
            inv[old] = new;
        }
        Permutation { fwd, inv }
    }
}

/// Orders for $L_\circ$ and $K$ (`None`: let faer use AMD).
#[derive(Clone, Debug, Default)]
pub struct Orderings {
    /// Order of the reduced Laplacian (size $n - 1$).
    pub laplacian: Option<Permutation>,
    /// Order of the augmented matrix (size $2n - 1$).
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
    let anchor = n - 1;
    // L: the pose order without the anchor.
    let laplacian = Permutation::from_fwd(order.iter().copied().filter(|&p| p != anchor).collect());
    // K: translation of pose p is unknown p (p < n - 1), its rotation is n - 1 + p.
    let mut kfwd = Vec::with_capacity(2 * n - 1);
    for &p in &order {
        if p != anchor {
            kfwd.push(p);
        }
        kfwd.push(n - 1 + p);
    }
    Orderings { laplacian: Some(laplacian), augmented: Some(Permutation::from_fwd(kfwd)) }
}

/// METIS nested dissection of the undirected pose graph (parallel edges merged); `fwd[new] =
/// old`. `None` if METIS fails (then AMD is used).
fn nested_dissection(graph: &PoseGraph) -> Option<Vec<usize>> {
    let n = graph.n();
    if n > i32::MAX as usize / 4 {
        return None;
    }
    let mut adj: Vec<Vec<i32>> = vec![Vec::new(); n];
    for e in graph.edges() {
        adj[e.i].push(e.j as i32);
        adj[e.j].push(e.i as i32);
    }
    let mut xadj: Vec<i32> = Vec::with_capacity(n + 1);
    let mut adjncy: Vec<i32> = Vec::with_capacity(2 * graph.m());
    xadj.push(0);
    for list in &mut adj {
        list.sort_unstable();
        list.dedup();
        adjncy.extend_from_slice(list);
        xadj.push(adjncy.len() as i32);
    }
    drop(adj);
    let mut nvtxs = n as i32;
    let mut perm = vec![0i32; n];
    let mut iperm = vec![0i32; n];
    let mut options = [0i32; metis_sys::METIS_NOPTIONS as usize];
    // SAFETY: the arrays have the sizes METIS documents (xadj n+1, adjncy xadj[n], perm and
    // iperm n, options METIS_NOPTIONS); METIS only reads the graph and writes perm/iperm.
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
    let fwd: Vec<usize> = perm.iter().map(|&p| p as usize).collect();
    let mut seen = vec![false; n];
    for &p in &fwd {
        if p >= n || std::mem::replace(&mut seen[p], true) {
            return None;
        }
    }
    Some(fwd)
}
