//! The data matrix $\tilde Q$ of (QP), applied implicitly (Eq. 13/16), and the sparse
//! "augmented" matrix whose Schur complement is $\tilde Q - \Lambda + \sigma I$.
//!
//! With translations $\rho$ and rotations $x$ stacked, the MLE is the quadratic form (P)
//! $$\begin{bmatrix}\rho\\x\end{bmatrix}^H
//!   \begin{bmatrix} L(W^\rho) & \tilde V \\ \tilde V^H & L(\tilde G^x) + \tilde\Sigma\end{bmatrix}
//!   \begin{bmatrix}\rho\\x\end{bmatrix}.$$
//! Eliminating $\rho$ (Eq. 12) gives $\tilde Q = L(\tilde G^x) + \tilde\Sigma - \tilde V^H L(W^\rho)^\dagger \tilde V$
//! (Eq. 13). Since $\mathbf 1^H \tilde V = 0$, the pseudo-inverse may be replaced by the inverse of
//! the *reduced* Laplacian $L_\circ$ (the last pose's row and column removed, which anchors that
//! pose's translation at 0): $\tilde V^H L^\dagger \tilde V = \tilde V_\circ^H L_\circ^{-1} \tilde V_\circ$.
//! So $\tilde Q X$ costs two sparse products and one solve with the Cholesky factor of $L_\circ$,
//! computed once. No dense $n\times n$ matrix is ever formed.
//!
//! # Landmarks (CPL-SLAM)
//! A landmark $l_k$ observed from pose $i$ as $\tilde l_{ik}$ adds
//! $\nu_{ik}|l_k - \rho_i - x_i\tilde l_{ik}|^2$: a translation term like an edge's, whose head
//! is a node without rotation. So $\rho$ above stacks the $n$ pose positions *and* the $K$
//! landmarks ($n_t = n + K$ translation nodes, landmarks last), $L(W^\rho)$ is the Laplacian of
//! the $n_t$ nodes, $\tilde V$ is $n_t\times n$, and $\tilde\Sigma_i$ gains $\nu_{ik}|\tilde l_{ik}|^2$;
//! the rotation block has no landmark rows. Eliminating $\rho$ still gives an $n\times n$
//! $\tilde Q$ of the same form, so the staircase, rounding and certificate carry over unchanged.
//! The anchored translation node is the last one ($n_t - 1$). Position-only measurements of a
//! pose (position priors from the world pose) are the same term with a pose's position as head.

use std::cell::RefCell;
use std::sync::Arc;

use faer::sparse::linalg::cholesky::SymbolicCholesky;

use crate::error::{Error, Result};
use crate::model::graph::PoseGraph;
use crate::linalg::{c64, CMat, Csr, LowerCsc, SparseLlt};
use crate::model::ordering::{orderings, OrderingChoice, Orderings};

const ZERO: c64 = c64 { re: 0.0, im: 0.0 };

/// The data matrix $\tilde Q$ of (QP) for one pose graph.
pub struct DataMatrix {
    n: usize,
    /// Translation nodes $n_t = n + K$ (poses, then landmarks).
    nt: usize,
    /// $M = L(\tilde G^x) + \tilde\Sigma$, the rotation block of (P).
    m_rot: Csr,
    /// $\tilde V$ ($n_t\times n$), the coupling block of (P).
    v: Csr,
    /// $\tilde V^H$.
    vh: Csr,
    /// Cholesky factor of the reduced translational Laplacian $L_\circ$ ($(n_t-1)\times(n_t-1)$).
    laplacian: RefCell<SparseLlt<f64>>,
    /// Pattern (and values) of $L_\circ$; without landmarks the rotational Laplacian has the
    /// same pattern.
    laplacian_csc: LowerCsc<f64>,
    laplacian_symbolic: Arc<SymbolicCholesky<usize>>,
    scratch: RefCell<Scratch>,
    max_diag: f64,
    mean_diag: f64,
    edges: Vec<EdgeTerm>,
    /// The translation-only terms (landmark observations, position priors).
    observations: Vec<ObservationTerm>,
    orderings: Orderings,
    /// The augmented matrix's pattern, assembled with the data when asked for (taken by
    /// [`Augmented::new`]).
    augmented_pattern: RefCell<Option<(LowerCsc<c64>, Vec<usize>)>>,
    /// Whether [`Self::evaluate`] refines the translations once (`refine`).
    refine_translations: bool,
}

/// The sparse blocks of (P): $M$, $\tilde V$, $\tilde V^H$ and $L_\circ$.
pub(crate) struct Parts {
    m_rot: Csr,
    v: Csr,
    vh: Csr,
    laplacian: LowerCsc<f64>,
}

impl Parts {
    fn assemble(graph: &PoseGraph) -> Parts {
        let n = graph.n();
        let nt = graph.translation_nodes();
        let obs = graph.observations().len();
        let mut m_trip = Vec::with_capacity(n + 4 * graph.m() + obs);
        let mut v_trip = Vec::with_capacity(2 * (graph.m() + obs));
        let mut l_trip = Vec::with_capacity(nt + graph.m() + 3 * obs);
        for e in graph.edges() {
            let (i, j) = (e.i, e.j);
            let (xe, te) = (e.rotation(), e.translation());
            // L(G^x): kappa on both diagonals, -kappa conj(x_ij) at (i, j), -kappa x_ij at (j, i).
            m_trip.push((i, i, c64::new(e.kappa + e.tau * te.norm_sqr(), 0.0))); // + Sigma_i
            m_trip.push((j, j, c64::new(e.kappa, 0.0)));
            m_trip.push((i, j, -xe.conj() * e.kappa));
            m_trip.push((j, i, -xe * e.kappa));
            // V: +tau t_ij at (i, i), -tau t_ij at (j, i)  (V = A Omega T, Eq. 14-15, 19b).
            v_trip.push((i, i, te * e.tau));
            v_trip.push((j, i, -te * e.tau));
            laplacian_push(&mut l_trip, nt, i, j, e.tau);
        }
        for o in graph.observations() {
            // A translation term without a rotation term: Sigma_i, V and L as for an edge whose
            // head is the translation node h (Eq. 14-15 with kappa = 0).
            let (i, h, t) = (o.i, graph.node(o.target), o.translation());
            m_trip.push((i, i, c64::new(o.nu * t.norm_sqr(), 0.0)));
            v_trip.push((i, i, t * o.nu));
            v_trip.push((h, i, -t * o.nu));
            laplacian_push(&mut l_trip, nt, i, h, o.nu);
        }
        let m_rot = Csr::from_triplets(n, m_trip);
        let v = Csr::from_triplets_rect(nt, n, v_trip);
        let vh = v.adjoint();
        let laplacian = LowerCsc::from_triplets(nt - 1, l_trip);
        Parts { m_rot, v, vh, laplacian }
    }
}

/// The largest diagonal entry of $M = L(\tilde G^x) + \tilde\Sigma$ ([`DataMatrix::scale`])
/// computed from the measurements alone, without assembling anything.
pub fn data_scale(graph: &PoseGraph) -> f64 {
    let mut diagonal = vec![0.0f64; graph.n()];
    for e in graph.edges() {
        diagonal[e.i] += e.kappa + e.tau * e.translation().norm_sqr();
        diagonal[e.j] += e.kappa;
    }
    for o in graph.observations() {
        diagonal[o.i] += o.nu * o.translation().norm_sqr();
    }
    diagonal.into_iter().fold(0.0, f64::max)
}

/// One measurement in the form the residuals need.
#[derive(Clone, Copy, Debug)]
struct EdgeTerm {
    i: usize,
    j: usize,
    x: c64,
    t: c64,
    kappa: f64,
    tau: f64,
}

/// One translation-only measurement: pose `i` sees translation node `h` at `t`.
#[derive(Clone, Copy, Debug)]
struct ObservationTerm {
    i: usize,
    h: usize,
    t: c64,
    nu: f64,
}

struct Scratch {
    vx: CMat,
    work: Vec<c64>,
}

impl DataMatrix {
    /// Assembles $M$, $\tilde V$ and factors $L_\circ$, with the ordering chosen automatically
    /// ([`OrderingChoice::Auto`]). Fails if the graph does not pass [`PoseGraph::validate`] or
    /// has priors not yet turned into a world pose ([`PoseGraph::with_world`]).
    pub fn new(graph: &PoseGraph) -> Result<Self> {
        Self::with_ordering(graph, OrderingChoice::Auto)
    }

    /// As [`Self::new`] with an explicit choice of fill-reducing ordering (used for $L_\circ$
    /// here and for the augmented matrix by [`Augmented::new`]).
    pub fn with_ordering(graph: &PoseGraph, choice: OrderingChoice) -> Result<Self> {
        Self::build(graph, choice, false)
    }

    /// As [`Self::with_ordering`]; with `augmented`, the pattern of the augmented matrix is
    /// assembled too (for [`Augmented::new`]). The fill-reducing ordering (METIS, sequential)
    /// and the assembly do not depend on each other: with more than one thread they run at
    /// the same time.
    pub(crate) fn build(graph: &PoseGraph, choice: OrderingChoice, augmented: bool) -> Result<Self> {
        graph.validate()?;
        if graph.has_priors() {
            // Priors are terms from the world pose, which [`PoseGraph::with_world`] adds.
            return Err(Error::InvalidGraph {
                source_name: graph.name().to_string(),
                message: "a graph with priors: its data matrix is that of graph.with_world()".into(),
            });
        }
        let assemble = || {
            let parts = Parts::assemble(graph);
            let k = augmented.then(|| Augmented::assemble_blocks(&parts.laplacian, &parts.v, &parts.m_rot));
            (parts, k)
        };
        let (orderings, (parts, k_pattern)) = if crate::linalg::threads() > 1 {
            rayon::join(|| orderings(graph, choice), assemble)
        } else {
            (orderings(graph, choice), assemble())
        };
        let n = graph.n();
        let nt = graph.translation_nodes();
        let Parts { m_rot, v, vh, laplacian: laplacian_csc } = parts;
        let laplacian_symbolic =
            SparseLlt::<f64>::analyze(&laplacian_csc, orderings.laplacian.as_ref()).map_err(Error::Numerical)?;
        // With AMD, K takes L's minimum-degree order, pose by pose (ordering::augmented_order).
        let mut orderings = orderings;
        if orderings.augmented.is_none() {
            if let Some(perm) = laplacian_symbolic.perm() {
                orderings.augmented = Some(crate::model::ordering::augmented_order(perm.arrays().0, n, nt));
            }
        }
        let mut laplacian = SparseLlt::<f64>::with_symbolic(laplacian_symbolic.clone());
        laplacian.factor(&laplacian_csc).map_err(|_| {
            Error::Numerical(
                "the reduced translational Laplacian is not positive definite \
                 (weights too extreme for double precision?)"
                    .into(),
            )
        })?;
        let diagonal: Vec<f64> = (0..n)
            .map(|i| {
                let (cols, vals) = m_rot.row(i);
                cols.iter().zip(vals).find(|(&c, _)| c == i).map_or(0.0, |(_, v)| v.re)
            })
            .collect();
        // M = 0 when no measurement constrains a rotation (no pose edges, every observation at
        // offset zero): then Q = 0, every rotation is optimal, and any positive scale serves
        // the relative shifts and tolerances (1: the data's units).
        let max_diag = diagonal.iter().cloned().fold(0.0, f64::max);
        let mean_diag = diagonal.iter().sum::<f64>() / n as f64;
        let (max_diag, mean_diag) = if max_diag > 0.0 { (max_diag, mean_diag) } else { (1.0, 1.0) };
        Ok(DataMatrix {
            n,
            nt,
            m_rot,
            v,
            vh,
            laplacian: RefCell::new(laplacian),
            laplacian_csc,
            laplacian_symbolic,
            scratch: RefCell::new(Scratch { vx: CMat::zeros(nt, 1), work: Vec::new() }),
            max_diag,
            mean_diag,
            orderings,
            augmented_pattern: RefCell::new(k_pattern),
            refine_translations: true,
            edges: graph
                .edges()
                .iter()
                .map(|e| EdgeTerm {
                    i: e.i,
                    j: e.j,
                    x: e.rotation(),
                    t: e.translation(),
                    kappa: e.kappa,
                    tau: e.tau,
                })
                .collect(),
            observations: graph
                .observations()
                .iter()
                .map(|o| ObservationTerm { i: o.i, h: graph.node(o.target), t: o.translation(), nu: o.nu })
                .collect(),
        })
    }

    /// Number of poses $n$.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Number of translation nodes $n_t = n + K$ (poses, then landmarks).
    pub fn translation_nodes(&self) -> usize {
        self.nt
    }

    /// Largest diagonal entry of $M = L(\tilde G^x) + \tilde\Sigma$: the scale of the data, used
    /// to make tolerances relative.
    pub fn scale(&self) -> f64 {
        self.max_diag
    }

    /// Mean diagonal entry of $M$ (the typical scale; the preconditioner shift is relative to it).
    pub fn mean_scale(&self) -> f64 {
        self.mean_diag
    }

    /// The rotation block $M = L(\tilde G^x) + \tilde\Sigma$.
    pub fn rotation_block(&self) -> &Csr {
        &self.m_rot
    }

    /// The coupling block $\tilde V$.
    pub fn coupling(&self) -> &Csr {
        &self.v
    }

    /// Symbolic Cholesky analysis of the reduced Laplacian pattern (shared with the rotational
    /// Laplacian of the chordal initialization).
    pub fn laplacian_symbolic(&self) -> Arc<SymbolicCholesky<usize>> {
        self.laplacian_symbolic.clone()
    }

    /// Solves $L_\circ Z = B_\circ$ for the first $n_t-1$ rows of `b` in place; the last row is
    /// set to zero (the anchored translation node).
    fn solve_laplacian(&self, b: &mut CMat) {
        let nt = self.nt;
        let mut scratch = self.scratch.borrow_mut();
        self.laplacian.borrow_mut().solve_rows(b, &mut scratch.work);
        b.row_mut(nt - 1).fill(ZERO);
    }

    /// $B \leftarrow L_\circ^{-1}\Re(B_\circ)$ in place (imaginary parts dropped, last row zero): the
    /// elimination of the real translations of the real relaxation.
    pub(crate) fn solve_laplacian_real(&self, b: &mut CMat) {
        let nt = self.nt;
        let r = b.ncols();
        let mut real = faer::Mat::<f64>::from_fn(nt - 1, r, |i, k| b.get(i, k).re);
        self.laplacian.borrow_mut().solve_in_place(real.as_mut());
        for i in 0..nt - 1 {
            for (k, z) in b.row_mut(i).iter_mut().enumerate() {
                *z = c64::new(real[(i, k)], 0.0);
            }
        }
        b.row_mut(nt - 1).fill(ZERO);
    }

    /// The coupling's adjoint $\tilde V^H$.
    pub(crate) fn coupling_adjoint(&self) -> &Csr {
        &self.vh
    }

    /// The fill-reducing orderings chosen for this graph.
    pub(crate) fn orderings(&self) -> &Orderings {
        &self.orderings
    }

    /// $\mathrm{out} \leftarrow \tilde Q X$ (Eq. 13): $M X - \tilde V^H L_\circ^{-1} \tilde V X$.
    pub fn apply(&self, x: &CMat, out: &mut CMat) {
        let r = x.ncols();
        let mut vx = {
            let mut s = self.scratch.borrow_mut();
            if s.vx.ncols() != r {
                s.vx = CMat::zeros(self.nt, r);
            }
            std::mem::replace(&mut s.vx, CMat::zeros(0, 0))
        };
        self.v.mul_into(x, &mut vx);
        self.solve_laplacian(&mut vx);
        self.m_rot.mul_into(x, out);
        self.vh.mul_sub_into(&vx, out);
        self.scratch.borrow_mut().vx = vx;
    }

    /// $F(Y) = \operatorname{tr}(\tilde Q YY^H)$ and $\tilde QY$, computed from the edge residuals
    /// rather than from the matrix products: with the optimal translations
    /// $P = -L_\circ^{-1}\tilde V_\circ Y$ (rows $p_i \in \mathbb C^r$, Eq. 12),
    /// $$F(Y) = \sum_e \kappa_e\|y_i\tilde x_{ij} - y_j\|^2 + \tau_e\|p_j - p_i - \tilde\rho_{ij} y_i\|^2,$$
    /// a sum of non-negative terms that is accurate to relative round-off even when the weights
    /// are large (the matrix form cancels terms of size $\max_i \tilde Q_{ii}$). By the envelope
    /// theorem $\tilde QY$ is the $Y$-block of the gradient of the same sum at fixed $P$:
    /// $(\tilde QY)_i = \sum_{e=(i,j)} \kappa_e\bar{\tilde x}_{ij}a_e - \tau_e\bar{\tilde\rho}_{ij}b_e
    ///   - \sum_{e=(j,i)}\kappa_e a_e$ with $a_e = y_i\tilde x_{ij} - y_j$, $b_e = p_j - p_i - \tilde\rho_{ij}y_i$.
    /// An error $\delta P$ in the solve changes $F$ only at second order.
    pub fn evaluate(&self, y: &CMat, qy: &mut CMat) -> f64 {
        self.evaluate_residuals::<false>(y, qy)
    }

    /// The same edge-residual evaluation for the real relaxation
    /// ([`crate::model::real_problem::RealDataMatrix::evaluate`]): weights $\kappa_e/2$ and real
    /// translations $P = -L_\circ^{-1}\Re(\tilde V Y)$, $b_e = \Re(p_j - p_i - \tilde\rho_{ij}y_i)$.
    pub(crate) fn evaluate_real(&self, y: &CMat, qy: &mut CMat) -> f64 {
        self.evaluate_residuals::<true>(y, qy)
    }

    /// The edge-residual sum of [`Self::evaluate`] (`REAL = false`) or of the real relaxation
    /// (`REAL = true`, see [`Self::evaluate_real`]).
    #[inline(always)]
    fn evaluate_residuals<const REAL: bool>(&self, y: &CMat, qy: &mut CMat) -> f64 {
        let r = y.ncols();
        let mut p = {
            let mut s = self.scratch.borrow_mut();
            if s.vx.ncols() != r {
                s.vx = CMat::zeros(self.nt, r);
            }
            std::mem::replace(&mut s.vx, CMat::zeros(0, 0))
        };
        self.v.mul_into(y, &mut p);
        if REAL {
            self.solve_laplacian_real(&mut p); // p = -P, real
        } else {
            self.solve_laplacian(&mut p); // p = -P
        }
        if self.refine_translations {
            self.refine::<REAL>(y, &mut p);
        }
        qy.fill_zero();
        let mut cost = 0.0;
        let mut a = vec![ZERO; r];
        let mut b = vec![ZERO; r];
        for e in &self.edges {
            let (yi, yj) = (y.row(e.i), y.row(e.j));
            let (pi, pj) = (p.row(e.i), p.row(e.j));
            // The real relaxation's rotational weight is kappa/2 (module real_problem).
            let kappa = if REAL { 0.5 * e.kappa } else { e.kappa };
            for k in 0..r {
                a[k] = yi[k] * e.x - yj[k];
                // b = P_j - P_i - t y_i with P = -p
                b[k] = pi[k] - pj[k] - e.t * yi[k];
                if REAL {
                    b[k].im = 0.0;
                }
            }
            let (xc, tc) = (e.x.conj() * kappa, e.t.conj() * e.tau);
            let mut ca = 0.0;
            let mut cb = 0.0;
            {
                let gi = qy.row_mut(e.i);
                for k in 0..r {
                    ca += a[k].norm_sqr();
                    cb += b[k].norm_sqr();
                    gi[k] += xc * a[k] - tc * b[k];
                }
            }
            let gj = qy.row_mut(e.j);
            for k in 0..r {
                gj[k] -= a[k] * kappa;
            }
            cost += kappa * ca + e.tau * cb;
        }
        for o in &self.observations {
            let (yi, pi, ph) = (y.row(o.i), p.row(o.i), p.row(o.h));
            let tc = o.t.conj() * o.nu;
            let mut cb = 0.0;
            for k in 0..r {
                b[k] = pi[k] - ph[k] - o.t * yi[k];
                if REAL {
                    b[k].im = 0.0;
                }
            }
            let gi = qy.row_mut(o.i);
            for k in 0..r {
                cb += b[k].norm_sqr();
                gi[k] -= tc * b[k];
            }
            cost += o.nu * cb;
        }
        self.scratch.borrow_mut().vx = p;
        cost
    }

    /// One step of iterative refinement of the translations $p = -P$ for rotations $Y$: the
    /// residual of their normal equations, $g_v = \sum_{e=(i,v)}\tau_eb_e - \sum_{e=(v,j)}\tau_eb_e$
    /// with $b_e = P_j - P_i - \tilde\rho_{ij}y_i$, is computed from the edge residuals (so its
    /// round-off is that of the measurements, not of the positions: along a loop of $\ell$ poses
    /// a solve's error grows like $\varepsilon\ell^2$, and with it the gradient's), then
    /// $p \leftarrow p + L_\circ^{-1}g$. The step is kept only if it lowers the translational
    /// cost $\sum_e\tau_e\|b_e\|^2$, which the optimal $P$ minimizes: with weights so extreme that
    /// the solve's relative error nears 1, refinement could diverge, and a cost evaluated at a
    /// worse $P$ would overestimate $\operatorname{tr}(\tilde QYY^H)$.
    fn refine<const REAL: bool>(&self, y: &CMat, p: &mut CMat) {
        let mut g = CMat::zeros(self.nt, y.ncols());
        let before = self.translation_cost::<REAL>(y, p, Some(&mut g));
        if REAL {
            self.solve_laplacian_real(&mut g);
        } else {
            self.solve_laplacian(&mut g);
        }
        p.axpy(1.0, &g);
        if !(self.translation_cost::<REAL>(y, p, None) <= before) {
            p.axpy(-1.0, &g);
        }
    }

    /// $\sum_e\tau_e\|b_e\|^2$ for translations $p = -P$ (with `gradient`, also the normal
    /// equations' residual $g$ of [`Self::refine`] accumulated into it).
    fn translation_cost<const REAL: bool>(&self, y: &CMat, p: &CMat, mut gradient: Option<&mut CMat>) -> f64 {
        let r = y.ncols();
        let mut cost = 0.0;
        let mut tb = vec![ZERO; r];
        // Every translation term, the edges' then the observations': pose i sees node h at t.
        let edges = self.edges.iter().map(|e| (e.i, e.j, e.t, e.tau));
        let observations = self.observations.iter().map(|o| (o.i, o.h, o.t, o.nu));
        for (i, h, t, w) in edges.chain(observations) {
            let (yi, pi, ph) = (y.row(i), p.row(i), p.row(h));
            for k in 0..r {
                let mut b = pi[k] - ph[k] - t * yi[k];
                if REAL {
                    b.im = 0.0;
                }
                cost += w * b.norm_sqr();
                tb[k] = b * w;
            }
            if let Some(g) = gradient.as_deref_mut() {
                for (gk, t) in g.row_mut(h).iter_mut().zip(&tb) {
                    *gk += *t;
                }
                for (gk, t) in g.row_mut(i).iter_mut().zip(&tb) {
                    *gk -= *t;
                }
            }
        }
        cost
    }

    /// Optimal translations for rotations `x` (Eq. 12): $\rho = -L(W^\rho)^\dagger \tilde V x$,
    /// in the gauge where the last translation node's is 0: the $n$ pose positions, then the
    /// $K$ landmarks.
    pub fn translations(&self, x: &[c64]) -> Vec<c64> {
        let xm = CMat::from_column(x.to_vec());
        let mut vx = CMat::zeros(self.nt, 1);
        self.v.mul_into(&xm, &mut vx);
        self.solve_laplacian(&mut vx);
        vx.as_slice().iter().map(|z| -z).collect()
    }

    /// The reduced translational Laplacian $L_\circ$ (lower triangle).
    pub fn reduced_laplacian(&self) -> &LowerCsc<f64> {
        &self.laplacian_csc
    }

    /// Dense $\tilde Q$ formed explicitly from Eq. 13 with a dense pseudo-inverse:
    /// $L(\tilde G^x) + \tilde\Sigma - \tilde V^H L(W^\rho)^\dagger \tilde V$. For tests on small
    /// graphs only ($O(n^3)$).
    pub fn dense_reference(graph: &PoseGraph) -> faer::Mat<c64> {
        let n = graph.n();
        let nt = graph.translation_nodes();
        let mut lw = faer::Mat::<f64>::zeros(nt, nt);
        let mut v = faer::Mat::<c64>::zeros(nt, n);
        let mut m = faer::Mat::<c64>::zeros(n, n);
        for e in graph.edges() {
            let (i, j) = (e.i, e.j);
            let (xe, te) = (e.rotation(), e.translation());
            lw[(i, i)] += e.tau;
            lw[(j, j)] += e.tau;
            lw[(i, j)] -= e.tau;
            lw[(j, i)] -= e.tau;
            v[(i, i)] += te * e.tau;
            v[(j, i)] -= te * e.tau;
            m[(i, i)] += c64::new(e.kappa + e.tau * te.norm_sqr(), 0.0);
            m[(j, j)] += c64::new(e.kappa, 0.0);
            m[(i, j)] -= xe.conj() * e.kappa;
            m[(j, i)] -= xe * e.kappa;
        }
        for o in graph.observations() {
            let (i, h, t) = (o.i, graph.node(o.target), o.translation());
            lw[(i, i)] += o.nu;
            lw[(h, h)] += o.nu;
            lw[(i, h)] -= o.nu;
            lw[(h, i)] -= o.nu;
            v[(i, i)] += t * o.nu;
            v[(h, i)] -= t * o.nu;
            m[(i, i)] += c64::new(o.nu * t.norm_sqr(), 0.0);
        }
        let pinv = laplacian_pseudo_inverse(&lw);
        let pinv_c = faer::Mat::<c64>::from_fn(nt, nt, |a, b| c64::new(pinv[(a, b)], 0.0));
        let vh = v.adjoint().to_owned();
        &m - &vh * &pinv_c * &v
    }
}

/// Pushes one edge's entries of the reduced Laplacian (pose `n - 1` removed) as lower-triangle
/// triplets.
pub(crate) fn laplacian_push<T: Copy>(
    trip: &mut Vec<(usize, usize, T)>,
    n: usize,
    i: usize,
    j: usize,
    w: T,
) where
    T: std::ops::Neg<Output = T>,
{
    let anchor = n - 1;
    if i != anchor {
        trip.push((i, i, w));
    }
    if j != anchor {
        trip.push((j, j, w));
    }
    if i != anchor && j != anchor {
        let (a, b) = if i > j { (i, j) } else { (j, i) };
        trip.push((a, b, -w));
    }
}

/// $K(0)$ assembled, with its fill-reducing order, before the symbolic analysis
/// ([`Self::analyze`]), which needs nothing else (so it can run on another thread).
pub struct AugmentedPattern {
    n: usize,
    /// Translation rows $n_t - 1$ (the rotation block's offset).
    off: usize,
    matrix: (LowerCsc<c64>, Vec<usize>),
    order: Option<crate::model::ordering::Permutation>,
}

impl AugmentedPattern {
    /// The pattern assembled with `data` (`DataMatrix::build`), or assembled now.
    pub fn of(data: &DataMatrix) -> Self {
        let matrix = data.augmented_pattern.borrow_mut().take().unwrap_or_else(|| {
            Augmented::assemble_blocks(data.reduced_laplacian(), data.coupling(), data.rotation_block())
        });
        AugmentedPattern { n: data.n(), off: data.translation_nodes() - 1, matrix, order: data.orderings.augmented.clone() }
    }

    /// The symbolic analysis (shared by every shift) and the factorization object.
    ///
    /// # Errors
    /// When faer's symbolic analysis fails.
    pub fn analyze(self) -> Result<Augmented> {
        let symbolic = SparseLlt::<c64>::analyze(&self.matrix.0, self.order.as_ref()).map_err(Error::Numerical)?;
        Ok(Augmented::with_symbolic(self.matrix, symbolic, self.n, self.off))
    }
}

/// The sparse Hermitian matrix of (P) with the anchored pose's translation removed and a
/// diagonal shift on the rotation block,
/// $$K(d) = \begin{bmatrix} L_\circ & \tilde V_\circ \\ \tilde V_\circ^H & M + \operatorname{diag}(d)\end{bmatrix},$$
/// of size $2n-1$ ($n_t - 1 + n$ with landmarks: module docs). Because $L_\circ \succ 0$, its Schur complement is exactly
/// $\tilde Q + \operatorname{diag}(d)$, and (Haynsworth inertia) $K(d) \succ 0 \iff
/// \tilde Q + \operatorname{diag}(d) \succ 0$. With $d = \sigma\mathbf 1 - \operatorname{diag}(\Lambda)$
/// one Cholesky factorization therefore decides $S + \sigma I \succ 0$ for $S = \tilde Q - \Lambda$,
/// and its solves apply $(S + \sigma I)^{-1}$: the rotation part of $K^{-1}[0; b]$.
/// Note that only the rotation block is shifted; shifting the translation block too (as SE-Sync
/// does) only proves a weaker statement about $\tilde Q - \Lambda$.
pub struct Augmented {
    n: usize,
    /// Translation rows $n_t - 1$: the rotation block starts here.
    off: usize,
    /// The rotation block's diagonal of $K(0)$ (the only entries a shift changes).
    base_diag: Vec<c64>,
    matrix: LowerCsc<c64>,
    /// Positions of the rotation block's diagonal in `matrix.val`.
    rot_diag: Vec<usize>,
    llt: SparseLlt<c64>,
    rhs: CMat,
    work: Vec<c64>,
}

impl Augmented {
    /// Assembles the pattern of $K$ (or takes the one assembled with `data`) and its symbolic
    /// analysis (shared by every shift).
    pub fn new(data: &DataMatrix) -> Result<Self> {
        AugmentedPattern::of(data).analyze()
    }

    /// Poses $n$ (the rotation block's size).
    pub fn n(&self) -> usize {
        self.n
    }

    /// Translation rows $n_t - 1$ ($n - 1$ without landmarks): the offset of the rotation
    /// block.
    pub fn translation_rows(&self) -> usize {
        self.off
    }

    /// A second factorization object sharing this one's symbolic analysis.
    pub fn sibling(&self) -> Self {
        Augmented {
            n: self.n,
            off: self.off,
            base_diag: self.base_diag.clone(),
            matrix: self.matrix.clone(),
            rot_diag: self.rot_diag.clone(),
            llt: SparseLlt::with_symbolic(self.llt_symbolic()),
            rhs: CMat::zeros(0, 0),
            work: Vec::new(),
        }
    }

    fn llt_symbolic(&self) -> Arc<SymbolicCholesky<usize>> {
        self.llt.symbolic_arc()
    }

    fn with_symbolic(
        (matrix, rot_diag): (LowerCsc<c64>, Vec<usize>),
        symbolic: Arc<SymbolicCholesky<usize>>,
        n: usize,
        off: usize,
    ) -> Self {
        Augmented {
            n,
            off,
            base_diag: rot_diag.iter().map(|&p| matrix.val[p]).collect(),
            matrix,
            rot_diag,
            llt: SparseLlt::with_symbolic(symbolic),
            rhs: CMat::zeros(0, 0),
            work: Vec::new(),
        }
    }

    /// $K(0)$ (lower triangle) from $L_\circ$, $\tilde V$ and $M$, with the positions of the
    /// rotation block's diagonal.
    fn assemble_blocks(lap: &LowerCsc<f64>, v: &Csr, m: &Csr) -> (LowerCsc<c64>, Vec<usize>) {
        let n = m.n();
        let off = lap.n(); // rotation block offset, n_t - 1
        let mut trip: Vec<(usize, usize, c64)> = Vec::with_capacity(lap.val.len() + v.nnz() + m.nnz() / 2 + 2 * n);
        let lf = lap.as_faer();
        for j in 0..off {
            for (i, v) in lf.row_idx_of_col(j).zip(lf.val_of_col(j)) {
                trip.push((i, j, c64::new(*v, 0.0)));
            }
        }
        // Coupling: entry (rot i, trans k) = conj(V[k, i]) for k < n_t - 1.
        for k in 0..off {
            let (cols, vals) = v.row(k);
            for (&i, &val) in cols.iter().zip(vals) {
                trip.push((off + i, k, val.conj()));
            }
        }
        // Rotation block (lower triangle of M), with every diagonal entry present.
        for i in 0..n {
            trip.push((off + i, off + i, ZERO));
            let (cols, vals) = m.row(i);
            for (&j, &val) in cols.iter().zip(vals) {
                if j <= i {
                    trip.push((off + i, off + j, val));
                }
            }
        }
        let matrix = LowerCsc::from_triplets(off + n, trip);
        let rot_diag = (0..n)
            .map(|i| matrix.position(off + i, off + i).expect("diagonal is stored"))
            .collect();
        (matrix, rot_diag)
    }

    /// Factors $K(d)$ with $d_i$ = `shift[i]`. `Err` means $\tilde Q + \operatorname{diag}(d)$ is
    /// not (numerically) positive definite.
    pub fn factor(&mut self, shift: &[f64]) -> std::result::Result<(), crate::linalg::NotPositiveDefinite> {
        debug_assert_eq!(shift.len(), self.n);
        for ((&p, &b), &d) in self.rot_diag.iter().zip(&self.base_diag).zip(shift) {
            self.matrix.val[p] = b + c64::new(d, 0.0);
        }
        self.llt.factor(&self.matrix)
    }

    /// Factors $K(d)$ with the rotation of pose `pinned` removed (its row and column replaced by
    /// the identity's, which keeps the pattern and the symbolic analysis): `Ok` proves that the
    /// principal submatrix $(\tilde Q + \operatorname{diag}(d))_{-a,-a}$ without row and column
    /// $a$ = `pinned` is positive definite. Pinning one rotation removes the global rotation,
    /// whose null vector of $S$ carries translations as long as the graph (module
    /// [`crate::relaxation::verify`], the pinned certificate). The factorization cannot be used
    /// for solves with $K(d)$.
    pub fn factor_pinned(&mut self, shift: &[f64], pinned: usize) -> std::result::Result<(), crate::linalg::NotPositiveDefinite> {
        debug_assert_eq!(shift.len(), self.n);
        for ((&p, &b), &d) in self.rot_diag.iter().zip(&self.base_diag).zip(shift) {
            self.matrix.val[p] = b + c64::new(d, 0.0);
        }
        let k = self.off + pinned;
        // Entries of row k (in columns j < k) and of column k, with their values to restore.
        let mut saved: Vec<(usize, c64)> = Vec::new();
        for j in 0..=k {
            let (rows, range) = self.matrix.column(j);
            if j < k {
                if let Ok(at) = rows.binary_search(&k) {
                    saved.push((range.start + at, ZERO));
                }
            } else {
                saved.extend(range.map(|p| (p, ZERO)));
            }
        }
        let diag = self.rot_diag[pinned];
        for (p, old) in &mut saved {
            *old = self.matrix.val[*p];
            self.matrix.val[*p] = if *p == diag { c64::new(1.0, 0.0) } else { ZERO };
        }
        let result = self.llt.factor(&self.matrix);
        for (p, old) in saved {
            self.matrix.val[p] = old;
        }
        result
    }

    /// $B \leftarrow (\tilde Q + \operatorname{diag}(d))^{-1} B$ with the last factored $d$: the
    /// rotation rows of $K(d)^{-1}[0; B]$.
    pub fn solve(&mut self, b: &mut CMat) {
        let (n, off, r) = (self.n, self.off, b.ncols());
        if self.rhs.nrows() != off + n || self.rhs.ncols() != r {
            self.rhs = CMat::zeros(off + n, r);
        }
        let rhs = self.rhs.as_mut_slice();
        rhs[..off * r].fill(ZERO);
        rhs[off * r..].copy_from_slice(b.as_slice());
        self.llt.solve_rows(&mut self.rhs, &mut self.work);
        b.as_mut_slice().copy_from_slice(&self.rhs.as_slice()[off * r..]);
    }

    /// $z \leftarrow K^{-1} b$ for a full right-hand side of $K$'s size (translation rows, then
    /// rotations), with the last factorization (plain or pinned).
    pub(crate) fn solve_full(&mut self, b: &mut CMat) {
        debug_assert_eq!(b.nrows(), self.off + self.n);
        self.llt.solve_rows(b, &mut self.work);
    }

    /// Nonzeros of the Cholesky factor.
    pub fn factor_nnz(&self) -> usize {
        self.llt.factor_nnz()
    }

    /// The lower triangle of $K(d)$ for the last shift $d$ factored (of $K(0)$ before any), and
    /// the unshifted rotation diagonal $M_{ii}$ with its positions in its values.
    pub(crate) fn lower(&self) -> (&LowerCsc<c64>, &[usize], &[c64]) {
        (&self.matrix, &self.rot_diag, &self.base_diag)
    }

    /// The fill-reducing order of the analysis (new to old; `None`: the identity).
    pub fn order(&self) -> Option<&[usize]> {
        self.llt.order()
    }
}

/// Dense pseudo-inverse of the Laplacian `lw` of a connected graph,
/// $L^\dagger = (L + \mathbf 1\mathbf 1^T/n)^{-1} - \mathbf 1\mathbf 1^T/n$ (for the dense references).
pub(crate) fn laplacian_pseudo_inverse(lw: &faer::Mat<f64>) -> faer::Mat<f64> {
    use faer::linalg::solvers::DenseSolveCore;
    let n = lw.nrows();
    let mean = 1.0 / n as f64;
    let shifted = faer::Mat::<f64>::from_fn(n, n, |a, b| lw[(a, b)] + mean);
    let inverse = shifted.partial_piv_lu().inverse();
    faer::Mat::<f64>::from_fn(n, n, |a, b| inverse[(a, b)] - mean)
}
