//! Streaming readers for g2o and TORO 2D pose-graph files (see the [module docs](super)).

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::str::SplitWhitespace;

use super::Format;
use crate::error::{Error, Result};
use crate::model::graph::{Pose, PoseDefect, PoseGraph, Weights};

/// The longest line accepted, in bytes, not counting the line ending (1 MiB).
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// Size of the read buffer used for files.
const READ_BUFFER_BYTES: usize = 1 << 16;

/// Longest record (`EDGE_SE2` / `EDGE2`), in fields after the record type.
const MAX_FIELDS: usize = 11;

/// Tokens longer than this are shortened in error messages.
const MAX_SHOWN_TOKEN_CHARS: usize = 40;

const VERTEX_FIELDS: [&str; 4] = ["id", "x", "y", "theta"];
const EDGE_SE2_FIELDS: [&str; 11] =
    ["i", "j", "dx", "dy", "dtheta", "I11", "I12", "I13", "I22", "I23", "I33"];
const EDGE2_FIELDS: [&str; 11] =
    ["i", "j", "dx", "dy", "dtheta", "I11", "I12", "I22", "I33", "I13", "I23"];
const FIX_FIELDS: [&str; 1] = ["id"];

/// The record types understood by the readers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Record {
    VertexSe2,
    EdgeSe2,
    Fix,
    Vertex2,
    Edge2,
}

impl Record {
    fn from_token(token: &str) -> Option<Record> {
        Some(match token {
            "VERTEX_SE2" => Record::VertexSe2,
            "EDGE_SE2" => Record::EdgeSe2,
            "FIX" => Record::Fix,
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
            Record::Vertex2 => "VERTEX2",
            Record::Edge2 => "EDGE2",
        }
    }

    fn format(self) -> Format {
        match self {
            Record::VertexSe2 | Record::EdgeSe2 | Record::Fix => Format::G2o,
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
        }
    }
}

fn parse_error(source_name: &str, line: usize, message: String) -> Error {
    Error::Parse { source_name: source_name.to_string(), line, message }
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
/// if the input holds no records. Errors of `handle` are reported on the record's line.
fn for_each_record<R: BufRead>(
    reader: R,
    source_name: &str,
    mut handle: impl FnMut(Record, &[&str], usize) -> std::result::Result<(), String>,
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
                    "unknown record type {} (expected VERTEX_SE2, EDGE_SE2, FIX for g2o \
                     or VERTEX2, EDGE2 for TORO)",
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
        handle(record, fields, line).map_err(|message| parse_error(source_name, line, message))?;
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

/// What [`parse_graph`] remembers of the lines read so far, for messages that name lines.
#[derive(Default)]
struct GraphLines {
    /// Lines of the vertex definitions (duplicates are errors).
    vertices: VertexLines,
    /// The first `FIX` record: the id and its line.
    fix: Option<(u64, usize)>,
    /// The line where each pose first appeared, by internal index (the order of first
    /// appearance).
    first_line: Vec<usize>,
}

/// Adds the record on one line to `graph`. A second `FIX` line naming a different pose is an
/// error (only one fixed pose, the gauge anchor, is supported); repeating one is not.
fn add_record(
    graph: &mut PoseGraph,
    lines: &mut GraphLines,
    record: Record,
    fields: &[&str],
    line: usize,
) -> std::result::Result<(), String> {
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
                    ));
                }
                Some(_) => {}
                None => lines.fix = Some((id, line)),
            }
            graph.fix(id);
        }
    }
    lines.first_line.resize(graph.n(), line);
    Ok(())
}

/// Parses a pose graph (g2o or TORO 2D, detected from the first record) from `reader`,
/// streaming it line by line. `source_name` is used in error messages (a file name, `<stdin>`).
///
/// Every edge line becomes one measurement (parallel edges are kept); blank lines and full-line
/// `#` comments are skipped. `FIX id` declares the gauge pose: several `FIX` lines may name the
/// same pose, not different ones. After reading, the graph is checked as by
/// [`PoseGraph::validate`], with the lines named where a pose is at fault.
///
/// # Errors
/// [`Error::Parse`] with the 1-based line for any bad line (unknown record type, wrong number of
/// fields, bad id or number, NaN/infinity, information not positive definite, self-loop,
/// duplicate vertex, a second `FIX` naming another pose, mixed formats, line over
/// [`MAX_LINE_BYTES`], invalid UTF-8), and on the `FIX` line for a fixed pose that has neither a
/// vertex nor an edge ("FIX 42: no such pose"); [`Error::InvalidGraph`] if the input has no
/// records or no edges, a pose has no edge (naming it and the line where it first appears), or
/// the graph is disconnected (naming one pose from each of two components); [`Error::Io`] if
/// reading fails.
pub fn parse_graph<R: BufRead>(reader: R, source_name: &str) -> Result<(PoseGraph, Format)> {
    let mut graph = PoseGraph::new(source_name);
    let mut lines = GraphLines::default();
    let format = for_each_record(reader, source_name, |record, fields, line| {
        add_record(&mut graph, &mut lines, record, fields, line)
    })?;
    let Some(format) = format else {
        return Err(Error::InvalidGraph {
            source_name: source_name.to_string(),
            message: "the file contains no pose-graph records \
                      (VERTEX_SE2/EDGE_SE2/FIX lines for g2o or VERTEX2/EDGE2 lines for TORO)"
                .to_string(),
        });
    };
    // The checks of `validate` that can name a line; `validate` makes the others (a graph
    // without edges first: its poses are all isolated).
    if graph.m() > 0 {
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
/// elsewhere. Returns `(id, pose)` in file order. Edge and `FIX` lines are allowed and ignored
/// (they must still have the right record type and number of fields, and the file must not mix
/// g2o and TORO records); the lexical rules are those of [`parse_graph`].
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
