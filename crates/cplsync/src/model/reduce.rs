//! Reductions of a pose graph along its trees and chains: an exact one the solver applies
//! before building the data matrix ([`Core`]), and a coarse graph for the initial guess of
//! graphs made of long chains ([`Coarse`]).
//!
//! # Trees are solved exactly
//! A pose $p$ with exactly one measurement $e$ (a leaf) can take the pose that makes $e$'s
//! residual zero, whatever the other poses are: with $e = (q, p)$, $x_p = x_q\tilde x_{qp}$ and
//! $\rho_p = \rho_q + x_q\tilde\rho_{qp}$ (and the inverse composition for $e = (p, q)$). So removing
//! $p$ and $e$ changes neither the optimal value $f^*$ nor the optimal poses of the rest, and the
//! optimum of the whole graph is the rest's optimum with $p$ placed by that composition.
//! Repeating this (leaves of what remains, until none is left) leaves the graph's *2-core*
//! ([`Core`]): every pose of it has at least two measurements (parallel edges count, since two
//! measurements between the same poses generally disagree). A tree reduces to a single pose
//! with $f^* = 0$; a graph with loops keeps its loops and loses its dangling branches (the
//! dead ends of a trajectory, a star's spokes). Every certificate of the core is therefore a
//! certificate of the whole graph: $f^*(\text{graph}) = f^*(\text{core})$, and the returned
//! poses have the core's objective plus the round-off of the compositions.

use crate::base::c64;
use crate::model::graph::{Edge, PoseGraph, Target, Weights};

/// The 2-core of a pose graph, and how to place the pruned poses (module documentation).
pub struct Core {
    /// The core: the poses of the graph that keep at least two measurements after the pruning,
    /// with the graph's ids, in the graph's order, and the measurements among them. A tree's
    /// core is one pose with no measurement.
    pub graph: PoseGraph,
    /// For each pose of the graph (internal index), its index in the core, if it is there.
    pub index: Vec<Option<usize>>,
    /// The pruned poses with the one measurement that places each, in the order they were
    /// pruned (leaves first); [`Core::extend`] places them in the reverse order.
    attachments: Vec<(usize, usize)>,
}

impl Core {
    /// The 2-core of `graph`, or `None` when no pose can be pruned (every pose has at least two
    /// measurements). `graph` must be connected, with at least one edge.
    pub fn of(graph: &PoseGraph) -> Option<Core> {
        let n = graph.n();
        let mut degree = vec![0usize; n];
        let mut incident: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (k, e) in graph.edges().iter().enumerate() {
            degree[e.i] += 1;
            degree[e.j] += 1;
            incident[e.i].push(k);
            incident[e.j].push(k);
        }
        let mut removed_edge = vec![false; graph.m()];
        let mut pruned = vec![false; n];
        let mut stack: Vec<usize> = (0..n).filter(|&v| degree[v] == 1).collect();
        let mut attachments = Vec::new();
        let mut remaining = n;
        while let Some(v) = stack.pop() {
            // The last pose of a tree keeps degree 0 once its last neighbour is pruned: it stays.
            if pruned[v] || degree[v] != 1 || remaining == 1 {
                continue;
            }
            let k = incident[v].iter().copied().find(|&k| !removed_edge[k]).expect("a pose of degree 1 has an edge");
            removed_edge[k] = true;
            pruned[v] = true;
            remaining -= 1;
            attachments.push((v, k));
            let e = &graph.edges()[k];
            let other = if e.i == v { e.j } else { e.i };
            degree[v] = 0;
            degree[other] -= 1;
            if degree[other] == 1 {
                stack.push(other);
            }
        }
        if attachments.is_empty() {
            return None;
        }
        let mut core = PoseGraph::new(graph.name());
        let mut index = vec![None; n];
        for v in (0..n).filter(|&v| !pruned[v]) {
            index[v] = Some(core.add_id(graph.ids()[v]));
        }
        for (k, e) in graph.edges().iter().enumerate().filter(|(k, _)| !removed_edge[*k]) {
            let (i, j) = (index[e.i].expect("kept edge, kept pose"), index[e.j].expect("kept edge, kept pose"));
            core.push_edge(Edge { i, j, ..*e });
            debug_assert!(!removed_edge[k]);
        }
        Some(Core { graph: core, index, attachments })
    }

    /// Poses pruned.
    pub fn pruned(&self) -> usize {
        self.attachments.len()
    }

    /// The poses of the whole graph (complex translations and rotations, by the graph's
    /// internal index) from the core's: each pruned pose is composed from the pose its
    /// measurement attaches it to, which makes that measurement's residual zero.
    pub fn extend(&self, graph: &PoseGraph, rho_core: &[c64], x_core: &[c64]) -> (Vec<c64>, Vec<c64>) {
        let n = graph.n();
        let mut rho = vec![c64::new(0.0, 0.0); n];
        let mut x = vec![c64::new(1.0, 0.0); n];
        for (v, k) in self.index.iter().enumerate() {
            if let Some(k) = *k {
                rho[v] = rho_core[k];
                x[v] = x_core[k];
            }
        }
        for &(v, k) in self.attachments.iter().rev() {
            let e = &graph.edges()[k];
            let (xe, te) = (e.rotation(), e.translation());
            if e.j == v {
                // Measurement of v in the frame of i: x_v = x_i x_e, rho_v = rho_i + x_i t_e.
                x[v] = x[e.i] * xe;
                rho[v] = rho[e.i] + x[e.i] * te;
            } else {
                // Measurement of j in the frame of v: x_v = x_j conj(x_e), rho_v = rho_j - x_v t_e.
                x[v] = x[e.j] * xe.conj();
                rho[v] = rho[e.j] - x[v] * te;
            }
        }
        (rho, x)
    }
}

/// # Chains, for the initial guess
/// Poses with exactly two measurements form chains (odometry) between *junctions* (poses with
/// three or more). On a graph of long chains with few loop closures (one long loop, a
/// trajectory revisiting a few places) the chordal rotations of [`crate::relaxation::chordal`]
/// can be far from the optimum: they spread each loop's rotation error evenly and ignore the
/// translations, which bend the loop. [`Coarse`] contracts each chain segment (at most
/// `max_segment` measurements; long chains and junction-free loops get break points) into one
/// measurement composed along it, whose noise adds up: the composed rotation variance
/// $1/\kappa_c = \sum_e 1/\kappa_e$ and translation variance
/// $1/\tau_c = \sum_e (1/\tau_e + \ell_e^2/\kappa_e)$, with $\ell_e$ the distance (dead
/// reckoned) from the head of $e$ to the segment's end, the lever arm of $e$'s rotation error.
/// The coarse graph's optimum places the junctions; [`Coarse::interpolate`] then places each
/// chain's rotations by dead reckoning from its first junction, with the mismatch at its last
/// junction spread in proportion to the accumulated rotation variance. This only chooses the
/// starting point: the solution and its certificate are those of the graph itself.
pub struct Coarse {
    /// The coarse graph: the junctions (with the core's ids), the measurements between them,
    /// and one composed measurement per chain segment.
    pub graph: PoseGraph,
    /// Coarse index of each junction (by core index).
    junction: Vec<Option<usize>>,
    chains: Vec<Chain>,
}

/// One chain segment between junctions `from` and `to` (core indices), walked from `from`.
struct Chain {
    from: usize,
    to: usize,
    /// Interior poses in walking order, each with its rotation relative to `from` (dead
    /// reckoned) and the rotation variance accumulated up to it.
    interior: Vec<(usize, c64, f64)>,
    /// Rotation of `to` relative to `from`, dead reckoned, and the total rotation variance.
    end: (c64, f64),
}

impl Coarse {
    /// The coarse graph of a 2-core `core` (every pose with at least two measurements,
    /// connected), with chain segments of at most `max_segment` measurements, or `None` when
    /// it would keep more than `n / min_reduction` poses (nothing to gain).
    pub fn of(core: &PoseGraph, max_segment: usize, min_reduction: usize) -> Option<Coarse> {
        let n = core.n();
        let max_segment = max_segment.max(2);
        let mut incident: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (k, e) in core.edges().iter().enumerate() {
            incident[e.i].push(k);
            incident[e.j].push(k);
        }
        let other = |k: usize, v: usize| {
            let e = &core.edges()[k];
            if e.i == v { e.j } else { e.i }
        };
        let mut is_junction: Vec<bool> = incident.iter().map(|l| l.len() != 2).collect();
        // Junction-free loops (a whole component that is one cycle) get a first junction.
        let mut seen = vec![false; n];
        for v in 0..n {
            if seen[v] || is_junction[v] {
                continue;
            }
            // Walk the chain through v in both directions; if it closes on itself, it is a loop.
            let mut stack = vec![v];
            let mut closes = true;
            seen[v] = true;
            while let Some(u) = stack.pop() {
                for &k in &incident[u] {
                    let w = other(k, u);
                    if is_junction[w] {
                        closes = false;
                    } else if !seen[w] {
                        seen[w] = true;
                        stack.push(w);
                    }
                }
            }
            if closes {
                is_junction[v] = true;
            }
        }
        // Break points: walk every chain from its junctions and mark a junction every
        // `max_segment` measurements (a loop through one junction gets at least two more).
        let mut used = vec![false; core.m()];
        for a in 0..n {
            if !is_junction[a] {
                continue;
            }
            for start in 0..incident[a].len() {
                let k0 = incident[a][start];
                if used[k0] {
                    continue;
                }
                let walk = walk_chain(core, &incident, &is_junction, &mut used, a, k0);
                let (length, end) = (walk.len(), walk[walk.len() - 1].2);
                let segments = if end == a { length.div_ceil(max_segment).max(3) } else { length.div_ceil(max_segment) };
                if segments > 1 {
                    for (step, &(_, _, u)) in walk.iter().enumerate().take(length - 1) {
                        if (step + 1) * segments / length != (step + 2) * segments / length {
                            is_junction[u] = true;
                        }
                    }
                }
            }
        }
        let junctions = is_junction.iter().filter(|&&j| j).count();
        if junctions * min_reduction.max(1) > n {
            return None;
        }
        let mut graph = PoseGraph::new(format!("{} (coarse)", core.name()));
        let mut junction = vec![None; n];
        for v in (0..n).filter(|&v| is_junction[v]) {
            junction[v] = Some(graph.add_id(core.ids()[v]));
        }
        let mut chains = Vec::new();
        // Each pose's frame relative to the junction its observations move to (landmark graphs).
        let landmarks = !core.observations().is_empty();
        let mut frames: Vec<Option<Frame>> = vec![None; if landmarks { n } else { 0 }];
        let mut used = vec![false; core.m()];
        for a in 0..n {
            if !is_junction[a] {
                continue;
            }
            for start in 0..incident[a].len() {
                let k0 = incident[a][start];
                if used[k0] {
                    continue;
                }
                let walk = walk_chain(core, &incident, &is_junction, &mut used, a, k0);
                if walk.len() == 1 {
                    let e = &core.edges()[k0];
                    let (i, j) = (junction[e.i].expect("junction"), junction[e.j].expect("junction"));
                    graph.push_edge(Edge { i, j, ..*e });
                    continue;
                }
                let v = walk[walk.len() - 1].2;
                let chain = Chain::compose(core, a, v, &walk);
                let (rotation, translation, kappa, tau) = chain.measurement(core, &walk);
                if landmarks {
                    for (w, frame) in Frame::along(core, a, &walk) {
                        frames[w] = Some(frame);
                    }
                }
                let weights = Weights::KappaTau { kappa, tau };
                let (ia, ib) = (core.ids()[a], core.ids()[v]);
                if graph.add_edge(ia, ib, translation.re, translation.im, rotation.arg(), weights).is_err() {
                    return None;
                }
                chains.push(chain);
            }
        }
        if landmarks && !attach_observations(core, &mut graph, &junction, &frames) {
            return None;
        }
        Some(Coarse { graph, junction, chains })
    }

    /// Rotations of the core from the coarse graph's (module documentation of [`Coarse`]).
    pub fn interpolate(&self, x_coarse: &[c64]) -> Vec<c64> {
        let n = self.junction.len();
        let mut x = vec![c64::new(1.0, 0.0); n];
        for (v, k) in self.junction.iter().enumerate() {
            if let Some(k) = *k {
                x[v] = x_coarse[k];
            }
        }
        for chain in &self.chains {
            let xa = x[chain.from];
            let predicted = xa * chain.end.0;
            let mismatch = (x[chain.to] * predicted.conj()).arg();
            let total = chain.end.1.max(f64::MIN_POSITIVE);
            for &(v, relative, variance) in &chain.interior {
                x[v] = xa * relative * c64::from_polar(1.0, mismatch * variance / total);
            }
        }
        x
    }
}

/// # Landmark observations on the coarse graph
/// An observation $\tilde l$ of landmark $k$ from an interior pose $v$ of a chain segment that
/// starts at junction $a$ moves to $a$: with $v$'s pose relative to $a$ dead reckoned along the
/// segment, $(P_v, X_v)$, it becomes the observation $p = P_v + X_v\tilde l$ from $a$, whose
/// variance adds the segment's noise up to $v$ as for a composed measurement:
/// $1/\nu' = 1/\nu + \sum_{e \le v} (1/\tau_e + |p - h_e|^2/\kappa_e)$, with $h_e$ the position
/// (relative to $a$) of the pose that step $e$ reaches. The observations of one landmark from
/// one junction then merge exactly into one: $\sum_k \nu_k |l - \rho_a - x_a p_k|^2$ is
/// $(\sum_k \nu_k)\,|l - \rho_a - x_a \bar p|^2$ plus a constant, $\bar p$ the $\nu$-weighted mean.
#[derive(Clone, Copy)]
struct Frame {
    /// The junction the pose's observations move to.
    junction: usize,
    /// Position $P_v$ and rotation $X_v$ of the pose relative to the junction.
    position: c64,
    rotation: c64,
    /// Prefix sums over the steps up to the pose: $\sum 1/\tau_e$, $\sum 1/\kappa_e$,
    /// $\sum h_e/\kappa_e$, $\sum |h_e|^2/\kappa_e$ (the variance is a quadratic in $p$).
    sums: (f64, f64, c64, f64),
}

impl Frame {
    /// The frames of the poses a walk from junction `a` reaches (its last one, a junction, too:
    /// unused, as junctions keep their observations).
    fn along<'a>(core: &'a PoseGraph, a: usize, walk: &'a [(usize, usize, usize)]) -> impl Iterator<Item = (usize, Frame)> + 'a {
        let (mut rho, mut x) = (c64::new(0.0, 0.0), c64::new(1.0, 0.0));
        let mut sums = (0.0, 0.0, c64::new(0.0, 0.0), 0.0);
        walk.iter().map(move |&(k, u, w)| {
            let e = &core.edges()[k];
            step(e, u, &mut rho, &mut x);
            sums.0 += 1.0 / e.tau;
            sums.1 += 1.0 / e.kappa;
            sums.2 += rho / e.kappa;
            sums.3 += rho.norm_sqr() / e.kappa;
            (w, Frame { junction: a, position: rho, rotation: x, sums })
        })
    }

    /// The observation $\tilde l$ with weight $\nu$ moved to the junction: $(p, \nu')$.
    fn carry(&self, l: c64, nu: f64) -> (c64, f64) {
        let p = self.position + self.rotation * l;
        let (t, k, h, hh) = self.sums;
        let lever = (p.norm_sqr() * k - 2.0 * (p.conj() * h).re + hh).max(0.0);
        (p, 1.0 / (1.0 / nu + t + lever))
    }
}

/// Adds the landmarks of `core` and its observations, moved to the junctions and merged per
/// junction and landmark (documentation of [`Frame`]), to the coarse `graph`. `false` when an
/// observation targets a pose (a position prior's: not moved) or the merged weights are not
/// usable.
fn attach_observations(core: &PoseGraph, graph: &mut PoseGraph, junction: &[Option<usize>], frames: &[Option<Frame>]) -> bool {
    use std::collections::HashMap;
    // (junction, landmark) -> index into `merged` (first-seen order: deterministic).
    let mut slot: HashMap<(usize, usize), usize> = HashMap::new();
    let mut merged: Vec<(usize, usize, f64, c64)> = Vec::new();
    for o in core.observations() {
        let Target::Landmark(k) = o.target else {
            return false;
        };
        let (a, p, nu) = match (junction[o.i], &frames[o.i]) {
            (Some(_), _) => (o.i, o.translation(), o.nu),
            (None, Some(f)) => {
                let (p, nu) = f.carry(o.translation(), o.nu);
                (f.junction, p, nu)
            }
            (None, None) => return false,
        };
        let s = *slot.entry((a, k)).or_insert_with(|| {
            merged.push((a, k, 0.0, c64::new(0.0, 0.0)));
            merged.len() - 1
        });
        merged[s].2 += nu;
        merged[s].3 += p * nu;
    }
    for &id in core.landmark_ids() {
        graph.add_landmark_id(id);
    }
    merged.into_iter().all(|(a, k, nu, sum)| {
        let p = sum / nu;
        graph.add_observation(core.ids()[a], core.landmark_ids()[k], p.re, p.im, [nu, 0.0, nu]).is_ok()
    })
}

/// Dead reckoning: the pose $(\rho, x)$ of `u` (relative to a chain's start) moved along
/// measurement `e` to its other end.
fn step(e: &Edge, u: usize, rho: &mut c64, x: &mut c64) {
    if e.i == u {
        *rho += *x * e.translation();
        *x *= e.rotation();
    } else {
        // The pose of u in the frame of the other end is (t, x_e): compose with its inverse.
        *x *= e.rotation().conj();
        *rho -= *x * e.translation();
    }
    *x /= x.norm();
}

/// The chain that leaves junction `a` by its unused measurement `k0`, walked to the next
/// junction: `(measurement, from, to)` steps, each measurement marked used.
fn walk_chain(
    core: &PoseGraph,
    incident: &[Vec<usize>],
    is_junction: &[bool],
    used: &mut [bool],
    a: usize,
    k0: usize,
) -> Vec<(usize, usize, usize)> {
    let other = |k: usize, v: usize| {
        let e = &core.edges()[k];
        if e.i == v { e.j } else { e.i }
    };
    used[k0] = true;
    let mut walk = vec![(k0, a, other(k0, a))];
    let mut v = walk[0].2;
    while !is_junction[v] {
        let k = incident[v].iter().copied().find(|&k| !used[k]).expect("interior pose of a chain");
        used[k] = true;
        let w = other(k, v);
        walk.push((k, v, w));
        v = w;
    }
    walk
}

impl Chain {
    /// The chain walked as `(edge, from pose, to pose)` steps from junction `a` to `b`.
    fn compose(core: &PoseGraph, a: usize, b: usize, walk: &[(usize, usize, usize)]) -> Chain {
        let mut rotation = c64::new(1.0, 0.0);
        let mut variance = 0.0;
        let mut interior = Vec::with_capacity(walk.len().saturating_sub(1));
        for &(k, u, w) in walk {
            let e = &core.edges()[k];
            let step = if e.i == u { e.rotation() } else { e.rotation().conj() };
            rotation *= step;
            rotation /= rotation.norm();
            variance += 1.0 / e.kappa;
            if w != b {
                interior.push((w, rotation, variance));
            }
        }
        debug_assert_eq!(walk.first().map(|s| s.1), Some(a));
        Chain { from: a, to: b, interior, end: (rotation, variance) }
    }

    /// The composed measurement of the segment: rotation and translation of its end in the
    /// frame of its start, and the weights $\kappa_c$, $\tau_c$ (documentation of [`Coarse`]).
    fn measurement(&self, core: &PoseGraph, walk: &[(usize, usize, usize)]) -> (c64, c64, f64, f64) {
        // Positions of the heads of the steps, relative to the start.
        let mut rho = c64::new(0.0, 0.0);
        let mut x = c64::new(1.0, 0.0);
        let mut heads = Vec::with_capacity(walk.len());
        for &(k, u, _) in walk {
            let e = &core.edges()[k];
            step(e, u, &mut rho, &mut x);
            heads.push((rho, e.kappa, e.tau));
        }
        let end = rho;
        let translation_variance: f64 =
            heads.iter().map(|&(p, kappa, tau)| 1.0 / tau + (end - p).norm_sqr() / kappa).sum();
        (x, end, 1.0 / self.end.1, 1.0 / translation_variance)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::graph::Weights;

    fn graph(edges: &[(u64, u64)]) -> PoseGraph {
        let mut g = PoseGraph::new("test");
        for (k, &(a, b)) in edges.iter().enumerate() {
            let t = k as f64 * 0.1;
            g.add_edge(a, b, 1.0 + t, 0.5 - t, 0.3 * t - 0.2, Weights::KappaTau { kappa: 10.0, tau: 3.0 }).unwrap();
        }
        g
    }

    #[test]
    fn a_loop_with_branches_keeps_the_loop() {
        // Triangle 0-1-2 with a branch 2-3-4 and a spoke 1-5.
        let g = graph(&[(0, 1), (1, 2), (2, 0), (2, 3), (3, 4), (5, 1)]);
        let core = Core::of(&g).expect("prunable");
        assert_eq!(core.graph.ids(), &[0, 1, 2]);
        assert_eq!(core.graph.m(), 3);
        assert_eq!(core.pruned(), 3);
    }

    #[test]
    fn parallel_edges_are_a_loop() {
        let g = graph(&[(0, 1), (0, 1), (1, 2)]);
        let core = Core::of(&g).expect("prunable");
        assert_eq!(core.graph.ids(), &[0, 1]);
        assert_eq!(core.graph.m(), 2);
    }

    #[test]
    fn a_tree_reduces_to_one_pose_and_extends_with_zero_residuals() {
        let g = graph(&[(0, 1), (1, 2), (3, 1), (2, 4), (5, 4)]);
        let core = Core::of(&g).expect("prunable");
        assert_eq!(core.graph.n(), 1);
        assert_eq!(core.graph.m(), 0);
        let (rho, x) = core.extend(&g, &[c64::new(0.3, -0.2)], &[c64::from_polar(1.0, 0.7)]);
        let f = crate::relaxation::rounding::objective(&g, &rho, &x);
        assert!(f < 1e-25, "tree residuals {f}");
    }

    #[test]
    fn a_noise_free_loop_is_interpolated_exactly() {
        // A noise-free square loop of 40 poses (4 sides of 10): composed measurements and
        // interpolated rotations reproduce the truth.
        let n = 40u64;
        let truth: Vec<(f64, f64, f64)> = (0..n)
            .map(|k| {
                let (side, t) = ((k / 10) as f64, (k % 10) as f64);
                let a = side * std::f64::consts::FRAC_PI_2;
                let corner = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)][(k / 10) as usize];
                (corner.0 + t * a.cos(), corner.1 + t * a.sin(), a)
            })
            .collect();
        let mut g = PoseGraph::new("square");
        for k in 0..n {
            let (a, b) = (truth[k as usize], truth[((k + 1) % n) as usize]);
            let (c, s) = (a.2.cos(), a.2.sin());
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            g.add_edge(k, (k + 1) % n, c * dx + s * dy, -s * dx + c * dy, b.2 - a.2, Weights::KappaTau { kappa: 100.0, tau: 10.0 })
                .unwrap();
        }
        let coarse = Coarse::of(&g, 8, 1).expect("coarsened");
        assert!(coarse.graph.n() >= 3 && coarse.graph.n() <= 6, "{} junctions", coarse.graph.n());
        let x_coarse: Vec<c64> = coarse.graph.ids().iter().map(|&id| c64::from_polar(1.0, truth[id as usize].2)).collect();
        // The composed measurements hold exactly at the truth.
        for e in coarse.graph.edges() {
            let (a, b) = (truth[coarse.graph.ids()[e.i] as usize], truth[coarse.graph.ids()[e.j] as usize]);
            let (c, s) = (a.2.cos(), a.2.sin());
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            assert!((e.dx - (c * dx + s * dy)).abs() < 1e-9 && (e.dy - (-s * dx + c * dy)).abs() < 1e-9);
        }
        let x = coarse.interpolate(&x_coarse);
        for (k, z) in x.iter().enumerate() {
            assert!((z - c64::from_polar(1.0, truth[k].2)).norm() < 1e-9, "pose {k}");
        }
    }

    /// Pose `b` in the frame of pose `a` (x, y, theta), and a point `p` in the frame of `a`.
    fn relative(a: (f64, f64, f64), b: (f64, f64, f64)) -> (f64, f64, f64) {
        let (c, s) = (a.2.cos(), a.2.sin());
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        (c * dx + s * dy, -s * dx + c * dy, b.2 - a.2)
    }

    #[test]
    fn landmark_observations_move_to_the_junctions_exactly_and_merge() {
        // A noise-free open chain of 30 poses on an arc; landmark 0 seen from every pose,
        // landmark 1 only from pose 5 (interior of the first segment).
        let truth: Vec<(f64, f64, f64)> = (0..30).map(|k| {
            let a = 0.05 * k as f64;
            (8.0 * a.sin(), 8.0 * (1.0 - a.cos()), a)
        }).collect();
        let marks = [(3.0, 4.0), (-1.0, 2.5)];
        let (kappa, tau, nu) = (50.0, 20.0, 4.0);
        let mut g = PoseGraph::new("arc");
        for k in 0..29 {
            let (dx, dy, dt) = relative(truth[k], truth[k + 1]);
            g.add_edge(k as u64, k as u64 + 1, dx, dy, dt, Weights::KappaTau { kappa, tau }).unwrap();
        }
        let observe = |g: &mut PoseGraph, pose: usize, mark: usize| {
            let (dx, dy, _) = relative(truth[pose], (marks[mark].0, marks[mark].1, 0.0));
            g.add_observation(pose as u64, 100 + mark as u64, dx, dy, [nu, 0.0, nu]).unwrap();
        };
        for pose in 0..30 {
            observe(&mut g, pose, 0);
        }
        observe(&mut g, 5, 1);
        let coarse = Coarse::of(&g, 10, 1).expect("coarsened");
        let ids = coarse.graph.ids().to_vec();
        assert_eq!(coarse.graph.landmark_ids(), &[100, 101]);
        // One observation per junction and landmark: landmark 0 from each junction, landmark 1
        // from the junction that starts pose 5's segment.
        assert_eq!(coarse.graph.observations().len(), ids.len() + 1, "junctions {ids:?}");
        for o in coarse.graph.observations() {
            let Target::Landmark(k) = o.target else { panic!("a pose target") };
            let a = truth[ids[o.i] as usize];
            let (x, y, _) = relative(a, (marks[k].0, marks[k].1, 0.0));
            assert!((o.dx - x).abs() < 1e-9 && (o.dy - y).abs() < 1e-9, "landmark {k} from {}", ids[o.i]);
        }
        // Landmark 1's weight: nu plus the noise of the steps from the junction to pose 5.
        let o = coarse.graph.observations().iter().find(|o| o.target == Target::Landmark(1)).unwrap();
        let from = ids[o.i] as usize;
        assert!(from < 5 && !ids.contains(&5));
        let a = truth[from];
        let (px, py, _) = relative(a, (marks[1].0, marks[1].1, 0.0));
        let variance: f64 = 1.0 / nu
            + (from + 1..=5)
                .map(|v| {
                    let (hx, hy, _) = relative(a, truth[v]);
                    1.0 / tau + ((px - hx).powi(2) + (py - hy).powi(2)) / kappa
                })
                .sum::<f64>();
        assert!((o.nu - 1.0 / variance).abs() < 1e-12 * o.nu, "nu {} vs {}", o.nu, 1.0 / variance);
        // Landmark 0 from a junction: its own observation (nu) plus the moved ones, each weaker.
        let o = coarse.graph.observations().iter().find(|o| o.target == Target::Landmark(0) && o.i == 0).unwrap();
        let moved = (1..30).take_while(|v| !ids.contains(&(*v as u64))).count();
        assert!(o.nu > nu && o.nu < nu * (1 + moved) as f64, "merged nu {}", o.nu);
        coarse.graph.validate().unwrap();
        // The junctions' true rotations interpolate to the truth.
        let x_coarse: Vec<c64> = ids.iter().map(|&id| c64::from_polar(1.0, truth[id as usize].2)).collect();
        for (k, z) in coarse.interpolate(&x_coarse).iter().enumerate() {
            assert!((z - c64::from_polar(1.0, truth[k].2)).norm() < 1e-9, "pose {k}");
        }
    }

    #[test]
    fn a_graph_without_leaves_is_not_reduced() {
        assert!(Core::of(&graph(&[(0, 1), (1, 2), (2, 0)])).is_none());
    }
}
