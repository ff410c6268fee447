//! Triangular solves with a faer Cholesky factor $A = P^T L L^H P$ on right-hand sides stored
//! row by row, as [`super::CMat`] stores $Y \in \mathbb{C}^{n\times r}$: row $i$ holds the $r$
//! entries of unknown $i$ contiguously, so each update $x_i \mathrel{-}= L_{ij} x_j$ is one short
//! vector operation. For the rank $r \le 4$ of the staircase this does about a third of the
//! instructions of faer's column-by-column solve (which also needs a column-major copy).
//!
//! Both of faer's factor layouts are handled: simplicial (compressed columns, diagonal entry
//! first) and supernodal (per supernode a dense column-major block: the lower-triangular
//! diagonal block on top of the rows listed in the supernode's pattern).

use faer::sparse::linalg::cholesky::{SymbolicCholesky, SymbolicCholeskyRaw};

use super::c64;
use super::subtree::Plan;

/// An entry of a right-hand side: complex, or real (for a real factor whose right-hand sides
/// are real).
pub trait RhsEntry:
    Copy + Default + Send + Sync + std::ops::Add<Output = Self> + std::ops::AddAssign + std::ops::SubAssign + std::ops::MulAssign<f64>
{
}
impl RhsEntry for c64 {}
impl RhsEntry for f64 {}

/// An entry of a Cholesky factor acting on right-hand sides of entries `S`.
pub trait FactorEntry<S: RhsEntry = c64>: Copy {
    /// $\bar l$.
    fn conj(self) -> Self;
    /// $\Re l$ (the diagonal of $L$ is real and positive).
    fn re(self) -> f64;
    /// $l x$.
    fn mul(self, x: S) -> S;
}

/// A real factor entry acts on real and complex right-hand sides alike ($lx$ scales $x$).
macro_rules! real_factor_entry {
    ($t:ty) => {
        impl<S: RhsEntry> FactorEntry<S> for $t {
            #[inline(always)]
            fn conj(self) -> Self {
                self
            }
            #[inline(always)]
            fn re(self) -> f64 {
                self as f64
            }
            #[inline(always)]
            fn mul(self, mut x: S) -> S {
                x *= self as f64;
                x
            }
        }
    };
}
real_factor_entry!(f64);
real_factor_entry!(f32);

impl FactorEntry for c64 {
    #[inline(always)]
    fn conj(self) -> Self {
        c64::new(self.re, -self.im)
    }
    #[inline(always)]
    fn re(self) -> f64 {
        self.re
    }
    #[inline(always)]
    fn mul(self, x: c64) -> c64 {
        self * x
    }
}

/// Solves $A X = B$ in place for $B$ stored row by row ($n \times r$, `b.len() = n r`), with the
/// factor `values` of `symbolic`; `work` is scratch of any size.
/// `plan` (for a supernodal factor) runs the solves on parallel subtrees ([`super::subtree`]).
pub fn solve_rows<S: RhsEntry, T: FactorEntry<S> + Sync>(
    symbolic: &SymbolicCholesky<usize>,
    values: &[T],
    b: &mut [S],
    r: usize,
    work: &mut Vec<S>,
    plan: Option<&Plan>,
) {
    match r {
        1 => solve_fixed::<S, T, 1>(symbolic, values, b, work, plan),
        2 => solve_fixed::<S, T, 2>(symbolic, values, b, work, plan),
        3 => solve_fixed::<S, T, 3>(symbolic, values, b, work, plan),
        4 => solve_fixed::<S, T, 4>(symbolic, values, b, work, plan),
        _ => {
            // Wider blocks: four columns at a time.
            let n = symbolic.nrows();
            let mut strip = Vec::new();
            let mut k0 = 0;
            while k0 < r {
                let w = (r - k0).min(4);
                strip.clear();
                for i in 0..n {
                    strip.extend_from_slice(&b[i * r + k0..i * r + k0 + w]);
                }
                solve_rows(symbolic, values, &mut strip, w, work, plan);
                for i in 0..n {
                    b[i * r + k0..i * r + k0 + w].copy_from_slice(&strip[i * w..(i + 1) * w]);
                }
                k0 += w;
            }
        }
    }
}

#[inline(always)]
fn sub_mul<S: RhsEntry, T: FactorEntry<S>, const R: usize>(xi: &mut [S; R], l: T, v: &[S; R]) {
    for k in 0..R {
        xi[k] -= l.mul(v[k]);
    }
}

#[inline(always)]
fn scale<S: RhsEntry, const R: usize>(xj: &mut [S; R], d: f64) {
    for v in xj.iter_mut() {
        *v *= d;
    }
}

/// The forward solve $Ly = b$ on one supernode: its columns `start..start + size` (the dense
/// column-major `block`: the diagonal block over the rows of `pattern`), updating only the
/// first `own` rows of the pattern (all of them in a sequential solve; see
/// [`super::subtree`]). Each row receives its updates in increasing column order, as in a
/// column-by-column solve.
#[inline]
pub(crate) fn forward_supernode<S: RhsEntry, T: FactorEntry<S>, const R: usize>(
    x: &mut [[S; R]],
    block: &[T],
    start: usize,
    size: usize,
    pattern: &[usize],
    own: usize,
    tmp: &mut Vec<[S; R]>,
) {
    let ld = size + pattern.len();
    let diag = &mut x[start..start + size];
    for c in 0..size {
        let col = &block[c * ld..c * ld + size];
        let mut xj = diag[c];
        scale(&mut xj, 1.0 / col[c].re());
        diag[c] = xj;
        for (xi, &l) in diag[c + 1..].iter_mut().zip(&col[c + 1..]) {
            sub_mul(xi, l, &xj);
        }
    }
    update_rows(x, block, start, size, ld, &pattern[..own], 0, tmp);
}

/// $x_i \mathrel{-}= \sum_c L_{ic}x_c$ over the supernode's columns for the pattern rows
/// `rows` (which start at position `offset` of the pattern): the rows are gathered once, so
/// that each column's update is a contiguous vector operation.
#[inline]
#[allow(clippy::too_many_arguments)]
pub(crate) fn update_rows<S: RhsEntry, T: FactorEntry<S>, const R: usize>(
    x: &mut [[S; R]],
    block: &[T],
    start: usize,
    size: usize,
    ld: usize,
    rows: &[usize],
    offset: usize,
    tmp: &mut Vec<[S; R]>,
) {
    if rows.is_empty() {
        return;
    }
    tmp.clear();
    tmp.extend(rows.iter().map(|&i| x[i]));
    for c in 0..size {
        let xj = x[start + c];
        let first = c * ld + size + offset;
        for (t, &l) in tmp.iter_mut().zip(&block[first..first + rows.len()]) {
            sub_mul(t, l, &xj);
        }
    }
    for (&i, t) in rows.iter().zip(tmp.iter()) {
        x[i] = *t;
    }
}

/// The backward solve $L^Hx = y$ on one supernode (layout as in [`forward_supernode`]); the
/// pattern rows (ancestors, already solved) are gathered once.
#[inline]
pub(crate) fn backward_supernode<S: RhsEntry, T: FactorEntry<S>, const R: usize>(
    x: &mut [[S; R]],
    block: &[T],
    start: usize,
    size: usize,
    pattern: &[usize],
    tmp: &mut Vec<[S; R]>,
) {
    let ld = size + pattern.len();
    tmp.clear();
    tmp.extend(pattern.iter().map(|&i| x[i]));
    for c in (0..size).rev() {
        let col = &block[c * ld..(c + 1) * ld];
        let mut acc = x[start + c];
        for (xi, &l) in x[start + c + 1..start + size].iter().zip(&col[c + 1..size]) {
            sub_mul(&mut acc, l.conj(), xi);
        }
        // The pattern part of the dot product in four independent partial sums (a single
        // accumulator would wait on each multiply-add's latency).
        let below = &col[size..];
        let mut part = [[S::default(); R]; 4];
        let (quads, rest) = tmp.as_chunks::<4>();
        let (lquads, lrest) = below.as_chunks::<4>();
        for (t4, l4) in quads.iter().zip(lquads) {
            for u in 0..4 {
                sub_mul(&mut part[u], l4[u].conj(), &t4[u]);
            }
        }
        for (t, &l) in rest.iter().zip(lrest) {
            sub_mul(&mut part[0], l.conj(), t);
        }
        for k in 0..R {
            acc[k] += (part[0][k] + part[1][k]) + (part[2][k] + part[3][k]);
        }
        scale(&mut acc, 1.0 / col[c].re());
        x[start + c] = acc;
    }
}

/// $x_j \leftarrow L_{jj}^{-1}x_j$, then $x_i \mathrel{-}= L_{ij}x_j$ for the listed rows.
#[inline(always)]
fn forward_column<S: RhsEntry, T: FactorEntry<S>, const R: usize>(
    x: &mut [[S; R]],
    j: usize,
    diag: T,
    rows: impl Iterator<Item = usize>,
    vals: &[T],
) {
    let mut xj = x[j];
    scale(&mut xj, 1.0 / diag.re());
    x[j] = xj;
    for (i, &l) in rows.zip(vals) {
        sub_mul(&mut x[i], l, &xj);
    }
}

/// $x_j \leftarrow L_{jj}^{-1}(x_j - \sum_i ar L_{ij}x_i)$ over the listed rows.
#[inline(always)]
fn backward_column<S: RhsEntry, T: FactorEntry<S>, const R: usize>(
    x: &mut [[S; R]],
    j: usize,
    diag: T,
    rows: impl Iterator<Item = usize>,
    vals: &[T],
) {
    let mut acc = x[j];
    for (i, &l) in rows.zip(vals) {
        sub_mul(&mut acc, l.conj(), &x[i]);
    }
    scale(&mut acc, 1.0 / diag.re());
    x[j] = acc;
}

fn solve_fixed<S: RhsEntry, T: FactorEntry<S> + Sync, const R: usize>(
    symbolic: &SymbolicCholesky<usize>,
    values: &[T],
    b: &mut [S],
    work: &mut Vec<S>,
    plan: Option<&Plan>,
) {
    let n = symbolic.nrows();
    debug_assert_eq!(b.len(), n * R);
    if work.len() != n * R {
        work.resize(n * R, S::default());
    }
    let (x, _) = work.as_chunks_mut::<R>();
    let (bb, _) = b.as_chunks_mut::<R>();
    // x = P b
    match symbolic.perm() {
        Some(perm) => {
            for (xi, &f) in x.iter_mut().zip(perm.arrays().0) {
                *xi = bb[f];
            }
        }
        None => x.copy_from_slice(bb),
    }
    match symbolic.raw() {
        SymbolicCholeskyRaw::Simplicial(s) => {
            let (ptr, idx) = (s.col_ptr(), s.row_idx());
            // L y = x: column j scatters into the rows below its diagonal (stored first).
            for j in 0..n {
                let (p0, p1) = (ptr[j], ptr[j + 1]);
                let below = &idx[p0 + 1..p1];
                forward_column(x, j, values[p0], below.iter().copied(), &values[p0 + 1..p1]);
            }
            // L^H z = y: column j gathers from the same rows.
            for j in (0..n).rev() {
                let (p0, p1) = (ptr[j], ptr[j + 1]);
                let below = &idx[p0 + 1..p1];
                backward_column(x, j, values[p0], below.iter().copied(), &values[p0 + 1..p1]);
            }
        }
        SymbolicCholeskyRaw::Supernodal(s) if plan.is_some() => {
            super::subtree::solve(plan.expect("checked"), s, values, x);
        }
        SymbolicCholeskyRaw::Supernodal(s) => {
            let (begin, end, val_ptr) = (s.supernode_begin(), s.supernode_end(), s.col_ptr_for_val());
            let ns = s.n_supernodes();
            let mut tmp = Vec::new();
            for sn in 0..ns {
                let pattern = s.supernode(sn).pattern();
                let block = &values[val_ptr[sn]..val_ptr[sn + 1]];
                forward_supernode(x, block, begin[sn], end[sn] - begin[sn], pattern, pattern.len(), &mut tmp);
            }
            for sn in (0..ns).rev() {
                let block = &values[val_ptr[sn]..val_ptr[sn + 1]];
                backward_supernode(x, block, begin[sn], end[sn] - begin[sn], s.supernode(sn).pattern(), &mut tmp);
            }
        }
    }
    // b = P^T x
    match symbolic.perm() {
        Some(perm) => {
            for (bi, &v) in bb.iter_mut().zip(perm.arrays().1) {
                *bi = x[v];
            }
        }
        None => bb.copy_from_slice(x),
    }
}

#[cfg(test)]
mod tests {
    use super::super::{CMat, LowerCsc, SparseLlt};
    use super::*;
    use faer::sparse::linalg::cholesky::{factorize_symbolic_cholesky, CholeskySymbolicParams, SymmetricOrdering};
    use faer::sparse::linalg::SupernodalThreshold;

    /// A Hermitian positive-definite matrix with the sparsity of a `k x k` grid plus chords.
    fn grid(k: usize) -> LowerCsc<c64> {
        let n = k * k;
        let mut t = Vec::new();
        for i in 0..n {
            t.push((i, i, c64::new(9.0 + (i % 7) as f64, 0.0)));
            let (a, b) = (i / k, i % k);
            let mut link = |j: usize, w: f64| t.push((i.max(j), i.min(j), c64::new(-w, 0.3 * w)));
            if b + 1 < k {
                link(i + 1, 1.0);
            }
            if a + 1 < k {
                link(i + k, 0.7);
            }
            if i % 5 == 0 && i + 3 * k + 1 < n {
                link(i + 3 * k + 1, 0.4);
            }
        }
        LowerCsc::from_triplets(n, t)
    }

    fn check(threshold: SupernodalThreshold, ordering: SymmetricOrdering<'_, usize>) {
        let a = grid(12);
        let n = a.n();
        let params = CholeskySymbolicParams { supernodal_flop_ratio_threshold: threshold, ..Default::default() };
        let sym = factorize_symbolic_cholesky(a.as_faer().symbolic(), faer::Side::Lower, ordering, params).unwrap();
        let mut llt = SparseLlt::<c64>::with_symbolic(std::sync::Arc::new(sym));
        llt.factor(&a).unwrap();
        for r in 1..=6 {
            let data: Vec<c64> =
                (0..n * r).map(|k| c64::new((k as f64 * 0.37).sin(), (k as f64 * 0.11).cos())).collect();
            let mut ours = CMat::from_rows(n, r, data.clone());
            llt.solve_rows(&mut ours, &mut Vec::new());
            let mut theirs = faer::Mat::<c64>::from_fn(n, r, |i, k| data[i * r + k]);
            llt.solve_in_place(theirs.as_mut());
            let err = (0..n)
                .flat_map(|i| (0..r).map(move |k| (i, k)))
                .map(|(i, k)| (ours.get(i, k) - theirs[(i, k)]).norm())
                .fold(0.0, f64::max);
            assert!(err < 1e-13, "r = {r}: max difference {err:e}");
        }
    }

    /// The subtree-parallel solve (module `subtree`) is bitwise the sequential one, on 2 and 4
    /// threads, complex and real factors, widths 1..6.
    #[test]
    fn subtree_parallel_solves_match_sequential() {
        use super::super::subtree::Plan;
        let a = grid(40);
        let n = a.n();
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
            ..Default::default()
        };
        let sym = std::sync::Arc::new(
            factorize_symbolic_cholesky(a.as_faer().symbolic(), faer::Side::Lower, SymmetricOrdering::Amd, params)
                .unwrap(),
        );
        let mut llt = SparseLlt::<c64>::with_symbolic(sym.clone());
        llt.factor(&a).unwrap();
        let SymbolicCholeskyRaw::Supernodal(s) = sym.raw() else { panic!("supernodal forced") };
        for threads in [2, 4] {
            let plan = Plan::with_threshold(s, threads, 0).expect("a plan");
            assert!(plan.forks() >= 1, "the grid's tree forks");
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            for r in 1..=6 {
                let data: Vec<c64> =
                    (0..n * r).map(|k| c64::new((k as f64 * 0.37).sin(), (k as f64 * 0.11).cos())).collect();
                let mut seq = data.clone();
                solve_rows(&sym, &llt.l_values, &mut seq, r, &mut Vec::new(), None);
                let mut par = data.clone();
                pool.install(|| solve_rows(&sym, &llt.l_values, &mut par, r, &mut Vec::new(), Some(&plan)));
                // Every row receives its updates in the sequential order: bitwise equal.
                assert_eq!(seq, par, "threads {threads}, r = {r}");
            }
            // A real factor (the Laplacian's case).
            let real: Vec<f64> = llt.l_values.iter().map(|v| v.re).collect();
            let data: Vec<c64> = (0..n * 2).map(|k| c64::new((k as f64).cos(), 0.5)).collect();
            let mut seq = data.clone();
            solve_rows(&sym, &real, &mut seq, 2, &mut Vec::new(), None);
            let mut par = data;
            pool.install(|| solve_rows(&sym, &real, &mut par, 2, &mut Vec::new(), Some(&plan)));
            assert_eq!(seq, par, "real factor");
        }
    }

    #[test]
    fn row_solves_match_faer_simplicial_and_supernodal() {
        check(SupernodalThreshold::FORCE_SIMPLICIAL, SymmetricOrdering::Amd);
        check(SupernodalThreshold::FORCE_SUPERNODAL, SymmetricOrdering::Amd);
        let n = 144;
        let fwd: Vec<usize> = (0..n).map(|i| (i * 89) % n).collect();
        let mut inv = vec![0; n];
        for (i, &f) in fwd.iter().enumerate() {
            inv[f] = i;
        }
        let perm = faer::perm::PermRef::new_checked(&fwd, &inv, n);
        check(SupernodalThreshold::FORCE_SIMPLICIAL, SymmetricOrdering::Custom(perm));
        check(SupernodalThreshold::FORCE_SUPERNODAL, SymmetricOrdering::Custom(perm));
    }
}
