//! `cplsync study chi2`: how far the isotropic model's certificate carries to g2o's chi-square
//! as the noise grows anisotropic and correlated. For every (anisotropy $A$, correlation $R$,
//! seed), simulate a City with [`CityNoise::Gaussian`] noise (information $I = \Sigma^{-1}$,
//! module [`cplsync::simulate`]), solve it with the default (isotropic) objective and with
//! [`Objective::Chi2`], and record both solves' chi-square and the certified lower bound.
//!
//! # What is recorded
//! `results.tsv` has one row per solve. `chi2` is g2o's chi-square of that solve's poses
//! (`Report.chi2`); `lower_bound` is the chi-square solve's certified bound
//! ([`cplsync::Chi2Gap::lower_bound`]), a bound on the minimum over all poses, so it is given on
//! both rows of a graph, and `relative_gap` $= (\chi^2 - \text{bound})/\chi^2$ is each row's own:
//! for the default solve it bounds how far its poses are from the chi-square optimum. The split
//! of the gap (`angle_term`, `dropped_information`, `minorant_gap`) and the minorant and
//! refinement times exist for the chi-square solve only (empty on the default rows). `seconds`
//! is the solve's wall time. `chi2_truth` is the chi-square of the true poses (about $3m$).
//!
//! Seed $k$ is `--seed` + $k$ for every $(A, R)$: the graphs of one seed share the path, the
//! loop closures and the standard normal draws, and differ only by $\Sigma$ (common random
//! numbers, so the curves over $A$ are not blurred by different graphs). $A = 1$, $R = 0$ is the
//! isotropic Gaussian model ($I = \operatorname{diag}(\tau, \tau, 1/\sigma_\theta^2)$), not the paper's von
//! Mises noise. Solves run one after the other (with the default threads) so that the times
//! are comparable.
//!
//! `summary.md` has the medians over seeds per $(A, R)$; `gap.svg` (and `gap.png`) draws the median relative
//! gap against $A$ on log-log axes, one line per $R$ (solid: the chi-square solve; dashed: the
//! default solve's poses against the same bound).

use std::path::Path;
use std::time::Instant;

use cplsync::simulate::{kappa_from_angular_rmse, simulate_city_with_noise, CityNoise, CityOptions};
use cplsync::{Error, Objective, Options};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plot::{draw_err, DrawResult, Picture};
use crate::study::{legend, quantile, write_text, TableOutputs as Outputs, PALETTE};

/// Relative gaps below this are drawn at it on the log scale.
const LOG_FLOOR: f64 = 1e-12;

/// Settings of one study.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Config {
    pub poses: usize,
    pub grid: usize,
    pub loop_probability: f64,
    pub tau: f64,
    pub angular_rmse: f64,
    pub anisotropy: Vec<f64>,
    pub correlation: Vec<f64>,
    pub seeds: usize,
    pub seed: u64,
}

/// One solve of one simulated graph (`None`: not applicable to this objective, or failed).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    pub anisotropy: f64,
    pub correlation: f64,
    pub seed_index: usize,
    pub seed: u64,
    /// `isotropic` (the default solve) or `chi2`.
    pub objective: &'static str,
    pub n: usize,
    pub m: usize,
    pub chi2_truth: f64,
    pub chi2: Option<f64>,
    pub lower_bound: Option<f64>,
    pub relative_gap: Option<f64>,
    pub angle_term: Option<f64>,
    pub dropped_information: Option<f64>,
    pub minorant_gap: Option<f64>,
    pub certified: bool,
    pub seconds: f64,
    pub minorant_seconds: Option<f64>,
    pub refine_seconds: Option<f64>,
    pub refine_iterations: Option<usize>,
    pub error: String,
}

/// Medians over seeds for one (anisotropy, correlation).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    pub anisotropy: f64,
    pub correlation: f64,
    pub seeds: usize,
    pub errors: usize,
    pub m: f64,
    pub chi2_truth: f64,
    pub chi2_default: f64,
    pub chi2_refined: f64,
    pub lower_bound: f64,
    pub relative_gap: f64,
    pub relative_gap_default: f64,
    pub angle_term: f64,
    pub dropped_information: f64,
    pub minorant_gap: f64,
    pub seconds_default: f64,
    pub seconds_chi2: f64,
}

/// Checks the settings (the simulator checks the rest before any work).
pub fn check(config: &Config) -> Result<(), Error> {
    let bad = |m: String| Err(Error::InvalidOptions(m));
    if config.anisotropy.is_empty() || config.correlation.is_empty() {
        return bad("--anisotropy and --correlation need at least one value each".into());
    }
    if let Some(a) = config.anisotropy.iter().find(|a| !(a.is_finite() && **a > 0.0)) {
        return bad(format!("--anisotropy values must be finite and positive (got {a})"));
    }
    if let Some(r) = config.correlation.iter().find(|r| !(r.abs() < 1.0)) {
        return bad(format!("--correlation values must be in (-1, 1) (got {r})"));
    }
    if config.seeds == 0 {
        return bad("--seeds must be at least 1".into());
    }
    if !(config.angular_rmse > 0.0 && config.angular_rmse < 1.8) {
        return bad(format!("--angular-rmse must be in (0, 1.8) rad (got {})", config.angular_rmse));
    }
    // Every graph's settings at once, before minutes of work.
    let opts = city_options(config, config.seed);
    for &a in &config.anisotropy {
        for &r in &config.correlation {
            cplsync::simulate::gaussian_noise_covariance(opts.tau, opts.kappa, a, r)?;
        }
    }
    if !(2..=cplsync::simulate::MAX_POSES).contains(&config.poses) {
        return bad(format!("--poses must be between 2 and {} (got {})", cplsync::simulate::MAX_POSES, config.poses));
    }
    Ok(())
}

fn city_options(config: &Config, seed: u64) -> CityOptions {
    CityOptions {
        grid: config.grid,
        poses: config.poses,
        loop_probability: config.loop_probability,
        tau: config.tau,
        kappa: kappa_from_angular_rmse(config.angular_rmse),
        seed,
    }
}

/// The two solves of one graph: the default's row, then the chi-square's.
fn solve_one(config: &Config, anisotropy: f64, correlation: f64, seed_index: usize) -> Result<[Row; 2], Error> {
    let seed = config.seed.wrapping_add(seed_index as u64);
    let sim = simulate_city_with_noise(&city_options(config, seed), CityNoise::Gaussian { anisotropy, correlation })?;
    let graph = &sim.graph;
    let blank = |objective| Row {
        anisotropy,
        correlation,
        seed_index,
        seed,
        objective,
        n: graph.n(),
        m: graph.m(),
        chi2_truth: cplsync::model::chi2::chi2(graph, &sim.truth),
        chi2: None,
        lower_bound: None,
        relative_gap: None,
        angle_term: None,
        dropped_information: None,
        minorant_gap: None,
        certified: false,
        seconds: 0.0,
        minorant_seconds: None,
        refine_seconds: None,
        refine_iterations: None,
        error: String::new(),
    };
    let (mut default, mut chi2) = (blank("isotropic"), blank("chi2"));
    let clock = Instant::now();
    match cplsync::solve(graph, &Options::default()) {
        Ok(s) => {
            default.chi2 = Some(s.report.chi2);
            default.certified = s.report.certified;
        }
        Err(e) if e.is_input_error() => return Err(e),
        Err(e) => default.error = e.to_string(),
    }
    default.seconds = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    match cplsync::solve(graph, &Options { objective: Objective::Chi2, ..Options::default() }) {
        Ok(s) => match &s.report.chi2_gap {
            Some(g) => {
                chi2.chi2 = Some(g.chi2);
                chi2.lower_bound = Some(g.lower_bound);
                chi2.relative_gap = Some(g.relative_gap);
                chi2.angle_term = Some(g.angle_term);
                chi2.dropped_information = Some(g.dropped_information);
                chi2.minorant_gap = Some(g.minorant_gap);
                chi2.certified = g.minorant_certified;
                chi2.minorant_seconds = Some(g.minorant_seconds);
                chi2.refine_seconds = Some(g.refine_seconds);
                chi2.refine_iterations = Some(g.refine_iterations);
            }
            None => chi2.error = "the chi-square solve reported no gap".into(),
        },
        Err(e) if e.is_input_error() => return Err(e),
        Err(e) => chi2.error = e.to_string(),
    }
    chi2.seconds = clock.elapsed().as_secs_f64();
    // The bound is on the minimum over all poses: it bounds the default solve's poses too.
    if let (Some(bound), Some(f)) = (chi2.lower_bound, default.chi2) {
        default.lower_bound = Some(bound);
        default.relative_gap = Some(if f > 0.0 { (f - bound).max(0.0) / f } else { 0.0 });
    }
    Ok([default, chi2])
}

/// Runs every graph, one after the other; rows in the order (anisotropy, correlation, seed) as
/// given, the default solve before the chi-square solve.
pub fn run(config: &Config, progress: bool) -> Result<Vec<Row>, Error> {
    check(config)?;
    let total = config.anisotropy.len() * config.correlation.len() * config.seeds;
    let mut rows = Vec::with_capacity(2 * total);
    let bar = progress.then(|| crate::progress::Progress::new(total, "graphs"));
    for &a in &config.anisotropy {
        for &r in &config.correlation {
            for k in 0..config.seeds {
                let pair = solve_one(config, a, r, k)?;
                if let Some(bar) = &bar {
                    let [d, c] = &pair;
                    bar.finish_one(&format!(
                        "A {a} R {r} seed {}: chi2 default {} ({:.2} s), refined {} ({:.2} s), relative gap {}",
                        d.seed,
                        show(d.chi2, 6),
                        d.seconds,
                        show(c.chi2, 6),
                        c.seconds,
                        show(c.relative_gap, 3),
                    ));
                }
                rows.extend(pair);
            }
        }
    }
    Ok(rows)
}

fn show(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".into(), |v| crate::plot::significant(v, digits))
}

/// Medians over the seeds (failed solves left out), in the order of the config.
pub fn summarize(config: &Config, rows: &[Row]) -> Vec<Summary> {
    let mut out = Vec::new();
    for &anisotropy in &config.anisotropy {
        for &correlation in &config.correlation {
            let these: Vec<&Row> =
                rows.iter().filter(|r| r.anisotropy == anisotropy && r.correlation == correlation).collect();
            let of = |objective: &'static str| these.iter().copied().filter(move |r| r.objective == objective);
            let median = |objective: &'static str, field: fn(&Row) -> Option<f64>| {
                quantile(&of(objective).filter_map(field).collect::<Vec<_>>(), 0.5)
            };
            out.push(Summary {
                anisotropy,
                correlation,
                seeds: of("chi2").count(),
                errors: these.iter().filter(|r| !r.error.is_empty()).count(),
                m: median("chi2", |r| Some(r.m as f64)),
                chi2_truth: median("chi2", |r| Some(r.chi2_truth)),
                chi2_default: median("isotropic", |r| r.chi2),
                chi2_refined: median("chi2", |r| r.chi2),
                lower_bound: median("chi2", |r| r.lower_bound),
                relative_gap: median("chi2", |r| r.relative_gap),
                relative_gap_default: median("isotropic", |r| r.relative_gap),
                angle_term: median("chi2", |r| r.angle_term),
                dropped_information: median("chi2", |r| r.dropped_information),
                minorant_gap: median("chi2", |r| r.minorant_gap),
                seconds_default: median("isotropic", |r| Some(r.seconds)),
                seconds_chi2: median("chi2", |r| Some(r.seconds)),
            });
        }
    }
    out
}

const COLUMNS: &str = "anisotropy\tcorrelation\tseed_index\tseed\tobjective\tn\tm\tchi2_truth\tchi2\tlower_bound\trelative_gap\tangle_term\tdropped_information\tminorant_gap\tcertified\tseconds\tminorant_seconds\trefine_seconds\trefine_iterations\terror";

/// The per-solve table as TSV (numbers at full precision; empty: not applicable or failed).
pub fn results_tsv(rows: &[Row]) -> String {
    let f = |v: Option<f64>| v.map_or_else(String::new, |v| v.to_string());
    let mut s = String::from(COLUMNS);
    s.push('\n');
    for r in rows {
        let fields = [
            r.anisotropy.to_string(),
            r.correlation.to_string(),
            r.seed_index.to_string(),
            r.seed.to_string(),
            r.objective.to_string(),
            r.n.to_string(),
            r.m.to_string(),
            r.chi2_truth.to_string(),
            f(r.chi2),
            f(r.lower_bound),
            f(r.relative_gap),
            f(r.angle_term),
            f(r.dropped_information),
            f(r.minorant_gap),
            r.certified.to_string(),
            format!("{:.3}", r.seconds),
            r.minorant_seconds.map_or_else(String::new, |v| format!("{v:.3}")),
            r.refine_seconds.map_or_else(String::new, |v| format!("{v:.3}")),
            r.refine_iterations.map_or_else(String::new, |v| v.to_string()),
            r.error.replace(['\t', '\n'], " "),
        ];
        s.push_str(&fields.join("\t"));
        s.push('\n');
    }
    s
}

/// The summary as a markdown table.
pub fn summary_table(rows: &[Summary]) -> String {
    let mut s = String::from(
        "| A | R | seeds | m | chi2 truth | chi2 default | chi2 refined | lower bound | rel. gap | rel. gap default | angle term | dropped information | minorant gap | s default | s chi2 |\n\
         |---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let g = |v: f64, d: usize| if v.is_finite() { crate::plot::significant(v, d) } else { "-".into() };
    let e = |v: f64| if v.is_finite() { format!("{v:.2e}") } else { "-".into() };
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {}{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.2} | {:.2} |\n",
            r.anisotropy,
            r.correlation,
            r.seeds,
            if r.errors > 0 { format!(" ({} failed)", r.errors) } else { String::new() },
            if r.m.is_finite() { format!("{:.0}", r.m) } else { "-".into() },
            g(r.chi2_truth, 6),
            g(r.chi2_default, 6),
            g(r.chi2_refined, 6),
            g(r.lower_bound, 6),
            e(r.relative_gap),
            e(r.relative_gap_default),
            e(r.angle_term),
            g(r.dropped_information, 4),
            e(r.minorant_gap),
            r.seconds_default,
            r.seconds_chi2,
        ));
    }
    s
}

/// `summary.md`: the settings, the table and what its columns are.
pub fn summary_markdown(config: &Config, rows: &[Summary], wall_seconds: f64) -> String {
    format!(
        "# Chi-square gap against noise anisotropy\n\n\
         City graphs: {} poses, grid {}, loop-closure probability {}, tau {}, angular RMSE {} rad, \
         Gaussian noise in g2o's error coordinates with information = inverse covariance; \
         {} seeds per (A, R) (seed {} + k, shared by every (A, R)). Medians over seeds; {:.1} s in all.\n\n\
         {}\n\
         A: forward / lateral translational variance; R: correlation of the lateral and angle errors. \
         chi2 default: g2o's chi-square of the default (isotropic) solve's poses; chi2 refined: of the \
         chi2 solve's poses; lower bound: the certified bound on the chi-square minimum; rel. gap: \
         (chi2 refined - bound) / chi2 refined, which splits into angle term + dropped information + \
         minorant gap; rel. gap default: (chi2 default - bound) / chi2 default; s: wall seconds per solve.\n",
        config.poses,
        config.grid,
        config.loop_probability,
        config.tau,
        config.angular_rmse,
        config.seeds,
        config.seed,
        wall_seconds,
        summary_table(rows)
    )
}

/// `gap.svg`: median relative gap against anisotropy, log-log, one line per correlation.
pub struct GapPlot<'a> {
    pub config: &'a Config,
    pub summary: &'a [Summary],
}

impl Picture for GapPlot<'_> {
    fn size(&self) -> (u32, u32) {
        (900, 650)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let c = self.config;
        let area = root.titled("Certified chi-square gap against noise anisotropy", ("sans-serif", 22)).map_err(draw_err)?;
        let subtitle = format!(
            "City, n = {}, tau = {}, angular RMSE {} rad, median of {} seeds; relative gap (chi2 - bound) / chi2",
            c.poses, c.tau, c.angular_rmse, c.seeds
        );
        let area = area.titled(&subtitle, ("sans-serif", 15)).map_err(draw_err)?;
        let gaps: Vec<f64> = self
            .summary
            .iter()
            .flat_map(|s| [s.relative_gap, s.relative_gap_default])
            .filter(|v| v.is_finite())
            .map(|v| v.max(LOG_FLOOR))
            .collect();
        let lo = gaps.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = gaps.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let (lo, hi) = if lo.is_finite() { (lo / 3.0, hi * 3.0) } else { (LOG_FLOOR, 1.0) };
        let a_lo = c.anisotropy.iter().cloned().fold(f64::INFINITY, f64::min) / 1.3;
        let a_hi = c.anisotropy.iter().cloned().fold(f64::NEG_INFINITY, f64::max) * 1.3;
        let mut chart = ChartBuilder::on(&area)
            .margin(18)
            .x_label_area_size(50)
            .y_label_area_size(90)
            .build_cartesian_2d((a_lo..a_hi).log_scale(), (lo..hi).log_scale())
            .map_err(draw_err)?;
        let label_style = ("sans-serif", 16);
        chart
            .configure_mesh()
            .x_desc("anisotropy A (forward / lateral variance)")
            .y_desc(format!("relative gap (below {LOG_FLOOR:e} drawn at it)"))
            .x_label_formatter(&|v| crate::plot::significant(*v, 2))
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .label_style(label_style)
            .axis_desc_style(label_style)
            .light_line_style(BLACK.mix(0.04))
            .bold_line_style(BLACK.mix(0.15))
            .draw()
            .map_err(draw_err)?;
        for (k, &r) in c.correlation.iter().enumerate() {
            let col = PALETTE[k % PALETTE.len()];
            let series = |field: fn(&Summary) -> f64| -> Vec<(f64, f64)> {
                self.summary
                    .iter()
                    .filter(|s| s.correlation == r && field(s).is_finite())
                    .map(|s| (s.anisotropy, field(s).max(LOG_FLOOR)))
                    .collect()
            };
            let refined = series(|s| s.relative_gap);
            chart
                .draw_series(LineSeries::new(refined.clone(), col.stroke_width(2)))
                .map_err(draw_err)?
                .label(format!("R = {r}: chi2 solve"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], col.stroke_width(2)));
            chart.draw_series(refined.iter().map(|&p| Circle::new(p, 4, col.filled()))).map_err(draw_err)?;
            let default = series(|s| s.relative_gap_default);
            chart
                .draw_series(DashedLineSeries::new(default.clone(), 7, 5, col.stroke_width(2)))
                .map_err(draw_err)?
                .label(format!("R = {r}: default solve's poses"))
                .legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(0, 0), (7, 0)], col.stroke_width(2))
                        + PathElement::new(vec![(17, 0), (24, 0)], col.stroke_width(2))
                });
            chart
                .draw_series(default.iter().map(|&p| TriangleMarker::new(p, 5, col.stroke_width(1))))
                .map_err(draw_err)?;
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        Ok(())
    }
}

/// Writes `results.tsv`, `summary.md` and `gap.svg` (and `gap.png`) into `dir`, each atomically.
pub fn write_outputs(dir: &Path, config: &Config, rows: &[Row], wall_seconds: f64) -> Result<Outputs, Error> {
    let summary = summarize(config, rows);
    let mut files = Vec::new();
    write_text(dir, "results.tsv", &results_tsv(rows), &mut files)?;
    write_text(dir, "summary.md", &summary_markdown(config, &summary, wall_seconds), &mut files)?;
    for name in ["gap.svg", "gap.png"] {
        let path = dir.join(name);
        crate::plot::save(&GapPlot { config, summary: &summary }, &path)?;
        files.push(path);
    }
    Ok(Outputs { files, table: summary_table(&summary) })
}
