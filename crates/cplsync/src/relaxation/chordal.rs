//! Chordal initialization (Carlone et al. 2015, used by the paper): relax $|x_i| = 1$ and solve
//! the linear least-squares problem
//! $\min_x \sum_e \kappa_e |x_i\tilde x_{ij} - x_j|^2 = x^H L(\tilde G^x) x$ with $x_{n-1} = 1$,
//! i.e. $L_\circ(\tilde G^x)\, x_\circ = -L(\tilde G^x)_{\circ, n-1}$, then normalize each entry.
//! The rotational Laplacian has the pattern of the translational one, so the symbolic Cholesky
//! analysis is shared.

use std::sync::Arc;

use faer::sparse::linalg::cholesky::SymbolicCholesky;

use crate::error::{Error, Result};
use crate::model::graph::PoseGraph;
use crate::linalg::{c64, CMat, LowerCsc, SparseLlt};
use crate::model::problem::{Augmented, DataMatrix};

/// Chordal estimate of the rotations, as unit complex numbers by internal index. With
/// landmarks, the rotational Laplacian of the pose-to-pose edges is analysed on its own
/// ([`chordal_rotations_of_edges`]).
///
/// # Errors
/// [`Error::InvalidGraph`] for a landmark graph whose pose-to-pose edges do not connect its
/// poses (its start is [`linear_rotations`]); [`Error::Numerical`] for data beyond double
/// precision.
pub fn chordal_rotations(graph: &PoseGraph, data: &DataMatrix) -> Result<Vec<c64>> {
    if data.translation_nodes() == graph.n() {
        return chordal_rotations_with(graph, data.laplacian_symbolic());
    }
    let nodes = data.orderings().laplacian.as_ref().map(|p| &p.fwd[..]);
    chordal_rotations_of_edges(graph, nodes)?.ok_or_else(|| Error::InvalidGraph {
        source_name: graph.name().to_string(),
        message: "the pose-to-pose edges do not connect the poses (they are joined through landmarks or priors): \
                  no chordal rotations; use linear_rotations"
            .into(),
    })
}

/// As [`chordal_rotations`], with the symbolic analysis of the reduced rotational Laplacian
/// pattern given directly ([`DataMatrix::laplacian_symbolic`] for a graph without landmarks).
///
/// # Errors
/// [`Error::InvalidOptions`] when the analysis is not of size $n - 1$ (a landmark graph's
/// translational Laplacian); [`Error::Numerical`] as [`chordal_rotations`].
pub fn chordal_rotations_with(graph: &PoseGraph, laplacian_symbolic: Arc<SymbolicCholesky<usize>>) -> Result<Vec<c64>> {
    let n = graph.n();
    if n == 0 {
        return Ok(Vec::new());
    }
    if laplacian_symbolic.nrows() != n - 1 {
        return Err(Error::InvalidOptions(format!(
            "chordal rotations: a symbolic analysis of size {} for a rotational Laplacian of size {}",
            laplacian_symbolic.nrows(),
            n - 1
        )));
    }
    let anchor = n - 1;
    let mut trip: Vec<(usize, usize, c64)> = Vec::with_capacity(n + graph.m() * 3);
    let mut rhs = vec![c64::new(0.0, 0.0); n - 1];
    for e in graph.edges() {
        let (i, j, k, x) = (e.i, e.j, e.kappa, e.rotation());
        if i != anchor {
            trip.push((i, i, c64::new(k, 0.0)));
        }
        if j != anchor {
            trip.push((j, j, c64::new(k, 0.0)));
        }
        // Hermitian entries: L[i, j] = -k conj(x), L[j, i] = -k x.
        match (i == anchor, j == anchor) {
            (false, false) => {
                if i > j {
                    trip.push((i, j, -x.conj() * k));
                } else {
                    trip.push((j, i, -x * k));
                }
            }
            (false, true) => rhs[i] += x.conj() * k,
            (true, false) => rhs[j] += x * k,
            (true, true) => unreachable!("self-loops are rejected when the graph is built"),
        }
    }
    let lap = LowerCsc::from_triplets(n - 1, trip);
    let mut llt = SparseLlt::<c64>::with_symbolic(laplacian_symbolic);
    llt.factor(&lap).map_err(|_| {
        Error::Numerical("the rotational Laplacian of the chordal initialization is not positive definite".into())
    })?;
    let mut b = faer::Mat::<c64>::from_fn(n - 1, 1, |i, _| rhs[i]);
    llt.solve_in_place(b.as_mut());
    let mut x: Vec<c64> = (0..n - 1).map(|i| b[(i, 0)]).collect();
    x.push(c64::new(1.0, 0.0));
    for z in &mut x {
        let a = z.norm();
        *z = if a > 0.0 && a.is_finite() { *z / a } else { c64::new(1.0, 0.0) };
    }
    Ok(x)
}

/// The linear relaxation of the whole problem, for graphs with landmarks (whose rotational
/// graph alone may not be connected, and whose loops may close only through landmarks):
/// relax $|x_i| = 1$ and minimize $x^H(\tilde Q + \delta I)x$ with $x_a = 1$ for the last pose
/// $a$, i.e. solve $(\tilde Q + \delta I)_{-a,-a}\,x_{-a} = -\tilde Q_{-a,a}$, then normalize each
/// entry. It is the chordal relaxation with the translation and landmark terms kept: the
/// minimization over $(\rho, x_{-a})$ of the quadratic form (P) with $x_a = 1$, solved with one
/// factorization of the augmented matrix with rotation $a$ pinned
/// ([`Augmented::factor_pinned`]); the right-hand side is $-K_{\cdot,a}$. The shift $\delta > 0$
/// keeps the system positive definite when a rotation is not determined by the data (a pose
/// that sees a single landmark).
///
/// # Errors
/// [`Error::Numerical`] when the factorization fails (data beyond double precision).
pub fn linear_rotations(data: &DataMatrix, aug: &mut Augmented, delta: f64) -> Result<Vec<c64>> {
    let n = data.n();
    if n == 1 {
        return Ok(vec![c64::new(1.0, 0.0)]);
    }
    let a = n - 1;
    let off = aug.translation_rows();
    let shift = vec![delta; n];
    aug.factor_pinned(&shift, a)
        .map_err(|_| Error::Numerical("the linear relaxation of the initialization is not positive definite".into()))?;
    // Column a of K: V[k, a] in the translation rows (V^H's row a holds conj(V[k, a])), and
    // M[i, a] = conj(M[a, i]) in the rotation rows (M is Hermitian).
    let mut rhs = CMat::zeros(off + n, 1);
    let (cols, vals) = data.coupling_adjoint().row(a);
    for (&k, &v) in cols.iter().zip(vals) {
        if k < off {
            rhs.row_mut(k)[0] -= v.conj();
        }
    }
    let (cols, vals) = data.rotation_block().row(a);
    for (&i, &v) in cols.iter().zip(vals) {
        if i != a {
            rhs.row_mut(off + i)[0] -= v.conj();
        }
    }
    aug.solve_full(&mut rhs);
    let mut x: Vec<c64> = (0..n).map(|i| rhs.get(off + i, 0)).collect();
    x[a] = c64::new(1.0, 0.0);
    for z in &mut x {
        let r = z.norm();
        *z = if r > 0.0 && r.is_finite() { *z / r } else { c64::new(1.0, 0.0) };
    }
    Ok(x)
}

/// [`chordal_rotations`] for a graph whose translational Laplacian has a different pattern from
/// the rotational one (landmarks): the reduced rotational Laplacian of the pose-to-pose edges is
/// analysed on its own (AMD). `None` when those edges do not connect the poses (poses joined only
/// through landmarks or priors): then only [`linear_rotations`] sees every pose. `nodes`: a
/// fill-reducing order of the translation nodes (the translational Laplacian's, new to old) whose
/// poses, in that order, order the rotational Laplacian; `None`: AMD.
///
/// # Errors
/// As [`chordal_rotations`].
pub fn chordal_rotations_of_edges(graph: &PoseGraph, nodes: Option<&[usize]>) -> Result<Option<Vec<c64>>> {
    let n = graph.n();
    let labels = crate::model::graph::component_labels(n, graph.edges().iter().map(|e| (e.i, e.j)));
    if labels.iter().any(|&c| c != labels[0]) {
        return Ok(None);
    }
    if n == 1 {
        return Ok(Some(vec![c64::new(1.0, 0.0)]));
    }
    let mut trip: Vec<(usize, usize, f64)> = Vec::with_capacity(n + 3 * graph.m());
    for e in graph.edges() {
        crate::model::problem::laplacian_push(&mut trip, n, e.i, e.j, 1.0);
    }
    let pattern = LowerCsc::from_triplets(n - 1, trip);
    let order = nodes.map(|fwd| crate::base::Permutation::from_fwd(fwd.iter().copied().filter(|&p| p < n - 1).collect()));
    let order = order.filter(|p| p.fwd.len() == n - 1);
    let symbolic = SparseLlt::<c64>::analyze(&pattern, order.as_ref()).map_err(Error::Numerical)?;
    chordal_rotations_with(graph, symbolic).map(Some)
}
