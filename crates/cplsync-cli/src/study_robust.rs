//! `cplsync study robust`: truncated least squares against wrong loop closures, over graphs x
//! outlier kinds x rates x seeds (the protocol of the GNC and riSAM papers' experiments).
//!
//! # One trial
//! For a clean graph $G$ (a bundled benchmark, or a simulated City with its ground truth), its
//! certified optimum $X^*$ and the time of that plain solve; then, per (kind, rate $P$, seed):
//! `simulate outliers` (module [`cplsync::simulate::outliers`]: labels true at $X^*$), the robust
//! solve ([`cplsync::Robust::Tls`], defaults), and
//! - precision and recall of the rejection (positive = outlier), counted over all edges;
//! - `clean_ratio` $= f_G(\hat X)/f_G(X^*)$: the clean graph's objective at the returned poses over
//!   its optimum (1 when the map is the clean optimum; an accepted outlier that bends the map
//!   shows here even when precision and recall look fine);
//! - ATE (translation and rotation RMSE after the best SE(2) alignment, [`cplsync::eval::ate`])
//!   against $X^*$, and for Cities against the ground truth;
//! - whether the final problem (least squares on the accepted edges) is certified, whether every
//!   GNC step was, the number of GNC solves, and the seconds against the plain solve's.
//!
//! A trial *succeeds* when every outlier is rejected and `clean_ratio` $\le 1.01$. The
//! breakdown rate of a (graph, kind) is the first rate at which some trial fails; the search's
//! breakdown rate the first at which some trial's TLS objective is above the true inliers'
//! (below it, every failure is the objective's: TLS prefers the wrong answer).
//!
//! # Outputs
//! `results.tsv` (one row per trial), `summary.md` (per graph, kind and rate: medians over
//! seeds, successes, certified share, the breakdown rates) and `success.svg` (and `.png`):
//! share of successful trials against the rate, one panel per kind, one line per graph.

use std::path::{Path, PathBuf};
use std::time::Instant;

use cplsync::robust::gnc::tls_objective;
use cplsync::robust::residual::residuals;
use cplsync::simulate::outliers::{add_outliers, OutlierKind, OutlierOptions};
use cplsync::simulate::{simulate_city, CityOptions};
use cplsync::{Error, Options, Pose, PoseGraph, Robust, TlsOptions};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plot::{draw_err, DrawResult, Picture};
use crate::study::{legend, quantile, write_text, TableOutputs as Outputs, PALETTE};

/// A trial succeeds when the clean objective at its poses is at most this times the optimum.
pub const SUCCESS_RATIO: f64 = 1.01;

/// Relative slack of the comparison of TLS objectives with the truth's (round-off).
pub const TLS_TOLERANCE: f64 = 1e-9;

/// A graph of the study.
#[derive(Clone, Debug)]
pub enum Source {
    /// A g2o/TORO file (name, path).
    File(String, PathBuf),
    /// A simulated City (name, options): its ground truth is known.
    City(String, CityOptions),
}

impl Source {
    fn name(&self) -> &str {
        match self {
            Source::File(name, _) | Source::City(name, _) => name,
        }
    }
}

/// Settings of one study.
#[derive(Clone, Debug)]
pub struct Config {
    pub sources: Vec<Source>,
    pub kinds: Vec<OutlierKind>,
    pub rates: Vec<f64>,
    pub seeds: usize,
    pub seed: u64,
    /// [`TlsOptions::weight_floor`] of the robust solves (checked by the CLI, and again by
    /// [`TlsOptions::check`] in every solve).
    pub weight_floor: f64,
    /// [`TlsOptions::latch_climbing`] of the robust solves.
    pub latch_climbing: bool,
}

impl Config {
    /// The robust solves' options.
    fn tls(&self) -> TlsOptions {
        TlsOptions { weight_floor: self.weight_floor, latch_climbing: self.latch_climbing, ..TlsOptions::default() }
    }
}

/// One trial (`error` set, and the figures NaN, when a step failed).
#[derive(Clone, Debug)]
pub struct Row {
    pub graph: String,
    pub kind: &'static str,
    pub rate: f64,
    pub seed: u64,
    pub n: usize,
    pub m: usize,
    pub outliers: usize,
    pub precision: f64,
    pub recall: f64,
    pub outliers_kept: usize,
    pub inliers_lost: usize,
    pub clean_ratio: f64,
    /// The TLS objective at the returned poses over the true inliers' (their least-squares
    /// optimum, the clean one, with every outlier truncated): at most 1 when the search found
    /// an answer at least as good as the truth for the problem it solves.
    pub tls_ratio: f64,
    pub ate_t: f64,
    pub ate_r: f64,
    pub ate_t_truth: f64,
    pub certified: bool,
    pub steps_certified: bool,
    pub gnc_solves: usize,
    pub seconds: f64,
    pub plain_seconds: f64,
    pub error: String,
}

impl Row {
    fn succeeded(&self) -> bool {
        self.error.is_empty() && self.outliers_kept == 0 && self.clean_ratio <= SUCCESS_RATIO
    }
}

/// Checks the settings.
pub fn check(config: &Config) -> Result<(), Error> {
    let bad = |m: String| Err(Error::InvalidOptions(m));
    if config.sources.is_empty() || config.kinds.is_empty() || config.rates.is_empty() {
        return bad("the study needs at least one graph, kind and rate".into());
    }
    if let Some(r) = config.rates.iter().find(|r| !(**r >= 0.0 && **r < 1.0)) {
        return bad(format!("--rates must be in [0, 1) (got {r})"));
    }
    if config.seeds == 0 {
        return bad("--seeds must be at least 1".into());
    }
    Ok(())
}

/// The clean graph, its ground truth (Cities), certified optimum and plain-solve seconds.
struct Clean {
    graph: PoseGraph,
    truth: Option<Vec<Pose>>,
    optimum: Vec<Pose>,
    objective: f64,
    seconds: f64,
}

fn clean(source: &Source) -> Result<Clean, Error> {
    let (graph, truth) = match source {
        Source::File(_, path) => (cplsync::io::read_graph(path)?.0, None),
        Source::City(_, options) => {
            let s = simulate_city(options)?;
            (s.graph, Some(s.truth))
        }
    };
    let t = Instant::now();
    let solution = cplsync::solve(&graph, &Options::default())?;
    let seconds = t.elapsed().as_secs_f64();
    if !solution.report.certified {
        eprintln!("warning: the clean optimum of {} is not certified", source.name());
    }
    Ok(Clean { objective: solution.report.objective, optimum: solution.poses, truth, graph, seconds })
}

fn trial(source: &Source, clean: &Clean, kind: OutlierKind, rate: f64, seed: u64, tls: &TlsOptions) -> Row {
    let mut row = Row {
        graph: source.name().to_string(),
        kind: kind.name(),
        rate,
        seed,
        n: clean.graph.n(),
        m: clean.graph.m(),
        outliers: 0,
        precision: f64::NAN,
        recall: f64::NAN,
        outliers_kept: 0,
        inliers_lost: 0,
        clean_ratio: f64::NAN,
        tls_ratio: f64::NAN,
        ate_t: f64::NAN,
        ate_r: f64::NAN,
        ate_t_truth: f64::NAN,
        certified: false,
        steps_certified: false,
        gnc_solves: 0,
        seconds: f64::NAN,
        plain_seconds: clean.seconds,
        error: String::new(),
    };
    if let Err(e) = run_trial(clean, kind, rate, seed, tls, &mut row) {
        row.error = e.to_string();
    }
    row
}

fn run_trial(clean: &Clean, kind: OutlierKind, rate: f64, seed: u64, tls: &TlsOptions, row: &mut Row) -> Result<(), Error> {
    let corrupted = add_outliers(&clean.graph, &clean.optimum, &OutlierOptions { rate, kind, seed, ..OutlierOptions::default() })?;
    row.m = corrupted.graph.m();
    row.outliers = corrupted.outliers;
    let tls = tls.clone();
    let known = tls.known(&corrupted.graph);
    let truth_tls = tls_objective(&residuals(&corrupted.graph, &clean.optimum), &known, tls.threshold);
    let options = Options { robust: Robust::Tls(tls), ..Options::default() };
    let t = Instant::now();
    let solution = cplsync::solve(&corrupted.graph, &options)?;
    row.seconds = t.elapsed().as_secs_f64();
    let robust = solution.report.robust.as_ref().ok_or_else(|| Error::Numerical("no robust report".into()))?;
    let truth = &corrupted.inlier;
    let d = cplsync::eval::detection(truth, &robust.inlier)?;
    (row.precision, row.recall) = (d.precision, d.recall);
    (row.outliers_kept, row.inliers_lost) = (d.false_negatives, d.false_positives);
    let f: f64 = residuals(&clean.graph, &solution.poses).iter().sum();
    row.clean_ratio = f / clean.objective;
    row.tls_ratio = robust.tls_objective / truth_tls;
    let ate = cplsync::eval::ate(&solution.poses, &clean.optimum)?;
    (row.ate_t, row.ate_r) = (ate.translation_rmse, ate.rotation_rmse);
    if let Some(truth) = &clean.truth {
        row.ate_t_truth = cplsync::eval::ate(&solution.poses, truth)?.translation_rmse;
    }
    row.certified = solution.report.certified;
    row.steps_certified = robust.steps_certified;
    row.gnc_solves = robust.iterations;
    Ok(())
}

/// Runs every trial, graph by graph (each clean graph solved once), one after the other.
pub fn run(config: &Config, progress: bool) -> Result<Vec<Row>, Error> {
    let mut rows = Vec::new();
    let total = config.sources.len() * config.kinds.len() * config.rates.len() * config.seeds;
    let bar = progress.then(|| crate::progress::Progress::new(total, "trials"));
    let tls = config.tls();
    for source in &config.sources {
        let clean = clean(source)?;
        for &kind in &config.kinds {
            for &rate in &config.rates {
                for k in 0..config.seeds {
                    let row = trial(source, &clean, kind, rate, config.seed + k as u64, &tls);
                    if let Some(bar) = &bar {
                        bar.finish_one(&format!(
                            "{} {} {:.1} seed {}: precision {:.4} recall {:.4} clean ratio {:.6} certified {} {:.2} s{}",
                            row.graph,
                            row.kind,
                            row.rate,
                            row.seed,
                            row.precision,
                            row.recall,
                            row.clean_ratio,
                            row.certified,
                            row.seconds,
                            if row.error.is_empty() { String::new() } else { format!(" ERROR {}", row.error) }
                        ));
                    }
                    rows.push(row);
                }
            }
        }
    }
    Ok(rows)
}

/// Per (graph, kind, rate): medians over seeds.
#[derive(Clone, Debug)]
pub struct Summary {
    pub graph: String,
    pub kind: &'static str,
    pub rate: f64,
    pub trials: usize,
    pub errors: usize,
    pub outliers: f64,
    pub precision: f64,
    pub recall: f64,
    pub successes: usize,
    pub clean_ratio: f64,
    pub clean_ratio_max: f64,
    /// Trials whose TLS objective is at most the true inliers' ([`Row::tls_ratio`] <= 1).
    pub tls_at_most_truth: usize,
    pub ate_t: f64,
    pub ate_t_truth: f64,
    pub certified: usize,
    pub steps_certified: usize,
    pub gnc_solves: f64,
    pub seconds: f64,
    pub time_ratio: f64,
}

pub fn summarize(rows: &[Row]) -> Vec<Summary> {
    let mut keys: Vec<(String, &'static str, f64)> = Vec::new();
    for r in rows {
        if !keys.iter().any(|k| k.0 == r.graph && k.1 == r.kind && k.2 == r.rate) {
            keys.push((r.graph.clone(), r.kind, r.rate));
        }
    }
    keys.into_iter()
        .map(|(graph, kind, rate)| {
            let group: Vec<&Row> = rows.iter().filter(|r| r.graph == graph && r.kind == kind && r.rate == rate).collect();
            let ok: Vec<&Row> = group.iter().copied().filter(|r| r.error.is_empty()).collect();
            let median = |f: fn(&Row) -> f64| quantile(&ok.iter().map(|r| f(r)).collect::<Vec<_>>(), 0.5);
            Summary {
                graph,
                kind,
                rate,
                trials: group.len(),
                errors: group.len() - ok.len(),
                outliers: median(|r| r.outliers as f64),
                precision: median(|r| r.precision),
                recall: median(|r| r.recall),
                successes: group.iter().filter(|r| r.succeeded()).count(),
                clean_ratio: median(|r| r.clean_ratio),
                clean_ratio_max: ok.iter().map(|r| r.clean_ratio).fold(f64::NAN, f64::max),
                tls_at_most_truth: ok.iter().filter(|r| r.tls_ratio <= 1.0 + TLS_TOLERANCE).count(),
                ate_t: median(|r| r.ate_t),
                ate_t_truth: median(|r| r.ate_t_truth),
                certified: ok.iter().filter(|r| r.certified).count(),
                steps_certified: ok.iter().filter(|r| r.steps_certified).count(),
                gnc_solves: median(|r| r.gnc_solves as f64),
                seconds: median(|r| r.seconds),
                time_ratio: median(|r| r.seconds / r.plain_seconds),
            }
        })
        .collect()
}

/// Where a (graph, kind) breaks down over the rates studied.
#[derive(Clone, Debug, PartialEq)]
pub struct Breakdown {
    pub graph: String,
    pub kind: &'static str,
    /// The first rate at which some trial failed (`None`: none did).
    pub first_failure: Option<f64>,
    /// The first rate at which some trial's TLS objective was above the true inliers' (or the
    /// solve failed): the search's failure, not the objective's (`None`: none).
    pub first_search_failure: Option<f64>,
    /// The highest rate studied.
    pub highest: f64,
}

/// Per (graph, kind), in the order of `summary`: its [`Breakdown`].
pub fn breakdown(summary: &[Summary]) -> Vec<Breakdown> {
    let mut out: Vec<Breakdown> = Vec::new();
    for s in summary {
        if !out.iter().any(|o| o.graph == s.graph && o.kind == s.kind) {
            let mut rates: Vec<&Summary> = summary.iter().filter(|t| t.graph == s.graph && t.kind == s.kind).collect();
            rates.sort_by(|a, b| a.rate.total_cmp(&b.rate));
            out.push(Breakdown {
                graph: s.graph.clone(),
                kind: s.kind,
                first_failure: rates.iter().find(|t| t.successes < t.trials).map(|t| t.rate),
                first_search_failure: rates.iter().find(|t| t.tls_at_most_truth < t.trials).map(|t| t.rate),
                highest: rates.last().map_or(0.0, |t| t.rate),
            });
        }
    }
    out
}

pub fn results_tsv(rows: &[Row]) -> String {
    let mut s = String::from(
        "graph\tkind\trate\tseed\tn\tm\toutliers\tprecision\trecall\toutliers_kept\tinliers_lost\tclean_ratio\ttls_ratio\tate_t\tate_r\tate_t_truth\tcertified\tsteps_certified\tgnc_solves\tseconds\tplain_seconds\terror\n",
    );
    for r in rows {
        let fields = [
            r.graph.clone(),
            r.kind.to_string(),
            r.rate.to_string(),
            r.seed.to_string(),
            r.n.to_string(),
            r.m.to_string(),
            r.outliers.to_string(),
            format!("{:.6}", r.precision),
            format!("{:.6}", r.recall),
            r.outliers_kept.to_string(),
            r.inliers_lost.to_string(),
            format!("{:.9}", r.clean_ratio),
            format!("{:.9}", r.tls_ratio),
            format!("{:.6e}", r.ate_t),
            format!("{:.6e}", r.ate_r),
            if r.ate_t_truth.is_nan() { String::new() } else { format!("{:.6e}", r.ate_t_truth) },
            r.certified.to_string(),
            r.steps_certified.to_string(),
            r.gnc_solves.to_string(),
            format!("{:.4}", r.seconds),
            format!("{:.4}", r.plain_seconds),
            r.error.replace(['\t', '\n'], " "),
        ];
        s.push_str(&fields.join("\t"));
        s.push('\n');
    }
    s
}

pub fn summary_table(rows: &[Summary]) -> String {
    let mut s = String::from(
        "| graph | kind | rate | outliers | trials | succeeded | precision | recall | clean ratio (median / max) | TLS <= truth's | ATE vs clean opt. | ATE vs truth | final certified | every step certified | GNC solves | s | x plain solve |\n\
         |---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let g = |v: f64| if v.is_finite() { crate::plot::significant(v, 4) } else { "-".into() };
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {:.0} | {}{} | {} | {:.4} | {:.4} | {} / {} | {}/{} | {} | {} | {}/{} | {}/{} | {:.0} | {:.3} | {:.1} |\n",
            r.graph,
            r.kind,
            r.rate,
            r.outliers,
            r.trials,
            if r.errors > 0 { format!(" ({} failed)", r.errors) } else { String::new() },
            r.successes,
            r.precision,
            r.recall,
            g(r.clean_ratio),
            g(r.clean_ratio_max),
            r.tls_at_most_truth,
            r.trials - r.errors,
            g(r.ate_t),
            g(r.ate_t_truth),
            r.certified,
            r.trials - r.errors,
            r.steps_certified,
            r.trials - r.errors,
            r.gnc_solves,
            r.seconds,
            r.time_ratio,
        ));
    }
    s
}

pub fn summary_markdown(config: &Config, summary: &[Summary], wall_seconds: f64) -> String {
    let mut breakdown_table =
        String::from("| graph | kind | first failing rate | first rate with TLS above the truth's |\n|---|---|---|---|\n");
    for b in breakdown(summary) {
        let text = |rate: Option<f64>| match rate {
            Some(r) => format!("{r}"),
            None => format!("none up to {}", b.highest),
        };
        breakdown_table.push_str(&format!("| {} | {} | {} | {} |\n", b.graph, b.kind, text(b.first_failure), text(b.first_search_failure)));
    }
    format!(
        "# Robust solve against wrong loop closures\n\n\
         Graphs: {}; kinds: {}; rates: {:?}; {} seeds per (graph, kind, rate) (seed {} + k). \
         `cplsync solve --robust tls` with its defaults (threshold: the chi-square(3) quantile at \
         0.99, odometry known, calibration on), weight floor {:e}{}. {:.1} s in all.\n\n\
         {}\n\
         A trial succeeds when every outlier is rejected and the clean graph's objective at the \
         returned poses is at most {SUCCESS_RATIO} times its certified optimum (clean ratio). \
         TLS <= truth's: trials whose TLS objective is at most that of the true inliers at \
         their (clean) optimum: where such a trial fails, TLS at this threshold prefers the \
         wrong answer, and no search would do better. \
         Precision and recall: positive = outlier. ATE: translation RMSE after the best SE(2) \
         alignment. final certified: least squares on the accepted edges certified; s: wall \
         seconds of the robust solve, x plain solve: over the plain solve of the clean graph \
         (medians over seeds).\n\n\
         ## Breakdown\n\n{}",
        config.sources.iter().map(|s| s.name()).collect::<Vec<_>>().join(", "),
        config.kinds.iter().map(|k| k.name()).collect::<Vec<_>>().join(", "),
        config.rates,
        config.seeds,
        config.seed,
        config.weight_floor,
        if config.latch_climbing { ", climbing latched after a failed climb (--latch-climbing)" } else { "" },
        wall_seconds,
        summary_table(summary),
        breakdown_table,
    )
}

/// `success.svg`: share of successful trials against the outlier rate, one panel per kind.
pub struct SuccessPlot<'a> {
    pub config: &'a Config,
    pub summary: &'a [Summary],
}

impl Picture for SuccessPlot<'_> {
    fn size(&self) -> (u32, u32) {
        (420 * self.config.kinds.len().max(1) as u32, 460)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let c = self.config;
        let title = format!("Robust solve: share of successful trials ({} seeds; every outlier rejected, clean ratio <= {SUCCESS_RATIO})", c.seeds);
        let area = root.titled(&title, ("sans-serif", 17)).map_err(draw_err)?;
        let panels = area.split_evenly((1, c.kinds.len().max(1)));
        let hi = c.rates.iter().cloned().fold(0.0, f64::max).max(0.1) + 0.05;
        for (panel, &kind) in panels.iter().zip(&c.kinds) {
            let mut chart = ChartBuilder::on(panel)
                .caption(kind.name(), ("sans-serif", 16))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(45)
                .build_cartesian_2d(0.0..hi, -0.02..1.05)
                .map_err(draw_err)?;
            chart
                .configure_mesh()
                .x_desc("outlier rate")
                .y_desc("success")
                .label_style(("sans-serif", 13))
                .light_line_style(BLACK.mix(0.04))
                .draw()
                .map_err(draw_err)?;
            for (k, source) in c.sources.iter().enumerate() {
                let col = PALETTE[k % PALETTE.len()];
                let mut points: Vec<(f64, f64)> = self
                    .summary
                    .iter()
                    .filter(|s| s.graph == source.name() && s.kind == kind.name() && s.trials > 0)
                    .map(|s| (s.rate, s.successes as f64 / s.trials as f64))
                    .collect();
                points.sort_by(|a, b| a.0.total_cmp(&b.0));
                chart
                    .draw_series(LineSeries::new(points.clone(), col.stroke_width(2)))
                    .map_err(draw_err)?
                    .label(source.name().to_string())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
                chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, col.filled()))).map_err(draw_err)?;
            }
            legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
        }
        Ok(())
    }
}

/// Writes `results.tsv`, `summary.md` and `success.svg` (and `.png`) into `dir`, atomically.
pub fn write_outputs(dir: &Path, config: &Config, rows: &[Row], wall_seconds: f64) -> Result<Outputs, Error> {
    let summary = summarize(rows);
    let mut files = Vec::new();
    write_text(dir, "results.tsv", &results_tsv(rows), &mut files)?;
    write_text(dir, "summary.md", &summary_markdown(config, &summary, wall_seconds), &mut files)?;
    for name in ["success.svg", "success.png"] {
        let path = dir.join(name);
        crate::plot::save(&SuccessPlot { config, summary: &summary }, &path)?;
        files.push(path);
    }
    Ok(Outputs { files, table: summary_table(&summary) })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(graph: &str, rate: f64, successes: usize, tls_at_most_truth: usize) -> Summary {
        Summary {
            graph: graph.into(),
            kind: "random",
            rate,
            trials: 3,
            errors: 0,
            outliers: 0.0,
            precision: 1.0,
            recall: 1.0,
            successes,
            clean_ratio: 1.0,
            clean_ratio_max: 1.0,
            tls_at_most_truth,
            ate_t: 0.0,
            ate_t_truth: f64::NAN,
            certified: 3,
            steps_certified: 3,
            gnc_solves: 0.0,
            seconds: 0.0,
            time_ratio: 0.0,
        }
    }

    #[test]
    fn breakdown_separates_the_objectives_failures_from_the_searchs() {
        // Rates out of order: the first failure is at 0.3 (the objective's: TLS <= truth in
        // every trial), the search's first at 0.7; a graph without failures says none.
        let rows = [
            summary("a", 0.7, 1, 2),
            summary("a", 0.1, 3, 3),
            summary("a", 0.5, 2, 3),
            summary("a", 0.3, 2, 3),
            summary("b", 0.1, 3, 3),
            summary("b", 0.9, 3, 3),
        ];
        let b = breakdown(&rows);
        assert_eq!(b.len(), 2);
        assert_eq!((b[0].graph.as_str(), b[0].first_failure, b[0].first_search_failure, b[0].highest), ("a", Some(0.3), Some(0.7), 0.7));
        assert_eq!((b[1].graph.as_str(), b[1].first_failure, b[1].first_search_failure, b[1].highest), ("b", None, None, 0.9));
    }
}
