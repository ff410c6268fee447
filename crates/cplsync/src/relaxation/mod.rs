//! The relaxation and its solution: the staircase of Algorithm 1 from the chordal start, the
//! certificate of Lemmas 1-3, and the rounding of Algorithm 2.
//!
//! | module | what |
//! |---|---|
//! | [`sdp`] | the [`Relaxation`]s (complex, CPL-Sync's; real, SE-Sync's) as one [`Sdp`] trait |
//! | [`chordal`] | chordal initialization of the rotations |
//! | [`manifold`] | $\mathrm{OB}(r, n)$ and $\mathrm{St}(2, r)^n$, with their axioms as reusable checks |
//! | [`cost`] | $F(Y) = \operatorname{tr}(\tilde QYY^H)$: gradient, Hessian, preconditioners |
//! | [`tangent`] | the rank-1 preconditioner in tangent coordinates |
//! | [`factors`] | the factorizations of the augmented matrix shared by preconditioner and certificate |
//! | [`optimizer`] | Riemannian trust regions with truncated CG |
//! | [`staircase`] | Algorithm 1, with saddle escapes |
//! | [`verify`] | Lemmas 1-3: the Cholesky certificate and $\lambda_{\min}(S)$ |
//! | [`pinned`] | the certificate of rotations with one rotation pinned, for long loops |
//! | [`rounding`] | Algorithm 2, translations (Eq. 12), gauge, the objective |

pub mod chordal;
pub mod cost;
pub mod factors;
pub mod manifold;
pub mod optimizer;
pub mod pinned;
pub mod rounding;
pub mod sdp;
pub mod staircase;
pub mod tangent;
pub mod verify;

pub use sdp::{ComplexSdp, RealSdp, Relaxation, Sdp};
