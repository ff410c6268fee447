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

use crate::error::{Error, Result};
use crate::factors::factor_raising;
use crate::linalg::{c64, CMat, LowerCsc, SparseLlt};
use crate::ordering::Permutation;
use crate::problem::DataMatrix;

/// $K_\theta$ of the module documentation, factored at the rotations it was built for.
pub struct TangentPreconditioner {
    n: usize,
    llt: SparseLlt<f32>,
    delta: f64,
    rhs: Vec<f64>,
    work: Vec<f64>,
}

impl TangentPreconditioner {
    /// Assembles and factors $K_\theta$ at rotations `x` (unit modulus) with the shift `delta`
    /// (raised tenfold while $K_\theta$ is not numerically positive definite, as
    /// [`factor_raising`] does). Unknowns: $a_k$ at $k$, $b_k$ at $n-1+k$ ($k < n-1$),
    /// $\theta_i$ at $2(n-1)+i$.
    ///
    /// `augmented_order` is the fill-reducing order of the complex augmented matrix $K$
    /// (new to old, unknowns as in [`crate::problem::Augmented`]: translation $k$, rotation
    /// $n-1+i$); it is expanded pose by pose (translation $k$ to $a_k, b_k$; rotation $i$ to
    /// $\theta_i$), so that no second ordering is computed. `None`: faer's AMD.
    ///
    /// # Errors
    /// When the symbolic analysis fails or no shift up to $10^4\delta$ makes $K_\theta$
    /// positive definite.
    pub fn new(q: &DataMatrix, x: &[c64], delta: f64, augmented_order: Option<&[usize]>) -> Result<Self> {
        let n = q.n();
        let nt = n - 1;
        let th = 2 * nt;
        let lap = q.reduced_laplacian().as_faer();
        let (v, m) = (q.coupling(), q.rotation_block());
        let mut trip: Vec<(usize, usize, f32)> = Vec::with_capacity(2 * lap.compute_nnz() + 2 * v.nnz() + m.nnz() + n);
        // The two copies of L_o (real and imaginary parts of the translations).
        for j in 0..nt {
            for (i, &w) in lap.row_idx_of_col(j).zip(lap.val_of_col(j)) {
                trip.push((i, j, w as f32));
                trip.push((nt + i, nt + j, w as f32));
            }
        }
        // Re(V D) and Im(V D): 2 Re(rho^H V D theta) = 2 sum a_k Re(V_ki x_i) theta_i + b_k Im(..).
        for k in 0..nt {
            let (cols, vals) = v.row(k);
            for (&i, &val) in cols.iter().zip(vals) {
                let w = val * x[i];
                trip.push((th + i, k, w.re as f32));
                trip.push((th + i, nt + k, w.im as f32));
            }
        }
        // Re(D^H M D), every diagonal entry stored (the shift goes there).
        let mut diagonal = Vec::with_capacity(n);
        for i in 0..n {
            trip.push((th + i, th + i, 0.0));
            let (cols, vals) = m.row(i);
            for (&j, &val) in cols.iter().zip(vals) {
                if j <= i {
                    trip.push((th + i, th + j, (x[i].conj() * val * x[j]).re as f32));
                }
            }
        }
        let mut matrix = LowerCsc::from_triplets(th + n, trip);
        for i in 0..n {
            let p = matrix.position(th + i, th + i).expect("diagonal is stored");
            diagonal.push((p, matrix.val[p] as f64));
        }
        let order = augmented_order.map(|fwd| {
            let expanded =
                fwd.iter().flat_map(|&old| if old < nt { vec![old, nt + old] } else { vec![th + old - nt] }).collect();
            Permutation::from_fwd(expanded)
        });
        let symbolic = SparseLlt::<f32>::analyze(&matrix, order.as_ref()).map_err(Error::Numerical)?;
        let mut llt = SparseLlt::<f32>::with_symbolic(symbolic);
        let delta = factor_raising(delta, |d| {
            for &(p, base) in &diagonal {
                matrix.val[p] = (base + d) as f32;
            }
            llt.factor(&matrix)
        })
        .map_err(|_| Error::Numerical("the tangent preconditioner's matrix is not positive definite".into()))?;
        Ok(TangentPreconditioner { n, llt, delta, rhs: vec![0.0; th + n], work: Vec::new() })
    }

    /// `out` $\leftarrow iD\,P_\theta\gamma$ with $\gamma_i = \Im(\bar y_iv_i)$: the
    /// preconditioner applied to the tangent vector `v` at the rank-1 point `y` (whose own
    /// $D = \operatorname{diag}(y)$ maps the coordinates, while $P_\theta$ stays the one factored).
    pub fn apply(&mut self, y: &CMat, v: &CMat, out: &mut CMat) {
        debug_assert!(y.ncols() == 1 && v.ncols() == 1 && out.ncols() == 1);
        let n = self.n;
        let th = 2 * (n - 1);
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
