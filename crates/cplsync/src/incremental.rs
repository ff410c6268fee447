//! Online use: a graph that grows as a robot drives, re-solved and re-certified on demand.
//!
//! [`Incremental`] holds the graph so far and the current estimate of every pose. Poses and
//! edges are added one at a time; a new pose without a guess gets one by composing the first
//! edge that joins it to a pose with an estimate onto that estimate (odometry onto the current
//! optimum). [`Incremental::update`] solves the graph so far with the current estimate as the
//! warm start ([`crate::solver::solve_from`]: no chordal initialization, few trust-region
//! iterations when the graph changed a little) and the same certificate as a batch solve. When
//! the warm start lands in a basin the certificate rejects (a large loop closure), the update
//! solves again from the chordal initialization ([`IncrementalOptions::cold_fallback`]), so an
//! update is certified whenever the batch solve of the same graph is. Landmark observations
//! and priors are added the same way (CPL-SLAM's model; with a prior the estimate is in the
//! world frame).

use std::time::Instant;

use crate::error::{Error, Result};
use crate::model::graph::{Pose, PoseGraph, Weights};
use crate::solver::{solve, solve_from, Options, Report};

/// Options of an [`Incremental`] solver.
#[derive(Clone, Debug)]
pub struct IncrementalOptions {
    /// Options of each solve (tolerances, ranks, threads, ...). Default [`Options::default`].
    pub solve: Options,
    /// When a warm-started update is not certified, solve again from the chordal
    /// initialization and keep that answer if it is certified (or has the smaller
    /// suboptimality bound). Default `true`.
    pub cold_fallback: bool,
    /// Start each update from the current estimate. `false` solves every update from the
    /// chordal initialization, like a batch solve (to measure what the warm start saves).
    /// Default `true`.
    pub warm_start: bool,
    /// Keep freed memory for the next update instead of returning it to the operating system:
    /// [`Incremental::new`] calls [`crate::linalg::keep_freed_memory`] (process-wide allocator
    /// thresholds) and updates solve with `release_memory = false`. Default `true`.
    pub keep_memory: bool,
}

impl Default for IncrementalOptions {
    fn default() -> Self {
        IncrementalOptions { solve: Options::default(), cold_fallback: true, warm_start: true, keep_memory: true }
    }
}

/// What one [`Incremental::update`] did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Update {
    /// The report of the solve whose poses were kept.
    pub report: Report,
    /// Poses and edges of the graph solved.
    pub n: usize,
    /// Edges of the graph solved.
    pub m: usize,
    /// Wall-clock seconds of the whole update (both solves when the fallback ran).
    pub seconds: f64,
    /// Whether the cold fallback ran (the warm start was not certified).
    pub fallback: bool,
    /// Whether the kept poses came from the cold solve.
    pub cold: bool,
}

/// A pose graph that grows, with its current estimate ([module docs](self)).
#[derive(Clone, Debug)]
pub struct Incremental {
    options: IncrementalOptions,
    graph: PoseGraph,
    /// Current estimate of every pose (internal index), `None` until a guess, a joining edge
    /// or an update gives one.
    estimate: Vec<Option<Pose>>,
    /// Measurements (edges, observations, priors) added since the last update.
    pending: usize,
    /// The last update's landmark positions, by internal landmark index (landmarks added since
    /// have none).
    landmarks: Vec<(f64, f64)>,
}

impl Incremental {
    /// An empty graph named `name`. With [`IncrementalOptions::keep_memory`] (the default) this
    /// raises the allocator's thresholds process-wide ([`crate::linalg::keep_freed_memory`]).
    pub fn new(name: impl Into<String>, mut options: IncrementalOptions) -> Self {
        if options.keep_memory {
            crate::linalg::keep_freed_memory();
            options.solve.release_memory = false;
        }
        Incremental { options, graph: PoseGraph::new(name), estimate: Vec::new(), pending: 0, landmarks: Vec::new() }
    }

    /// Adds pose `id`, with an initial guess or none (then the first edge that joins it to a pose
    /// with an estimate gives it one). The first pose's guess (else the identity, its estimate
    /// from the start) is the gauge: every update keeps it there.
    ///
    /// # Errors
    /// [`Error::InvalidGraph`] for an id added before or a guess that is not finite.
    pub fn add_pose(&mut self, id: u64, guess: Option<Pose>) -> Result<usize> {
        if self.graph.index_of(id).is_some() {
            return Err(self.error(format!("pose {id} was added before")));
        }
        let k = match guess {
            Some(pose) => self.graph.add_vertex(id, pose)?,
            None => self.graph.add_id(id),
        };
        debug_assert_eq!(k, self.estimate.len());
        // The first pose is the gauge: at its guess, else at the identity (as in a batch solve).
        self.estimate.push(guess.or((k == 0).then_some(Pose::IDENTITY)));
        Ok(k)
    }

    /// Adds the measurement of pose `to` in the frame of pose `from` (as
    /// [`PoseGraph::add_edge`]); both poses must have been added. If exactly one of them has an
    /// estimate, the other gets the composition of the measurement with it.
    ///
    /// # Errors
    /// [`Error::InvalidGraph`] when a pose was not added; [`Error::InvalidEdge`] as
    /// [`PoseGraph::add_edge`] (self-loop, non-finite values, information not positive definite).
    pub fn add_edge(&mut self, from: u64, to: u64, dx: f64, dy: f64, dtheta: f64, weights: Weights) -> Result<usize> {
        let what = format!("edge {from} -> {to}");
        let (i, j) = (self.index(from, &what)?, self.index(to, &what)?);
        let e = self.graph.add_edge(from, to, dx, dy, dtheta, weights)?;
        let measured = Pose { x: dx, y: dy, theta: dtheta };
        match (self.estimate[i], self.estimate[j]) {
            (Some(a), None) => self.estimate[j] = Some(a.compose(&measured)),
            (None, Some(b)) => self.estimate[i] = Some(b.compose(&measured.inverse())),
            _ => {}
        }
        self.pending += 1;
        Ok(e)
    }

    /// Adds the observation of landmark `landmark` (its own id namespace; new ids are added)
    /// from pose `pose` (added before): its position $(dx, dy)$ in the pose's frame with
    /// information `[I11, I12, I22]`, as [`PoseGraph::add_observation`]. Landmark positions
    /// are eliminated with the translations, so they need no estimate.
    ///
    /// # Errors
    /// [`Error::InvalidGraph`] when the pose was not added; [`Error::InvalidEdge`] as
    /// [`PoseGraph::add_observation`].
    pub fn add_observation(&mut self, pose: u64, landmark: u64, dx: f64, dy: f64, information: [f64; 3]) -> Result<usize> {
        self.index(pose, &format!("observation of landmark {landmark}"))?;
        let k = self.graph.add_observation(pose, landmark, dx, dy, information)?;
        self.pending += 1;
        Ok(k)
    }

    /// Adds a prior on the position of pose `id` (added before) in the world frame, as
    /// [`PoseGraph::add_position_prior`]: from then on the estimate is in the world frame.
    ///
    /// # Errors
    /// [`Error::InvalidGraph`] when the pose was not added; [`Error::InvalidEdge`] as
    /// [`PoseGraph::add_position_prior`].
    pub fn add_position_prior(&mut self, id: u64, x: f64, y: f64, information: [f64; 3]) -> Result<usize> {
        self.index(id, "position prior")?;
        let k = self.graph.add_position_prior(id, x, y, information)?;
        self.pending += 1;
        Ok(k)
    }

    /// Adds a prior on pose `id` (added before) in the world frame, as
    /// [`PoseGraph::add_pose_prior`].
    ///
    /// # Errors
    /// [`Error::InvalidGraph`] when the pose was not added; [`Error::InvalidEdge`] as
    /// [`PoseGraph::add_pose_prior`].
    pub fn add_pose_prior(&mut self, id: u64, x: f64, y: f64, theta: f64, weights: Weights) -> Result<usize> {
        self.index(id, "pose prior")?;
        let k = self.graph.add_pose_prior(id, x, y, theta, weights)?;
        self.pending += 1;
        Ok(k)
    }

    /// Solves the graph so far from the current estimate (warm start; the cold fallback when
    /// that is not certified), keeps the answer as the estimate, and says what it did. While a
    /// pose has no estimate (no guess, and no edge to a pose with one: a pose joined only
    /// through landmark observations or a position prior), the update is a cold solve from the
    /// batch solver's own start.
    ///
    /// # Errors
    /// [`Error::InvalidGraph`] when the graph cannot be solved ([`PoseGraph::validate`]: no
    /// edges, a pose without measurements, disconnected); the errors of
    /// [`crate::solver::solve`].
    pub fn update(&mut self) -> Result<Update> {
        let clock = Instant::now();
        let start = self.estimate.iter().copied().collect::<Option<Vec<Pose>>>();
        let Some(start) = start.filter(|_| self.options.warm_start) else {
            let solution = solve(&self.graph, &self.options.solve)?;
            return Ok(self.keep(solution, clock, false, true));
        };
        let warm = solve_from(&self.graph, &self.options.solve, &start)?;
        let (solution, fallback, cold) = if warm.report.certified || !self.options.cold_fallback {
            (warm, false, false)
        } else {
            let cold = solve(&self.graph, &self.options.solve)?;
            if cold.report.certified || cold.report.suboptimality_bound < warm.report.suboptimality_bound {
                (cold, true, true)
            } else {
                (warm, true, false)
            }
        };
        Ok(self.keep(solution, clock, fallback, cold))
    }

    /// Keeps `solution`'s poses as the estimate.
    fn keep(&mut self, solution: crate::solver::Solution, clock: Instant, fallback: bool, cold: bool) -> Update {
        self.estimate = solution.poses.iter().copied().map(Some).collect();
        self.landmarks = solution.landmarks;
        self.pending = 0;
        Update {
            n: self.graph.n(),
            m: self.graph.m(),
            report: solution.report,
            seconds: clock.elapsed().as_secs_f64(),
            fallback,
            cold,
        }
    }

    /// The graph so far.
    pub fn graph(&self) -> &PoseGraph {
        &self.graph
    }

    /// The current estimate of every pose, aligned with `graph().ids()` (`None`: none yet):
    /// the last update's optimum, and compositions of odometry onto it for poses added since.
    pub fn estimate(&self) -> &[Option<Pose>] {
        &self.estimate
    }

    /// The current estimate of pose `id`.
    pub fn pose(&self, id: u64) -> Option<Pose> {
        self.graph.index_of(id).and_then(|k| self.estimate[k])
    }

    /// The last update's landmark positions, aligned with `graph().landmark_ids()` (shorter
    /// when landmarks were added since).
    pub fn landmarks(&self) -> &[(f64, f64)] {
        &self.landmarks
    }

    /// Measurements (edges, observations, priors) added since the last update.
    pub fn pending_edges(&self) -> usize {
        self.pending
    }

    /// The internal index of pose `id`, or the error that `what` needs it added first.
    fn index(&self, id: u64, what: &str) -> Result<usize> {
        self.graph.index_of(id).ok_or_else(|| self.error(format!("{what}: pose {id} was not added (add_pose first)")))
    }

    fn error(&self, message: String) -> Error {
        Error::InvalidGraph { source_name: self.graph.name().to_string(), message }
    }
}
