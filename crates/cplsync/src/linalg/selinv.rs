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
//!
//! # Supernodes
//! On large factors the same recursion runs by supernodes (columns $C$ with one row pattern
//! $R$ below them, a dense block $[L_{CC}; L_{RC}]$), with dense products (as PSelInv does):
//! from $L^{\mathsf T}Z = L^{-1}$ in block row $C$,
//! $$Z_{RC} = -Z_{RR}\,U,\qquad Z_{CC} = L_{CC}^{-\mathsf T}L_{CC}^{-1} - U^{\mathsf T}Z_{RC},\qquad U = L_{RC}L_{CC}^{-1},$$
//! where $Z_{RR}$ is gathered from the supernodes after this one. The layout follows faer's
//! choice of factor ([`SupernodalThreshold::AUTO`](faer::sparse::linalg::SupernodalThreshold)).

use super::{LowerCsc, NotPositiveDefinite};
use crate::base::Permutation;
use faer::sparse::linalg::cholesky::{SymbolicCholesky, SymbolicCholeskyRaw};
use faer::sparse::linalg::SupernodalThreshold;
use faer::{Mat, MatRef};

/// The entries of $A^{-1}$ on the pattern of $A$'s Cholesky factor (module docs).
#[derive(Clone, Debug)]
pub struct SelectedInverse {
    /// Old index to new (the factor's) index.
    inv: Vec<usize>,
    layout: Layout,
    /// $Z$ in the layout's storage.
    z: Vec<f64>,
}

/// Where each entry of $Z$ is stored (new indices).
#[derive(Clone, Debug)]
enum Layout {
    /// Column by column: the diagonal first, then the rows below it, increasing.
    Simplicial { col_ptr: Vec<usize>, row_idx: Vec<usize> },
    /// Supernode by supernode: a dense column-major block of $c + r$ rows (the $c$ columns'
    /// own rows, then the $r$ rows of the pattern below, increasing) and $c$ columns; the
    /// diagonal block is stored whole (both triangles).
    Supernodal {
        /// First column of each supernode, and the end (`n_supernodes + 1` entries).
        begin: Vec<usize>,
        /// The supernode of each column.
        of_column: Vec<usize>,
        /// Offsets of each supernode's pattern in `rows`.
        row_ptr: Vec<usize>,
        rows: Vec<usize>,
        /// Offsets of each supernode's block in `z`.
        val_ptr: Vec<usize>,
    },
}

impl SelectedInverse {
    /// Factors `a` (lower triangle; `order`, or faer's AMD when `None`; simplicial or
    /// supernodal as faer judges best) and runs the recursion of the module docs.
    ///
    /// # Errors
    /// [`NotPositiveDefinite`] when a pivot of the factorization is not positive (or the
    /// factor is not finite).
    pub fn of(a: &LowerCsc<f64>, order: Option<&Permutation>) -> Result<Self, NotPositiveDefinite> {
        Self::with_threshold(a, order, SupernodalThreshold::AUTO)
    }

    /// As [`Self::of`] with faer's choice between the two layouts given.
    pub fn with_threshold(
        a: &LowerCsc<f64>,
        order: Option<&Permutation>,
        threshold: SupernodalThreshold,
    ) -> Result<Self, NotPositiveDefinite> {
        let (symbolic, l) = factor(a, order, threshold)?;
        let inv = match symbolic.perm() {
            Some(p) => p.arrays().1.to_vec(),
            None => (0..a.n()).collect(),
        };
        let (layout, z) = match symbolic.raw() {
            SymbolicCholeskyRaw::Simplicial(s) => simplicial(s.col_ptr(), s.row_idx(), &l),
            SymbolicCholeskyRaw::Supernodal(s) => supernodal(s, &l),
        };
        Ok(SelectedInverse { inv, layout, z })
    }

    /// $(A^{-1})_{ab}$ in the original indices, if $(a, b)$ lies on the factor's pattern
    /// (always when $A_{ab} \ne 0$ or $a = b$).
    pub fn get(&self, a: usize, b: usize) -> Option<f64> {
        let (i, j) = (self.inv[a], self.inv[b]);
        let (hi, lo) = if i >= j { (i, j) } else { (j, i) };
        match &self.layout {
            Layout::Simplicial { col_ptr, row_idx } => {
                let (s, e) = (col_ptr[lo], col_ptr[lo + 1]);
                if hi == lo {
                    return Some(self.z[s]);
                }
                row_idx[s + 1..e].binary_search(&hi).ok().map(|k| self.z[s + 1 + k])
            }
            Layout::Supernodal {
                begin,
                of_column,
                row_ptr,
                rows,
                val_ptr,
            } => {
                let t = of_column[lo];
                let c = begin[t + 1] - begin[t];
                let pattern = &rows[row_ptr[t]..row_ptr[t + 1]];
                let p = if hi < begin[t + 1] {
                    Some(hi - begin[t])
                } else {
                    pattern.binary_search(&hi).ok().map(|k| c + k)
                }?;
                Some(self.z[val_ptr[t] + (lo - begin[t]) * (c + pattern.len()) + p])
            }
        }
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

    /// Number of entries computed (the factor's nonzeros; whole diagonal blocks of supernodes).
    pub fn nnz(&self) -> usize {
        self.z.len()
    }

    /// Whether the supernodal layout was used.
    pub fn is_supernodal(&self) -> bool {
        matches!(self.layout, Layout::Supernodal { .. })
    }
}

/// The recursion of the module docs on a simplicial factor (faer's layout: the diagonal first
/// in each column).
fn simplicial(col_ptr: &[usize], row_idx: &[usize], l: &[f64]) -> (Layout, Vec<f64>) {
    let n = col_ptr.len() - 1;
    // Sort each column's off-diagonal rows: the recursion merges sorted columns.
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
    (
        Layout::Simplicial {
            col_ptr: col_ptr.to_vec(),
            row_idx: rows,
        },
        z,
    )
}

/// The supernodal recursion of the module docs.
fn supernodal(
    s: &faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky<usize>,
    l: &[f64],
) -> (Layout, Vec<f64>) {
    let ns = s.n_supernodes();
    let begin: Vec<usize> = (0..=ns)
        .map(|k| {
            if k < ns {
                s.supernode_begin()[k]
            } else {
                s.supernode_end()[ns - 1]
            }
        })
        .collect();
    let n = begin[ns];
    let mut of_column = vec![0; n];
    for t in 0..ns {
        of_column[begin[t]..begin[t + 1]].fill(t);
    }
    let row_ptr: Vec<usize> = s.col_ptr_for_row_idx().to_vec();
    let rows: Vec<usize> = s.row_idx().to_vec();
    let val_ptr: Vec<usize> = s.col_ptr_for_val().to_vec();
    debug_assert!((0..ns).all(|t| rows[row_ptr[t]..row_ptr[t + 1]].windows(2).all(|w| w[0] < w[1])));
    let mut z = vec![0.0; l.len()];
    // Positions in the pattern of supernode `t` of the rows it is asked for (a merge).
    let mut position: Vec<usize> = Vec::new();
    for t in (0..ns).rev() {
        let c = begin[t + 1] - begin[t];
        let pattern = &rows[row_ptr[t]..row_ptr[t + 1]];
        let r = pattern.len();
        let block = MatRef::from_column_major_slice(&l[val_ptr[t]..val_ptr[t + 1]], c + r, c);
        let l_cc = block.subrows(0, c);
        let l_rc = block.subrows(c, r);
        // L_CC^{-1} (lower triangular: forward substitution on the identity).
        let mut linv = Mat::<f64>::identity(c, c);
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(l_cc, linv.as_mut(), faer::Par::Seq);
        let u = l_rc * &linv;
        // Z_RR, gathered from the later supernodes that own its columns.
        let mut zrr = Mat::<f64>::zeros(r, r);
        let mut b = 0;
        while b < r {
            let owner = of_column[pattern[b]];
            let (oc, opattern) = (
                begin[owner + 1] - begin[owner],
                &rows[row_ptr[owner]..row_ptr[owner + 1]],
            );
            let stride = oc + opattern.len();
            // Rows pattern[b..] in the owner's row list (its own columns, then its pattern).
            position.clear();
            let mut q = 0;
            for &row in &pattern[b..] {
                if row < begin[owner + 1] {
                    position.push(row - begin[owner]);
                } else {
                    while opattern[q] < row {
                        q += 1;
                    }
                    debug_assert_eq!(opattern[q], row, "supernode {owner} misses row {row} of supernode {t}");
                    position.push(oc + q);
                }
            }
            let first = b;
            while b < r && of_column[pattern[b]] == owner {
                let column = val_ptr[owner] + (pattern[b] - begin[owner]) * stride;
                for a in b..r {
                    let v = z[column + position[a - first]];
                    zrr[(a, b)] = v;
                    zrr[(b, a)] = v;
                }
                b += 1;
            }
        }
        let zrc = -(&zrr * &u);
        let zcc = linv.transpose() * &linv - u.transpose() * &zrc;
        let out = &mut z[val_ptr[t]..val_ptr[t + 1]];
        for j in 0..c {
            for i in 0..c {
                out[j * (c + r) + i] = zcc[(i, j)];
            }
            for i in 0..r {
                out[j * (c + r) + c + i] = zrc[(i, j)];
            }
        }
    }
    (
        Layout::Supernodal {
            begin,
            of_column,
            row_ptr,
            rows,
            val_ptr,
        },
        z,
    )
}

/// The Cholesky factor of $P A P^{\mathsf T}$ (`order`, or AMD) and its values.
fn factor(
    a: &LowerCsc<f64>,
    order: Option<&Permutation>,
    threshold: SupernodalThreshold,
) -> Result<(SymbolicCholesky<usize>, Vec<f64>), NotPositiveDefinite> {
    use faer::linalg::cholesky::llt::factor::LltRegularization;
    use faer::sparse::linalg::cholesky::{factorize_symbolic_cholesky, CholeskySymbolicParams, SymmetricOrdering};
    let n = a.n();
    let params = CholeskySymbolicParams {
        supernodal_flop_ratio_threshold: threshold,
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
    Ok((symbolic, values))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A random sparse SPD matrix: a random sparse pattern made diagonally dominant.
    fn random_spd(n: usize, density: f64, seed: u64) -> Vec<Vec<f64>> {
        let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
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
        for (n, density, seed) in [
            (1, 0.0, 1),
            (2, 1.0, 2),
            (7, 0.3, 3),
            (40, 0.08, 4),
            (60, 0.03, 5),
            (30, 1.0, 6),
        ] {
            let a = random_spd(n, density, seed);
            for threshold in [
                SupernodalThreshold::FORCE_SIMPLICIAL,
                SupernodalThreshold::FORCE_SUPERNODAL,
            ] {
                let z = SelectedInverse::with_threshold(&lower(&a), None, threshold).expect("SPD");
                // faer factors tiny matrices simplicially even when asked for supernodes.
                if threshold == SupernodalThreshold::FORCE_SIMPLICIAL {
                    assert!(!z.is_supernodal());
                } else if n >= 30 {
                    assert!(z.is_supernodal(), "n = {n}");
                }
                let inv = dense_inverse(&a);
                let mut checked = 0;
                for i in 0..n {
                    for j in 0..n {
                        if let Some(v) = z.get(i, j) {
                            assert!(
                                (v - inv[i][j]).abs() <= 1e-12 * (1.0 + inv[i][j].abs()),
                                "n={n} ({i},{j}): {v} vs {}",
                                inv[i][j]
                            );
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
        for (order, threshold) in [
            (None, SupernodalThreshold::FORCE_SIMPLICIAL),
            (
                Some(Permutation::from_fwd(fwd.clone())),
                SupernodalThreshold::FORCE_SIMPLICIAL,
            ),
            (None, SupernodalThreshold::FORCE_SUPERNODAL),
            (Some(Permutation::from_fwd(fwd)), SupernodalThreshold::FORCE_SUPERNODAL),
        ] {
            let z = SelectedInverse::with_threshold(&lower(&a), order.as_ref(), threshold).expect("SPD");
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
        for threshold in [
            SupernodalThreshold::FORCE_SIMPLICIAL,
            SupernodalThreshold::FORCE_SUPERNODAL,
        ] {
            assert!(SelectedInverse::with_threshold(&lower(&a), None, threshold).is_err());
        }
    }
}
