//! Typed errors. Library code never panics on user input: every failure is one of these.

use std::path::PathBuf;

/// Everything that can go wrong between reading a pose graph and returning a solution.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A line of an input file could not be used. `line` is 1-based.
    #[error("{source_name}:{line}: {message}")]
    Parse {
        /// File name (or `<stdin>`, `<string>`) the line came from.
        source_name: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong with the line.
        message: String,
    },
    /// A measurement handed to [`crate::PoseGraph::add_edge`] (or `add_observation`,
    /// `add_pose_prior`, `add_position_prior`) is unusable (non-finite value, self-loop,
    /// information not positive definite, ...).
    #[error("{kind} {index}: {message}")]
    InvalidEdge {
        /// What was added: `"edge"`, `"observation"`, `"pose prior"` or `"position prior"`.
        kind: &'static str,
        /// 0-based index of the measurement among those of its kind, in insertion order.
        index: usize,
        /// What is wrong with it.
        message: String,
    },
    /// The graph as a whole cannot be solved (empty, disconnected, ...).
    #[error("{source_name}: {message}")]
    InvalidGraph {
        /// File name, or `<graph>` for graphs built in code.
        source_name: String,
        /// What is wrong with it.
        message: String,
    },
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// The operating-system error.
        #[source]
        source: std::io::Error,
    },
    /// An option is out of its documented range.
    #[error("invalid option: {0}")]
    InvalidOptions(String),
    /// The caller interrupted the computation ([`crate::Options::interrupt`]).
    #[error("interrupted")]
    Interrupted,
    /// A numerical kernel failed (e.g. a factorization of a matrix that must be positive
    /// definite was not). This indicates a bug or an input at the edge of double precision.
    #[error("numerical failure: {0}")]
    Numerical(String),
}

impl Error {
    /// True for errors caused by the input (file content, graph, options), as opposed to I/O
    /// or numerical failures. The CLI maps these to exit code 2.
    pub fn is_input_error(&self) -> bool {
        matches!(
            self,
            Error::Parse { .. }
                | Error::InvalidEdge { .. }
                | Error::InvalidGraph { .. }
                | Error::InvalidOptions(_)
        )
    }
}

/// Result alias used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
