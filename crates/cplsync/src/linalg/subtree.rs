//! Subtree-parallel supernodal triangular solves.
//!
//! In the supernodal elimination tree a parent has a larger index than its children, and the
//! pattern of a supernode lists only rows of its ancestors. Hence:
//!
//! * **forward** ($Ly = b$, column $j$ subtracts $L_{ij}y_j$ from the rows $i$ of its pattern):
//!   disjoint subtrees interact only through the rows of their common ancestors. A subtree
//!   forked off at supernode $u$ (rooted at a child of $u$) applies in its task only the
//!   updates of rows below the first column of $u$, which are its own rows; the updates of rows
//!   of $u$ and above ("border" entries) are applied by the task that forked it, after the
//!   join, in a fixed order. Every entry of $L$ is still read once.
//! * **backward** ($L^Hx = y$, column $j$ gathers $\bar L_{ij}x_i$ from its pattern): a task
//!   first solves its own top supernodes, then its forked subtrees run in parallel; they read
//!   only rows of finished ancestors and write only their own rows.
//!
//! Every row still receives its updates in increasing column order (a task's own updates in
//! order, then the border updates of its descendants in increasing supernode order, before the
//! higher columns of its ancestors), so the result is **bitwise** the sequential solve's,
//! whatever the thread count.

use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;

use super::triangular::{backward_supernode, forward_supernode, update_rows, FactorEntry, RhsEntry};

/// Factors with fewer entries are solved sequentially (a solve then takes well under a
/// millisecond; forking would cost more than it saves).
const MIN_PARALLEL_NNZ: usize = 1 << 20;

/// A subtree of the supernodal elimination tree solved by one task.
#[derive(Debug)]
struct Task {
    /// The supernodes this task solves itself, in increasing order (its whole subtree, or the
    /// chain from the fork supernode $u$ up to the subtree's root), each with the number of
    /// its pattern rows the task owns (those below the task's `lo`).
    nodes: Vec<(usize, usize)>,
    /// The subtrees below $u$, solved in parallel.
    fork: Option<Fork>,
}

#[derive(Debug)]
struct Fork {
    children: Vec<Task>,
    /// The children's supernodes whose pattern has rows in `bound..lo` (`bound` the first
    /// column of $u$: the children own the rows below it; `lo` this task's limit), in
    /// increasing order, with the positions `a..b` of those rows in the pattern.
    border: Vec<(usize, usize, usize)>,
}

/// How a supernodal factor's solves are split into parallel tasks.
#[derive(Debug)]
pub struct Plan {
    root: Vec<Task>,
}

impl Plan {
    /// Number of tasks that fork (for tests).
    #[cfg(test)]
    pub(crate) fn forks(&self) -> usize {
        fn count(t: &Task) -> usize {
            t.fork.as_ref().map_or(0, |f| 1 + f.children.iter().map(count).sum::<usize>())
        }
        self.root.iter().map(count).sum()
    }

    /// Splits the elimination tree of `s` for `threads` threads. `None` when there is nothing
    /// to gain (one thread, a small factor, a tree that does not branch).
    pub fn new(s: &SymbolicSupernodalCholesky<usize>, threads: usize) -> Option<Plan> {
        Self::with_threshold(s, threads, MIN_PARALLEL_NNZ)
    }

    /// As [`Self::new`], parallel from `min_nnz` factor entries.
    pub(crate) fn with_threshold(s: &SymbolicSupernodalCholesky<usize>, threads: usize, min_nnz: usize) -> Option<Plan> {
        let ns = s.n_supernodes();
        let val_ptr = s.col_ptr_for_val();
        let total = *val_ptr.last()?;
        if threads < 2 || total < min_nnz || ns < 2 {
            return None;
        }
        let begin = s.supernode_begin();
        let owner = |row: usize| begin.partition_point(|&b| b <= row) - 1;
        let mut parent = vec![usize::MAX; ns];
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); ns];
        for sn in 0..ns {
            if let Some(&row) = s.supernode(sn).pattern().first() {
                let p = owner(row);
                if p <= sn {
                    return None; // not an elimination tree order (never produced by faer)
                }
                parent[sn] = p;
                children[p].push(sn);
            }
        }
        let mut weight: Vec<usize> = (0..ns).map(|sn| val_ptr[sn + 1] - val_ptr[sn]).collect();
        for sn in 0..ns {
            if parent[sn] != usize::MAX {
                weight[parent[sn]] += weight[sn];
            }
        }
        let mut ctx = BuildCtx {
            s,
            children: &children,
            weight: &weight,
            min_weight: total / (16 * threads),
            task_of: vec![usize::MAX; ns],
            arena: Vec::new(),
        };
        let depth = 2 * (usize::BITS - threads.leading_zeros()) as usize + 2;
        let n = s.nrows();
        let roots: Vec<usize> =
            (0..ns).filter(|&sn| parent[sn] == usize::MAX).map(|r| ctx.shape(r, depth, n, None)).collect();
        // Every other supernode belongs to the (leaf) task of its parent; parents come later.
        for sn in (0..ns).rev() {
            if ctx.task_of[sn] == usize::MAX {
                ctx.task_of[sn] = ctx.task_of[parent[sn]];
            }
        }
        // One increasing pass fills the node lists and the border lists of enclosing forks, both
        // in increasing order.
        for sn in 0..ns {
            let t = ctx.task_of[sn];
            let own = ctx.below(sn, ctx.arena[t].lo);
            ctx.arena[t].nodes.push((sn, own));
            let mut f = ctx.arena[t].parent;
            while let Some(k) = f {
                let (bound, lo) = (ctx.arena[k].bound, ctx.arena[k].lo);
                let (a, b) = (ctx.below(sn, bound), ctx.below(sn, lo));
                if a < b {
                    ctx.arena[k].border.push((sn, a, b));
                }
                f = ctx.arena[k].parent;
            }
        }
        let mut arena: Vec<Option<Slot>> = ctx.arena.into_iter().map(Some).collect();
        let root: Vec<Task> = roots.iter().map(|&r| Slot::into_task(&mut arena, r)).collect();
        if root.len() < 2 && root.iter().all(|t| t.fork.is_none()) {
            return None;
        }
        Some(Plan { root })
    }
}

struct BuildCtx<'a> {
    s: &'a SymbolicSupernodalCholesky<usize>,
    children: &'a [Vec<usize>],
    weight: &'a [usize],
    min_weight: usize,
    /// The task that solves each supernode (set for chains and leaf roots by `shape`).
    task_of: Vec<usize>,
    arena: Vec<Slot>,
}

/// A task while the plan is built.
struct Slot {
    /// The task owns the pattern rows below this.
    lo: usize,
    /// First column of the fork supernode (forking tasks).
    bound: usize,
    parent: Option<usize>,
    children: Vec<usize>,
    forks: bool,
    nodes: Vec<(usize, usize)>,
    border: Vec<(usize, usize, usize)>,
}

impl Slot {
    fn into_task(arena: &mut [Option<Slot>], id: usize) -> Task {
        let slot = arena[id].take().expect("each task is built once");
        let fork = slot.forks.then(|| Fork {
            children: slot.children.iter().map(|&c| Slot::into_task(arena, c)).collect(),
            border: slot.border,
        });
        Task { nodes: slot.nodes, fork }
    }
}

impl BuildCtx<'_> {
    /// The number of rows of the pattern of `sn` below `lo`.
    fn below(&self, sn: usize, lo: usize) -> usize {
        self.s.supernode(sn).pattern().partition_point(|&i| i < lo)
    }

    /// The task of the subtree of `top`, owning the pattern rows below `lo`: its slot, its
    /// children's, and the owners of its chain (a forking task) or of its root (a leaf task).
    fn shape(&mut self, top: usize, depth: usize, lo: usize, parent: Option<usize>) -> usize {
        let id = self.arena.len();
        self.arena.push(Slot {
            lo,
            bound: 0,
            parent,
            children: Vec::new(),
            forks: false,
            nodes: Vec::new(),
            border: Vec::new(),
        });
        let mut chain = vec![top];
        let mut u = top;
        while self.children[u].len() == 1 {
            u = self.children[u][0];
            chain.push(u);
        }
        if depth == 0 || self.children[u].len() < 2 || self.weight[top] < self.min_weight {
            self.task_of[top] = id;
            return id;
        }
        for &sn in &chain {
            self.task_of[sn] = id;
        }
        let bound = self.s.supernode_begin()[u];
        let kids: Vec<usize> = self.children[u].clone();
        let children = kids.into_iter().map(|c| self.shape(c, depth - 1, bound, Some(id))).collect();
        let slot = &mut self.arena[id];
        (slot.bound, slot.children, slot.forks) = (bound, children, true);
        id
    }
}

/// Rows of the solution shared by the tasks; each task writes only rows it owns (module docs).
#[derive(Clone, Copy)]
struct Rows<S, const R: usize>(*mut [S; R], usize);

// SAFETY: tasks touch disjoint rows, or read rows no task writes concurrently (module docs).
unsafe impl<S, const R: usize> Send for Rows<S, R> {}
unsafe impl<S, const R: usize> Sync for Rows<S, R> {}

impl<S, const R: usize> Rows<S, R> {
    /// The whole array. SAFETY: the caller guarantees no concurrent write to the rows it
    /// touches through this slice (the ownership rules of the module docs).
    #[allow(clippy::mut_from_ref)]
    unsafe fn slice(&self) -> &mut [[S; R]] {
        unsafe { std::slice::from_raw_parts_mut(self.0, self.1) }
    }
}

struct Ctx<'a, T> {
    s: &'a SymbolicSupernodalCholesky<usize>,
    values: &'a [T],
}

impl<T> Ctx<'_, T> {
    /// The dense block of supernode `sn`, its first column, its size and its pattern.
    fn block(&self, sn: usize) -> (&[T], usize, usize, &[usize]) {
        let (begin, end, val_ptr) = (self.s.supernode_begin(), self.s.supernode_end(), self.s.col_ptr_for_val());
        (&self.values[val_ptr[sn]..val_ptr[sn + 1]], begin[sn], end[sn] - begin[sn], self.s.supernode(sn).pattern())
    }

    /// Forward solve of the supernodes `nodes` (increasing), updating only the rows they own.
    fn forward_nodes<S: RhsEntry, const R: usize>(&self, x: &mut [[S; R]], nodes: &[(usize, usize)])
    where
        T: FactorEntry<S>,
    {
        let mut tmp = Vec::new();
        for &(sn, own) in nodes {
            let (block, start, size, pattern) = self.block(sn);
            forward_supernode(x, block, start, size, pattern, own, &mut tmp);
        }
    }

    /// The border updates of the (solved) supernodes `border`.
    fn border<S: RhsEntry, const R: usize>(&self, x: &mut [[S; R]], border: &[(usize, usize, usize)])
    where
        T: FactorEntry<S>,
    {
        let mut tmp = Vec::new();
        for &(sn, a, b) in border {
            let (block, start, size, pattern) = self.block(sn);
            update_rows(x, block, start, size, size + pattern.len(), &pattern[a..b], a, &mut tmp);
        }
    }

    /// Forward solve of `task`'s subtree; pattern rows from `lo` on belong to its ancestors'
    /// tasks and are left to them.
    fn forward<S: RhsEntry, const R: usize>(&self, x: Rows<S, R>, task: &Task)
    where
        T: FactorEntry<S> + Sync,
    {
        if let Some(fork) = &task.fork {
            par_for(&fork.children, &|k| self.forward(x, k));
            // SAFETY: the children have joined; rows of this subtree below `lo` are this task's.
            self.border(unsafe { x.slice() }, &fork.border);
        }
        // SAFETY: as above (a task without fork writes only its own subtree's rows).
        self.forward_nodes(unsafe { x.slice() }, &task.nodes);
    }

    fn backward_nodes<S: RhsEntry, const R: usize>(&self, x: &mut [[S; R]], nodes: &[(usize, usize)])
    where
        T: FactorEntry<S>,
    {
        let mut tmp = Vec::new();
        for &(sn, _) in nodes.iter().rev() {
            let (block, start, size, pattern) = self.block(sn);
            backward_supernode(x, block, start, size, pattern, &mut tmp);
        }
    }

    /// Backward solve of `task`'s subtree (its ancestors' rows are final).
    fn backward<S: RhsEntry, const R: usize>(&self, x: Rows<S, R>, task: &Task)
    where
        T: FactorEntry<S> + Sync,
    {
        // SAFETY: writes only this task's own supernodes; reads finished ancestor rows.
        self.backward_nodes(unsafe { x.slice() }, &task.nodes);
        if let Some(fork) = &task.fork {
            par_for(&fork.children, &|k| self.backward(x, k));
        }
    }
}

/// Runs `f` on every task, in parallel (rayon), and returns when all are done.
fn par_for(tasks: &[Task], f: &(dyn Fn(&Task) + Sync)) {
    match tasks {
        [] => {}
        [t] => f(t),
        _ => {
            let (a, b) = tasks.split_at(tasks.len() / 2);
            rayon::join(|| par_for(a, f), || par_for(b, f));
        }
    }
}

/// $x \leftarrow L^{-H}L^{-1}x$ (the permutation already applied) with the tasks of `plan`.
pub(crate) fn solve<S: RhsEntry, T: FactorEntry<S> + Sync, const R: usize>(
    plan: &Plan,
    s: &SymbolicSupernodalCholesky<usize>,
    values: &[T],
    x: &mut [[S; R]],
) {
    let ctx = Ctx { s, values };
    let n = x.len();
    let rows = Rows(x.as_mut_ptr(), n);
    par_for(&plan.root, &|t| ctx.forward(rows, t));
    par_for(&plan.root, &|t| ctx.backward(rows, t));
}
