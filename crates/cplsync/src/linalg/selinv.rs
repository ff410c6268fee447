//! Selected inversion: the entries of $A^{-1}$ on the sparsity pattern of the Cholesky factor
//! of a sparse symmetric positive definite $A$, without forming $A^{-1}$ (Takahashi, Fagan,
//! Chen 1973; Erisman and Tinney 1975).
//!
//! With $P A P^{\mathsf T} = L L^{\mathsf T}$ ($L$ simplicial, lower, fill-reducing $P$) and
//! $Z = (P A P^{\mathsf T})^{-1} = L^{-\mathsf T} L^{-1}$, the identity $L^{\mathsf T} Z = L^{-1}$
//! (lower triangular, diagonal $1/L_{jj}$) read in row $j$ gives, for $j = n-1, \dots, 0$ and
//! $\mathcal S_j = \{k > j : L_{kj} \ne 0\}$,
//! $$Z_{ij} = -\frac1{L_{jj}}\sum_{k\in\mathcal S_j} Z_{ik} L_{kj}\quad (i \in \mathcal S_j),\qquad
//! Z_{jj} = \frac1{L_{jj}}\Big(\frac1{L_{jj}} - \sum_{k\in\mathcal S_j} L_{kj} Z_{kj}\Big).$$
//! Every $Z_{ik}$ it reads has $i, k \in \mathcal S_j$, an entry of the factor's pattern (the
//! rows of column $j$ form a clique of the filled graph) in a column $> j$, computed already.
//! Reading $Z_{ik}$, $k < i$, for all $i \in \mathcal S_j$ is one merge of $\mathcal S_j$ with column
//! $k$'s sorted rows, so the cost is about $\sum_j |\mathcal S_j|^2$, the factorization's.
//! Since the pattern of $A$ lies inside that of $L + L^{\mathsf T}$, every entry $(A^{-1})_{ab}$
//! with $A_{ab} \ne 0$ (in particular dense diagonal blocks) is available.

use super::{LowerCsc, NotPositiveDefinite};
use crate::base::Permutation;

/// The entries of $A^{-1}$ on the pattern of $A$'s Cholesky factor (module docs).
#[derive(Clone, Debug)]
pub struct SelectedInverse {
    /// Old index to new (the factor's) index.
    inv: Vec<usize>,
    /// Columns of the factor's pattern in the new indices: diagonal first, then the rows
    /// below it, increasing.
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// $Z$ on that pattern.
    z: Vec<f64>,
}

impl SelectedInverse {
    /// Factors `a` (lower triangle; simplicial Cholesky, `order` or faer's AMD when `None`)
    /// and runs the recursion of the module docs.
    ///
    /// # Errors
    /// [`NotPositiveDefinite`] when a pivot of the factorization is not positive (or the
    /// factor is not finite).
    pub fn of(a: &LowerCsc<f64>, order: Option<&Permutation>) -> Result<Self, NotPositiveDefinite> {
        let (perm_inv, col_ptr, row_idx, l) = simplicial_factor(a, order)?;
        let n = a.n();
        // Sort each column's off-diagonal rows (faer keeps the diagonal first; sorted rows
        // let the recursion find Z_ik by binary search).
        let mut rows = Vec::with_capacity(row_idx.len());
        let mut vals = Vec::with_capacity(row_idx.len());
        let mut pairs: Vec<(usize, f64)> = Vec::new();
        for j in 0..n {
            let (s, e) = (col_ptr[j], col_ptr[j + 1]);
            debug_assert_eq!(row_idx[s], j, "faer stores the diagonal first");
            pairs.clear();
            pairs.extend((s + 1..e).map(|p| (row_idx[p], l[p])));
            pairs.sort_unstable_by_key(|&(r, _)| r);
            rows.push(j);
            vals.push(l[s]);
            for &(r, v) in &pairs {
                rows.push(r);
                vals.push(v);
            }
        }
        let mut z = vec![0.0; rows.len()];
        let mut sums: Vec<f64> = Vec::new();
        for j in (0..n).rev() {
            let (s, e) = (col_ptr[j], col_ptr[j + 1]);
            let d = vals[s];
            let below = &rows[s + 1..e];
            let lj = &vals[s + 1..e];
            // sums[a] = sum_b Z_{r_a r_b} L_{r_b j}. Z is symmetric: each pair a < b is read
            // once, as Z_{r_b r_a} in column r_a, whose rows after r_a include r_{a+1}.. (a
            // merge of two sorted lists, no search).
            sums.clear();
            sums.extend(below.iter().zip(lj).map(|(&r, &l)| z[col_ptr[r]] * l));
            for (a, &ra) in below.iter().enumerate() {
                let mut b = a + 1;
                if b == below.len() {
                    break;
                }
                for p in col_ptr[ra] + 1..col_ptr[ra + 1] {
                    if rows[p] == below[b] {
                        sums[a] += z[p] * lj[b];
                        sums[b] += z[p] * lj[a];
                        b += 1;
                        if b == below.len() {
                            break;
                        }
                    }
                }
                debug_assert_eq!(b, below.len(), "column {ra} misses a row of column {j}");
            }
            for (a, sum) in sums.iter().enumerate() {
                z[s + 1 + a] = -sum / d;
            }
            let sum: f64 = lj.iter().zip(&z[s + 1..e]).map(|(l, z)| l * z).sum();
            z[s] = (1.0 / d - sum) / d;
        }
        Ok(SelectedInverse { inv: perm_inv, col_ptr, row_idx: rows, z })
    }

    /// $(A^{-1})_{ab}$ in the original indices, if $(a, b)$ lies on the factor's pattern
    /// (always when $A_{ab} \ne 0$ or $a = b$).
    pub fn get(&self, a: usize, b: usize) -> Option<f64> {
        let (i, j) = (self.inv[a], self.inv[b]);
        let (hi, lo) = if i >= j { (i, j) } else { (j, i) };
        let (s, e) = (self.col_ptr[lo], self.col_ptr[lo + 1]);
        if hi == lo {
            return Some(self.z[s]);
        }
        self.row_idx[s + 1..e].binary_search(&hi).ok().map(|k| self.z[s + 1 + k])
    }

    /// The dense block $(A^{-1})_{II}$ for the original indices `idx` (row-major,
    /// `idx.len()`$^2$ entries), `None` if some pair is off the pattern.
    pub fn block(&self, idx: &[usize]) -> Option<Vec<f64>> {
        let mut out = Vec::with_capacity(idx.len() * idx.len());
        for &a in idx {
            for &b in idx {
                out.push(self.get(a, b)?);
            }
        }
        Some(out)
    }

    /// Number of entries computed (the factor's nonzeros).
    pub fn nnz(&self) -> usize {
        self.z.len()
    }
}

/// A simplicial Cholesky factor of $P A P^{\mathsf T}$: (old-to-new permutation, column
/// pointers, row indices, values), faer's layout (diagonal first in each column).
fn simplicial_factor(
    a: &LowerCsc<f64>,
    order: Option<&Permutation>,
) -> Result<(Vec<usize>, Vec<usize>, Vec<usize>, Vec<f64>), NotPositiveDefinite> {
    use faer::linalg::cholesky::llt::factor::LltRegularization;
    use faer::sparse::linalg::cholesky::{
        factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholeskyRaw, SymmetricOrdering,
    };
    let n = a.n();
    let params = CholeskySymbolicParams {
        supernodal_flop_ratio_threshold: faer::sparse::linalg::SupernodalThreshold::FORCE_SIMPLICIAL,
        ..Default::default()
    };
    let ordering = match order {
        Some(p) => SymmetricOrdering::Custom(faer::perm::PermRef::new_checked(&p.fwd, &p.inv, n)),
        None => SymmetricOrdering::Amd,
    };
    let faer_a = a.as_faer();
    let symbolic = factorize_symbolic_cholesky(faer_a.symbolic(), faer::Side::Lower, ordering, params)
        .map_err(|_| NotPositiveDefinite)?;
    let mut values = vec![0.0; symbolic.len_val()];
    let par = faer::Par::Seq;
    let req = symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default());
    let mut buffer = faer::dyn_stack::MemBuffer::new(req);
    let stack = faer::dyn_stack::MemStack::new(&mut buffer);
    symbolic
        .factorize_numeric_llt::<f64>(
            &mut values,
            faer_a,
            faer::Side::Lower,
            LltRegularization::default(),
            par,
            stack,
            Default::default(),
        )
        .map_err(|_| NotPositiveDefinite)?;
    if !values.iter().all(|v| v.is_finite()) {
        return Err(NotPositiveDefinite);
    }
    let inv = match symbolic.perm() {
        Some(p) => p.arrays().1.to_vec(),
        None => (0..n).collect(),
    };
    let SymbolicCholeskyRaw::Simplicial(s) = symbolic.raw() else {
        unreachable!("FORCE_SIMPLICIAL gives a simplicial factor")
    };
    Ok((inv, s.col_ptr().to_vec(), s.row_idx().to_vec(), values))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A random sparse SPD matrix: a random sparse pattern made diagonally dominant.
    fn random_spd(n: usize, density: f64, seed: u64) -> Vec<Vec<f64>> {
        let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let mut next = move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 11) as f64) / ((1u64 << 53) as f64)
        };
        let mut a = vec![vec![0.0; n]; n];
        for i in 0..n {
            for j in 0..i {
                if next() < density {
                    let v = next() * 2.0 - 1.0;
                    a[i][j] = v;
                    a[j][i] = v;
                }
            }
        }
        for i in 0..n {
            a[i][i] = a[i].iter().map(|v| v.abs()).sum::<f64>() + 0.1 + next();
        }
        a
    }

    fn lower(a: &[Vec<f64>]) -> LowerCsc<f64> {
        let n = a.len();
        let mut t = Vec::new();
        for j in 0..n {
            for i in j..n {
                if a[i][j] != 0.0 {
                    t.push((i, j, a[i][j]));
                }
            }
        }
        LowerCsc::from_triplets(n, t)
    }

    fn dense_inverse(a: &[Vec<f64>]) -> Vec<Vec<f64>> {
        use faer::linalg::solvers::DenseSolveCore;
        let n = a.len();
        let m = faer::Mat::<f64>::from_fn(n, n, |i, j| a[i][j]);
        let inv = m.llt(faer::Side::Lower).expect("SPD").inverse();
        (0..n).map(|i| (0..n).map(|j| inv[(i, j)]).collect()).collect()
    }

    #[test]
    fn selected_entries_equal_the_dense_inverse() {
        for (n, density, seed) in [(1, 0.0, 1), (2, 1.0, 2), (7, 0.3, 3), (40, 0.08, 4), (60, 0.03, 5), (30, 1.0, 6)] {
            let a = random_spd(n, density, seed);
            let z = SelectedInverse::of(&lower(&a), None).expect("SPD");
            let inv = dense_inverse(&a);
            let mut checked = 0;
            for i in 0..n {
                for j in 0..n {
                    if let Some(v) = z.get(i, j) {
                        assert!((v - inv[i][j]).abs() <= 1e-12 * (1.0 + inv[i][j].abs()), "n={n} ({i},{j}): {v} vs {}", inv[i][j]);
                        assert_eq!(Some(v), z.get(j, i));
                        checked += 1;
                    } else {
                        assert!(a[i][j] == 0.0, "entry ({i},{j}) of A is off the pattern");
                    }
                }
            }
            assert!(checked >= n, "the diagonal at least");
        }
    }

    #[test]
    fn a_custom_order_gives_the_same_inverse_and_dense_blocks() {
        let mut a = random_spd(25, 0.15, 9);
        // A dense 3x3 block on 0..3 (a pose's block of a Hessian).
        for (i, j) in [(1, 0), (2, 0), (2, 1)] {
            a[i][j] = 0.05;
            a[j][i] = 0.05;
        }
        let inv = dense_inverse(&a);
        let fwd: Vec<usize> = (0..25).rev().collect();
        for order in [None, Some(Permutation::from_fwd(fwd))] {
            let z = SelectedInverse::of(&lower(&a), order.as_ref()).expect("SPD");
            for i in 0..25 {
                assert!((z.get(i, i).unwrap() - inv[i][i]).abs() < 1e-12);
            }
            let block = z.block(&[0, 1, 2]).expect("a dense block of A is on the pattern");
            for (k, v) in block.iter().enumerate() {
                assert!((v - inv[k / 3][k % 3]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn an_indefinite_matrix_is_refused() {
        let a = vec![vec![1.0, 2.0], vec![2.0, 1.0]];
        assert!(SelectedInverse::of(&lower(&a), None).is_err());
    }
}
