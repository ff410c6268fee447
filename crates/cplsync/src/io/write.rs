//! Writing g2o files, and writing output files safely.
//!
//! An output path is resolved first ([`Destination`]): symbolic links are followed (the link is
//! kept, its target written); a regular file, existing or new, is replaced atomically through a
//! temporary file in its own directory, keeping the permissions of the file it replaces;
//! anything else (a character device such as `/dev/null`, a FIFO) is written in place, and `-`,
//! `/dev/stdout`, `/dev/fd/N` write to this process's open descriptors. The temporary files are
//! registered while they exist, so that a signal handler can remove them
//! ([`remove_temp_files`]). Unix only (the descriptors are found through `/proc/self/fd`).

use std::ffi::{CString, OsString};
use std::fmt;
use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::os::fd::{FromRawFd, RawFd};
use std::os::unix::ffi::{OsStrExt, OsStringExt};
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};
use std::ptr;
use std::sync::atomic::{AtomicPtr, AtomicU64, AtomicUsize, Ordering};

use crate::error::{Error, Result};
use crate::model::graph::{LandmarkIds, Pose, PoseGraph, Target};

/// Path named in [`Error::Io`] by [`write_g2o`] and [`write_g2o_with_landmarks`], which do not
/// know where their output goes. [`write_atomic`] replaces it by the real path.
pub(crate) const OUTPUT_NAME: &str = "<output>";

/// Distinguishes temporary files created by concurrent calls in one process.
static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Formats an `f64` so that parsing the text gives back the same bits: the shortest
/// round-trip representation, in plain notation for moderate magnitudes and in exponent notation
/// otherwise (Rust's `{}` never uses an exponent, which would make `1e300` 301 characters long).
pub(crate) struct Exact(pub(crate) f64);

impl fmt::Display for Exact {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut text = Vec::with_capacity(32);
        push_exact(&mut text, self.0);
        // Only ASCII was written.
        f.write_str(std::str::from_utf8(&text).map_err(|_| fmt::Error)?)
    }
}

/// Appends [`Exact`]'s text of `v` to `out`: the text of `{}` (plain) or `{:e}` (exponent) of
/// the standard library, laid out from the shortest round-trip digits of `zmij` without going
/// through `core::fmt` (the test `exact_matches_the_standard_formatting` checks the two agree
/// number by number).
pub(crate) fn push_exact(out: &mut Vec<u8>, v: f64) {
    if !v.is_finite() {
        out.extend_from_slice(v.to_string().as_bytes());
        return;
    }
    let magnitude = v.abs();
    let plain = magnitude == 0.0 || (1e-5..1e16).contains(&magnitude);
    let mut buffer = zmij::Buffer::new();
    let text = buffer.format_finite(magnitude);
    if plain && !text.contains('e') {
        // Most numbers: zmij's plain text is the standard library's, except for the ".0" of
        // integers, unless the number is a tie (impossible for integers; for q fractional
        // digits it needs the odd mantissa's binary exponent to be -q - 1).
        let integer = text.strip_suffix(".0");
        let q = -(text.len() as i32 - text.find('.').map_or(text.len(), |dot| dot + 1) as i32);
        if integer.is_some() || odd_mantissa(magnitude).1 != q - 1 {
            if v.is_sign_negative() {
                out.push(b'-');
            }
            out.extend_from_slice(integer.unwrap_or(text).as_bytes());
            return;
        }
    }
    let (mut digits, mut point) = shortest_digits(text);
    if rounds_half_down(magnitude, &digits.0[..digits.1], point) {
        // The standard library rounds an exact tie between two shortest candidates up.
        point += round_up(&mut digits);
    }
    let digits = &digits.0[..digits.1];
    let zeros = |out: &mut Vec<u8>, count: i32| out.extend(std::iter::repeat_n(b'0', count.max(0) as usize));
    if v.is_sign_negative() {
        out.push(b'-');
    }
    let k = digits.len() as i32;
    if digits.is_empty() {
        out.push(b'0');
    } else if plain {
        // The value is 0.d1d2...dk x 10^point.
        if point <= 0 {
            out.extend_from_slice(b"0.");
            zeros(out, -point);
            out.extend_from_slice(digits);
        } else if point >= k {
            out.extend_from_slice(digits);
            zeros(out, point - k);
        } else {
            out.extend_from_slice(&digits[..point as usize]);
            out.push(b'.');
            out.extend_from_slice(&digits[point as usize..]);
        }
    } else {
        out.push(digits[0]);
        if k > 1 {
            out.push(b'.');
            out.extend_from_slice(&digits[1..]);
        }
        out.push(b'e');
        let exponent = point - 1;
        if exponent < 0 {
            out.push(b'-');
        }
        let e = exponent.unsigned_abs();
        let e_digits = [b'0' + (e / 100) as u8, b'0' + (e / 10 % 10) as u8, b'0' + (e % 10) as u8];
        out.extend_from_slice(&e_digits[if e >= 100 { 0 } else if e >= 10 { 1 } else { 2 }..]);
    }
}

/// One line of a g2o file, built without `core::fmt` (numbers by [`push_exact`]).
struct Line(Vec<u8>);

impl Line {
    /// Starts the line with `record` (reusing the buffer).
    fn start(&mut self, record: &str) -> &mut Self {
        self.0.clear();
        self.0.extend_from_slice(record.as_bytes());
        self
    }

    fn id(&mut self, id: u64) -> &mut Self {
        let mut buffer = [0u8; 20];
        let mut at = buffer.len();
        let mut rest = id;
        loop {
            at -= 1;
            buffer[at] = b'0' + (rest % 10) as u8;
            rest /= 10;
            if rest == 0 {
                break;
            }
        }
        self.0.push(b' ');
        self.0.extend_from_slice(&buffer[at..]);
        self
    }

    fn nums(&mut self, values: &[f64]) -> &mut Self {
        for &v in values {
            self.0.push(b' ');
            push_exact(&mut self.0, v);
        }
        self
    }

    fn write<W: Write>(&mut self, out: &mut W) -> std::io::Result<()> {
        self.0.push(b'\n');
        out.write_all(&self.0)
    }
}

/// Whether `v` (positive, finite) lies exactly halfway between the decimal number
/// $0.d_1\ldots d_k \times 10^{\text{point}}$ and the next one up at the same precision, so that
/// another shortest candidate exists at the same distance. Writing $v = m 2^e$ with $m$ odd and
/// $q = \text{point} - k$, $v = (2D + 1) 5^q 2^{q-1}$ holds exactly iff $e = q - 1$ and
/// $m\,5^{\max(-q,0)} = (2D+1)\,5^{\max(q,0)}$ (both sides odd integers; beyond $5^{27}$ no
/// 53-bit $m$ can match).
fn rounds_half_down(v: f64, digits: &[u8], point: i32) -> bool {
    if digits.is_empty() || digits.len() > 18 {
        return false;
    }
    let (m, e) = odd_mantissa(v);
    let q = point - digits.len() as i32;
    if e != q - 1 || q.abs() > 27 {
        return false;
    }
    let d: u128 = digits.iter().fold(0, |acc, &c| acc * 10 + u128::from(c - b'0'));
    let five = |p: i32| 5u128.pow(p.max(0) as u32);
    u128::from(m) * five(-q) == (2 * d + 1) * five(q)
}

/// $v = m 2^e$ with $m$ odd ($v$ positive and finite).
fn odd_mantissa(v: f64) -> (u64, i32) {
    let bits = v.to_bits();
    let (exponent, fraction) = (((bits >> 52) & 0x7ff) as i32, bits & ((1u64 << 52) - 1));
    let (m, e) = if exponent == 0 { (fraction, -1074) } else { (fraction | (1u64 << 52), exponent - 1075) };
    let zeros = m.trailing_zeros();
    (m >> zeros, e + zeros as i32)
}

/// Adds one unit in the last digit (`digits` without trailing zeros, at least one); returns
/// 1 when that carries into a new leading digit (the exponent grows), else 0. Trailing zeros
/// the carry leaves are dropped.
fn round_up(digits: &mut ([u8; 32], usize)) -> i32 {
    let (bytes, k) = digits;
    let mut i = *k;
    while i > 0 {
        i -= 1;
        if bytes[i] == b'9' {
            *k = i; // a trailing zero: dropped
        } else {
            bytes[i] += 1;
            return 0;
        }
    }
    bytes[0] = b'1';
    *k = 1;
    1
}

/// The significant digits of a non-negative decimal number's text (`123.45`, `1e-7`,
/// `1.5e+20`, `0.001`; at most 32 digits) without leading or trailing zeros, and the exponent
/// `point` with value $= 0.d_1d_2\ldots d_k \times 10^{\text{point}}$; no digits for zero.
fn shortest_digits(text: &str) -> (([u8; 32], usize), i32) {
    let (mantissa, exponent) = match text.find(['e', 'E']) {
        Some(at) => (&text[..at], text[at + 1..].parse::<i32>().unwrap_or(0)),
        None => (text, 0),
    };
    let (whole, fraction) = mantissa.split_once('.').unwrap_or((mantissa, ""));
    let mut digits = [0u8; 32];
    let mut k = 0;
    let mut point = whole.len() as i32 + exponent;
    for d in whole.bytes().chain(fraction.bytes()) {
        if k == 0 && d == b'0' {
            point -= 1; // a leading zero
        } else if k < digits.len() {
            digits[k] = d;
            k += 1;
        }
    }
    while k > 0 && digits[k - 1] == b'0' {
        k -= 1;
    }
    ((digits, k), point)
}

/// Writes `graph` as g2o with the given poses (by internal index, e.g. a solution), and its
/// landmarks at their initial positions ([`PoseGraph::landmark_initial`]; a landmark without one
/// gets no `VERTEX_XY` line): as [`write_g2o_with_landmarks`] with those positions. For a graph
/// without landmarks and priors the output is `VERTEX_SE2` lines, `FIX` and `EDGE_SE2` lines only.
///
/// When only some landmarks have an initial position, the `VERTEX_XY` line of a landmark that
/// follows (in internal landmark order) one without a position is written just before the
/// landmark's first observation instead of with the other vertices, so that reading the file
/// back gives the landmarks in the same internal order (the order of first appearance in the
/// file). That is always possible for a graph read from a file; for one built in code whose
/// landmarks are numbered against the order of their first observations
/// ([`PoseGraph::add_landmark_id`]), the landmarks come back renumbered (same ids, positions and
/// observations). A landmark with neither a position nor an observation is not written.
///
/// # Errors
/// As [`write_g2o_with_landmarks`].
pub fn write_g2o<W: Write>(graph: &PoseGraph, poses: &[Pose], out: W) -> Result<()> {
    let landmarks: Vec<Option<(f64, f64)>> = graph.landmark_initial().to_vec();
    write_graph(graph, poses, &landmarks, out)
}

/// Writes `graph` as g2o with the given poses (by internal index, e.g. a solution) and landmark
/// positions (by internal landmark index), in this order:
///
/// 1. `VERTEX_SE2 id x y theta` for every pose, in internal index order;
/// 2. `VERTEX_XY id x y` for every landmark, in internal landmark index order;
/// 3. `FIX id` if the graph has a fixed pose;
/// 4. `EDGE_SE2 i j dx dy dtheta I11 I12 I13 I22 I23 I33` for every edge;
/// 5. every observation as `EDGE_SE2_XY pose landmark dx dy I11 I12 I22` if the graph's
///    [`PoseGraph::landmark_style`] is [`LandmarkIds::Shared`], as CPL-SLAM's
///    `LANDMARK2 pose landmark dx dy I11 I12 I22` if it is [`LandmarkIds::Own`];
/// 6. `EDGE_PRIOR_SE2 id x y theta I11 I12 I13 I22 I23 I33` for every pose prior, then
///    `EDGE_PRIOR_SE2_XY id x y I11 I12 I22` for every position prior.
///
/// Ids are the graph's, information matrices as stored. Every number is written so that reading
/// the file back ([`crate::io::parse_graph`]) gives bitwise identical values: the same poses,
/// landmarks and their internal order, measurements, information matrices, priors, initial
/// estimates (the given poses and positions), fixed pose and landmark style (provided the graph
/// has observations: a file without any reads back as [`LandmarkIds::Shared`]).
///
/// The world pose of a graph made by [`PoseGraph::with_world`] is not part of the user's graph:
/// such a graph is refused (write the graph the priors were given on).
///
/// # Errors
/// [`Error::InvalidGraph`], checked before anything is written, if `poses.len() != graph.n()`
/// or `landmarks.len() != graph.landmark_count()`, a pose or landmark position is not finite,
/// the graph has a world pose ([`PoseGraph::world`]), or its style is
/// [`LandmarkIds::Shared`] and a landmark has the id of a pose (the file could not tell them
/// apart: set [`LandmarkIds::Own`] to write `LANDMARK2`); [`Error::Io`] (path `<output>`) if
/// writing fails.
pub fn write_g2o_with_landmarks<W: Write>(
    graph: &PoseGraph,
    poses: &[Pose],
    landmarks: &[(f64, f64)],
    out: W,
) -> Result<()> {
    if landmarks.len() != graph.landmark_count() {
        return Err(invalid(
            graph,
            format!(
                "cannot write g2o: {} landmark positions given for a graph with {} landmarks",
                landmarks.len(),
                graph.landmark_count()
            ),
        ));
    }
    let landmarks: Vec<Option<(f64, f64)>> = landmarks.iter().copied().map(Some).collect();
    write_graph(graph, poses, &landmarks, out)
}

fn invalid(graph: &PoseGraph, message: String) -> Error {
    Error::InvalidGraph { source_name: graph.name().to_string(), message }
}

/// [`write_g2o_with_landmarks`] with a position per landmark where one is to be written.
fn write_graph<W: Write>(
    graph: &PoseGraph,
    poses: &[Pose],
    landmarks: &[Option<(f64, f64)>],
    out: W,
) -> Result<()> {
    if poses.len() != graph.n() {
        return Err(invalid(
            graph,
            format!(
                "cannot write g2o: {} poses given for a graph with {} poses",
                poses.len(),
                graph.n()
            ),
        ));
    }
    if let Some(w) = graph.world() {
        return Err(invalid(
            graph,
            format!(
                "cannot write g2o: the graph has a world pose (pose {}, made by \
                 PoseGraph::with_world from the priors); write the graph the priors were given on",
                graph.ids()[w]
            ),
        ));
    }
    let ids = graph.ids();
    if let Some((id, p)) = ids
        .iter()
        .zip(poses)
        .find(|(_, p)| !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite()))
    {
        return Err(invalid(
            graph,
            format!("cannot write g2o: pose {id} is not finite ({} {} {})", p.x, p.y, p.theta),
        ));
    }
    let landmark_ids = graph.landmark_ids();
    if let Some((id, (x, y))) = landmark_ids
        .iter()
        .zip(landmarks)
        .filter_map(|(id, l)| l.map(|l| (id, l)))
        .find(|(_, (x, y))| !(x.is_finite() && y.is_finite()))
    {
        let message = format!("cannot write g2o: landmark {id} is not finite ({x} {y})");
        return Err(invalid(graph, message));
    }
    let shared = graph.landmark_style() == LandmarkIds::Shared;
    if shared {
        if let Some(id) = landmark_ids.iter().find(|&&id| graph.index_of(id).is_some()) {
            return Err(invalid(
                graph,
                format!(
                    "cannot write g2o: landmark {id} has the id of a pose, which EDGE_SE2_XY \
                     (landmark ids shared with the poses) cannot express; set the landmark style \
                     to LandmarkIds::Own to write LANDMARK2 records"
                ),
            ));
        }
    }
    let io_error = |source| Error::Io { path: PathBuf::from(OUTPUT_NAME), source };
    let mut out = BufWriter::new(out);
    let mut line = Line(Vec::with_capacity(256));
    for (&id, p) in ids.iter().zip(poses) {
        line.start("VERTEX_SE2").id(id).nums(&[p.x, p.y, p.theta]).write(&mut out).map_err(io_error)?;
    }
    let mut vertices = LandmarkVertices {
        ids: landmark_ids,
        positions: landmarks,
        seen: vec![false; landmarks.len()],
        next: 0,
    };
    vertices.advance(landmarks.len(), &mut out).map_err(io_error)?;
    if let Some(k) = graph.fixed() {
        writeln!(out, "FIX {}", ids[k]).map_err(io_error)?;
    }
    for e in graph.edges() {
        line.start("EDGE_SE2").id(ids[e.i]).id(ids[e.j]).nums(&[e.dx, e.dy, e.dtheta]).nums(&e.information);
        line.write(&mut out).map_err(io_error)?;
    }
    let observation = if shared { "EDGE_SE2_XY" } else { "LANDMARK2" };
    for o in graph.observations() {
        // Pose targets are the position priors of a graph with a world pose, refused above.
        let Target::Landmark(k) = o.target else { continue };
        vertices.introduce(k, &mut out).map_err(io_error)?;
        line.start(observation).id(ids[o.i]).id(landmark_ids[k]).nums(&[o.dx, o.dy]).nums(&o.information);
        line.write(&mut out).map_err(io_error)?;
    }
    // Landmarks with a position that no observation names (the graph is invalid, but reads back).
    for k in 0..landmarks.len() {
        vertices.introduce(k, &mut out).map_err(io_error)?;
    }
    for p in graph.pose_priors() {
        let [i11, i12, i13, i22, i23, i33] = p.information.map(Exact);
        writeln!(
            out,
            "EDGE_PRIOR_SE2 {} {} {} {} {i11} {i12} {i13} {i22} {i23} {i33}",
            ids[p.pose],
            Exact(p.x),
            Exact(p.y),
            Exact(p.theta),
        )
        .map_err(io_error)?;
    }
    for p in graph.position_priors() {
        let [i11, i12, i22] = p.information.map(Exact);
        let (id, x, y) = (ids[p.pose], Exact(p.x), Exact(p.y));
        writeln!(out, "EDGE_PRIOR_SE2_XY {id} {x} {y} {i11} {i12} {i22}").map_err(io_error)?;
    }
    out.flush().map_err(io_error)
}

/// The `VERTEX_XY` lines of [`write_graph`], written so that the landmarks appear in the file in
/// their internal order: the landmarks are introduced (by their `VERTEX_XY` line, or by their
/// first observation if they have no position) in index order where possible.
struct LandmarkVertices<'g> {
    ids: &'g [u64],
    positions: &'g [Option<(f64, f64)>],
    /// Whether each landmark has appeared in the output (by vertex or observation).
    seen: Vec<bool>,
    /// Landmarks below this one have all appeared.
    next: usize,
}

impl LandmarkVertices<'_> {
    /// Writes the `VERTEX_XY` lines of the landmarks from `next` on, below `upto`, in order,
    /// up to the first one that has not appeared and has no position (only its observation can
    /// introduce it).
    fn advance(&mut self, upto: usize, out: &mut impl Write) -> io::Result<()> {
        while self.next < upto {
            if !self.seen[self.next] {
                let Some((x, y)) = self.positions[self.next] else { break };
                writeln!(out, "VERTEX_XY {} {} {}", self.ids[self.next], Exact(x), Exact(y))?;
                self.seen[self.next] = true;
            }
            self.next += 1;
        }
        Ok(())
    }

    /// Before the first line that names landmark `k`: the landmarks before it that have a
    /// position, then its own `VERTEX_XY` line if it has one.
    fn introduce(&mut self, k: usize, out: &mut impl Write) -> io::Result<()> {
        if self.seen[k] {
            return Ok(());
        }
        self.advance(k, out)?;
        if let Some((x, y)) = self.positions[k] {
            writeln!(out, "VERTEX_XY {} {} {}", self.ids[k], Exact(x), Exact(y))?;
        }
        self.seen[k] = true;
        Ok(())
    }
}

/// Where writing to a path leads ([`destination`]).
#[derive(Debug)]
enum Destination {
    /// An open file descriptor of this process: `-` (standard output), or an entry of
    /// `/proc/self/fd` reached through links such as `/dev/stdout` or `/dev/fd/N`. Written through
    /// a duplicate of the descriptor, at its current position (as the process's own writes would be).
    Descriptor(RawFd),
    /// An existing file that is not a regular file (a character or block device, a FIFO, a
    /// descriptor of another process): opened for writing and written in place.
    InPlace(PathBuf),
    /// A regular file, existing (with its permissions) or to be created: replaced atomically
    /// through a temporary file in its directory.
    Regular {
        /// The file, symbolic links resolved.
        path: PathBuf,
        /// The permissions of the existing file; `None` for a new one.
        permissions: Option<fs::Permissions>,
    },
}

/// The most symbolic links [`destination`] follows (Linux's limit for one path).
const MAX_SYMLINKS: usize = 40;

/// What writing to `path` would write: `-` is standard output; symbolic links are followed one
/// by one (a link into this process's `/proc/self/fd` is that descriptor: a pipe behind
/// `/dev/stdout` has no path to resolve to); the file finally named is [`Destination::Regular`]
/// if it is a regular file or does not exist, and [`Destination::InPlace`] otherwise.
///
/// # Errors
/// A directory (`IsADirectory`), a chain of more than [`MAX_SYMLINKS`] links (`ELOOP`), or a
/// failure to read a link or a file's metadata.
fn destination(path: &Path) -> io::Result<Destination> {
    if path == Path::new("-") {
        return Ok(Destination::Descriptor(libc::STDOUT_FILENO));
    }
    let mut current = path.to_path_buf();
    for _ in 0..=MAX_SYMLINKS {
        let metadata = match fs::symlink_metadata(&current) {
            Ok(metadata) => metadata,
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                return Ok(Destination::Regular { path: current, permissions: None });
            }
            Err(e) => return Err(e),
        };
        let kind = metadata.file_type();
        if kind.is_symlink() {
            match descriptor_link(&current) {
                Some(DescriptorLink::Own(fd)) => return Ok(Destination::Descriptor(fd)),
                Some(DescriptorLink::Foreign) => return Ok(Destination::InPlace(current)),
                None => {}
            }
            let target = fs::read_link(&current)?;
            current = directory_of(&current).join(target);
        } else if kind.is_file() {
            return Ok(Destination::Regular { path: current, permissions: Some(metadata.permissions()) });
        } else if kind.is_dir() {
            return Err(io::Error::new(io::ErrorKind::IsADirectory, "is a directory"));
        } else {
            return Ok(Destination::InPlace(current));
        }
    }
    Err(io::Error::from_raw_os_error(libc::ELOOP))
}

/// A link in a `/proc/PID/fd` (or `/proc/PID/task/TID/fd`) directory: an open file of a process.
enum DescriptorLink {
    /// A descriptor of this process.
    Own(RawFd),
    /// A descriptor of another process (opened through the link).
    Foreign,
}

/// Whether `link` is an entry of a process's descriptor directory in `/proc`.
fn descriptor_link(link: &Path) -> Option<DescriptorLink> {
    let fd: RawFd = link.file_name()?.to_str()?.parse().ok()?;
    let dir = fs::canonicalize(directory_of(link)).ok()?;
    let parts: Vec<&std::ffi::OsStr> = dir.strip_prefix("/proc").ok()?.iter().collect();
    let pid = match parts[..] {
        [pid, fd_dir] if fd_dir == "fd" => pid,
        [pid, task, _, fd_dir] if task == "task" && fd_dir == "fd" => pid,
        _ => return None,
    };
    Some(if pid.to_str() == Some(std::process::id().to_string().as_str()) {
        DescriptorLink::Own(fd)
    } else {
        DescriptorLink::Foreign
    })
}

/// A new descriptor for the open file of `fd` (close-on-exec), owned by the returned `File`.
fn duplicate(fd: RawFd) -> io::Result<File> {
    // SAFETY: F_DUPFD_CLOEXEC only creates a descriptor; it fails with EBADF if `fd` is not open.
    let copy = unsafe { libc::fcntl(fd, libc::F_DUPFD_CLOEXEC, 0) };
    if copy < 0 {
        return Err(io::Error::last_os_error());
    }
    // SAFETY: `copy` is a fresh descriptor that nothing else owns.
    Ok(unsafe { File::from_raw_fd(copy) })
}

/// The name of `path` in error messages: `<stdout>` for `-`.
fn shown(path: &Path) -> PathBuf {
    if path == Path::new("-") {
        PathBuf::from("<stdout>")
    } else {
        path.to_path_buf()
    }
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

/// Slots of the registry of temporary files that exist right now ([`remove_temp_files`]).
const TEMP_SLOTS: usize = 64;

/// The registry: each slot is null or a NUL-terminated path owned by a [`Registration`].
static TEMP_PATHS: [AtomicPtr<libc::c_char>; TEMP_SLOTS] =
    [const { AtomicPtr::new(ptr::null_mut()) }; TEMP_SLOTS];

/// How many [`remove_temp_files`] calls are reading [`TEMP_PATHS`]: a path taken out of the
/// registry is freed only when none is.
static SCANNING: AtomicUsize = AtomicUsize::new(0);

/// A path in [`TEMP_PATHS`] while this value lives. Registering fails silently when every slot
/// is taken (more than [`TEMP_SLOTS`] writes at once): that file is then not removed by a signal
/// handler.
struct Registration(Option<usize>);

impl Registration {
    fn new(path: &Path) -> Registration {
        let Ok(text) = CString::new(path.as_os_str().as_bytes()) else { return Registration(None) };
        let raw = text.into_raw();
        for (k, slot) in TEMP_PATHS.iter().enumerate() {
            if slot.compare_exchange(ptr::null_mut(), raw, Ordering::SeqCst, Ordering::SeqCst).is_ok() {
                return Registration(Some(k));
            }
        }
        // SAFETY: `raw` came from `CString::into_raw` and was never shared.
        drop(unsafe { CString::from_raw(raw) });
        Registration(None)
    }
}

impl Drop for Registration {
    fn drop(&mut self) {
        let Some(k) = self.0 else { return };
        let raw = TEMP_PATHS[k].swap(ptr::null_mut(), Ordering::SeqCst);
        // A `remove_temp_files` that loaded `raw` before the swap started its scan before it, so
        // it is counted in SCANNING until it is done with the path.
        while SCANNING.load(Ordering::SeqCst) != 0 {
            std::thread::yield_now();
        }
        // SAFETY: `raw` came from `CString::into_raw` in `new`, and no reader holds it any more.
        drop(unsafe { CString::from_raw(raw) });
    }
}

/// Removes the temporary files of the writes in progress ([`write_atomic`], [`check_writable`]):
/// for a SIGINT or SIGTERM handler that then ends the process with `_exit`, so that an
/// interrupted write leaves nothing behind (the file being replaced is untouched).
/// Async-signal-safe: atomic loads and `unlink(2)` only, no allocation or lock.
pub fn remove_temp_files() {
    SCANNING.fetch_add(1, Ordering::SeqCst);
    for slot in &TEMP_PATHS {
        let path = slot.load(Ordering::SeqCst);
        if !path.is_null() {
            // SAFETY: a path in the registry is a valid C string until SCANNING drops to 0.
            unsafe { libc::unlink(path) };
        }
    }
    SCANNING.fetch_sub(1, Ordering::SeqCst);
}

/// A temporary file next to an output, registered for [`remove_temp_files`] from before it is
/// created until after it is removed or renamed into place. Removed when dropped (also on
/// panic) unless [`TempFile::keep`] was called.
struct TempFile {
    path: PathBuf,
    file: File,
    kept: bool,
    // Dropped after `Drop::drop` has removed the file.
    _registration: Registration,
}

impl TempFile {
    /// Creates `DIR/.NAME.KIND-PID-N` next to `path` (see [`sibling_temp_path`]).
    fn create(path: &Path, kind: &str) -> io::Result<TempFile> {
        let temp = sibling_temp_path(path, kind)?;
        let registration = Registration::new(&temp);
        let file = OpenOptions::new().write(true).create_new(true).open(&temp)?;
        Ok(TempFile { path: temp, file, kept: false, _registration: registration })
    }

    /// Leaves the file in place when dropped (it was renamed).
    fn keep(mut self) {
        self.kept = true;
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if !self.kept {
            let _ = fs::remove_file(&self.path);
        }
    }
}

/// Best-effort flush of a directory entry change (a rename) to disk.
fn sync_directory(dir: &Path) {
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
}

/// The error of `write` with [`OUTPUT_NAME`] replaced by `path`.
fn name_output(error: Error, path: &Path) -> Error {
    match error {
        Error::Io { path: p, source } if p.as_os_str() == OUTPUT_NAME => Error::Io { path: shown(path), source },
        other => other,
    }
}

/// Writes an output file: `write` produces the content, which goes where [`Destination`] says.
///
/// * A regular file (new, or existing, also behind symbolic links, which are kept) is replaced
///   atomically: the content goes to a temporary file in the file's own directory
///   (`.NAME.tmp-PID-N`), which is flushed, fsynced, given the permissions of the file it
///   replaces (a new file gets the default ones), and renamed over it. Readers see the old or
///   the complete new content, never a partial file; on any error (including an error returned
///   by `write`, and a panic in it) the temporary file is removed and an existing file left
///   untouched. The temporary file is registered for [`remove_temp_files`] while it exists.
/// * `-` (standard output), `/dev/stdout`, `/dev/fd/N`: written to the descriptor.
/// * Anything else (`/dev/null`, `/dev/full`, a FIFO): opened and written in place (a FIFO
///   waits for a reader); no temporary file, no rename.
///
/// [`Error::Io`] errors of `write` that name `<output>` (as those of [`write_g2o`] do) are
/// reported with `path` instead (`<stdout>` for `-`).
///
/// # Errors
/// [`Error::Io`] naming `path` if it is a directory, its directory does not exist, the
/// temporary file cannot be created, writing or flushing fails (e.g. ENOSPC on `/dev/full`), or
/// the rename fails; any error returned by `write`.
pub fn write_atomic(path: &Path, write: impl FnOnce(&mut dyn Write) -> Result<()>) -> Result<()> {
    let io_error = |source| Error::Io { path: shown(path), source };
    let file = match destination(path).map_err(io_error)? {
        Destination::Descriptor(fd) => duplicate(fd).map_err(io_error)?,
        Destination::InPlace(target) => OpenOptions::new().write(true).open(target).map_err(io_error)?,
        Destination::Regular { path: target, permissions } => {
            return replace(path, &target, permissions, write);
        }
    };
    let mut out = BufWriter::new(file);
    write(&mut out).map_err(|e| name_output(e, path))?;
    out.flush().map_err(io_error)
}

/// The regular-file case of [`write_atomic`]: replaces `target` (`path` resolved).
fn replace(
    path: &Path,
    target: &Path,
    permissions: Option<fs::Permissions>,
    write: impl FnOnce(&mut dyn Write) -> Result<()>,
) -> Result<()> {
    let io_error = |source| Error::Io { path: path.to_path_buf(), source };
    let temp = TempFile::create(target, "tmp").map_err(io_error)?;
    if let Some(permissions) = permissions {
        temp.file.set_permissions(permissions).map_err(io_error)?;
    }
    let mut out = BufWriter::new(&temp.file);
    write(&mut out).map_err(|e| name_output(e, path))?;
    out.flush().map_err(io_error)?;
    drop(out);
    temp.file.sync_all().map_err(io_error)?;
    fs::rename(&temp.path, target).map_err(io_error)?;
    temp.keep();
    sync_directory(directory_of(target));
    Ok(())
}

/// Checks, before a long computation, that `path` can be written later by [`write_atomic`],
/// following the same rules, without changing anything: for a regular file (new or existing),
/// that its directory exists and a file can be created in it (a registered temporary file is
/// created and removed again); for standard output and `/dev/stdout`-like links, that the
/// descriptor is open for writing; for anything else (devices, FIFOs), that it is writable by
/// `access(2)`, without opening it (opening a FIFO would wait for a reader, and closing it
/// would end the reader's input).
///
/// # Errors
/// [`Error::Io`] naming `path` otherwise (also if it is a directory).
pub fn check_writable(path: &Path) -> Result<()> {
    let io_error = |source| Error::Io { path: shown(path), source };
    match destination(path).map_err(io_error)? {
        Destination::Descriptor(fd) => descriptor_writable(fd).map_err(io_error),
        Destination::InPlace(target) => {
            let text = CString::new(target.into_os_string().into_vec())
                .map_err(|e| io_error(io::Error::new(io::ErrorKind::InvalidInput, e)))?;
            // SAFETY: `text` is a valid C string; access only reads it.
            if unsafe { libc::access(text.as_ptr(), libc::W_OK) } != 0 {
                return Err(io_error(io::Error::last_os_error()));
            }
            Ok(())
        }
        Destination::Regular { path: target, .. } => {
            TempFile::create(&target, "check").map(drop).map_err(io_error)
        }
    }
}

/// Whether descriptor `fd` is open for writing.
fn descriptor_writable(fd: RawFd) -> io::Result<()> {
    // SAFETY: F_GETFL only reads the descriptor's flags; it fails with EBADF if it is not open.
    let flags = unsafe { libc::fcntl(fd, libc::F_GETFL) };
    if flags < 0 {
        return Err(io::Error::last_os_error());
    }
    match flags & libc::O_ACCMODE {
        libc::O_WRONLY | libc::O_RDWR => Ok(()),
        _ => Err(io::Error::new(io::ErrorKind::PermissionDenied, "the descriptor is not open for writing")),
    }
}

/// What identifies an output for [`same_destination`].
#[derive(PartialEq, Eq)]
enum Identity {
    /// An existing file: device and inode.
    Existing(u64, u64),
    /// A file to be created: its directory (canonical when it exists) and name.
    New(PathBuf),
}

/// The identity of the file writing `path` would write; `None` for a character device, which
/// several outputs may share (`/dev/null`, a terminal).
fn identity(path: &Path) -> io::Result<Option<Identity>> {
    let metadata = match destination(path)? {
        Destination::Descriptor(fd) => duplicate(fd)?.metadata()?,
        Destination::InPlace(target) => fs::metadata(target)?,
        Destination::Regular { path: target, permissions: Some(_) } => fs::metadata(target)?,
        Destination::Regular { path: target, permissions: None } => {
            let dir = directory_of(&target);
            let dir = fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
            return Ok(Some(Identity::New(dir.join(target.file_name().unwrap_or_default()))));
        }
    };
    let kind = metadata.file_type();
    Ok((!kind.is_char_device()).then(|| Identity::Existing(metadata.dev(), metadata.ino())))
}

/// Whether writing `a` and writing `b` ([`write_atomic`]) would write the same file, so that one
/// output would replace (or, for a FIFO, interleave with) the other: the same device and inode
/// for existing files (whatever the spelling: symbolic links, `..`, `/dev/stdout` and `-`), the
/// same name in the same directory for new ones. Character devices (`/dev/null`, a terminal)
/// never count: every output written there arrives. Paths that cannot be resolved are compared
/// as given (writing them fails anyway).
pub fn same_destination(a: &Path, b: &Path) -> bool {
    match (identity(a), identity(b)) {
        (Ok(x), Ok(y)) => x.is_some() && x == y,
        _ => a == b,
    }
}

#[cfg(test)]
mod tests {
    use super::Exact;
    use rand::{Rng, SeedableRng};

    /// What [`Exact`] writes, from the standard library's float formatting.
    fn standard(v: f64) -> String {
        let magnitude = v.abs();
        if !v.is_finite() || magnitude == 0.0 || (1e-5..1e16).contains(&magnitude) {
            format!("{v}")
        } else {
            format!("{v:e}")
        }
    }

    #[test]
    fn exact_matches_the_standard_formatting() {
        let mut special = vec![0.0, -0.0, 1.0, -1.0, 0.1, 1e-5, 9.99999e-6, 1e16, 9999999999999998.0, 1e15, 123.0, 1e300,
            -1e-300, f64::MAX, f64::MIN_POSITIVE, 5e-324, -5e-324, 2.5e-308, 1.5, 100.0, 0.30000000000000004, f64::EPSILON,
            f64::NAN, f64::INFINITY, f64::NEG_INFINITY, std::f64::consts::PI, 1e21, 1e22, 12345678901234567890.0,
            // Exact ties between two shortest candidates (the standard library rounds up).
            1059037869298898.25, 1059037869298898.75, 1999999999999999.75, -2251799813685247.75, 562949953421311.875];
        for e in -330..310 {
            let p = 10f64.powi(e);
            special.extend([p, -p, p * 1.5, p * 0.999_999_999_999_999_9, f64::from_bits(p.to_bits() + 1), f64::from_bits(p.to_bits() - 1)]);
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        let random_bits: Vec<f64> = (0..1_000_000).map(|_| f64::from_bits(rng.gen::<u64>())).collect();
        let decimals: Vec<f64> = (0..100_000).map(|_| rng.gen_range(-100_000i64..100_000) as f64 / [1.0, 10.0, 1000.0, 1e6][rng.gen_range(0..4)]).collect();
        let uniform: Vec<f64> = (0..100_000).map(|_| rng.gen_range(-50.0..50.0)).collect();
        // Large magnitudes with short binary fractions, where ties occur.
        let tie_prone: Vec<f64> = (0..200_000).map(|_| (rng.gen_range(1u64 << 40..1u64 << 53) as f64) / [2.0, 4.0, 8.0, 16.0, 64.0][rng.gen_range(0..5)]).collect();
        for v in special.into_iter().chain(random_bits).chain(decimals).chain(uniform).chain(tie_prone) {
            let ours = Exact(v).to_string();
            assert_eq!(ours, standard(v), "bits {:#x}", v.to_bits());
            if v.is_finite() {
                assert_eq!(ours.parse::<f64>().unwrap().to_bits(), v.to_bits(), "{ours} reads back");
            }
        }
    }
}
