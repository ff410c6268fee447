//! Pictures: pose-graph trajectories (`cplsync plot`, `solve --plot`, like the paper's Fig. 2)
//! and the shared machinery to render any chart to SVG or PNG.
//!
//! Everything is drawn with `plotters` into memory (an SVG string or an RGB buffer encoded as
//! PNG) and then written atomically, so a failure never leaves a partial file. Text is rendered
//! with the bundled DejaVu Sans (`assets/`, Bitstream Vera license) through `ab_glyph`: no
//! system fonts or libraries are needed.

use std::path::Path;
use std::sync::Once;

use cplsync::{io, Error, Pose, PoseGraph};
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

/// The objective $f$ of `poses` (by internal index) in the REFERENCE.tsv convention, with the
/// translations as given.
pub fn objective(graph: &PoseGraph, poses: &[Pose]) -> f64 {
    let x: Vec<_> = poses.iter().map(|p| p.rotation()).collect();
    let rho: Vec<_> = poses.iter().map(|p| p.translation()).collect();
    cplsync::relaxation::rounding::objective(graph, &rho, &x)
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
pub struct TrajectoryPlot<'a> {
    pub graph: &'a PoseGraph,
    pub title: String,
    pub main: Trajectory<'a>,
    pub compare: Option<Trajectory<'a>>,
    /// Image width in pixels; the height follows the trajectory's aspect ratio.
    pub width: u32,
}

/// Pixel layout of a trajectory plot (shared by the height computation and the drawing).
const MARGIN: u32 = 20;
const X_LABEL_AREA: u32 = 45;
const Y_LABEL_AREA: u32 = 75;

impl TrajectoryPlot<'_> {
    fn header_height(&self) -> u32 {
        let line = self.font_size() + 12;
        2 * line + 8
    }

    fn font_size(&self) -> u32 {
        (self.width / 55).clamp(12, 30)
    }

    /// Bounding box (x0, x1, y0, y1) of every drawn pose.
    fn extent(&self) -> (f64, f64, f64, f64) {
        let mut b = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        let sets = std::iter::once(&self.main).chain(self.compare.as_ref());
        for p in sets.flat_map(|t| t.poses.iter()) {
            b = (b.0.min(p.x), b.1.max(p.x), b.2.min(p.y), b.3.max(p.y));
        }
        if !b.0.is_finite() {
            return (-1.0, 1.0, -1.0, 1.0);
        }
        b
    }

    /// The odometry chain as polylines (runs of consecutive ids joined by an edge), and the
    /// loop closures as index pairs.
    fn split_edges(&self) -> (Vec<Vec<usize>>, Vec<(usize, usize)>) {
        let ids = self.graph.ids();
        let mut chain_links = std::collections::HashSet::new();
        let mut closures = Vec::new();
        for e in self.graph.edges() {
            let (a, b) = (ids[e.i], ids[e.j]);
            if a.abs_diff(b) == 1 {
                chain_links.insert(a.min(b));
            } else {
                closures.push((e.i, e.j));
            }
        }
        let mut order: Vec<usize> = (0..ids.len()).collect();
        order.sort_by_key(|&k| ids[k]);
        let mut runs: Vec<Vec<usize>> = Vec::new();
        let mut current: Vec<usize> = Vec::new();
        for w in order.windows(2) {
            let (k, l) = (w[0], w[1]);
            if ids[l] == ids[k] + 1 && chain_links.contains(&ids[k]) {
                if current.is_empty() {
                    current.push(k);
                }
                current.push(l);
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
    /// `pw x ph` pixels, centred on the poses with a small border.
    fn ranges(&self, pw: u32, ph: u32) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
        let (x0, x1, y0, y1) = self.extent();
        let (dx, dy) = ((x1 - x0).max(1e-9), (y1 - y0).max(1e-9));
        let metres_per_pixel = 1.04 * (dx / pw.max(1) as f64).max(dy / ph.max(1) as f64);
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        let (hw, hh) = (0.5 * pw as f64 * metres_per_pixel, 0.5 * ph as f64 * metres_per_pixel);
        (cx - hw..cx + hw, cy - hh..cy + hh)
    }
}

impl Picture for TrajectoryPlot<'_> {
    fn size(&self) -> (u32, u32) {
        let (x0, x1, y0, y1) = self.extent();
        let aspect = ((y1 - y0).max(1e-9) / (x1 - x0).max(1e-9)).clamp(0.4, 1.5);
        let pw = self.width.saturating_sub(2 * MARGIN + Y_LABEL_AREA).max(50);
        let ph = (pw as f64 * aspect).round() as u32;
        (self.width, self.header_height() + 2 * MARGIN + X_LABEL_AREA + ph)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let fs = self.font_size();
        let (header, body) = root.split_vertically(self.header_height());
        let title_style = ("sans-serif", fs + 2).into_font().color(&BLACK);
        let (w, _) = header.dim_in_pixel();
        header
            .draw_text(&self.title, &title_style.pos(text_anchor_center_top()), (w as i32 / 2, 8))
            .map_err(draw_err)?;
        // Legend: a line sample and its text per entry, in one row under the title.
        let (runs, closures) = self.split_edges();
        let mut entries = vec![(self.main.label.clone(), ODOMETRY, 3u32)];
        entries.push((format!("loop closures ({})", closures.len()), LOOP_CLOSURE, 1));
        if let Some(c) = &self.compare {
            entries.push((c.label.clone(), COMPARED, 2));
        }
        let legend_style = ("sans-serif", fs).into_font().color(&BLACK);
        let widths: Vec<u32> = entries
            .iter()
            .map(|(t, _, _)| header.estimate_text_size(t, &legend_style).map(|s| s.0).map_err(draw_err))
            .collect::<DrawResult<_>>()?;
        let total: u32 = widths.iter().map(|w| w + 40 + 30).sum();
        let mut x = (w as i32 - total as i32).max(0) / 2;
        let y = (fs + 12 + 8 + fs / 2 + 6) as i32;
        for ((text, colour, stroke), tw) in entries.iter().zip(&widths) {
            header
                .draw(&PathElement::new(vec![(x, y), (x + 32, y)], colour.stroke_width(*stroke + 1)))
                .map_err(draw_err)?;
            header
                .draw_text(text, &legend_style.pos(text_anchor_left_center()), (x + 40, y))
                .map_err(draw_err)?;
            x += (*tw + 40 + 30) as i32;
        }

        let (pw, ph) = plotting_pixels(&body)?;
        let (xr, yr) = self.ranges(pw, ph);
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
        // Polylines thinned to steps of at least half a pixel (sub-pixel steps only add size),
        // drawn as separate segments: plotters joins the segments of a wide polyline with
        // miter joins, which become long spikes where the robot turns back on itself.
        let line = |poses: &[Pose], run: &[usize]| thin(run.iter().map(|&k| xy(poses, k)), 0.5 * metres_per_pixel);
        let main = self.main.poses;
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
        Ok(())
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
    let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
    let (_, body) = root.split_vertically(plot.header_height());
    let (pw, ph) = plotting_pixels(&body).unwrap();
    let (xr, yr) = plot.ranges(pw, ph);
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
            let (xr, yr) = plot.ranges(800, 600);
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
