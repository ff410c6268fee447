//! Wrong loop closures added to a clean graph, for robust-estimation experiments (the protocol
//! of Vertigo's and riSAM's benchmarks).
//!
//! # Odometry and loop closures
//! An edge is *odometry* when its poses have consecutive ids, $|\mathrm{id}_j - \mathrm{id}_i| = 1$;
//! every other edge is a *loop closure* ([`is_odometry`]). The input's $L$ loop closures are taken
//! to be inliers.
//!
//! # How many
//! The outlier rate $P \in [0, 1)$ is the fraction of the loop closures of the corrupted graph
//! that are wrong: $N/(L + N) = P$, rounded, i.e.
//! $$N = \operatorname{round}\Big(\frac{P\,L}{1 - P}\Big)$$
//! ([`outlier_count`]; $P = 0.5$ adds $L$ outliers, $P = 0.9$ nine per inlier, $P = 0$ none, and a
//! graph without loop closures gets none).
//!
//! # Where ([`OutlierKind`])
//! Poses are addressed by internal index $k \in 0..n$ (order of first appearance). An outlier
//! never joins poses with consecutive indices or consecutive ids (it would be odometry).
//! - [`OutlierKind::Random`]: an ordered pair $(k_i, k_j)$ uniform over all pairs with
//!   $|k_i - k_j| > 1$.
//! - [`OutlierKind::Local`]: uniform over the ordered pairs with
//!   $2 \le |k_i - k_j| \le w$, $w$ = [`OutlierOptions::local_window`] (20).
//! - [`OutlierKind::Grouped`]: groups of $g$ = [`OutlierOptions::group_size`] mutually consistent
//!   wrong measurements between two regions $a, a+1, \dots, a+g-1$ and $b, \dots, b+g-1$, $a$ and $b$
//!   uniform with $|a - b| \ge \max(g, w + 1)$ (the regions do not overlap and are farther apart
//!   than local outliers). With the clean poses $X_k$ and one random wrong transform $T$, region
//!   $b$ is hypothesised to sit at $X_a T$, i.e. moved rigidly by $M = X_a T X_b^{-1}$, and member
//!   $k < g$ measures $b+k$ from $a+k$ as in that hypothesis:
//!   $$Z_k = X_{a+k}^{-1}\, M\, X_{b+k} \qquad (Z_0 = T).$$
//!   All of a group agree with the one transform $M$ ($X_{a+k} Z_k X_{b+k}^{-1} = M$ for every $k$):
//!   wrong, but consistent with each other and with the odometry inside each region. The groups
//!   are appended one after the other, each of $g$ edges; the last has $N \bmod g$ when $g$ does
//!   not divide $N$.
//!
//! # What
//! A random measurement (the outlier of a random or local pair, or a group's $T$) takes a
//! *template*, a loop closure of the input drawn uniformly (odometry if the input has none):
//! its translation length $\ell$ (so lengths follow the graph's loop closures' lengths), a
//! direction $\phi$ uniform in $[0, 2\pi)$, $t = \ell(\cos\phi, \sin\phi)$, a rotation uniform in
//! $(-\pi, \pi]$, and the template's information matrix (for a group, every member takes the
//! information of the group's one template).
//!
//! # Only inconsistent ones
//! An outlier is kept only if it is wrong at the clean optimum $X$: its whitened residual
//! (module [`crate::robust::residual`])
//! $$r_e^2 = \kappa_e|x_i\tilde x_{ij} - x_j|^2 + \tau_e|\rho_j - \rho_i - x_i\tilde\rho_{ij}|^2$$
//! must exceed the threshold $\bar c^2$ ([`OutlierOptions::threshold`], default the $\chi^2_3$
//! quantile at 0.99, 11.345). Otherwise it is drawn again (a group is redrawn whole when one
//! member is not above it), at most [`MAX_ATTEMPTS`] times per outlier or group.
//!
//! The outliers are appended after the original edges, which keep their indices. Deterministic
//! per seed (ChaCha8).

use std::f64::consts::PI;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::base::c64;
use crate::error::{Error, Result};
use crate::model::graph::{edge_weights, Edge, Pose, PoseGraph, Weights};

/// Where the outliers go (module documentation).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutlierKind {
    /// Random non-consecutive pose pairs.
    Random,
    /// Pairs at most [`OutlierOptions::local_window`] poses apart.
    Local,
    /// Groups of mutually consistent wrong measurements between two regions.
    Grouped,
}

impl OutlierKind {
    /// The command line's name: `random`, `local`, `grouped`.
    pub fn name(self) -> &'static str {
        match self {
            OutlierKind::Random => "random",
            OutlierKind::Local => "local",
            OutlierKind::Grouped => "grouped",
        }
    }
}

impl std::str::FromStr for OutlierKind {
    type Err = Error;

    /// `random`, `local` or `grouped`; anything else is [`Error::InvalidOptions`].
    fn from_str(text: &str) -> Result<Self> {
        match text {
            "random" => Ok(OutlierKind::Random),
            "local" => Ok(OutlierKind::Local),
            "grouped" => Ok(OutlierKind::Grouped),
            other => Err(Error::InvalidOptions(format!("outlier kind `{other}` is none of random, local, grouped"))),
        }
    }
}

/// Parameters of [`add_outliers`].
#[derive(Clone, Debug)]
pub struct OutlierOptions {
    /// $P \in [0, 1)$: the fraction of the corrupted graph's loop closures that are outliers.
    pub rate: f64,
    /// Where the outliers go.
    pub kind: OutlierKind,
    /// Measurements per group of [`OutlierKind::Grouped`] (at least 1). Default 10.
    pub group_size: usize,
    /// Random seed. Default 0.
    pub seed: u64,
    /// $\bar c^2$: an outlier's $r_e^2$ at the clean optimum must exceed it (finite, positive).
    /// Default [`crate::robust::residual::default_threshold`] (11.345).
    pub threshold: f64,
    /// $w$: the largest index difference of a [`OutlierKind::Local`] pair (at least 2); groups
    /// are more than $w$ apart. Default 20.
    pub local_window: usize,
}

impl Default for OutlierOptions {
    fn default() -> Self {
        OutlierOptions {
            rate: 0.0,
            kind: OutlierKind::Random,
            group_size: 10,
            seed: 0,
            threshold: crate::robust::residual::default_threshold(),
            local_window: 20,
        }
    }
}

impl OutlierOptions {
    /// Checks the options' ranges (no graph needed).
    ///
    /// # Errors
    /// [`Error::InvalidOptions`] for a rate outside $[0, 1)$ (NaN included), a group size of 0,
    /// a threshold that is not finite and positive, or a local window below 2.
    pub fn check(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidOptions(m));
        if !(self.rate >= 0.0 && self.rate < 1.0) {
            return bad(format!("outlier rate must be in [0, 1) (got {})", self.rate));
        }
        if self.group_size == 0 {
            return bad("group size must be at least 1 (got 0)".into());
        }
        if !(self.threshold.is_finite() && self.threshold > 0.0) {
            return bad(format!("inlier threshold must be finite and positive (got {})", self.threshold));
        }
        if self.local_window < 2 {
            return bad(format!("local window must be at least 2 (got {})", self.local_window));
        }
        Ok(())
    }
}

/// A graph with outliers, and which of its edges are which.
#[derive(Clone, Debug)]
pub struct Corrupted {
    /// The input's edges (same indices), then the outliers.
    pub graph: PoseGraph,
    /// Per edge of [`Corrupted::graph`]: true for the input's edges, false for the outliers.
    pub inlier: Vec<bool>,
    /// $N$, the number of outliers added.
    pub outliers: usize,
    /// $L$, the input's loop closures (all taken to be inliers).
    pub loop_closures: usize,
}

/// Draws of one outlier (or one group) before [`add_outliers`] gives up.
pub const MAX_ATTEMPTS: usize = 10_000;

/// The most outliers [`add_outliers`] adds (as [`super::MAX_POSES`]: larger graphs cannot be
/// solved).
pub const MAX_OUTLIERS: usize = super::MAX_POSES;

/// Whether `edge` is odometry: its poses have consecutive ids in `graph`
/// ([`PoseGraph::is_odometry`]).
pub fn is_odometry(graph: &PoseGraph, edge: &Edge) -> bool {
    graph.is_odometry(edge)
}

/// $N = \operatorname{round}(PL/(1 - P))$ outliers for rate $P$ and $L$ inlier loop closures.
///
/// # Errors
/// [`Error::InvalidOptions`] for a rate outside $[0, 1)$ or more than [`MAX_OUTLIERS`].
pub fn outlier_count(rate: f64, loop_closures: usize) -> Result<usize> {
    if !(0.0..1.0).contains(&rate) {
        return Err(Error::InvalidOptions(format!("outlier rate must be in [0, 1) (got {rate})")));
    }
    let count = (rate * loop_closures as f64 / (1.0 - rate)).round();
    if count > MAX_OUTLIERS as f64 {
        return Err(Error::InvalidOptions(format!(
            "outlier rate {rate} asks for {count:e} outliers to {loop_closures} loop closures, more than {MAX_OUTLIERS}"
        )));
    }
    Ok(count as usize)
}

/// Adds [`outlier_count`] wrong loop closures to `graph` (module documentation), each
/// inconsistent with `clean_poses`, the clean graph's optimum by internal index.
///
/// # Errors
/// [`Error::InvalidOptions`] for options out of range ([`OutlierOptions::check`]), a graph with
/// fewer than 3 poses, or no edges, `clean_poses` of the wrong length or not finite, a graph too
/// small for the groups, or when [`MAX_ATTEMPTS`] draws found no measurement above the threshold.
pub fn add_outliers(graph: &PoseGraph, clean_poses: &[Pose], opts: &OutlierOptions) -> Result<Corrupted> {
    opts.check()?;
    let bad = |m: String| Err(Error::InvalidOptions(m));
    let n = graph.n();
    if n < 3 {
        return bad(format!("{}: outliers need a graph of at least 3 poses (got {n})", graph.name()));
    }
    if graph.m() == 0 {
        return bad(format!("{}: the graph has no edges", graph.name()));
    }
    if clean_poses.len() != n {
        return bad(format!("{} clean poses for a graph of {n} poses", clean_poses.len()));
    }
    if let Some(k) = clean_poses.iter().position(|p| !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite())) {
        return bad(format!("clean pose {} is not finite", graph.ids()[k]));
    }
    let loops: Vec<&Edge> = graph.edges().iter().filter(|e| !is_odometry(graph, e)).collect();
    let count = outlier_count(opts.rate, loops.len())?;
    let loop_closures = loops.len();
    let templates = if loops.is_empty() { graph.edges().iter().collect() } else { loops };
    let ids = graph.ids();
    let gap = opts.group_size.max(opts.local_window + 1);
    if opts.kind == OutlierKind::Grouped && count > 0 {
        let size = opts.group_size.min(count);
        if n < gap + size {
            return bad(format!(
                "{}: groups of {size} outliers between regions at least {gap} poses apart need at least {} poses (got {n})",
                graph.name(),
                gap + size
            ));
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut out = graph.clone();
    // A pair may be an outlier: not consecutive by index or by id.
    let allowed = |i: usize, j: usize| i.abs_diff(j) > 1 && ids[i].abs_diff(ids[j]) != 1;
    let give_up = |what: &str| {
        Error::InvalidOptions(format!(
            "{}: no {what} with r^2 above the threshold {} at the clean optimum in {MAX_ATTEMPTS} draws \
             (the graph's loop closures may be too weak for that threshold)",
            graph.name(),
            opts.threshold
        ))
    };
    let mut added = 0;
    while added < count {
        let size = if opts.kind == OutlierKind::Grouped { opts.group_size.min(count - added) } else { 1 };
        let mut accepted = None;
        for _ in 0..MAX_ATTEMPTS {
            let template = templates[rng.gen_range(0..templates.len())];
            let t = random_transform(&mut rng, template);
            let info = template.information;
            let candidate: Option<Vec<(usize, usize, Pose)>> = match opts.kind {
                OutlierKind::Random => {
                    let (i, j) = (rng.gen_range(0..n), rng.gen_range(0..n));
                    allowed(i, j).then(|| vec![(i, j, t)])
                }
                OutlierKind::Local => {
                    let i = rng.gen_range(0..n);
                    let d = rng.gen_range(2..=opts.local_window);
                    let j = if rng.gen::<bool>() { i.checked_add(d) } else { i.checked_sub(d) };
                    j.filter(|&j| j < n && allowed(i, j)).map(|j| vec![(i, j, t)])
                }
                OutlierKind::Grouped => {
                    let (a, b) = (rng.gen_range(0..=n - size), rng.gen_range(0..=n - size));
                    if a.abs_diff(b) < gap || (0..size).any(|k| !allowed(a + k, b + k)) {
                        None
                    } else {
                        let m = compose(compose(clean_poses[a], t), inverse(clean_poses[b]));
                        Some(
                            (0..size)
                                .map(|k| (a + k, b + k, compose(compose(inverse(clean_poses[a + k]), m), clean_poses[b + k])))
                                .collect(),
                        )
                    }
                }
            };
            let Some(members) = candidate else { continue };
            let mut all_wrong = true;
            for &(i, j, z) in &members {
                let r2 = residual(clean_poses[i], clean_poses[j], z, info).map_err(|message| Error::InvalidEdge { kind: "edge", index: out.m(), message })?;
                if r2.is_nan() || r2 <= opts.threshold {
                    all_wrong = false;
                    break;
                }
            }
            if all_wrong {
                accepted = Some((members, info));
                break;
            }
        }
        let Some((members, info)) = accepted else {
            return Err(give_up(if opts.kind == OutlierKind::Grouped { "group of outliers" } else { "outlier" }));
        };
        for (i, j, z) in members {
            out.add_edge(ids[i], ids[j], z.x, z.y, z.theta, Weights::Information(info))?;
            added += 1;
        }
    }
    let mut inlier = vec![true; graph.m()];
    inlier.resize(out.m(), false);
    Ok(Corrupted { graph: out, inlier, outliers: count, loop_closures })
}

/// A random measurement from `template` (module documentation): its translation length in a
/// uniform direction, a uniform rotation in $(-\pi, \pi]$.
fn random_transform(rng: &mut ChaCha8Rng, template: &Edge) -> Pose {
    let length = template.dx.hypot(template.dy);
    let direction = rng.gen_range(0.0..2.0 * PI);
    let theta = PI - rng.gen_range(0.0..2.0 * PI);
    Pose { x: length * direction.cos(), y: length * direction.sin(), theta }
}

/// $r_e^2$ of the measurement `z` of `b` from `a` with information `info` at poses `a`, `b`
/// (the formula of [`crate::robust::residual::residuals`], weights as the graph derives them).
fn residual(a: Pose, b: Pose, z: Pose, info: [f64; 6]) -> std::result::Result<f64, String> {
    let (_, kappa, tau) = edge_weights(z.x, z.y, z.theta, Weights::Information(info))?;
    let xi = a.rotation();
    let rot = (xi * c64::from_polar(1.0, z.theta) - b.rotation()).norm_sqr();
    let tr = (b.translation() - a.translation() - xi * z.translation()).norm_sqr();
    Ok(kappa * rot + tau * tr)
}

/// $AB$ in SE(2): $(t_A + R_A t_B,\ \theta_A + \theta_B)$, the angle wrapped to $(-\pi, \pi]$.
fn compose(a: Pose, b: Pose) -> Pose {
    let t = a.translation() + a.rotation() * b.translation();
    Pose { x: t.re, y: t.im, theta: super::wrap(a.theta + b.theta) }
}

/// $A^{-1}$ in SE(2): $(-R_A^{-1}t_A,\ -\theta_A)$.
fn inverse(a: Pose) -> Pose {
    let t = -(a.rotation().conj() * a.translation());
    Pose { x: t.re, y: t.im, theta: super::wrap(-a.theta) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_follow_the_rate() {
        assert_eq!(outlier_count(0.0, 100).unwrap(), 0);
        assert_eq!(outlier_count(0.5, 100).unwrap(), 100);
        assert_eq!(outlier_count(0.9, 100).unwrap(), 900);
        assert_eq!(outlier_count(0.2, 10).unwrap(), 3); // 2.5 rounds up
        assert_eq!(outlier_count(0.9, 0).unwrap(), 0);
        for rate in [1.0, 1.5, -0.1, f64::NAN, f64::INFINITY] {
            assert!(matches!(outlier_count(rate, 10), Err(Error::InvalidOptions(_))), "{rate}");
        }
        assert!(matches!(outlier_count(1.0 - 1e-15, 1000), Err(Error::InvalidOptions(_))));
    }

    #[test]
    fn compose_and_inverse_are_se2() {
        let a = Pose { x: 1.0, y: -2.0, theta: 0.7 };
        let b = Pose { x: 0.3, y: 0.5, theta: -2.0 };
        let id = compose(a, inverse(a));
        assert!(id.x.abs() < 1e-15 && id.y.abs() < 1e-15 && id.theta.abs() < 1e-15);
        // (A B) B^-1 = A.
        let back = compose(compose(a, b), inverse(b));
        assert!((back.x - a.x).abs() < 1e-14 && (back.y - a.y).abs() < 1e-14 && (back.theta - a.theta).abs() < 1e-14);
        assert!("foo".parse::<OutlierKind>().is_err());
        assert_eq!("grouped".parse::<OutlierKind>().unwrap(), OutlierKind::Grouped);
    }
}
