//! The problem: the pose graph as given, and the data matrices built from it.
//!
//! | module | what |
//! |---|---|
//! | [`chi2`] | g2o's chi-square with the full information matrices: residuals, Jacobians, the minorant's split |
//! | [`graph`] | poses, landmarks, measurements (edges, landmark observations, priors), weights ($\kappa_e$, $\tau_e$, $\nu$), the world pose of priors, validation |
//! | [`ordering`] | fill-reducing orders (AMD, METIS nested dissection) of the pose graph |
//! | [`problem`] | the complex data matrix $\tilde Q$ (Eq. 13/16) applied implicitly, and the sparse augmented matrix whose Schur complement is $\tilde Q + \operatorname{diag}(d)$ |
//! | [`real_problem`] | SE-Sync's real $2n\times 2n$ data matrix of the same problem, and its augmented matrix |
//! | [`reduce`] | the graph's 2-core: trees pruned exactly before solving |

pub mod chi2;
pub mod graph;
pub mod ordering;
pub mod problem;
pub mod real_problem;
pub mod reduce;
