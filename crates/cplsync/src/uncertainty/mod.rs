//! Marginal covariances of the optimum (the Laplace approximation of the model we solve).
//!
//! The model's negative log-likelihood is $f/2$ (README, *Conventions*: Langevin rotation noise
//! and Gaussian translation noise with the weights $\kappa_e, \tau_e, \nu$), so its observed
//! information at the poses is $\Lambda = \tfrac12\nabla^2 f$ ([`information`], body-frame
//! coordinates, the gauge pose held fixed) and the covariance of all unknowns is
//! $\Sigma = \Lambda^{-1}$. The marginal of one pose is the $3\times3$ diagonal block of $\Sigma$
//! on its unknowns $(a, b, \alpha)$ (metres, metres, radians, in the pose's own frame, as g2o and
//! GTSAM report them); a landmark's is the $2\times2$ block on its world-frame $(c, d)$. The
//! blocks come from one sparse Cholesky factorization of $\Lambda$ and selected inversion
//! ([`crate::linalg::selinv`]), never a dense inverse.
//!
//! What the numbers mean: the covariances are relative to the gauge pose (whose covariance is
//! zero), except in the world frame of a graph with priors, where every pose moves. For the
//! rotation part, note the convention: with $\kappa_e = 2I_{33}$, the model's small-angle
//! rotation variance of a measurement is $1/(2I_{33})$, half the $1/I_{33}$ that a Gaussian
//! with the file's information would give; the translation part equals the file's when its
//! $2\times2$ information is isotropic. They are the covariances of the model that is
//! certified, evaluated at the poses given (meaningful at the optimum: at other poses
//! $\Lambda$ need not be positive definite).

pub mod information;

use crate::error::{Error, Result};
use crate::base::Permutation;
use crate::linalg::selinv::SelectedInverse;
use crate::model::ordering::{nested_dissection, NESTED_DISSECTION_MIN_POSES};
use crate::model::graph::{Pose, PoseGraph};
use crate::relaxation::rounding::{complex_unknowns, gauge_pose};
use information::{information_matrix, Unknowns};

/// Marginal covariances of every pose and landmark ([module docs](self)).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Covariances {
    /// Pose ids, aligned with `poses`.
    pub ids: Vec<u64>,
    /// Each pose's covariance of $(a, b, \alpha)$ in its own frame, row-major $3\times3$
    /// (zero for the gauge pose).
    pub poses: Vec<[[f64; 3]; 3]>,
    /// Landmark ids, aligned with `landmarks`.
    pub landmark_ids: Vec<u64>,
    /// Each landmark's covariance of its world-frame position, $2\times2$.
    pub landmarks: Vec<[[f64; 2]; 2]>,
    /// The pose held fixed (its id); `None` in the world frame of a graph with priors.
    pub gauge: Option<u64>,
    /// Nonzeros of the Cholesky factor of $\Lambda$ (the selected entries of $\Sigma$).
    pub factor_nnz: usize,
}

impl Covariances {
    /// The covariance of pose `id` (body frame), if the graph has that pose.
    pub fn pose(&self, id: u64) -> Option<[[f64; 3]; 3]> {
        self.ids.iter().position(|&i| i == id).map(|k| self.poses[k])
    }

    /// The covariance of landmark `id`, if the graph has that landmark.
    pub fn landmark(&self, id: u64) -> Option<[[f64; 2]; 2]> {
        self.landmark_ids.iter().position(|&i| i == id).map(|k| self.landmarks[k])
    }
}

/// A body-frame pose covariance expressed in the world frame: with $R$ the pose's rotation
/// and $T = \operatorname{diag}(R, 1)$, $T\Sigma T^{\mathsf T}$ (the position part is the covariance of
/// the world-frame position, to first order).
pub fn to_world_frame(pose: &Pose, body: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let (s, c) = pose.theta.sin_cos();
    let t = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
    let mut out = [[0.0; 3]; 3];
    for (a, row) in out.iter_mut().enumerate() {
        for (b, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|p| (0..3).map(|q| t[a][p] * body[p][q] * t[b][q]).sum::<f64>()).sum();
        }
    }
    out
}

/// The marginal covariances of `poses` (and `landmarks`, by internal landmark index) of
/// `graph` ([module docs](self)): normally a solution's poses and landmarks.
///
/// # Errors
/// [`Error::InvalidGraph`] for a graph that cannot be solved ([`PoseGraph::validate`]: empty,
/// disconnected, ...); [`Error::InvalidOptions`] when the numbers of poses or landmarks do not
/// match the graph; [`Error::Numerical`] when $\Lambda$ is not positive definite at these poses (they are not
/// a strict local minimum of the model, e.g. not the optimum, or a pose is not pinned down by
/// its measurements).
pub fn covariances(graph: &PoseGraph, poses: &[Pose], landmarks: &[(f64, f64)]) -> Result<Covariances> {
    graph.validate()?;
    if poses.len() != graph.n() || landmarks.len() != graph.landmark_count() {
        return Err(Error::InvalidOptions(format!(
            "covariances: {} poses and {} landmarks given for a graph of {} poses and {} landmarks",
            poses.len(),
            landmarks.len(),
            graph.n(),
            graph.landmark_count()
        )));
    }
    let extended = graph.with_world();
    let (rho, x) = complex_unknowns(&extended, poses, landmarks);
    let gauge = gauge_pose(&extended);
    let unknowns = Unknowns::new(&extended, gauge);
    let lambda = information_matrix(&extended, &rho, &x, &unknowns);
    let order = unknowns_order(&extended, &unknowns);
    let sigma = SelectedInverse::of(&lambda, order.as_ref()).map_err(|_| {
        Error::Numerical(
            "covariances: the information matrix at these poses is not positive definite: they \
             are not a strict local minimum of the model (not the optimum, or a pose or landmark \
             that its measurements do not determine, e.g. a pose whose heading only one landmark \
             observation constrains, so that its covariance is unbounded)"
                .into(),
        )
    })?;
    let block = |first: usize, k: usize| -> Vec<f64> {
        let idx: Vec<usize> = (first..first + k).collect();
        sigma.block(&idx).expect("a pose's or landmark's block of Lambda is dense, so on the factor's pattern")
    };
    let pose_cov = (0..graph.n())
        .map(|p| match unknowns.pose[p] {
            Some(v) => {
                let b = block(v, 3);
                [[b[0], b[1], b[2]], [b[3], b[4], b[5]], [b[6], b[7], b[8]]]
            }
            None => [[0.0; 3]; 3],
        })
        .collect();
    let landmark_cov = unknowns
        .landmark
        .iter()
        .map(|&v| {
            let b = block(v, 2);
            [[b[0], b[1]], [b[2], b[3]]]
        })
        .collect();
    Ok(Covariances {
        ids: graph.ids().to_vec(),
        poses: pose_cov,
        landmark_ids: graph.landmark_ids().to_vec(),
        landmarks: landmark_cov,
        gauge: extended.world().is_none().then(|| graph.ids()[gauge]),
        factor_nnz: sigma.nnz(),
    })
}

/// The elimination order of the unknowns: on large graphs (at least
/// [`NESTED_DISSECTION_MIN_POSES`] translation nodes) the nested dissection of the translation
/// nodes that the solver's factorizations use, each node's unknowns together; else `None`
/// (faer's AMD, which finds the nodes' blocks as supervariables).
fn unknowns_order(graph: &PoseGraph, unknowns: &Unknowns) -> Option<Permutation> {
    if graph.translation_nodes() < NESTED_DISSECTION_MIN_POSES {
        return None;
    }
    let nodes = nested_dissection(graph)?;
    let n = graph.n();
    let mut fwd = Vec::with_capacity(unknowns.count);
    for node in nodes {
        let (first, k) = if node < n { (unknowns.pose[node], 3) } else { (Some(unknowns.landmark[node - n]), 2) };
        if let Some(v) = first {
            fwd.extend(v..v + k);
        }
    }
    (fwd.len() == unknowns.count).then(|| Permutation::from_fwd(fwd))
}

/// Writes `cov` as tab-separated text: a header line, one row per pose
/// `pose ID xx xy xtheta yy ytheta thetatheta` (the upper triangle of its body-frame
/// covariance) and one per landmark `landmark ID xx xy yy` with the three theta columns empty
/// (full precision: the numbers read back exactly).
///
/// # Errors
/// [`Error::Io`] when writing fails.
pub fn write_tsv<W: std::io::Write>(cov: &Covariances, mut out: W) -> Result<()> {
    rows(cov, &mut out)
        .and_then(|()| out.flush())
        .map_err(|source| Error::Io { path: crate::io::write::OUTPUT_NAME.into(), source })
}

fn rows(cov: &Covariances, out: &mut impl std::io::Write) -> std::io::Result<()> {
    use crate::io::write::Exact;
    writeln!(out, "kind\tid\txx\txy\txtheta\tyy\tytheta\tthetatheta")?;
    for (id, c) in cov.ids.iter().zip(&cov.poses) {
        writeln!(
            out,
            "pose\t{id}\t{}\t{}\t{}\t{}\t{}\t{}",
            Exact(c[0][0]),
            Exact(c[0][1]),
            Exact(c[0][2]),
            Exact(c[1][1]),
            Exact(c[1][2]),
            Exact(c[2][2])
        )?;
    }
    for (id, c) in cov.landmark_ids.iter().zip(&cov.landmarks) {
        writeln!(out, "landmark\t{id}\t{}\t{}\t\t{}\t\t", Exact(c[0][0]), Exact(c[0][1]), Exact(c[1][1]))?;
    }
    Ok(())
}
