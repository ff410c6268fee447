//! Shared helpers of the numerical integration tests: a deterministic random pose-graph
//! generator with ground truth, and small dense linear-algebra helpers built directly from the
//! paper's definitions (independently of `cplsync::model::problem`).

#![allow(dead_code)]

pub mod landmarks;

use std::f64::consts::PI;

use cplsync::linalg::{c64, CMat};
use cplsync::{Pose, PoseGraph, Weights};
use faer::Mat;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};

/// How edge weights are given.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WeightKind {
    /// Random positive-definite 3x3 information matrices (non-diagonal, incl. I_xy coupling).
    Information,
    /// `Weights::KappaTau` with random positive kappa, tau.
    KappaTau,
    /// Each edge picks one of the two at random.
    Mixed,
}

/// What to generate.
#[derive(Clone, Debug)]
pub struct Spec {
    /// Number of poses.
    pub n: usize,
    /// Extra (loop-closure) edges between random distinct poses.
    pub extra: usize,
    /// Parallel edges: repeated measurements of an existing pair (sometimes reversed).
    pub parallel: usize,
    /// Std of each translation noise component (metres).
    pub sigma_t: f64,
    /// Std of the rotation noise (radians).
    pub sigma_r: f64,
    /// Weights.
    pub weights: WeightKind,
    /// Whether to add `VERTEX`-like initial estimates (the ground truth, perturbed).
    pub initial: bool,
    /// Odometry chain (true) or random spanning tree (false) as the connected backbone.
    pub chain: bool,
    /// Range of the weight scale: weights are exp(U(ln lo, ln hi)).
    pub weight_range: (f64, f64),
}

impl Spec {
    pub fn new(n: usize) -> Self {
        Spec {
            n,
            extra: n / 2,
            parallel: 1,
            sigma_t: 0.0,
            sigma_r: 0.0,
            weights: WeightKind::Mixed,
            initial: false,
            chain: true,
            weight_range: (0.5, 100.0),
        }
    }
    pub fn noise(mut self, sigma_t: f64, sigma_r: f64) -> Self {
        self.sigma_t = sigma_t;
        self.sigma_r = sigma_r;
        self
    }
    pub fn weights(mut self, w: WeightKind) -> Self {
        self.weights = w;
        self
    }
    pub fn extra(mut self, extra: usize, parallel: usize) -> Self {
        self.extra = extra;
        self.parallel = parallel;
        self
    }
    pub fn initial(mut self, initial: bool) -> Self {
        self.initial = initial;
        self
    }
    pub fn chain(mut self, chain: bool) -> Self {
        self.chain = chain;
        self
    }
}

/// A generated problem: the graph and the ground truth by *internal* index.
pub struct Problem {
    pub graph: PoseGraph,
    pub truth: Vec<Pose>,
    pub spec: Spec,
    pub seed: u64,
}

impl Problem {
    /// True rotations as unit complex numbers, by internal index.
    pub fn true_rotations(&self) -> Vec<c64> {
        self.truth.iter().map(|p| p.rotation()).collect()
    }
    /// True translations as complex numbers, by internal index.
    pub fn true_translations(&self) -> Vec<c64> {
        self.truth.iter().map(|p| p.translation()).collect()
    }
    /// Sum of all weights kappa_e + tau_e.
    pub fn weight_sum(&self) -> f64 {
        self.graph.edges().iter().map(|e| e.kappa + e.tau).sum()
    }
}

pub fn wrap(a: f64) -> f64 {
    let mut a = a % (2.0 * PI);
    if a > PI {
        a -= 2.0 * PI;
    }
    if a <= -PI {
        a += 2.0 * PI;
    }
    a
}

fn normal(rng: &mut StdRng) -> f64 {
    StandardNormal.sample(rng)
}

fn log_uniform(rng: &mut StdRng, (lo, hi): (f64, f64)) -> f64 {
    rng.gen_range(lo.ln()..=hi.ln()).exp()
}

/// Relative pose of `b` in the frame of `a`: (dx, dy, dtheta).
pub fn relative(a: &Pose, b: &Pose) -> (f64, f64, f64) {
    let (c, s) = (a.theta.cos(), a.theta.sin());
    let (px, py) = (b.x - a.x, b.y - a.y);
    (c * px + s * py, -s * px + c * py, wrap(b.theta - a.theta))
}

/// Composes `a` with the relative pose `d` (pose of the result in the world frame).
pub fn compose(a: &Pose, d: &Pose) -> Pose {
    let (c, s) = (a.theta.cos(), a.theta.sin());
    Pose { x: a.x + c * d.x - s * d.y, y: a.y + s * d.x + c * d.y, theta: wrap(a.theta + d.theta) }
}

/// Inverse of a pose.
pub fn inverse(a: &Pose) -> Pose {
    let (c, s) = (a.theta.cos(), a.theta.sin());
    Pose { x: -(c * a.x + s * a.y), y: -(-s * a.x + c * a.y), theta: wrap(-a.theta) }
}

fn random_weights(rng: &mut StdRng, kind: WeightKind, range: (f64, f64)) -> Weights {
    let kind = match kind {
        WeightKind::Mixed => {
            if rng.gen_bool(0.5) {
                WeightKind::Information
            } else {
                WeightKind::KappaTau
            }
        }
        k => k,
    };
    match kind {
        WeightKind::Information => {
            // M = s (A A^T + 0.05 I): positive definite with generic off-diagonal entries.
            let a: Vec<f64> = (0..9).map(|_| normal(rng)).collect();
            let s = log_uniform(rng, range) / 3.0;
            let m = |i: usize, j: usize| {
                let mut v = (0..3).map(|k| a[3 * i + k] * a[3 * j + k]).sum::<f64>();
                if i == j {
                    v += 0.05;
                }
                s * v
            };
            Weights::Information([m(0, 0), m(0, 1), m(0, 2), m(1, 1), m(1, 2), m(2, 2)])
        }
        _ => Weights::KappaTau { kappa: log_uniform(rng, range), tau: log_uniform(rng, range) },
    }
}

/// Generates a connected random pose graph with ground truth (deterministic in `seed`).
pub fn generate(seed: u64, spec: &Spec) -> Problem {
    let mut rng = StdRng::seed_from_u64(seed);
    let n = spec.n;
    assert!(n >= 2);
    // Ground truth: a random walk with random headings.
    let mut truth = Vec::with_capacity(n);
    truth.push(Pose {
        x: rng.gen_range(-5.0..5.0),
        y: rng.gen_range(-5.0..5.0),
        theta: rng.gen_range(-PI..PI),
    });
    for k in 1..n {
        let step = Pose {
            x: rng.gen_range(0.3..2.0),
            y: rng.gen_range(-0.5..0.5),
            theta: rng.gen_range(-PI..PI),
        };
        let p = compose(&truth[k - 1], &step);
        truth.push(p);
    }
    // Backbone: chain k-1 -> k, or random tree parent(k) in 0..k; random orientation.
    let mut pairs: Vec<(usize, usize)> = Vec::new();
    for k in 1..n {
        let parent = if spec.chain { k - 1 } else { rng.gen_range(0..k) };
        if rng.gen_bool(0.8) {
            pairs.push((parent, k));
        } else {
            pairs.push((k, parent));
        }
    }
    for _ in 0..spec.extra {
        let a = rng.gen_range(0..n);
        let mut b = rng.gen_range(0..n - 1);
        if b >= a {
            b += 1;
        }
        pairs.push((a, b));
    }
    for _ in 0..spec.parallel {
        let (a, b) = pairs[rng.gen_range(0..pairs.len())];
        if rng.gen_bool(0.5) {
            pairs.push((a, b));
        } else {
            pairs.push((b, a));
        }
    }
    pairs.shuffle(&mut rng);
    // User ids: a random permutation, spread out.
    let mut perm: Vec<u64> = (0..n as u64).collect();
    perm.shuffle(&mut rng);
    let ids: Vec<u64> = perm.iter().map(|p| 7 * p + 3).collect();

    let mut graph = PoseGraph::new(format!("test-{seed}"));
    if spec.initial {
        let mut order: Vec<usize> = (0..n).collect();
        order.shuffle(&mut rng);
        for k in order {
            let p = truth[k];
            let init = Pose {
                x: p.x + 0.3 * normal(&mut rng),
                y: p.y + 0.3 * normal(&mut rng),
                theta: wrap(p.theta + 0.3 * normal(&mut rng)),
            };
            graph.add_vertex(ids[k], init).expect("valid vertex");
        }
    }
    for (a, b) in pairs {
        let (dx, dy, dth) = relative(&truth[a], &truth[b]);
        let dx = dx + spec.sigma_t * normal(&mut rng);
        let dy = dy + spec.sigma_t * normal(&mut rng);
        let dth = wrap(dth + spec.sigma_r * normal(&mut rng));
        let w = random_weights(&mut rng, spec.weights, spec.weight_range);
        graph.add_edge(ids[a], ids[b], dx, dy, dth, w).expect("valid edge");
    }
    let mut truth_internal = vec![Pose::IDENTITY; n];
    for k in 0..n {
        let idx = graph.index_of(ids[k]).expect("every pose has an edge");
        truth_internal[idx] = truth[k];
    }
    Problem { graph, truth: truth_internal, spec: spec.clone(), seed }
}

/// A random spec with n in `n_range`, for sweeps.
pub fn random_spec(rng: &mut StdRng, n_range: std::ops::RangeInclusive<usize>, sigma_t: f64, sigma_r: f64) -> Spec {
    let n = rng.gen_range(n_range);
    let kind = match rng.gen_range(0..3) {
        0 => WeightKind::Information,
        1 => WeightKind::KappaTau,
        _ => WeightKind::Mixed,
    };
    Spec {
        n,
        extra: rng.gen_range(0..=2 * n),
        parallel: rng.gen_range(0..=3),
        sigma_t,
        sigma_r,
        weights: kind,
        initial: rng.gen_bool(0.5),
        chain: rng.gen_bool(0.5),
        weight_range: (0.5, 100.0),
    }
}

// ---------------------------------------------------------------------------------------------
// Dense helpers
// ---------------------------------------------------------------------------------------------

pub fn cz(re: f64) -> c64 {
    c64::new(re, 0.0)
}

/// Random point on OB(r, n).
pub fn random_point(rng: &mut StdRng, n: usize, r: usize) -> CMat {
    let data: Vec<c64> = (0..n * r).map(|_| c64::new(normal(rng), normal(rng))).collect();
    let mut y = CMat::from_rows(n, r, data);
    cplsync::relaxation::manifold::Oblique::new(n, r).normalize_rows(&mut y);
    y
}

/// Random (ambient) complex block.
pub fn random_block(rng: &mut StdRng, n: usize, r: usize) -> CMat {
    let data: Vec<c64> = (0..n * r).map(|_| c64::new(normal(rng), normal(rng))).collect();
    CMat::from_rows(n, r, data)
}

/// Random unit complex vector.
pub fn random_rotations(rng: &mut StdRng, n: usize) -> Vec<c64> {
    (0..n)
        .map(|_| {
            let t: f64 = rng.gen_range(-PI..PI);
            c64::new(t.cos(), t.sin())
        })
        .collect()
}

pub fn to_mat(y: &CMat) -> Mat<c64> {
    Mat::from_fn(y.nrows(), y.ncols(), |i, k| y.get(i, k))
}

pub fn from_mat(m: &Mat<c64>) -> CMat {
    let (n, r) = (m.nrows(), m.ncols());
    CMat::from_rows(n, r, (0..n * r).map(|p| m[(p / r, p % r)]).collect())
}

pub fn fro(m: &Mat<c64>) -> f64 {
    let mut s = 0.0;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            s += m[(i, j)].norm_sqr();
        }
    }
    s.sqrt()
}

pub fn fro_diff(a: &Mat<c64>, b: &Mat<c64>) -> f64 {
    assert_eq!((a.nrows(), a.ncols()), (b.nrows(), b.ncols()));
    let mut s = 0.0;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            s += (a[(i, j)] - b[(i, j)]).norm_sqr();
        }
    }
    s.sqrt()
}

pub fn cmat_diff(a: &CMat, b: &CMat) -> f64 {
    let mut d = a.clone();
    d.axpy(-1.0, b);
    d.norm()
}

/// Re tr(A^H B) for dense matrices.
pub fn re_inner(a: &Mat<c64>, b: &Mat<c64>) -> f64 {
    let mut s = 0.0;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            s += (a[(i, j)].conj() * b[(i, j)]).re;
        }
    }
    s
}

/// x^H Q x for a vector x.
pub fn quad(q: &Mat<c64>, x: &[c64]) -> f64 {
    let n = x.len();
    let mut s = c64::new(0.0, 0.0);
    for i in 0..n {
        for j in 0..n {
            s += x[i].conj() * q[(i, j)] * x[j];
        }
    }
    s.re
}

/// The data matrix from Eq. 16 (Appendix A), built independently of `cplsync::model::problem`:
/// $\tilde Q = B_3^H B_3 + B_2^H \Pi B_2$ with $B_2 = \Omega^{1/2}\tilde T$,
/// $\Pi = I - U U^H$, $U$ an orthonormal basis of range($B_1$) = range($\Omega^{1/2}A^T$) from an SVD.
/// Edge e = (i, j) (j measured in the frame of i): $[\tilde T]_{e,i} = -\tilde\rho_e$ (tail),
/// $[A]_{j,e} = 1$ (head), $[A]_{i,e} = -1$ (tail), $[B_3]_{e,i} = -\sqrt{\kappa_e}\tilde x_e$,
/// $[B_3]_{e,j} = \sqrt{\kappa_e}$ (Eq. 18c), so that $\|B_3 x\|^2 = \sum_e \kappa_e|x_i\tilde x_e - x_j|^2$.
pub fn dense_q_eq16(g: &PoseGraph) -> Mat<c64> {
    let (n, m) = (g.n(), g.m());
    let mut b1 = Mat::<f64>::zeros(m, n); // Omega^{1/2} A^T
    let mut b2 = Mat::<c64>::zeros(m, n); // Omega^{1/2} T
    let mut b3 = Mat::<c64>::zeros(m, n);
    for (e, edge) in g.edges().iter().enumerate() {
        let (i, j) = (edge.i, edge.j);
        let st = edge.tau.sqrt();
        let sk = edge.kappa.sqrt();
        let t = c64::new(edge.dx, edge.dy);
        let x = c64::new(edge.dtheta.cos(), edge.dtheta.sin());
        // A^T row e: +1 at head j, -1 at tail i.
        b1[(e, j)] += st;
        b1[(e, i)] -= st;
        b2[(e, i)] += -t * st;
        b3[(e, i)] += -x * sk;
        b3[(e, j)] += cz(sk);
    }
    // Orthonormal basis of range(B1): left singular vectors with nonzero singular values.
    let svd = b1.thin_svd().expect("svd");
    let s = svd.S().column_vector();
    let u = svd.U();
    let smax = (0..s.nrows()).map(|k| s[k]).fold(0.0, f64::max);
    let rank: Vec<usize> = (0..s.nrows()).filter(|&k| s[k] > 1e-10 * smax).collect();
    assert_eq!(rank.len(), n - 1, "a connected graph's incidence matrix has rank n - 1");
    let mut pi = Mat::<c64>::from_fn(m, m, |a, b| cz(if a == b { 1.0 } else { 0.0 }));
    for &k in &rank {
        for a in 0..m {
            for b in 0..m {
                pi[(a, b)] -= cz(u[(a, k)] * u[(b, k)]);
            }
        }
    }
    let b3h = b3.adjoint().to_owned();
    let b2h = b2.adjoint().to_owned();
    &b3h * &b3 + &b2h * &pi * &b2
}

/// Hermitian eigenvalues (ascending) of a dense matrix (lower triangle read).
pub fn eigenvalues(a: &Mat<c64>) -> Vec<f64> {
    a.self_adjoint_eigenvalues(faer::Side::Lower).expect("eigenvalues")
}

/// S = Q - diag(lambda).
pub fn s_matrix(q: &Mat<c64>, lambda: &[f64]) -> Mat<c64> {
    let mut s = q.clone();
    for (i, &l) in lambda.iter().enumerate() {
        s[(i, i)] -= cz(l);
    }
    s
}

/// Lambda = Re ddiag(Q Y Y^H) computed densely.
pub fn dense_lambda(q: &Mat<c64>, y: &CMat) -> Vec<f64> {
    let ym = to_mat(y);
    let qy = q * &ym;
    (0..y.nrows())
        .map(|i| (0..y.ncols()).map(|k| (ym[(i, k)].conj() * qy[(i, k)]).re).sum())
        .collect()
}

/// Largest pose error after aligning `est` to `truth` by one rigid motion that maps est[0] to
/// truth[0]: (max translation error, max rotation error).
pub fn aligned_error(est: &[Pose], truth: &[Pose]) -> (f64, f64) {
    let g = compose(&truth[0], &inverse(&est[0]));
    let mut et: f64 = 0.0;
    let mut er: f64 = 0.0;
    for (e, t) in est.iter().zip(truth) {
        let a = compose(&g, e);
        et = et.max(((a.x - t.x).powi(2) + (a.y - t.y).powi(2)).sqrt());
        er = er.max(wrap(a.theta - t.theta).abs());
    }
    (et, er)
}

/// Rotations and translations of a list of poses.
pub fn complex_poses(p: &[Pose]) -> (Vec<c64>, Vec<c64>) {
    (p.iter().map(|q| q.translation()).collect(), p.iter().map(|q| q.rotation()).collect())
}

// ---------------------------------------------------------------------------------------------
// Appended for soundness.rs / degenerate.rs: topologies beyond `Spec`, per-edge weight and noise
// models, the staircase replay, and an objective computed without `cplsync::relaxation::rounding`.
// ---------------------------------------------------------------------------------------------

/// Public access to the generator's weight sampler (the same distribution `generate` uses).
pub fn sample_weights(rng: &mut StdRng, kind: WeightKind, range: (f64, f64)) -> Weights {
    random_weights(rng, kind, range)
}

/// A log-uniform sample in `range` (the generator's own sampler).
pub fn sample_log_uniform(rng: &mut StdRng, range: (f64, f64)) -> f64 {
    log_uniform(rng, range)
}

/// A standard normal sample (the generator's own sampler).
pub fn sample_normal(rng: &mut StdRng) -> f64 {
    normal(rng)
}

/// The measured pairs of a graph as internal indices, in edge order.
pub fn edge_pairs(g: &PoseGraph) -> Vec<(usize, usize)> {
    g.edges().iter().map(|e| (e.i, e.j)).collect()
}

/// Measures `pairs` (internal indices of `base.truth`) anew from the ground truth of `base`:
/// same ids, same internal numbering, same initial estimates, but the weights and the noise of
/// each edge come from `edge(rng, k, (a, b))`, which returns `(weights, sigma_t, sigma_r)`.
/// Used to build topologies `Spec` cannot express (rings, hand-made pairs) and per-edge weight
/// models (huge and tiny weights mixed, noise matched to the weights). Deterministic in `seed`.
pub fn remeasure(
    base: &Problem,
    seed: u64,
    pairs: &[(usize, usize)],
    edge: &mut dyn FnMut(&mut StdRng, usize, (usize, usize)) -> (Weights, f64, f64),
) -> Problem {
    let mut rng = StdRng::seed_from_u64(seed ^ 0x5eed_0f_7e57);
    let g0 = &base.graph;
    let mut graph = PoseGraph::new(format!("{}-remeasured", g0.name()));
    for k in 0..g0.n() {
        let id = g0.ids()[k];
        let idx = match g0.initial()[k] {
            Some(pose) => graph.add_vertex(id, pose).expect("valid vertex"),
            None => graph.add_id(id),
        };
        assert_eq!(idx, k);
    }
    for (k, &(a, b)) in pairs.iter().enumerate() {
        let (w, sigma_t, sigma_r) = edge(&mut rng, k, (a, b));
        let (dx, dy, dth) = relative(&base.truth[a], &base.truth[b]);
        let dx = dx + sigma_t * normal(&mut rng);
        let dy = dy + sigma_t * normal(&mut rng);
        let dth = wrap(dth + sigma_r * normal(&mut rng));
        graph.add_edge(g0.ids()[a], g0.ids()[b], dx, dy, dth, w).expect("valid edge");
    }
    if let Some(k) = g0.fixed() {
        graph.fix(g0.ids()[k]);
    }
    Problem { graph, truth: base.truth.clone(), spec: base.spec.clone(), seed }
}

/// Options under which `solve` runs exactly the staircase that [`replay_staircase`] replays
/// on the whole graph: one thread, no tree pruning, no coarse start.
pub fn replayable() -> cplsync::Options {
    cplsync::Options { threads: Some(1), prune_trees: false, coarse_start: false, ..Default::default() }
}

/// Replays the staircase exactly as `solve` does ([`cplsync::solver::replay_staircase`]) to get
/// at the final iterate $Y$ and its multipliers $\Lambda$, which `solve` does not return.
/// Sequential: compare with `solve` run with `threads: Some(1)`.
pub fn replay_staircase(
    g: &PoseGraph,
    q: &cplsync::model::problem::DataMatrix,
    o: &cplsync::Options,
) -> cplsync::relaxation::staircase::StaircaseResult {
    cplsync::solver::replay_staircase(g, q, o).expect("staircase")
}

/// The MLE objective of `poses` (by internal index) computed edge by edge from the README's
/// SE(2) matrix form, $\sum_e I_{33}\|R_j - R_iR_{ij}\|_F^2 + \tau_e\|t_j - t_i - R_it_{ij}\|^2$,
/// independently of `cplsync::relaxation::rounding`.
pub fn objective_matrix_form(g: &PoseGraph, poses: &[Pose]) -> f64 {
    let rot = |t: f64| [[t.cos(), -t.sin()], [t.sin(), t.cos()]];
    let mut f = 0.0;
    for e in g.edges() {
        let (pi, pj) = (&poses[e.i], &poses[e.j]);
        let (ri, rj, rij) = (rot(pi.theta), rot(pj.theta), rot(e.dtheta));
        let mut rot_res = 0.0;
        for a in 0..2 {
            for b in 0..2 {
                let rr = ri[a][0] * rij[0][b] + ri[a][1] * rij[1][b];
                rot_res += (rj[a][b] - rr).powi(2);
            }
        }
        let mut tr_res = 0.0;
        let d = [pj.x - pi.x, pj.y - pi.y];
        for a in 0..2 {
            let rt = ri[a][0] * e.dx + ri[a][1] * e.dy;
            tr_res += (d[a] - rt).powi(2);
        }
        f += 0.5 * e.kappa * rot_res + e.tau * tr_res;
    }
    f
}

/// $\operatorname{Re}\operatorname{tr}(Y^HQY)$ with a dense $Q$.
pub fn dense_cost(q: &Mat<c64>, y: &CMat) -> f64 {
    let ym = to_mat(y);
    re_inner(&ym, &(q * &ym))
}

/// The implicit $\tilde Q$ of `cplsync::model::problem::DataMatrix` as a dense matrix (applied to the
/// identity), to estimate how accurately two independent constructions agree.
pub fn implicit_q_dense(q: &cplsync::model::problem::DataMatrix) -> Mat<c64> {
    let n = q.n();
    let mut eye = CMat::zeros(n, n);
    for i in 0..n {
        eye.row_mut(i)[i] = cz(1.0);
    }
    let mut out = CMat::zeros(n, n);
    q.apply(&eye, &mut out);
    to_mat(&out)
}

/// The dense $(2n-1)\times(2n-1)$ matrix $K(\sigma)$ of the full problem (P) in
/// $z = (\rho_0, \dots, \rho_{n-2}, x_0, \dots, x_{n-1})$ (the last translation anchored at 0),
/// with the rotation block shifted by $\sigma I - \operatorname{diag}(\lambda)$. Built from the
/// residuals alone, $P = \sum_e \tau_e a_ea_e^H + \kappa_e b_eb_e^H$ with
/// $a_e^Hz = \rho_j - \rho_i - \tilde\rho_e x_i$ and $b_e^Hz = x_i\tilde x_e - x_j$, independently of
/// `cplsync::model::problem`. Its Schur complement onto the rotations is $S + \sigma I$ and its
/// translational block is positive definite, so (Sylvester's law of inertia) $K(\sigma)$ has as
/// many negative eigenvalues as $S + \sigma I$: $K(\sigma) \succ 0 \iff S + \sigma I \succ 0$.
pub fn dense_augmented(g: &PoseGraph, lambda: &[f64], sigma: f64) -> Mat<c64> {
    let n = g.n();
    let dim = 2 * n - 1;
    // position of rho_k (None for the anchored last one) and of x_k in z
    let rho = |k: usize| if k + 1 < n { Some(k) } else { None };
    let xpos = |k: usize| n - 1 + k;
    let mut k = Mat::<c64>::zeros(dim, dim);
    let mut add = |entries: &[(Option<usize>, c64)], w: f64| {
        for &(p, a) in entries {
            for &(q, b) in entries {
                if let (Some(p), Some(q)) = (p, q) {
                    k[(p, q)] += a * b.conj() * w;
                }
            }
        }
    };
    for e in g.edges() {
        let t = c64::new(e.dx, e.dy);
        let xt = c64::new(e.dtheta.cos(), e.dtheta.sin());
        add(&[(rho(e.j), cz(1.0)), (rho(e.i), cz(-1.0)), (Some(xpos(e.i)), -t.conj())], e.tau);
        add(&[(Some(xpos(e.i)), xt.conj()), (Some(xpos(e.j)), cz(-1.0))], e.kappa);
    }
    for (i, &l) in lambda.iter().enumerate() {
        k[(xpos(i), xpos(i))] += cz(sigma - l);
    }
    k
}

/// Leaves of a path graph (its two vertices of degree 1), by internal index.
pub fn path_ends(g: &PoseGraph) -> (usize, usize) {
    let mut degree = vec![0usize; g.n()];
    for e in g.edges() {
        degree[e.i] += 1;
        degree[e.j] += 1;
    }
    let ends: Vec<usize> = (0..g.n()).filter(|&k| degree[k] == 1).collect();
    (ends[0], ends[ends.len() - 1])
}

/// FNV-1a over every bit of a simulation: sizes, edges (indices, measurement, information),
/// vertex estimates and truth.
pub fn checksum(sim: &cplsync::simulate::Simulation) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: u64| {
        for b in x.to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    eat(sim.graph.n() as u64);
    eat(sim.graph.m() as u64);
    for e in sim.graph.edges() {
        eat(e.i as u64);
        eat(e.j as u64);
        for v in [e.dx, e.dy, e.dtheta].iter().chain(e.information.iter()) {
            eat(v.to_bits());
        }
    }
    for p in sim.graph.initial() {
        let p = p.expect("every simulated pose has an estimate");
        for v in [p.x, p.y, p.theta] {
            eat(v.to_bits());
        }
    }
    for p in &sim.truth {
        for v in [p.x, p.y, p.theta] {
            eat(v.to_bits());
        }
    }
    h
}
