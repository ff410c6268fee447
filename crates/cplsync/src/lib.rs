//! # cplsync: certifiably correct planar pose-graph optimization
//!
//! An implementation of CPL-Sync (Fan, Wang, Rubenstein, Murphey): planar PGO in the complex
//! number representation, relaxed to a complex SDP, solved by the Riemannian staircase on the
//! complex oblique manifold, and certified globally optimal through $S = Q - \Lambda \succeq 0$.

pub mod error;
pub mod graph;
pub mod io;
pub mod linalg;

pub use error::{Error, Result};
pub use graph::{Edge, Pose, PoseGraph, Weights};
