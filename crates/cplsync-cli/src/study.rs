//! `cplsync study tightness`: the paper's Fig. 3 (Section VII-B). For a series of angular
//! RMSEs, simulate K City graphs each, solve every graph with each relaxation, and record whether
//! the relaxation recovered the optimum exactly.
//!
//! # What is recorded
//! The paper's relative suboptimality bound is $(f(\hat x) - f_{\text{SDP}})/f_{\text{SDP}}$ with
//! $\hat x$ the rounded solution: here `Report.rounded_objective` and `Report.lower_bound`
//! (`relative_gap`). It compares with the SDP *optimum* when the staircase's last verification
//! proved $S \succeq -\eta I$ (`sdp_optimal`). When it did not (the staircase stopped at
//! `--max-rank`, or found no descent from a saddle), the SDP optimum is still bracketed:
//! `lower_bound` (the value of a feasible point) is above it and `Report.dual_bound` below it, so
//! the paper's bound lies between `relative_gap` and `relative_gap_upper`
//! $= (f(\hat x) - \text{dual bound})/\text{dual bound}$. Each trial gets one `outcome`:
//!
//! | outcome | meaning |
//! |---|---|
//! | `exact` | exact recovery: SDP optimum proven and `relative_gap` < 1e-6, or (not proven) `relative_gap_upper` < 1e-6 |
//! | `gap` | not recovered: `relative_gap` >= 1e-6 (then the paper's bound is too, proven or not) |
//! | `unverified` | SDP optimum not proven and the bracket straddles 1e-6: undetermined |
//! | `error` | the solve failed numerically (message in `error`) |
//!
//! The success rate is `exact / trials`: undetermined trials count as failures and are counted
//! apart in the summary. Medians of `relative_gap` and the objectives are over the trials with a
//! proven SDP optimum. The rigorous bound of the returned (possibly refined) poses,
//! `relative_suboptimality_bound` $= (f - \text{dual bound})/f$, is recorded too.
//!
//! Trials run in parallel (rayon, one thread per solve); seeds depend only on (rmse, trial), every
//! relaxation solves the same graph, and rows are sorted before writing, so the files (except the
//! timings) do not depend on scheduling.

use std::path::{Path, PathBuf};

use cplsync::simulate::tightness::run_trial;
pub use cplsync::simulate::tightness::{Trial, TrialSettings, EXACT_THRESHOLD};
use cplsync::{io, Error, Relaxation};
use plotters::coord::Shift;
use plotters::prelude::*;
use rayon::prelude::*;

use crate::plot::{draw_err, DrawResult, Picture};
use crate::progress::Progress;

/// Bounds below this are drawn at it on the log-scale panel.
const LOG_FLOOR: f64 = 1e-16;

/// Settings of one study.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Config {
    pub rmse: Vec<f64>,
    pub trials: usize,
    pub poses: usize,
    pub grid: usize,
    pub loop_probability: f64,
    pub tau: f64,
    pub relaxations: Vec<Relaxation>,
    pub max_rank: usize,
    pub seed: u64,
    /// Parallel trials (threads of the rayon pool).
    pub jobs: usize,
}

/// Per (rmse, relaxation) statistics.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    pub rmse: f64,
    pub relaxation: Relaxation,
    pub trials: usize,
    pub exact: usize,
    pub success_rate: f64,
    pub not_tight: usize,
    pub unverified: usize,
    pub errors: usize,
    pub certified: usize,
    pub gap_median: f64,
    pub gap_p10: f64,
    pub gap_p90: f64,
    pub gap_min: f64,
    pub gap_max: f64,
    pub rounded_objective_median: f64,
    pub relaxed_objective_median: f64,
    pub rank_max: usize,
    pub seconds_median: f64,
}

/// The name of a relaxation in tables and legends.
pub fn relaxation_name(r: Relaxation) -> &'static str {
    match r {
        Relaxation::Complex => "complex",
        Relaxation::Matrix => "matrix",
    }
}

/// The default RMSE series: 0.05, 0.10, ..., 0.35 rad. By 0.35 rad the complex relaxation is
/// tight in few trials and the matrix one in none; beyond it the matrix relaxation's staircase
/// climbs to rank 8 and more (about a minute per 3000-pose graph), so the default stops there to
/// stay under half an hour; `--rmse` goes further.
pub fn default_rmse() -> Vec<f64> {
    (1..=7).map(|k| (5 * k) as f64 / 100.0).collect()
}

/// Checks the settings.
pub fn check(config: &Config) -> Result<(), Error> {
    let bad = |m: String| Err(Error::InvalidOptions(m));
    if config.rmse.is_empty() {
        return bad("--rmse needs at least one value".into());
    }
    if let Some(r) = config.rmse.iter().find(|r| !(**r > 0.0 && **r < 1.8)) {
        return bad(format!("angular RMSEs must be in (0, 1.8) rad (got {r})"));
    }
    if config.trials == 0 {
        return bad("--trials must be at least 1".into());
    }
    if config.relaxations.is_empty() {
        return bad("--relaxations needs at least one of complex, matrix".into());
    }
    if config.jobs == 0 {
        return bad("--jobs must be at least 1".into());
    }
    Ok(())
}

impl Config {
    /// The settings every trial shares.
    pub fn trial_settings(&self) -> TrialSettings {
        TrialSettings {
            poses: self.poses,
            grid: self.grid,
            loop_probability: self.loop_probability,
            tau: self.tau,
            relaxations: self.relaxations.clone(),
            max_rank: self.max_rank,
            seed: self.seed,
        }
    }
}

/// Runs every trial; rows sorted by (rmse, trial, relaxation as listed).
pub fn run(config: &Config, progress: bool) -> Result<Vec<Trial>, Error> {
    check(config)?;
    let tasks: Vec<(f64, usize)> =
        config.rmse.iter().flat_map(|&r| (0..config.trials).map(move |t| (r, t))).collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(config.jobs)
        .build()
        .map_err(|e| Error::InvalidOptions(format!("cannot start {} threads: {e}", config.jobs)))?;
    let settings = config.trial_settings();
    let bar = progress.then(|| Progress::new(tasks.len(), "graphs"));
    let results: Vec<Vec<Trial>> = pool.install(|| {
        tasks
            .par_iter()
            .map(|&(rmse, trial)| {
                let rows = run_trial(&settings, rmse, trial)?;
                if let Some(bar) = &bar {
                    let what: Vec<String> = rows
                        .iter()
                        .map(|r| format!("{} {} (rank {}, {:.1} s)", relaxation_name(r.relaxation), r.outcome, r.rank, r.seconds))
                        .collect();
                    bar.finish_one(&format!("rmse {rmse:.3} trial {trial}: {}", what.join(", ")));
                }
                Ok(rows)
            })
            .collect::<Result<_, Error>>()
    })?;
    let mut rows: Vec<Trial> = results.into_iter().flatten().collect();
    let order = |r: Relaxation| config.relaxations.iter().position(|&x| x == r).unwrap_or(usize::MAX);
    rows.sort_by(|a, b| {
        a.rmse.total_cmp(&b.rmse).then(a.trial.cmp(&b.trial)).then(order(a.relaxation).cmp(&order(b.relaxation)))
    });
    Ok(rows)
}

/// The `q`-quantile (linear interpolation) of `v`; NaN when empty.
pub(crate) fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let pos = q * (s.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    s[lo] + (s[hi] - s[lo]) * (pos - lo as f64)
}

/// Per (rmse, relaxation) statistics, in the order of the config.
pub fn summarize(config: &Config, rows: &[Trial]) -> Vec<Summary> {
    let mut out = Vec::new();
    for &rmse in &config.rmse {
        for &relaxation in &config.relaxations {
            let these: Vec<&Trial> = rows.iter().filter(|r| r.rmse == rmse && r.relaxation == relaxation).collect();
            let proven: Vec<&Trial> = these.iter().copied().filter(|r| r.sdp_optimal).collect();
            let count = |o: &str| these.iter().filter(|r| r.outcome == o).count();
            let gaps: Vec<f64> = proven.iter().map(|r| r.relative_gap).collect();
            let exact = count("exact");
            out.push(Summary {
                rmse,
                relaxation,
                trials: these.len(),
                exact,
                success_rate: if these.is_empty() { f64::NAN } else { exact as f64 / these.len() as f64 },
                not_tight: count("gap"),
                unverified: count("unverified"),
                errors: count("error"),
                certified: these.iter().filter(|r| r.certified).count(),
                gap_median: quantile(&gaps, 0.5),
                gap_p10: quantile(&gaps, 0.1),
                gap_p90: quantile(&gaps, 0.9),
                gap_min: quantile(&gaps, 0.0),
                gap_max: quantile(&gaps, 1.0),
                rounded_objective_median: quantile(&proven.iter().map(|r| r.rounded_objective).collect::<Vec<_>>(), 0.5),
                relaxed_objective_median: quantile(&proven.iter().map(|r| r.relaxed_objective).collect::<Vec<_>>(), 0.5),
                rank_max: these.iter().map(|r| r.rank).max().unwrap_or(0),
                seconds_median: quantile(&these.iter().map(|r| r.seconds).collect::<Vec<_>>(), 0.5),
            });
        }
    }
    out
}

const TRIAL_COLUMNS: &str = "rmse\ttrial\tseed\trelaxation\tkappa\tn\tm\toutcome\texact_recovery\tsdp_optimal\trelative_gap\trelative_gap_upper\trounded_objective\trelaxed_objective\tobjective\trelative_suboptimality_bound\tcertified\trank\titerations\tseconds\terror";

/// The per-trial table as TSV (numbers at full precision).
pub fn trials_tsv(rows: &[Trial]) -> String {
    let mut s = String::from(TRIAL_COLUMNS);
    s.push('\n');
    for r in rows {
        s.push_str(&format!(
            "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{:e}\t{:e}\t{}\t{}\t{}\t{:e}\t{}\t{}\t{}\t{:.3}\t{}\n",
            r.rmse,
            r.trial,
            r.seed,
            relaxation_name(r.relaxation),
            r.kappa,
            r.n,
            r.m,
            r.outcome,
            r.exact_recovery,
            r.sdp_optimal,
            r.relative_gap,
            r.relative_gap_upper,
            r.rounded_objective,
            r.relaxed_objective,
            r.objective,
            r.relative_suboptimality_bound,
            r.certified,
            r.rank,
            r.iterations,
            r.seconds,
            r.error.replace(['\t', '\n'], " ")
        ));
    }
    s
}

/// The per-RMSE summary as TSV.
pub fn summary_tsv(rows: &[Summary]) -> String {
    let mut s = String::from(
        "rmse\trelaxation\ttrials\texact\tsuccess_rate\tnot_tight\tunverified\terrors\tcertified\tgap_median\tgap_p10\tgap_p90\tgap_min\tgap_max\trounded_objective_median\trelaxed_objective_median\trank_max\tseconds_median\n",
    );
    for r in rows {
        s.push_str(&format!(
            "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{:.3e}\t{:.3e}\t{:.3e}\t{:.3e}\t{:.3e}\t{}\t{}\t{}\t{:.3}\n",
            r.rmse,
            relaxation_name(r.relaxation),
            r.trials,
            r.exact,
            r.success_rate,
            r.not_tight,
            r.unverified,
            r.errors,
            r.certified,
            r.gap_median,
            r.gap_p10,
            r.gap_p90,
            r.gap_min,
            r.gap_max,
            r.rounded_objective_median,
            r.relaxed_objective_median,
            r.rank_max,
            r.seconds_median
        ));
    }
    s
}

/// A markdown table of the summary (printed to stderr at the end of a study).
pub fn summary_markdown(rows: &[Summary]) -> String {
    let mut s = String::from(
        "| RMSE (rad) | relaxation | exact / trials | success | not tight | unverified | errors | median gap | max gap | median f rounded | median f SDP | max rank | median s |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {:.2} | {} | {} / {} | {:.2} | {} | {} | {} | {:.1e} | {:.1e} | {:.2} | {:.2} | {} | {:.1} |\n",
            r.rmse,
            relaxation_name(r.relaxation),
            r.exact,
            r.trials,
            r.success_rate,
            r.not_tight,
            r.unverified,
            r.errors,
            r.gap_median,
            r.gap_max,
            r.rounded_objective_median,
            r.relaxed_objective_median,
            r.rank_max,
            r.seconds_median
        ));
    }
    s
}

/// The three panels of Fig. 3.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Panel {
    /// (a) success rate of exact recovery vs angular RMSE.
    SuccessRate,
    /// (b) relative suboptimality bounds, log scale: median and 10-90 % spread.
    Bounds,
    /// (c) median objective values, rounded and relaxed.
    Objectives,
}

impl Panel {
    pub const ALL: [Panel; 3] = [Panel::SuccessRate, Panel::Bounds, Panel::Objectives];

    /// The file stem in the output directory.
    pub fn file_stem(self) -> &'static str {
        match self {
            Panel::SuccessRate => "fig3a_success_rate",
            Panel::Bounds => "fig3b_suboptimality_bounds",
            Panel::Objectives => "fig3c_objectives",
        }
    }
}

/// One panel of Fig. 3 as a picture.
pub struct PanelPlot<'a> {
    pub panel: Panel,
    pub config: &'a Config,
    pub summary: &'a [Summary],
}

fn colour(r: Relaxation) -> RGBColor {
    match r {
        Relaxation::Complex => RGBColor(31, 119, 180),
        Relaxation::Matrix => RGBColor(214, 39, 40),
    }
}

fn legend_name(r: Relaxation) -> &'static str {
    match r {
        Relaxation::Complex => "CPL-Sync (complex)",
        Relaxation::Matrix => "SE-Sync (matrix)",
    }
}

impl PanelPlot<'_> {
    fn series(&self, r: Relaxation) -> impl Iterator<Item = &Summary> + '_ {
        self.summary.iter().filter(move |s| s.relaxation == r)
    }

    fn x_range(&self) -> std::ops::Range<f64> {
        let hi = self.config.rmse.iter().cloned().fold(0.0, f64::max);
        0.0..hi * 1.08
    }
}

impl Picture for PanelPlot<'_> {
    fn size(&self) -> (u32, u32) {
        (900, 650)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let c = self.config;
        let mut subtitle =
            format!("City, n = {}, p = {}, tau = {}, {} trials per RMSE", c.poses, c.loop_probability, c.tau, c.trials);
        if self.panel != Panel::SuccessRate {
            subtitle.push_str("; over trials with a proven SDP optimum");
        }
        let (title, y_desc) = match self.panel {
            Panel::SuccessRate => ("(a) Exact recovery from the relaxation", "success rate"),
            Panel::Bounds => ("(b) Relative suboptimality bound (f rounded - f SDP) / f SDP", "relative bound"),
            Panel::Objectives => ("(c) Objective values (median)", "objective f"),
        };
        let area = root.titled(title, ("sans-serif", 22)).map_err(draw_err)?;
        let area = area.titled(&subtitle, ("sans-serif", 15)).map_err(draw_err)?;
        let mut builder = ChartBuilder::on(&area);
        builder.margin(18).x_label_area_size(50).y_label_area_size(90);
        let x_desc = "angular RMSE (rad)";
        let label_style = ("sans-serif", 16);
        match self.panel {
            Panel::SuccessRate => {
                let mut chart = builder.build_cartesian_2d(self.x_range(), -0.02..1.05).map_err(draw_err)?;
                chart
                    .configure_mesh()
                    .x_desc(x_desc)
                    .y_desc(y_desc)
                    .label_style(label_style)
                    .axis_desc_style(label_style)
                    .light_line_style(BLACK.mix(0.04))
                    .bold_line_style(BLACK.mix(0.15))
                    .draw()
                    .map_err(draw_err)?;
                for &r in &c.relaxations {
                    let pts: Vec<(f64, f64)> =
                        self.series(r).filter(|s| s.success_rate.is_finite()).map(|s| (s.rmse, s.success_rate)).collect();
                    let col = colour(r);
                    chart
                        .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
                        .map_err(draw_err)?
                        .label(legend_name(r))
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], col.stroke_width(2)));
                    chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, col.filled()))).map_err(draw_err)?;
                }
                legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
            }
            Panel::Bounds => {
                let finite = |v: f64| v.is_finite();
                let values: Vec<f64> = self
                    .summary
                    .iter()
                    .flat_map(|s| [s.gap_p10, s.gap_median, s.gap_p90, s.gap_max])
                    .filter(|v| finite(*v))
                    .map(|v| v.max(LOG_FLOOR))
                    .collect();
                let lo = values.iter().cloned().fold(EXACT_THRESHOLD, f64::min) / 10.0;
                let hi = values.iter().cloned().fold(EXACT_THRESHOLD, f64::max) * 10.0;
                let mut chart =
                    builder.build_cartesian_2d(self.x_range(), (lo.max(LOG_FLOOR / 10.0)..hi).log_scale()).map_err(draw_err)?;
                chart
                    .configure_mesh()
                    .x_desc(x_desc)
                    .y_desc(format!("{y_desc} (values < {LOG_FLOOR:e} drawn at it)"))
                    .y_label_formatter(&|v| format!("{v:.0e}"))
                    .label_style(label_style)
                    .axis_desc_style(label_style)
                    .light_line_style(BLACK.mix(0.04))
                    .bold_line_style(BLACK.mix(0.15))
                    .draw()
                    .map_err(draw_err)?;
                let (x0, x1) = (self.x_range().start, self.x_range().end);
                let grey = RGBColor(120, 120, 120);
                chart
                    .draw_series(DashedLineSeries::new(vec![(x0, EXACT_THRESHOLD), (x1, EXACT_THRESHOLD)], 8, 6, grey.stroke_width(1)))
                    .map_err(draw_err)?
                    .label("exact-recovery threshold 1e-6")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], grey.stroke_width(1)));
                let nr = c.relaxations.len() as f64;
                for (k, &r) in c.relaxations.iter().enumerate() {
                    let col = colour(r);
                    // Offset the relaxations slightly so their spreads do not hide each other.
                    let dx = (k as f64 - (nr - 1.0) / 2.0) * 0.006 * x1;
                    let rows: Vec<&Summary> = self.series(r).filter(|s| s.gap_median.is_finite()).collect();
                    let pts: Vec<(f64, f64)> = rows.iter().map(|s| (s.rmse + dx, s.gap_median.max(LOG_FLOOR))).collect();
                    chart
                        .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
                        .map_err(draw_err)?
                        .label(format!("{}: median, bar 10-90 %, x max", legend_name(r)))
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], col.stroke_width(2)));
                    chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, col.filled()))).map_err(draw_err)?;
                    chart
                        .draw_series(rows.iter().map(|s| {
                            PathElement::new(
                                vec![(s.rmse + dx, s.gap_p10.max(LOG_FLOOR)), (s.rmse + dx, s.gap_p90.max(LOG_FLOOR))],
                                col.stroke_width(2),
                            )
                        }))
                        .map_err(draw_err)?;
                    // Maxima as small crosses.
                    chart
                        .draw_series(rows.iter().map(|s| Cross::new((s.rmse + dx, s.gap_max.max(LOG_FLOOR)), 4, col.stroke_width(1))))
                        .map_err(draw_err)?;
                }
                legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
            }
            Panel::Objectives => {
                let values: Vec<f64> = self
                    .summary
                    .iter()
                    .flat_map(|s| [s.rounded_objective_median, s.relaxed_objective_median])
                    .filter(|v| v.is_finite())
                    .collect();
                let lo = values.iter().cloned().fold(f64::INFINITY, f64::min);
                let hi = values.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
                let pad = 0.05 * (hi - lo).max(1e-9 * hi.abs().max(1.0));
                let mut chart = builder.build_cartesian_2d(self.x_range(), (lo - pad)..(hi + pad)).map_err(draw_err)?;
                chart
                    .configure_mesh()
                    .x_desc(x_desc)
                    .y_desc(y_desc)
                    .label_style(label_style)
                    .axis_desc_style(label_style)
                    .light_line_style(BLACK.mix(0.04))
                    .bold_line_style(BLACK.mix(0.15))
                    .draw()
                    .map_err(draw_err)?;
                for &r in &c.relaxations {
                    let col = colour(r);
                    let rows: Vec<&Summary> = self.series(r).collect();
                    let rounded: Vec<(f64, f64)> = rows
                        .iter()
                        .filter(|s| s.rounded_objective_median.is_finite())
                        .map(|s| (s.rmse, s.rounded_objective_median))
                        .collect();
                    let relaxed: Vec<(f64, f64)> = rows
                        .iter()
                        .filter(|s| s.relaxed_objective_median.is_finite())
                        .map(|s| (s.rmse, s.relaxed_objective_median))
                        .collect();
                    chart
                        .draw_series(LineSeries::new(rounded.clone(), col.stroke_width(2)))
                        .map_err(draw_err)?
                        .label(format!("{}: rounded f(x)", legend_name(r)))
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], col.stroke_width(2)));
                    chart.draw_series(rounded.iter().map(|&p| Circle::new(p, 4, col.filled()))).map_err(draw_err)?;
                    chart
                        .draw_series(DashedLineSeries::new(relaxed.clone(), 7, 5, col.stroke_width(2)))
                        .map_err(draw_err)?
                        .label(format!("{}: relaxed f SDP", legend_name(r)))
                        .legend(move |(x, y)| {
                            // A dashed sample with the triangle marker, as drawn.
                            EmptyElement::at((x, y))
                                + PathElement::new(vec![(0, 0), (7, 0)], col.stroke_width(2))
                                + PathElement::new(vec![(17, 0), (24, 0)], col.stroke_width(2))
                                + TriangleMarker::new((12, 0), 5, col.stroke_width(1))
                        });
                    chart
                        .draw_series(relaxed.iter().map(|&p| TriangleMarker::new(p, 6, col.stroke_width(1))))
                        .map_err(draw_err)?;
                }
                legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
            }
        }
        Ok(())
    }
}

/// Draws the series labels of `chart` at `position` (the studies' legend style).
pub(crate) fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> DrawResult {
    chart
        .configure_series_labels()
        .position(position)
        .label_font(("sans-serif", 15))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .draw()
        .map_err(draw_err)
}

/// Everything a study writes, with its wall time.
pub struct Outputs {
    pub files: Vec<PathBuf>,
    pub summary: Vec<Summary>,
}

/// What the chi-square and robust studies wrote, and their summary table (markdown).
pub struct TableOutputs {
    pub files: Vec<PathBuf>,
    pub table: String,
}

/// The line colours of the studies' figures (one per series, cycled).
pub(crate) const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
];

/// Creates a study's output directory (if missing) and checks, before the study runs, that
/// `probe` can be written in it.
pub(crate) fn prepare_output(dir: &Path, probe: &str) -> Result<(), Error> {
    std::fs::create_dir_all(dir).map_err(|e| Error::Io { path: dir.to_path_buf(), source: e })?;
    io::check_writable(&dir.join(probe))
}

/// Writes `content` to `dir/name` atomically and appends the path to `files`.
pub(crate) fn write_text(dir: &Path, name: &str, content: &str, files: &mut Vec<PathBuf>) -> Result<(), Error> {
    let path = dir.join(name);
    io::write_atomic(&path, |w| w.write_all(content.as_bytes()).map_err(|source| Error::Io { path: path.clone(), source }))?;
    files.push(path);
    Ok(())
}

/// The settings, trials and wall time of a `trials.json` (as [`write_outputs`] writes it, or
/// `python -m cplsync.study tightness`); the settings are checked and every trial's RMSE and
/// relaxation must be among them.
pub fn read_trials(path: &Path) -> Result<(Config, Vec<Trial>, f64), Error> {
    #[derive(serde::Deserialize)]
    struct File {
        config: Config,
        #[serde(default)]
        wall_seconds: f64,
        trials: Vec<Trial>,
    }
    let text = std::fs::read_to_string(path).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?;
    let bad = |m: String| Error::InvalidOptions(format!("{}: {m}", path.display()));
    let mut file: File = serde_json::from_str(&text).map_err(|e| bad(format!("not a tightness study's trials.json ({e})")))?;
    // `jobs` only describes the run (0: unknown, e.g. the workers of a cluster).
    file.config.jobs = file.config.jobs.max(1);
    check(&file.config).map_err(|e| bad(e.to_string()))?;
    if let Some(t) = file.trials.iter().find(|t| !file.config.rmse.contains(&t.rmse) || !file.config.relaxations.contains(&t.relaxation)) {
        return Err(bad(format!("trial {} at rmse {} ({}) is not one of the settings' RMSEs and relaxations", t.trial, t.rmse, relaxation_name(t.relaxation))));
    }
    Ok((file.config, file.trials, file.wall_seconds))
}

/// Writes the tables and the panels into `dir` (created if missing), each file atomically.
pub fn write_outputs(dir: &Path, config: &Config, rows: &[Trial], wall_seconds: f64) -> Result<Outputs, Error> {
    let summary = summarize(config, rows);
    let mut files = Vec::new();
    let mut text = |name: &str, content: String| write_text(dir, name, &content, &mut files);
    text("trials.tsv", trials_tsv(rows))?;
    text("summary.tsv", summary_tsv(&summary))?;
    let json = serde_json::json!({
        "config": config,
        "exact_threshold": EXACT_THRESHOLD,
        "wall_seconds": wall_seconds,
        "trials": rows,
    });
    text("trials.json", serde_json::to_string_pretty(&json).map_err(|e| Error::Numerical(e.to_string()))? + "\n")?;
    for panel in Panel::ALL {
        let picture = PanelPlot { panel, config, summary: &summary };
        for ext in ["png", "svg"] {
            let path = dir.join(format!("{}.{ext}", panel.file_stem()));
            crate::plot::save(&picture, &path)?;
            files.push(path);
        }
    }
    Ok(Outputs { files, summary })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_rmses_are_the_decimal_values() {
        assert_eq!(default_rmse(), vec![0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35]);
    }

    #[test]
    fn quantiles_interpolate() {
        assert_eq!(quantile(&[3.0, 1.0, 2.0], 0.5), 2.0);
        assert_eq!(quantile(&[1.0, 2.0], 0.5), 1.5);
        assert_eq!(quantile(&[4.0, 1.0, 2.0, 3.0], 1.0), 4.0);
        assert!(quantile(&[], 0.5).is_nan());
    }
}
