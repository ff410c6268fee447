//! The pinned certificate: a lower bound on $f^*$ from rotations $\hat x$ through a factorization
//! that does not see the global rotation, for graphs where the plain test of
//! [`crate::relaxation::verify`] fails by round-off (long loops).
//!
//! # Why the plain test fails on long loops
//! At the optimum, $S = \tilde Q - \Lambda$ has the null vector $\hat x$ (Lemma 1): the global
//! rotation. In the augmented matrix $K(d)$ that direction moves every translation by
//! $\mathrm i\rho_k$, as far as the pose is from the anchored one, so the pivots that decide
//! $S + \sigma I \succ 0$ are differences of terms of size $\tau_e\ell$ along a loop of $\ell$
//! poses: their round-off, about $\varepsilon\tau\ell$, exceeds the certificate's tolerance
//! $\eta = \epsilon_{\text{floor}} s$ on loops of $10^4$ poses and more, although $S + \eta I$ is
//! positive definite.
//!
//! # The bound
//! Pin one rotation $a$: a successful Cholesky factorization of $K(d)$ with the rotation $a$
//! removed ([`Augmented::factor_pinned`]), $d = \sigma\mathbf 1 - \operatorname{diag}\Lambda$,
//! proves $S_{-a} + \sigma I \succ 0$ for the principal submatrix without row and column $a$, and
//! no long lever arm is left in it. Let $v = \hat x$ ($|v_i| = 1$), $r = Sv$ with
//! $\Lambda = \Re\operatorname{ddiag}(\tilde Qvv^H)$ (so that $r$ is the first-order residual of
//! Lemma 1, $v^HSv = 0$ and $\operatorname{tr}\Lambda = v^H\tilde Qv$). Every $u$ splits as
//! $u = cv + w$ with $c = u_a/v_a$ and $w_a = 0$, and
//! $$u^HSu = |c|^2 v^HSv + 2\Re(\bar c\, r^Hw) + w^HS_{-a}w.$$
//! For a feasible $X = YY^H$ of (SDP) (rows $\|y_i\| = 1$), summing over the columns of $Y$:
//! $\sum|c|^2 = \|y_a\|^2 = 1$; $\sum\|w\|^2 = \sum_i\|y_i - (v_i/v_a)y_a\|^2 \le 4(n-1)$; and the
//! cross terms sum to $2\Re(r^Hz)$ with $z_i = X_{ia} - v_i/v_a$, $\|z\| \le 2\sqrt{n-1}$. Hence
//! $$\operatorname{tr}(\tilde QX) = \operatorname{tr}(SX) + \operatorname{tr}\Lambda
//!   \ \ge\ v^H\tilde Qv - 4(n-1)\sigma - 4\sqrt{n-1}\,\|r\|$$
//! for every feasible $X$: a lower bound on $f_{\text{SDP}} \le f^*$ that needs only the
//! rotations, a factorization at a shift of the size of $\eta$, and the stationarity residual.
//! At an exact optimum ($r = 0$) it is within $4n\sigma$ of $f^*$, four times the plain test's
//! $n\eta$.

use crate::base::{c64, HaltCheck};
use crate::linalg::CMat;
use crate::model::problem::{Augmented, DataMatrix};

/// The outcome of the pinned certificate of rotations $\hat x$ (module documentation).
#[derive(Clone, Debug, serde::Serialize)]
pub struct PinnedCertificate {
    /// Whether a factorization succeeded (else `dual_bound` is $-\infty$).
    pub proven: bool,
    /// The smallest shift $\sigma$ tried at which $S_{-a} + \sigma I \succ 0$ was proven.
    pub shift: f64,
    /// The pinned rotation $a$.
    pub pinned: usize,
    /// $\|r\| = \|S\hat x\|$, the first-order residual (Lemma 1).
    pub residual: f64,
    /// $\hat x^H\tilde Q\hat x$, from the edge residuals.
    pub objective: f64,
    /// $\hat x^H\tilde Q\hat x - 4(n-1)\sigma - 4\sqrt{n-1}\,\|r\|$: a lower bound on $f^*$.
    pub dual_bound: f64,
    /// Numeric factorizations performed.
    pub factorizations: usize,
}

/// The pinned certificate of the rotations `x` at shift `eta`, raised tenfold after each
/// failed factorization, at most `attempts` factorizations in all, pinning the rotation of the
/// last pose (the anchored one). `aug` is refactored (its previous factorization is lost).
pub fn certify_pinned(q: &DataMatrix, aug: &mut Augmented, x: &[c64], eta: f64, attempts: usize, halt: &HaltCheck) -> PinnedCertificate {
    let n = q.n();
    let y = CMat::from_column(x.to_vec());
    let mut qx = CMat::zeros(n, 1);
    let objective = q.evaluate(&y, &mut qx);
    let lambda: Vec<f64> = (0..n).map(|i| (x[i].conj() * qx.get(i, 0)).re).collect();
    let residual = (0..n).map(|i| (qx.get(i, 0) - x[i] * lambda[i]).norm_sqr()).sum::<f64>().sqrt();
    let pinned = n - 1;
    let mut sigma = eta;
    let mut factorizations = 0;
    let mut proven = false;
    while halt.poll().is_none() {
        factorizations += 1;
        let shift: Vec<f64> = lambda.iter().map(|l| sigma - l).collect();
        if aug.factor_pinned(&shift, pinned).is_ok() {
            proven = true;
            break;
        }
        if factorizations >= attempts {
            break;
        }
        sigma *= 10.0;
    }
    let m = (n - 1) as f64;
    let dual_bound = if proven { objective - 4.0 * m * sigma - 4.0 * m.sqrt() * residual } else { f64::NEG_INFINITY };
    PinnedCertificate { proven, shift: sigma, pinned, residual, objective, dual_bound, factorizations }
}
