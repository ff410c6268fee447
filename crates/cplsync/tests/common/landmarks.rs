//! Random landmark-SLAM problems with ground truth (poses, landmarks, observations, position
//! priors) and the objective from its definition, shared by the landmark and covariance tests.

use cplsync::linalg::c64;
use cplsync::{Pose, PoseGraph, Target, Weights};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

pub fn normal(rng: &mut StdRng) -> f64 {
    // Box-Muller.
    let (u, v): (f64, f64) = (rng.gen::<f64>().max(1e-300), rng.gen());
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}

/// A random landmark problem: a chain of `n` poses (plus a few loop closures), `k` landmarks
/// each seen from at least one pose, optional position priors, with noise `sigma` on every
/// measurement. Returns the graph (user level), the true poses and landmarks.
pub struct Case {
    pub graph: PoseGraph,
    pub truth: Vec<Pose>,
    pub landmarks: Vec<(f64, f64)>,
}

pub fn rel(a: &Pose, b: &Pose) -> (f64, f64, f64) {
    let (s, c) = a.theta.sin_cos();
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    (c * dx + s * dy, -s * dx + c * dy, b.theta - a.theta)
}

pub fn in_frame(a: &Pose, p: (f64, f64)) -> (f64, f64) {
    let (s, c) = a.theta.sin_cos();
    let (dx, dy) = (p.0 - a.x, p.1 - a.y);
    (c * dx + s * dy, -s * dx + c * dy)
}

#[allow(clippy::too_many_arguments)]
pub fn make_case(seed: u64, n: usize, k: usize, closures: usize, obs_per_landmark: usize, priors: usize, sigma: f64, chain: bool) -> Case {
    let mut rng = StdRng::seed_from_u64(seed);
    let truth: Vec<Pose> = (0..n)
        .map(|_| Pose { x: rng.gen_range(-5.0..5.0), y: rng.gen_range(-5.0..5.0), theta: rng.gen_range(-3.0..3.0) })
        .collect();
    let landmarks: Vec<(f64, f64)> = (0..k).map(|_| (rng.gen_range(-6.0..6.0), rng.gen_range(-6.0..6.0))).collect();
    let mut g = PoseGraph::new(format!("case{seed}"));
    let info_pose = |rng: &mut StdRng| {
        let a = rng.gen_range(0.5..4.0);
        let b = rng.gen_range(0.5..4.0);
        let c = rng.gen_range(-0.3..0.3) * (a * b as f64).sqrt();
        Weights::Information([a, c, 0.0, b, 0.0, rng.gen_range(1.0..20.0)])
    };
    let mut edges: Vec<(usize, usize)> = Vec::new();
    if chain {
        edges.extend((0..n - 1).map(|i| (i, i + 1)));
    }
    for _ in 0..closures {
        let i = rng.gen_range(0..n);
        let j = rng.gen_range(0..n);
        if i != j {
            edges.push((i, j));
        }
    }
    for (i, j) in edges {
        let (dx, dy, dt) = rel(&truth[i], &truth[j]);
        let w = info_pose(&mut rng);
        g.add_edge(i as u64, j as u64, dx + sigma * normal(&mut rng), dy + sigma * normal(&mut rng), dt + sigma * normal(&mut rng), w)
            .unwrap();
    }
    // Ids: poses 0..n, landmarks 1000.. (own namespace in the library anyway).
    for (l, &p) in landmarks.iter().enumerate() {
        for _ in 0..obs_per_landmark.max(1) {
            let i = rng.gen_range(0..n);
            let (dx, dy) = in_frame(&truth[i], p);
            let a = rng.gen_range(0.5..4.0);
            let d = rng.gen_range(0.5..4.0);
            let b = rng.gen_range(-0.3..0.3) * (a * d as f64).sqrt();
            g.add_observation(i as u64, 1000 + l as u64, dx + sigma * normal(&mut rng), dy + sigma * normal(&mut rng), [a, b, d])
                .unwrap();
        }
    }
    for _ in 0..priors {
        let i = rng.gen_range(0..n);
        let a = rng.gen_range(0.5..4.0);
        g.add_position_prior(i as u64, truth[i].x + sigma * normal(&mut rng), truth[i].y + sigma * normal(&mut rng), [a, 0.0, a])
            .unwrap();
    }
    // Internal indices follow first appearance: reorder the truth accordingly.
    let truth = g.ids().iter().map(|&id| truth[id as usize]).collect();
    let landmarks = g.landmark_ids().iter().map(|&id| landmarks[(id - 1000) as usize]).collect();
    Case { graph: g, truth, landmarks }
}

/// The objective of the user-level graph at poses (world frame for priors) and landmarks,
/// from its definition: edges, observations, priors against the identity world pose.
pub fn objective(g: &PoseGraph, poses: &[Pose], landmarks: &[(f64, f64)]) -> f64 {
    let mut f = 0.0;
    for e in g.edges() {
        let (pi, pj) = (&poses[e.i], &poses[e.j]);
        let xt = c64::new(e.dtheta.cos(), e.dtheta.sin());
        f += e.kappa * (pi.rotation() * xt - pj.rotation()).norm_sqr();
        f += e.tau * (pj.translation() - pi.translation() - pi.rotation() * c64::new(e.dx, e.dy)).norm_sqr();
    }
    for o in g.observations() {
        let pi = &poses[o.i];
        let l = match o.target {
            Target::Landmark(k) => c64::new(landmarks[k].0, landmarks[k].1),
            Target::Pose(j) => poses[j].translation(),
        };
        f += o.nu * (l - pi.translation() - pi.rotation() * o.translation()).norm_sqr();
    }
    for p in g.pose_priors() {
        let pi = &poses[p.pose];
        f += p.kappa * (c64::new(p.theta.cos(), p.theta.sin()) - pi.rotation()).norm_sqr();
        f += p.tau * (pi.translation() - c64::new(p.x, p.y)).norm_sqr();
    }
    for p in g.position_priors() {
        f += p.nu * (poses[p.pose].translation() - c64::new(p.x, p.y)).norm_sqr();
    }
    f
}

