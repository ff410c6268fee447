//! Per-edge inlier labels as tab-separated text, and lists of edge indices.
//!
//! # Labels (`solve --labels`, `simulate outliers --labels`, `eval --labels`)
//! One header line, then one line per edge of the graph in edge order, fields separated by
//! one tab (shown here as spaces):
//! ```text
//! edge  from  to  inlier  weight
//! 0     0     1   1       1
//! 17    3     12  0       0
//! ```
//! `edge` is the 0-based index of the measurement in the file's order of edge lines, `from` and
//! `to` its pose ids, `inlier` 1 or 0, `weight` the final weight in $[0, 1]$ (a generator writes
//! 1 for inliers and 0 for outliers). Lines starting with `#` and blank lines are ignored.
//!
//! # Edge lists (`--known-inliers FILE`)
//! The first field of every other line is an edge index; a labels file is therefore also an
//! edge list (its header is skipped), as is a file with one index per line.

use std::io::{BufRead, Write};
use std::path::Path;

use crate::error::{Error, Result};
use crate::model::graph::PoseGraph;

/// One line of a labels file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Label {
    /// 0-based index of the edge in the graph's edge order.
    pub edge: usize,
    /// Id of the edge's first pose.
    pub from: u64,
    /// Id of the edge's second pose.
    pub to: u64,
    /// Whether the edge is (judged or known to be) an inlier.
    pub inlier: bool,
    /// The edge's weight in $[0, 1]$.
    pub weight: f64,
}

/// The header line of a labels file.
pub const LABELS_HEADER: &str = "edge\tfrom\tto\tinlier\tweight";

/// The labels of every edge of `graph` from `inlier` and `weight` (one per edge).
pub fn labels_of(graph: &PoseGraph, inlier: &[bool], weight: &[f64]) -> Vec<Label> {
    let ids = graph.ids();
    graph
        .edges()
        .iter()
        .enumerate()
        .map(|(k, e)| Label { edge: k, from: ids[e.i], to: ids[e.j], inlier: inlier[k], weight: weight[k] })
        .collect()
}

/// Writes labels in the format of the module documentation (weights round-trip exact).
///
/// # Errors
/// [`Error::Io`] naming `<output>` when writing fails.
pub fn write_labels(labels: &[Label], out: &mut dyn Write) -> Result<()> {
    let io = |source| Error::Io { path: "<output>".into(), source };
    writeln!(out, "{LABELS_HEADER}").map_err(io)?;
    for l in labels {
        writeln!(out, "{}\t{}\t{}\t{}\t{:?}", l.edge, l.from, l.to, u8::from(l.inlier), l.weight).map_err(io)?;
    }
    Ok(())
}

/// The data lines of a text file: `(1-based line number, fields)`, without blank lines,
/// `#` comments and (when `header` is given) a first data line starting with it.
fn data_lines<R: BufRead>(reader: R, source_name: &str, header: Option<&str>) -> Result<Vec<(usize, Vec<String>)>> {
    let mut lines = Vec::new();
    for (k, line) in reader.lines().enumerate() {
        let line = line.map_err(|source| Error::Io { path: source_name.into(), source })?;
        let text = line.trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        if lines.is_empty() && header.is_some_and(|h| text.starts_with(h)) {
            continue;
        }
        lines.push((k + 1, text.split_whitespace().map(str::to_string).collect()));
    }
    Ok(lines)
}

fn parse_error(source_name: &str, line: usize, message: String) -> Error {
    Error::Parse { source_name: source_name.to_string(), line, message }
}

/// Parses a labels file and checks it against `graph`: one line per edge, in edge order, with
/// the edge's ids, `inlier` 0 or 1 and a finite weight in $[0, 1]$.
///
/// # Errors
/// [`Error::Parse`] naming the source and line of the first bad line (wrong number of fields,
/// an index out of order or out of range, ids that are not the edge's, a bad flag or weight),
/// or of the end of the file when edges are missing.
pub fn parse_labels<R: BufRead>(reader: R, source_name: &str, graph: &PoseGraph) -> Result<Vec<Label>> {
    let lines = data_lines(reader, source_name, Some("edge"))?;
    let ids = graph.ids();
    let mut labels = Vec::with_capacity(graph.m());
    for (line, fields) in &lines {
        let fail = |message: String| parse_error(source_name, *line, message);
        let [edge, from, to, inlier, weight] = &fields[..] else {
            return Err(fail(format!("expected 5 fields (edge from to inlier weight), found {}", fields.len())));
        };
        let edge: usize = edge.parse().map_err(|_| fail(format!("edge index `{edge}` is not a non-negative integer")))?;
        // Out of range first: a file with more lines than the graph has edges reaches
        // `edge == labels.len() == m`.
        if edge != labels.len() || edge >= graph.m() {
            return Err(fail(if edge >= graph.m() {
                format!("edge index {edge} out of range (the graph has {} edges)", graph.m())
            } else {
                format!("edge {edge} out of order: expected edge {}", labels.len())
            }));
        }
        let e = &graph.edges()[edge];
        let (from, to): (u64, u64) = match (from.parse(), to.parse()) {
            (Ok(a), Ok(b)) => (a, b),
            _ => return Err(fail(format!("pose ids `{from}` `{to}` are not non-negative integers"))),
        };
        if (from, to) != (ids[e.i], ids[e.j]) {
            return Err(fail(format!("edge {edge} joins poses {} and {} in the graph, not {from} and {to}", ids[e.i], ids[e.j])));
        }
        let inlier = match inlier.as_str() {
            "1" => true,
            "0" => false,
            other => return Err(fail(format!("inlier flag `{other}` is neither 1 nor 0"))),
        };
        let weight: f64 = weight.parse().map_err(|_| fail(format!("weight `{weight}` is not a number")))?;
        if !(0.0..=1.0).contains(&weight) {
            return Err(fail(format!("weight {weight} is not in [0, 1]")));
        }
        labels.push(Label { edge, from, to, inlier, weight });
    }
    if labels.len() != graph.m() {
        let last = lines.last().map_or(1, |(l, _)| l + 1);
        return Err(parse_error(source_name, last, format!("{} labels for a graph of {} edges", labels.len(), graph.m())));
    }
    Ok(labels)
}

/// Reads a labels file (`-` for standard input, gzip-compressed or not, as graphs are read);
/// see [`parse_labels`].
pub fn read_labels(path: &Path, graph: &PoseGraph) -> Result<Vec<Label>> {
    super::read::with_input(path, |reader, name| parse_labels(reader, name, graph))
}

/// Parses an edge list (module documentation): indices below `m`, each at most once, in any
/// order; returned sorted.
///
/// # Errors
/// [`Error::Parse`] naming the line of an index that is not a non-negative integer, out of range
/// or repeated.
pub fn parse_edge_list<R: BufRead>(reader: R, source_name: &str, m: usize) -> Result<Vec<usize>> {
    let mut seen = vec![false; m];
    let mut out = Vec::new();
    for (line, fields) in data_lines(reader, source_name, Some("edge"))? {
        let fail = |message: String| parse_error(source_name, line, message);
        let field = &fields[0];
        let k: usize = field.parse().map_err(|_| fail(format!("edge index `{field}` is not a non-negative integer")))?;
        if k >= m {
            return Err(fail(format!("edge index {k} out of range (the graph has {m} edges)")));
        }
        if std::mem::replace(&mut seen[k], true) {
            return Err(fail(format!("edge index {k} listed twice")));
        }
        out.push(k);
    }
    out.sort_unstable();
    Ok(out)
}

/// Reads an edge list (`-` for standard input, gzip-compressed or not); see
/// [`parse_edge_list`].
pub fn read_edge_list(path: &Path, m: usize) -> Result<Vec<usize>> {
    super::read::with_input(path, |reader, name| parse_edge_list(reader, name, m))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Weights;

    fn graph() -> PoseGraph {
        let mut g = PoseGraph::new("g");
        let w = Weights::KappaTau { kappa: 1.0, tau: 1.0 };
        g.add_edge(5, 6, 1.0, 0.0, 0.0, w).unwrap();
        g.add_edge(6, 7, 1.0, 0.0, 0.0, w).unwrap();
        g.add_edge(5, 7, 2.0, 0.0, 0.0, w).unwrap();
        g
    }

    #[test]
    fn labels_round_trip() {
        let g = graph();
        let labels = labels_of(&g, &[true, true, false], &[1.0, 0.75, 0.0]);
        let mut text = Vec::new();
        write_labels(&labels, &mut text).unwrap();
        let text = String::from_utf8(text).unwrap();
        assert!(text.starts_with("edge\tfrom\tto\tinlier\tweight\n0\t5\t6\t1\t1.0\n"));
        assert_eq!(parse_labels(text.as_bytes(), "l", &g).unwrap(), labels);
        // A labels file is an edge list.
        assert_eq!(parse_edge_list(text.as_bytes(), "l", 3).unwrap(), vec![0, 1, 2]);
    }

    #[test]
    fn bad_labels_name_the_line() {
        let g = graph();
        let cases = [
            ("edge from to inlier weight\n0 5 6 1 1\n1 6 7 1\n", 3, "expected 5 fields"),
            ("0 5 6 1 1\n2 5 7 0 0\n", 2, "out of order"),
            ("0 5 6 1 1\n1 6 7 1 1\n3 5 7 0 0\n", 3, "out of range"),
            ("0 5 6 1 1\n1 7 6 1 1\n", 2, "joins poses 6 and 7"),
            ("0 5 6 yes 1\n", 1, "neither 1 nor 0"),
            ("0 5 6 1 NaN\n", 1, "not in [0, 1]"),
            ("0 5 6 1 1.5\n", 1, "not in [0, 1]"),
            ("0 5 6 1 1\n1 6 7 1 1\n", 3, "2 labels for a graph of 3 edges"),
            ("0 5 6 1 1\n1 6 7 1 1\n2 5 7 0 0\n3 5 7 0 0\n", 4, "edge index 3 out of range"),
        ];
        for (text, line, message) in cases {
            match parse_labels(text.as_bytes(), "bad.tsv", &g) {
                Err(Error::Parse { source_name, line: l, message: m }) => {
                    assert_eq!((source_name.as_str(), l), ("bad.tsv", line), "{text:?}: {m}");
                    assert!(m.contains(message), "{text:?}: {m}");
                }
                other => panic!("{text:?}: {other:?}"),
            }
        }
    }

    #[test]
    fn bad_edge_lists_name_the_line() {
        for (text, line, message) in [("0\n-1\n", 2, "not a non-negative"), ("# c\n0\n3\n", 3, "out of range"), ("1\n1\n", 2, "twice")] {
            match parse_edge_list(text.as_bytes(), "k.txt", 3) {
                Err(Error::Parse { line: l, message: m, .. }) => assert!(l == line && m.contains(message), "{text:?}: {l} {m}"),
                other => panic!("{text:?}: {other:?}"),
            }
        }
        assert_eq!(parse_edge_list("2\n0\n".as_bytes(), "k", 3).unwrap(), vec![0, 2]);
    }
}
