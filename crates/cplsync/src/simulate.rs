//! Simulated "City" pose graphs (paper, Section VII-B): a robot drives a rectilinear path on a
//! square grid, with odometry between consecutive poses and loop closures to earlier poses at
//! the same grid node, and measurements drawn from the noise model of Eq. 10:
//! translations with complex normal noise of precision $\tau$ (each axis variance $1/\tau$, so
//! the translational RMSE is $\sqrt{2/\tau}$; $\tau = 88.89$ gives 0.15 m), rotations with von
//! Mises noise of concentration $\kappa$ (density $\propto \exp(-\tfrac\kappa2|x - x_0|^2)$).
//! The file's information matrices are $\operatorname{diag}(\tau, \tau, \kappa/2)$, so that the
//! solver's weights are exactly $\kappa$ and $\tau$ (module [`crate::model::graph`]).
//! Deterministic per seed (ChaCha8).
//!
//! # Anisotropic, correlated noise ([`CityNoise::Gaussian`])
//! [`simulate_city_with_noise`] can instead draw each measurement's noise as a Gaussian
//! $n \sim N(0, \Sigma)$ in g2o's error coordinates $(e_x, e_y, e_\theta)$ of the measurement's
//! frame (module [`crate::model::chi2`]), with
//! $$\Sigma = \begin{pmatrix} \sigma_t^2\sqrt A & 0 & 0\\ 0 & \sigma_t^2/\sqrt A & R\,\sigma_y\sigma_\theta \\ 0 & R\,\sigma_y\sigma_\theta & \sigma_\theta^2\end{pmatrix},$$
//! $\sigma_t^2 = 1/\tau$ (so $A = 1$ keeps the translational variances' geometric mean),
//! $\sigma_y^2 = \sigma_t^2/\sqrt A$, $\sigma_\theta^2$ the von Mises angular variance of
//! $\kappa$ ([`angular_rmse`] squared), anisotropy $A$ (forward variance over lateral variance)
//! and correlation $R$ between the lateral error and the angle error (the coupling of real
//! odometry). The measurement is $Z = T\,\operatorname{v2t}(n)^{-1}$ with $T = X_i^{-1}X_j$ the
//! true relative pose, so that g2o's error $\operatorname{t2v}(Z^{-1}X_i^{-1}X_j)$ at the true
//! poses is exactly $n$ ([`measurement_with_g2o_error`]; $n_\theta$ is wrapped to $(-\pi, \pi]$, a
//! wrapped normal, indistinguishable from the normal for $\sigma_\theta \ll \pi$), and the file's
//! information matrix is $I = \Sigma^{-1}$ (all edges alike; [`gaussian_noise_covariance`]).
//! Note the convention differs from the paper model's $I_{33} = \kappa/2$: here
//! $I_{33} = 1/(\sigma_\theta^2(1 - R^2)) \approx \kappa/(1 - R^2)$, the angle's true inverse variance.
//!
//! # Landmarks ("trees", [`simulate_city_with_landmarks`])
//! As CPL-SLAM's cityTrees datasets (Fan et al., T-RO 2020; cityTrees10000 is a $10^4$-pose City
//! with 100 landmarks), $K$ landmarks can be placed on the grid ([`CityLandmarks`]): each
//! uniformly at random in the grid's extent $[0, g-1]^2$ (metres, 1 m = one grid cell), and
//! every pose whose true position is within [`CityLandmarks::landmark_range`] of it (Euclidean,
//! at most the range) observes it. A position that no pose sees is re-drawn (up to
//! [`MAX_LANDMARK_DRAWS`] times per landmark, else an error), so the graph has exactly $K$
//! landmarks. An observation is the true position of the landmark in the observing pose's frame,
//! $\bar x_i^*(l - \rho_i)$, plus isotropic Gaussian noise of variance $1/\tau$ per axis, the
//! same $\tau$ and the same draw as the odometry's translations under [`CityNoise::Paper`]
//! (`t + c64::new(normal(rng) * sd, normal(rng) * sd)` with `sd = (1.0 / opts.tau).sqrt()`), with
//! information $\operatorname{diag}(\tau, \tau)$ (upper triangle `[tau, 0, tau]`), so its weight
//! is $\nu = 2/\operatorname{tr}(I^{-1}) = \tau$ as for the edges. Observations are isotropic
//! whatever the [`CityNoise`] of the edges. Landmark ids are `0..K`, a namespace of their own
//! ([`LandmarkIds::Own`], CPL-SLAM's `LANDMARK2`); the landmarks' vertices are, like the poses',
//! dead-reckoned estimates: the first observing pose's estimate composed with its observation
//! (the truth is [`Simulation::truth_landmarks`]). Observations are in time order: by pose, then
//! landmark id. Placement and noise come from a second random stream of the seed (ChaCha8
//! stream 1), drawn after the poses: the poses and edges are those without landmarks bitwise,
//! and $K = 0$ is exactly [`simulate_city_with_noise`].
//!
//! # Outliers
//! [`outliers`] adds wrong loop closures (random, local or grouped) to a clean graph, each
//! inconsistent with the clean optimum, for robust-estimation experiments.

use std::collections::HashMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};
use crate::model::graph::{LandmarkIds, Pose, PoseGraph, Weights};
use crate::linalg::c64;

pub mod outliers;
pub mod tightness;

/// Parameters of the city simulator.
#[derive(Clone, Debug)]
pub struct CityOptions {
    /// Grid nodes per side (the grid is `grid x grid` nodes, 1 m apart). Default 25.
    pub grid: usize,
    /// Number of poses $n$. Default 3000.
    pub poses: usize,
    /// Probability of a loop closure to each earlier non-consecutive pose at the same node.
    /// Default 0.1.
    pub loop_probability: f64,
    /// Translational precision $\tau$. Default 88.89 (0.15 m RMSE).
    pub tau: f64,
    /// Rotational concentration $\kappa$. Default: the value giving 0.05 rad angular RMSE.
    pub kappa: f64,
    /// Random seed. Default 0.
    pub seed: u64,
}

impl Default for CityOptions {
    fn default() -> Self {
        CityOptions {
            grid: 25,
            poses: 3000,
            loop_probability: 0.1,
            tau: 88.89,
            kappa: kappa_from_angular_rmse(0.05),
            seed: 0,
        }
    }
}

/// Landmarks of a City ([`simulate_city_with_landmarks`]; module documentation, "Landmarks").
#[derive(Clone, Debug, PartialEq)]
pub struct CityLandmarks {
    /// Number of landmarks $K$ (exact: a position no pose sees is re-drawn). Default 0: no
    /// landmarks, the graph of [`simulate_city_with_noise`] bitwise.
    pub landmarks: usize,
    /// Observation range in grid cells (metres; the grid's nodes are 1 m apart): every pose
    /// whose true position is at most this far from a landmark observes it. Default 2.0: a disk
    /// of about 13 grid nodes, so a landmark on the default 25 x 25 grid is seen from about 2%
    /// of the poses. Must be finite and positive when `landmarks > 0`.
    pub landmark_range: f64,
}

impl Default for CityLandmarks {
    fn default() -> Self {
        CityLandmarks { landmarks: 0, landmark_range: 2.0 }
    }
}

/// The most landmarks [`simulate_city_with_landmarks`] accepts.
pub const MAX_LANDMARKS: usize = 10_000_000;

/// The most observations [`simulate_city_with_landmarks`] makes (a range covering the grid makes
/// every pose observe every landmark: $nK$); beyond it, an error.
pub const MAX_OBSERVATIONS: usize = 100_000_000;

/// Draws per landmark before [`simulate_city_with_landmarks`] gives up finding a position that a
/// pose sees (the path covers too little of the grid for the range).
pub const MAX_LANDMARK_DRAWS: usize = 1000;

/// The measurement noise of [`simulate_city_with_noise`].
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum CityNoise {
    /// The paper's Eq. 10 (module documentation): complex normal translations of precision
    /// $\tau$, von Mises rotations of concentration $\kappa$, information
    /// $\operatorname{diag}(\tau, \tau, \kappa/2)$. Exactly [`simulate_city`]'s graphs.
    #[default]
    Paper,
    /// Gaussian noise in g2o's error coordinates with covariance $\Sigma$ and information
    /// $I = \Sigma^{-1}$ (module documentation), whatever the values (also at $A = 1$, $R = 0$,
    /// where it differs from [`CityNoise::Paper`]: Gaussian angles, $I_{33} \approx \kappa$).
    Gaussian {
        /// $A$: the ratio of the forward (measurement frame x) to the lateral (y) translational
        /// variance, their geometric mean staying $1/\tau$. Finite and positive: $A > 1$
        /// makes the forward axis the noisier one, $A < 1$ the lateral one, $A = 1$ is isotropic.
        anisotropy: f64,
        /// $R \in (-1, 1)$: the correlation between the lateral error $e_y$ and the angle error
        /// $e_\theta$.
        correlation: f64,
    },
}

impl CityNoise {
    /// The command line's convention: [`CityNoise::Paper`] for anisotropy 1 and correlation 0
    /// (the defaults, today's graphs bitwise), else [`CityNoise::Gaussian`].
    pub fn from_anisotropy(anisotropy: f64, correlation: f64) -> CityNoise {
        if anisotropy == 1.0 && correlation == 0.0 {
            CityNoise::Paper
        } else {
            CityNoise::Gaussian { anisotropy, correlation }
        }
    }
}

/// The covariance $\Sigma$ of [`CityNoise::Gaussian`] noise in g2o's error coordinates
/// $(e_x, e_y, e_\theta)$ (module documentation): $\Sigma_{11} = \sqrt A/\tau$,
/// $\Sigma_{22} = 1/(\tau\sqrt A)$, $\Sigma_{33} = $ [`angular_rmse`]$(\kappa)^2$,
/// $\Sigma_{23} = R\sqrt{\Sigma_{22}\Sigma_{33}}$, the rest 0.
///
/// # Errors
/// [`Error::InvalidOptions`] unless $\tau$ and $\kappa$ are finite and positive, $A$ is finite and
/// positive and $|R| < 1$.
pub fn gaussian_noise_covariance(tau: f64, kappa: f64, anisotropy: f64, correlation: f64) -> Result<[[f64; 3]; 3]> {
    let bad = |m: String| Err(Error::InvalidOptions(m));
    if !(tau.is_finite() && tau > 0.0 && kappa.is_finite() && kappa > 0.0) {
        return bad(format!("tau and kappa must be finite and positive (got {tau}, {kappa})"));
    }
    if !(anisotropy.is_finite() && anisotropy > 0.0) {
        return bad(format!("anisotropy must be finite and positive (got {anisotropy})"));
    }
    if !(correlation.abs() < 1.0) {
        return bad(format!("correlation must be in (-1, 1) (got {correlation})"));
    }
    let root = anisotropy.sqrt();
    let (sxx, syy, stt) = (root / tau, 1.0 / (tau * root), angular_rmse(kappa).powi(2));
    let syt = correlation * (syy * stt).sqrt();
    Ok([[sxx, 0.0, 0.0], [0.0, syy, syt], [0.0, syt, stt]])
}

/// $\Sigma^{-1}$ of a covariance of [`gaussian_noise_covariance`] in g2o's upper-triangle order
/// `[I11, I12, I13, I22, I23, I33]`, in closed form (block diagonal: $x$, then $(y, \theta)$).
fn gaussian_information(sigma: &[[f64; 3]; 3]) -> [f64; 6] {
    let (syy, syt, stt) = (sigma[1][1], sigma[1][2], sigma[2][2]);
    let det = syy * stt - syt * syt;
    [1.0 / sigma[0][0], 0.0, 0.0, stt / det, -syt / det, syy / det]
}

/// The measurement $Z = T\,\operatorname{v2t}(n)^{-1}$ of `b` in the frame of `a`
/// ($T = X_a^{-1}X_b$) whose g2o error $\operatorname{t2v}(Z^{-1}X_a^{-1}X_b)$ at `a`, `b` is
/// `n` $= (e_x, e_y, e_\theta)$ (up to round-off, for $e_\theta \in (-\pi, \pi]$):
/// $\theta_z = \theta_T - e_\theta$, $t_z = t_T - R(\theta_z)\,e_t$. Returns $(dx, dy, d\theta)$
/// with $d\theta$ wrapped to $(-\pi, \pi]$.
pub fn measurement_with_g2o_error(a: Pose, b: Pose, n: [f64; 3]) -> (f64, f64, f64) {
    let t = a.rotation().conj() * (b.translation() - a.translation());
    let theta = wrap(wrap(b.theta - a.theta) - n[2]);
    let t = t - c64::from_polar(1.0, theta) * c64::new(n[0], n[1]);
    (t.re, t.im, theta)
}

/// A simulated graph with its ground truth.
pub struct Simulation {
    /// The measurements, with odometry-composed initial estimates as vertices.
    pub graph: PoseGraph,
    /// The true poses, by internal index (ids are `0..n`).
    pub truth: Vec<Pose>,
    /// The true landmark positions $(x, y)$, by internal landmark index (ids are `0..K`, the
    /// same order); empty without landmarks.
    pub truth_landmarks: Vec<(f64, f64)>,
}

/// Root-mean-square angle $\sqrt{E[\phi^2]}$ of the von Mises distribution with concentration
/// $\kappa$ (numerical quadrature).
pub fn angular_rmse(kappa: f64) -> f64 {
    if kappa > 1e4 {
        // Asymptotic: E[phi^2] = 1/kappa + 1/(2 kappa^2) + O(kappa^-3).
        return (1.0 / kappa + 0.5 / (kappa * kappa)).sqrt();
    }
    let steps = 20_000;
    let h = 2.0 * std::f64::consts::PI / steps as f64;
    let (mut num, mut den) = (0.0, 0.0);
    for k in 0..=steps {
        let phi = -std::f64::consts::PI + k as f64 * h;
        let w = if k == 0 || k == steps { 0.5 } else { 1.0 };
        let p = (kappa * (phi.cos() - 1.0)).exp() * w;
        num += phi * phi * p;
        den += p;
    }
    (num / den).sqrt()
}

/// The concentration $\kappa$ whose von Mises angular RMSE is `rmse` (bisection on
/// [`angular_rmse`], which decreases in $\kappa$). `rmse` must be in $(0, \pi/\sqrt3)$.
pub fn kappa_from_angular_rmse(rmse: f64) -> f64 {
    let (mut lo, mut hi) = (1e-9f64, 1e12f64);
    for _ in 0..200 {
        let mid = (lo * hi).sqrt();
        if angular_rmse(mid) > rmse {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi / lo < 1.0 + 1e-12 {
            break;
        }
    }
    (lo * hi).sqrt()
}

/// A von Mises sample with mean 0 and concentration `kappa` (Best and Fisher, 1979).
pub fn von_mises(rng: &mut impl Rng, kappa: f64) -> f64 {
    if kappa < 1e-8 {
        return rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
    }
    if kappa > 1e6 {
        return normal(rng) / kappa.sqrt();
    }
    let tau = 1.0 + (1.0 + 4.0 * kappa * kappa).sqrt();
    let rho = (tau - (2.0 * tau).sqrt()) / (2.0 * kappa);
    let r = (1.0 + rho * rho) / (2.0 * rho);
    loop {
        let u1: f64 = rng.gen();
        let z = (std::f64::consts::PI * u1).cos();
        let f = (1.0 + r * z) / (r + z);
        let c = kappa * (r - f);
        let u2: f64 = rng.gen();
        if c * (2.0 - c) - u2 > 0.0 || (c / u2).ln() + 1.0 - c >= 0.0 {
            let u3: f64 = rng.gen();
            let phi = f.clamp(-1.0, 1.0).acos();
            return if u3 > 0.5 { phi } else { -phi };
        }
    }
}

/// A standard normal sample (Box-Muller).
fn normal(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.gen::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// The most poses [`simulate_city`] accepts: about 300 bytes each while simulating, and the
/// solver needs about 3.5 GiB per $10^6$ poses, so larger graphs cannot be solved on any
/// machine in sight (and would first exhaust the memory, aborting the process).
pub const MAX_POSES: usize = 100_000_000;

/// The largest grid [`simulate_city`] accepts: coordinates and cell numbers stay exact in 64-bit
/// integers. (Memory does not grow with the grid: only visited nodes are stored.)
pub const MAX_GRID: usize = 1 << 31;

/// Simulates a city graph with the paper's noise ([`CityNoise::Paper`]). Memory and time are
/// linear in the number of poses and edges, whatever the grid.
///
/// # Errors
/// [`Error::InvalidOptions`], before any work, for a grid below 2 or above [`MAX_GRID`], fewer
/// than 2 or more than [`MAX_POSES`] poses, a loop probability outside $[0, 1]$, or weights
/// that are not finite and positive.
pub fn simulate_city(opts: &CityOptions) -> Result<Simulation> {
    simulate_city_with_noise(opts, CityNoise::Paper)
}

/// Simulates a city graph with the given measurement noise: the same path and loop closures for
/// a seed whatever the noise (the path is drawn first; every [`CityNoise::Gaussian`] noise draws
/// the same standard normals for a seed, so graphs of one seed differ only by $\Sigma$).
/// [`CityNoise::Paper`] gives [`simulate_city`]'s graphs bitwise.
///
/// # Errors
/// As [`simulate_city`], and for [`CityNoise::Gaussian`] those of
/// [`gaussian_noise_covariance`], or an information matrix $\Sigma^{-1}$ that a pose graph does
/// not accept (e.g. overflowing for $|R|$ within round-off of 1).
pub fn simulate_city_with_noise(opts: &CityOptions, noise: CityNoise) -> Result<Simulation> {
    simulate_city_with_landmarks(opts, noise, &CityLandmarks::default())
}

/// Simulates a city graph with the given measurement noise and landmarks (module
/// documentation, "Landmarks"): the poses and edges of [`simulate_city_with_noise`] bitwise
/// (same options, noise and seed), and `landmarks.landmarks` landmarks observed from every pose
/// within `landmarks.landmark_range`. With no landmarks, exactly [`simulate_city_with_noise`].
///
/// # Errors
/// As [`simulate_city_with_noise`]; with landmarks, [`Error::InvalidOptions`] before any work for
/// more than [`MAX_LANDMARKS`] landmarks or a range that is not finite and positive, and after
/// the poses are simulated if a landmark finds no position within range of a pose in
/// [`MAX_LANDMARK_DRAWS`] draws or the observations would exceed [`MAX_OBSERVATIONS`].
pub fn simulate_city_with_landmarks(opts: &CityOptions, noise: CityNoise, landmarks: &CityLandmarks) -> Result<Simulation> {
    let bad = |m: String| Err(Error::InvalidOptions(m));
    if landmarks.landmarks > MAX_LANDMARKS {
        return bad(format!("landmarks must be at most {MAX_LANDMARKS} (got {})", landmarks.landmarks));
    }
    if landmarks.landmarks > 0 && !(landmarks.landmark_range.is_finite() && landmarks.landmark_range > 0.0) {
        return bad(format!("landmark range must be finite and positive (got {})", landmarks.landmark_range));
    }
    if !(2..=MAX_GRID).contains(&opts.grid) {
        return bad(format!("grid must be between 2 and {MAX_GRID} (got {})", opts.grid));
    }
    if !(2..=MAX_POSES).contains(&opts.poses) {
        return bad(format!("poses must be between 2 and {MAX_POSES} (got {})", opts.poses));
    }
    if !(0.0..=1.0).contains(&opts.loop_probability) {
        return bad(format!("loop probability must be in [0, 1] (got {})", opts.loop_probability));
    }
    if !(opts.tau.is_finite() && opts.tau > 0.0 && opts.kappa.is_finite() && opts.kappa > 0.0) {
        return bad(format!("tau and kappa must be finite and positive (got {}, {})", opts.tau, opts.kappa));
    }
    // For Gaussian noise: the Cholesky factor of Sigma (lower) and the information Sigma^-1.
    let gaussian = match noise {
        CityNoise::Paper => None,
        CityNoise::Gaussian { anisotropy, correlation } => {
            let sigma = gaussian_noise_covariance(opts.tau, opts.kappa, anisotropy, correlation)?;
            let information = gaussian_information(&sigma);
            if let Err(m) = crate::model::graph::edge_weights(0.0, 0.0, 0.0, Weights::Information(information)) {
                return bad(format!("anisotropy {anisotropy}, correlation {correlation}: {m}"));
            }
            let st = sigma[2][2].sqrt();
            let chol = [sigma[0][0].sqrt(), sigma[1][1].sqrt(), correlation * st, st * (1.0 - correlation * correlation).sqrt()];
            Some((chol, information))
        }
    };
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let g = opts.grid as i64;
    // Directions 0..4: +x, +y, -x, -y (heading k * pi/2).
    const STEP: [(i64, i64); 4] = [(1, 0), (0, 1), (-1, 0), (0, -1)];
    let (mut px, mut py, mut dir) = (0i64, 0i64, 0usize);
    let mut cells: Vec<(i64, i64, usize)> = Vec::with_capacity(opts.poses);
    cells.push((px, py, dir));
    for _ in 1..opts.poses {
        // Go straight, left or right (never back), staying on the grid.
        let mut choices = [dir, (dir + 1) % 4, (dir + 3) % 4];
        // prefer straight with probability 1/2, else a random turn
        if rng.gen::<f64>() < 0.5 {
            choices.swap(0, 1 + rng.gen_range(0..2));
        }
        let mut moved = false;
        for &d in &choices {
            let (nx, ny) = (px + STEP[d].0, py + STEP[d].1);
            if (0..g).contains(&nx) && (0..g).contains(&ny) {
                (px, py, dir) = (nx, ny, d);
                moved = true;
                break;
            }
        }
        if !moved {
            // dead end (corner): turn around
            dir = (dir + 2) % 4;
            (px, py) = (px + STEP[dir].0, py + STEP[dir].1);
        }
        cells.push((px, py, dir));
    }
    let truth: Vec<Pose> = cells
        .iter()
        .map(|&(x, y, d)| Pose { x: x as f64, y: y as f64, theta: d as f64 * std::f64::consts::FRAC_PI_2 })
        .collect();

    let mut graph = PoseGraph::new("<simulated city>");
    let information = [opts.tau, 0.0, 0.0, opts.tau, 0.0, 0.5 * opts.kappa];
    let measure = |graph: &mut PoseGraph, rng: &mut ChaCha8Rng, i: usize, j: usize| -> Result<(f64, f64, f64)> {
        let (a, b) = (truth[i], truth[j]);
        if let Some(([lx, ly, lty, ltt], info)) = gaussian {
            // n = L z with z standard normal: n_x = lx z1, n_y = ly z2, n_theta = lty z2 + ltt z3.
            let (z1, z2, z3) = (normal(rng), normal(rng), normal(rng));
            let n = [lx * z1, ly * z2, wrap(lty * z2 + ltt * z3)];
            let (dx, dy, dtheta) = measurement_with_g2o_error(a, b, n);
            graph.add_edge(i as u64, j as u64, dx, dy, dtheta, Weights::Information(info))?;
            return Ok((dx, dy, dtheta));
        }
        let t = a.rotation().conj() * (b.translation() - a.translation());
        let sd = (1.0 / opts.tau).sqrt();
        let t = t + c64::new(normal(rng) * sd, normal(rng) * sd);
        let dtheta = wrap(b.theta - a.theta + von_mises(rng, opts.kappa));
        graph.add_edge(i as u64, j as u64, t.re, t.im, dtheta, Weights::Information(information))?;
        Ok((t.re, t.im, dtheta))
    };
    // The earlier poses at each visited grid node (at most one entry per pose: a dense
    // grid x grid table would need memory for every node, e.g. 240 GB for a 100000 x 100000 grid).
    let mut visits: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    let mut estimate = Pose::IDENTITY;
    for (i, &(x, y, _)) in cells.iter().enumerate() {
        if i == 0 {
            graph.add_vertex(0, estimate)?;
        } else {
            let (dx, dy, dth) = measure(&mut graph, &mut rng, i - 1, i)?;
            let step = estimate.rotation() * c64::new(dx, dy);
            estimate = Pose { x: estimate.x + step.re, y: estimate.y + step.im, theta: wrap(estimate.theta + dth) };
            graph.add_vertex(i as u64, estimate)?;
        }
        let earlier = visits.entry((x, y)).or_default();
        for &k in earlier.iter() {
            if k + 1 < i && rng.gen::<f64>() < opts.loop_probability {
                measure(&mut graph, &mut rng, k, i)?;
            }
        }
        earlier.push(i);
    }
    let truth_landmarks = if landmarks.landmarks == 0 {
        Vec::new()
    } else {
        add_landmarks(&mut graph, opts, landmarks, &truth, &visits)?
    };
    Ok(Simulation { graph, truth, truth_landmarks })
}

/// Places the landmarks of a City and adds their observations and vertices to `graph` (module
/// documentation, "Landmarks"); `visits` lists the poses at every visited grid node. Returns the
/// true positions.
fn add_landmarks(
    graph: &mut PoseGraph,
    opts: &CityOptions,
    landmarks: &CityLandmarks,
    truth: &[Pose],
    visits: &HashMap<(i64, i64), Vec<usize>>,
) -> Result<Vec<(f64, f64)>> {
    let (count, range) = (landmarks.landmarks, landmarks.landmark_range);
    // A stream of its own: the poses' stream (stream 0 of the seed) is untouched.
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    rng.set_stream(1);
    let extent = (opts.grid - 1) as f64;
    let nodes: Vec<(i64, i64)> = visits.keys().copied().collect();
    // The poses within `range` of (x, y), in increasing order.
    let observers = |x: f64, y: f64| -> Vec<usize> {
        let near = |(nx, ny): (i64, i64)| (nx as f64 - x).powi(2) + (ny as f64 - y).powi(2) <= range * range;
        let mut found = Vec::new();
        let (x0, x1) = ((x - range).ceil().max(0.0), (x + range).floor().min(extent));
        let (y0, y1) = ((y - range).ceil().max(0.0), (y + range).floor().min(extent));
        if (x1 - x0 + 1.0) * (y1 - y0 + 1.0) <= nodes.len() as f64 {
            for nx in x0 as i64..=x1 as i64 {
                for ny in y0 as i64..=y1 as i64 {
                    if near((nx, ny)) {
                        if let Some(poses) = visits.get(&(nx, ny)) {
                            found.extend_from_slice(poses);
                        }
                    }
                }
            }
        } else {
            // A range wider than the visited nodes: test those instead of the cells in range.
            for &node in nodes.iter().filter(|&&node| near(node)) {
                found.extend_from_slice(&visits[&node]);
            }
        }
        found.sort_unstable();
        found
    };
    let mut positions = Vec::with_capacity(count);
    let mut pairs: Vec<(usize, usize)> = Vec::new();
    for k in 0..count {
        let mut placed = false;
        for _ in 0..MAX_LANDMARK_DRAWS {
            let (x, y) = (rng.gen::<f64>() * extent, rng.gen::<f64>() * extent);
            let seen = observers(x, y);
            if !seen.is_empty() {
                if pairs.len() + seen.len() > MAX_OBSERVATIONS {
                    return Err(Error::InvalidOptions(format!(
                        "more than {MAX_OBSERVATIONS} landmark observations ({count} landmarks, range {range}): \
                         use fewer landmarks or a smaller range"
                    )));
                }
                pairs.extend(seen.into_iter().map(|i| (i, k)));
                positions.push((x, y));
                placed = true;
                break;
            }
        }
        if !placed {
            return Err(Error::InvalidOptions(format!(
                "landmark {k}: no pose within range {range} of {MAX_LANDMARK_DRAWS} random positions on the \
                 {g}x{g} grid (the path covers too little of it: use a smaller grid, more poses or a larger \
                 landmark range)",
                g = opts.grid
            )));
        }
    }
    // Time order: by pose, then landmark.
    pairs.sort_unstable();
    let sd = (1.0 / opts.tau).sqrt();
    let information = [opts.tau, 0.0, opts.tau];
    let measured: Vec<c64> = pairs
        .iter()
        .map(|&(i, k)| {
            let (a, (x, y)) = (truth[i], positions[k]);
            let t = a.rotation().conj() * (c64::new(x, y) - a.translation());
            t + c64::new(normal(&mut rng) * sd, normal(&mut rng) * sd)
        })
        .collect();
    // Vertices first (internal landmark index = id), at the first observer's estimate composed
    // with its observation.
    let mut initial: Vec<Option<c64>> = vec![None; count];
    for (&(i, k), z) in pairs.iter().zip(&measured) {
        if initial[k].is_none() {
            let at = graph.initial()[i].expect("every City pose has a vertex");
            initial[k] = Some(at.translation() + at.rotation() * z);
        }
    }
    graph.set_landmark_style(LandmarkIds::Own);
    for (k, l) in initial.iter().enumerate() {
        let l = l.expect("every landmark is observed");
        graph.add_landmark_vertex(k as u64, l.re, l.im)?;
    }
    for (&(i, k), z) in pairs.iter().zip(&measured) {
        graph.add_observation(i as u64, k as u64, z.re, z.im, information)?;
    }
    Ok(positions)
}

/// Graph kinds beyond the City, on which a solver's starting point and preconditioners are
/// tested hardest (issue 12's benchmark kinds).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    /// One long loop: poses on a circle 1 m apart, odometry, and one loop closure from the last
    /// pose to the first.
    Cycle,
    /// A long chain with few loop closures: a straight tail (a tenth of the poses), then
    /// `loop_closures` laps around one square, each lap's end closing onto the square's first
    /// pose (the poses left over continue straight on, a dangling end).
    Chain,
    /// A star: every pose measured from one hub only (a tree: $f^* = 0$).
    Star,
    /// A grid: poses on a square lattice 1 m apart, each measured to its right and upper
    /// neighbours.
    Grid,
}

/// Parameters of [`simulate_shape`]; the noise model is the City's (module documentation).
#[derive(Clone, Debug)]
pub struct ShapeOptions {
    /// The kind of graph.
    pub shape: Shape,
    /// Number of poses (a [`Shape::Grid`] takes the largest square at most this).
    pub poses: usize,
    /// Loop closures of a [`Shape::Chain`] (laps around its square). Default 1.
    pub loop_closures: usize,
    /// Translational precision $\tau$. Default 100.
    pub tau: f64,
    /// Rotational concentration $\kappa$. Default 2000 (information $I_{33} = 1000$).
    pub kappa: f64,
    /// Random seed. Default 0.
    pub seed: u64,
}

impl Default for ShapeOptions {
    fn default() -> Self {
        ShapeOptions { shape: Shape::Cycle, poses: 10_000, loop_closures: 1, tau: 100.0, kappa: 2000.0, seed: 0 }
    }
}

/// Simulates a graph of the given [`Shape`]. Vertex estimates are dead reckoned along the
/// measurements (breadth first from pose 0).
///
/// # Errors
/// [`Error::InvalidOptions`] for sizes out of range (fewer than 3 poses, more than
/// [`MAX_POSES`], a chain too short for its laps) or weights that are not finite and
/// positive.
pub fn simulate_shape(opts: &ShapeOptions) -> Result<Simulation> {
    let bad = |m: String| Err(Error::InvalidOptions(m));
    let n = opts.poses;
    if !(3..=MAX_POSES).contains(&n) {
        return bad(format!("poses must be between 3 and {MAX_POSES} (got {n})"));
    }
    if !(opts.tau.is_finite() && opts.tau > 0.0 && opts.kappa.is_finite() && opts.kappa > 0.0) {
        return bad(format!("tau and kappa must be finite and positive (got {}, {})", opts.tau, opts.kappa));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let pose = |x: f64, y: f64, theta: f64| Pose { x, y, theta: wrap(theta) };
    let (truth, pairs): (Vec<Pose>, Vec<(usize, usize)>) = match opts.shape {
        Shape::Cycle => {
            let radius = n as f64 / (2.0 * std::f64::consts::PI);
            let truth = (0..n)
                .map(|k| {
                    let a = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
                    pose(radius * a.cos(), radius * a.sin(), a + std::f64::consts::FRAC_PI_2)
                })
                .collect();
            (truth, (0..n).map(|k| (k, (k + 1) % n)).collect())
        }
        Shape::Chain => {
            let laps = opts.loop_closures;
            let tail = n / 10;
            let side = (n - tail) / (4 * laps.max(1));
            if laps == 0 || side < 1 {
                return bad(format!("a chain of {n} poses cannot make {laps} laps (at least 4 poses per lap)"));
            }
            // The tail along +x, then laps around the square [t, t + side] x [0, side].
            let mut truth: Vec<Pose> = (0..tail).map(|k| pose(k as f64, 0.0, 0.0)).collect();
            let corner = tail as f64;
            let start = truth.len();
            let mut pairs: Vec<(usize, usize)> = (1..tail).map(|k| (k - 1, k)).collect();
            for _ in 0..laps {
                for k in 0..4 * side {
                    let (edge, t) = (k / side, (k % side) as f64);
                    let s = side as f64;
                    let (x, y) = [(t, 0.0), (s, t), (s - t, s), (0.0, s - t)][edge];
                    truth.push(pose(corner + x, y, edge as f64 * std::f64::consts::FRAC_PI_2));
                    let here = truth.len() - 1;
                    if here > 0 {
                        pairs.push((here - 1, here));
                    }
                }
                // The lap ends one step before the square's first pose: it closes onto it.
                pairs.push((start, truth.len() - 1));
            }
            // The poses left over continue straight on from the last lap's end.
            while truth.len() < n {
                let k = truth.len() - start - 4 * side * laps;
                truth.push(pose(corner, -(k as f64) - 1.0, -std::f64::consts::FRAC_PI_2));
                pairs.push((truth.len() - 2, truth.len() - 1));
            }
            (truth, pairs)
        }
        Shape::Star => {
            let mut truth = vec![pose(0.0, 0.0, 0.0)];
            for _ in 1..n {
                let (a, r): (f64, f64) = (rng.gen_range(-3.2..3.2), rng.gen_range(1.0..50.0));
                truth.push(pose(r * a.cos(), r * a.sin(), rng.gen_range(-3.2..3.2)));
            }
            (truth, (1..n).map(|k| (0, k)).collect())
        }
        Shape::Grid => {
            let w = (n as f64).sqrt() as usize;
            let truth = (0..w * w).map(|k| pose((k % w) as f64, (k / w) as f64, rng.gen_range(-0.2..0.2))).collect();
            let mut pairs = Vec::with_capacity(2 * w * w);
            for k in 0..w * w {
                if k % w + 1 < w {
                    pairs.push((k, k + 1));
                }
                if k / w + 1 < w {
                    pairs.push((k, k + w));
                }
            }
            (truth, pairs)
        }
    };
    let mut graph = PoseGraph::new(format!("<simulated {:?}>", opts.shape).to_lowercase());
    for k in 0..truth.len() {
        graph.add_id(k as u64);
    }
    let information = [opts.tau, 0.0, 0.0, opts.tau, 0.0, 0.5 * opts.kappa];
    for &(i, j) in &pairs {
        let (dx, dy, dtheta) = noisy_measurement(&mut rng, truth[i], truth[j], opts.tau, opts.kappa);
        graph.add_edge(i as u64, j as u64, dx, dy, dtheta, Weights::Information(information))?;
    }
    let estimates = dead_reckoned(&graph);
    let mut with_vertices = PoseGraph::new(graph.name());
    for (k, p) in estimates.iter().enumerate() {
        with_vertices.add_vertex(k as u64, *p)?;
    }
    for e in graph.edges() {
        with_vertices.add_edge(e.i as u64, e.j as u64, e.dx, e.dy, e.dtheta, Weights::Information(e.information))?;
    }
    Ok(Simulation { graph: with_vertices, truth, truth_landmarks: Vec::new() })
}

/// The measurement of `b` in the frame of `a` with the noise of Eq. 10 (each translation axis
/// of variance $1/\tau$, von Mises rotation noise of concentration $\kappa$).
fn noisy_measurement(rng: &mut ChaCha8Rng, a: Pose, b: Pose, tau: f64, kappa: f64) -> (f64, f64, f64) {
    let t = a.rotation().conj() * (b.translation() - a.translation());
    let sd = (1.0 / tau).sqrt();
    let t = t + c64::new(normal(rng) * sd, normal(rng) * sd);
    (t.re, t.im, wrap(b.theta - a.theta + von_mises(rng, kappa)))
}

/// Poses composed along the measurements, breadth first from pose 0 (pose 0 at the identity).
fn dead_reckoned(graph: &PoseGraph) -> Vec<Pose> {
    let n = graph.n();
    let mut incident: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (k, e) in graph.edges().iter().enumerate() {
        incident[e.i].push(k);
        incident[e.j].push(k);
    }
    let mut placed: Vec<Option<Pose>> = vec![None; n];
    placed[0] = Some(Pose::IDENTITY);
    let mut queue = std::collections::VecDeque::from([0usize]);
    while let Some(v) = queue.pop_front() {
        let at = placed[v].expect("queued poses are placed");
        for &k in &incident[v] {
            let e = &graph.edges()[k];
            let (w, p) = if e.i == v {
                let t = at.rotation() * e.translation();
                (e.j, Pose { x: at.x + t.re, y: at.y + t.im, theta: wrap(at.theta + e.dtheta) })
            } else {
                let theta = wrap(at.theta - e.dtheta);
                let t = c64::from_polar(1.0, theta) * e.translation();
                (e.i, Pose { x: at.x - t.re, y: at.y - t.im, theta })
            };
            if placed[w].is_none() {
                placed[w] = Some(p);
                queue.push_back(w);
            }
        }
    }
    placed.into_iter().map(|p| p.unwrap_or(Pose::IDENTITY)).collect()
}

fn wrap(a: f64) -> f64 {
    let t = a.rem_euclid(2.0 * std::f64::consts::PI);
    if t > std::f64::consts::PI {
        t - 2.0 * std::f64::consts::PI
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kappa_and_rmse_are_inverse() {
        for r in [0.01, 0.05, 0.1, 0.3, 0.5] {
            let k = kappa_from_angular_rmse(r);
            assert!((angular_rmse(k) - r).abs() < 1e-6 * r.max(0.1), "{r} -> {k}");
        }
        // Small noise: var ~ 1/kappa.
        assert!((kappa_from_angular_rmse(0.01) * 1e-4 - 1.0).abs() < 0.01);
    }

    #[test]
    fn von_mises_samples_have_the_predicted_rmse() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for r in [0.05, 0.3] {
            let k = kappa_from_angular_rmse(r);
            let n = 40_000;
            let ms: f64 = (0..n).map(|_| von_mises(&mut rng, k).powi(2)).sum::<f64>() / n as f64;
            assert!((ms.sqrt() / r - 1.0).abs() < 0.03, "rmse {} vs {r}", ms.sqrt());
        }
    }

    #[test]
    fn city_is_deterministic_connected_and_has_loop_closures() {
        let opts = CityOptions { poses: 500, seed: 3, ..Default::default() };
        let a = simulate_city(&opts).unwrap();
        let b = simulate_city(&opts).unwrap();
        assert_eq!(a.graph.edges(), b.graph.edges());
        assert_eq!(a.graph.n(), 500);
        assert!(a.graph.m() > 499 + 20, "few loop closures: {}", a.graph.m());
        a.graph.validate().unwrap();
        let c = simulate_city(&CityOptions { seed: 4, ..opts }).unwrap();
        assert_ne!(a.graph.edges(), c.graph.edges());
    }

    #[test]
    fn shapes_have_their_topology() {
        for (shape, poses, m) in [(Shape::Cycle, 100, 100), (Shape::Star, 50, 49), (Shape::Grid, 30, 2 * 5 * 4)] {
            let s = simulate_shape(&ShapeOptions { shape, poses, ..Default::default() }).unwrap();
            assert_eq!(s.graph.m(), m, "{shape:?}");
            s.graph.validate().unwrap();
        }
        // A chain of 3 laps: 3 loop closures (each lap's end onto the square's first pose) beyond
        // the n - 1 odometry edges.
        let s = simulate_shape(&ShapeOptions { shape: Shape::Chain, poses: 1000, loop_closures: 3, ..Default::default() }).unwrap();
        assert_eq!(s.graph.m(), s.graph.n() - 1 + 3);
        let s = simulate_shape(&ShapeOptions { shape: Shape::Chain, poses: 1000, loop_closures: 1, ..Default::default() }).unwrap();
        assert_eq!(s.graph.m(), s.graph.n());
        // The measurements are those of the truth up to the noise: noise-free, zero cost.
        let exact = simulate_shape(&ShapeOptions { shape: Shape::Chain, poses: 500, loop_closures: 2, tau: 1e14, kappa: 1e14, seed: 1 }).unwrap();
        let rho: Vec<_> = exact.truth.iter().map(|p| p.translation()).collect();
        let x: Vec<_> = exact.truth.iter().map(|p| p.rotation()).collect();
        // residuals ~ 1e-7, weights 1e14: f ~ m
        assert!(crate::relaxation::rounding::objective(&exact.graph, &rho, &x) < 10.0 * exact.graph.m() as f64);
        assert!(simulate_shape(&ShapeOptions { poses: 2, ..Default::default() }).is_err());
        assert!(simulate_shape(&ShapeOptions { shape: Shape::Chain, poses: 10, loop_closures: 5, ..Default::default() }).is_err());
    }

    #[test]
    fn sizes_are_checked_before_any_work_and_a_huge_grid_costs_nothing() {
        let invalid = |opts: CityOptions| match simulate_city(&opts) {
            Err(Error::InvalidOptions(message)) => message,
            other => panic!("expected invalid options, got {:?}", other.map(|s| s.graph.n())),
        };
        assert_eq!(
            invalid(CityOptions { poses: MAX_POSES + 1, ..Default::default() }),
            format!("poses must be between 2 and {MAX_POSES} (got {})", MAX_POSES + 1)
        );
        assert!(invalid(CityOptions { grid: usize::MAX, ..Default::default() }).starts_with("grid must be between 2 and"));
        assert!(invalid(CityOptions { grid: 1, ..Default::default() }).starts_with("grid must be between 2 and"));
        // A 100000 x 100000 grid (a dense table of its nodes: 240 GB) with 100 poses: the path
        // never reaches the far sides, so it is the same graph as on a 100 x 100 grid.
        let huge = simulate_city(&CityOptions { poses: 100, grid: 100_000, ..Default::default() }).unwrap();
        let small = simulate_city(&CityOptions { poses: 100, grid: 100, ..Default::default() }).unwrap();
        assert_eq!(huge.graph.edges(), small.graph.edges());
    }

    #[test]
    fn noise_free_city_has_zero_cost_at_the_truth() {
        let opts = CityOptions { poses: 300, tau: 1e12, kappa: 1e12, ..Default::default() };
        let s = simulate_city(&opts).unwrap();
        let rho: Vec<_> = s.truth.iter().map(|p| p.translation()).collect();
        let x: Vec<_> = s.truth.iter().map(|p| p.rotation()).collect();
        let f = crate::relaxation::rounding::objective(&s.graph, &rho, &x);
        // residuals ~ 1e-6, weights 1e12: f ~ m * 1
        assert!(f < 10.0 * s.graph.m() as f64, "{f}");
    }
}
