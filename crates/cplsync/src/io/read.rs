//! Streaming readers for g2o and TORO 2D pose-graph files, with landmarks and priors (see the
//! [module docs](super)).

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::str::SplitWhitespace;

use super::Format;
use crate::error::{Error, Result};
use crate::model::graph::{LandmarkIds, Pose, PoseDefect, PoseGraph, Target, Weights};

/// The longest line accepted, in bytes, not counting the line ending (1 MiB).
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// Size of the read buffer used for files.
const READ_BUFFER_BYTES: usize = 1 << 16;

/// Longest record (`EDGE_SE2` / `EDGE2`; `EDGE_PRIOR_SE2` has 10), in fields after the record
/// type.
const MAX_FIELDS: usize = 11;

/// Tokens longer than this are shortened in error messages.
const MAX_SHOWN_TOKEN_CHARS: usize = 40;

const VERTEX_FIELDS: [&str; 4] = ["id", "x", "y", "theta"];
const EDGE_SE2_FIELDS: [&str; 11] =
    ["i", "j", "dx", "dy", "dtheta", "I11", "I12", "I13", "I22", "I23", "I33"];
const EDGE2_FIELDS: [&str; 11] =
    ["i", "j", "dx", "dy", "dtheta", "I11", "I12", "I22", "I33", "I13", "I23"];
const FIX_FIELDS: [&str; 1] = ["id"];
const VERTEX_XY_FIELDS: [&str; 3] = ["id", "x", "y"];
const OBSERVATION_FIELDS: [&str; 7] = ["pose", "landmark", "dx", "dy", "I11", "I12", "I22"];
const PRIOR_SE2_FIELDS: [&str; 10] =
    ["id", "x", "y", "theta", "I11", "I12", "I13", "I22", "I23", "I33"];
const PRIOR_SE2_XY_FIELDS: [&str; 6] = ["id", "x", "y", "I11", "I12", "I22"];

/// The record types, as listed in error messages.
const G2O_RECORDS: &str = "VERTEX_SE2, EDGE_SE2, FIX, VERTEX_XY, EDGE_SE2_XY, LANDMARK2, \
                           EDGE_PRIOR_SE2, EDGE_PRIOR_SE2_XY";
const TORO_RECORDS: &str = "VERTEX2, EDGE2";

/// The record types understood by the readers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Record {
    VertexSe2,
    EdgeSe2,
    Fix,
    /// g2o landmark vertex `VERTEX_XY id x y`.
    VertexXy,
    /// g2o landmark observation `EDGE_SE2_XY pose landmark dx dy I11 I12 I22` (landmark ids
    /// shared with the poses).
    EdgeSe2Xy,
    /// CPL-SLAM landmark observation `LANDMARK2 pose landmark dx dy I11 I12 I22` (landmark ids of
    /// their own).
    Landmark2,
    /// g2o pose prior `EDGE_PRIOR_SE2 id x y theta I11 I12 I13 I22 I23 I33`.
    PriorSe2,
    /// g2o position prior `EDGE_PRIOR_SE2_XY id x y I11 I12 I22`.
    PriorSe2Xy,
    Vertex2,
    Edge2,
}

impl Record {
    fn from_token(token: &str) -> Option<Record> {
        Some(match token {
            "VERTEX_SE2" => Record::VertexSe2,
            "EDGE_SE2" => Record::EdgeSe2,
            "FIX" => Record::Fix,
            "VERTEX_XY" => Record::VertexXy,
            "EDGE_SE2_XY" => Record::EdgeSe2Xy,
            "LANDMARK2" => Record::Landmark2,
            "EDGE_PRIOR_SE2" => Record::PriorSe2,
            "EDGE_PRIOR_SE2_XY" => Record::PriorSe2Xy,
            "VERTEX2" => Record::Vertex2,
            "EDGE2" => Record::Edge2,
            _ => return None,
        })
    }

    fn token(self) -> &'static str {
        match self {
            Record::VertexSe2 => "VERTEX_SE2",
            Record::EdgeSe2 => "EDGE_SE2",
            Record::Fix => "FIX",
            Record::VertexXy => "VERTEX_XY",
            Record::EdgeSe2Xy => "EDGE_SE2_XY",
            Record::Landmark2 => "LANDMARK2",
            Record::PriorSe2 => "EDGE_PRIOR_SE2",
            Record::PriorSe2Xy => "EDGE_PRIOR_SE2_XY",
            Record::Vertex2 => "VERTEX2",
            Record::Edge2 => "EDGE2",
        }
    }

    fn format(self) -> Format {
        match self {
            Record::VertexSe2
            | Record::EdgeSe2
            | Record::Fix
            | Record::VertexXy
            | Record::EdgeSe2Xy
            | Record::Landmark2
            | Record::PriorSe2
            | Record::PriorSe2Xy => Format::G2o,
            Record::Vertex2 | Record::Edge2 => Format::Toro,
        }
    }

    /// Names of the fields after the record type, in file order.
    fn field_names(self) -> &'static [&'static str] {
        match self {
            Record::VertexSe2 | Record::Vertex2 => &VERTEX_FIELDS,
            Record::EdgeSe2 => &EDGE_SE2_FIELDS,
            Record::Edge2 => &EDGE2_FIELDS,
            Record::Fix => &FIX_FIELDS,
            Record::VertexXy => &VERTEX_XY_FIELDS,
            Record::EdgeSe2Xy | Record::Landmark2 => &OBSERVATION_FIELDS,
            Record::PriorSe2 => &PRIOR_SE2_FIELDS,
            Record::PriorSe2Xy => &PRIOR_SE2_XY_FIELDS,
        }
    }
}

fn parse_error(source_name: &str, line: usize, message: String) -> Error {
    Error::Parse { source_name: source_name.to_string(), line, message }
}

/// An error found while handling a record: on the record's own line, or on an earlier line (a
/// problem that only became certain later, see [`IdStyle`]).
#[derive(Debug)]
enum RecordError {
    /// On the line being handled.
    Here(String),
    /// On the given (earlier) line.
    At(usize, String),
}

impl From<String> for RecordError {
    fn from(message: String) -> Self {
        RecordError::Here(message)
    }
}

/// A token as shown in error messages: escaped, and shortened if very long.
fn show(token: &str) -> String {
    let mut chars = token.chars();
    let head: String = chars.by_ref().take(MAX_SHOWN_TOKEN_CHARS).collect();
    let ellipsis = if chars.next().is_some() { "..." } else { "" };
    format!("'{}{ellipsis}'", head.escape_debug())
}

/// Splits a reader into lines of bounded length, reusing one buffer.
struct Lines<'s, R> {
    reader: R,
    buf: Vec<u8>,
    line: usize,
    source_name: &'s str,
}

impl<'s, R: BufRead> Lines<'s, R> {
    fn new(reader: R, source_name: &'s str) -> Self {
        Lines { reader, buf: Vec::new(), line: 0, source_name }
    }

    /// The next line (1-based number and text without its line ending), or `None` at the end.
    /// Never reads more than [`MAX_LINE_BYTES`] + 2 bytes of one line. Corrupt gzip data
    /// ([`CorruptGzip`]) is a parse error on the line being read; other read errors are
    /// [`Error::Io`].
    fn next_line(&mut self) -> Result<Option<(usize, &str)>> {
        self.buf.clear();
        let limit = MAX_LINE_BYTES as u64 + 2; // room for the content and "\r\n"
        let read = (&mut self.reader)
            .take(limit)
            .read_until(b'\n', &mut self.buf)
            .map_err(|source| match source.get_ref().and_then(|e| e.downcast_ref::<CorruptGzip>()) {
                Some(corrupt) => parse_error(self.source_name, self.line + 1, corrupt.to_string()),
                None => Error::Io { path: PathBuf::from(self.source_name), source },
            })?;
        if read == 0 {
            return Ok(None);
        }
        self.line += 1;
        let (line, source_name) = (self.line, self.source_name);
        let mut bytes = self.buf.as_slice();
        if let Some(rest) = bytes.strip_suffix(b"\n") {
            bytes = rest;
        }
        if let Some(rest) = bytes.strip_suffix(b"\r") {
            bytes = rest;
        }
        if bytes.len() > MAX_LINE_BYTES {
            return Err(parse_error(
                source_name,
                line,
                format!(
                    "line is longer than {MAX_LINE_BYTES} bytes (1 MiB); \
                     this does not look like a pose-graph file"
                ),
            ));
        }
        let text = std::str::from_utf8(bytes).map_err(|e| {
            parse_error(
                source_name,
                line,
                format!(
                    "line is not valid UTF-8 text (invalid byte at column {}); \
                     is this a binary file?",
                    e.valid_up_to() + 1
                ),
            )
        })?;
        let text = if line == 1 { text.strip_prefix('\u{feff}').unwrap_or(text) } else { text };
        Ok(Some((line, text)))
    }
}

/// Takes exactly the fields of `record` from `tokens` into `storage`.
fn take_fields<'a, 'b>(
    record: Record,
    tokens: &mut SplitWhitespace<'a>,
    storage: &'b mut [&'a str; MAX_FIELDS],
) -> std::result::Result<&'b [&'a str], String> {
    let names = record.field_names();
    let expected = names.len();
    let mut found = 0;
    while let Some(token) = tokens.next() {
        if found == expected {
            let extra = 1 + tokens.count();
            let hint = if token.starts_with('#') {
                "; comments are only allowed on lines of their own"
            } else {
                ""
            };
            return Err(format!(
                "too many fields: {} expects {expected} fields after the record type ({}), \
                 found {} ({extra} extra){hint}",
                record.token(),
                names.join(" "),
                expected + extra,
            ));
        }
        storage[found] = token;
        found += 1;
    }
    if found < expected {
        return Err(format!(
            "too few fields: {} expects {expected} fields after the record type ({}), \
             found {found}; is the line truncated?",
            record.token(),
            names.join(" "),
        ));
    }
    Ok(&storage[..expected])
}

/// Runs `handle(record, fields, line)` for every record of the input, after checking the record
/// type, the format consistency and the number of fields. Returns the detected format, or `None`
/// if the input holds no records. Errors of `handle` are reported on the record's line
/// ([`RecordError::Here`]) or on the line they name ([`RecordError::At`]).
fn for_each_record<R: BufRead>(
    reader: R,
    source_name: &str,
    mut handle: impl FnMut(Record, &[&str], usize) -> std::result::Result<(), RecordError>,
) -> Result<Option<Format>> {
    let mut lines = Lines::new(reader, source_name);
    // The detected format and the line it was detected from.
    let mut detected: Option<(Format, usize)> = None;
    while let Some((line, text)) = lines.next_line()? {
        let mut tokens = text.split_whitespace();
        let Some(token) = tokens.next() else { continue };
        if token.starts_with('#') {
            continue;
        }
        let record = Record::from_token(token).ok_or_else(|| {
            parse_error(
                source_name,
                line,
                format!(
                    "unknown record type {} (expected {G2O_RECORDS} for g2o \
                     or {TORO_RECORDS} for TORO)",
                    show(token)
                ),
            )
        })?;
        match detected {
            None => detected = Some((record.format(), line)),
            Some((format, first)) if format != record.format() => {
                return Err(parse_error(
                    source_name,
                    line,
                    format!(
                        "mixed formats: {} is a {} record, but the file was detected as {format} \
                         from line {first}",
                        record.token(),
                        record.format(),
                    ),
                ));
            }
            Some(_) => {}
        }
        let mut storage = [""; MAX_FIELDS];
        let fields = take_fields(record, &mut tokens, &mut storage)
            .map_err(|message| parse_error(source_name, line, message))?;
        handle(record, fields, line).map_err(|error| match error {
            RecordError::Here(message) => parse_error(source_name, line, message),
            RecordError::At(at, message) => parse_error(source_name, at, message),
        })?;
    }
    Ok(detected.map(|(format, _)| format))
}

/// Parses a pose id: a non-negative integer that fits in a `u64`.
fn parse_id(text: &str, field: &str) -> std::result::Result<u64, String> {
    text.parse::<u64>().map_err(|e| match e.kind() {
        std::num::IntErrorKind::PosOverflow => format!(
            "field '{field}': id {} is too large (ids must fit in 64 bits, at most {})",
            show(text),
            u64::MAX
        ),
        _ => format!(
            "field '{field}': {} is not a valid id (ids are non-negative integers)",
            show(text)
        ),
    })
}

/// Parses a finite floating-point number.
fn parse_number(text: &str, field: &str) -> std::result::Result<f64, String> {
    let value: f64 =
        text.parse().map_err(|_| format!("field '{field}': {} is not a number", show(text)))?;
    if !value.is_finite() {
        return Err(format!(
            "field '{field}': {} is not a finite number (NaN and infinity are not allowed)",
            show(text)
        ));
    }
    Ok(value)
}

/// Parses the fields of `record` from index `start` on as numbers.
fn parse_numbers<const N: usize>(
    record: Record,
    fields: &[&str],
    start: usize,
) -> std::result::Result<[f64; N], String> {
    let names = record.field_names();
    let mut values = [0.0; N];
    for (k, value) in values.iter_mut().enumerate() {
        *value = parse_number(fields[start + k], names[start + k])?;
    }
    Ok(values)
}

/// Fields of a `VERTEX_SE2` / `VERTEX2` line: `id x y theta`.
fn parse_vertex(record: Record, fields: &[&str]) -> std::result::Result<(u64, Pose), String> {
    let id = parse_id(fields[0], "id")?;
    let [x, y, theta] = parse_numbers(record, fields, 1)?;
    Ok((id, Pose { x, y, theta }))
}

/// Remembers the line of every vertex definition to report duplicates.
#[derive(Default)]
struct VertexLines(HashMap<u64, usize>);

impl VertexLines {
    fn define(&mut self, id: u64, line: usize) -> std::result::Result<(), String> {
        match self.0.insert(id, line) {
            Some(first) => {
                Err(format!("duplicate vertex: vertex {id} is already defined on line {first}"))
            }
            None => Ok(()),
        }
    }
}

/// A parsed `EDGE_SE2` / `EDGE2` line, information in g2o order.
struct EdgeRecord {
    from: u64,
    to: u64,
    dx: f64,
    dy: f64,
    dtheta: f64,
    information: [f64; 6],
}

/// Fields of an edge line. g2o: `i j dx dy dtheta I11 I12 I13 I22 I23 I33`;
/// TORO: `i j dx dy dtheta I11 I12 I22 I33 I13 I23`.
fn parse_edge(record: Record, fields: &[&str]) -> std::result::Result<EdgeRecord, String> {
    let from = parse_id(fields[0], "i")?;
    let to = parse_id(fields[1], "j")?;
    let [dx, dy, dtheta] = parse_numbers(record, fields, 2)?;
    let info: [f64; 6] = parse_numbers(record, fields, 5)?;
    let information = match record {
        Record::Edge2 => {
            let [i11, i12, i22, i33, i13, i23] = info;
            [i11, i12, i13, i22, i23, i33]
        }
        _ => info,
    };
    Ok(EdgeRecord { from, to, dx, dy, dtheta, information })
}

/// The message of an error returned by [`PoseGraph`] methods, for re-wrapping with a line.
fn graph_message(error: Error) -> String {
    match error {
        Error::InvalidEdge { message, .. } | Error::InvalidGraph { message, .. } => message,
        other => other.to_string(),
    }
}

/// How the landmark ids of a file relate to its pose ids, as far as the records read so far
/// tell ([`LandmarkIds`]). `EDGE_SE2_XY` shares the ids with the poses (g2o), `LANDMARK2` gives
/// the landmarks a namespace of their own (CPL-SLAM); one file cannot use both. `VERTEX_XY`
/// follows the file's observations: its ids are shared unless the file has `LANDMARK2` records.
///
/// In the shared style no id may name both a pose and a landmark. That a file is shared is
/// certain only at its first `EDGE_SE2_XY`, or at its end without `LANDMARK2`: a clash found
/// before (a `VERTEX_XY` id that is also a pose) waits in `pending` until then, and is reported
/// on its own line; a `LANDMARK2` record drops it.
#[derive(Default)]
struct IdStyle {
    /// The style, the record that decided it and its line.
    decided: Option<(LandmarkIds, Record, usize)>,
    /// The first clash of a landmark id with a pose id while the style is undecided: its line
    /// and message.
    pending: Option<(usize, String)>,
}

impl IdStyle {
    /// Notes an observation record (`EDGE_SE2_XY` or `LANDMARK2`) on `line`. Errors if the file
    /// already used the other kind, or (for `EDGE_SE2_XY`) if a clash is pending: that one is
    /// reported on its own, earlier line.
    fn observe(&mut self, record: Record, line: usize) -> std::result::Result<(), RecordError> {
        let style =
            if record == Record::Landmark2 { LandmarkIds::Own } else { LandmarkIds::Shared };
        match self.decided {
            Some((first, first_record, first_line)) if first != style => {
                Err(RecordError::Here(format!(
                    "{} cannot be mixed with {} (line {first_line}) in one file: EDGE_SE2_XY \
                     (g2o) landmarks share their ids with the poses, LANDMARK2 (CPL-SLAM) \
                     landmarks have ids of their own, so the landmark ids would be ambiguous",
                    record.token(),
                    first_record.token(),
                )))
            }
            Some(_) => Ok(()),
            None => {
                self.decided = Some((style, record, line));
                match (style, self.pending.take()) {
                    (LandmarkIds::Shared, Some((at, message))) => Err(RecordError::At(at, message)),
                    _ => Ok(()),
                }
            }
        }
    }

    /// The style of the whole file, once it is read (shared unless it has `LANDMARK2`).
    fn style(&self) -> LandmarkIds {
        match self.decided {
            Some((style, _, _)) => style,
            None => LandmarkIds::Shared,
        }
    }
}

/// The message for an id that names a pose (first on `pose_line`) and a landmark (first on
/// `landmark_line`) in a file whose landmarks share the vertex ids with the poses.
fn clash_message(id: u64, pose_line: usize, landmark_line: usize) -> String {
    let uses = if pose_line == landmark_line {
        format!("id {id} is both a pose and a landmark on this line")
    } else if landmark_line < pose_line {
        format!("id {id} is a landmark (line {landmark_line}) and a pose (line {pose_line})")
    } else {
        format!("id {id} is a pose (line {pose_line}) and a landmark (line {landmark_line})")
    };
    format!(
        "{uses}: g2o landmarks (VERTEX_XY, EDGE_SE2_XY) share the vertex ids with the poses, \
         so an id cannot be both (CPL-SLAM's LANDMARK2 gives landmarks ids of their own)"
    )
}

/// What [`parse_graph`] remembers of the lines read so far, for messages that name lines.
#[derive(Default)]
struct GraphLines {
    /// Lines of the vertex definitions (duplicates are errors).
    vertices: VertexLines,
    /// Lines of the landmark vertex definitions (`VERTEX_XY`; duplicates are errors).
    landmark_vertices: HashMap<u64, usize>,
    /// The first `FIX` record: the id and its line.
    fix: Option<(u64, usize)>,
    /// The line where each pose first appeared, by internal index (the order of first
    /// appearance).
    first_line: Vec<usize>,
    /// The line where each landmark first appeared, by internal landmark index.
    landmark_first_line: Vec<usize>,
    /// How the landmark ids relate to the pose ids.
    ids: IdStyle,
}

impl GraphLines {
    /// After a record on `line` added the poses from `poses_before` and the landmarks from
    /// `landmarks_before` on: unless the file gives landmarks ids of their own, checks that none
    /// of them has the id of a landmark (a pose) as well. A clash is an error on this line once
    /// the file is known to share the ids, and pending ([`IdStyle`]) before.
    fn check_new_ids(
        &mut self,
        graph: &PoseGraph,
        poses_before: usize,
        landmarks_before: usize,
        line: usize,
    ) -> std::result::Result<(), RecordError> {
        if matches!(self.ids.decided, Some((LandmarkIds::Own, _, _))) {
            return Ok(());
        }
        let new_poses = (poses_before..graph.n())
            .filter_map(|p| graph.landmark_index_of(graph.ids()[p]).map(|k| (p, k)));
        let new_landmarks = (landmarks_before..graph.landmark_count())
            .filter_map(|k| graph.index_of(graph.landmark_ids()[k]).map(|p| (p, k)));
        let Some((p, k)) = new_poses.chain(new_landmarks).next() else { return Ok(()) };
        let (pose_line, landmark_line) = (self.first_line[p], self.landmark_first_line[k]);
        let message = clash_message(graph.ids()[p], pose_line, landmark_line);
        match self.ids.decided {
            Some(_) => Err(RecordError::Here(message)),
            None => {
                self.ids.pending.get_or_insert((line, message));
                Ok(())
            }
        }
    }
}

/// Adds the record on one line to `graph`. A second `FIX` line naming a different pose is an
/// error (only one fixed pose, the gauge anchor, is supported); repeating one is not.
fn add_record(
    graph: &mut PoseGraph,
    lines: &mut GraphLines,
    record: Record,
    fields: &[&str],
    line: usize,
) -> std::result::Result<(), RecordError> {
    let (poses_before, landmarks_before) = (graph.n(), graph.landmark_count());
    match record {
        Record::VertexSe2 | Record::Vertex2 => {
            let (id, pose) = parse_vertex(record, fields)?;
            lines.vertices.define(id, line)?;
            graph.add_vertex(id, pose).map_err(graph_message)?;
        }
        Record::EdgeSe2 | Record::Edge2 => {
            let e = parse_edge(record, fields)?;
            let weights = Weights::Information(e.information);
            graph.add_edge(e.from, e.to, e.dx, e.dy, e.dtheta, weights).map_err(graph_message)?;
        }
        Record::Fix => {
            let id = parse_id(fields[0], "id")?;
            match lines.fix {
                Some((first, first_line)) if first != id => {
                    return Err(format!(
                        "only one fixed pose (the gauge anchor) is supported: line {first_line} fixes \
                         pose {first}, line {line} fixes pose {id}"
                    )
                    .into());
                }
                Some(_) => {}
                None => lines.fix = Some((id, line)),
            }
            graph.fix(id);
        }
        Record::VertexXy => {
            let id = parse_id(fields[0], "id")?;
            let [x, y] = parse_numbers(record, fields, 1)?;
            if let Some(&first) = lines.landmark_vertices.get(&id) {
                return Err(format!(
                    "duplicate vertex: landmark {id} is already defined on line {first}"
                )
                .into());
            }
            lines.landmark_vertices.insert(id, line);
            graph.add_landmark_vertex(id, x, y).map_err(graph_message)?;
        }
        Record::EdgeSe2Xy | Record::Landmark2 => {
            lines.ids.observe(record, line)?;
            let pose = parse_id(fields[0], "pose")?;
            let landmark = parse_id(fields[1], "landmark")?;
            let [dx, dy, i11, i12, i22] = parse_numbers(record, fields, 2)?;
            graph.add_observation(pose, landmark, dx, dy, [i11, i12, i22]).map_err(graph_message)?;
        }
        Record::PriorSe2 => {
            let id = parse_id(fields[0], "id")?;
            let [x, y, theta] = parse_numbers(record, fields, 1)?;
            let information: [f64; 6] = parse_numbers(record, fields, 4)?;
            graph
                .add_pose_prior(id, x, y, theta, Weights::Information(information))
                .map_err(graph_message)?;
        }
        Record::PriorSe2Xy => {
            let id = parse_id(fields[0], "id")?;
            let [x, y, i11, i12, i22] = parse_numbers(record, fields, 1)?;
            graph.add_position_prior(id, x, y, [i11, i12, i22]).map_err(graph_message)?;
        }
    }
    lines.first_line.resize(graph.n(), line);
    lines.landmark_first_line.resize(graph.landmark_count(), line);
    lines.check_new_ids(graph, poses_before, landmarks_before, line)
}

/// The first landmark (internal index) that no observation sees.
fn unobserved_landmark(graph: &PoseGraph) -> Option<usize> {
    let mut seen = vec![false; graph.landmark_count()];
    for o in graph.observations() {
        if let Target::Landmark(k) = o.target {
            seen[k] = true;
        }
    }
    seen.iter().position(|&s| !s)
}

/// Parses a pose graph (g2o or TORO 2D, detected from the first record) from `reader`,
/// streaming it line by line. `source_name` is used in error messages (a file name, `<stdin>`).
///
/// Every edge, observation and prior line becomes one measurement (parallel ones are kept);
/// blank lines and full-line `#` comments are skipped (a blank line never repeats the previous
/// measurement). `FIX id` declares the gauge pose: several `FIX` lines may name the same pose,
/// not different ones. Landmarks (`VERTEX_XY`, `EDGE_SE2_XY`, `LANDMARK2`) go to the graph's
/// landmarks, priors (`EDGE_PRIOR_SE2`, `EDGE_PRIOR_SE2_XY`) to its priors; the graph's
/// [`PoseGraph::landmark_style`] is [`LandmarkIds::Own`] for a file with `LANDMARK2` records and
/// [`LandmarkIds::Shared`] otherwise (see the [module docs](super) for the id rules). After
/// reading, the graph is checked as by [`PoseGraph::validate`], with the lines named where a pose
/// or a landmark is at fault.
///
/// # Errors
/// [`Error::Parse`] with the 1-based line for any bad line (unknown record type, wrong number of
/// fields, bad id or number, NaN/infinity, information not positive definite, self-loop,
/// duplicate vertex, a second `FIX` naming another pose, mixed formats, `EDGE_SE2_XY` and
/// `LANDMARK2` in one file, in a file without `LANDMARK2` an id that names a pose and a landmark
/// (on the later of the two lines), line over [`MAX_LINE_BYTES`], invalid UTF-8), and on the
/// `FIX` line for a fixed pose that has neither a vertex nor an edge ("FIX 42: no such pose");
/// [`Error::InvalidGraph`] if the input has no records or no measurements, a pose has no
/// measurement (naming it and the line where it first appears), a landmark is never observed
/// (naming its `VERTEX_XY` line), the graph is disconnected (naming a pose or landmark from
/// each of two components), or it fails another check of [`PoseGraph::validate`] (`FIX` together
/// with priors); [`Error::Io`] if reading fails.
pub fn parse_graph<R: BufRead>(reader: R, source_name: &str) -> Result<(PoseGraph, Format)> {
    let mut graph = PoseGraph::new(source_name);
    let mut lines = GraphLines::default();
    let format = for_each_record(reader, source_name, |record, fields, line| {
        add_record(&mut graph, &mut lines, record, fields, line)
    })?;
    let Some(format) = format else {
        return Err(Error::InvalidGraph {
            source_name: source_name.to_string(),
            message: format!(
                "the file contains no pose-graph records ({} lines for g2o or {} lines for TORO)",
                G2O_RECORDS.replace(", ", "/"),
                TORO_RECORDS.replace(", ", "/"),
            ),
        });
    };
    if let Some((line, message)) = lines.ids.pending.take() {
        // A file without LANDMARK2 records in which a VERTEX_XY id is a pose id as well.
        return Err(parse_error(source_name, line, message));
    }
    graph.set_landmark_style(lines.ids.style());
    // The checks of `validate` that can name a line, in its order; `validate` makes the others
    // (a graph without measurements first: its poses are all isolated; FIX with priors).
    let measured = graph.m() > 0 || !graph.observations().is_empty() || graph.has_priors();
    if measured && !(graph.has_priors() && graph.fixed().is_some()) {
        let defect = graph.pose_defect();
        if let (Some(PoseDefect::NoSuchFixedPose(_)), Some((id, line))) = (defect, lines.fix) {
            return Err(parse_error(source_name, line, format!("FIX {id}: no such pose")));
        }
        if let Some(PoseDefect::Isolated(k)) = defect {
            if let Some(&line) = lines.first_line.get(k) {
                let id = graph.ids()[k];
                return Err(Error::InvalidGraph {
                    source_name: source_name.to_string(),
                    message: format!(
                        "pose {id} (line {line}) has no measurements: it is isolated \
                         (the graph is disconnected)"
                    ),
                });
            }
        }
        if let Some(k) = unobserved_landmark(&graph) {
            let id = graph.landmark_ids()[k];
            let line = lines.landmark_first_line[k];
            return Err(Error::InvalidGraph {
                source_name: source_name.to_string(),
                message: format!(
                    "landmark {id} (VERTEX_XY on line {line}) is never observed: its position is \
                     unobservable (no EDGE_SE2_XY or LANDMARK2 line names it)"
                ),
            });
        }
    }
    graph.validate()?;
    Ok((graph, format))
}

/// [`parse_graph`] on a string.
pub fn parse_str(text: &str, source_name: &str) -> Result<(PoseGraph, Format)> {
    parse_graph(text.as_bytes(), source_name)
}

/// The first two bytes of a gzip stream (RFC 1952).
const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];

/// A decompression failure of [`Gunzip`]: the compressed content is corrupt or truncated. Carried
/// inside an `io::Error` so that [`Lines`] can report it as a bad line of the input.
#[derive(Debug)]
struct CorruptGzip(std::io::Error);

impl std::fmt::Display for CorruptGzip {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "the gzip-compressed input is corrupt or truncated ({})", self.0)
    }
}

impl std::error::Error for CorruptGzip {}

/// Decompresses gzip data (several concatenated members read as one stream, as `gunzip` does),
/// marking decompression errors as [`CorruptGzip`]; errors of the underlying reader pass as they
/// are.
struct Gunzip<R: BufRead>(flate2::bufread::MultiGzDecoder<R>);

impl<R: BufRead> Read for Gunzip<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        use std::io::ErrorKind::{InvalidData, InvalidInput, UnexpectedEof};
        self.0.read(buf).map_err(|e| match e.kind() {
            InvalidData | InvalidInput | UnexpectedEof => std::io::Error::new(InvalidData, CorruptGzip(e)),
            _ => e,
        })
    }
}

/// Calls `parse` with `reader`, decompressed on the fly ([`Gunzip`]) if its content starts with
/// the gzip magic bytes.
fn with_decompression<T>(
    reader: &mut dyn BufRead,
    source_name: &str,
    parse: impl FnOnce(&mut dyn BufRead, &str) -> Result<T>,
) -> Result<T> {
    let head = reader
        .fill_buf()
        .map_err(|source| Error::Io { path: PathBuf::from(source_name), source })?;
    if head.starts_with(&GZIP_MAGIC) {
        let decoder = Gunzip(flate2::bufread::MultiGzDecoder::new(reader));
        let mut decompressed = BufReader::with_capacity(READ_BUFFER_BYTES, decoder);
        return parse(&mut decompressed, source_name);
    }
    parse(reader, source_name)
}

/// Opens `path` for [`read_graph`] / [`read_poses`]; `-` means standard input. Calls `parse`
/// with the reader (decompressed if the content is gzip-compressed) and the source name.
pub(super) fn with_input<T>(
    path: &Path,
    parse: impl FnOnce(&mut dyn BufRead, &str) -> Result<T>,
) -> Result<T> {
    if path == Path::new("-") {
        let stdin = std::io::stdin();
        let mut lock = stdin.lock();
        return with_decompression(&mut lock, "<stdin>", parse);
    }
    let file = File::open(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
    let mut reader = BufReader::with_capacity(READ_BUFFER_BYTES, file);
    with_decompression(&mut reader, &path.display().to_string(), parse)
}

/// Reads a pose graph from a file (`-` for standard input); see [`parse_graph`]. A
/// gzip-compressed input (detected from its first bytes, not its name) is decompressed while it
/// is read. The path (or `<stdin>`) is the source name in errors.
pub fn read_graph(path: &Path) -> Result<(PoseGraph, Format)> {
    with_input(path, |reader, name| parse_graph(reader, name))
}

/// Parses poses from `VERTEX_SE2` / `VERTEX2` lines, e.g. to certify a solution computed
/// elsewhere. Returns `(id, pose)` in file order. Edge, `FIX`, landmark (`VERTEX_XY`,
/// `EDGE_SE2_XY`, `LANDMARK2`) and prior lines are allowed and ignored (they must still have the
/// right record type and number of fields, and the file must not mix g2o and TORO records); the
/// lexical rules are those of [`parse_graph`].
///
/// # Errors
/// [`Error::Parse`] for a bad line (including a vertex defined twice), [`Error::InvalidGraph`] if
/// the input contains no vertex, [`Error::Io`] if reading fails.
pub fn parse_poses<R: BufRead>(reader: R, source_name: &str) -> Result<Vec<(u64, Pose)>> {
    let mut poses = Vec::new();
    let mut vertices = VertexLines::default();
    for_each_record(reader, source_name, |record, fields, line| {
        if let Record::VertexSe2 | Record::Vertex2 = record {
            let (id, pose) = parse_vertex(record, fields)?;
            vertices.define(id, line)?;
            poses.push((id, pose));
        }
        Ok(())
    })?;
    if poses.is_empty() {
        return Err(Error::InvalidGraph {
            source_name: source_name.to_string(),
            message: "the file contains no poses (VERTEX_SE2 or VERTEX2 lines)".to_string(),
        });
    }
    Ok(poses)
}

/// Reads poses from a file (`-` for standard input, gzip-compressed or not, as for
/// [`read_graph`]); see [`parse_poses`].
pub fn read_poses(path: &Path) -> Result<Vec<(u64, Pose)>> {
    with_input(path, |reader, name| parse_poses(reader, name))
}

/// Parses landmark positions from `VERTEX_XY` lines (e.g. of a solution written by `cplsync
/// solve -o`), as [`parse_poses`] parses poses: `(id, (x, y))` in file order, every other record
/// allowed and ignored. An input without `VERTEX_XY` lines gives an empty list (not an error).
///
/// # Errors
/// [`Error::Parse`] for a bad line (including a landmark defined twice), [`Error::Io`] if
/// reading fails.
pub fn parse_landmark_positions<R: BufRead>(reader: R, source_name: &str) -> Result<Vec<(u64, (f64, f64))>> {
    let mut out = Vec::new();
    let mut seen: HashMap<u64, usize> = HashMap::new();
    for_each_record(reader, source_name, |record, fields, line| {
        if record == Record::VertexXy {
            let id = parse_id(fields[0], "id")?;
            let [x, y] = parse_numbers(record, fields, 1)?;
            if let Some(first) = seen.insert(id, line) {
                return Err(format!("duplicate vertex: landmark {id} is already defined on line {first}").into());
            }
            out.push((id, (x, y)));
        }
        Ok(())
    })?;
    Ok(out)
}

/// Reads landmark positions from a file; see [`parse_landmark_positions`].
pub fn read_landmark_positions(path: &Path) -> Result<Vec<(u64, (f64, f64))>> {
    with_input(path, |reader, name| parse_landmark_positions(reader, name))
}
