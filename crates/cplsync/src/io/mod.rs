//! Reading and writing pose graphs (g2o and TORO 2D), with landmarks and priors (g2o).
//!
//! # Input formats
//! Two line-oriented text formats are read; which one a file uses is detected from its first
//! record (mixing them in one file is an error):
//!
//! | format | records |
//! |--------|---------|
//! | g2o    | `VERTEX_SE2 id x y theta`, `EDGE_SE2 i j dx dy dtheta I11 I12 I13 I22 I23 I33`, `FIX id` |
//! |        | landmarks: `VERTEX_XY id x y`, `EDGE_SE2_XY pose landmark dx dy I11 I12 I22`, CPL-SLAM's `LANDMARK2 pose landmark dx dy I11 I12 I22` |
//! |        | priors: `EDGE_PRIOR_SE2 id x y theta I11 I12 I13 I22 I23 I33`, `EDGE_PRIOR_SE2_XY id x y I11 I12 I22` |
//! | TORO   | `VERTEX2 id x y theta`, `EDGE2 i j dx dy dtheta I11 I12 I22 I33 I13 I23` |
//!
//! The information matrix is given by its upper triangle in the order of the variables
//! `(x, y, theta)`; note that TORO lists the entries in a different order than g2o. Internally
//! (in [`crate::Weights::Information`] and [`crate::Edge::information`]) the g2o order
//! `[I11, I12, I13, I22, I23, I33]` is always used. Records with a position only (observations,
//! position priors) have a $2\times2$ information matrix `[I11, I12, I22]` in the order `(x, y)`.
//!
//! Landmarks and priors (g2o format only; TORO files are pose graphs, and these records in a
//! TORO file are mixed formats):
//! * `VERTEX_XY id x y` is a landmark with an initial position;
//! * `EDGE_SE2_XY pose landmark dx dy ...` and `LANDMARK2 pose landmark dx dy ...` observe a
//!   landmark: `(dx, dy)` is its position in the frame of the pose. They differ in the ids: in
//!   g2o (`EDGE_SE2_XY`) landmarks share the vertex ids with the poses, so an id may name a
//!   pose (in `VERTEX_SE2`, `EDGE_SE2`, `FIX`, a prior, the first id of an observation) or a
//!   landmark (in `VERTEX_XY`, the second id of an observation) but not both, which is an error
//!   on the later line ("id 5 is a landmark (line 3) and a pose (line 9)"); in CPL-SLAM
//!   (`LANDMARK2`) landmark ids are a namespace of their own (landmark 5 and pose 5 are two
//!   vertices). One file cannot use both records. `VERTEX_XY` names a landmark in the namespace
//!   of the file: its own in a file with `LANDMARK2` records, shared otherwise. The graph keeps
//!   the style ([`crate::model::graph::PoseGraph::landmark_style`]) and the writer uses it;
//! * `EDGE_PRIOR_SE2 id x y theta ...` is a prior on a pose in the world frame,
//!   `EDGE_PRIOR_SE2_XY id x y ...` a prior on its position (a GPS fix). A file with priors
//!   cannot have `FIX` lines (the priors fix the gauge);
//! * every landmark must be observed at least once (a `VERTEX_XY` without observations is an
//!   error naming its line), and the poses, landmarks and priors must form one connected graph.
//!
//! Lexical rules:
//! * fields are separated by any whitespace (spaces, tabs); LF and CRLF line endings are accepted;
//!   a UTF-8 byte-order mark at the start of the file is ignored;
//! * empty lines, whitespace-only lines and lines whose first non-blank character is `#` are
//!   ignored. Only *full-line* comments are supported: a `#` after the fields of a record is an
//!   extra field and therefore an error;
//! * every record must have exactly the documented number of fields;
//! * ids are non-negative integers that fit in a `u64`; they need not be contiguous or sorted, and
//!   ids used by edges need no `VERTEX` line. Internal indices are assigned in order of first
//!   appearance;
//! * numbers are anything Rust's `f64` parser accepts except NaN and infinities;
//! * a line may be at most [`MAX_LINE_BYTES`] bytes long (longer lines are rejected without being
//!   read into memory);
//! * every measurement line is one measurement: a blank line is skipped and does not repeat
//!   the previous measurement (as the readers of CPL-SLAM and CPL-Sync do).
//!
//! * `FIX id` names the gauge pose; several `FIX` lines may repeat it but not name different
//!   poses (only one fixed pose is supported), and it must be a pose of the graph;
//! * a gzip-compressed file (or standard input), recognized by its first two bytes `1f 8b`, is
//!   decompressed while it is read; line numbers count the decompressed lines.
//!
//! Every problem with the content is reported as [`crate::Error::Parse`] naming the source and
//! the 1-based line; problems with the graph as a whole (no records, no measurements, a pose
//! without measurements, a landmark never observed, disconnected) as
//! [`crate::Error::InvalidGraph`]. Readers stream the input line by line.
//!
//! # Output
//! [`write_g2o`] writes a graph with a set of poses (and its landmarks at their initial
//! positions, its observations and priors) as g2o with round-trip exact numbers,
//! [`write_g2o_with_landmarks`] the same with given landmark positions (e.g. a solution), and
//! [`write_atomic`] / [`check_writable`] / [`same_destination`] make writing result files safe
//! (regular files are replaced atomically, devices and FIFOs written in place, `-` is standard
//! output); [`remove_temp_files`] lets a signal handler clean up the temporary files of writes in
//! progress.
//!
//! # Other files
//!
//! | module | content |
//! |--------|---------|
//! | [`trajectory`] | trajectory export: the poses as TUM, KITTI or CSV, timestamps files, and a reader for round trips |

pub mod labels;
pub mod trajectory;
mod read;
pub(crate) mod write;

pub use read::{
    parse_graph, parse_landmark_positions, parse_poses, parse_str, read_graph, read_landmark_positions, read_poses, MAX_LINE_BYTES,
};
pub use write::{
    check_writable, remove_temp_files, same_destination, write_atomic, write_g2o,
    write_g2o_with_landmarks,
};

/// The text format of a pose-graph file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Format {
    /// g2o 2D: `VERTEX_SE2`, `EDGE_SE2`, `FIX`; landmarks `VERTEX_XY`, `EDGE_SE2_XY`,
    /// `LANDMARK2` (CPL-SLAM); priors `EDGE_PRIOR_SE2`, `EDGE_PRIOR_SE2_XY`.
    G2o,
    /// TORO 2D: `VERTEX2`, `EDGE2`.
    Toro,
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Format::G2o => "g2o",
            Format::Toro => "TORO",
        })
    }
}
