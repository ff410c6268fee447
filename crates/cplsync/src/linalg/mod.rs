//! Small linear-algebra building blocks shared by the numerical modules: a row-major complex
//! block $Y \in \mathbb{C}^{n\times r}$ and a compressed-sparse-row complex matrix acting on it.
//!
//! The inner product on $\mathbb{C}^{n\times r}$ is the real one of the paper,
//! $\langle A, B\rangle = \Re\operatorname{tr}(A^H B)$.

pub use crate::base::c64;

pub mod selinv;
mod subtree;
mod triangular;
pub use triangular::{FactorEntry, RhsEntry};

thread_local! {
    static PARALLELISM: std::cell::Cell<usize> = const { std::cell::Cell::new(1) };
}

/// Runs `f` with the sparse factorizations and solves of this thread using `threads` threads
/// (of the current rayon pool). Results agree with the sequential ones up to round-off.
pub fn with_parallelism<R>(threads: usize, f: impl FnOnce() -> R) -> R {
    let old = PARALLELISM.with(|p| p.replace(threads.max(1)));
    let result = f();
    PARALLELISM.with(|p| p.set(old));
    result
}

/// Rows per task of the row-parallel loops (sparse products, elementwise operations, reductions
/// over fixed chunks), which run on several threads when [`with_parallelism`] allows and the
/// matrix has at least [`PAR_MIN_ROWS`] rows. Each row is computed as in the sequential loop and
/// reductions add the chunks' partial sums in order, so results do not depend on the thread
/// count.
pub const PAR_ROWS: usize = 1 << 14;

/// See [`PAR_ROWS`].
pub const PAR_MIN_ROWS: usize = 1 << 16;

/// The thread count set by [`with_parallelism`] for the calling thread.
pub fn threads() -> usize {
    PARALLELISM.with(|p| p.get())
}

/// Eigenvalues (ascending) and eigenvectors (columns) of a small dense Hermitian matrix given
/// by its lower triangle, computed on the calling thread. (`Mat::self_adjoint_eigen` runs with
/// faer's global parallelism, which starts a thread pool even when the solve uses one thread.)
/// `None` if the iteration fails to converge.
pub fn small_self_adjoint_eigen<T: faer::traits::ComplexField>(
    a: faer::MatRef<'_, T>,
) -> Option<(Vec<T>, faer::Mat<T>)> {
    use faer::linalg::evd::{self_adjoint_evd, self_adjoint_evd_scratch, ComputeEigenvectors};
    let n = a.nrows();
    let par = faer::Par::Seq;
    let mut s = faer::diag::Diag::<T>::zeros(n);
    let mut u = faer::Mat::<T>::zeros(n, n);
    let req = self_adjoint_evd_scratch::<T>(n, ComputeEigenvectors::Yes, par, Default::default());
    let mut buffer = faer::dyn_stack::MemBuffer::new(req);
    let stack = faer::dyn_stack::MemStack::new(&mut buffer);
    self_adjoint_evd(a, s.as_mut(), Some(u.as_mut()), par, stack, Default::default()).ok()?;
    let values = (0..n).map(|i| s[i].clone()).collect();
    Some((values, u))
}

/// Whether row loops over `n` rows run in parallel (see [`PAR_ROWS`]).
fn par_rows(n: usize) -> bool {
    n >= PAR_MIN_ROWS && threads() > 1
}

/// `f(first_row, chunk)` over chunks of [`PAR_ROWS`] rows of `data` (`r` entries per row), in
/// parallel when `par_rows` allows.
pub fn for_row_chunks<T: Send>(data: &mut [T], r: usize, f: impl Fn(usize, &mut [T]) + Sync + Send) {
    use rayon::prelude::*;
    let r = r.max(1);
    if par_rows(data.len() / r) {
        data.par_chunks_mut(PAR_ROWS * r).enumerate().for_each(|(c, chunk)| f(c * PAR_ROWS, chunk));
    } else {
        for (c, chunk) in data.chunks_mut(PAR_ROWS * r).enumerate() {
            f(c * PAR_ROWS, chunk);
        }
    }
}

/// $\sum_c f(\text{first\_row}_c, \text{chunk}_c)$ over chunks of [`PAR_ROWS`] rows of `data`
/// (`r` entries per row), the partial sums added in chunk order (in parallel when allowed).
pub fn sum_row_chunks<T: Sync>(data: &[T], r: usize, f: impl Fn(usize, &[T]) -> f64 + Sync + Send) -> f64 {
    use rayon::prelude::*;
    let r = r.max(1);
    let partial: Vec<f64> = if par_rows(data.len() / r) {
        data.par_chunks(PAR_ROWS * r).enumerate().map(|(c, chunk)| f(c * PAR_ROWS, chunk)).collect()
    } else {
        data.chunks(PAR_ROWS * r).enumerate().map(|(c, chunk)| f(c * PAR_ROWS, chunk)).collect()
    };
    partial.iter().sum()
}

/// The faer parallelism for the calling thread (see [`with_parallelism`]).
pub fn parallelism() -> faer::Par {
    match threads() {
        0 | 1 => faer::Par::Seq,
        k => faer::Par::rayon(k),
    }
}

/// A dense complex $n\times r$ matrix stored row by row (row $i$ is pose $i$'s $y_i \in \mathbb{C}^r$).
#[derive(Clone, Debug, PartialEq)]
pub struct CMat {
    n: usize,
    r: usize,
    data: Vec<c64>,
}

impl CMat {
    /// The zero matrix.
    pub fn zeros(n: usize, r: usize) -> Self {
        CMat { n, r, data: vec![c64::new(0.0, 0.0); n * r] }
    }

    /// Wraps row-major data; `data.len()` must be `n * r`.
    pub fn from_rows(n: usize, r: usize, data: Vec<c64>) -> Self {
        assert_eq!(data.len(), n * r, "CMat::from_rows: wrong length");
        CMat { n, r, data }
    }

    /// A single column (r = 1) from a vector.
    pub fn from_column(v: Vec<c64>) -> Self {
        let n = v.len();
        CMat { n, r: 1, data: v }
    }

    /// Number of rows $n$.
    #[inline]
    pub fn nrows(&self) -> usize {
        self.n
    }

    /// Number of columns $r$.
    #[inline]
    pub fn ncols(&self) -> usize {
        self.r
    }

    /// Row $i$.
    #[inline]
    pub fn row(&self, i: usize) -> &[c64] {
        &self.data[i * self.r..(i + 1) * self.r]
    }

    /// Row $i$, mutable.
    #[inline]
    pub fn row_mut(&mut self, i: usize) -> &mut [c64] {
        &mut self.data[i * self.r..(i + 1) * self.r]
    }

    /// All entries, row-major.
    #[inline]
    pub fn as_slice(&self) -> &[c64] {
        &self.data
    }

    /// All entries, row-major, mutable.
    #[inline]
    pub fn as_mut_slice(&mut self) -> &mut [c64] {
        &mut self.data
    }

    /// Entry $(i, k)$.
    #[inline]
    pub fn get(&self, i: usize, k: usize) -> c64 {
        self.data[i * self.r + k]
    }

    /// Column $k$ as a vector.
    pub fn column(&self, k: usize) -> Vec<c64> {
        (0..self.n).map(|i| self.get(i, k)).collect()
    }

    /// Real inner product $\Re\operatorname{tr}(A^H B)$.
    pub fn inner(&self, other: &CMat) -> f64 {
        debug_assert_eq!(self.data.len(), other.data.len());
        let r = self.r;
        sum_row_chunks(&self.data, r, |first, a| {
            let b = &other.data[first * r..first * r + a.len()];
            a.iter().zip(b).map(|(a, b)| a.re * b.re + a.im * b.im).sum()
        })
    }

    /// Frobenius norm.
    pub fn norm(&self) -> f64 {
        self.inner(self).sqrt()
    }

    /// $A \leftarrow A + \alpha B$.
    pub fn axpy(&mut self, alpha: f64, b: &CMat) {
        debug_assert_eq!(self.data.len(), b.data.len());
        let r = self.r;
        for_row_chunks(&mut self.data, r, |first, a| {
            for (a, b) in a.iter_mut().zip(&b.data[first * r..]) {
                *a += b * alpha;
            }
        });
    }

    /// $A \leftarrow \alpha A$.
    pub fn scale(&mut self, alpha: f64) {
        for_row_chunks(&mut self.data, self.r, |_, a| {
            for a in a {
                *a *= alpha;
            }
        });
    }

    /// Sets every entry to zero.
    pub fn fill_zero(&mut self) {
        self.data.fill(c64::new(0.0, 0.0));
    }

    /// Copies `other` into `self` (same shape).
    pub fn copy_from(&mut self, other: &CMat) {
        self.data.copy_from_slice(&other.data);
    }

    /// $A \leftarrow A - \operatorname{diag}(d)\, B$: row $i$ of $B$ scaled by $d_i$ is subtracted.
    pub fn sub_diag_mul(&mut self, d: &[f64], b: &CMat) {
        debug_assert_eq!((self.n, self.r), (b.n, b.r));
        let r = self.r;
        for_row_chunks(&mut self.data, r, |first, out| {
            let rows = out.chunks_exact_mut(r).zip(b.data[first * r..].chunks_exact(r)).zip(&d[first..]);
            for ((out, x), &di) in rows {
                for (o, x) in out.iter_mut().zip(x) {
                    *o -= x * di;
                }
            }
        });
    }

    /// `[self, 0]`: the same rows with `extra` zero columns appended.
    pub fn pad_columns(&self, extra: usize) -> CMat {
        let r2 = self.r + extra;
        let mut out = CMat::zeros(self.n, r2);
        for i in 0..self.n {
            out.row_mut(i)[..self.r].copy_from_slice(self.row(i));
        }
        out
    }

    /// The Gram matrix $A^H A \in \mathbb{C}^{r\times r}$, row-major.
    pub fn gram(&self) -> Vec<c64> {
        let r = self.r;
        let mut g = vec![c64::new(0.0, 0.0); r * r];
        for i in 0..self.n {
            let y = self.row(i);
            for a in 0..r {
                let ya = y[a].conj();
                for b in 0..r {
                    g[a * r + b] += ya * y[b];
                }
            }
        }
        g
    }
}

/// A fixed pseudo-random complex number for index `i` (entries of modulus at most $\sqrt 2$),
/// for deterministic perturbations: the Lanczos start of the verification and the decide-only
/// climb of the staircase.
pub(crate) fn jitter(i: usize) -> c64 {
    let t = (i as f64 + 1.0) * 0.618_033_988_749_895;
    c64::new((t * 12.9898).sin(), (t * 78.233).cos())
}

/// Real part of $\bar a b$, i.e. the real inner product of two complex scalars.
#[inline]
pub fn re_dot(a: &[c64], b: &[c64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a.re * b.re + a.im * b.im).sum()
}

/// Compressed storage from `(major, minor, value)` triplets, duplicates summed: returns the
/// major pointers, the minor indices (sorted within each major slice) and the values. A
/// counting sort by the major index followed by small sorts within each slice: $O(\text{nnz})$
/// for the bounded degrees of pose graphs, where one global sort was a sixth of a small solve.
fn compress<T: Copy + Default + std::ops::AddAssign>(
    n: usize,
    triplets: impl ExactSizeIterator<Item = (usize, usize, T)> + Clone,
) -> (Vec<usize>, Vec<usize>, Vec<T>) {
    let mut ptr = vec![0usize; n + 1];
    for (major, _, _) in triplets.clone() {
        ptr[major + 1] += 1;
    }
    for k in 0..n {
        ptr[k + 1] += ptr[k];
    }
    let mut next = ptr.clone();
    let mut entries: Vec<(usize, T)> = vec![(0, T::default()); triplets.len()];
    for (major, minor, v) in triplets {
        entries[next[major]] = (minor, v);
        next[major] += 1;
    }
    let mut idx = Vec::with_capacity(entries.len());
    let mut val: Vec<T> = Vec::with_capacity(entries.len());
    let mut out_ptr = vec![0usize; n + 1];
    for k in 0..n {
        let slice = &mut entries[ptr[k]..ptr[k + 1]];
        slice.sort_by_key(|e| e.0); // stable: duplicates are summed in input order
        let start = idx.len();
        for &(minor, v) in slice.iter() {
            if idx.len() > start && *idx.last().expect("nonempty") == minor {
                *val.last_mut().expect("nonempty") += v;
            } else {
                idx.push(minor);
                val.push(v);
            }
        }
        out_ptr[k + 1] = idx.len();
    }
    (out_ptr, idx, val)
}

/// A complex sparse matrix in compressed-sparse-row form ($n$ rows; square unless built by
/// [`Csr::from_triplets_rect`]).
#[derive(Clone, Debug)]
pub struct Csr {
    n: usize,
    ncols: usize,
    row_ptr: Vec<usize>,
    col: Vec<usize>,
    val: Vec<c64>,
}

impl Csr {
    /// Builds an $n\times n$ matrix from `(row, col, value)` triplets; duplicates are summed.
    pub fn from_triplets(n: usize, triplets: Vec<(usize, usize, c64)>) -> Self {
        Self::from_triplets_rect(n, n, triplets)
    }

    /// Builds an `nrows` x `ncols` matrix from `(row, col, value)` triplets; duplicates are
    /// summed.
    pub fn from_triplets_rect(nrows: usize, ncols: usize, triplets: Vec<(usize, usize, c64)>) -> Self {
        debug_assert!(triplets.iter().all(|&(i, j, _)| i < nrows && j < ncols));
        let (row_ptr, col, val) = compress(nrows, triplets.into_iter());
        Csr { n: nrows, ncols, row_ptr, col, val }
    }

    /// Number of rows $n$ (the dimension of a square matrix).
    pub fn n(&self) -> usize {
        self.n
    }

    /// Number of columns.
    pub fn ncols(&self) -> usize {
        self.ncols
    }

    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.val.len()
    }

    /// Row $i$ as (column indices, values).
    #[inline]
    pub fn row(&self, i: usize) -> (&[usize], &[c64]) {
        let (a, b) = (self.row_ptr[i], self.row_ptr[i + 1]);
        (&self.col[a..b], &self.val[a..b])
    }

    /// The conjugate transpose $A^H$.
    pub fn adjoint(&self) -> Csr {
        let mut t = Vec::with_capacity(self.nnz());
        for i in 0..self.n {
            let (cols, vals) = self.row(i);
            for (&j, &v) in cols.iter().zip(vals) {
                t.push((j, i, v.conj()));
            }
        }
        Csr::from_triplets_rect(self.ncols, self.n, t)
    }

    /// $Y \leftarrow A X$.
    pub fn mul_into(&self, x: &CMat, y: &mut CMat) {
        self.apply_rows(x, y, false);
    }

    /// $Y \leftarrow Y - A X$.
    pub fn mul_sub_into(&self, x: &CMat, y: &mut CMat) {
        self.apply_rows(x, y, true);
    }

    fn apply_rows(&self, x: &CMat, y: &mut CMat, subtract: bool) {
        debug_assert_eq!(x.ncols(), y.ncols());
        match x.ncols() {
            1 => self.apply_fixed::<1>(x.as_slice(), y.as_mut_slice(), subtract),
            2 => self.apply_fixed::<2>(x.as_slice(), y.as_mut_slice(), subtract),
            3 => self.apply_fixed::<3>(x.as_slice(), y.as_mut_slice(), subtract),
            4 => self.apply_fixed::<4>(x.as_slice(), y.as_mut_slice(), subtract),
            r => {
                for i in 0..self.n {
                    let (cols, vals) = self.row(i);
                    let mut acc = vec![c64::new(0.0, 0.0); r];
                    for (&j, &a) in cols.iter().zip(vals) {
                        for (o, &xv) in acc.iter_mut().zip(x.row(j)) {
                            *o += a * xv;
                        }
                    }
                    let out = y.row_mut(i);
                    for (o, a) in out.iter_mut().zip(acc) {
                        *o = if subtract { *o - a } else { a };
                    }
                }
            }
        }
    }

    /// Rows of $r = R$ entries as fixed-size arrays: no per-entry bounds checks; row chunks in
    /// parallel when allowed ([`for_row_chunks`]).
    fn apply_fixed<const R: usize>(&self, x: &[c64], y: &mut [c64], subtract: bool) {
        let (x, _) = x.as_chunks::<R>();
        let (y, _) = y.as_chunks_mut::<R>();
        let n = self.n;
        for_row_chunks(&mut y[..n], 1, |first, ys| self.apply_range::<R>(x, ys, first, subtract));
    }

    /// Rows `first..first + y.len()` of $AX$ (or $Y - AX$).
    fn apply_range<const R: usize>(&self, x: &[[c64; R]], y: &mut [[c64; R]], first: usize, subtract: bool) {
        for (off, yi) in y.iter_mut().enumerate() {
            let i = first + off;
            let (a, b) = (self.row_ptr[i], self.row_ptr[i + 1]);
            let mut acc = [c64::new(0.0, 0.0); R];
            for (&j, &v) in self.col[a..b].iter().zip(&self.val[a..b]) {
                let xj = &x[j];
                for k in 0..R {
                    acc[k] += v * xj[k];
                }
            }
            if subtract {
                for k in 0..R {
                    yi[k] -= acc[k];
                }
            } else {
                *yi = acc;
            }
        }
    }

    /// Dense copy (tests only: $O(n^2)$ memory).
    pub fn to_dense(&self) -> Vec<Vec<c64>> {
        let mut d = vec![vec![c64::new(0.0, 0.0); self.ncols]; self.n];
        for i in 0..self.n {
            let (cols, vals) = self.row(i);
            for (&j, &v) in cols.iter().zip(vals) {
                d[i][j] += v;
            }
        }
        d
    }
}

/// The lower triangle of a square sparse matrix in compressed-sparse-column form, the input
/// faer's sparse Cholesky reads (`Side::Lower`).
#[derive(Clone, Debug)]
pub struct LowerCsc<T> {
    n: usize,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// Values, aligned with the row indices.
    pub val: Vec<T>,
}

impl<T: Copy + Default + std::ops::AddAssign> LowerCsc<T> {
    /// Builds from `(row, col, value)` triplets with `row >= col` (others are a bug); duplicates
    /// are summed, so the pattern depends only on the positions, never on the values.
    pub fn from_triplets(n: usize, triplets: Vec<(usize, usize, T)>) -> Self {
        debug_assert!(triplets.iter().all(|&(i, j, _)| i >= j && i < n));
        let (col_ptr, row_idx, val) = compress(n, triplets.into_iter().map(|(i, j, v)| (j, i, v)));
        LowerCsc { n, col_ptr, row_idx, val }
    }
}

impl<T> LowerCsc<T> {
    /// From compressed columns: `col_ptr` ($n+1$ offsets), row indices sorted and $\ge j$ in
    /// column $j$, and aligned values (checked in debug builds).
    pub(crate) fn from_parts(n: usize, col_ptr: Vec<usize>, row_idx: Vec<usize>, val: Vec<T>) -> Self {
        debug_assert!(col_ptr.len() == n + 1 && col_ptr[n] == row_idx.len() && val.len() == row_idx.len());
        debug_assert!((0..n).all(|j| {
            let rows = &row_idx[col_ptr[j]..col_ptr[j + 1]];
            rows.first().is_none_or(|&r| r >= j) && rows.windows(2).all(|w| w[0] < w[1]) && rows.iter().all(|&r| r < n)
        }));
        LowerCsc { n, col_ptr, row_idx, val }
    }

    /// Row indices of column $j$ and their positions in `val` (`col_ptr[j]..col_ptr[j+1]`).
    pub(crate) fn column(&self, j: usize) -> (&[usize], std::ops::Range<usize>) {
        let (a, b) = (self.col_ptr[j], self.col_ptr[j + 1]);
        (&self.row_idx[a..b], a..b)
    }

    /// Dimension.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Position in `val` of entry $(i, j)$, if stored.
    pub fn position(&self, i: usize, j: usize) -> Option<usize> {
        let (a, b) = (self.col_ptr[j], self.col_ptr[j + 1]);
        self.row_idx[a..b].binary_search(&i).ok().map(|k| a + k)
    }

    /// The matrix as faer sees it.
    pub fn as_faer(&self) -> faer::sparse::SparseColMatRef<'_, usize, T> {
        let symbolic = faer::sparse::SymbolicSparseColMatRef::new_checked(
            self.n,
            self.n,
            &self.col_ptr,
            None,
            &self.row_idx,
        );
        faer::sparse::SparseColMatRef::new(symbolic, &self.val)
    }
}

/// Returns freed heap memory to the operating system. glibc's allocator serves blocks below its
/// (adaptive, up to 32 MB) mmap threshold from its heap and keeps them when they are freed, so
/// after an optimizer level has freed its $n$-vectors the process still holds their pages: at
/// $3\cdot10^5$ poses 230 MB of 660 MB. Called between phases, before the largest allocations.
/// A no-op on other platforms.
pub fn release_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only releases free memory of the allocator's own heaps.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Makes the allocator keep freed memory for reuse (process-wide): glibc serves large blocks
/// from fresh `mmap`s and returns them on `free`, so a process that repeats solves of similar
/// size faults in (and zeroes) every factor's pages again each time. Raising its mmap and trim
/// thresholds to 1 GiB keeps them in the heap. Used by [`crate::Incremental`]
/// (`IncrementalOptions::keep_memory`); measured on M3500's replay together with
/// [`crate::Options`]'s `release_memory = false`: 22.5 -> 16.3 s CPU. A no-op on other
/// platforms.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes the allocator's thresholds.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
    }
}

/// The matrix is not numerically positive definite (a Cholesky pivot was not positive).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NotPositiveDefinite;

/// A sparse Cholesky factorization $A = L L^H$ (AMD or a given fill-reducing ordering;
/// simplicial or supernodal as faer judges best) whose
/// symbolic analysis is done once and shared by every matrix of the same pattern.
pub struct SparseLlt<T> {
    symbolic: std::sync::Arc<faer::sparse::linalg::cholesky::SymbolicCholesky<usize>>,
    l_values: Vec<T>,
    buffer: faer::dyn_stack::MemBuffer,
    factored: bool,
    /// The parallel solve plan for the thread count it was made for (module [`subtree`]).
    plan: Option<(usize, Option<subtree::Plan>)>,
}

impl<T: faer::traits::ComplexField + Copy> SparseLlt<T> {
    /// Symbolic analysis of the pattern of `a` (lower triangle).
    /// `order` is a custom fill-reducing permutation; `None` uses faer's AMD.
    pub fn analyze<U: Copy + std::ops::AddAssign>(
        a: &LowerCsc<U>,
        order: Option<&crate::base::Permutation>,
    ) -> Result<std::sync::Arc<faer::sparse::linalg::cholesky::SymbolicCholesky<usize>>, String>
    {
        use faer::sparse::linalg::cholesky::{
            factorize_symbolic_cholesky, CholeskySymbolicParams, SymmetricOrdering,
        };
        let pattern = faer::sparse::SymbolicSparseColMatRef::new_checked(
            a.n,
            a.n,
            &a.col_ptr,
            None,
            &a.row_idx,
        );
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold:
                faer::sparse::linalg::SupernodalThreshold::AUTO,
            ..Default::default()
        };
        let ordering = match order {
            Some(p) => {
                if p.fwd.len() != a.n || p.inv.len() != a.n {
                    return Err("ordering has the wrong size".into());
                }
                SymmetricOrdering::Custom(faer::perm::PermRef::new_checked(&p.fwd, &p.inv, a.n))
            }
            None => SymmetricOrdering::Amd,
        };
        factorize_symbolic_cholesky(pattern, faer::Side::Lower, ordering, params)
            .map(std::sync::Arc::new)
            .map_err(|e| format!("symbolic Cholesky analysis failed: {e:?}"))
    }

    /// A factorization object for matrices with the analysed pattern (not yet factored). Its
    /// storage (the factor's values and faer's workspace) is allocated by the first
    /// [`Self::factor`]: an object that is never factored costs no memory.
    pub fn with_symbolic(
        symbolic: std::sync::Arc<faer::sparse::linalg::cholesky::SymbolicCholesky<usize>>,
    ) -> Self {
        SparseLlt {
            l_values: Vec::new(),
            symbolic,
            buffer: faer::dyn_stack::MemBuffer::new(faer::dyn_stack::StackReq::EMPTY),
            factored: false,
            plan: None,
        }
    }

    /// Numeric factorization of `a` (same pattern as analysed). Fails, without regularizing
    /// anything, when a pivot is not positive.
    pub fn factor(&mut self, a: &LowerCsc<T>) -> Result<(), NotPositiveDefinite> {
        use faer::linalg::cholesky::llt::factor::LltRegularization;
        self.factored = false;
        if self.l_values.len() != self.symbolic.len_val() {
            let par = parallelism();
            let req = self
                .symbolic
                .factorize_numeric_llt_scratch::<T>(par, Default::default())
                .or(self.symbolic.solve_in_place_scratch::<T>(8, par));
            self.l_values = vec![T::zero_impl(); self.symbolic.len_val()];
            self.buffer = faer::dyn_stack::MemBuffer::new(req);
        }
        let stack = faer::dyn_stack::MemStack::new(&mut self.buffer);
        let result = self.symbolic.factorize_numeric_llt::<T>(
            &mut self.l_values,
            a.as_faer(),
            faer::Side::Lower,
            LltRegularization::default(),
            parallelism(),
            stack,
            Default::default(),
        );
        let ok = result.is_ok();
        // A factor with non-finite entries proves nothing (overflowing data).
        if ok && self.l_values.iter().all(faer::traits::math_utils::is_finite) {
            self.factored = true;
            Ok(())
        } else {
            Err(NotPositiveDefinite)
        }
    }

    /// Solves $A X = B$ in place. Panics if called before a successful [`Self::factor`]
    /// (a programming error, never a user-input error).
    pub fn solve_in_place(&mut self, rhs: faer::MatMut<'_, T>) {
        assert!(self.factored, "SparseLlt::solve_in_place before a successful factor");
        let par = parallelism();
        let need = self.symbolic.solve_in_place_scratch::<T>(rhs.ncols(), par);
        if need.size_bytes() > self.buffer.len() {
            self.buffer = faer::dyn_stack::MemBuffer::new(need);
        }
        let stack = faer::dyn_stack::MemStack::new(&mut self.buffer);
        faer::sparse::linalg::cholesky::LltRef::new(&self.symbolic, &self.l_values)
            .solve_in_place_with_conj(faer::Conj::No, rhs, par, stack);
    }

    /// Solves $A X = B$ in place for $B \in \mathbb{C}^{n\times r}$ stored row by row (the
    /// first $n$ rows of `b`; any further rows are left alone; see module `triangular`), on
    /// parallel subtrees of a large supernodal factor when [`parallelism`] allows more than one
    /// thread (module `subtree`). Panics if called before a successful [`Self::factor`].
    pub fn solve_rows(&mut self, b: &mut CMat, work: &mut Vec<c64>)
    where
        T: FactorEntry + Sync,
    {
        let r = b.ncols();
        let n = self.symbolic.nrows();
        self.solve_entries(&mut b.as_mut_slice()[..n * r], r, work);
    }

    /// As [`Self::solve_rows`] for $B$ of entries `S` stored row by row in `b` ($n r$ entries):
    /// a real factor solves real right-hand sides in real arithmetic.
    pub fn solve_entries<S: RhsEntry>(&mut self, b: &mut [S], r: usize, work: &mut Vec<S>)
    where
        T: FactorEntry<S> + Sync,
    {
        assert!(self.factored, "SparseLlt::solve_entries before a successful factor");
        let threads = threads();
        if self.plan.as_ref().is_none_or(|(t, _)| *t != threads) {
            let plan = match self.symbolic.raw() {
                faer::sparse::linalg::cholesky::SymbolicCholeskyRaw::Supernodal(s) => subtree::Plan::new(s, threads),
                _ => None,
            };
            self.plan = Some((threads, plan));
        }
        let plan = self.plan.as_ref().and_then(|(_, p)| p.as_ref());
        triangular::solve_rows(&self.symbolic, &self.l_values, b, r, work, plan);
    }

    /// Number of nonzeros of the factor $L$.
    pub fn factor_nnz(&self) -> usize {
        self.symbolic.len_val()
    }
}

impl<T> SparseLlt<T> {
    /// The fill-reducing order the analysis used, new index to old (`None`: the identity).
    pub fn order(&self) -> Option<&[usize]> {
        self.symbolic.perm().map(|p| p.arrays().0)
    }

    /// The shared symbolic analysis.
    pub fn symbolic_arc(
        &self,
    ) -> std::sync::Arc<faer::sparse::linalg::cholesky::SymbolicCholesky<usize>> {
        self.symbolic.clone()
    }
}
