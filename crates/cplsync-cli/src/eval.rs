//! `cplsync eval`: an estimate against a reference ([`cplsync::eval`]): ATE, RPE, and with
//! labels the precision and recall of an outlier detection.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use cplsync::eval::{detection, read_matched, Evaluation};
use cplsync::{io, Error};

#[derive(Args)]
pub struct EvalArgs {
    /// The estimated poses: a g2o/TORO file whose vertex lines give the poses (e.g. the output
    /// of `cplsync solve -o`; edge lines are ignored).
    estimate: PathBuf,
    /// The reference poses (e.g. the ground truth of `simulate --truth`), with the same ids in
    /// any order.
    reference: PathBuf,
    /// The true labels of the graph's edges (e.g. `simulate outliers --labels`).
    #[arg(long, value_name = "TRUTH.tsv", requires_all = ["estimated_labels", "graph"])]
    labels: Option<PathBuf>,
    /// The estimated labels of the same graph's edges (e.g. a robust solver's `--labels`).
    #[arg(long, value_name = "EST.tsv", requires = "labels")]
    estimated_labels: Option<PathBuf>,
    /// The graph both labels files describe (checked against it line by line).
    #[arg(long, value_name = "GRAPH.g2o", requires = "labels")]
    graph: Option<PathBuf>,
    /// Write every figure as JSON (`-`: standard output).
    #[arg(long, value_name = "REPORT.json")]
    report: Option<PathBuf>,
}

pub fn run(args: &EvalArgs) -> Result<ExitCode, Error> {
    if let Some(path) = &args.report {
        io::check_writable(path)?;
    }
    let matched = read_matched(&args.estimate, &args.reference)?;
    let mut evaluation = Evaluation::of(&matched)?;
    if let (Some(truth), Some(estimated), Some(graph)) = (&args.labels, &args.estimated_labels, &args.graph) {
        let (graph, _) = io::read_graph(graph)?;
        let inlier = |path| -> Result<Vec<bool>, Error> {
            Ok(io::labels::read_labels(path, &graph)?.iter().map(|l| l.inlier).collect())
        };
        evaluation.detection = Some(detection(&inlier(truth)?, &inlier(estimated)?)?);
    }
    if let Some(path) = &args.report {
        let mut value = serde_json::to_value(&evaluation).map_err(|e| Error::Numerical(e.to_string()))?;
        if let Some(map) = value.as_object_mut() {
            let name = |p: &Option<PathBuf>| p.as_ref().map(|p| p.display().to_string());
            map.insert("estimate".into(), args.estimate.display().to_string().into());
            map.insert("reference".into(), args.reference.display().to_string().into());
            map.insert("graph".into(), name(&args.graph).into());
            map.insert("labels".into(), name(&args.labels).into());
            map.insert("estimated_labels".into(), name(&args.estimated_labels).into());
        }
        super::write_json(path, &value)?;
    }
    eprint!("{} against {}\n{}", args.estimate.display(), args.reference.display(), evaluation.summary());
    Ok(ExitCode::SUCCESS)
}
