//! Python bindings of [`cplsync`]: the extension module `cplsync._cplsync`, re-exported by the
//! pure-Python package `cplsync` (`python/cplsync/__init__.py`).
//!
//! A thin layer: it converts numpy arrays and Python arguments to the library's types, calls the
//! library with the GIL released, and maps [`cplsync::Error`] to Python exceptions
//! (`ValueError` for bad input and options, `OSError` and its subclasses for I/O,
//! `RuntimeError` for numerical failures). Every library call runs under
//! [`std::panic::catch_unwind`], so a bug surfaces as a `RuntimeError`, never as a crash or a
//! `PanicException`.

use std::collections::HashSet;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use cplsync::io::Format;
use cplsync::{CertifyReport, Error, Options, Pose, Rank1Preconditioner, Relaxation, Weights};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArrayDyn};
use pyo3::exceptions::{
    PyFileExistsError, PyFileNotFoundError, PyIsADirectoryError, PyKeyboardInterrupt, PyOSError,
    PyPermissionError, PyRuntimeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::PyString;

// ---------------------------------------------------------------------------------------------
// Errors and the panic boundary
// ---------------------------------------------------------------------------------------------

/// Maps a library error to the Python exception documented in the package.
fn to_py_err(e: Error) -> PyErr {
    match e {
        Error::Parse { .. }
        | Error::InvalidEdge { .. }
        | Error::InvalidGraph { .. }
        | Error::InvalidOptions(_) => PyValueError::new_err(e.to_string()),
        Error::Io { path, source } => io_error(&path, &source),
        Error::Numerical(_) => PyRuntimeError::new_err(e.to_string()),
        // Only `solve` sets an interrupt check, and it raises the exception its signal handler
        // raised instead (see `SignalCheck`); this is the fallback.
        Error::Interrupted => PyKeyboardInterrupt::new_err("interrupted"),
    }
}

/// An `OSError` for `path`. With an OS error number, Python's `OSError(errno, strerror,
/// filename)` picks the subclass itself (FileNotFoundError for ENOENT, PermissionError, ...) and
/// fills `errno`, `strerror` and `filename`; otherwise the subclass follows the error kind.
fn io_error(path: &std::path::Path, source: &std::io::Error) -> PyErr {
    let filename = path.display().to_string();
    if let Some(errno) = source.raw_os_error() {
        let text = source.to_string();
        let strerror = match text.find(" (os error") {
            Some(k) => text[..k].to_string(),
            None => text,
        };
        return PyOSError::new_err((errno, strerror, filename));
    }
    let message = format!("{filename}: {source}");
    use std::io::ErrorKind::*;
    match source.kind() {
        NotFound => PyFileNotFoundError::new_err(message),
        PermissionDenied => PyPermissionError::new_err(message),
        AlreadyExists => PyFileExistsError::new_err(message),
        IsADirectory => PyIsADirectoryError::new_err(message),
        _ => PyOSError::new_err(message),
    }
}

/// Runs `f` (library code, no Python objects) with the GIL released, turning a panic into a
/// `RuntimeError` and a library error into its Python exception.
fn call<T: Send>(py: Python<'_>, f: impl FnOnce() -> Result<T, Error> + Send) -> PyResult<T> {
    py.detach(|| catch_unwind(AssertUnwindSafe(f)))
        .map_err(|panic| {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            PyRuntimeError::new_err(format!("internal error in cplsync (please report): {what}"))
        })?
        .map_err(to_py_err)
}

fn value_error(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

// ---------------------------------------------------------------------------------------------
// numpy input
// ---------------------------------------------------------------------------------------------

/// A numeric array copied out of Python: its shape and its elements in C (row-major) order.
struct Array<T> {
    shape: Vec<usize>,
    data: Vec<T>,
}

/// `numpy.asarray(obj)` and its dtype kind (`'f'`, `'i'`, `'u'`, `'b'`, `'O'`, ...).
fn asarray<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<(Bound<'py, PyAny>, char, usize)> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let arr = np.call_method1("asarray", (obj,)).map_err(|e| {
        value_error(format!(
            "{name}: cannot be converted to a numpy array ({e})"
        ))
    })?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    let size: usize = arr.getattr("size")?.extract()?;
    Ok((arr, kind.chars().next().unwrap_or('?'), size))
}

/// Any real numeric array (ints or floats) as float64. Rejects complex, bool, object and string
/// arrays.
fn float_array(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Array<f64>> {
    let (arr, kind, size) = asarray(obj, name)?;
    if !(matches!(kind, 'f' | 'i' | 'u') || size == 0) {
        let dtype = arr.getattr("dtype")?.str()?.to_string();
        return Err(value_error(format!(
            "{name}: expected a real numeric array, got dtype {dtype}"
        )));
    }
    let arr = arr.call_method1("astype", ("float64",))?;
    let view: PyReadonlyArrayDyn<f64> = arr.extract()?;
    let view = view.as_array();
    Ok(Array {
        shape: view.shape().to_vec(),
        data: view.iter().copied().collect(),
    })
}

/// A one-dimensional array of pose ids: any integer dtype, all values non-negative.
fn id_array(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<u64>> {
    let (arr, kind, size) = asarray(obj, name)?;
    let ndim: usize = arr.getattr("ndim")?.extract()?;
    if ndim != 1 {
        let shape = arr.getattr("shape")?.str()?.to_string();
        return Err(value_error(format!(
            "{name}: expected a one-dimensional array, got shape {shape}"
        )));
    }
    if size == 0 {
        return Ok(Vec::new());
    }
    match kind {
        'u' => {}
        'i' => {
            let min: i64 = arr.call_method0("min")?.extract()?;
            if min < 0 {
                return Err(value_error(format!(
                    "{name}: pose ids must be non-negative integers (found {min})"
                )));
            }
        }
        _ => {
            let dtype = arr.getattr("dtype")?.str()?.to_string();
            return Err(value_error(format!(
                "{name}: pose ids must be an integer array (uint64 or any non-negative integers), \
                 got dtype {dtype}"
            )));
        }
    }
    let arr = arr.call_method1("astype", ("uint64",))?;
    let view: PyReadonlyArrayDyn<u64> = arr.extract()?;
    Ok(view.as_array().iter().copied().collect())
}

/// An (n, 3) pose array `[x, y, theta]` as poses; `n` is the number of rows expected.
fn pose_array(obj: &Bound<'_, PyAny>, name: &str, n: usize) -> PyResult<Vec<Pose>> {
    let a = float_array(obj, name)?;
    if a.shape != [n, 3] {
        return Err(value_error(format!(
            "{name}: expected an array of shape ({n}, 3) (x, y, theta per pose, in the order of \
             graph.ids), got shape {:?}",
            a.shape
        )));
    }
    Ok(a.data
        .chunks_exact(3)
        .map(|r| Pose {
            x: r[0],
            y: r[1],
            theta: r[2],
        })
        .collect())
}

/// A per-edge weight: a scalar (broadcast) or a one-dimensional array of length `m`.
fn per_edge(obj: &Bound<'_, PyAny>, name: &str, m: usize) -> PyResult<Vec<f64>> {
    let a = float_array(obj, name)?;
    match a.shape.as_slice() {
        [] => Ok(vec![a.data[0]; m]),
        [k] if *k == m => Ok(a.data),
        _ => Err(value_error(format!(
            "{name}: expected a scalar or an array of shape ({m},), got shape {:?}",
            a.shape
        ))),
    }
}

/// The upper triangles `[I11, I12, I13, I22, I23, I33]` of an (m, 3, 3) (or (3, 3), broadcast)
/// array of symmetric information matrices.
fn information_array(obj: &Bound<'_, PyAny>, m: usize) -> PyResult<Vec<[f64; 6]>> {
    let a = float_array(obj, "information")?;
    let matrices: Vec<&[f64]> = match a.shape.as_slice() {
        [k, 3, 3] if *k == m => a.data.chunks_exact(9).collect(),
        [3, 3] => vec![a.data.as_slice(); m],
        _ => {
            return Err(value_error(format!(
                "information: expected an array of shape ({m}, 3, 3) (or (3, 3) for all edges), \
                 got shape {:?}",
                a.shape
            )))
        }
    };
    matrices
        .iter()
        .enumerate()
        .map(|(e, s)| {
            let scale = s.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
            for (p, q) in [(1, 3), (2, 6), (5, 7)] {
                // NaN compares false, so it passes here and is reported by the library.
                if (s[p] - s[q]).abs() > 1e-9 * scale {
                    return Err(value_error(format!(
                        "information[{e}] is not symmetric: {:?}",
                        [&s[0..3], &s[3..6], &s[6..9]]
                    )));
                }
            }
            Ok([s[0], s[1], s[2], s[4], s[5], s[8]])
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// PoseGraph
// ---------------------------------------------------------------------------------------------

/// A planar pose graph: poses with the user's ids and relative measurements between them.
///
/// Build one with :func:`cplsync.read` (g2o or TORO file) or :meth:`PoseGraph.from_arrays`.
/// Poses are kept in an internal order, the order of :attr:`ids` (first appearance); every array
/// of poses going in or out (``initial``, ``Result.poses``, the ``poses`` of
/// :func:`cplsync.certify` and :meth:`write`) uses that order. Graphs are immutable and always
/// valid (connected, at least one edge).
#[pyclass(module = "cplsync", frozen, skip_from_py_object)]
struct PoseGraph {
    graph: Arc<cplsync::PoseGraph>,
    /// The file format when read from a file.
    format: Option<Format>,
    /// Seconds spent reading the file (0 for graphs from arrays).
    read_seconds: f64,
}

#[pymethods]
impl PoseGraph {
    /// Builds a graph from per-edge numpy arrays (or anything ``numpy.asarray`` accepts).
    ///
    /// Edge ``e`` measures pose ``j[e]`` in the frame of pose ``i[e]``: translation
    /// ``(dx[e], dy[e])`` (metres) and rotation ``dtheta[e]`` (radians).
    ///
    /// Args:
    ///     i, j: pose ids of the edges, one-dimensional integer arrays of length m (uint64 or any
    ///         non-negative integers).
    ///     dx, dy, dtheta: one-dimensional float arrays of length m.
    ///     information: (m, 3, 3) symmetric information matrices in the variable order
    ///         (x, y, theta), or one (3, 3) matrix for all edges. The upper triangle is used
    ///         (g2o order I11, I12, I13, I22, I23, I33); each must be positive definite.
    ///     kappa, tau: instead of ``information``, the weights of the model directly: rotational
    ///         ``kappa`` and translational ``tau`` (positive; scalars or arrays of length m; both
    ///         or neither). ``information`` I is equivalent to ``kappa = 2*I33`` and
    ///         ``tau = 2/trace(inv(I_xy))``. With neither ``information`` nor kappa/tau every
    ///         edge gets the identity information (kappa = 2, tau = 1).
    ///     ids: optional list of all pose ids; fixes the order of the poses (:attr:`ids`).
    ///         Every edge id must be in it, and each id must appear once. Default: order of first
    ///         appearance in ``i``/``j`` (edge by edge, ``i[e]`` before ``j[e]``).
    ///
    /// Returns:
    ///     PoseGraph (without initial estimates).
    ///
    /// Raises:
    ///     ValueError: mismatched lengths, wrong shapes or dtypes, negative ids, non-finite
    ///         values, self-loops, weights that are not positive (definite), ids missing from
    ///         ``ids``, an id repeated in ``ids``, no edges, or a disconnected graph.
    #[staticmethod]
    #[pyo3(signature = (i, j, dx, dy, dtheta, information=None, kappa=None, tau=None, ids=None))]
    #[allow(clippy::too_many_arguments)]
    fn from_arrays(
        py: Python<'_>,
        i: &Bound<'_, PyAny>,
        j: &Bound<'_, PyAny>,
        dx: &Bound<'_, PyAny>,
        dy: &Bound<'_, PyAny>,
        dtheta: &Bound<'_, PyAny>,
        information: Option<&Bound<'_, PyAny>>,
        kappa: Option<&Bound<'_, PyAny>>,
        tau: Option<&Bound<'_, PyAny>>,
        ids: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PoseGraph> {
        let from = id_array(i, "i")?;
        let to = id_array(j, "j")?;
        let m = from.len();
        if to.len() != m {
            return Err(value_error(format!(
                "i and j differ in length ({m} and {})",
                to.len()
            )));
        }
        let mut measurements = Vec::with_capacity(3);
        for (obj, name) in [(dx, "dx"), (dy, "dy"), (dtheta, "dtheta")] {
            let a = float_array(obj, name)?;
            if a.shape != [m] {
                return Err(value_error(format!(
                    "{name}: expected a one-dimensional array of length m = {m} (the length of i), \
                     got shape {:?}",
                    a.shape
                )));
            }
            measurements.push(a.data);
        }
        let weights: Vec<Weights> = match (information, kappa, tau) {
            (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
                return Err(value_error(
                    "give either information or kappa and tau, not both",
                ))
            }
            (Some(info), None, None) => information_array(info, m)?
                .into_iter()
                .map(Weights::Information)
                .collect(),
            (None, Some(k), Some(t)) => {
                let (k, t) = (per_edge(k, "kappa", m)?, per_edge(t, "tau", m)?);
                k.into_iter()
                    .zip(t)
                    .map(|(kappa, tau)| Weights::KappaTau { kappa, tau })
                    .collect()
            }
            (None, Some(_), None) | (None, None, Some(_)) => {
                return Err(value_error("kappa and tau must be given together"))
            }
            (None, None, None) => vec![Weights::Information([1.0, 0.0, 0.0, 1.0, 0.0, 1.0]); m],
        };
        let order = ids.map(|ids| id_array(ids, "ids")).transpose()?;
        if let Some(order) = &order {
            let mut seen = HashSet::with_capacity(order.len());
            if let Some(dup) = order.iter().find(|id| !seen.insert(**id)) {
                return Err(value_error(format!(
                    "ids: pose id {dup} appears more than once"
                )));
            }
            for (e, (a, b)) in from.iter().zip(&to).enumerate() {
                for id in [a, b] {
                    if !seen.contains(id) {
                        return Err(value_error(format!("edge {e}: pose id {id} is not in ids")));
                    }
                }
            }
        }
        let (dx, dy, dtheta) = (&measurements[0], &measurements[1], &measurements[2]);
        let graph = call(py, || {
            let mut graph = cplsync::PoseGraph::new("<arrays>");
            for &id in order.iter().flatten() {
                graph.add_id(id);
            }
            for e in 0..m {
                graph.add_edge(from[e], to[e], dx[e], dy[e], dtheta[e], weights[e])?;
            }
            graph.validate()?;
            Ok(graph)
        })?;
        Ok(PoseGraph {
            graph: Arc::new(graph),
            format: None,
            read_seconds: 0.0,
        })
    }

    /// Number of poses n.
    #[getter]
    fn n(&self) -> usize {
        self.graph.n()
    }

    /// Number of measurements m (parallel edges counted separately).
    #[getter]
    fn m(&self) -> usize {
        self.graph.m()
    }

    /// The pose ids as a uint64 numpy array of length n, in the internal order used by every
    /// pose array.
    #[getter]
    fn ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        PyArray1::from_slice(py, self.graph.ids())
    }

    /// The initial estimates (``VERTEX_SE2`` / ``VERTEX2`` lines of the file) as an (n, 3) float64
    /// array of (x, y, theta) in the order of :attr:`ids`; rows of poses without an initial
    /// estimate are NaN (all rows for graphs from :meth:`from_arrays`).
    #[getter]
    fn initial<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let nan = Pose {
            x: f64::NAN,
            y: f64::NAN,
            theta: f64::NAN,
        };
        let poses: Vec<Pose> = self
            .graph
            .initial()
            .iter()
            .map(|p| p.unwrap_or(nan))
            .collect();
        poses_to_numpy(py, &poses)
    }

    /// The name used in error messages: the file path, ``<stdin>``, or ``<arrays>``.
    #[getter]
    fn name(&self) -> &str {
        self.graph.name()
    }

    /// The file format (``"g2o"`` or ``"TORO"``) for graphs read from a file, else None.
    #[getter]
    fn format(&self) -> Option<String> {
        self.format.map(|f| f.to_string())
    }

    /// Writes the graph as g2o: one ``VERTEX_SE2`` line per pose (original ids, full double
    /// precision, so values read back bit for bit), ``FIX`` if the graph has a fixed pose, then
    /// every edge as ``EDGE_SE2`` with its information matrix. The file is replaced atomically.
    ///
    /// Args:
    ///     path: output file (str or os.PathLike).
    ///     poses: (n, 3) array of (x, y, theta) in the order of :attr:`ids`. Default: the initial
    ///         estimates, with the identity for poses that have none.
    ///
    /// Raises:
    ///     ValueError: ``poses`` of the wrong shape or not finite.
    ///     OSError: the file cannot be written (e.g. FileNotFoundError if its directory does not
    ///         exist).
    #[pyo3(signature = (path, poses=None))]
    fn write(
        &self,
        py: Python<'_>,
        path: PathBuf,
        poses: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let poses = match poses {
            Some(p) => pose_array(p, "poses", self.graph.n())?,
            None => self
                .graph
                .initial()
                .iter()
                .map(|p| p.unwrap_or(Pose::IDENTITY))
                .collect(),
        };
        write_graph(py, &self.graph, &poses, path)
    }

    fn __repr__(&self) -> String {
        let format = self.format.map_or("None".to_string(), |f| format!("'{f}'"));
        format!(
            "PoseGraph(name='{}', format={format}, n={}, m={})",
            self.graph.name(),
            self.graph.n(),
            self.graph.m()
        )
    }
}

fn poses_to_numpy<'py>(py: Python<'py>, poses: &[Pose]) -> Bound<'py, PyArray2<f64>> {
    let data: Vec<f64> = poses.iter().flat_map(|p| [p.x, p.y, p.theta]).collect();
    Array2::from_shape_vec((poses.len(), 3), data)
        .expect("3 values per pose")
        .into_pyarray(py)
}

fn write_graph(
    py: Python<'_>,
    graph: &cplsync::PoseGraph,
    poses: &[Pose],
    path: PathBuf,
) -> PyResult<()> {
    call(py, || {
        cplsync::io::write_atomic(&path, |w| cplsync::io::write_g2o(graph, poses, w))
    })
}

/// A serializable value as a Python object (through JSON: ``json.loads``). Non-finite floats
/// become None, as in the CLI's JSON report.
fn to_python<'py>(py: Python<'py>, value: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value)
        .map_err(|e| PyRuntimeError::new_err(format!("cannot serialize the report: {e}")))?;
    py.import("json")?
        .call_method1("loads", (PyString::new(py, &text),))
}

fn to_json<T: serde::Serialize>(value: &T) -> PyResult<serde_json::Value> {
    serde_json::to_value(value)
        .map_err(|e| PyRuntimeError::new_err(format!("cannot serialize the report: {e}")))
}

// ---------------------------------------------------------------------------------------------
// read, solve, certify
// ---------------------------------------------------------------------------------------------

/// Reads a pose graph from a g2o (``VERTEX_SE2``/``EDGE_SE2``/``FIX``) or TORO
/// (``VERTEX2``/``EDGE2``) file; the format is detected from the content. ``"-"`` reads standard
/// input. The graph is validated (at least one edge, connected).
///
/// Args:
///     path: the file (str or os.PathLike).
///
/// Returns:
///     PoseGraph, with the file's vertices as :attr:`PoseGraph.initial`.
///
/// Raises:
///     ValueError: bad content; the message names the file and line (``FILE:LINE: what``), or
///         the file for problems of the graph as a whole (no edges, disconnected).
///     OSError: the file cannot be read (FileNotFoundError if it does not exist).
#[pyfunction]
fn read(py: Python<'_>, path: PathBuf) -> PyResult<PoseGraph> {
    let clock = Instant::now();
    let (graph, format) = call(py, || {
        let (graph, format) = cplsync::io::read_graph(&path)?;
        graph.validate()?;
        Ok((graph, format))
    })?;
    Ok(PoseGraph {
        graph: Arc::new(graph),
        format: Some(format),
        read_seconds: clock.elapsed().as_secs_f64(),
    })
}

/// The solution of :func:`cplsync.solve`: optimal poses, the certificate and bounds, timings.
///
/// Objective values use the convention of the CPL-Sync / SE-Sync papers (and of
/// ``data/REFERENCE.tsv``): ``f = sum_e kappa_e |x_i x_ij - x_j|^2 + tau_e |rho_j - rho_i -
/// x_i rho_ij|^2``, not the g2o chi^2.
#[pyclass(name = "Result", module = "cplsync", frozen, skip_from_py_object)]
struct SolveResult {
    graph: Arc<cplsync::PoseGraph>,
    solution: cplsync::Solution,
    format: Option<Format>,
}

#[pymethods]
impl SolveResult {
    /// The optimized poses, an (n, 3) float64 array of (x, y, theta) in the order of
    /// :attr:`ids` (= ``graph.ids``). The gauge: the graph's fixed pose (else its first pose)
    /// sits at its initial estimate, or at the identity when it has none.
    #[getter]
    fn poses<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        poses_to_numpy(py, &self.solution.poses)
    }

    /// The pose ids (uint64 array), aligned with the rows of :attr:`poses`.
    #[getter]
    fn ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        PyArray1::from_slice(py, &self.solution.ids)
    }

    /// Objective f of the returned poses.
    #[getter]
    fn objective(&self) -> f64 {
        self.solution.report.objective
    }

    /// f_SDP = tr(Q Y Y^H) of the final staircase iterate: a lower bound on the optimum once
    /// certified.
    #[getter]
    fn lower_bound(&self) -> f64 {
        self.solution.report.lower_bound
    }

    /// tr(Lambda) + n min(lambda_min_lower_bound, 0): a lower bound on the optimum that holds
    /// whether or not the solution is certified.
    #[getter]
    fn dual_bound(&self) -> f64 {
        self.solution.report.dual_bound
    }

    /// ``objective - dual_bound``, an upper bound on ``f(poses) - f*``.
    #[getter]
    fn suboptimality_bound(&self) -> f64 {
        self.solution.report.suboptimality_bound
    }

    /// ``suboptimality_bound / objective``.
    #[getter]
    fn relative_suboptimality_bound(&self) -> f64 {
        self.solution.report.relative_suboptimality_bound
    }

    /// Estimate of lambda_min(S), S = Q - Lambda.
    #[getter]
    fn lambda_min(&self) -> f64 {
        self.solution.report.lambda_min
    }

    /// Proven lower bound on lambda_min(S) (from a successful Cholesky factorization).
    #[getter]
    fn lambda_min_lower_bound(&self) -> f64 {
        self.solution.report.lambda_min_lower_bound
    }

    /// The certificate tolerance eta = max(tolerance * f / n, 1e-13 * scale).
    #[getter]
    fn eta(&self) -> f64 {
        self.solution.report.eta
    }

    /// True iff S >= -eta I was proven and the rounded poses attain the relaxation's value: the
    /// poses are then globally optimal within ``suboptimality_bound``.
    #[getter]
    fn certified(&self) -> bool {
        self.solution.report.certified
    }

    /// Final rank of the Riemannian staircase.
    #[getter]
    fn rank(&self) -> usize {
        self.solution.report.rank
    }

    /// Trust-region iterations over all staircase levels.
    #[getter]
    fn iterations(&self) -> usize {
        self.solution.report.iterations
    }

    /// Seconds per phase: a dict with keys ``read`` (reading the file, for graphs from
    /// :func:`cplsync.read`; else 0), ``build``, ``init``, ``optimize``, ``verify``, ``round`` and
    /// ``total`` (including ``read``).
    #[getter]
    fn timings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &to_json(&self.solution.report.timings)?)
    }

    /// The full report as a dict, with the keys of the CLI's ``--report`` JSON: bounds,
    /// certificate, ``timings``, ``levels`` (one per staircase rank, with per-iteration traces),
    /// plus ``input`` (the graph's name) and ``format`` (``"g2o"``/``"TORO"``, or None).
    /// Non-finite numbers are None.
    #[getter]
    fn report<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let mut value = to_json(&self.solution.report)?;
        if let Some(map) = value.as_object_mut() {
            map.insert("input".into(), self.graph.name().into());
            map.insert("format".into(), self.format.map(|f| f.to_string()).into());
        }
        to_python(py, &value)
    }

    /// Writes the optimized poses as g2o, exactly like the CLI's ``-o``: ``VERTEX_SE2`` lines with
    /// the original ids at full double precision, ``FIX`` if any, then the graph's edges. The file
    /// is replaced atomically.
    ///
    /// Raises:
    ///     OSError: the file cannot be written.
    fn write(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        write_graph(py, &self.graph, &self.solution.poses, path)
    }

    fn __repr__(&self) -> String {
        let r = &self.solution.report;
        format!(
            "Result(n={}, m={}, objective={:.10}, lower_bound={:.10}, suboptimality_bound={:.3e}, \
             certified={}, rank={})",
            r.n,
            r.m,
            r.objective,
            r.lower_bound,
            r.suboptimality_bound,
            if r.certified { "True" } else { "False" },
            r.rank
        )
    }
}

/// Writes to Python's ``sys.stderr`` (so notebooks and redirections see it).
fn print_stderr(py: Python<'_>, text: &str) -> PyResult<()> {
    let stderr = py.import("sys")?.getattr("stderr")?;
    if stderr.is_none() {
        return Ok(());
    }
    stderr.call_method1("write", (text,))?;
    stderr.call_method0("flush")?;
    Ok(())
}

fn positive(value: i64, name: &str) -> PyResult<usize> {
    usize::try_from(value)
        .ok()
        .filter(|&v| v >= 1)
        .ok_or_else(|| value_error(format!("{name} must be a positive integer (got {value})")))
}

/// Solves a pose graph to certified global optimality (CPL-Sync: Riemannian staircase on the
/// complex oblique manifold, rounding, and a Cholesky-based proof that S = Q - Lambda >= -eta I).
/// The GIL is released while solving, so other Python threads keep running.
///
/// Args:
///     graph: the PoseGraph.
///     rank: first rank of the staircase (>= 1).
///     max_rank: highest rank tried before giving up on a certificate (>= rank).
///     tolerance: relative certificate tolerance (eta = max(tolerance * f / n, floor)); the
///         relative suboptimality bound of a certified solution is about this.
///     threads: threads for the sparse factorizations and solves: a positive int, or None for
///         all cores. Results agree across thread counts up to round-off and are bitwise
///         reproducible for a fixed count.
///     verbose: after solving, print the summary of the CLI's ``-v`` to ``sys.stderr``: one line
///         per staircase level and per trust-region iteration, then bounds, certificate and
///         timings.
///     relaxation: ``"complex"`` (CPL-Sync's complex SDP, the default) or ``"matrix"`` (SE-Sync's
///         real SDP on St(2, r)^n: the same problem, a looser relaxation; a baseline).
///     preconditioner: how a first level of rank 1 preconditions its inner CG: ``"tangent"``
///         (tangent coordinates, factored at the chordal rotations), ``"complex"``
///         ((Q + delta I)^-1, as at higher ranks) or ``"auto"`` (the default: tangent from 4000
///         poses). The report's ``tangent_preconditioner`` says which was used.
///
/// Returns:
///     Result. A solve that ends without a certificate still returns (``certified`` is False
///     and ``suboptimality_bound`` says how far from optimal the poses can be).
///
/// Raises:
///     ValueError: invalid options.
///     RuntimeError: a numerical failure.
#[pyfunction]
#[pyo3(signature = (graph, *, rank=1, max_rank=10, tolerance=1e-7, threads=None, verbose=false, relaxation="complex", preconditioner="auto"))]
#[allow(clippy::too_many_arguments)]
fn solve(
    py: Python<'_>,
    graph: &Bound<'_, PoseGraph>,
    rank: i64,
    max_rank: i64,
    tolerance: f64,
    threads: Option<i64>,
    verbose: bool,
    relaxation: &str,
    preconditioner: &str,
) -> PyResult<SolveResult> {
    let g = graph.get();
    let relaxation = match relaxation {
        "complex" => Relaxation::Complex,
        "matrix" => Relaxation::Matrix,
        other => {
            return Err(PyValueError::new_err(format!(
                "relaxation must be \"complex\" or \"matrix\" (got {other:?})"
            )))
        }
    };
    let rank1_preconditioner = match preconditioner {
        "auto" => Rank1Preconditioner::Auto,
        "tangent" => Rank1Preconditioner::Tangent,
        "complex" => Rank1Preconditioner::Complex,
        other => {
            return Err(PyValueError::new_err(format!(
                "preconditioner must be \"auto\", \"tangent\" or \"complex\" (got {other:?})"
            )))
        }
    };
    let options = Options {
        relaxation,
        rank1_preconditioner,
        initial_rank: positive(rank, "rank")?,
        max_rank: positive(max_rank, "max_rank")?,
        eta_relative: tolerance,
        threads: threads.map(|t| positive(t, "threads")).transpose()?,
        ..Options::default()
    };
    let shared = Arc::clone(&g.graph);
    let mut solution = call(py, || cplsync::solve(&shared, &options))?;
    let timings = &mut solution.report.timings;
    timings.read = g.read_seconds;
    timings.total += g.read_seconds;
    if verbose {
        let name = match g.format {
            Some(format) => format!("{} ({format} format)", g.graph.name()),
            None => g.graph.name().to_string(),
        };
        print_stderr(py, &solution.report.summary(&name, true))?;
    }
    Ok(SolveResult {
        graph: shared,
        solution,
        format: g.format,
    })
}

/// The verdict of :func:`cplsync.certify` on given poses.
#[pyclass(module = "cplsync", frozen, skip_from_py_object)]
struct Certificate {
    report: CertifyReport,
}

#[pymethods]
impl Certificate {
    /// Objective f at the given poses (translations as given).
    #[getter]
    fn objective(&self) -> f64 {
        self.report.objective
    }

    /// f at the given rotations with optimal translations, x^H Q x.
    #[getter]
    fn objective_optimal_translations(&self) -> f64 {
        self.report.objective_optimal_translations
    }

    /// First-order residual |S x| (zero at a critical point).
    #[getter]
    fn stationarity(&self) -> f64 {
        self.report.stationarity
    }

    /// ``stationarity`` relative to |Lambda x|.
    #[getter]
    fn relative_stationarity(&self) -> f64 {
        self.report.relative_stationarity
    }

    /// Estimate of lambda_min(S).
    #[getter]
    fn lambda_min(&self) -> f64 {
        self.report.lambda_min
    }

    /// Proven lower bound on lambda_min(S).
    #[getter]
    fn lambda_min_lower_bound(&self) -> f64 {
        self.report.lambda_min_lower_bound
    }

    /// The certificate tolerance eta (as in :func:`cplsync.solve`).
    #[getter]
    fn eta(&self) -> f64 {
        self.report.eta
    }

    /// A valid lower bound on the optimum f*, whatever the poses.
    #[getter]
    fn dual_bound(&self) -> f64 {
        self.report.dual_bound
    }

    /// ``objective - dual_bound``, an upper bound on ``f(poses) - f*``.
    #[getter]
    fn suboptimality_bound(&self) -> f64 {
        self.report.suboptimality_bound
    }

    /// ``suboptimality_bound / objective``.
    #[getter]
    fn relative_suboptimality_bound(&self) -> f64 {
        self.report.relative_suboptimality_bound
    }

    /// True iff S >= -eta I was proven and the gap is within tolerance: the poses are globally
    /// optimal within ``suboptimality_bound``.
    #[getter]
    fn certified(&self) -> bool {
        self.report.certified
    }

    /// The full verdict as a dict (the keys of the CLI's ``certify --report`` JSON, including
    /// ``n`` and ``m``). Non-finite numbers are None.
    #[getter]
    fn report<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &to_json(&self.report)?)
    }

    fn __repr__(&self) -> String {
        let r = &self.report;
        format!(
            "Certificate(n={}, m={}, objective={:.10}, dual_bound={:.10}, suboptimality_bound={:.3e}, \
             certified={})",
            r.n,
            r.m,
            r.objective,
            r.dual_bound,
            r.suboptimality_bound,
            if r.certified { "True" } else { "False" }
        )
    }
}

/// Decides whether given poses (e.g. from GTSAM, g2o, Ceres) are globally optimal for ``graph``,
/// and if not, bounds how far from optimal they are. The GIL is released while it runs.
///
/// Args:
///     graph: the PoseGraph.
///     poses: (n, 3) array of (x, y, theta) in the order of ``graph.ids``.
///     tolerance: relative certificate tolerance, as in :func:`cplsync.solve`.
///
/// Returns:
///     Certificate.
///
/// Raises:
///     ValueError: ``poses`` of the wrong shape or not finite, or an invalid tolerance.
///     RuntimeError: a numerical failure.
#[pyfunction]
#[pyo3(signature = (graph, poses, *, tolerance=1e-7))]
fn certify(
    py: Python<'_>,
    graph: &Bound<'_, PoseGraph>,
    poses: &Bound<'_, PyAny>,
    tolerance: f64,
) -> PyResult<Certificate> {
    let g = graph.get();
    let poses = pose_array(poses, "poses", g.graph.n())?;
    if !(tolerance.is_finite() && tolerance > 0.0) {
        return Err(value_error(format!(
            "tolerance must be finite and positive (got {tolerance})"
        )));
    }
    let options = Options {
        eta_relative: tolerance,
        ..Options::default()
    };
    let shared = Arc::clone(&g.graph);
    let report = call(py, || cplsync::certify(&shared, &poses, &options))?;
    Ok(Certificate { report })
}

/// The compiled core of the ``cplsync`` package (import ``cplsync``, not this module).
#[pymodule]
fn _cplsync(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<PoseGraph>()?;
    m.add_class::<SolveResult>()?;
    m.add_class::<Certificate>()?;
    m.add_function(wrap_pyfunction!(read, m)?)?;
    m.add_function(wrap_pyfunction!(solve, m)?)?;
    m.add_function(wrap_pyfunction!(certify, m)?)?;
    Ok(())
}
