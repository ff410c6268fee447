//! Trajectory export: the poses of a solution as TUM, KITTI or CSV text, for evaluation tools
//! (evo and others) and plotting scripts.
//!
//! # Formats
//! Poses are written in **increasing id order** (not file or internal order), one line each,
//! every number with Rust's shortest round-trip representation (plain notation for magnitudes in
//! $[10^{-5}, 10^{16})$ and zero, exponent notation otherwise), so that reading the text back gives
//! the same bits. A planar pose $(x, y, \theta)$ is lifted to 3D with $z = 0$ and the rotation by
//! $\theta$ about the z axis.
//!
//! | format | line | time |
//! |--------|------|------|
//! | TUM    | `t x y z qx qy qz qw` with `z = qx = qy = 0`, `qz = sin(theta/2)`, `qw = cos(theta/2)` (both negated if `qw < 0`, so that `qw >= 0`) | the pose's timestamp, else its id (written as an integer) |
//! | KITTI  | the 3x4 row-major `[R \| t]`: `c -s 0 x s c 0 y 0 0 1 0` with `c = cos(theta)`, `s = sin(theta)` | none: the format has no time column, and timestamps are an error |
//! | CSV    | header `id,timestamp,x,y,theta`, then `id,t,x,y,theta` | the pose's timestamp, else the field is **empty** |
//!
//! # Timestamps
//! A timestamps file maps ids to times: two whitespace-separated fields per line, `id time`
//! (a non-negative integer and a finite number); blank lines and lines whose first non-blank
//! character is `#` are ignored, CRLF is fine. Every exported id must have a timestamp
//! ([`check_timestamps`]); ids that are not exported are allowed.

use std::collections::HashMap;
use std::fmt;
use std::io::{BufRead, Write};
use std::path::Path;
use std::str::FromStr;

use crate::error::{Error, Result};
use crate::model::graph::Pose;
use super::write::Exact;

/// Path named in [`Error::Io`] by [`write_trajectory`]; [`super::write_atomic`] replaces it by
/// the real path.
const OUTPUT_NAME: &str = "<output>";

/// The header line of a CSV trajectory.
pub const CSV_HEADER: &str = "id,timestamp,x,y,theta";

/// A trajectory file format (module documentation).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TrajectoryFormat {
    /// TUM RGB-D: `t x y z qx qy qz qw`.
    Tum,
    /// KITTI odometry: 12 numbers, the row-major 3x4 matrix `[R | t]`.
    Kitti,
    /// Comma-separated `id,timestamp,x,y,theta` with a header line.
    Csv,
}

impl TrajectoryFormat {
    /// The names accepted by [`TrajectoryFormat::parse`], in the order of the variants.
    pub const NAMES: [&'static str; 3] = ["tum", "kitti", "csv"];

    /// Parses a format name (`tum`, `kitti`, `csv`; ASCII case ignored).
    ///
    /// # Errors
    /// [`Error::InvalidOptions`] naming the text and listing the formats.
    pub fn parse(text: &str) -> Result<TrajectoryFormat> {
        match text.to_ascii_lowercase().as_str() {
            "tum" => Ok(TrajectoryFormat::Tum),
            "kitti" => Ok(TrajectoryFormat::Kitti),
            "csv" => Ok(TrajectoryFormat::Csv),
            _ => Err(Error::InvalidOptions(format!(
                "unknown trajectory format `{text}`: expected one of {}",
                TrajectoryFormat::NAMES.join(", ")
            ))),
        }
    }
}

impl FromStr for TrajectoryFormat {
    type Err = Error;

    fn from_str(text: &str) -> Result<TrajectoryFormat> {
        TrajectoryFormat::parse(text)
    }
}

impl fmt::Display for TrajectoryFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            TrajectoryFormat::Tum => "tum",
            TrajectoryFormat::Kitti => "kitti",
            TrajectoryFormat::Csv => "csv",
        })
    }
}

/// The unit quaternion `(qz, qw)` of a rotation by `theta` about the z axis, with `qw >= 0`.
pub fn yaw_quaternion(theta: f64) -> (f64, f64) {
    let half = 0.5 * theta;
    let (qz, qw) = (half.sin(), half.cos());
    if qw < 0.0 {
        (-qz, -qw)
    } else {
        (qz, qw)
    }
}

/// Checks that every pose of `poses` has a timestamp.
///
/// # Errors
/// [`Error::InvalidGraph`] naming `source_name` (the timestamps' file) and the first id, in
/// increasing order, without a timestamp, and how many lack one.
pub fn check_timestamps(poses: &[(u64, Pose)], timestamps: &HashMap<u64, f64>, source_name: &str) -> Result<()> {
    let mut missing: Vec<u64> = poses.iter().map(|&(id, _)| id).filter(|id| !timestamps.contains_key(id)).collect();
    missing.sort_unstable();
    missing.dedup();
    match missing.first() {
        None => Ok(()),
        Some(&first) => Err(Error::InvalidGraph {
            source_name: source_name.to_string(),
            message: if missing.len() == 1 {
                format!("no timestamp for pose {first}")
            } else {
                format!("no timestamp for pose {first} (and {} other poses)", missing.len() - 1)
            },
        }),
    }
}

/// Writes `poses` (`(id, pose)`, any order) as a trajectory in `format`, in increasing id order
/// (module documentation). `timestamps` gives the time of every id (TUM and CSV); without it the
/// TUM time is the id and the CSV timestamp field is empty.
///
/// # Errors
/// [`Error::InvalidGraph`] (source `<poses>`) if an id appears twice or a pose is not finite;
/// [`Error::InvalidOptions`] for timestamps with [`TrajectoryFormat::Kitti`];
/// [`Error::InvalidGraph`] (source `<timestamps>`) if a pose has no timestamp (see
/// [`check_timestamps`], which names the file); [`Error::Io`] naming `<output>` when writing fails.
/// Everything is checked before the first byte is written.
pub fn write_trajectory<W: Write>(
    poses: &[(u64, Pose)],
    timestamps: Option<&HashMap<u64, f64>>,
    format: TrajectoryFormat,
    mut out: W,
) -> Result<()> {
    let bad = |message: String| Error::InvalidGraph { source_name: "<poses>".to_string(), message };
    if format == TrajectoryFormat::Kitti && timestamps.is_some() {
        return Err(Error::InvalidOptions(
            "the KITTI format has no time column: timestamps cannot be written with it (use tum or csv)".to_string(),
        ));
    }
    let mut order: Vec<usize> = (0..poses.len()).collect();
    order.sort_by_key(|&k| poses[k].0);
    for pair in order.windows(2) {
        if poses[pair[0]].0 == poses[pair[1]].0 {
            return Err(bad(format!("pose {} appears twice", poses[pair[0]].0)));
        }
    }
    if let Some(&(id, _)) = poses.iter().find(|(_, p)| !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite())) {
        return Err(bad(format!("pose {id} is not finite")));
    }
    if let Some(times) = timestamps {
        check_timestamps(poses, times, "<timestamps>")?;
    }
    let time = |id: u64| timestamps.map(|t| t[&id]);
    let io = |source| Error::Io { path: OUTPUT_NAME.into(), source };
    if format == TrajectoryFormat::Csv {
        writeln!(out, "{CSV_HEADER}").map_err(io)?;
    }
    for &k in &order {
        let (id, p) = poses[k];
        let written = match format {
            TrajectoryFormat::Tum => {
                let (qz, qw) = yaw_quaternion(p.theta);
                match time(id) {
                    Some(t) => write!(out, "{}", Exact(t)),
                    None => write!(out, "{id}"),
                }
                .and_then(|()| writeln!(out, " {} {} 0 0 0 {} {}", Exact(p.x), Exact(p.y), Exact(qz), Exact(qw)))
            }
            TrajectoryFormat::Kitti => {
                let (s, c) = p.theta.sin_cos();
                // `0.0 - s` rather than `-s`: no `-0` in the matrix when s = +0.
                writeln!(out, "{} {} 0 {} {} {} 0 {} 0 0 1 0", Exact(c), Exact(0.0 - s), Exact(p.x), Exact(s), Exact(c), Exact(p.y))
            }
            TrajectoryFormat::Csv => {
                let t = time(id).map(|t| Exact(t).to_string()).unwrap_or_default();
                writeln!(out, "{id},{t},{},{},{}", Exact(p.x), Exact(p.y), Exact(p.theta))
            }
        };
        written.map_err(io)?;
    }
    out.flush().map_err(io)
}

/// A 1-based line's [`Error::Parse`].
fn parse_error(source_name: &str, line: usize, message: String) -> Error {
    Error::Parse { source_name: source_name.to_string(), line, message }
}

/// The non-comment, non-blank lines of `reader` as `(1-based line, text)`.
fn data_lines<R: BufRead>(mut reader: R, source_name: &str) -> Result<Vec<(usize, String)>> {
    let mut lines = Vec::new();
    let mut buffer = Vec::new();
    let mut number = 0;
    loop {
        buffer.clear();
        let read = reader
            .read_until(b'\n', &mut buffer)
            .map_err(|source| Error::Io { path: source_name.into(), source })?;
        if read == 0 {
            return Ok(lines);
        }
        number += 1;
        let mut text = std::str::from_utf8(&buffer)
            .map_err(|_| parse_error(source_name, number, "the line is not UTF-8 text".to_string()))?;
        if number == 1 {
            text = text.strip_prefix('\u{feff}').unwrap_or(text);
        }
        let text = text.trim();
        if !text.is_empty() && !text.starts_with('#') {
            lines.push((number, text.to_string()));
        }
    }
}

/// Parses a finite number.
fn finite(text: &str, what: &str) -> std::result::Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("{what} `{text}` is not finite")),
        Err(_) => Err(format!("{what} `{text}` is not a number")),
    }
}

/// Parses a timestamps file (module documentation) from `reader`.
///
/// # Errors
/// [`Error::Parse`] naming `source_name` and the line: not two fields, an id that is not a
/// non-negative integer, a time that is not a finite number, an id given twice (naming its
/// first line); [`Error::Io`] if reading fails.
pub fn parse_timestamps<R: BufRead>(reader: R, source_name: &str) -> Result<HashMap<u64, f64>> {
    let mut times = HashMap::new();
    let mut first_line: HashMap<u64, usize> = HashMap::new();
    for (line, text) in data_lines(reader, source_name)? {
        let fail = |message: String| parse_error(source_name, line, message);
        let fields: Vec<&str> = text.split_whitespace().collect();
        let [id, time] = fields[..] else {
            return Err(fail(format!("expected 2 fields (id timestamp), found {}", fields.len())));
        };
        let id: u64 = id.parse().map_err(|_| fail(format!("id `{id}` is not a non-negative integer")))?;
        let time = finite(time, "timestamp").map_err(fail)?;
        if let Some(first) = first_line.insert(id, line) {
            return Err(fail(format!("duplicate timestamp: pose {id} already has one on line {first}")));
        }
        times.insert(id, time);
    }
    Ok(times)
}

/// Reads a timestamps file (`-` for standard input, gzip-compressed or not, as graphs are read);
/// see [`parse_timestamps`].
pub fn read_timestamps(path: &Path) -> Result<HashMap<u64, f64>> {
    super::read::with_input(path, |reader, name| parse_timestamps(reader, name))
}

/// The yaw of the unit quaternion `(qx, qy, qz, qw)`: `2 atan2(qz, qw)` wrapped into
/// $(-\pi, \pi]$ for a rotation about z (`qx = qy = 0`), the z-y-x Euler yaw otherwise.
fn quaternion_yaw(qx: f64, qy: f64, qz: f64, qw: f64) -> f64 {
    if qx == 0.0 && qy == 0.0 {
        let theta = 2.0 * qz.atan2(qw);
        if theta > std::f64::consts::PI {
            theta - std::f64::consts::TAU
        } else if theta <= -std::f64::consts::PI {
            theta + std::f64::consts::TAU
        } else {
            theta
        }
    } else {
        (2.0 * (qw * qz + qx * qy)).atan2(1.0 - 2.0 * (qy * qy + qz * qz))
    }
}

/// Reads a trajectory written in `format` (e.g. by [`write_trajectory`]) back as `(time, pose)`
/// in line order: TUM gives its time column and the yaw of its quaternion (`z` is ignored);
/// KITTI gives the 0-based index of the pose as its time and `atan2(R10, R00)` as the yaw; CSV
/// needs its header and gives the timestamp, or the id when the field is empty, and `theta` as
/// written. Blank lines and `#` comment lines are ignored.
///
/// # Errors
/// [`Error::Parse`] naming `source_name` and the line: a wrong number of fields, a field that is
/// not a finite number (the CSV id: not a non-negative integer), a missing or wrong CSV header;
/// [`Error::Io`] if reading fails.
pub fn read_trajectory<R: BufRead>(reader: R, source_name: &str, format: TrajectoryFormat) -> Result<Vec<(f64, Pose)>> {
    let lines = data_lines(reader, source_name)?;
    let mut rows = lines.iter();
    if format == TrajectoryFormat::Csv {
        match rows.next() {
            Some((_, header)) if header.split(',').map(str::trim).eq(CSV_HEADER.split(',')) => {}
            Some((line, _)) => return Err(parse_error(source_name, *line, format!("expected the header `{CSV_HEADER}`"))),
            None => return Err(parse_error(source_name, 1, format!("expected the header `{CSV_HEADER}`"))),
        }
    }
    let mut out = Vec::with_capacity(lines.len());
    for (index, (line, text)) in rows.enumerate() {
        let fail = |message: String| parse_error(source_name, *line, message);
        let numbers = |fields: &[&str]| -> Result<Vec<f64>> {
            fields.iter().map(|f| finite(f, "field").map_err(fail)).collect()
        };
        let entry = match format {
            TrajectoryFormat::Tum => {
                let fields: Vec<&str> = text.split_whitespace().collect();
                if fields.len() != 8 {
                    return Err(fail(format!("expected 8 fields (t x y z qx qy qz qw), found {}", fields.len())));
                }
                let v = numbers(&fields)?;
                (v[0], Pose { x: v[1], y: v[2], theta: quaternion_yaw(v[4], v[5], v[6], v[7]) })
            }
            TrajectoryFormat::Kitti => {
                let fields: Vec<&str> = text.split_whitespace().collect();
                if fields.len() != 12 {
                    return Err(fail(format!("expected 12 fields (a 3x4 matrix), found {}", fields.len())));
                }
                let v = numbers(&fields)?;
                (index as f64, Pose { x: v[3], y: v[7], theta: v[4].atan2(v[0]) })
            }
            TrajectoryFormat::Csv => {
                let fields: Vec<&str> = text.split(',').map(str::trim).collect();
                let [id, time, x, y, theta] = fields[..] else {
                    return Err(fail(format!("expected 5 fields ({CSV_HEADER}), found {}", fields.len())));
                };
                let id: u64 = id.parse().map_err(|_| fail(format!("id `{id}` is not a non-negative integer")))?;
                let time = if time.is_empty() { id as f64 } else { finite(time, "timestamp").map_err(fail)? };
                let v = numbers(&[x, y, theta])?;
                (time, Pose { x: v[0], y: v[1], theta: v[2] })
            }
        };
        out.push(entry);
    }
    Ok(out)
}
