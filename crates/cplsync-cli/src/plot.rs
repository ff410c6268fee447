//! Pictures: pose-graph trajectories (`cplsync plot`, `solve --plot`, like the paper's Fig. 2)
//! and the shared machinery to render any chart to SVG or PNG.
//!
//! Everything is drawn with `plotters` into memory (an SVG string or an RGB buffer encoded as
//! PNG) and then written atomically, so a failure never leaves a partial file. Text is rendered
//! with the bundled DejaVu Sans (`assets/`, Bitstream Vera license) through `ab_glyph`: no
//! system fonts or libraries are needed.

use std::path::Path;
use std::sync::Once;

use std::borrow::Cow;

use cplsync::{io, Error, Pose, PoseGraph, Target};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

/// DejaVu Sans, registered as plotters' `sans-serif` family (license in `assets/`).
const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The image formats `-o` accepts, chosen by the file extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageFormat {
    Svg,
    Png,
}

impl ImageFormat {
    /// The format of `path` from its extension (case-insensitive): `.svg` or `.png`.
    pub fn of(path: &Path) -> Result<ImageFormat, Error> {
        let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase());
        match ext.as_deref() {
            Some("svg") => Ok(ImageFormat::Svg),
            Some("png") => Ok(ImageFormat::Png),
            _ => Err(Error::InvalidOptions(format!(
                "{}: unknown picture format (the file name must end in .svg or .png)",
                path.display()
            ))),
        }
    }
}

/// The error type of drawing: plotters' errors, as text.
pub type DrawResult<T = ()> = Result<T, String>;

/// Turns a plotters error into [`DrawResult`]'s error.
pub fn draw_err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Something that can be drawn on any plotters backend.
pub trait Picture {
    /// Width and height in pixels.
    fn size(&self) -> (u32, u32);
    /// Draws the picture on `root` (already filled white).
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult;
}

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is compiled in and known to parse; a failure would be a build error.
        if plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_err() {
            panic!("the bundled DejaVu Sans does not parse");
        }
    });
}

/// Renders `picture` into the bytes of an SVG or PNG file.
pub fn encode(picture: &impl Picture, format: ImageFormat) -> DrawResult<Vec<u8>> {
    register_font();
    let (w, h) = picture.size();
    match format {
        ImageFormat::Svg => {
            let mut text = String::new();
            {
                let root = SVGBackend::with_string(&mut text, (w, h)).into_drawing_area();
                root.fill(&WHITE).map_err(draw_err)?;
                picture.draw(&root)?;
                root.present().map_err(draw_err)?;
            }
            Ok(text.into_bytes())
        }
        ImageFormat::Png => {
            let mut rgb = vec![0u8; 3 * w as usize * h as usize];
            {
                let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
                root.fill(&WHITE).map_err(draw_err)?;
                picture.draw(&root)?;
                root.present().map_err(draw_err)?;
            }
            let mut out = Vec::new();
            let mut encoder = png::Encoder::new(&mut out, w, h);
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_depth(png::BitDepth::Eight);
            encoder.set_compression(png::Compression::Best);
            let mut writer = encoder.write_header().map_err(draw_err)?;
            writer.write_image_data(&rgb).map_err(draw_err)?;
            writer.finish().map_err(draw_err)?;
            Ok(out)
        }
    }
}

/// Renders `picture` to `path` (format from the extension), atomically.
pub fn save(picture: &impl Picture, path: &Path) -> Result<(), Error> {
    let format = ImageFormat::of(path)?;
    let bytes = encode(picture, format).map_err(|message| Error::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(format!("drawing failed: {message}")),
    })?;
    io::write_atomic(path, |w| w.write_all(&bytes).map_err(|source| Error::Io { path: path.to_path_buf(), source }))
}

/// Checks before any work that `path` has a picture extension and can be written.
pub fn check_output(path: &Path) -> Result<(), Error> {
    ImageFormat::of(path)?;
    io::check_writable(path)
}

/// The landmark positions of the graph's own `VERTEX_XY` estimates, a landmark without one at
/// its best position for `poses` ([`cplsync::best_landmarks`]).
pub fn estimated_landmarks(graph: &PoseGraph, poses: &[Pose]) -> Vec<(f64, f64)> {
    let initial = graph.landmark_initial();
    if initial.iter().all(Option::is_some) {
        return initial.iter().flatten().copied().collect();
    }
    let best = cplsync::best_landmarks(graph, poses);
    initial.iter().zip(best).map(|(given, best)| given.unwrap_or(best)).collect()
}

/// "n = N, m = M" of a plot's title; for a graph with landmarks or priors
/// "n = N + K landmarks, m = M + O observations + P priors" (n: poses and landmarks, m: every
/// measurement, the counts of REFERENCE.tsv).
pub fn counts(graph: &PoseGraph) -> String {
    let mut n = format!("n = {}", graph.n());
    let mut m = format!("m = {}", graph.m());
    if graph.landmark_count() > 0 {
        n += &format!(" + {} landmarks", graph.landmark_count());
        m += &format!(" + {} observations", graph.observations().len());
    }
    let priors = graph.pose_priors().len() + graph.position_priors().len();
    if priors > 0 {
        m += &format!(" + {priors} prior{}", if priors == 1 { "" } else { "s" });
    }
    format!("{n}, {m}")
}

/// The prior positions to mark: every pose prior and position prior (x, y in the world frame).
fn prior_positions(graph: &PoseGraph) -> Vec<(f64, f64)> {
    let poses = graph.pose_priors().iter().map(|p| (p.x, p.y));
    poses.chain(graph.position_priors().iter().map(|p| (p.x, p.y))).collect()
}

/// A number with `digits` significant digits, plain when moderate, else in scientific notation.
pub fn significant(v: f64, digits: usize) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let exponent = v.abs().log10().floor() as i32;
    if (-3..6).contains(&exponent) {
        let decimals = (digits as i32 - 1 - exponent).max(0) as usize;
        format!("{v:.decimals$}")
    } else {
        format!("{v:.prec$e}", prec = digits.saturating_sub(1))
    }
}

/// Colours of the trajectory plots.
const ODOMETRY: RGBColor = RGBColor(31, 119, 180);
const LOOP_CLOSURE: RGBColor = RGBColor(44, 160, 44);
const COMPARED: RGBColor = RGBColor(214, 39, 40);
const LANDMARK: RGBColor = RGBColor(255, 127, 14);
const OBSERVATION: RGBColor = RGBColor(148, 103, 189);
const PRIOR: RGBColor = RGBColor(0, 0, 0);

/// One set of poses to draw along the odometry chain.
pub struct Trajectory<'a> {
    /// Legend text (e.g. "optimum (f = 52.36)").
    pub label: String,
    /// Poses by internal index (the order of `graph.ids()`).
    pub poses: &'a [Pose],
}

/// A trajectory picture: the odometry chain (edges between consecutive ids) of `main` as a line,
/// the loop closures (all other edges) as thin lines, and optionally a second trajectory's
/// odometry overlaid. Axes in metres, equal scale on both.
///
/// A graph's landmarks are drawn as dots at their best positions for `main`'s poses and its
/// priors' positions as crosses; [`LandmarkPlot`] takes the landmark positions given and can
/// draw the observations.
pub struct TrajectoryPlot<'a> {
    pub graph: &'a PoseGraph,
    pub title: String,
    pub main: Trajectory<'a>,
    pub compare: Option<Trajectory<'a>>,
    /// Image width in pixels; the height follows the trajectory's aspect ratio.
    pub width: u32,
}

/// A [`TrajectoryPlot`] with the landmarks at given positions (by internal landmark index, one
/// per landmark of the graph), optionally every observation as a thin segment from the
/// observing pose to its landmark, and optionally the priors marked.
pub struct LandmarkPlot<'a> {
    pub plot: &'a TrajectoryPlot<'a>,
    pub landmarks: &'a [(f64, f64)],
    /// Draw the observations (pose of `plot.main` to landmark).
    pub observations: bool,
    /// Mark the priors' positions (pose and position priors) with crosses.
    pub priors: bool,
}

/// What a trajectory plot draws beyond the poses and edges.
struct Extras<'a> {
    landmarks: Cow<'a, [(f64, f64)]>,
    observations: bool,
    priors: Vec<(f64, f64)>,
}

/// How a legend entry's sample is drawn.
#[derive(Clone, Copy)]
enum Sample {
    /// A line of this width.
    Line(u32),
    /// A filled dot.
    Dot,
    /// A cross.
    Cross,
}

/// Pixel layout of a trajectory plot (shared by the height computation and the drawing).
const MARGIN: u32 = 20;
const X_LABEL_AREA: u32 = 45;
const Y_LABEL_AREA: u32 = 75;
/// Width of a legend entry's sample, the gap to its text, and the gap to the next entry.
const LEGEND_SAMPLE: u32 = 32;
const LEGEND_TEXT_GAP: u32 = 8;
const LEGEND_GAP: u32 = 30;

impl TrajectoryPlot<'_> {
    /// The default extras: landmarks at their best positions for the main poses, no
    /// observations, the priors marked.
    fn extras(&self) -> Extras<'static> {
        let landmarks = if self.graph.landmark_count() > 0 { cplsync::best_landmarks(self.graph, self.main.poses) } else { Vec::new() };
        Extras { landmarks: Cow::Owned(landmarks), observations: false, priors: prior_positions(self.graph) }
    }

    fn font_size(&self) -> u32 {
        (self.width / 55).clamp(12, 30)
    }

    fn line_height(&self) -> u32 {
        self.font_size() + 12
    }

    /// The legend's entries: text, colour and sample.
    fn legend(&self, extras: &Extras) -> Vec<(String, RGBColor, Sample)> {
        let closures = self.split_edges().1.len();
        let mut entries = vec![(self.main.label.clone(), ODOMETRY, Sample::Line(3))];
        entries.push((format!("loop closures ({closures})"), LOOP_CLOSURE, Sample::Line(1)));
        if let Some(c) = &self.compare {
            entries.push((c.label.clone(), COMPARED, Sample::Line(2)));
        }
        if !extras.landmarks.is_empty() {
            entries.push((format!("landmarks ({})", extras.landmarks.len()), LANDMARK, Sample::Dot));
        }
        if extras.observations {
            let count = self.graph.observations().iter().filter(|o| matches!(o.target, Target::Landmark(_))).count();
            entries.push((format!("observations ({count})"), OBSERVATION, Sample::Line(1)));
        }
        if !extras.priors.is_empty() {
            entries.push((format!("priors ({})", extras.priors.len()), PRIOR, Sample::Cross));
        }
        entries
    }

    /// The legend entries (by index) in rows that fit the width, each entry with its width in
    /// pixels (sample, gap, text).
    fn legend_rows(&self, entries: &[(String, RGBColor, Sample)]) -> Vec<Vec<(usize, u32)>> {
        register_font();
        let font = ("sans-serif", self.font_size()).into_font();
        let avail = self.width.saturating_sub(2 * MARGIN).max(1);
        let mut rows: Vec<Vec<(usize, u32)>> = vec![Vec::new()];
        let mut used = 0u32;
        for (k, (text, _, _)) in entries.iter().enumerate() {
            // The bundled font always measures; a rough estimate if it ever does not.
            let tw = font.box_size(text).map_or(text.len() as u32 * self.font_size() * 6 / 10, |s| s.0);
            let w = LEGEND_SAMPLE + LEGEND_TEXT_GAP + tw;
            let row = rows.last_mut().expect("one row at least");
            if !row.is_empty() && used + LEGEND_GAP + w > avail {
                rows.push(vec![(k, w)]);
                used = w;
            } else {
                used += if row.is_empty() { w } else { LEGEND_GAP + w };
                row.push((k, w));
            }
        }
        rows
    }

    fn header_height(&self, extras: &Extras) -> u32 {
        let rows = self.legend_rows(&self.legend(extras)).len() as u32;
        (1 + rows) * self.line_height() + 8
    }

    /// Bounding box (x0, x1, y0, y1) of every drawn pose, landmark and prior.
    fn extent(&self, extras: &Extras) -> (f64, f64, f64, f64) {
        let mut b = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        let sets = std::iter::once(&self.main).chain(self.compare.as_ref());
        let points = sets.flat_map(|t| t.poses.iter().map(|p| (p.x, p.y)));
        let points = points.chain(extras.landmarks.iter().copied()).chain(extras.priors.iter().copied());
        for (x, y) in points.filter(|(x, y)| x.is_finite() && y.is_finite()) {
            b = (b.0.min(x), b.1.max(x), b.2.min(y), b.3.max(y));
        }
        if !b.0.is_finite() {
            return (-1.0, 1.0, -1.0, 1.0);
        }
        b
    }

    /// The odometry chain as polylines (runs of consecutive poses joined by an edge), and the
    /// loop closures (every other edge) as index pairs. Consecutive means adjacent in the sorted
    /// pose ids, so ids with gaps (victoriaPark numbers its poses around the landmarks' ids)
    /// still form a chain.
    fn split_edges(&self) -> (Vec<Vec<usize>>, Vec<(usize, usize)>) {
        let ids = self.graph.ids();
        let mut order: Vec<usize> = (0..ids.len()).collect();
        order.sort_by_key(|&k| ids[k]);
        let mut rank = vec![0usize; ids.len()];
        for (r, &k) in order.iter().enumerate() {
            rank[k] = r;
        }
        // Chain links by the rank of their first pose.
        let mut chain_links = std::collections::HashSet::new();
        let mut closures = Vec::new();
        for e in self.graph.edges() {
            let (a, b) = (rank[e.i], rank[e.j]);
            if a.abs_diff(b) == 1 {
                chain_links.insert(a.min(b));
            } else {
                closures.push((e.i, e.j));
            }
        }
        let mut runs: Vec<Vec<usize>> = Vec::new();
        let mut current: Vec<usize> = Vec::new();
        for (r, w) in order.windows(2).enumerate() {
            if chain_links.contains(&r) {
                if current.is_empty() {
                    current.push(w[0]);
                }
                current.push(w[1]);
            } else if !current.is_empty() {
                runs.push(std::mem::take(&mut current));
            }
        }
        if !current.is_empty() {
            runs.push(current);
        }
        (runs, closures)
    }

    /// Axis ranges with the same metres per pixel on both axes for a plotting area of
    /// `pw x ph` pixels, centred on the drawing with a small border.
    fn ranges(&self, extras: &Extras, pw: u32, ph: u32) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
        let (x0, x1, y0, y1) = self.extent(extras);
        let (dx, dy) = ((x1 - x0).max(1e-9), (y1 - y0).max(1e-9));
        let metres_per_pixel = 1.04 * (dx / pw.max(1) as f64).max(dy / ph.max(1) as f64);
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        let (hw, hh) = (0.5 * pw as f64 * metres_per_pixel, 0.5 * ph as f64 * metres_per_pixel);
        (cx - hw..cx + hw, cy - hh..cy + hh)
    }

    fn size_with(&self, extras: &Extras) -> (u32, u32) {
        let (x0, x1, y0, y1) = self.extent(extras);
        let aspect = ((y1 - y0).max(1e-9) / (x1 - x0).max(1e-9)).clamp(0.4, 1.5);
        let pw = self.width.saturating_sub(2 * MARGIN + Y_LABEL_AREA).max(50);
        let ph = (pw as f64 * aspect).round() as u32;
        (self.width, self.header_height(extras) + 2 * MARGIN + X_LABEL_AREA + ph)
    }

    fn draw_with<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, extras: &Extras) -> DrawResult {
        let fs = self.font_size();
        let (header, body) = root.split_vertically(self.header_height(extras));
        let (w, _) = header.dim_in_pixel();
        // The title in one line: a smaller font when it is wider than the picture.
        let mut title_size = fs + 2;
        while title_size > 9
            && ("sans-serif", title_size).into_font().box_size(&self.title).is_ok_and(|s| s.0 + 2 * MARGIN > w)
        {
            title_size -= 1;
        }
        let title_style = ("sans-serif", title_size).into_font().color(&BLACK);
        header
            .draw_text(&self.title, &title_style.pos(text_anchor_center_top()), (w as i32 / 2, 8))
            .map_err(draw_err)?;
        // Legend: a sample and its text per entry, in rows (centred) under the title.
        let entries = self.legend(extras);
        let legend_style = ("sans-serif", fs).into_font().color(&BLACK);
        for (r, row) in self.legend_rows(&entries).iter().enumerate() {
            let total: u32 = row.iter().map(|(_, w)| w).sum::<u32>() + LEGEND_GAP * (row.len() as u32).saturating_sub(1);
            let mut x = (w as i32 - total as i32).max(0) / 2;
            let y = ((1 + r as u32) * self.line_height() + 8 + fs / 2 + 6) as i32;
            for &(k, ew) in row {
                let (text, colour, sample) = &entries[k];
                let half = LEGEND_SAMPLE as i32 / 2;
                match *sample {
                    Sample::Line(stroke) => header
                        .draw(&PathElement::new(vec![(x, y), (x + LEGEND_SAMPLE as i32, y)], colour.stroke_width(stroke + 1)))
                        .map_err(draw_err)?,
                    Sample::Dot => header.draw(&Circle::new((x + half, y), 5, colour.filled())).map_err(draw_err)?,
                    Sample::Cross => header.draw(&Cross::new((x + half, y), 6, colour.stroke_width(2))).map_err(draw_err)?,
                }
                let tx = x + (LEGEND_SAMPLE + LEGEND_TEXT_GAP) as i32;
                header.draw_text(text, &legend_style.pos(text_anchor_left_center()), (tx, y)).map_err(draw_err)?;
                x += (ew + LEGEND_GAP) as i32;
            }
        }

        let (pw, ph) = plotting_pixels(&body)?;
        let (xr, yr) = self.ranges(extras, pw, ph);
        let metres_per_pixel = (xr.end - xr.start) / pw.max(1) as f64;
        let mut chart = chart_on(&body, xr, yr)?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .label_style(("sans-serif", fs))
            .axis_desc_style(("sans-serif", fs))
            .light_line_style(WHITE.mix(0.0))
            .bold_line_style(BLACK.mix(0.08))
            .draw()
            .map_err(draw_err)?;

        let xy = |poses: &[Pose], k: usize| (poses[k].x, poses[k].y);
        let main = self.main.poses;
        // The observations first, under everything else: thin and translucent.
        if extras.observations {
            let style = OBSERVATION.mix(0.25).stroke_width(1);
            let segments = self.graph.observations().iter().filter_map(|o| match o.target {
                Target::Landmark(l) => extras.landmarks.get(l).map(|&p| PathElement::new(vec![xy(main, o.i), p], style)),
                Target::Pose(_) => None,
            });
            chart.draw_series(segments).map_err(draw_err)?;
        }
        // Polylines thinned to steps of at least half a pixel (sub-pixel steps only add size),
        // drawn as separate segments: plotters joins the segments of a wide polyline with
        // miter joins, which become long spikes where the robot turns back on itself.
        let line = |poses: &[Pose], run: &[usize]| thin(run.iter().map(|&k| xy(poses, k)), 0.5 * metres_per_pixel);
        let (runs, closures) = self.split_edges();
        let closure_style = LOOP_CLOSURE.mix(0.45).stroke_width(1);
        chart
            .draw_series(closures.iter().map(|&(i, j)| PathElement::new(vec![xy(main, i), xy(main, j)], closure_style)))
            .map_err(draw_err)?;
        if let Some(c) = &self.compare {
            let style = COMPARED.stroke_width(2);
            for run in &runs {
                chart.draw_series(segments(line(c.poses, run), style)).map_err(draw_err)?;
            }
        }
        let style = ODOMETRY.stroke_width(2);
        for run in &runs {
            chart.draw_series(segments(line(main, run), style)).map_err(draw_err)?;
        }
        // Landmarks and priors on top.
        let radius = (self.width / 400).clamp(2, 5);
        chart
            .draw_series(extras.landmarks.iter().map(|&p| Circle::new(p, radius, LANDMARK.filled())))
            .map_err(draw_err)?;
        let arm = (self.width / 250).clamp(3, 8);
        chart
            .draw_series(extras.priors.iter().map(|&p| Cross::new(p, arm, PRIOR.stroke_width(2))))
            .map_err(draw_err)?;
        Ok(())
    }
}

impl Picture for TrajectoryPlot<'_> {
    fn size(&self) -> (u32, u32) {
        self.size_with(&self.extras())
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        self.draw_with(root, &self.extras())
    }
}

impl LandmarkPlot<'_> {
    fn extras(&self) -> Extras<'_> {
        Extras {
            landmarks: Cow::Borrowed(self.landmarks),
            observations: self.observations && !self.landmarks.is_empty(),
            priors: if self.priors { prior_positions(self.plot.graph) } else { Vec::new() },
        }
    }
}

impl Picture for LandmarkPlot<'_> {
    fn size(&self) -> (u32, u32) {
        self.plot.size_with(&self.extras())
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        self.plot.draw_with(root, &self.extras())
    }
}

/// A polyline as separate two-point segments.
fn segments<'a>(points: Vec<(f64, f64)>, style: ShapeStyle) -> impl Iterator<Item = PathElement<(f64, f64)>> + 'a {
    (1..points.len()).map(move |k| PathElement::new(vec![points[k - 1], points[k]], style))
}

/// The points of a polyline with every step shorter than `min_step` dropped (the last point is
/// always kept, so the line still ends where it should).
fn thin(points: impl Iterator<Item = (f64, f64)>, min_step: f64) -> Vec<(f64, f64)> {
    let points: Vec<(f64, f64)> = points.collect();
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(points.len());
    for (k, &p) in points.iter().enumerate() {
        let last = k + 1 == points.len();
        match out.last() {
            Some(&q) if (p.0 - q.0).hypot(p.1 - q.1) < min_step => {
                if last && out.len() > 1 {
                    out.pop();
                    out.push(p);
                }
            }
            _ => out.push(p),
        }
    }
    out
}

fn text_anchor_center_top() -> plotters::style::text_anchor::Pos {
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    Pos::new(HPos::Center, VPos::Top)
}

fn text_anchor_left_center() -> plotters::style::text_anchor::Pos {
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    Pos::new(HPos::Left, VPos::Center)
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>;

/// The trajectory chart on `body` (below the header) with the given axis ranges.
fn chart_on<'a, DB: DrawingBackend>(
    body: &'a DrawingArea<DB, Shift>,
    xr: std::ops::Range<f64>,
    yr: std::ops::Range<f64>,
) -> DrawResult<Chart<'a, DB>> {
    ChartBuilder::on(body)
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(xr, yr)
        .map_err(draw_err)
}

/// The pixel size of the plotting area `chart_on(body, ..)` will have (building a chart draws
/// nothing, so this probe leaves no trace).
fn plotting_pixels<DB: DrawingBackend>(body: &DrawingArea<DB, Shift>) -> DrawResult<(u32, u32)> {
    Ok(chart_on(body, 0.0..1.0, 0.0..1.0)?.plotting_area().dim_in_pixel())
}

/// Metres per pixel of the x and y axes of a trajectory plot as drawn (for tests).
#[cfg(test)]
fn drawn_scales(plot: &TrajectoryPlot) -> (f64, f64) {
    let (w, h) = plot.size();
    let mut rgb = vec![0u8; 3 * w as usize * h as usize];
    register_font();
    let extras = plot.extras();
    let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
    let (_, body) = root.split_vertically(plot.header_height(&extras));
    let (pw, ph) = plotting_pixels(&body).unwrap();
    let (xr, yr) = plot.ranges(&extras, pw, ph);
    let chart = chart_on(&body, xr, yr).unwrap();
    // Pixel positions of the range ends, as plotters maps them.
    let (x0, y0) = chart.backend_coord(&(chart.x_range().start, chart.y_range().start));
    let (x1, y1) = chart.backend_coord(&(chart.x_range().end, chart.y_range().end));
    let (xr, yr) = (chart.x_range(), chart.y_range());
    ((xr.end - xr.start) / (x1 - x0) as f64, (yr.end - yr.start) / (y0 - y1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use cplsync::Weights;

    fn square_graph(scale_y: f64) -> (PoseGraph, Vec<Pose>) {
        let mut g = PoseGraph::new("<test>");
        let w = Weights::KappaTau { kappa: 10.0, tau: 10.0 };
        let corners = [(0.0, 0.0), (10.0, 0.0), (10.0, scale_y), (0.0, scale_y)];
        for k in 0..4u64 {
            let (a, b) = (corners[k as usize], corners[(k as usize + 1) % 4]);
            g.add_edge(k, (k + 1) % 4, b.0 - a.0, b.1 - a.1, 0.0, w).unwrap();
        }
        g.add_edge(0, 2, 10.0, scale_y, 0.0, w).unwrap();
        let poses = corners.iter().map(|&(x, y)| Pose { x, y, theta: 0.0 }).collect();
        (g, poses)
    }

    #[test]
    fn both_axes_have_the_same_metres_per_pixel() {
        for height in [1.0, 10.0, 40.0] {
            let (g, poses) = square_graph(height);
            let plot = TrajectoryPlot {
                graph: &g,
                title: "t".into(),
                main: Trajectory { label: "a".into(), poses: &poses },
                compare: None,
                width: 900,
            };
            let (sx, sy) = drawn_scales(&plot);
            // Equal up to the rounding of the range ends to whole pixels.
            assert!((sx / sy - 1.0).abs() < 3e-3, "{sx} vs {sy} for height {height}");
            // The poses fit inside.
            let (xr, yr) = plot.ranges(&plot.extras(), 800, 600);
            assert!(xr.start < 0.0 && xr.end > 10.0 && yr.start < 0.0 && yr.end > height);
        }
    }

    #[test]
    fn odometry_chain_and_loop_closures_are_told_apart() {
        let (g, poses) = square_graph(5.0);
        let plot = TrajectoryPlot {
            graph: &g,
            title: "t".into(),
            main: Trajectory { label: "a".into(), poses: &poses },
            compare: None,
            width: 600,
        };
        let (runs, closures) = plot.split_edges();
        // 0-1-2-3 is the chain; 3-0 and 0-2 are not consecutive ids.
        assert_eq!(runs, vec![vec![0, 1, 2, 3]]);
        assert_eq!(closures.len(), 2);
    }

    #[test]
    fn renders_svg_and_png_with_text() {
        let (g, poses) = square_graph(5.0);
        let plot = TrajectoryPlot {
            graph: &g,
            title: "square: n = 4".into(),
            main: Trajectory { label: "poses".into(), poses: &poses },
            compare: Some(Trajectory { label: "other".into(), poses: &poses }),
            width: 500,
        };
        let svg = String::from_utf8(encode(&plot, ImageFormat::Svg).unwrap()).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("square: n = 4") && svg.contains("x (m)"));
        let png = encode(&plot, ImageFormat::Png).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        // Text reaches the bitmap (from the bundled font): another title, other pixels.
        let other = TrajectoryPlot { title: "a different title".into(), ..plot };
        assert_ne!(encode(&other, ImageFormat::Png).unwrap(), png);
    }

    /// The square with a landmark at (5, 20) seen from every corner, and ids with gaps
    /// (0, 2, 4, 6: the chain skips ids, as victoriaPark's does around its landmarks).
    fn square_with_landmark() -> (PoseGraph, Vec<Pose>) {
        let mut g = PoseGraph::new("<test>");
        let w = Weights::KappaTau { kappa: 10.0, tau: 10.0 };
        let corners = [(0.0, 0.0), (10.0, 0.0), (10.0, 5.0), (0.0, 5.0)];
        for k in 0..4usize {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            g.add_edge(2 * k as u64, 2 * ((k as u64 + 1) % 4), b.0 - a.0, b.1 - a.1, 0.0, w).unwrap();
        }
        for (k, c) in corners.iter().enumerate() {
            g.add_observation(2 * k as u64, 1, 5.0 - c.0, 20.0 - c.1, [4.0, 0.0, 4.0]).unwrap();
        }
        let poses = corners.iter().map(|&(x, y)| Pose { x, y, theta: 0.0 }).collect();
        (g, poses)
    }

    #[test]
    fn landmarks_are_placed_drawn_and_counted() {
        let (g, poses) = square_with_landmark();
        let best = cplsync::best_landmarks(&g, &poses);
        assert_eq!(best.len(), 1);
        assert!((best[0].0 - 5.0).abs() < 1e-12 && (best[0].1 - 20.0).abs() < 1e-12, "{best:?}");
        // Consistent measurements: zero objective at the best position, nu |d|^2 away from it
        // (nu = 2 / tr(I^-1) = 4 per observation).
        assert!(cplsync::objective_of(&g, &poses, None).abs() < 1e-20);
        let f = cplsync::objective_of(&g, &poses, Some(&[(5.0, 21.0)]));
        assert!((f - 4.0 * 4.0).abs() < 1e-9, "{f}");
        assert_eq!(counts(&g), "n = 4 + 1 landmarks, m = 4 + 4 observations");
        let plot = TrajectoryPlot {
            graph: &g,
            title: "t".into(),
            main: Trajectory { label: "a".into(), poses: &poses },
            compare: None,
            width: 600,
        };
        // Ids 0, 2, 4, 6 are a chain (0-2-4-6) and 6-0 closes it.
        let (runs, closures) = plot.split_edges();
        assert_eq!(runs, vec![vec![0, 1, 2, 3]]);
        assert_eq!(closures.len(), 1);
        // The landmark is inside the drawing.
        let (_, _, _, y1) = plot.extent(&plot.extras());
        assert_eq!(y1, 20.0);
        let svg = String::from_utf8(encode(&plot, ImageFormat::Svg).unwrap()).unwrap();
        assert!(svg.contains("landmarks (1)") && !svg.contains("observations ("));
        let with = LandmarkPlot { plot: &plot, landmarks: &best, observations: true, priors: true };
        let svg = String::from_utf8(encode(&with, ImageFormat::Svg).unwrap()).unwrap();
        assert!(svg.contains("landmarks (1)") && svg.contains("observations (4)"));
    }

    #[test]
    fn priors_enter_the_objective_and_the_legend() {
        let (mut g, poses) = square_graph(5.0);
        g.add_position_prior(0, 1.0, 0.0, [2.0, 0.0, 2.0]).unwrap();
        // nu = 2 / tr(I^-1) = 2: the pose at (0, 0) is 1 m from its prior.
        assert!((cplsync::objective_of(&g, &poses, None) - cplsync::objective_of(&square_graph(5.0).0, &poses, None) - 2.0).abs() < 1e-9);
        assert_eq!(counts(&g), "n = 4, m = 5 + 1 prior");
        let plot = TrajectoryPlot {
            graph: &g,
            title: "t".into(),
            main: Trajectory { label: "a".into(), poses: &poses },
            compare: None,
            width: 600,
        };
        let svg = String::from_utf8(encode(&plot, ImageFormat::Svg).unwrap()).unwrap();
        assert!(svg.contains("priors (1)") && !svg.contains("landmarks ("));
    }

    #[test]
    fn a_long_legend_wraps_and_a_long_title_shrinks() {
        let (g, poses) = square_graph(5.0);
        let long = "a very long legend entry that takes most of the width".to_string();
        let plot = TrajectoryPlot {
            graph: &g,
            title: "a title far too long for a narrow picture, ".repeat(4),
            main: Trajectory { label: long.clone(), poses: &poses },
            compare: Some(Trajectory { label: long, poses: &poses }),
            width: 400,
        };
        let extras = plot.extras();
        let rows = plot.legend_rows(&plot.legend(&extras));
        assert!(rows.len() >= 2, "{rows:?}");
        assert!(plot.header_height(&extras) > 2 * plot.line_height() + 8);
        let png = encode(&plot, ImageFormat::Png).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    }

    #[test]
    fn formats_follow_the_extension() {
        assert_eq!(ImageFormat::of(Path::new("a.SVG")).unwrap(), ImageFormat::Svg);
        assert_eq!(ImageFormat::of(Path::new("dir/a.png")).unwrap(), ImageFormat::Png);
        assert!(ImageFormat::of(Path::new("a.jpg")).is_err());
        assert!(ImageFormat::of(Path::new("png")).is_err());
    }

    #[test]
    fn thinning_drops_sub_pixel_steps_and_keeps_the_ends() {
        let pts = [(0.0, 0.0), (0.0, 0.0), (0.1, 0.0), (1.0, 0.0), (1.05, 0.0), (2.0, 0.0), (2.01, 0.0)];
        let out = thin(pts.iter().copied(), 0.5);
        assert_eq!(out, vec![(0.0, 0.0), (1.0, 0.0), (2.01, 0.0)]);
        assert_eq!(thin([(1.0, 1.0), (1.0, 1.0)].into_iter(), 0.5), vec![(1.0, 1.0)]);
    }

    #[test]
    fn significant_digits() {
        assert_eq!(significant(52.356912, 6), "52.3569");
        assert_eq!(significant(6432.1, 4), "6432");
        assert_eq!(significant(1.5e-7, 2), "1.5e-7");
    }
}
