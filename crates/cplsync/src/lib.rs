//! # cplsync: certifiably correct planar pose-graph optimization
//!
//! An implementation of CPL-Sync (Fan, Wang, Rubenstein, Murphey): planar PGO in the complex
//! number representation, relaxed to a complex SDP, solved by the Riemannian staircase on the
//! complex oblique manifold, and certified globally optimal through $S = Q - \Lambda \succeq 0$.
//!
//! The folders follow the algorithm's stages, each depending only on those above it:
//!
//! | stage | what |
//! |---|---|
//! | [`base`] | complex scalars, permutations |
//! | [`linalg`] | row-major blocks, sparse products, Cholesky factors and triangular solves |
//! | [`model`] | the pose graph ([`model::graph`]), orderings, the data matrix $\tilde Q$ (Eq. 13/16) |
//! | [`io`] | g2o / TORO reading and writing |
//! | [`relaxation`] | chordal start, manifolds, cost, trust regions, the staircase (Algorithm 1), the certificate (Lemmas 1-3), rounding (Algorithm 2, Eq. 12) |
//! | [`robust`] | wrong loop closures: the truncated-least-squares cost, whitened residuals, GNC weights and schedule |
//! | [`solver`] | Algorithm 3 end to end: [`Options`], [`solve`], [`Report`] |
//! | [`objective`] | which objective: the papers' model, or the file's chi-square with a certified gap, or truncated least squares by GNC with certified steps ([`solve`] dispatches) |
//! | [`mod@certify`] | certificates for poses computed elsewhere |
//! | [`simulate`] | synthetic graphs (the paper's City), wrong loop closures added to a graph ([`simulate::outliers`]) |
//! | [`uncertainty`] | marginal covariances of the optimum: the information matrix $\tfrac12\nabla^2 f$ in body-frame coordinates, selected inversion of its Cholesky factor |
//! | [`incremental`] | online use: a growing graph re-solved from the current estimate (warm start, cold fallback), certified at every update |
//! | [`eval`] | an estimate against a reference: ATE, RPE, precision and recall of outlier detection |
//!
//! The same planar problem can also be solved through SE-Sync's real relaxation
//! ([`Relaxation::Matrix`]): [`model::real_problem`] (the $2n\times 2n$ real data matrix) and
//! $\mathrm{St}(2, r)^n$ ([`relaxation::manifold::stiefel`]) plug into the same optimizer,
//! staircase and verification through the traits [`relaxation::manifold::Manifold`],
//! [`relaxation::Sdp`] and [`relaxation::verify::ShiftedSchur`].

pub mod base;
pub mod certify;
pub mod error;
pub mod eval;
pub mod incremental;
pub mod io;
pub mod linalg;
pub mod model;
pub mod objective;
pub mod relaxation;
pub mod robust;
pub mod simulate;
pub mod solver;
pub mod summary;
pub mod uncertainty;

pub use certify::{best_landmarks, certify, certify_with_landmarks, objective_of, CertifyReport};
pub use error::{Error, Result};
pub use model::graph::{Edge, LandmarkIds, Observation, Pose, PoseGraph, PosePrior, PositionPrior, Target, Weights};
pub use model::ordering::OrderingChoice;
pub use relaxation::Relaxation;
pub use objective::{certify_chi2, solve};
pub use model::chi2::Chi2Gap;
pub use robust::{KnownInliers, Robust, RobustReport, TlsOptions};
pub use uncertainty::{covariances, Covariances};
pub use incremental::{Incremental, IncrementalOptions, Update};
pub use solver::{Objective, Options, Rank1Preconditioner, Report, Solution, Start, Timings};
