//! Writing g2o files, and safe (atomic) file replacement.

use std::ffi::OsString;
use std::fmt;
use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{Error, Result};
use crate::model::graph::{Pose, PoseGraph};

/// Path named in [`Error::Io`] by [`write_g2o`], which does not know where its output goes.
/// [`write_atomic`] replaces it by the real path.
const OUTPUT_NAME: &str = "<output>";

/// Distinguishes temporary files created by concurrent calls in one process.
static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Formats an `f64` so that parsing the text gives back the same bits: the shortest
/// round-trip representation, in plain notation for moderate magnitudes and in exponent notation
/// otherwise (Rust's `{}` never uses an exponent, which would make `1e300` 301 characters long).
struct Exact(f64);

impl fmt::Display for Exact {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let magnitude = self.0.abs();
        if magnitude == 0.0 || (1e-5..1e16).contains(&magnitude) {
            write!(f, "{}", self.0)
        } else {
            write!(f, "{:e}", self.0)
        }
    }
}

/// Writes `graph` as g2o with the given poses (by internal index, e.g. a solution):
/// one `VERTEX_SE2 id x y theta` line per pose in internal index order, then `FIX id` if the graph
/// has a fixed pose, then every edge as `EDGE_SE2 i j dx dy dtheta I11 I12 I13 I22 I23 I33` with
/// the original ids and the stored information matrix. All numbers are written so that reading
/// the file back gives bitwise identical values.
///
/// # Errors
/// [`Error::InvalidGraph`] if `poses.len() != graph.n()` or a pose is not finite (checked before
/// anything is written); [`Error::Io`] (path `<output>`) if writing fails.
pub fn write_g2o<W: Write>(graph: &PoseGraph, poses: &[Pose], out: W) -> Result<()> {
    let invalid =
        |message: String| Error::InvalidGraph { source_name: graph.name().to_string(), message };
    if poses.len() != graph.n() {
        return Err(invalid(format!(
            "cannot write g2o: {} poses given for a graph with {} poses",
            poses.len(),
            graph.n()
        )));
    }
    let ids = graph.ids();
    if let Some((id, p)) = ids
        .iter()
        .zip(poses)
        .find(|(_, p)| !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite()))
    {
        return Err(invalid(format!(
            "cannot write g2o: pose {id} is not finite ({} {} {})",
            p.x, p.y, p.theta
        )));
    }
    let io_error = |source| Error::Io { path: PathBuf::from(OUTPUT_NAME), source };
    let mut out = BufWriter::new(out);
    for (id, p) in ids.iter().zip(poses) {
        writeln!(out, "VERTEX_SE2 {id} {} {} {}", Exact(p.x), Exact(p.y), Exact(p.theta))
            .map_err(io_error)?;
    }
    if let Some(k) = graph.fixed() {
        writeln!(out, "FIX {}", ids[k]).map_err(io_error)?;
    }
    for e in graph.edges() {
        let [i11, i12, i13, i22, i23, i33] = e.information.map(Exact);
        writeln!(
            out,
            "EDGE_SE2 {} {} {} {} {} {i11} {i12} {i13} {i22} {i23} {i33}",
            ids[e.i],
            ids[e.j],
            Exact(e.dx),
            Exact(e.dy),
            Exact(e.dtheta),
        )
        .map_err(io_error)?;
    }
    out.flush().map_err(io_error)
}

/// The directory a file path lives in (`.` for a bare file name).
fn directory_of(path: &Path) -> &Path {
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir,
        _ => Path::new("."),
    }
}

/// A fresh hidden file name next to `path`: `DIR/.NAME.KIND-PID-N`. Also checks that the
/// directory exists.
fn sibling_temp_path(path: &Path, kind: &str) -> io::Result<PathBuf> {
    let name = path.file_name().ok_or_else(|| {
        io::Error::new(io::ErrorKind::InvalidInput, "not a file path (no file name)")
    })?;
    let dir = directory_of(path);
    if !dir.is_dir() {
        return Err(io::Error::new(
            io::ErrorKind::NotFound,
            format!("directory '{}' does not exist", dir.display()),
        ));
    }
    let mut temp = OsString::from(".");
    temp.push(name);
    let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    temp.push(format!(".{kind}-{}-{n}", std::process::id()));
    Ok(dir.join(temp))
}

/// Removes a temporary file when dropped, unless disarmed (also on panic).
struct TempFile(Option<PathBuf>);

impl Drop for TempFile {
    fn drop(&mut self) {
        if let Some(path) = self.0.take() {
            let _ = fs::remove_file(path);
        }
    }
}

/// Best-effort flush of a directory entry change (a rename) to disk.
fn sync_directory(dir: &Path) {
    #[cfg(unix)]
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    #[cfg(not(unix))]
    let _ = dir;
}

/// Writes a file atomically: `write` produces the content into a temporary file in the same
/// directory (`.NAME.tmp-PID-N`), which is flushed, fsynced and renamed over `path`. Readers of
/// `path` see either the old or the complete new content, never a partial file.
///
/// On any error (including an error returned by `write`, and a panic in it) the temporary file is
/// removed and an existing file at `path` is left untouched. The new file gets default
/// permissions. [`Error::Io`] errors of `write` that name `<output>` (as those of [`write_g2o`]
/// do) are reported with `path` instead.
///
/// # Errors
/// [`Error::Io`] naming `path` if the directory does not exist, the temporary file cannot be
/// created or written, or the rename fails; any error returned by `write`.
pub fn write_atomic(path: &Path, write: impl FnOnce(&mut dyn Write) -> Result<()>) -> Result<()> {
    let io_error = |source| Error::Io { path: path.to_path_buf(), source };
    let temp_path = sibling_temp_path(path, "tmp").map_err(io_error)?;
    let file =
        OpenOptions::new().write(true).create_new(true).open(&temp_path).map_err(io_error)?;
    let mut temp = TempFile(Some(temp_path.clone()));
    let mut out = BufWriter::new(file);
    write(&mut out).map_err(|e| match e {
        Error::Io { path: p, source } if p.as_os_str() == OUTPUT_NAME => io_error(source),
        other => other,
    })?;
    let file = out.into_inner().map_err(|e| io_error(e.into_error()))?;
    file.sync_all().map_err(io_error)?;
    drop(file);
    fs::rename(&temp_path, path).map_err(io_error)?;
    temp.0 = None; // renamed: nothing left to clean up
    sync_directory(directory_of(path));
    Ok(())
}

/// Checks, before a long computation, that `path` can be written later: its directory exists
/// and a file can be created in it (a temporary file is created and removed again), and `path`
/// is not a directory. Does not modify an existing file at `path`.
///
/// # Errors
/// [`Error::Io`] naming `path` otherwise.
pub fn check_writable(path: &Path) -> Result<()> {
    let io_error = |source| Error::Io { path: path.to_path_buf(), source };
    if path.is_dir() {
        return Err(io_error(io::Error::new(io::ErrorKind::IsADirectory, "is a directory")));
    }
    let temp_path = sibling_temp_path(path, "check").map_err(io_error)?;
    let file =
        OpenOptions::new().write(true).create_new(true).open(&temp_path).map_err(io_error)?;
    drop(file);
    fs::remove_file(&temp_path).map_err(io_error)
}
