//! `cplsync replay`: a pose graph fed to the incremental solver ([`cplsync::Incremental`]) as a
//! robot would produce it, pose by pose in increasing id order, each pose with its edges to
//! earlier poses, updating (warm-started, certified) after every pose that closes a loop and
//! after every `--odometry-every` odometry edges, or after every `--every` edges. One JSON line
//! per update; a latency summary on stderr.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use cplsync::{io, Error, Incremental, IncrementalOptions};

#[derive(Args)]
pub struct ReplayArgs {
    /// The graph to replay (g2o or TORO; poses and edges only).
    input: PathBuf,
    /// Update after every K edges, whatever they are (instead of the default schedule: after
    /// every pose with a loop closure, and after every --odometry-every odometry edges).
    #[arg(long, value_name = "K")]
    every: Option<usize>,
    /// In the default schedule: update after this many odometry edges without a loop closure.
    #[arg(long, value_name = "K", default_value_t = 100)]
    odometry_every: usize,
    /// Write one JSON line per update (`-`: standard output).
    #[arg(long, value_name = "R.jsonl")]
    report: Option<PathBuf>,
    /// Write the final poses (after the last update) as g2o, as `solve -o`.
    #[arg(short, long, value_name = "OUT.g2o")]
    output: Option<PathBuf>,
    /// Also solve the whole graph in one batch at the end and report the relative difference
    /// of the objectives.
    #[arg(long)]
    compare_batch: bool,
    /// Threads per solve (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Do not solve again from the chordal initialization when a warm-started update is not
    /// certified.
    #[arg(long)]
    no_cold_fallback: bool,
    /// Solve every update from the chordal initialization instead of the current estimate
    /// (what a batch solver would do; to measure the warm start).
    #[arg(long)]
    cold: bool,
    /// The rank-1 preconditioner of each solve, as for `solve`.
    #[arg(long, default_value = "auto", value_parser = ["auto", "tangent", "complex"])]
    preconditioner: String,
}

/// One line of the JSON report.
#[derive(serde::Serialize)]
struct Line {
    update: usize,
    /// Why it ran: "loop_closure", "odometry", "every", "final".
    trigger: &'static str,
    poses: usize,
    edges: usize,
    /// CPU seconds (user + system) of the process for the update.
    cpu_seconds: f64,
    seconds: f64,
    certified: bool,
    objective: f64,
    dual_bound: f64,
    suboptimality_bound: f64,
    relative_suboptimality_bound: f64,
    rank: usize,
    iterations: usize,
    /// Truncated-CG iterations of the trust-region method.
    inner_iterations: usize,
    fallback: bool,
    cold: bool,
    /// The kept solve's phases (seconds): build, init, optimize, verify, round, total.
    timings: cplsync::Timings,
}

pub fn run(args: &ReplayArgs) -> Result<ExitCode, Error> {
    if args.every == Some(0) || args.odometry_every == 0 {
        return Err(Error::InvalidOptions("--every and --odometry-every must be at least 1".into()));
    }
    for path in [&args.report, &args.output].into_iter().flatten() {
        io::check_writable(path)?;
    }
    let (graph, _) = io::read_graph(&args.input)?;
    graph.validate()?;
    let mut options = IncrementalOptions { cold_fallback: !args.no_cold_fallback, warm_start: !args.cold, ..Default::default() };
    options.solve.threads = args.threads;
    options.solve.rank1_preconditioner = match args.preconditioner.as_str() {
        "tangent" => cplsync::Rank1Preconditioner::Tangent,
        "complex" => cplsync::Rank1Preconditioner::Complex,
        _ => cplsync::Rank1Preconditioner::Auto,
    };
    if cplsync::solver::effective_threads(args.threads) == 1 {
        faer::set_global_parallelism(faer::Par::Seq);
    }
    // Poses in increasing id order; each edge arrives with the later of its two poses.
    let mut order: Vec<usize> = (0..graph.n()).collect();
    order.sort_by_key(|&k| graph.ids()[k]);
    let mut rank = vec![0; graph.n()];
    for (r, &k) in order.iter().enumerate() {
        rank[k] = r;
    }
    let mut arriving: Vec<Vec<usize>> = vec![Vec::new(); graph.n()];
    for (e, edge) in graph.edges().iter().enumerate() {
        arriving[rank[edge.i].max(rank[edge.j])].push(e);
    }
    // Observations and priors arrive with their pose (the observer, the pose of the prior).
    let mut observed: Vec<Vec<usize>> = vec![Vec::new(); graph.n()];
    for (o, obs) in graph.observations().iter().enumerate() {
        observed[rank[obs.i]].push(o);
    }
    let mut priors: Vec<(Vec<usize>, Vec<usize>)> = vec![(Vec::new(), Vec::new()); graph.n()];
    for (p, prior) in graph.pose_priors().iter().enumerate() {
        priors[rank[prior.pose]].0.push(p);
    }
    for (p, prior) in graph.position_priors().iter().enumerate() {
        priors[rank[prior.pose]].1.push(p);
    }
    // The rank of the last pose that observed each landmark: seeing it again after it was out
    // of sight closes a loop through it.
    let mut last_seen: Vec<Option<usize>> = vec![None; graph.landmark_count()];
    let mut inc = Incremental::new(graph.name(), options);
    let mut lines: Vec<Line> = Vec::new();
    let mut since_update = 0;
    let mut total_cpu = 0.0;
    let replay_start = cpu_seconds();
    for (r, &k) in order.iter().enumerate() {
        // The first pose keeps the file's estimate (the gauge of `solve`), the others are
        // composed from odometry.
        let guess = if r == 0 { graph.initial()[k] } else { None };
        inc.add_pose(graph.ids()[k], guess)?;
        let mut loop_closure = false;
        for &e in &arriving[r] {
            let edge = &graph.edges()[e];
            let (from, to) = (graph.ids()[edge.i], graph.ids()[edge.j]);
            inc.add_edge(from, to, edge.dx, edge.dy, edge.dtheta, edge.weights())?;
            loop_closure |= rank[edge.i].abs_diff(rank[edge.j]) != 1;
            since_update += 1;
        }
        for &o in &observed[r] {
            let obs = &graph.observations()[o];
            let cplsync::Target::Landmark(l) = obs.target else { continue };
            inc.add_observation(graph.ids()[k], graph.landmark_ids()[l], obs.dx, obs.dy, obs.information)?;
            loop_closure |= last_seen[l].is_some_and(|seen| seen + 1 < r);
            last_seen[l] = Some(r);
            since_update += 1;
        }
        for &p in &priors[r].0 {
            let prior = &graph.pose_priors()[p];
            let weights = cplsync::Weights::as_given(prior.information, prior.kappa, prior.tau);
            inc.add_pose_prior(graph.ids()[k], prior.x, prior.y, prior.theta, weights)?;
            loop_closure = true;
            since_update += 1;
        }
        for &p in &priors[r].1 {
            let prior = &graph.position_priors()[p];
            inc.add_position_prior(graph.ids()[k], prior.x, prior.y, prior.information)?;
            loop_closure = true;
            since_update += 1;
        }
        let last = r + 1 == order.len();
        let trigger = match args.every {
            Some(k) if since_update >= k => Some("every"),
            Some(_) => None,
            // A loop closed by an edge, a landmark seen again, or a prior.
            None if loop_closure => Some("loop_closure"),
            None if since_update >= args.odometry_every => Some("odometry"),
            None => None,
        };
        let trigger = trigger.or(if last && since_update > 0 { Some("final") } else { None });
        // Every trigger follows at least one new measurement.
        let Some(trigger) = trigger else { continue };
        let before = cpu_seconds();
        let update = inc.update().map_err(|e| match e {
            Error::Numerical(m) => Error::Numerical(format!("{}: update at pose {}: {m}", args.input.display(), graph.ids()[k])),
            other => other,
        })?;
        let cpu = cpu_seconds() - before;
        total_cpu += cpu;
        since_update = 0;
        let report = &update.report;
        lines.push(Line {
            update: lines.len(),
            trigger,
            poses: update.n,
            edges: update.m,
            cpu_seconds: cpu,
            seconds: update.seconds,
            certified: report.certified,
            objective: report.objective,
            dual_bound: report.dual_bound,
            suboptimality_bound: report.suboptimality_bound,
            relative_suboptimality_bound: report.relative_suboptimality_bound,
            rank: report.rank,
            iterations: report.iterations,
            inner_iterations: report.inner_iterations,
            fallback: update.fallback,
            cold: update.cold,
            timings: report.timings.clone(),
        });
    }
    let replay_cpu = cpu_seconds() - replay_start;
    if let Some(path) = &args.report {
        io::write_atomic(path, |w| {
            for line in &lines {
                let text = serde_json::to_string(line).map_err(|e| Error::Numerical(e.to_string()))?;
                writeln!(w, "{text}").map_err(|e| Error::Io { path: path.clone(), source: e })?;
            }
            Ok(())
        })?;
    }
    if let Some(path) = &args.output {
        // In the input's order and record styles (the replay added poses in id order).
        let poses: Vec<cplsync::Pose> = graph
            .ids()
            .iter()
            .map(|&id| inc.pose(id).expect("every pose has an estimate after the final update"))
            .collect();
        let landmarks: Vec<(f64, f64)> = graph
            .landmark_ids()
            .iter()
            .map(|&id| inc.landmarks()[inc.graph().landmark_index_of(id).expect("every landmark was fed")])
            .collect();
        io::write_atomic(path, |w| io::write_g2o_with_landmarks(&graph, &poses, &landmarks, w))?;
    }
    let Some(final_line) = lines.last() else {
        return Err(Error::InvalidGraph { source_name: args.input.display().to_string(), message: "no update ran".into() });
    };
    let mut cpu: Vec<f64> = lines.iter().map(|l| l.cpu_seconds).collect();
    cpu.sort_by(f64::total_cmp);
    let quantile = |q: f64| cpu[((q * (cpu.len() - 1) as f64).round() as usize).min(cpu.len() - 1)];
    let certified = lines.iter().filter(|l| l.certified).count();
    let fallbacks = lines.iter().filter(|l| l.fallback).count();
    eprintln!(
        "{}: replayed {} poses, {} edges: {} updates ({} certified, {} cold fallbacks)",
        args.input.display(),
        graph.n(),
        graph.m(),
        lines.len(),
        certified,
        fallbacks
    );
    eprintln!(
        "  update CPU seconds: median {:.6} p99 {:.6} max {:.6} total {:.3} (replay {:.3})",
        quantile(0.5),
        quantile(0.99),
        cpu[cpu.len() - 1],
        total_cpu,
        replay_cpu
    );
    eprintln!(
        "  final: objective {} {} (suboptimality <= {:.3e})",
        final_line.objective,
        if final_line.certified { "CERTIFIED" } else { "NOT certified" },
        final_line.suboptimality_bound
    );
    if args.compare_batch {
        let batch = cplsync::solve(&graph, &cplsync::Options { threads: args.threads, ..Default::default() })?;
        let rel = (final_line.objective - batch.report.objective).abs() / batch.report.objective.max(f64::MIN_POSITIVE);
        eprintln!(
            "  batch: objective {} {} (relative difference {rel:.3e})",
            batch.report.objective,
            if batch.report.certified { "CERTIFIED" } else { "NOT certified" }
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// CPU seconds (user + system) of the process (every solver thread), at microsecond resolution.
fn cpu_seconds() -> f64 {
    // SAFETY: getrusage only writes the struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(usage.ru_utime) + tv(usage.ru_stime)
}
