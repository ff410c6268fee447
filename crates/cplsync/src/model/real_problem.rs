//! The real data matrix of SE-Sync's relaxation of the same planar problem (Rosen et al., Eq. 13-16
//! in 2D), applied implicitly in the storage of [`crate::relaxation::manifold::stiefel`], and the sparse real
//! augmented matrix whose Schur complement is $Q - \Lambda + \sigma I$.
//!
//! # The problem
//! With rotations $R_i \in SO(2)$ and translations $t_i \in \mathbb{R}^2$, the MLE of
//! [`crate::model::graph`] is
//! $$f = \sum_e \tfrac{\kappa_e}{2}\|R_j - R_i\tilde R_{ij}\|_F^2 + \tau_e\|t_j - t_i - R_i\tilde t_{ij}\|^2,$$
//! the same value as the complex form because $|x_i\tilde x_{ij} - x_j|^2 = \tfrac12\|R_i\tilde R_{ij} - R_j\|_F^2$.
//! So SE-Sync's rotational weight is $\kappa_e/2$ (our $\kappa_e = 2I_{33}$). Eliminating the
//! translations gives $f = \operatorname{tr}(QR^TR)$, $R = [R_1\cdots R_n]$, with
//! $$Q = L(\tilde G^\rho) + \tilde\Sigma - \tilde V^TL(W^\tau)^\dagger\tilde V,\quad
//!   \tilde\Sigma_i = \sum_{e=(i,j)}\tau_e\tilde t_{ij}\tilde t_{ij}^T,$$
//! ($L(\tilde G^\rho)_{ij} = -\tfrac{\kappa_e}{2}\tilde R_{ij}$, $\tilde V$ as in SE-Sync), and the
//! real SDP relaxes $Z = R^TR$ to $Z \succeq 0$ with identity $2\times 2$ diagonal blocks.
//!
//! # The implicit form
//! In the storage $y_i = a_i - \mathrm ib_i$ of a block $Y_i = [a_i\ b_i] \in \mathbb{R}^{r\times 2}$,
//! right multiplication by $\tilde R_{ij}$ is multiplication by $\tilde x_{ij}$ and
//! $Y_i\tilde t_{ij} = \Re(\tilde\rho_{ij}y_i)$. Hence, with the complex blocks of
//! [`DataMatrix`],
//! $$QY = \tfrac12 L(\tilde G^x)Y + \operatorname{diag}(s)Y + \operatorname{diag}(c)\bar Y -
//!   \tilde V^H L_\circ^{-1}\Re(\tilde V Y),$$
//! with $s_i = \tfrac12\sum_{e=(i,j)}\tau_e|\tilde\rho_{ij}|^2$ and
//! $c_i = \tfrac12\sum_{e=(i,j)}\tau_e\bar{\tilde\rho}_{ij}^2$: the complex operator $\tfrac12\tilde Q$
//! plus an anti-linear part ($\Re w = (w + \bar w)/2$). The anti-linear part contributes to
//! $\operatorname{tr}(QY^TY)$ only through the non-conjugated products $y_i^Ty_j$, which vanish at
//! rotations ($y_i = x_i(1, -\mathrm i)$: $y_i^Ty_j = x_ix_j(1 + (-\mathrm i)^2) = 0$), where the
//! real cost therefore equals $x^H\tilde Qx$; elsewhere they do not, which is why this
//! relaxation is looser than the complex one.
//! The translational Laplacian and its Cholesky factor are the complex path's, reused.

use std::cell::RefCell;
use std::sync::Arc;

use faer::sparse::linalg::cholesky::SymbolicCholesky;

use crate::error::{Error, Result};
use crate::model::graph::PoseGraph;
use crate::linalg::{c64, CMat, Csr, LowerCsc, NotPositiveDefinite, SparseLlt};
use crate::base::Permutation;
use crate::model::problem::DataMatrix;

/// SE-Sync's real data matrix $Q \in \mathbb{S}^{2n}$ of one pose graph, applied implicitly.
pub struct RealDataMatrix<'a> {
    q: &'a DataMatrix,
    /// $\tfrac12 L(\tilde G^x) + \operatorname{diag}(s)$, the complex-linear part of the rotation block.
    m_half: Csr,
    /// $c_i$, the coefficients of the anti-linear part $\operatorname{diag}(c)\bar Y$.
    conj_coef: Vec<c64>,
    scratch: RefCell<CMat>,
}

impl<'a> RealDataMatrix<'a> {
    /// The real data matrix of `graph`, sharing the translational factorization of `q`
    /// (which must have been built from the same graph).
    pub fn new(graph: &PoseGraph, q: &'a DataMatrix) -> Self {
        let n = graph.n();
        let mut trip = Vec::with_capacity(n + 4 * graph.m());
        let mut conj_coef = vec![c64::new(0.0, 0.0); n];
        for e in graph.edges() {
            let (i, j) = (e.i, e.j);
            let (xe, te) = (e.rotation(), e.translation());
            let k = 0.5 * e.kappa;
            trip.push((i, i, c64::new(k + 0.5 * e.tau * te.norm_sqr(), 0.0)));
            trip.push((j, j, c64::new(k, 0.0)));
            trip.push((i, j, -xe.conj() * k));
            trip.push((j, i, -xe * k));
            conj_coef[i] += te.conj() * te.conj() * (0.5 * e.tau);
        }
        for o in graph.observations() {
            // A translation-only term: Sigma_i's share, no rotational term.
            let t = o.translation();
            trip.push((o.i, o.i, c64::new(0.5 * o.nu * t.norm_sqr(), 0.0)));
            conj_coef[o.i] += t.conj() * t.conj() * (0.5 * o.nu);
        }
        let nt = graph.translation_nodes();
        RealDataMatrix { q, m_half: Csr::from_triplets(n, trip), conj_coef, scratch: RefCell::new(CMat::zeros(nt, 1)) }
    }

    /// Number of poses $n$ ($Q$ is $2n\times 2n$).
    pub fn n(&self) -> usize {
        self.q.n()
    }

    /// The complex data matrix whose translational factorization is shared.
    pub fn complex(&self) -> &DataMatrix {
        self.q
    }

    /// $\mathrm{out} \leftarrow QX$ in the Stiefel storage (each column of `x` is a vector of
    /// $\mathbb{R}^{2n}$ packed as $w_{2i} - \mathrm iw_{2i+1}$).
    pub fn apply(&self, x: &CMat, out: &mut CMat) {
        let r = x.ncols();
        self.m_half.mul_into(x, out);
        for (i, c) in self.conj_coef.iter().enumerate() {
            for (o, z) in out.row_mut(i).iter_mut().zip(x.row(i)) {
                *o += c * z.conj();
            }
        }
        let mut vx = self.scratch.borrow_mut();
        if vx.ncols() != r {
            *vx = CMat::zeros(self.q.translation_nodes(), r);
        }
        self.q.coupling().mul_into(x, &mut vx);
        self.q.solve_laplacian_real(&mut vx);
        self.q.coupling_adjoint().mul_sub_into(&vx, out);
    }

    /// $F(Y) = \operatorname{tr}(QY^TY)$ and $QY$ from the edge residuals (accurate to relative
    /// round-off, as [`DataMatrix::evaluate`]):
    /// $F = \sum_e \tfrac{\kappa_e}2\|y_i\tilde x_{ij} - y_j\|^2 + \tau_e\|p_j - p_i - \Re(\tilde\rho_{ij}y_i)\|^2$
    /// with the optimal real translations $P = -L_\circ^{-1}\Re(\tilde V_\circ Y)$.
    pub fn evaluate(&self, y: &CMat, qy: &mut CMat) -> f64 {
        self.q.evaluate_real(y, qy)
    }

    /// Dense $Q$ (in the variables $(a_{1k}, b_{1k}, \dots, a_{nk}, b_{nk})$ of a column of $Y^T$,
    /// i.e. SE-Sync's layout) formed explicitly from the edges with a dense pseudo-inverse.
    /// For tests on small graphs only ($O(n^3)$).
    pub fn dense_reference(graph: &PoseGraph) -> faer::Mat<f64> {
        let n = graph.n();
        let nt = graph.translation_nodes();
        let mut lw = faer::Mat::<f64>::zeros(nt, nt);
        let mut v = faer::Mat::<f64>::zeros(nt, 2 * n);
        let mut m = faer::Mat::<f64>::zeros(2 * n, 2 * n);
        for e in graph.edges() {
            let (i, j) = (e.i, e.j);
            let (c, s) = (e.dtheta.cos(), e.dtheta.sin());
            let rot = [[c, -s], [s, c]];
            let t = [e.dx, e.dy];
            let k = 0.5 * e.kappa;
            lw[(i, i)] += e.tau;
            lw[(j, j)] += e.tau;
            lw[(i, j)] -= e.tau;
            lw[(j, i)] -= e.tau;
            for a in 0..2 {
                // L(G^rho): kappa/2 I on the diagonal blocks, -kappa/2 R_ij at (i, j).
                m[(2 * i + a, 2 * i + a)] += k;
                m[(2 * j + a, 2 * j + a)] += k;
                for b in 0..2 {
                    m[(2 * i + a, 2 * j + b)] -= k * rot[a][b];
                    m[(2 * j + b, 2 * i + a)] -= k * rot[a][b];
                    // Sigma_i = tau t t^T
                    m[(2 * i + a, 2 * i + b)] += e.tau * t[a] * t[b];
                }
                // V: row i, block i: tau t^T; row j, block i: -tau t^T.
                v[(i, 2 * i + a)] += e.tau * t[a];
                v[(j, 2 * i + a)] -= e.tau * t[a];
            }
        }
        for o in graph.observations() {
            let (i, h, t) = (o.i, graph.node(o.target), [o.dx, o.dy]);
            lw[(i, i)] += o.nu;
            lw[(h, h)] += o.nu;
            lw[(i, h)] -= o.nu;
            lw[(h, i)] -= o.nu;
            for a in 0..2 {
                for b in 0..2 {
                    m[(2 * i + a, 2 * i + b)] += o.nu * t[a] * t[b];
                }
                v[(i, 2 * i + a)] += o.nu * t[a];
                v[(h, 2 * i + a)] -= o.nu * t[a];
            }
        }
        let pinv = crate::model::problem::laplacian_pseudo_inverse(&lw);
        &m - v.transpose() * &pinv * &v
    }
}

/// The real vector $w \in \mathbb{R}^{2n}$ packed as $y_i = w_{2i} - \mathrm iw_{2i+1}$ (an
/// isometry onto $\mathbb{C}^n$ with the real metric).
pub fn pack(w: &[f64]) -> Vec<c64> {
    w.chunks_exact(2).map(|p| c64::new(p[0], -p[1])).collect()
}

/// The inverse of [`pack`].
pub fn unpack(y: &[c64]) -> Vec<f64> {
    y.iter().flat_map(|z| [z.re, -z.im]).collect()
}

/// The sparse real symmetric matrix of the planar problem with translations, the anchored
/// pose's translation removed and the rotation block shifted by the symmetric blocks $D_i$,
/// $$K(D) = \begin{bmatrix} L_\circ & \tilde V_\circ \\ \tilde V_\circ^T & L(\tilde G^\rho) + \tilde\Sigma + \operatorname{blkdiag}(D)\end{bmatrix}$$
/// of size $(n - 1) + 2n$, unknowns (translations, then $(a_i, b_i)$ pose by pose). Its Schur
/// complement is $Q + \operatorname{blkdiag}(D)$ and $L_\circ \succ 0$, so (Haynsworth) one
/// Cholesky factorization with $D_i = \sigma I - \Lambda_i$ decides $Q - \Lambda + \sigma I \succ 0$,
/// exactly as [`crate::model::problem::Augmented`] does for the complex matrix.
pub struct RealAugmented {
    n: usize,
    /// Translation rows $n_t - 1$: the rotation unknowns start here.
    off: usize,
    base: Vec<f64>,
    matrix: LowerCsc<f64>,
    /// Positions of $(11), (21), (22)$ of each rotation diagonal block.
    blocks: Vec<[usize; 3]>,
    llt: SparseLlt<f64>,
    /// Right-hand sides, row-major: two real vectors per complex column (real and imaginary
    /// parts; the factor is real, so they do not mix).
    rhs: CMat,
    work: Vec<c64>,
}

impl RealAugmented {
    /// Assembles $K$ for `graph` and its symbolic analysis (the complex augmented matrix's
    /// ordering with every rotation unknown doubled, or AMD).
    pub fn new(graph: &PoseGraph, q: &DataMatrix) -> Result<Self> {
        let n = graph.n();
        let off = graph.translation_nodes() - 1;
        let anchor = off; // the anchored translation node, n_t - 1
        let mut trip: Vec<(usize, usize, f64)> = Vec::with_capacity(n * 3 + graph.m() * 12 + graph.observations().len() * 5);
        let lf = q.reduced_laplacian().as_faer();
        for j in 0..off {
            for (i, v) in lf.row_idx_of_col(j).zip(lf.val_of_col(j)) {
                trip.push((i, j, *v));
            }
        }
        for i in 0..n {
            let (a, b) = (off + 2 * i, off + 2 * i + 1);
            trip.extend([(a, a, 0.0), (b, a, 0.0), (b, b, 0.0)]);
        }
        for e in graph.edges() {
            let (i, j) = (e.i, e.j);
            let (c, s) = (e.dtheta.cos(), e.dtheta.sin());
            let t = [e.dx, e.dy];
            let k = 0.5 * e.kappa;
            let (ai, aj) = (off + 2 * i, off + 2 * j);
            // diagonal blocks: kappa/2 I (both), tau t t^T (i)
            trip.extend([(ai, ai, k + e.tau * t[0] * t[0]), (ai + 1, ai, e.tau * t[0] * t[1])]);
            trip.push((ai + 1, ai + 1, k + e.tau * t[1] * t[1]));
            trip.extend([(aj, aj, k), (aj + 1, aj + 1, k)]);
            // off-diagonal block -kappa/2 R_ij at (i, j); its transpose at (j, i)
            let blk = [[-k * c, k * s], [-k * s, -k * c]];
            for (a, row) in blk.iter().enumerate() {
                for (b, &val) in row.iter().enumerate() {
                    if i > j {
                        trip.push((ai + a, aj + b, val));
                    } else {
                        trip.push((aj + b, ai + a, val));
                    }
                }
            }
            // coupling: translation i with rotation i: tau t; translation j: -tau t
            for (a, &ta) in t.iter().enumerate() {
                if i != anchor {
                    trip.push((ai + a, i, e.tau * ta));
                }
                if j != anchor {
                    trip.push((ai + a, j, -e.tau * ta));
                }
            }
        }
        for o in graph.observations() {
            let (i, h, t) = (o.i, graph.node(o.target), [o.dx, o.dy]);
            let ai = off + 2 * i;
            trip.extend([(ai, ai, o.nu * t[0] * t[0]), (ai + 1, ai, o.nu * t[0] * t[1])]);
            trip.push((ai + 1, ai + 1, o.nu * t[1] * t[1]));
            for (a, &ta) in t.iter().enumerate() {
                if i != anchor {
                    trip.push((ai + a, i, o.nu * ta));
                }
                if h != anchor {
                    trip.push((ai + a, h, -o.nu * ta));
                }
            }
        }
        let matrix = LowerCsc::from_triplets(off + 2 * n, trip);
        let blocks = (0..n)
            .map(|i| {
                let a = off + 2 * i;
                let at = |r, c| matrix.position(r, c).expect("diagonal block is stored");
                [at(a, a), at(a + 1, a), at(a + 1, a + 1)]
            })
            .collect();
        let order = q.orderings().augmented.as_ref().map(|p| {
            let fwd = p
                .fwd
                .iter()
                .flat_map(|&old| if old < off { vec![old] } else { vec![off + 2 * (old - off), off + 2 * (old - off) + 1] })
                .collect();
            Permutation::from_fwd(fwd)
        });
        let symbolic = SparseLlt::<f64>::analyze(&matrix, order.as_ref()).map_err(Error::Numerical)?;
        Ok(Self::with_symbolic(matrix, blocks, symbolic, n, off))
    }

    fn with_symbolic(
        matrix: LowerCsc<f64>,
        blocks: Vec<[usize; 3]>,
        symbolic: Arc<SymbolicCholesky<usize>>,
        n: usize,
        off: usize,
    ) -> Self {
        RealAugmented {
            n,
            off,
            base: matrix.val.clone(),
            matrix,
            blocks,
            llt: SparseLlt::with_symbolic(symbolic),
            rhs: CMat::zeros(0, 0),
            work: Vec::new(),
        }
    }

    /// A second factorization object sharing this one's symbolic analysis.
    pub fn sibling(&self) -> Self {
        let mut matrix = self.matrix.clone();
        matrix.val.copy_from_slice(&self.base);
        Self::with_symbolic(matrix, self.blocks.clone(), self.llt.symbolic_arc(), self.n, self.off)
    }

    /// Factors $K(D)$ with $D_i = \sigma I - \Lambda_i$, $\Lambda_i$ = `lambda[3i..3i+3]` as
    /// $(\Lambda_{11}, \Lambda_{12}, \Lambda_{22})$ (empty `lambda`: $\Lambda = 0$). `Err` means
    /// $Q - \Lambda + \sigma I$ is not numerically positive definite.
    pub fn factor(&mut self, lambda: &[f64], sigma: f64) -> std::result::Result<(), NotPositiveDefinite> {
        self.matrix.val.copy_from_slice(&self.base);
        for (i, p) in self.blocks.iter().enumerate() {
            let l = if lambda.is_empty() { [0.0; 3] } else { [lambda[3 * i], lambda[3 * i + 1], lambda[3 * i + 2]] };
            self.matrix.val[p[0]] += sigma - l[0];
            self.matrix.val[p[1]] -= l[1];
            self.matrix.val[p[2]] += sigma - l[2];
        }
        self.llt.factor(&self.matrix)
    }

    /// Applies $(Q + \operatorname{blkdiag}(D))^{-1}$, the rotation part of $K^{-1}[0; b]$, to
    /// `2 * cols` vectors $b \in \mathbb{R}^{2n}$ packed as `cols` complex vectors given
    /// entrywise by `fill(a, c)` (real part: vector $2c$, imaginary part: vector $2c+1$); the
    /// results are rows $n-1 \ldots 3n-2$ of the returned row-major matrix, packed alike.
    fn solve_packed(&mut self, cols: usize, fill: impl Fn(usize, usize) -> c64) -> &CMat {
        let (n, off) = (self.n, self.off);
        if self.rhs.nrows() != off + 2 * n || self.rhs.ncols() != cols {
            self.rhs = CMat::zeros(off + 2 * n, cols);
        }
        self.rhs.as_mut_slice()[..off * cols].fill(c64::new(0.0, 0.0));
        for a in 0..2 * n {
            for (c, z) in self.rhs.row_mut(off + a).iter_mut().enumerate() {
                *z = fill(a, c);
            }
        }
        self.llt.solve_rows(&mut self.rhs, &mut self.work);
        &self.rhs
    }

    /// $B \leftarrow (Q + \operatorname{blkdiag}(D))^{-1}B$ in the Stiefel storage: column $k$ of
    /// $B$ is the real vector $(\Re b_{ik}, -\Im b_{ik})_i$, two of them per packed column.
    pub fn solve(&mut self, b: &mut CMat) {
        let (n, off) = (self.n, self.off);
        let r = b.ncols();
        let entry = |a: usize, k: usize| match (k < r, a % 2) {
            (false, _) => 0.0,
            (true, 0) => b.get(a / 2, k).re,
            (true, _) => -b.get(a / 2, k).im,
        };
        let out = self.solve_packed(r.div_ceil(2), |a, c| c64::new(entry(a, 2 * c), entry(a, 2 * c + 1)));
        let part = |a: usize, k: usize| {
            let z = out.get(off + a, k / 2);
            if k % 2 == 0 {
                z.re
            } else {
                z.im
            }
        };
        for i in 0..n {
            for (k, z) in b.row_mut(i).iter_mut().enumerate() {
                *z = c64::new(part(2 * i, k), -part(2 * i + 1, k));
            }
        }
    }

    /// $(Q + \operatorname{blkdiag}(D))^{-1}$ applied to a vector of $\mathbb{C}^{2n}$ (real and
    /// imaginary parts separately: the complexification of the real operator).
    pub fn solve_complexified(&mut self, v: &[c64]) -> Vec<c64> {
        let (n, off) = (self.n, self.off);
        let out = self.solve_packed(1, |a, _| v[a]);
        (0..2 * n).map(|a| out.get(off + a, 0)).collect()
    }

    /// Nonzeros of the Cholesky factor.
    pub fn factor_nnz(&self) -> usize {
        self.llt.factor_nnz()
    }
}
