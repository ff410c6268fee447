//! The rank-1 preconditioner in tangent coordinates.
//!
//! At rank 1 the tangent space of $\mathrm{OB}(1, n)$ at $x$ is $\{\,iD\theta : \theta\in\mathbb R^n\}$
//! with $D = \operatorname{diag}(x)$, and $\theta \mapsto iD\theta$ is an isometry. In these
//! coordinates the Riemannian Hessian of $F(x) = x^H\tilde Qx$ is the real matrix
//! $H_\theta = 2\Re(D^H(\tilde Q - \Lambda)D)$ (Appendix B.1). The complex preconditioner
//! $\tfrac12\operatorname{proj}_x(\tilde Q + \delta I)^{-1}$ acts in these coordinates as
//! $\tfrac12\Re(D^H(\tilde Q+\delta I)^{-1}D)$, the inverse of a Schur complement of the real
//! $2n\times 2n$ form of $D^H\tilde QD$ in which the radial directions $D s$ (normal to the
//! manifold) still couple to the tangent ones; on large graphs that coupling spreads its
//! spectrum (dense spectra of Cities: condition 1.7, 2.2, 2.9 at $10^3$, $2\cdot10^3$,
//! $4.5\cdot10^3$ poses). This module applies instead
//! $$P_\theta = \tfrac12\,\Re\big(D_0^H(\tilde Q+\delta I)D_0\big)^{-1},$$
//! the Hessian without its multiplier term $-\Lambda$ (small: $\Lambda_{ii}$ is of the size of the
//! residuals), frozen at the rotations $x_0$ it was factored at (condition 1.25, 1.38, 1.57 on
//! the same graphs; the iterate's own $D$ would give 1.20, 1.33, 1.46).
//!
//! $\tilde Q$ is dense, but with $\rho = a + ib$ the real quadratic form
//! $\theta \mapsto (D\theta)^H\tilde Q(D\theta) = \min_\rho [\rho; D\theta]^HK[\rho; D\theta]$ is the Schur
//! complement of the sparse real matrix of size $3n-2$
//! $$K_\theta = \begin{bmatrix} L_\circ & 0 & \Re(\tilde V_\circ D)\\ 0 & L_\circ & \Im(\tilde V_\circ D)\\
//!   \cdot & \cdot & \Re(D^HMD) + \delta I\end{bmatrix},$$
//! so one sparse Cholesky factorization gives $P_\theta$: $\theta = K_\theta^{-1}[0; 0; \gamma]$.
//!
//! $K_\theta$ is factored and stored in single precision (its solves run in double precision on
//! real right-hand sides): a preconditioner only has to be symmetric positive definite, which
//! $(\tilde L\tilde L^T)^{-1}$ is for any factor $\tilde L$, and the $2.2\times$ more entries of
//! the real $3n$ factor then take half the bytes of the complex $2n$ one. At $10^6$ poses:
//! factorization 6.3 s instead of 10.4 s in double precision, 0.95 GB instead of 1.9 GB, for
//! 50 tCG iterations instead of 44. Should the rounded matrix not be positive definite, the
//! shift is raised ([`factor_raising`]), and failing that the solver falls back to
//! $(\tilde Q + \delta I)^{-1}$.
//!
//! On large graphs ([`crate::Options::tangent_refactor_poses`]) $K_\theta$ is filled and factored
//! once more, at the first accepted iterate $x_1$, now with the multipliers there on its
//! rotation diagonal: $P_\theta = \tfrac12\Re(D_1^H(\tilde Q - \Lambda_1 + \delta I)D_1)^{-1}$, the
//! exact Riemannian Hessian at $x_1$ up to the shift ([`TangentPreconditioner::refactor_pending`]).
//! The first step from the chordal start takes the iterate close enough to the optimum that
//! $\tilde Q - \Lambda_1$ is nearly positive semidefinite; at $x_0$ it is not.

use std::sync::Arc;

use faer::sparse::linalg::cholesky::SymbolicCholesky;

use crate::error::{Error, Result};
use crate::relaxation::factors::factor_raising;
use crate::linalg::{c64, CMat, LowerCsc, SparseLlt};
use crate::base::Permutation;
use crate::model::problem::Augmented;

/// The pattern of $K_\theta$ and its symbolic analysis, which do not depend on the rotations
/// (so they can be computed while the chordal initialization runs).
///
/// Unknowns: $a_k$ at $k$, $b_k$ at $n-1+k$ ($k < n-1$), $\theta_i$ at $2(n-1)+i$ (with
/// landmarks, $n_t - 1$ translation nodes in place of $n - 1$). The
/// pattern is read off the complex augmented matrix $K$ (translation $k$ at $k$, rotation $i$ at
/// $n-1+i$): its translation column $k$ gives columns $a_k$ and $b_k$ (rows: the $L_\circ$ rows
/// twice, then the coupled rotations as $\theta$ rows), its rotation column $j$ gives column
/// $\theta_j$. Its fill-reducing order is $K$'s, expanded pose by pose (no second ordering).
pub struct TangentPattern {
    n: usize,
    /// Translation rows of $K$ ($n-1$, or $n_t - 1$ with landmarks).
    nt: usize,
    /// $K_\theta$ with zero values.
    matrix: LowerCsc<f32>,
    symbolic: Arc<SymbolicCholesky<usize>>,
}

impl TangentPattern {
    /// The pattern of $K_\theta$ for the augmented matrix `aug` and its symbolic analysis.
    ///
    /// # Errors
    /// When the symbolic analysis fails.
    pub fn new(aug: &Augmented) -> Result<Self> {
        let n = aug.n();
        let nt = aug.translation_rows();
        let th = 2 * nt;
        let (k, _, _) = aug.lower();
        let mut col_ptr = Vec::with_capacity(th + n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for shift in [0, nt] {
            for j in 0..nt {
                let (rows, _) = k.column(j);
                row_idx.extend(rows.iter().map(|&r| if r < nt { shift + r } else { th + r - nt }));
                col_ptr.push(row_idx.len());
            }
        }
        for j in 0..n {
            let (rows, _) = k.column(nt + j);
            row_idx.extend(rows.iter().map(|&r| th + r - nt));
            col_ptr.push(row_idx.len());
        }
        let nnz = row_idx.len();
        let matrix = LowerCsc::from_parts(th + n, col_ptr, row_idx, vec![0.0f32; nnz]);
        let order = aug.order().map(|fwd| {
            let expanded =
                fwd.iter().flat_map(|&old| if old < nt { vec![old, nt + old] } else { vec![th + old - nt] }).collect();
            Permutation::from_fwd(expanded)
        });
        let symbolic = SparseLlt::<f32>::analyze(&matrix, order.as_ref()).map_err(Error::Numerical)?;
        Ok(TangentPattern { n, nt, matrix, symbolic })
    }
}

/// $K_\theta$ of the module documentation, factored at the rotations it was built for (and, if
/// asked, once more at the first accepted iterate).
pub struct TangentPreconditioner {
    /// Rows of the translation unknowns, $2(n_t - 1)$: the $\theta$ unknowns start here.
    th: usize,
    /// Poses.
    n: usize,
    /// $K_\theta$, kept only while a refactorization is pending.
    matrix: Option<LowerCsc<f32>>,
    llt: SparseLlt<f32>,
    delta: f64,
    rhs: Vec<f64>,
    work: Vec<f64>,
    /// A refactorization at the first accepted iterate is due ([`Self::refactor_pending`]).
    pending: bool,
    /// It was done.
    refactored: bool,
}

impl TangentPreconditioner {
    /// Fills `pattern` with the values of $K_\theta$ at rotations `x` (unit modulus), read off
    /// the unshifted augmented matrix `aug` ($L_\circ$; $\tilde V_{ki} = \overline{K_{n-1+i,k}}$;
    /// $M_{ij} = K_{n-1+i,n-1+j}$), and factors it with the shift `delta` (raised tenfold while
    /// $K_\theta$ is not numerically positive definite, as [`factor_raising`] does).
    ///
    /// With `refactor`, one more factorization at the first accepted iterate is due
    /// ([`Self::refactor_pending`]; until then $K_\theta$ is kept).
    ///
    /// # Errors
    /// When no shift up to $10^4\delta$ makes $K_\theta$ positive definite, or `pattern` is not
    /// `aug`'s.
    pub fn new(pattern: TangentPattern, aug: &Augmented, x: &[c64], delta: f64, refactor: bool) -> Result<Self> {
        let TangentPattern { n, nt, matrix, symbolic } = pattern;
        // Whether `aug` and `x` fit the pattern is checked by `fill_and_factor`.
        let mut p = TangentPreconditioner {
            th: 2 * nt,
            n,
            matrix: Some(matrix),
            llt: SparseLlt::<f32>::with_symbolic(symbolic),
            delta,
            rhs: vec![0.0; 2 * nt + n],
            work: Vec::new(),
            pending: refactor,
            refactored: false,
        };
        p.fill_and_factor(aug, x, None, delta, true)?;
        if !refactor {
            p.matrix = None;
        }
        Ok(p)
    }

    /// Refills $K_\theta$ at rotations `x` (unit modulus), with the multipliers `lambda` taken off
    /// its rotation diagonal if given, and factors it with the shift `delta`, raised as in
    /// [`Self::new`] (`raise`) or not at all; the pattern and symbolic analysis are kept.
    fn fill_and_factor(&mut self, aug: &Augmented, x: &[c64], lambda: Option<&[f64]>, delta: f64, raise: bool) -> Result<()> {
        let (n, th) = (self.n, self.th);
        let nt = th / 2;
        let (k, rot_diag, base_diag) = aug.lower();
        if aug.n() != n || aug.translation_rows() != nt || x.len() != n {
            return Err(Error::Numerical("tangent preconditioner: pattern and data disagree".into()));
        }
        let Some(matrix) = self.matrix.as_mut() else {
            return Err(Error::Numerical("tangent preconditioner: its matrix was dropped".into()));
        };
        let mut val = std::mem::take(&mut matrix.val);
        let mut out = 0;
        // Columns a_k (real parts) and b_k (imaginary parts): L_o, then
        // 2 Re(rho^H V D theta) = 2 sum_k a_k Re(V_ki x_i) theta_i + b_k Im(V_ki x_i) theta_i.
        for part in [0, 1] {
            for j in 0..nt {
                let (rows, range) = k.column(j);
                for (&r, kv) in rows.iter().zip(&k.val[range]) {
                    val[out] = if r < nt {
                        kv.re as f32
                    } else {
                        let w = kv.conj() * x[r - nt];
                        (if part == 0 { w.re } else { w.im }) as f32
                    };
                    out += 1;
                }
            }
        }
        // Columns theta_j: Re(conj(x_i) M_ij x_j), the diagonal (stored first) unshifted.
        let mut diagonal = Vec::with_capacity(n);
        for j in 0..n {
            let (rows, range) = k.column(nt + j);
            let first = range.start;
            for ((&r, kv), p) in rows.iter().zip(&k.val[range.clone()]).zip(range) {
                let m = if p == rot_diag[j] { base_diag[j] } else { *kv };
                let v = (x[r - nt].conj() * m * x[j]).re;
                if p == first {
                    let v = v - lambda.map_or(0.0, |l| l[j]);
                    diagonal.push((out, v));
                }
                val[out] = v as f32;
                out += 1;
            }
            debug_assert_eq!(rows[0], nt + j, "the diagonal comes first");
        }
        debug_assert_eq!(out, val.len());
        matrix.val = val;
        let llt = &mut self.llt;
        let mut factor = |d: f64| {
            for &(p, base) in &diagonal {
                matrix.val[p] = (base + d) as f32;
            }
            llt.factor(matrix)
        };
        let not_pd = |_| Error::Numerical("the tangent preconditioner's matrix is not positive definite".into());
        self.delta = if raise { factor_raising(delta, factor).map_err(not_pd)? } else { factor(delta).map(|()| delta).map_err(not_pd)? };
        Ok(())
    }

    /// If asked for ([`Self::new`]'s `refactor`) and not done yet: refactors at the iterate `x`
    /// with its multipliers $\Lambda$, i.e. with the exact Riemannian Hessian there,
    /// $$P_\theta = \tfrac12\,\Re\big(D_1^H(\tilde Q - \Lambda + \delta I)D_1\big)^{-1},\qquad D_1 = \operatorname{diag}(x).$$
    /// At the chordal start $\tilde Q - \Lambda$ is far from positive semidefinite (its shift
    /// would have to be raised a hundredfold, and tCG then needs more iterations than without
    /// $\Lambda$), hence once, after the first step. Should $K_\theta$ with $\Lambda$ not be
    /// positive definite at the current shift, it is refactored at `x` without $\Lambda$.
    /// Returns whether it refactored.
    ///
    /// # Errors
    /// When neither factorization succeeds (the caller then drops the preconditioner).
    pub fn refactor_pending(&mut self, aug: &Augmented, x: &[c64], lambda: &[f64]) -> Result<bool> {
        if !std::mem::replace(&mut self.pending, false) {
            return Ok(false);
        }
        let delta = self.delta;
        if self.fill_and_factor(aug, x, Some(lambda), delta, false).is_err() {
            self.fill_and_factor(aug, x, None, delta, true)?;
        }
        self.matrix = None;
        self.refactored = true;
        Ok(true)
    }

    /// Whether [`Self::refactor_pending`] refactored.
    pub fn refactored(&self) -> bool {
        self.refactored
    }

    /// `out` $\leftarrow iD\,P_\theta\gamma$ with $\gamma_i = \Im(\bar y_iv_i)$: the
    /// preconditioner applied to the tangent vector `v` at the rank-1 point `y` (whose own
    /// $D = \operatorname{diag}(y)$ maps the coordinates, while $P_\theta$ stays the one factored).
    pub fn apply(&mut self, y: &CMat, v: &CMat, out: &mut CMat) {
        debug_assert!(y.ncols() == 1 && v.ncols() == 1 && out.ncols() == 1);
        let th = self.th;
        self.rhs[..th].fill(0.0);
        for ((z, &yi), &vi) in self.rhs[th..].iter_mut().zip(y.as_slice()).zip(v.as_slice()) {
            *z = (yi.conj() * vi).im;
        }
        self.llt.solve_entries(&mut self.rhs, 1, &mut self.work);
        // out = i y (theta / 2): the 1/2 because the Hessian is 2 Re(D^H S D).
        for ((o, &yi), &t) in out.as_mut_slice().iter_mut().zip(y.as_slice()).zip(&self.rhs[th..]) {
            *o = yi * c64::new(0.0, 0.5 * t);
        }
    }

    /// The shift $\delta$ used (larger than the one asked for if it had to be raised).
    pub fn shift(&self) -> f64 {
        self.delta
    }

    /// Nonzeros of the Cholesky factor.
    pub fn factor_nnz(&self) -> usize {
        self.llt.factor_nnz()
    }
}
