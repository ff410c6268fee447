//! Robust estimation: graphs with wrong loop closures.
//!
//! | module | what |
//! |---|---|
//! | [`residual`] | each edge's whitened residual $r_e^2$, the $\chi^2_3$ inlier threshold |

pub mod residual;
