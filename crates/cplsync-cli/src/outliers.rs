//! `cplsync simulate outliers`: a clean graph with wrong loop closures added
//! ([`cplsync::simulate::outliers`]), and the per-edge truth as a labels file.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use cplsync::simulate::outliers::{add_outliers, OutlierKind, OutlierOptions};
use cplsync::{io, Error, Options, Pose};

#[derive(Args)]
pub struct OutliersArgs {
    /// The clean pose graph (g2o or TORO; `-` reads standard input). It is solved first: the
    /// outliers must be wrong at its certified optimum.
    input: PathBuf,
    /// The graph with the outliers (its edges first, then the outliers). Vertices: INPUT's own
    /// estimates when it has one for every pose, else the clean optimum.
    #[arg(short = 'o', long = "output", value_name = "OUT.g2o")]
    output: PathBuf,
    /// The fraction P in [0, 1) of the output's loop closures that are outliers:
    /// round(P L / (1 - P)) outliers for the input's L loop closures.
    #[arg(long, allow_hyphen_values = true)]
    rate: f64,
    /// random: non-consecutive pose pairs; local: pairs at most 20 poses apart; grouped: groups
    /// of --group-size mutually consistent wrong measurements between two regions.
    #[arg(long, value_parser = ["random", "local", "grouped"])]
    kind: String,
    /// Measurements per group (--kind grouped; at least 1).
    #[arg(long, default_value_t = 10)]
    group_size: usize,
    /// Random seed (the output is deterministic per seed).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write the truth per edge of the output as TSV: edge, from, to, inlier (1/0),
    /// weight (1/0).
    #[arg(long, value_name = "LABELS.tsv")]
    labels: Option<PathBuf>,
}

pub fn run(args: &OutliersArgs) -> Result<ExitCode, Error> {
    let kind: OutlierKind = args.kind.parse()?;
    let opts = OutlierOptions { rate: args.rate, kind, group_size: args.group_size, seed: args.seed, ..Default::default() };
    // Fail before any work, naming the flag.
    if !(args.rate >= 0.0 && args.rate < 1.0) {
        return Err(Error::InvalidOptions(format!("--rate must be in [0, 1) (got {})", args.rate)));
    }
    if args.group_size == 0 {
        return Err(Error::InvalidOptions("--group-size must be at least 1 (got 0)".into()));
    }
    opts.check()?;
    super::check_distinct_outputs(&[("-o", Some(&args.output)), ("--labels", args.labels.as_ref())])?;
    for path in [Some(&args.output), args.labels.as_ref()].into_iter().flatten() {
        io::check_writable(path)?;
    }
    let (graph, _) = io::read_graph(&args.input)?;
    let solution = cplsync::solve(&graph, &Options::default())?;
    if !solution.report.certified {
        eprintln!(
            "cplsync: warning: {}: the clean optimum is NOT certified (relative bound {:e}); outliers are judged at these poses",
            args.input.display(),
            solution.report.relative_suboptimality_bound
        );
    }
    let corrupted = add_outliers(&graph, &solution.poses, &opts)?;
    let estimates: Option<Vec<Pose>> = graph.initial().iter().copied().collect();
    let (vertices, what) = match estimates {
        Some(poses) => (poses, "the input's estimates"),
        None => (solution.poses.clone(), "the clean optimum"),
    };
    io::write_atomic(&args.output, |w| io::write_g2o(&corrupted.graph, &vertices, w))?;
    if let Some(path) = &args.labels {
        let weight: Vec<f64> = corrupted.inlier.iter().map(|&k| if k { 1.0 } else { 0.0 }).collect();
        let labels = io::labels::labels_of(&corrupted.graph, &corrupted.inlier, &weight);
        io::write_atomic(path, |w| io::labels::write_labels(&labels, w))?;
    }
    eprintln!(
        "outliers ({}, rate {}, seed {}): n = {}, m = {} ({} inlier loop closures, {} outliers added); vertices: {what}",
        kind.name(),
        args.rate,
        args.seed,
        corrupted.graph.n(),
        corrupted.graph.m(),
        corrupted.loop_closures,
        corrupted.outliers
    );
    Ok(ExitCode::SUCCESS)
}
