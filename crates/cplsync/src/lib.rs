//! # cplsync: certifiably correct planar pose-graph optimization
//!
//! An implementation of CPL-Sync (Fan, Wang, Rubenstein, Murphey): planar PGO in the complex
//! number representation, relaxed to a complex SDP, solved by the Riemannian staircase on the
//! complex oblique manifold, and certified globally optimal through $S = Q - \Lambda \succeq 0$.
//!
//! The modules follow the algorithm:
//! [`io`] (g2o / TORO) → [`graph`] (poses, measurements, weights) → [`problem`] (the data
//! matrix $\tilde Q$, Eq. 13/16) → [`init`] (chordal initialization) → [`manifold`]
//! ($\mathrm{OB}(r,n)$) + [`cost`] → [`optimizer`] (Riemannian trust regions) → [`staircase`]
//! (Algorithm 1) → [`verify`] (Lemmas 1-3) → [`rounding`] (Algorithm 2, Eq. 12) → [`solver`]
//! (Algorithm 3, options, report).
//!
//! The same planar problem can also be solved through SE-Sync's real relaxation
//! ([`Relaxation::Matrix`]): [`real_problem`] (the $2n\times 2n$ real data matrix) and
//! $\mathrm{St}(2, r)^n$ ([`manifold::stiefel`]) plug into the same optimizer, staircase and
//! verification through the traits [`manifold::Manifold`], [`relaxation::Sdp`] and
//! [`verify::ShiftedSchur`].

pub mod certify;
pub mod cost;
pub mod error;
pub mod factors;
pub mod graph;
pub mod init;
pub mod io;
pub mod linalg;
pub mod manifold;
pub mod optimizer;
pub mod ordering;
pub mod problem;
pub mod real_problem;
pub mod relaxation;
pub mod rounding;
pub mod simulate;
pub mod solver;
pub mod staircase;
pub mod summary;
pub mod tangent;
pub mod verify;

pub use certify::{certify, CertifyReport};
pub use error::{Error, Result};
pub use graph::{Edge, Pose, PoseGraph, Weights};
pub use solver::{solve, Options, Rank1Preconditioner, Relaxation, Report, Solution, Timings};
