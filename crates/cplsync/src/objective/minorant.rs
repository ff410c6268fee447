//! Isotropic minorants of the chi-square: per-edge weights $(a_e, b_e)$ with
//! $I_e \succeq \operatorname{diag}(a_e, a_e, b_e)$.
//!
//! Write $I = \begin{pmatrix} I_{xy} & c \\ c^\top & I_{33}\end{pmatrix}$. The feasible set
//! $F = \{(a, b) : I - \operatorname{diag}(a, a, b) \succeq 0\}$ is convex (a linear matrix
//! inequality). By the Schur complement, for $b < I_{33}$ its frontier is
//! $$a(b) = \lambda_{\min}\Big(I_{xy} - \frac{cc^\top}{I_{33} - b}\Big),$$
//! a concave, non-increasing function of $b$; when $c = 0$ the frontier is the single corner
//! $(\lambda_{\min}(I_{xy}), I_{33})$, which dominates every other feasible point, and for isotropic
//! information $\operatorname{diag}(t, t, w)$ that corner is $(t, w)$: the minorant is then exact
//! up to $4\sin^2(\phi/2)$ against $\phi^2$.
//!
//! Two rules pick a point of the frontier:
//! - [`MinorantRule::Scaled`]: the largest multiple $s\,(\lambda_{\min}(I_{xy}), I_{33})$ in $F$
//!   (the corner when $c = 0$): needs nothing but $I$.
//! - [`MinorantRule::Adapted`]: the point maximizing $a\,u + b\,v$ for residuals
//!   $u = \|e_t\|^2$, $v = 4\sin^2(e_\theta/2)$ of given poses, i.e. the minorant closest to
//!   $\chi^2$ at those poses. The minorant's optimum $f_m^*(a, b) = \min_p \sum_e a_e u_e(p) + b_e v_e(p)$
//!   is a minimum of linear functions of the weights, hence concave in them, with the residuals
//!   at its minimizer as a supergradient; residuals near that minimizer (the refined poses) make
//!   this rule a step of supergradient ascent on the bound.
//!
//! Every weight is finally shrunk by [`SAFETY`] and checked: the LDL pivots of
//! $I - \operatorname{diag}(a, a, b)$ must be non-negative in floating point.

use crate::error::Result;
use crate::model::graph::{Edge, PoseGraph};

pub use crate::model::chi2::MinorantRule;

/// Relative shrinking of every weight, so that $I \succeq \operatorname{diag}(a, a, b)$ holds
/// despite the rounding of the computation.
pub const SAFETY: f64 = 1e-10;

/// No weight of [`MinorantRule::Adapted`] goes below this fraction of the scaled rule's (the
/// minorant graph keeps every measurement's translation and rotation).
pub const MIN_FRACTION: f64 = 0.5;

/// The blocks of an information matrix: $I_{xy}$ (upper triangle `[I11, I12, I22]`), $c$, $I_{33}$.
struct Blocks {
    xy: [f64; 3],
    c: [f64; 2],
    w: f64,
}

impl Blocks {
    fn of(edge: &Edge) -> Blocks {
        let [a, b, c, d, e, f] = edge.information;
        Blocks { xy: [a, b, d], c: [c, e], w: f }
    }

    fn coupled(&self) -> bool {
        self.c != [0.0, 0.0]
    }

    /// Whether $I - \operatorname{diag}(a, a, b) \succeq 0$ in floating point (LDL pivots).
    fn dominates(&self, a: f64, b: f64) -> bool {
        let [p, q, r] = self.xy;
        positive_semidefinite([[p - a, q, self.c[0]], [q, r - a, self.c[1]], [self.c[0], self.c[1], self.w - b]])
    }
}

/// Whether a symmetric $3\times3$ matrix is positive semidefinite, by symmetric Gaussian
/// elimination in floating point: every pivot non-negative, and a zero pivot's column zero.
pub(crate) fn positive_semidefinite(mut m: [[f64; 3]; 3]) -> bool {
    for k in 0..3 {
        let pivot = m[k][k];
        if !(pivot >= 0.0) {
            return false;
        }
        if pivot == 0.0 {
            if (k + 1..3).any(|r| m[r][k] != 0.0) {
                return false;
            }
            continue;
        }
        for r in k + 1..3 {
            for c in k + 1..3 {
                m[r][c] -= m[r][k] * m[k][c] / pivot;
            }
        }
    }
    true
}

/// $\lambda_{\min}$ of $\begin{pmatrix} p & q \\ q & r\end{pmatrix}$, computed without cancellation.
fn min_eigenvalue_2x2(p: f64, q: f64, r: f64) -> f64 {
    let m = 0.5 * (p + r);
    let h = (0.5 * (p - r)).hypot(q);
    if m > 0.0 {
        // lambda_min = det / lambda_max.
        let det = p * r - q * q;
        det / (m + h)
    } else {
        m - h
    }
}

/// The weights $(a, b)$ of [`MinorantRule::Scaled`] for one edge: with
/// $D_0 = \operatorname{diag}(\lambda_{\min}(I_{xy}), \lambda_{\min}(I_{xy}), I_{33})$, the largest
/// $s \le 1$ with $I \succeq sD_0$ is $\min(1, \lambda_{\min}(D_0^{-1/2}ID_0^{-1/2}))$ (closed form).
pub fn scaled_weights(edge: &Edge) -> (f64, f64) {
    let blocks = Blocks::of(edge);
    let a_xy = min_eigenvalue_2x2(blocks.xy[0], blocks.xy[1], blocks.xy[2]).max(0.0);
    if !blocks.coupled() {
        return safe(&blocks, a_xy, blocks.w);
    }
    let (ra, rw) = (1.0 / a_xy.sqrt(), 1.0 / blocks.w.sqrt());
    let m = [
        [blocks.xy[0] * ra * ra, blocks.xy[1] * ra * ra, blocks.c[0] * ra * rw],
        [blocks.xy[1] * ra * ra, blocks.xy[2] * ra * ra, blocks.c[1] * ra * rw],
        [blocks.c[0] * ra * rw, blocks.c[1] * ra * rw, 1.0],
    ];
    let s = min_eigenvalue_3x3(m).clamp(0.0, 1.0);
    safe(&blocks, s * a_xy, s * blocks.w)
}

/// $\lambda_{\min}$ of a symmetric $3\times3$ matrix (the trigonometric solution of the
/// characteristic cubic; absolute accuracy about $\varepsilon\|M\|$, which [`safe`] absorbs).
fn min_eigenvalue_3x3(m: [[f64; 3]; 3]) -> f64 {
    let p1 = m[0][1] * m[0][1] + m[0][2] * m[0][2] + m[1][2] * m[1][2];
    let q = (m[0][0] + m[1][1] + m[2][2]) / 3.0;
    let p2 = (m[0][0] - q).powi(2) + (m[1][1] - q).powi(2) + (m[2][2] - q).powi(2) + 2.0 * p1;
    if p2 == 0.0 {
        return q;
    }
    let p = (p2 / 6.0).sqrt();
    let b = |i: usize, j: usize| (m[i][j] - if i == j { q } else { 0.0 }) / p;
    let det = b(0, 0) * (b(1, 1) * b(2, 2) - b(1, 2) * b(2, 1)) - b(0, 1) * (b(1, 0) * b(2, 2) - b(1, 2) * b(2, 0))
        + b(0, 2) * (b(1, 0) * b(2, 1) - b(1, 1) * b(2, 0));
    let phi = (0.5 * det).clamp(-1.0, 1.0).acos() / 3.0;
    q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos()
}

/// The weights $(a, b)$ of [`MinorantRule::Adapted`] for one edge with residuals
/// $u = \|e_t\|^2$ and $v = 4\sin^2(e_\theta/2)$: the maximizer of $a u + b v$ over the frontier,
/// with neither weight below [`MIN_FRACTION`] of the scaled rule's.
pub fn adapted_weights(edge: &Edge, u: f64, v: f64) -> (f64, f64) {
    adapted_weights_with_floor(edge, u, v, MIN_FRACTION)
}

/// [`adapted_weights`] with neither weight below `floor` times the scaled rule's.
pub fn adapted_weights_with_floor(edge: &Edge, u: f64, v: f64, floor: f64) -> (f64, f64) {
    let blocks = Blocks::of(edge);
    let (a_s, b_s) = scaled_weights(edge);
    if !blocks.coupled() || !(u >= 0.0 && v >= 0.0) || u + v == 0.0 {
        return (a_s, b_s);
    }
    // In the eigenbasis of I_xy (eigenvalues l1 <= l2, c's components squared k1, k2), the
    // frontier is b(a) = I33 - k1/(l1 - a) - k2/(l2 - a) for a < l1 (the Schur complement), and
    // g(a) = a u + b(a) v is concave with g'(a) = u - v s(a), s(a) = k1/(l1 - a)^2 + k2/(l2 - a)^2
    // increasing: the optimum is the root of s(a) = u/v, clamped to the floors a >= floor a_s
    // and b(a) >= floor b_s. Both roots by safeguarded Newton (each residual is nearly linear
    // near the pole l1: one or two steps).
    let [p, q, r] = blocks.xy;
    let l1 = min_eigenvalue_2x2(p, q, r);
    let l2 = p + r - l1;
    // The eigenvector of l1: the larger of the two candidate columns of I_xy - l2 I.
    let (e1, e2) = if (p - l2).abs() >= (r - l2).abs() { (p - l2, q) } else { (q, r - l2) };
    let norm = e1.hypot(e2);
    let (q1, q2) = if norm > 0.0 { (e1 / norm, e2 / norm) } else { (1.0, 0.0) };
    let [c1, c2] = blocks.c;
    let k1 = (q1 * c1 + q2 * c2).powi(2);
    let k2 = (-q2 * c1 + q1 * c2).powi(2);
    let b_of = |a: f64| blocks.w - k1 / (l1 - a) - k2 / (l2 - a);
    let a_lo = floor * a_s;
    let top = l1 - 1e-12 * l1.abs();
    // a_hi: b(a_hi) = floor b_s (b decreases in a).
    let b_floor = floor * b_s;
    let a_hi = decreasing_root(|a| (b_of(a) - b_floor, -k1 / (l1 - a).powi(2) - k2 / (l2 - a).powi(2)), a_lo, top);
    let a = if v == 0.0 {
        a_hi
    } else if u == 0.0 {
        a_lo
    } else {
        // psi(a) = s(a)^(-1/2) - sqrt(v/u), decreasing.
        let target = (v / u).sqrt();
        decreasing_root(
            |a| {
                let (d1, d2) = (l1 - a, l2 - a);
                let s = k1 / (d1 * d1) + k2 / (d2 * d2);
                let ds = 2.0 * k1 / (d1 * d1 * d1) + 2.0 * k2 / (d2 * d2 * d2);
                (1.0 / s.sqrt() - target, -0.5 * ds / (s * s.sqrt()))
            },
            a_lo,
            a_hi,
        )
    };
    let (a, b) = (a, b_of(a).max(b_floor));
    // Keep the better of this and the scaled point at these residuals (round-off guard).
    let (a, b) = safe(&blocks, a, b);
    if a * u + b * v >= a_s * u + b_s * v { (a, b) } else { (a_s, b_s) }
}

/// The root of a decreasing function given with its derivative, `f(x) -> (value, slope)`, in
/// `[lo, hi]` by Newton steps kept inside the bracket (bisection otherwise); `lo` if the
/// function is not positive there, `hi` if it is not negative there.
fn decreasing_root(f: impl Fn(f64) -> (f64, f64), mut lo: f64, mut hi: f64) -> f64 {
    if f(lo).0 <= 0.0 {
        return lo;
    }
    if f(hi).0 >= 0.0 {
        return hi;
    }
    let mut x = 0.5 * (lo + hi);
    for _ in 0..100 {
        let (fx, dfx) = f(x);
        if fx == 0.0 {
            return x;
        }
        if fx > 0.0 {
            lo = x;
        } else {
            hi = x;
        }
        let newton = x - fx / dfx;
        let next = if dfx < 0.0 && newton > lo && newton < hi { newton } else { 0.5 * (lo + hi) };
        if (next - x).abs() <= 1e-14 * x.abs().max(f64::MIN_POSITIVE) || hi - lo <= 1e-15 * hi.abs() {
            return next;
        }
        x = next;
    }
    x
}

/// `(a, b)` shrunk by [`SAFETY`] and halved towards 0 until $I$ dominates them in floating point.
fn safe(blocks: &Blocks, a: f64, b: f64) -> (f64, f64) {
    let (mut a, mut b) = (a * (1.0 - SAFETY), b * (1.0 - SAFETY));
    let mut shrink = SAFETY;
    while !blocks.dominates(a, b) {
        shrink *= 10.0;
        a *= 1.0 - shrink.min(0.5);
        b *= 1.0 - shrink.min(0.5);
    }
    (a, b)
}

/// The minorant's weights for every edge of `graph`.
pub fn weights(graph: &PoseGraph, rule: MinorantRule, residuals: Option<&[(f64, f64)]>) -> Vec<(f64, f64)> {
    match (rule, residuals) {
        (MinorantRule::Adapted, Some(r)) => {
            graph.edges().iter().zip(r).map(|(e, &(u, v))| adapted_weights(e, u, v)).collect()
        }
        _ => graph.edges().iter().map(scaled_weights).collect(),
    }
}

/// The minorant's residuals $(\|e_t\|^2, 4\sin^2(e_\theta/2))$ of every edge at `poses`.
pub fn residuals(graph: &PoseGraph, poses: &[crate::model::graph::Pose]) -> Vec<(f64, f64)> {
    graph
        .edges()
        .iter()
        .map(|e| {
            let r = crate::model::chi2::residual(e, &poses[e.i], &poses[e.j]);
            (r[0] * r[0] + r[1] * r[1], 4.0 * (0.5 * r[2]).sin().powi(2))
        })
        .collect()
}

/// The isotropic graph of the minorant: `graph`'s poses (ids, initial estimates, fixed pose)
/// and measurements, with $\tau_e = a_e$ and $\kappa_e = b_e$ (the papers' cost with these
/// weights is $\sum_e b_e|x_i\tilde x_{ij} - x_j|^2 + a_e|\rho_j - \rho_i - x_i\tilde\rho_{ij}|^2$).
pub fn minorant_graph(graph: &PoseGraph, weights: &[(f64, f64)]) -> Result<PoseGraph> {
    let kappa_tau: Vec<(f64, f64)> = weights.iter().map(|&(a, b)| (b, a)).collect();
    graph.reweighted(&kappa_tau)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn edge(info: [f64; 6]) -> Edge {
        Edge { i: 0, j: 1, dx: 1.0, dy: 0.0, dtheta: 0.0, information: info, kappa: 1.0, tau: 1.0 }
    }

    #[test]
    fn isotropic_information_gives_its_own_weights() {
        let (a, b) = scaled_weights(&edge([50.0, 0.0, 0.0, 50.0, 0.0, 100.0]));
        assert!((a / 50.0 - 1.0).abs() <= 1e-9 && (b / 100.0 - 1.0).abs() <= 1e-9, "{a} {b}");
    }

    #[test]
    fn uncoupled_anisotropic_information_gives_the_corner() {
        // I_xy = [[3, 1], [1, 3]]: eigenvalues 2 and 4.
        let (a, b) = scaled_weights(&edge([3.0, 1.0, 0.0, 3.0, 0.0, 7.0]));
        assert!((a / 2.0 - 1.0).abs() <= 1e-9 && (b / 7.0 - 1.0).abs() <= 1e-9, "{a} {b}");
        // The adapted rule cannot beat the corner.
        assert_eq!(adapted_weights(&edge([3.0, 1.0, 0.0, 3.0, 0.0, 7.0]), 1.0, 0.5), (a, b));
    }

    #[test]
    fn adapted_weights_maximize_the_minorant_at_the_residuals() {
        // Against a brute-force search of the frontier a(b) = lambda_min(I_xy - cc^T/(I33 - b)).
        let infos = [[115.0, -9.8, -7.0, 347.0, 185.0, 224.0], [578.0, -38.7, 1294.3, 812.3, 446.1, 1464942.2], [4.0, 1.0, 1.5, 3.0, -0.8, 2.0]];
        for info in infos {
            let e = edge(info);
            let (a_s, b_s) = scaled_weights(&e);
            for (u, v) in [(1.0, 1.0), (1.0, 0.01), (0.01, 1.0), (0.3, 2.0)] {
                let (a, b) = adapted_weights(&e, u, v);
                let [p, q, r, c1, c2, w] = [info[0], info[1], info[3], info[2], info[4], info[5]];
                let mut best = f64::NEG_INFINITY;
                for k in 0..=200_000 {
                    let bb = MIN_FRACTION * b_s + (w - MIN_FRACTION * b_s) * k as f64 / 200_000.0;
                    let d = w - bb;
                    if d <= 0.0 {
                        continue;
                    }
                    let aa = min_eigenvalue_2x2(p - c1 * c1 / d, q - c1 * c2 / d, r - c2 * c2 / d);
                    if aa >= MIN_FRACTION * a_s {
                        best = best.max(aa * u + bb * v);
                    }
                }
                let got = a * u + b * v;
                assert!(got >= best * (1.0 - 1e-6), "{info:?} ({u}, {v}): {got} < grid {best}");
                assert!(a >= MIN_FRACTION * a_s * (1.0 - 1e-9) && b >= MIN_FRACTION * b_s * (1.0 - 1e-9));
            }
        }
    }

    #[test]
    fn coupled_weights_lie_on_the_frontier() {
        let e = edge([115.0, -9.8, -7.0, 347.0, 185.0, 224.0]);
        let blocks = Blocks::of(&e);
        for (a, b) in [scaled_weights(&e), adapted_weights(&e, 1.0, 0.0), adapted_weights(&e, 0.0, 1.0), adapted_weights(&e, 1.0, 3.0)] {
            assert!(blocks.dominates(a, b), "{a} {b}");
            // On the frontier: a slightly larger multiple is infeasible.
            assert!(!blocks.dominates(a * (1.0 + 1e-6), b * (1.0 + 1e-6)), "{a} {b}");
        }
        // Translation-only residuals push a up, rotation-only push b up.
        let (at, bt) = adapted_weights(&e, 1.0, 0.0);
        let (ar, br) = adapted_weights(&e, 0.0, 1.0);
        assert!(at > ar && br > bt, "{at} {bt} / {ar} {br}");
    }
}
