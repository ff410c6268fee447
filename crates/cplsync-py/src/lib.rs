//! Python bindings of [`cplsync`]: the extension module `cplsync._cplsync`, re-exported by the
//! pure-Python package `cplsync` (`python/cplsync/__init__.py`).
//!
//! A thin layer: it converts numpy arrays and Python arguments to the library's types, calls the
//! library with the GIL released, and maps [`cplsync::Error`] to Python exceptions
//! (`ValueError` for bad input and options, `OSError` and its subclasses for I/O,
//! `RuntimeError` for numerical failures). Every library call runs under
//! [`std::panic::catch_unwind`], so a bug surfaces as a `RuntimeError`, never as a crash or a
//! `PanicException`.

use std::collections::{HashMap, HashSet};
use std::ffi::CString;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex, OnceLock, PoisonError};
use std::time::{Duration, Instant};

use cplsync::io::trajectory::{self, TrajectoryFormat};
use cplsync::io::Format;
use cplsync::model::chi2::MinorantRule;
use cplsync::{
    CertifyReport, Error, LandmarkIds, Objective, Options, OrderingChoice, Pose,
    Rank1Preconditioner, Relaxation, Target, Weights,
};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArrayDyn};
use pyo3::exceptions::{
    PyFileExistsError, PyFileNotFoundError, PyIsADirectoryError, PyKeyError, PyKeyboardInterrupt,
    PyOSError, PyPermissionError, PyRuntimeError, PyRuntimeWarning, PyValueError,
};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyList, PyMapping, PyModule, PyString, PyTuple};

// ---------------------------------------------------------------------------------------------
// Errors and the panic boundary
// ---------------------------------------------------------------------------------------------

/// Maps a library error to the Python exception documented in the package. Option errors name
/// the Python arguments (the library names its fields: `eta_relative` is `tolerance=`,
/// `initial_rank` is `rank=`).
fn to_py_err(e: Error) -> PyErr {
    match e {
        Error::InvalidOptions(message) => PyValueError::new_err(format!(
            "invalid option: {}",
            message.replace("eta_relative", "tolerance").replace("initial_rank", "rank")
        )),
        Error::Parse { .. } | Error::InvalidEdge { .. } | Error::InvalidGraph { .. } => {
            PyValueError::new_err(e.to_string())
        }
        Error::Io { path, source } => io_error(&path, &source),
        Error::Numerical(_) => PyRuntimeError::new_err(e.to_string()),
        // Only `solve` and `certify_chi2` set an interrupt check, and they raise the exception
        // the signal handler raised instead (see `call_interruptible`); this is the fallback.
        Error::Interrupted => PyKeyboardInterrupt::new_err("interrupted"),
    }
}

/// A pose or landmark id argument: a Python int in $0 .. 2^{64}-1$. A negative or larger one is
/// a ValueError naming it (PyO3's own conversion raises OverflowError), and a bool is refused
/// (it is an int to Python).
#[derive(Clone, Copy)]
struct Id(u64);

impl<'a, 'py> FromPyObject<'a, 'py> for Id {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let text = || obj.repr().map(|r| r.to_string()).unwrap_or_default();
        if obj.is_instance_of::<pyo3::types::PyBool>() {
            return Err(pyo3::exceptions::PyTypeError::new_err(format!("an id must be an integer, not a bool ({})", text())));
        }
        match obj.extract::<u64>() {
            Ok(id) => Ok(Id(id)),
            Err(e) if e.is_instance_of::<pyo3::exceptions::PyOverflowError>(obj.py()) => {
                Err(value_error(format!("id {} is out of range: ids are integers from 0 to 2**64 - 1", text())))
            }
            Err(e) => Err(e),
        }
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
        .map_err(panic_error)?
        .map_err(to_py_err)
}

/// The `RuntimeError` for a panic in library code (a bug).
fn panic_error(panic: Box<dyn std::any::Any + Send>) -> PyErr {
    let what = panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".to_string());
    PyRuntimeError::new_err(format!("internal error in cplsync (please report): {what}"))
}

/// How often a running solve lets Python look for pending signals (Ctrl-C), at most: the latency
/// a KeyboardInterrupt adds on top of the library's polling granularity.
const SIGNAL_INTERVAL: Duration = Duration::from_millis(25);

/// Stack of the threads that run multi-threaded interruptible solves: the size of a usual main
/// thread's, so that running the library off the calling thread changes nothing for it.
const SOLVE_STACK_BYTES: usize = 8 << 20;

/// Python's signal handlers, run on behalf of a computation that polls
/// [`Options::interrupt`], and the exception one of them raised.
struct Signals {
    /// The thread that called into the binding: Python's main thread.
    caller: std::thread::ThreadId,
    start: Instant,
    /// Milliseconds after `start` of the latest check.
    last_check_ms: AtomicU64,
    /// Set once a handler raised: the library's interrupt check.
    stop: AtomicBool,
    raised: Mutex<Option<PyErr>>,
}

impl Signals {
    fn new() -> Arc<Self> {
        Arc::new(Signals {
            caller: std::thread::current().id(),
            start: Instant::now(),
            last_check_ms: AtomicU64::new(0),
            stop: AtomicBool::new(false),
            raised: Mutex::new(None),
        })
    }

    /// Runs the pending signal handlers (re-acquiring the GIL briefly; on the main thread
    /// only, the only one where Python runs them). True once one has raised.
    fn check(&self) -> bool {
        // None: the interpreter is shutting down; nothing to handle then.
        if let Some(Err(e)) = Python::try_attach(|py| py.check_signals()) {
            *self.raised.lock().unwrap_or_else(PoisonError::into_inner) = Some(e);
            self.stop.store(true, Ordering::Relaxed);
        }
        self.stopped()
    }

    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// The interrupt check of a library call that runs on the calling thread: [`Self::check`]
    /// at most every [`SIGNAL_INTERVAL`] (an `Instant` comparison otherwise, so that small
    /// solves never take the GIL), nothing when polled from another thread.
    fn poll(&self) -> bool {
        if self.stopped() {
            return true;
        }
        if std::thread::current().id() != self.caller {
            return false;
        }
        let now = self.start.elapsed().as_millis() as u64;
        let interval = SIGNAL_INTERVAL.as_millis() as u64;
        if now < self.last_check_ms.load(Ordering::Relaxed) + interval {
            return false;
        }
        self.last_check_ms.store(now, Ordering::Relaxed);
        self.check()
    }

    /// The exception a handler raised, if any.
    fn take(&self) -> Option<PyErr> {
        self.raised
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take()
    }
}

/// [`cplsync::solver::effective_threads`] (the thread count the library uses: the request
/// clamped to the cores, all cores by default) with the number of cores looked up once per
/// process: the lookup (`std::thread::available_parallelism`, which reads cgroup files) costs
/// about 0.1 ms, as much as a whole small solve. Should the cores change while the process runs
/// (affinity, cgroup limits), only the warning and the choice of how `solve` checks for signals
/// can be stale, never the library's own count.
fn effective_threads(requested: Option<usize>) -> usize {
    static CORES: OnceLock<usize> = OnceLock::new();
    let cores = *CORES.get_or_init(cplsync::solver::available_cores);
    requested.unwrap_or(cores).clamp(1, cores)
}

/// A computation handed to another thread by [`run_elsewhere`].
type Job = Box<dyn FnOnce() + Send>;

/// The thread that runs the multi-threaded solves started from Python's main thread (see
/// [`call_interruptible`]): started on first use and kept, because a new thread per solve
/// costs more than a small solve (its start waits for a core, ms on a loaded machine, and the
/// allocator and the library's thread-local caches start cold).
struct SolverThread {
    /// The process that started it: a child created by `fork` (multiprocessing) has the
    /// memory of this struct but not the thread, and starts its own.
    pid: u32,
    jobs: mpsc::Sender<Job>,
    /// True while a job runs (or is queued).
    busy: Arc<AtomicBool>,
}

static SOLVER_THREAD: Mutex<Option<SolverThread>> = Mutex::new(None);

/// Releases [`SolverThread::busy`] when dropped: once the job's result has been received.
struct Lease(Option<Arc<AtomicBool>>);

impl Drop for Lease {
    fn drop(&mut self) {
        if let Some(busy) = &self.0 {
            busy.store(false, Ordering::Release);
        }
    }
}

/// Runs `job` on the solver thread, or on a thread of its own when that one is busy (a solve
/// started by a signal handler while another one runs). The returned lease marks the solver
/// thread busy until dropped: drop it when the job's result has arrived.
fn run_elsewhere(job: Job) -> std::io::Result<Lease> {
    let spawn = |name: &str, job: Job| {
        std::thread::Builder::new()
            .name(name.into())
            .stack_size(SOLVE_STACK_BYTES)
            .spawn(job)
    };
    let mut slot = SOLVER_THREAD.lock().unwrap_or_else(PoisonError::into_inner);
    let pid = std::process::id();
    if slot.as_ref().is_none_or(|t| t.pid != pid) {
        let (jobs, queue) = mpsc::channel::<Job>();
        spawn(
            "cplsync-solver",
            Box::new(move || queue.into_iter().for_each(|job| job())),
        )?;
        *slot = Some(SolverThread {
            pid,
            jobs,
            busy: Arc::new(AtomicBool::new(false)),
        });
    }
    let thread = slot.as_ref().expect("just set");
    if !thread.busy.swap(true, Ordering::Acquire) {
        match thread.jobs.send(job) {
            Ok(()) => return Ok(Lease(Some(Arc::clone(&thread.busy)))),
            // The thread is gone (it cannot be: jobs catch their panics); start a new one next
            // time.
            Err(mpsc::SendError(job)) => {
                *slot = None;
                drop(slot);
                spawn("cplsync-solve", job)?;
                return Ok(Lease(None));
            }
        }
    }
    drop(slot);
    spawn("cplsync-solve", job)?;
    Ok(Lease(None))
}

/// [`call`] for a computation that polls [`Options::interrupt`] (`solve`, `certify_chi2`):
/// Ctrl-C and other signals are handled while it runs, and when a handler raises
/// (KeyboardInterrupt for Ctrl-C), the library stops at its next poll with
/// [`Error::Interrupted`] and the handler's exception is raised.
///
/// Python runs signal handlers only in its main thread, so only calls from the main thread get
/// an interrupt check (elsewhere `f` runs as in [`call`]). With one thread
/// ([`cplsync::solver::effective_threads`]) the library computes on the calling thread and polls
/// there: the check re-acquires the GIL and runs the handlers, rate-limited by [`Signals::poll`].
/// With more, the library computes inside its thread pool and polls from a worker, where
/// handlers cannot run: `f` then runs on another thread ([`run_elsewhere`]) while the calling
/// thread, with the GIL released, waits for it and runs the handlers every [`SIGNAL_INTERVAL`];
/// the library's check is then only an atomic flag.
fn call_interruptible<T: Send + 'static>(
    py: Python<'_>,
    options: Options,
    f: impl FnOnce(&Options) -> Result<T, Error> + Send + 'static,
) -> PyResult<T> {
    static THREADING: PyOnceLock<Py<PyModule>> = PyOnceLock::new();
    let threading = THREADING
        .get_or_try_init(py, || py.import("threading").map(Bound::unbind))?
        .bind(py);
    let main = threading.call_method0(intern!(py, "main_thread"))?;
    let current = threading.call_method0(intern!(py, "current_thread"))?;
    if !main.is(&current) {
        return call(py, || f(&options));
    }
    let signals = Signals::new();
    let check = Arc::clone(&signals);
    if effective_threads(options.threads) == 1 {
        let options = options.with_interrupt(move || check.poll());
        let outcome = call(py, || f(&options));
        // A handler's exception wins even over a solve that ended before it saw the flag: the
        // user pressed Ctrl-C, and swallowing that would be wrong.
        return match signals.take() {
            Some(e) => Err(e),
            None => outcome,
        };
    }
    let options = options.with_interrupt(move || check.stopped());
    let (sender, receiver) = mpsc::channel();
    let lease = run_elsewhere(Box::new(move || {
        let _ = sender.send(catch_unwind(AssertUnwindSafe(|| f(&options))));
    }))
    .map_err(|e| PyRuntimeError::new_err(format!("cannot start the solver thread: {e}")))?;
    let waiting = Arc::clone(&signals);
    let outcome = py.detach(move || loop {
        match receiver.recv_timeout(SIGNAL_INTERVAL) {
            Ok(outcome) => return Some(outcome),
            Err(RecvTimeoutError::Timeout) => {
                if !waiting.stopped() {
                    waiting.check();
                }
            }
            // The job catches every panic, so it always sends.
            Err(RecvTimeoutError::Disconnected) => return None,
        }
    });
    drop(lease);
    if let Some(e) = signals.take() {
        return Err(e);
    }
    outcome
        .ok_or_else(|| {
            PyRuntimeError::new_err(
                "internal error in cplsync: the solver thread ended without a result",
            )
        })?
        .map_err(panic_error)?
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
    id_array_of(obj, name, "pose ids")
}

/// A one-dimensional array of ids (`what`: "pose ids", "landmark ids"): any integer dtype, all
/// values non-negative.
fn id_array_of(obj: &Bound<'_, PyAny>, name: &str, what: &str) -> PyResult<Vec<u64>> {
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
                    "{name}: {what} must be non-negative integers (found {min})"
                )));
            }
        }
        _ => {
            let dtype = arr.getattr("dtype")?.str()?.to_string();
            return Err(value_error(format!(
                "{name}: {what} must be an integer array (uint64 or any non-negative integers), \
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
// Landmark observations and priors as input
// ---------------------------------------------------------------------------------------------

/// The columns of a `landmark_obs=` / `position_priors=` / `pose_priors=` argument `arg`: a
/// tuple (or list) of arrays in the order of `keys`, or a mapping with those keys. The first
/// `required` keys must be there; the others may be left out (None). Keys in `ignored` are
/// accepted in a mapping and not used (the derived weights of the graph's own views, so that
/// ``from_arrays(..., landmark_obs=g.observations)`` works).
fn columns<'py>(
    obj: &Bound<'py, PyAny>,
    arg: &str,
    keys: &[&str],
    required: usize,
    ignored: &[&str],
) -> PyResult<Vec<Option<Bound<'py, PyAny>>>> {
    let expected = || {
        let optional = if required < keys.len() {
            format!(" ({} optional)", keys[required..].join(", "))
        } else {
            String::new()
        };
        format!(
            "a tuple ({}){optional} or a dict with these keys",
            keys.join(", ")
        )
    };
    if let Ok(mapping) = obj.cast::<PyMapping>() {
        let mut out: Vec<Option<Bound<'py, PyAny>>> = vec![None; keys.len()];
        for item in mapping.items()?.iter() {
            let (key, value): (Bound<'py, PyAny>, Bound<'py, PyAny>) = item.extract()?;
            let name: String = key.extract().map_err(|_| {
                value_error(format!(
                    "{arg}: dict keys must be strings ({}), got {}",
                    keys.join(", "),
                    key.repr().map(|r| r.to_string()).unwrap_or_default()
                ))
            })?;
            match keys.iter().position(|k| *k == name) {
                Some(c) => out[c] = (!value.is_none()).then_some(value),
                None if ignored.contains(&name.as_str()) => {}
                None => {
                    return Err(value_error(format!(
                        "{arg}: unknown key {name:?} (expected {})",
                        expected()
                    )))
                }
            }
        }
        if let Some(c) = (0..required).find(|&c| out[c].is_none()) {
            return Err(value_error(format!(
                "{arg}: no {:?} (expected {})",
                keys[c],
                expected()
            )));
        }
        return Ok(out);
    }
    let is_sequence = obj.cast::<PyTuple>().is_ok() || obj.cast::<PyList>().is_ok();
    if !is_sequence {
        return Err(value_error(format!(
            "{arg}: expected {}, got {}",
            expected(),
            obj.get_type().name()?
        )));
    }
    let items: Vec<Bound<'py, PyAny>> = obj.extract()?;
    if items.len() < required || items.len() > keys.len() {
        return Err(value_error(format!(
            "{arg}: expected {}, got a sequence of {} items",
            expected(),
            items.len()
        )));
    }
    let mut out: Vec<Option<Bound<'py, PyAny>>> = items
        .into_iter()
        .map(|v| (!v.is_none()).then_some(v))
        .collect();
    if let Some(c) = (0..required).find(|&c| out[c].is_none()) {
        return Err(value_error(format!("{arg}: {} is None", keys[c])));
    }
    out.resize(keys.len(), None);
    Ok(out)
}

/// A column of `k` floats of argument `arg` (named `arg: key` in messages).
fn float_column(obj: &Bound<'_, PyAny>, arg: &str, key: &str, k: usize) -> PyResult<Vec<f64>> {
    let name = format!("{arg}: {key}");
    let a = float_array(obj, &name)?;
    if a.shape != [k] {
        return Err(value_error(format!(
            "{name}: expected a one-dimensional array of length {k} (the length of {arg}'s pose \
             ids), got shape {:?}",
            a.shape
        )));
    }
    Ok(a.data)
}

/// Symmetric information matrices of size `d` (2 or 3) for `k` measurements: their upper
/// triangles (`[I11, I12, I22]`, or g2o's `[I11, I12, I13, I22, I23, I33]`), given as a (k, t)
/// array of upper triangles (t = 3 or 6) or a (k, d, d) array of matrices; a single (t,) or
/// (d, d) one applies to all. None: the identity.
fn triangles(
    obj: Option<&Bound<'_, PyAny>>,
    arg: &str,
    d: usize,
    k: usize,
) -> PyResult<Vec<Vec<f64>>> {
    let t = d * (d + 1) / 2;
    let upper: Vec<(usize, usize)> = (0..d).flat_map(|r| (r..d).map(move |c| (r, c))).collect();
    let Some(obj) = obj else {
        let identity: Vec<f64> = upper
            .iter()
            .map(|&(r, c)| if r == c { 1.0 } else { 0.0 })
            .collect();
        return Ok(vec![identity; k]);
    };
    let name = format!("{arg}: information");
    let a = float_array(obj, &name)?;
    let order = if d == 2 {
        "I11, I12, I22"
    } else {
        "I11, I12, I13, I22, I23, I33, g2o order"
    };
    let bad = || {
        value_error(format!(
            "{name}: expected an array of shape ({k}, {t}) (upper triangles {order}) or ({k}, \
             {d}, {d}) (matrices), or one ({t},) or ({d}, {d}) for all, got shape {:?}",
            a.shape
        ))
    };
    let shape = a.shape.as_slice();
    if shape == [t] || shape == [k, t] {
        let rows: Vec<Vec<f64>> = a.data.chunks_exact(t).map(<[f64]>::to_vec).collect();
        return Ok(if shape == [t] {
            vec![rows[0].clone(); k]
        } else {
            rows
        });
    }
    let matrices: Vec<&[f64]> = if shape == [d, d] {
        vec![a.data.as_slice(); k]
    } else if shape == [k, d, d] {
        a.data.chunks_exact(d * d).collect()
    } else {
        return Err(bad());
    };
    matrices
        .iter()
        .enumerate()
        .map(|(e, s)| {
            let scale = s.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
            for &(r, c) in upper.iter().filter(|(r, c)| r != c) {
                // NaN compares false, so it passes here and is reported by the library.
                if (s[r * d + c] - s[c * d + r]).abs() > 1e-9 * scale {
                    return Err(value_error(format!(
                        "{name}[{e}] is not symmetric: {:?}",
                        s.chunks_exact(d).collect::<Vec<_>>()
                    )));
                }
            }
            Ok(upper.iter().map(|&(r, c)| s[r * d + c]).collect())
        })
        .collect()
}

/// The keys of ``landmark_obs`` (and of :attr:`PoseGraph.observations`).
const OBSERVATION_KEYS: [&str; 5] = ["pose", "landmark", "dx", "dy", "information"];
/// The keys of ``position_priors`` (and of :attr:`PoseGraph.position_priors`).
const POSITION_PRIOR_KEYS: [&str; 4] = ["pose", "x", "y", "information"];
/// The keys of ``pose_priors`` (and of :attr:`PoseGraph.pose_priors`).
const POSE_PRIOR_KEYS: [&str; 5] = ["pose", "x", "y", "theta", "information"];

/// One landmark observation: pose id, landmark id, (dx, dy) in the pose's frame, `[I11, I12,
/// I22]`.
struct ObservationRow {
    pose: u64,
    landmark: u64,
    dx: f64,
    dy: f64,
    information: [f64; 3],
}

/// One position prior: pose id, world position, `[I11, I12, I22]`.
struct PositionPriorRow {
    pose: u64,
    x: f64,
    y: f64,
    information: [f64; 3],
}

/// One pose prior: pose id, world pose, weights.
struct PosePriorRow {
    pose: u64,
    pose_value: Pose,
    weights: Weights,
}

/// The ``landmark_obs=`` argument.
fn observation_rows(obj: &Bound<'_, PyAny>) -> PyResult<Vec<ObservationRow>> {
    let arg = "landmark_obs";
    let c = columns(obj, arg, &OBSERVATION_KEYS, 4, &["nu"])?;
    let col = |k: usize| c[k].as_ref().expect("a required column");
    let poses = id_array(col(0), &format!("{arg}: pose"))?;
    let k = poses.len();
    let landmarks = id_array_of(col(1), &format!("{arg}: landmark"), "landmark ids")?;
    if landmarks.len() != k {
        return Err(value_error(format!(
            "{arg}: pose and landmark differ in length ({k} and {})",
            landmarks.len()
        )));
    }
    let dx = float_column(col(2), arg, "dx", k)?;
    let dy = float_column(col(3), arg, "dy", k)?;
    let info = triangles(c[4].as_ref(), arg, 2, k)?;
    Ok((0..k)
        .map(|e| ObservationRow {
            pose: poses[e],
            landmark: landmarks[e],
            dx: dx[e],
            dy: dy[e],
            information: info[e].as_slice().try_into().expect("3 values"),
        })
        .collect())
}

/// The ``position_priors=`` argument.
fn position_prior_rows(obj: &Bound<'_, PyAny>) -> PyResult<Vec<PositionPriorRow>> {
    let arg = "position_priors";
    let c = columns(obj, arg, &POSITION_PRIOR_KEYS, 3, &["nu"])?;
    let col = |k: usize| c[k].as_ref().expect("a required column");
    let poses = id_array(col(0), &format!("{arg}: pose"))?;
    let k = poses.len();
    let x = float_column(col(1), arg, "x", k)?;
    let y = float_column(col(2), arg, "y", k)?;
    let info = triangles(c[3].as_ref(), arg, 2, k)?;
    Ok((0..k)
        .map(|e| PositionPriorRow {
            pose: poses[e],
            x: x[e],
            y: y[e],
            information: info[e].as_slice().try_into().expect("3 values"),
        })
        .collect())
}

/// The ``pose_priors=`` argument; with `exact_weights` (unpickling) also the `kappa` and `tau`
/// columns, to rebuild each prior bit for bit (as edges are).
fn pose_prior_rows(obj: &Bound<'_, PyAny>, exact_weights: bool) -> PyResult<Vec<PosePriorRow>> {
    let arg = "pose_priors";
    let keys: Vec<&str> = if exact_weights {
        POSE_PRIOR_KEYS
            .iter()
            .copied()
            .chain(["kappa", "tau"])
            .collect()
    } else {
        POSE_PRIOR_KEYS.to_vec()
    };
    let ignored: &[&str] = if exact_weights {
        &[]
    } else {
        &["kappa", "tau"]
    };
    let c = columns(obj, arg, &keys, 4, ignored)?;
    let col = |k: usize| c[k].as_ref().expect("a required column");
    let poses = id_array(col(0), &format!("{arg}: pose"))?;
    let k = poses.len();
    let x = float_column(col(1), arg, "x", k)?;
    let y = float_column(col(2), arg, "y", k)?;
    let theta = float_column(col(3), arg, "theta", k)?;
    let info = triangles(c[4].as_ref(), arg, 3, k)?;
    let exact = match (
        c.get(5).and_then(Option::as_ref),
        c.get(6).and_then(Option::as_ref),
    ) {
        (Some(kappa), Some(tau)) => Some((
            float_column(kappa, arg, "kappa", k)?,
            float_column(tau, arg, "tau", k)?,
        )),
        _ => None,
    };
    Ok((0..k)
        .map(|e| {
            let info: [f64; 6] = info[e].as_slice().try_into().expect("6 values");
            let weights = match &exact {
                Some((kappa, tau)) => Weights::as_given(info, kappa[e], tau[e]),
                None => Weights::Information(info),
            };
            PosePriorRow {
                pose: poses[e],
                pose_value: Pose {
                    x: x[e],
                    y: y[e],
                    theta: theta[e],
                },
                weights,
            }
        })
        .collect())
}

/// Landmark positions given for a graph, by internal landmark index: a (K, 2) array in the
/// order of :attr:`PoseGraph.landmark_ids`, or a mapping landmark id -> (x, y). `name` names
/// the argument in messages.
fn given_landmarks(
    graph: &cplsync::PoseGraph,
    obj: &Bound<'_, PyAny>,
    name: &str,
) -> PyResult<Vec<(f64, f64)>> {
    let k = graph.landmark_count();
    let ids = graph.landmark_ids();
    let mut out: Vec<Option<(f64, f64)>> = vec![None; k];
    if let Ok(mapping) = obj.cast::<PyMapping>() {
        for item in mapping.items()?.iter() {
            let (key, value): (Bound<'_, PyAny>, Bound<'_, PyAny>) = item.extract()?;
            let id: u64 = key.extract().map_err(|_| {
                value_error(format!(
                    "{name}: dict keys must be landmark ids (non-negative integers), got {}",
                    key.repr().map(|r| r.to_string()).unwrap_or_default()
                ))
            })?;
            let l = graph.landmark_index_of(id).ok_or_else(|| {
                value_error(format!("{name}: landmark id {id} is not in the graph"))
            })?;
            let what = format!("{name}[{id}]");
            let p = float_array(&value, &what)?;
            if p.shape != [2] {
                return Err(value_error(format!(
                    "{what}: expected (x, y), got shape {:?}",
                    p.shape
                )));
            }
            if out[l].is_some() {
                return Err(value_error(format!(
                    "{name}: landmark id {id} appears more than once"
                )));
            }
            out[l] = Some((p.data[0], p.data[1]));
        }
        if let Some(l) = out.iter().position(Option::is_none) {
            let missing = out.iter().filter(|p| p.is_none()).count();
            return Err(value_error(format!(
                "{name}: no position for landmark id {} ({missing} of the graph's {k} landmarks \
                 missing; give every landmark, or None)",
                ids[l]
            )));
        }
    } else {
        let a = float_array(obj, name)?;
        if a.shape != [k, 2] {
            return Err(value_error(format!(
                "{name}: expected an array of shape ({k}, 2) (x, y per landmark, in the order of \
                 graph.landmark_ids) or a dict landmark id -> (x, y), got shape {:?}",
                a.shape
            )));
        }
        for (l, row) in a.data.chunks_exact(2).enumerate() {
            out[l] = Some((row[0], row[1]));
        }
    }
    let out: Vec<(f64, f64)> = out
        .into_iter()
        .map(|p| p.expect("every landmark"))
        .collect();
    if let Some(l) = out
        .iter()
        .position(|(x, y)| !(x.is_finite() && y.is_finite()))
    {
        return Err(value_error(format!(
            "{name}: the position of landmark id {} is not finite: {:?}",
            ids[l], out[l]
        )));
    }
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// PoseGraph
// ---------------------------------------------------------------------------------------------

/// A planar pose graph: poses with the user's ids and relative measurements between them.
///
/// Build one with :func:`cplsync.read` (g2o or TORO file) or :meth:`PoseGraph.from_arrays`.
/// Poses are kept in an internal order, the order of :attr:`ids` (first appearance); every array
/// of poses going in or out (``initial``, ``Result.poses``, the ``poses`` of
/// :func:`cplsync.certify` and :meth:`write`) uses that order. A graph may also have landmarks
/// (CPL-SLAM: positions observed from poses, :attr:`observations`), kept in the order of
/// :attr:`landmark_ids`, and priors in the world frame (:attr:`position_priors`,
/// :attr:`pose_priors`). Graphs are immutable and always valid (connected, at least one
/// measurement, every landmark observed).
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
    ///     initial: optional (n, 3) initial estimates (x, y, theta), rows in the order of the
    ///         graph's :attr:`ids` (``ids`` when given); a row of NaN means no estimate for that
    ///         pose (as :attr:`initial` reports it), so ``initial=g.initial`` round-trips.
    ///     fixed: optional id of the pose that anchors the gauge: the returned poses put it at
    ///         its initial estimate (the identity without one). It does not change the optimum.
    ///         One pose only (the library supports a single fixed pose; several are rejected),
    ///         and none in a graph with priors (the priors fix the gauge).
    ///     landmark_obs: optional landmark observations (CPL-SLAM; g2o's ``EDGE_SE2_XY``):
    ///         observation k measures the position ``(dx[k], dy[k])`` of landmark
    ///         ``landmark[k]`` in the frame of pose ``pose[k]``. A tuple ``(pose, landmark, dx,
    ///         dy)`` or ``(pose, landmark, dx, dy, information)`` of arrays of length k, or a dict
    ///         with those keys (``information`` optional; a ``"nu"`` key is ignored, so
    ///         ``landmark_obs=g.observations`` round-trips). ``pose``, ``landmark``: integer ids;
    ///         landmark ids are their own namespace (landmark 3 and pose 3 are different).
    ///         ``information``: (k, 3) upper triangles ``[I11, I12, I22]`` of the 2x2 information
    ///         matrices, or (k, 2, 2) matrices, or one (3,) or (2, 2) for all; positive definite;
    ///         default the identity. The weight of the term ``nu |l - rho_i - x_i l~|^2`` is
    ///         ``nu = 2/trace(inv(I))``. Poses that only appear here are added (after those of
    ///         the edges).
    ///     landmark_ids: optional list of all landmark ids; fixes the order of the landmarks
    ///         (:attr:`landmark_ids`, the rows of :attr:`landmark_initial` and
    ///         :attr:`Result.landmarks`). Every landmark of ``landmark_obs`` must be in it, each
    ///         id once, and every one of them must be observed. Default: order of first
    ///         appearance in ``landmark_obs``.
    ///     landmark_initial: optional (K, 2) initial landmark positions (x, y), rows in the
    ///         order of the graph's :attr:`landmark_ids`; a row of NaN means none (as
    ///         :attr:`landmark_initial` reports it). Used by :meth:`write`; the solve does not
    ///         need them.
    ///     position_priors: optional priors on the positions of poses in the world frame
    ///         (g2o's ``EDGE_PRIOR_SE2_XY``, a GPS fix): a tuple ``(pose, x, y)`` or ``(pose,
    ///         x, y, information)``, or a dict with those keys; ``information`` as for
    ///         ``landmark_obs`` (2x2, default the identity).
    ///     pose_priors: optional priors on whole poses in the world frame (g2o's
    ///         ``EDGE_PRIOR_SE2``): a tuple ``(pose, x, y, theta)`` or ``(pose, x, y, theta,
    ///         information)``, or a dict with those keys; ``information``: (k, 6) upper
    ///         triangles in g2o order ``[I11, I12, I13, I22, I23, I33]``, or (k, 3, 3) matrices,
    ///         or one (6,) or (3, 3) for all; default the identity. With any prior the solution
    ///         is in the world frame (:attr:`Result.world_frame`), not in the gauge of a pose.
    ///
    /// Returns:
    ///     PoseGraph.
    ///
    /// Raises:
    ///     ValueError: mismatched lengths, wrong shapes or dtypes, negative ids, non-finite
    ///         values, self-loops, weights that are not positive (definite), ids missing from
    ///         ``ids`` (or ``landmark_ids``), an id repeated in ``ids`` (or ``landmark_ids``), no
    ///         measurements, a disconnected graph, a landmark never observed, ``initial`` or
    ///         ``landmark_initial`` of the wrong shape or with a row partly NaN or infinite, a
    ///         ``fixed`` id not in the graph, several fixed ids, or a fixed pose with priors.
    ///         The message names the argument (``landmark_obs[3]: ...`` for the fourth
    ///         observation).
    #[staticmethod]
    #[pyo3(signature = (i, j, dx, dy, dtheta, information=None, kappa=None, tau=None, ids=None, initial=None, fixed=None, *, landmark_obs=None, landmark_ids=None, landmark_initial=None, position_priors=None, pose_priors=None))]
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
        initial: Option<&Bound<'_, PyAny>>,
        fixed: Option<&Bound<'_, PyAny>>,
        landmark_obs: Option<&Bound<'_, PyAny>>,
        landmark_ids: Option<&Bound<'_, PyAny>>,
        landmark_initial: Option<&Bound<'_, PyAny>>,
        position_priors: Option<&Bound<'_, PyAny>>,
        pose_priors: Option<&Bound<'_, PyAny>>,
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
        let mut measurements: Vec<Vec<f64>> = Vec::with_capacity(3);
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
        let initial = initial.map(|a| float_array(a, "initial")).transpose()?;
        let fixed = fixed.map(fixed_id).transpose()?;
        let edges = EdgeArrays {
            from,
            to,
            dx: measurements.remove(0),
            dy: measurements.remove(0),
            dtheta: measurements.remove(0),
            weights,
        };
        let extras = Extras {
            observations: landmark_obs
                .map(observation_rows)
                .transpose()?
                .unwrap_or_default(),
            position_priors: position_priors
                .map(position_prior_rows)
                .transpose()?
                .unwrap_or_default(),
            pose_priors: pose_priors
                .map(|p| pose_prior_rows(p, false))
                .transpose()?
                .unwrap_or_default(),
            landmark_order: landmark_ids
                .map(|ids| id_array_of(ids, "landmark_ids", "landmark ids"))
                .transpose()?,
            landmark_initial: landmark_initial
                .map(|a| float_array(a, "landmark_initial"))
                .transpose()?,
            landmark_style: None,
        };
        let graph = build_graph(
            py,
            "<arrays>",
            order.as_deref(),
            edges,
            extras,
            initial,
            fixed,
        )?;
        Ok(PoseGraph {
            graph: Arc::new(graph),
            format: None,
            read_seconds: 0.0,
        })
    }

    /// Builds a graph from a GTSAM ``NonlinearFactorGraph`` of ``BetweenFactorPose2`` (edges)
    /// and ``PriorFactorPose2`` (pose priors) factors and, optionally, a ``gtsam.Values`` of
    /// ``Pose2`` initial estimates: see :func:`cplsync.gtsam.from_gtsam` (the same function).
    /// Needs the ``gtsam`` package (imported only by this call).
    ///
    /// Raises:
    ///     ImportError: gtsam is not installed.
    ///     ValueError: unsupported factors or noise models (listed with their counts), 3D
    ///         factors, a pose key without a ``Pose2`` value, or the errors of
    ///         :meth:`from_arrays`.
    #[staticmethod]
    #[pyo3(signature = (graph, values=None))]
    fn from_gtsam<'py>(
        py: Python<'py>,
        graph: &Bound<'py, PyAny>,
        values: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        py.import(intern!(py, "cplsync.gtsam"))?
            .getattr(intern!(py, "from_gtsam"))?
            .call1((graph, values))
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
    /// pose array (a new read-only array on each access).
    #[getter]
    fn ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        read_only(PyArray1::from_slice(py, self.graph.ids()))
    }

    /// The id of the fixed pose (``FIX`` in the file, ``fixed=`` of :meth:`from_arrays`), or
    /// None.
    #[getter]
    fn fixed(&self) -> Option<u64> {
        self.graph.fixed().map(|k| self.graph.ids()[k])
    }

    /// The initial estimates (``VERTEX_SE2`` / ``VERTEX2`` lines of the file) as an (n, 3) float64
    /// array of (x, y, theta) in the order of :attr:`ids`; rows of poses without an initial
    /// estimate are NaN (all rows for graphs from :meth:`from_arrays` without ``initial``). A
    /// new read-only array on each access.
    #[getter]
    fn initial<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        read_only(initial_to_numpy(py, &self.graph))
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

    /// Number of landmarks K (0 for a pose graph).
    #[getter]
    fn num_landmarks(&self) -> usize {
        self.graph.landmark_count()
    }

    /// The landmark ids as a uint64 numpy array of length K, in the internal order used by every
    /// landmark array (:attr:`landmark_initial`, :attr:`Result.landmarks`, the ``landmarks`` of
    /// :func:`cplsync.certify`); a new read-only array on each access. Landmark ids are their
    /// own namespace (a file's ``LANDMARK2`` landmark 3 and pose 3 are different; g2o's
    /// ``VERTEX_XY`` ids share the vertex ids, so they differ from every pose id).
    #[getter]
    fn landmark_ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        read_only(PyArray1::from_slice(py, self.graph.landmark_ids()))
    }

    /// The initial landmark positions (``VERTEX_XY`` lines, ``landmark_initial=`` of
    /// :meth:`from_arrays`) as a (K, 2) float64 array of (x, y) in the order of
    /// :attr:`landmark_ids`; NaN rows for landmarks without one. A new read-only array on each
    /// access.
    #[getter]
    fn landmark_initial<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        read_only(landmark_initial_to_numpy(py, &self.graph))
    }

    /// The graph's landmarks as a (K, 2) float64 array of (x, y), in the order of
    /// :attr:`landmark_ids`: their initial positions, the same array as
    /// :attr:`landmark_initial` (NaN rows where the file gives none). The optimized positions
    /// are ``Result.landmarks``.
    #[getter]
    fn landmarks<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        read_only(landmark_initial_to_numpy(py, &self.graph))
    }

    /// The landmark observations as a dict of read-only arrays of length L, one entry per
    /// observation in insertion (file) order: ``pose`` and ``landmark`` (uint64 ids), ``dx``,
    /// ``dy`` (the landmark's position in the pose's frame), ``information`` ((L, 3) upper
    /// triangles ``[I11, I12, I22]``) and ``nu`` (the weight ``2/trace(inv(I))``). The keys of
    /// ``landmark_obs=`` of :meth:`from_arrays`, which accepts this dict (``nu`` ignored). A new
    /// dict on each access; empty arrays for a pose graph.
    #[getter]
    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        observations_dict(py, &self.graph)
    }

    /// The position priors (``EDGE_PRIOR_SE2_XY``) as a dict of read-only arrays, one entry per
    /// prior: ``pose`` (uint64 ids), ``x``, ``y`` (world position), ``information`` ((k, 3)
    /// upper triangles ``[I11, I12, I22]``) and ``nu``; the keys of ``position_priors=`` of
    /// :meth:`from_arrays` (``nu`` ignored there).
    #[getter]
    fn position_priors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        position_priors_dict(py, &self.graph)
    }

    /// The pose priors (``EDGE_PRIOR_SE2``) as a dict of read-only arrays, one entry per prior:
    /// ``pose`` (uint64 ids), ``x``, ``y``, ``theta`` (world pose), ``information`` ((k, 6)
    /// upper triangles in g2o order), ``kappa`` and ``tau`` (the model's weights); the keys of
    /// ``pose_priors=`` of :meth:`from_arrays` (``kappa``, ``tau`` ignored there).
    #[getter]
    fn pose_priors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        pose_priors_dict(py, &self.graph)
    }

    /// Whether the graph has priors (pose or position): its solutions are then in the world
    /// frame (:attr:`Result.world_frame`), not in the gauge of its fixed or first pose.
    #[getter]
    fn has_priors(&self) -> bool {
        self.graph.has_priors()
    }

    /// Writes the graph as g2o: one ``VERTEX_SE2`` line per pose (original ids, full double
    /// precision, so values read back bit for bit), one ``VERTEX_XY`` line per landmark with a
    /// position, ``FIX`` if the graph has a fixed pose, then every edge as ``EDGE_SE2`` with its
    /// information matrix, every landmark observation (``EDGE_SE2_XY``, or CPL-SLAM's
    /// ``LANDMARK2`` when the landmark ids are their own namespace: a graph read from
    /// ``LANDMARK2`` records, or from arrays where a landmark has the id of a pose), and the
    /// priors (``EDGE_PRIOR_SE2``, ``EDGE_PRIOR_SE2_XY``). The file is replaced atomically.
    ///
    /// Args:
    ///     path: output file (str or os.PathLike).
    ///     poses: (n, 3) array of (x, y, theta) in the order of :attr:`ids`. Default: the initial
    ///         estimates, with the identity for poses that have none.
    ///     landmarks: landmark positions: a (K, 2) array of (x, y) in the order of
    ///         :attr:`landmark_ids`, or a dict landmark id -> (x, y) with every landmark.
    ///         Default: :attr:`landmark_initial` (landmarks without a position get no
    ///         ``VERTEX_XY`` line).
    ///
    /// Raises:
    ///     ValueError: ``poses`` or ``landmarks`` of the wrong shape or not finite.
    ///     OSError: the file cannot be written (e.g. FileNotFoundError if its directory does not
    ///         exist).
    #[pyo3(signature = (path, poses=None, landmarks=None))]
    fn write(
        &self,
        py: Python<'_>,
        path: PathBuf,
        poses: Option<&Bound<'_, PyAny>>,
        landmarks: Option<&Bound<'_, PyAny>>,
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
        let landmarks = landmarks
            .map(|l| given_landmarks(&self.graph, l, "landmarks"))
            .transpose()?;
        write_graph(py, &self.graph, &poses, landmarks.as_deref(), path)
    }

    /// Pickling (multiprocessing, Dask): ``_pose_graph_from_state(state)`` with the name, the
    /// format, the ids, the edges (information, kappa and tau, so that the rebuilt graph is
    /// bitwise the same), the initial estimates and the fixed pose.
    fn __reduce__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyDict>,))> {
        let g = &self.graph;
        let ids = g.ids();
        let edges = g.edges();
        let state = PyDict::new(py);
        state.set_item("version", STATE_VERSION)?;
        state.set_item("name", g.name())?;
        state.set_item("format", self.format.map(|f| f.to_string()))?;
        state.set_item("read_seconds", self.read_seconds)?;
        state.set_item("ids", PyArray1::from_slice(py, ids))?;
        let column_u64 =
            |f: &dyn Fn(&cplsync::Edge) -> u64| -> Vec<u64> { edges.iter().map(f).collect() };
        let column =
            |f: &dyn Fn(&cplsync::Edge) -> f64| -> Vec<f64> { edges.iter().map(f).collect() };
        state.set_item("i", column_u64(&|e| ids[e.i]).into_pyarray(py))?;
        state.set_item("j", column_u64(&|e| ids[e.j]).into_pyarray(py))?;
        state.set_item("dx", column(&|e| e.dx).into_pyarray(py))?;
        state.set_item("dy", column(&|e| e.dy).into_pyarray(py))?;
        state.set_item("dtheta", column(&|e| e.dtheta).into_pyarray(py))?;
        state.set_item("kappa", column(&|e| e.kappa).into_pyarray(py))?;
        state.set_item("tau", column(&|e| e.tau).into_pyarray(py))?;
        let information: Vec<f64> = edges.iter().flat_map(|e| e.information).collect();
        let information = Array2::from_shape_vec((edges.len(), 6), information)
            .expect("6 values per edge")
            .into_pyarray(py);
        state.set_item("information", information)?;
        state.set_item("initial", initial_to_numpy(py, g))?;
        state.set_item("fixed", self.fixed())?;
        state.set_item("landmark_ids", PyArray1::from_slice(py, g.landmark_ids()))?;
        state.set_item("landmark_initial", landmark_initial_to_numpy(py, g))?;
        state.set_item("landmark_style", style_name(g.landmark_style()))?;
        state.set_item("observations", observations_dict(py, g)?)?;
        state.set_item("position_priors", position_priors_dict(py, g)?)?;
        state.set_item("pose_priors", pose_priors_dict(py, g)?)?;
        Ok((reconstructor(py, "_pose_graph_from_state")?, (state,)))
    }

    fn __repr__(&self) -> String {
        let format = self.format.map_or("None".to_string(), |f| format!("'{f}'"));
        let g = &self.graph;
        let mut extra = String::new();
        if g.landmark_count() > 0 || !g.observations().is_empty() {
            extra += &format!(
                ", landmarks={}, observations={}",
                g.landmark_count(),
                g.observations().len()
            );
        }
        if g.has_priors() {
            extra += &format!(
                ", priors={}",
                g.pose_priors().len() + g.position_priors().len()
            );
        }
        format!(
            "PoseGraph(name='{}', format={format}, n={}, m={}{extra})",
            g.name(),
            g.n(),
            g.m()
        )
    }
}

fn poses_to_numpy<'py>(py: Python<'py>, poses: &[Pose]) -> Bound<'py, PyArray2<f64>> {
    let data: Vec<f64> = poses.iter().flat_map(|p| [p.x, p.y, p.theta]).collect();
    Array2::from_shape_vec((poses.len(), 3), data)
        .expect("3 values per pose")
        .into_pyarray(py)
}

/// The initial estimates as an (n, 3) array, NaN rows where missing.
fn initial_to_numpy<'py>(py: Python<'py>, graph: &cplsync::PoseGraph) -> Bound<'py, PyArray2<f64>> {
    let nan = Pose {
        x: f64::NAN,
        y: f64::NAN,
        theta: f64::NAN,
    };
    let poses: Vec<Pose> = graph.initial().iter().map(|p| p.unwrap_or(nan)).collect();
    poses_to_numpy(py, &poses)
}

/// The initial landmark positions as a (K, 2) array, NaN rows where missing.
fn landmark_initial_to_numpy<'py>(
    py: Python<'py>,
    graph: &cplsync::PoseGraph,
) -> Bound<'py, PyArray2<f64>> {
    let positions: Vec<(f64, f64)> = graph
        .landmark_initial()
        .iter()
        .map(|p| p.unwrap_or((f64::NAN, f64::NAN)))
        .collect();
    landmarks_to_numpy(py, &positions)
}

fn landmarks_to_numpy<'py>(py: Python<'py>, landmarks: &[(f64, f64)]) -> Bound<'py, PyArray2<f64>> {
    let data: Vec<f64> = landmarks.iter().flat_map(|&(x, y)| [x, y]).collect();
    Array2::from_shape_vec((landmarks.len(), 2), data)
        .expect("2 values per landmark")
        .into_pyarray(py)
}

/// A (rows, width) read-only float64 array from row-major data.
fn matrix<'py>(py: Python<'py>, width: usize, data: Vec<f64>) -> Bound<'py, PyArray2<f64>> {
    let rows = data.len() / width;
    read_only(
        Array2::from_shape_vec((rows, width), data)
            .expect("whole rows")
            .into_pyarray(py),
    )
}

/// Sets `key` of `d` to a read-only one-dimensional array.
fn set_column<'py, T: numpy::Element>(
    d: &Bound<'py, PyDict>,
    key: &str,
    data: Vec<T>,
) -> PyResult<()> {
    d.set_item(key, read_only(data.into_pyarray(d.py())))
}

/// :attr:`PoseGraph.observations`: the landmark observations as a dict of arrays.
fn observations_dict<'py>(py: Python<'py>, g: &cplsync::PoseGraph) -> PyResult<Bound<'py, PyDict>> {
    // A graph of the binding never has a world pose, so every observation sees a landmark.
    let obs: Vec<(&cplsync::Observation, usize)> = g
        .observations()
        .iter()
        .filter_map(|o| match o.target {
            Target::Landmark(k) => Some((o, k)),
            Target::Pose(_) => None,
        })
        .collect();
    let d = PyDict::new(py);
    set_column(&d, "pose", obs.iter().map(|(o, _)| g.ids()[o.i]).collect())?;
    set_column(
        &d,
        "landmark",
        obs.iter().map(|&(_, k)| g.landmark_ids()[k]).collect(),
    )?;
    set_column(&d, "dx", obs.iter().map(|(o, _)| o.dx).collect())?;
    set_column(&d, "dy", obs.iter().map(|(o, _)| o.dy).collect())?;
    d.set_item(
        "information",
        matrix(py, 3, obs.iter().flat_map(|(o, _)| o.information).collect()),
    )?;
    set_column(&d, "nu", obs.iter().map(|(o, _)| o.nu).collect())?;
    Ok(d)
}

/// :attr:`PoseGraph.position_priors`.
fn position_priors_dict<'py>(
    py: Python<'py>,
    g: &cplsync::PoseGraph,
) -> PyResult<Bound<'py, PyDict>> {
    let p = g.position_priors();
    let d = PyDict::new(py);
    set_column(&d, "pose", p.iter().map(|p| g.ids()[p.pose]).collect())?;
    set_column(&d, "x", p.iter().map(|p| p.x).collect())?;
    set_column(&d, "y", p.iter().map(|p| p.y).collect())?;
    d.set_item(
        "information",
        matrix(py, 3, p.iter().flat_map(|p| p.information).collect()),
    )?;
    set_column(&d, "nu", p.iter().map(|p| p.nu).collect())?;
    Ok(d)
}

/// :attr:`PoseGraph.pose_priors`.
fn pose_priors_dict<'py>(py: Python<'py>, g: &cplsync::PoseGraph) -> PyResult<Bound<'py, PyDict>> {
    let p = g.pose_priors();
    let d = PyDict::new(py);
    set_column(&d, "pose", p.iter().map(|p| g.ids()[p.pose]).collect())?;
    set_column(&d, "x", p.iter().map(|p| p.x).collect())?;
    set_column(&d, "y", p.iter().map(|p| p.y).collect())?;
    set_column(&d, "theta", p.iter().map(|p| p.theta).collect())?;
    d.set_item(
        "information",
        matrix(py, 6, p.iter().flat_map(|p| p.information).collect()),
    )?;
    set_column(&d, "kappa", p.iter().map(|p| p.kappa).collect())?;
    set_column(&d, "tau", p.iter().map(|p| p.tau).collect())?;
    Ok(d)
}

/// The name of a landmark style in pickles.
fn style_name(style: LandmarkIds) -> &'static str {
    match style {
        LandmarkIds::Shared => "shared",
        LandmarkIds::Own => "own",
    }
}

/// `array` with numpy's writeable flag cleared: the arrays handed out are copies, and writing
/// into one would silently change nothing, so it raises instead.
fn read_only<'py, T: numpy::Element, D: numpy::ndarray::Dimension>(
    array: Bound<'py, numpy::PyArray<T, D>>,
) -> Bound<'py, numpy::PyArray<T, D>> {
    // A fresh array: nothing else borrows it, so the borrow cannot fail.
    drop(array.readwrite().make_nonwriteable());
    array
}

/// The per-edge arrays of a graph under construction (pose ids, measurements, weights).
struct EdgeArrays {
    from: Vec<u64>,
    to: Vec<u64>,
    dx: Vec<f64>,
    dy: Vec<f64>,
    dtheta: Vec<f64>,
    weights: Vec<Weights>,
}

/// What a graph has besides its edges: landmark observations, priors, the landmarks' order and
/// initial positions, and how its landmarks are named in g2o.
#[derive(Default)]
struct Extras {
    observations: Vec<ObservationRow>,
    position_priors: Vec<PositionPriorRow>,
    pose_priors: Vec<PosePriorRow>,
    /// The order of the landmarks (else first appearance in the observations).
    landmark_order: Option<Vec<u64>>,
    /// (K, 2) initial positions, rows in the order of the graph's landmark ids, NaN rows for
    /// none.
    landmark_initial: Option<Array<f64>>,
    /// None: [`LandmarkIds::Shared`] (g2o's `VERTEX_XY` / `EDGE_SE2_XY` when written), unless a
    /// landmark has the id of a pose, then [`LandmarkIds::Own`] (CPL-SLAM's `LANDMARK2`), so
    /// that every graph can be written.
    landmark_style: Option<LandmarkIds>,
}

/// Checks that every id of `used` (named `what` in messages) is in `order` (named `list`),
/// which must not repeat one.
fn check_order<'a>(
    order: &[u64],
    list: &str,
    noun: &str,
    used: impl Iterator<Item = (String, &'a u64)>,
) -> PyResult<()> {
    let mut seen = HashSet::with_capacity(order.len());
    if let Some(dup) = order.iter().find(|id| !seen.insert(**id)) {
        return Err(value_error(format!(
            "{list}: {noun} id {dup} appears more than once"
        )));
    }
    for (what, id) in used {
        if !seen.contains(id) {
            return Err(value_error(format!(
                "{what}: {noun} id {id} is not in {list}"
            )));
        }
    }
    Ok(())
}

/// The message of a measurement error of the library for the `index`-th item of argument `arg`
/// (the library numbers observations and priors as it numbers edges, and its message would say
/// "edge"); other errors as they are.
fn item_error(arg: &str, e: Error) -> Result<String, Error> {
    match e {
        Error::InvalidEdge { index, message, .. } => Ok(format!("{arg}[{index}]: {message}")),
        other => Err(other),
    }
}

/// Builds and validates a graph: the poses in the order `order` (else first appearance in the
/// edges, then in the observations and priors), the edges, the observations and priors, the
/// landmarks in the order of `extras.landmark_order` (else first appearance), the initial
/// estimates (rows in the order of the graph's ids, NaN rows for none), the landmarks' initial
/// positions and the fixed pose.
fn build_graph(
    py: Python<'_>,
    name: &str,
    order: Option<&[u64]>,
    edges: EdgeArrays,
    extras: Extras,
    initial: Option<Array<f64>>,
    fixed: Option<u64>,
) -> PyResult<cplsync::PoseGraph> {
    if let Some(order) = order {
        let edge_ids = edges
            .from
            .iter()
            .zip(&edges.to)
            .enumerate()
            .flat_map(|(e, (a, b))| [(format!("edge {e}"), a), (format!("edge {e}"), b)]);
        let observed = extras
            .observations
            .iter()
            .enumerate()
            .map(|(k, o)| (format!("landmark_obs[{k}]"), &o.pose));
        let position = extras
            .position_priors
            .iter()
            .enumerate()
            .map(|(k, p)| (format!("position_priors[{k}]"), &p.pose));
        let pose = extras
            .pose_priors
            .iter()
            .enumerate()
            .map(|(k, p)| (format!("pose_priors[{k}]"), &p.pose));
        check_order(
            order,
            "ids",
            "pose",
            edge_ids.chain(observed).chain(position).chain(pose),
        )?;
    }
    if let Some(order) = &extras.landmark_order {
        let used = extras
            .observations
            .iter()
            .enumerate()
            .map(|(k, o)| (format!("landmark_obs[{k}]"), &o.landmark));
        check_order(order, "landmark_ids", "landmark", used)?;
    }
    let mut graph = call(py, || {
        let mut graph = cplsync::PoseGraph::new(name);
        for &id in order.iter().copied().flatten() {
            graph.add_id(id);
        }
        for &id in extras.landmark_order.iter().flatten() {
            graph.add_landmark_id(id);
        }
        let e = &edges;
        for k in 0..e.from.len() {
            graph.add_edge(
                e.from[k],
                e.to[k],
                e.dx[k],
                e.dy[k],
                e.dtheta[k],
                e.weights[k],
            )?;
        }
        for o in &extras.observations {
            if let Err(e) = graph.add_observation(o.pose, o.landmark, o.dx, o.dy, o.information) {
                return Ok(Err(item_error("landmark_obs", e)?));
            }
        }
        for p in &extras.pose_priors {
            let v = p.pose_value;
            if let Err(e) = graph.add_pose_prior(p.pose, v.x, v.y, v.theta, p.weights) {
                return Ok(Err(item_error("pose_priors", e)?));
            }
        }
        for p in &extras.position_priors {
            if let Err(e) = graph.add_position_prior(p.pose, p.x, p.y, p.information) {
                return Ok(Err(item_error("position_priors", e)?));
            }
        }
        graph.validate()?;
        Ok(Ok(graph))
    })?
    .map_err(value_error)?;
    let n = graph.n();
    if let Some(initial) = initial {
        if initial.shape != [n, 3] {
            return Err(value_error(format!(
                "initial: expected an array of shape ({n}, 3) (x, y, theta per pose, in the order \
                 of the graph's ids; NaN rows for poses without an estimate), got shape {:?}",
                initial.shape
            )));
        }
        for (k, row) in initial.data.chunks_exact(3).enumerate() {
            let id = graph.ids()[k];
            if row.iter().all(|v| v.is_nan()) {
                continue;
            }
            if !row.iter().all(|v| v.is_finite()) {
                return Err(value_error(format!(
                    "initial[{k}] (pose id {id}) is not finite: {row:?} (a row of NaN means no \
                     estimate)"
                )));
            }
            let pose = Pose {
                x: row[0],
                y: row[1],
                theta: row[2],
            };
            graph.add_vertex(id, pose).map_err(to_py_err)?;
        }
    }
    let count = graph.landmark_count();
    if let Some(positions) = extras.landmark_initial {
        if positions.shape != [count, 2] {
            return Err(value_error(format!(
                "landmark_initial: expected an array of shape ({count}, 2) (x, y per landmark, in \
                 the order of the graph's landmark_ids; NaN rows for landmarks without a \
                 position), got shape {:?}",
                positions.shape
            )));
        }
        for (k, row) in positions.data.chunks_exact(2).enumerate() {
            let id = graph.landmark_ids()[k];
            if row.iter().all(|v| v.is_nan()) {
                continue;
            }
            if !row.iter().all(|v| v.is_finite()) {
                return Err(value_error(format!(
                    "landmark_initial[{k}] (landmark id {id}) is not finite: {row:?} (a row of NaN \
                     means no position)"
                )));
            }
            graph
                .add_landmark_vertex(id, row[0], row[1])
                .map_err(to_py_err)?;
        }
    }
    let style = extras.landmark_style.unwrap_or_else(|| {
        if graph
            .landmark_ids()
            .iter()
            .any(|&id| graph.index_of(id).is_some())
        {
            LandmarkIds::Own
        } else {
            LandmarkIds::Shared
        }
    });
    graph.set_landmark_style(style);
    if let Some(id) = fixed {
        if graph.index_of(id).is_none() {
            return Err(value_error(format!(
                "fixed: pose id {id} is not in the graph"
            )));
        }
        graph.fix(id);
        if graph.has_priors() {
            // The library's message: the priors fix the gauge.
            graph.validate().map_err(to_py_err)?;
        }
    }
    Ok(graph)
}

/// The `fixed=` argument: one pose id.
fn fixed_id(obj: &Bound<'_, PyAny>) -> PyResult<u64> {
    // Not a bool: `fixed=True` would be pose 1.
    if let (false, Ok(id)) = (obj.is_instance_of::<pyo3::types::PyBool>(), obj.extract::<u64>()) {
        return Ok(id);
    }
    let several = match asarray(obj, "fixed") {
        Ok((arr, kind, size)) => {
            let ndim: usize = arr.getattr("ndim")?.extract()?;
            matches!(kind, 'i' | 'u') && ndim >= 1 && size > 1
        }
        Err(_) => false,
    };
    if several {
        return Err(value_error(format!(
            "fixed: one pose id only (got {}): the library anchors the gauge at a single fixed \
             pose",
            obj.repr()?
        )));
    }
    Err(value_error(format!(
        "fixed: expected one pose id (a non-negative integer), got {}",
        obj.repr()?
    )))
}

/// Rebuilds a pickled :class:`PoseGraph` (the target of ``PoseGraph.__reduce__``).
#[pyfunction]
fn _pose_graph_from_state(py: Python<'_>, state: &Bound<'_, PyDict>) -> PyResult<PoseGraph> {
    let what = "PoseGraph";
    let item = |key: &str| state_item(state, key, what);
    let bad = |message: String| value_error(format!("cannot unpickle this PoseGraph: {message}"));
    let name: String = item("name")?.extract()?;
    let format = match item("format")?.extract::<Option<String>>()?.as_deref() {
        None => None,
        Some("g2o") => Some(Format::G2o),
        Some("TORO") => Some(Format::Toro),
        Some(other) => return Err(bad(format!("unknown format {other:?}"))),
    };
    let read_seconds: f64 = item("read_seconds")?.extract()?;
    let ids = id_array(&item("ids")?, "ids")?;
    let from = id_array(&item("i")?, "i")?;
    let to = id_array(&item("j")?, "j")?;
    let m = from.len();
    let column = |key: &str| -> PyResult<Vec<f64>> {
        let a = float_array(&item(key)?, key)?;
        if a.shape != [m] {
            return Err(bad(format!("{key} has shape {:?}, not ({m},)", a.shape)));
        }
        Ok(a.data)
    };
    let (dx, dy, dtheta) = (column("dx")?, column("dy")?, column("dtheta")?);
    let (kappa, tau) = (column("kappa")?, column("tau")?);
    let information = float_array(&item("information")?, "information")?;
    if to.len() != m || information.shape != [m, 6] {
        return Err(bad("the edge arrays differ in length".into()));
    }
    // Weights that rebuild each edge bit for bit (`Weights::as_given`).
    let weights = information
        .data
        .chunks_exact(6)
        .zip(kappa.iter().zip(&tau))
        .map(|(info, (&kappa, &tau))| {
            let info: [f64; 6] = info.try_into().expect("6 values per edge");
            Weights::as_given(info, kappa, tau)
        })
        .collect();
    let initial = float_array(&item("initial")?, "initial")?;
    let fixed: Option<u64> = item("fixed")?.extract()?;
    let edges = EdgeArrays {
        from,
        to,
        dx,
        dy,
        dtheta,
        weights,
    };
    let landmark_style = match item("landmark_style")?.extract::<String>()?.as_str() {
        "shared" => LandmarkIds::Shared,
        "own" => LandmarkIds::Own,
        other => return Err(bad(format!("unknown landmark style {other:?}"))),
    };
    let extras = Extras {
        observations: observation_rows(&item("observations")?)?,
        position_priors: position_prior_rows(&item("position_priors")?)?,
        pose_priors: pose_prior_rows(&item("pose_priors")?, true)?,
        landmark_order: Some(id_array_of(
            &item("landmark_ids")?,
            "landmark_ids",
            "landmark ids",
        )?),
        landmark_initial: Some(float_array(&item("landmark_initial")?, "landmark_initial")?),
        landmark_style: Some(landmark_style),
    };
    let graph = build_graph(py, &name, Some(&ids), edges, extras, Some(initial), fixed)?;
    Ok(PoseGraph {
        graph: Arc::new(graph),
        format,
        read_seconds,
    })
}

/// The `timestamps` of `Result.to_trajectory`: a mapping pose id -> seconds, or a path to a
/// timestamps file (read by the library), with the name its errors use (`timestamps` for a
/// mapping, else the file). `output` is the trajectory file, which must be another file.
fn given_timestamps(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
    output: &std::path::Path,
) -> PyResult<(HashMap<u64, f64>, String)> {
    let repr = |o: &Bound<'_, PyAny>| o.repr().map(|r| r.to_string()).unwrap_or_default();
    if let Ok(mapping) = obj.cast::<PyMapping>() {
        let mut times = HashMap::with_capacity(mapping.len()?);
        for item in mapping.items()?.iter() {
            let (key, value): (Bound<'_, PyAny>, Bound<'_, PyAny>) = item.extract()?;
            let id: u64 = key.extract().map_err(|_| {
                value_error(format!(
                    "timestamps: dict keys must be pose ids (non-negative integers), got {}",
                    repr(&key)
                ))
            })?;
            let time: f64 = value.extract().map_err(|_| {
                value_error(format!(
                    "timestamps[{id}]: expected a number (seconds), got {}",
                    repr(&value)
                ))
            })?;
            if !time.is_finite() {
                return Err(value_error(format!(
                    "timestamps[{id}]: {time} is not finite"
                )));
            }
            times.insert(id, time);
        }
        return Ok((times, "timestamps".to_string()));
    }
    let path: PathBuf = obj.extract().map_err(|_| {
        value_error(format!(
            "timestamps: expected None, a path to a timestamps file (`id time` per line) or a \
             dict pose id -> seconds, got {}",
            repr(obj)
        ))
    })?;
    if path.as_os_str() != "-" && cplsync::io::same_destination(&path, output) {
        return Err(value_error(format!(
            "the trajectory {} would replace the timestamps file {}: give it its own file",
            output.display(),
            path.display()
        )));
    }
    let times = call(py, || trajectory::read_timestamps(&path))?;
    Ok((times, path.display().to_string()))
}

/// Writes `graph` as g2o with `poses` and `landmarks` (None: the landmarks' initial positions).
fn write_graph(
    py: Python<'_>,
    graph: &cplsync::PoseGraph,
    poses: &[Pose],
    landmarks: Option<&[(f64, f64)]>,
    path: PathBuf,
) -> PyResult<()> {
    call(py, || {
        cplsync::io::write_atomic(&path, |w| match landmarks {
            Some(l) => cplsync::io::write_g2o_with_landmarks(graph, poses, l, w),
            None => cplsync::io::write_g2o(graph, poses, w),
        })
    })
}

/// A serializable value as a Python object (through JSON: ``json.loads``). Non-finite floats
/// become None, as in the CLI's JSON report.
fn to_python<'py>(py: Python<'py>, value: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    json_loads(py, &json_text(value)?)
}

fn json_text(value: &serde_json::Value) -> PyResult<String> {
    serde_json::to_string(value)
        .map_err(|e| PyRuntimeError::new_err(format!("cannot serialize the report: {e}")))
}

/// Python's `json.loads(text)`.
fn json_loads<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?
        .call_method1("loads", (PyString::new(py, text),))
}

fn to_json<T: serde::Serialize>(value: &T) -> PyResult<serde_json::Value> {
    serde_json::to_value(value)
        .map_err(|e| PyRuntimeError::new_err(format!("cannot serialize the report: {e}")))
}

// ---------------------------------------------------------------------------------------------
// read, solve, certify
// ---------------------------------------------------------------------------------------------

/// Reads a pose graph from a g2o (``VERTEX_SE2``/``EDGE_SE2``/``FIX``; landmarks
/// ``VERTEX_XY``/``EDGE_SE2_XY`` or CPL-SLAM's ``LANDMARK2``; priors
/// ``EDGE_PRIOR_SE2``/``EDGE_PRIOR_SE2_XY``) or TORO (``VERTEX2``/``EDGE2``) file; the format is
/// detected from the content. ``"-"`` reads standard input. The graph is validated (at least one
/// measurement, connected, every landmark observed).
///
/// Args:
///     path: the file (str or os.PathLike).
///
/// Returns:
///     PoseGraph, with the file's vertices as :attr:`PoseGraph.initial` (and
///     :attr:`PoseGraph.landmark_initial`).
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

/// The floating-point numbers of a solve's report that [`SolveResult`]'s getters return, kept
/// exactly (the JSON report turns non-finite values into None), in this order.
const NUMBERS: [&str; 9] = [
    "objective",
    "lower_bound",
    "dual_bound",
    "suboptimality_bound",
    "relative_suboptimality_bound",
    "lambda_min",
    "lambda_min_lower_bound",
    "eta",
    "chi2",
];

/// The solution of :func:`cplsync.solve`: optimal poses, the certificate and bounds, timings.
///
/// Objective values use the convention of the CPL-Sync / SE-Sync papers (and of
/// ``data/REFERENCE.tsv``): ``f = sum_e kappa_e |x_i x_ij - x_j|^2 + tau_e |rho_j - rho_i -
/// x_i rho_ij|^2``, not the g2o chi^2, which :attr:`chi2` gives for every solve.
///
/// With ``solve(..., objective="chi2")`` the poses are those that minimize the chi-square
/// (the certified optimum of an isotropic minorant of it, refined by Levenberg-Marquardt), and
/// :attr:`chi2_gap` bounds how far from its minimum they can be; ``objective``, the bounds and
/// the certificate are then the minorant's, at its own optimum.
///
/// For a graph with landmarks (CPL-SLAM), :attr:`landmarks` holds their optimal positions,
/// certified together with the poses; with priors, poses and landmarks are in the world frame
/// (:attr:`world_frame`).
///
/// Results can be pickled (multiprocessing, Dask): the pickle holds the poses, the landmark
/// positions, the report and the graph solved (:attr:`graph`, which :meth:`write` needs), so a
/// result unpickled elsewhere has every attribute and method of the original.
#[pyclass(name = "Result", module = "cplsync", frozen, skip_from_py_object)]
struct SolveResult {
    /// The graph solved.
    graph: Py<PoseGraph>,
    /// The returned poses, in the order of the graph's ids.
    poses: Vec<Pose>,
    /// The returned landmark positions, in the order of the graph's landmark ids.
    landmarks: Vec<(f64, f64)>,
    /// The report's `world_frame`: the graph has priors.
    world_frame: bool,
    /// The values named by [`NUMBERS`].
    numbers: [f64; NUMBERS.len()],
    certified: bool,
    rank: usize,
    iterations: usize,
    /// The report's `halted` (`"time_limit"`), if any.
    halted: Option<String>,
    /// The report's `chi2_gap` (solves with `objective="chi2"` only).
    chi2_gap: Option<cplsync::Chi2Gap>,
    /// The robust report's per-edge labels and weights (solves with `robust="tls"` only).
    robust: Option<(Vec<bool>, Vec<f64>)>,
    report: ReportSource,
    /// [`SolveResult::covariances`], computed on first use.
    covariances: OnceLock<Py<Covariances>>,
}

/// Marginal covariances of a solution (:meth:`Result.covariances`): each pose's (3, 3)
/// covariance of ``(x, y, theta)`` in its own (body) frame and each landmark's (2, 2)
/// covariance of its position, from the model's information matrix at the returned poses
/// (README, *Covariances*). The gauge pose's covariance is zero (it is held fixed), unless the
/// graph has priors (world frame, ``gauge`` is None).
#[pyclass(module = "cplsync", frozen, skip_from_py_object)]
struct Covariances {
    cov: cplsync::Covariances,
    /// The poses the covariances belong to (for the world frame).
    poses: Vec<Pose>,
    /// Pose id to row, for lookups by id.
    rows: HashMap<u64, usize>,
}

impl Covariances {
    fn new(cov: cplsync::Covariances, poses: Vec<Pose>) -> Self {
        let rows = cov.ids.iter().enumerate().map(|(k, &id)| (id, k)).collect();
        Covariances { cov, poses, rows }
    }

    fn index(&self, id: u64) -> PyResult<usize> {
        self.rows.get(&id).copied().ok_or_else(|| PyKeyError::new_err(id))
    }
}

/// Square $D\times D$ blocks as a read-only (k, D, D) array.
fn stacked<'py, const D: usize>(py: Python<'py>, blocks: &[[[f64; D]; D]]) -> Bound<'py, PyAny> {
    let flat: Vec<f64> = blocks.iter().flat_map(|c| c.iter().flatten().copied()).collect();
    let a = numpy::ndarray::Array3::from_shape_vec((blocks.len(), D, D), flat).expect("k blocks of D x D");
    read_only(a.into_pyarray(py)).into_any()
}

#[pymethods]
impl Covariances {
    /// Pose ids (uint64), aligned with :attr:`poses`.
    #[getter]
    fn ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        read_only(PyArray1::from_slice(py, &self.cov.ids))
    }

    /// Landmark ids (uint64), aligned with :attr:`landmarks`.
    #[getter]
    fn landmark_ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        read_only(PyArray1::from_slice(py, &self.cov.landmark_ids))
    }

    /// Every pose's body-frame covariance, an (n, 3, 3) float64 array (read-only).
    #[getter]
    fn poses<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        stacked(py, &self.cov.poses)
    }

    /// Every landmark's covariance, a (K, 2, 2) float64 array (read-only).
    #[getter]
    fn landmarks<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        stacked(py, &self.cov.landmarks)
    }

    /// The id of the pose held fixed (zero covariance), or None in the world frame.
    #[getter]
    fn gauge(&self) -> Option<u64> {
        self.cov.gauge
    }

    /// Pose ``id``'s covariance, a (3, 3) array over ``(x, y, theta)``: ``frame="body"``
    /// (default) in the pose's own frame (g2o's and GTSAM's convention), ``"world"`` with the
    /// position part rotated by the pose's heading into the world frame.
    ///
    /// Raises:
    ///     KeyError: no pose has this id.
    ///     ValueError: frame is not "body" or "world".
    #[pyo3(signature = (id, frame = "body"))]
    fn pose<'py>(&self, py: Python<'py>, id: Id, frame: &str) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let id = id.0;
        let k = self.index(id)?;
        let c = match frame {
            "body" => self.cov.poses[k],
            "world" => cplsync::uncertainty::to_world_frame(&self.poses[k], &self.cov.poses[k]),
            other => return Err(PyValueError::new_err(format!("frame must be \"body\" or \"world\" (got {other:?})"))),
        };
        Ok(matrix(py, 3, c.iter().flatten().copied().collect()))
    }

    /// Landmark ``id``'s covariance, a (2, 2) array (world frame).
    ///
    /// Raises:
    ///     KeyError: no landmark has this id.
    fn landmark<'py>(&self, py: Python<'py>, id: Id) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let id = id.0;
        let c = self.cov.landmark(id).ok_or_else(|| PyKeyError::new_err(id))?;
        Ok(matrix(py, 2, c.iter().flatten().copied().collect()))
    }

    /// Writes the covariances as TSV, as ``cplsync solve --covariances``: a header, then
    /// ``pose ID xx xy xtheta yy ytheta thetatheta`` rows (body frame) and ``landmark ID xx xy
    /// yy`` rows (theta columns empty); numbers round-trip exactly. The file is replaced
    /// atomically.
    fn write(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let cov = &self.cov;
        call(py, || cplsync::io::write_atomic(&path, |w| cplsync::uncertainty::write_tsv(cov, w)))
    }

    fn __len__(&self) -> usize {
        self.cov.ids.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Covariances({} poses, {} landmarks, gauge {})",
            self.cov.ids.len(),
            self.cov.landmark_ids.len(),
            self.cov.gauge.map_or("None (world frame)".to_string(), |g| g.to_string())
        )
    }
}

/// One 2x2 information matrix as ``[I11, I12, I22]``, in any form :func:`triangles` reads
/// (``[I11, I12, I22]`` or a (2, 2) matrix; None: identity).
fn upper_2x2(information: Option<&Bound<'_, PyAny>>, arg: &str) -> PyResult<[f64; 3]> {
    let row = triangles(information, arg, 2, 1)?.remove(0);
    Ok([row[0], row[1], row[2]])
}

/// An incremental solver for online use (``cplsync::Incremental``): a pose graph that grows
/// pose by pose, re-solved and re-certified by :meth:`update` from the current estimate (warm
/// start: no chordal initialization; when that is not certified, a cold solve from the chordal
/// initialization, unless ``cold_fallback=False``). A new pose without a guess gets one by
/// composing the first edge that joins it to a pose with an estimate (odometry onto the
/// current optimum); the first pose's guess (else the identity) is the gauge.
///
/// >>> inc = cplsync.Incremental()
/// >>> inc.add_pose(0); inc.add_pose(1)
/// >>> inc.add_edge(0, 1, 1.0, 0.0, 0.1, kappa=10.0, tau=5.0)
/// >>> inc.update()["certified"]
/// True
///
/// Solve options as for :func:`solve`: ``rank``, ``max_rank``, ``tolerance``,
/// ``gradient_tolerance``, ``threads``.
#[pyclass(module = "cplsync")]
struct Incremental {
    inner: cplsync::Incremental,
}

/// The weights of an [`Incremental`] edge or pose prior: a (3, 3) information matrix, or
/// kappa and tau, or neither (identity information).
fn incremental_weights(information: Option<&Bound<'_, PyAny>>, kappa: Option<f64>, tau: Option<f64>) -> PyResult<Weights> {
    match (information, kappa, tau) {
        (Some(info), None, None) => Ok(Weights::Information(information_array(info, 1)?[0])),
        (None, Some(kappa), Some(tau)) => Ok(Weights::KappaTau { kappa, tau }),
        (None, None, None) => Ok(Weights::Information([1.0, 0.0, 0.0, 1.0, 0.0, 1.0])),
        _ => Err(value_error("give information, or kappa and tau, not both")),
    }
}

#[pymethods]
impl Incremental {
    #[new]
    #[pyo3(signature = (name = "incremental", *, rank = 1, max_rank = 10, tolerance = 1e-7, gradient_tolerance = 1e-7, threads = None, cold_fallback = true, warm_start = true))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        name: &str,
        rank: i64,
        max_rank: i64,
        tolerance: f64,
        gradient_tolerance: f64,
        threads: Option<i64>,
        cold_fallback: bool,
        warm_start: bool,
    ) -> PyResult<Self> {
        let solve = Options {
            initial_rank: positive(rank, "rank")?,
            max_rank: positive(max_rank, "max_rank")?,
            eta_relative: tolerance,
            gradient_tolerance,
            threads: threads.map(|t| positive(t, "threads")).transpose()?,
            ..Options::default()
        };
        solve.check().map_err(to_py_err)?;
        let options = cplsync::IncrementalOptions { solve, cold_fallback, warm_start, ..Default::default() };
        Ok(Incremental { inner: cplsync::Incremental::new(name, options) })
    }

    /// Adds pose ``id`` with an optional guess ``(x, y, theta)``.
    ///
    /// Raises:
    ///     ValueError: the id was added before, or the guess is not finite.
    #[pyo3(signature = (id, guess = None))]
    fn add_pose(&mut self, id: Id, guess: Option<(f64, f64, f64)>) -> PyResult<()> {
        let id = id.0;
        let guess = guess.map(|(x, y, theta)| Pose { x, y, theta });
        self.inner.add_pose(id, guess).map(|_| ()).map_err(to_py_err)
    }

    /// Adds the measurement ``(dx, dy, dtheta)`` of pose ``j`` in the frame of pose ``i`` (both
    /// added before), with a (3, 3) ``information`` matrix (order x, y, theta) or ``kappa`` and
    /// ``tau`` (neither: identity information). Returns the edge's index.
    ///
    /// Raises:
    ///     ValueError: a pose that was not added, a self-loop, non-finite values, information
    ///         that is not symmetric positive definite.
    #[pyo3(signature = (i, j, dx, dy, dtheta, information = None, kappa = None, tau = None))]
    #[allow(clippy::too_many_arguments)]
    fn add_edge(
        &mut self,
        i: Id,
        j: Id,
        dx: f64,
        dy: f64,
        dtheta: f64,
        information: Option<&Bound<'_, PyAny>>,
        kappa: Option<f64>,
        tau: Option<f64>,
    ) -> PyResult<usize> {
        let (i, j) = (i.0, j.0);
        let weights = incremental_weights(information, kappa, tau)?;
        self.inner.add_edge(i, j, dx, dy, dtheta, weights).map_err(to_py_err)
    }

    /// Adds a prior ``(x, y, theta)`` on pose ``id`` (added before) in the world frame, with
    /// weights as for :meth:`add_edge`. From then on the estimate is in the world frame.
    ///
    /// Raises:
    ///     ValueError: the pose was not added; bad values or information.
    #[pyo3(signature = (id, x, y, theta, information = None, kappa = None, tau = None))]
    #[allow(clippy::too_many_arguments)]
    fn add_pose_prior(
        &mut self,
        id: Id,
        x: f64,
        y: f64,
        theta: f64,
        information: Option<&Bound<'_, PyAny>>,
        kappa: Option<f64>,
        tau: Option<f64>,
    ) -> PyResult<usize> {
        let weights = incremental_weights(information, kappa, tau)?;
        self.inner.add_pose_prior(id.0, x, y, theta, weights).map_err(to_py_err)
    }

    /// Adds the observation of landmark ``landmark`` (own id namespace) from pose ``pose``
    /// (added before): its position ``(dx, dy)`` in the pose's frame, ``information`` a (2, 2)
    /// matrix or ``[I11, I12, I22]`` (default identity). Returns the observation's index.
    ///
    /// Raises:
    ///     ValueError: the pose was not added; non-finite values; information not positive
    ///         definite.
    #[pyo3(signature = (pose, landmark, dx, dy, information = None))]
    fn add_observation(&mut self, pose: Id, landmark: Id, dx: f64, dy: f64, information: Option<&Bound<'_, PyAny>>) -> PyResult<usize> {
        let (pose, landmark) = (pose.0, landmark.0);
        let info = upper_2x2(information, "add_observation")?;
        self.inner.add_observation(pose, landmark, dx, dy, info).map_err(to_py_err)
    }

    /// Adds a prior on the position ``(x, y)`` of pose ``id`` (added before) in the world frame
    /// (a GPS fix); ``information`` as for :meth:`add_observation`. From then on the estimate
    /// is in the world frame.
    ///
    /// Raises:
    ///     ValueError: the pose was not added; bad values.
    #[pyo3(signature = (id, x, y, information = None))]
    fn add_position_prior(&mut self, id: Id, x: f64, y: f64, information: Option<&Bound<'_, PyAny>>) -> PyResult<usize> {
        let id = id.0;
        let info = upper_2x2(information, "add_position_prior")?;
        self.inner.add_position_prior(id, x, y, info).map_err(to_py_err)
    }

    /// The last update's landmark positions, a (K, 2) array in the order of
    /// :attr:`landmark_ids` (rows for landmarks added since are NaN).
    #[getter]
    fn landmarks<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let k = self.inner.graph().landmark_count();
        let mut rows: Vec<(f64, f64)> = self.inner.landmarks().to_vec();
        rows.resize(k, (f64::NAN, f64::NAN));
        read_only(landmarks_to_numpy(py, &rows))
    }

    /// The landmark ids in the order they were first observed (uint64).
    #[getter]
    fn landmark_ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        read_only(PyArray1::from_slice(py, self.inner.graph().landmark_ids()))
    }

    /// Solves the graph so far from the current estimate and keeps the answer. Returns a dict:
    /// ``certified``, ``objective``, ``dual_bound``, ``suboptimality_bound``,
    /// ``relative_suboptimality_bound``, ``rank``, ``iterations``, ``n``, ``m``, ``seconds``
    /// (wall clock), ``fallback`` (the cold solve ran), ``cold`` (its answer was kept) and
    /// ``report`` (the full report, as :attr:`Result.report`). While a pose has no estimate
    /// (joined only through landmarks or a prior), the update is a cold solve. The GIL is
    /// released.
    ///
    /// Raises:
    ///     ValueError: the graph cannot be solved (a pose without measurements, disconnected).
    fn update<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let inner = &mut self.inner;
        let update = call(py, || inner.update())?;
        let r = &update.report;
        let out = PyDict::new(py);
        out.set_item("certified", r.certified)?;
        out.set_item("objective", r.objective)?;
        out.set_item("dual_bound", r.dual_bound)?;
        out.set_item("suboptimality_bound", r.suboptimality_bound)?;
        out.set_item("relative_suboptimality_bound", r.relative_suboptimality_bound)?;
        out.set_item("rank", r.rank)?;
        out.set_item("iterations", r.iterations)?;
        out.set_item("n", update.n)?;
        out.set_item("m", update.m)?;
        out.set_item("seconds", update.seconds)?;
        out.set_item("fallback", update.fallback)?;
        out.set_item("cold", update.cold)?;
        out.set_item("report", to_python(py, &to_json(r)?)?)?;
        Ok(out)
    }

    /// The current estimate, an (n, 3) array of (x, y, theta) in the order of :attr:`ids`
    /// (NaN rows: no estimate yet): the last update's optimum, and odometry composed onto it
    /// for poses added since.
    #[getter]
    fn poses<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let nan = Pose { x: f64::NAN, y: f64::NAN, theta: f64::NAN };
        let poses: Vec<Pose> = self.inner.estimate().iter().map(|p| p.unwrap_or(nan)).collect();
        read_only(poses_to_numpy(py, &poses))
    }

    /// The pose ids in the order they were added (uint64).
    #[getter]
    fn ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        read_only(PyArray1::from_slice(py, self.inner.graph().ids()))
    }

    /// The current estimate of pose ``id`` as ``(x, y, theta)``, None if it has none yet.
    ///
    /// Raises:
    ///     KeyError: no pose has this id.
    fn pose(&self, id: Id) -> PyResult<Option<(f64, f64, f64)>> {
        let id = id.0;
        if self.inner.graph().index_of(id).is_none() {
            return Err(PyKeyError::new_err(id));
        }
        Ok(self.inner.pose(id).map(|p| (p.x, p.y, p.theta)))
    }

    /// The graph so far, as a :class:`PoseGraph` (a copy).
    #[getter]
    fn graph(&self) -> PoseGraph {
        PoseGraph { graph: Arc::new(self.inner.graph().clone()), format: None, read_seconds: 0.0 }
    }

    /// Edges added since the last update.
    #[getter]
    fn pending_edges(&self) -> usize {
        self.inner.pending_edges()
    }

    fn __repr__(&self) -> String {
        let g = self.inner.graph();
        format!("Incremental({} poses, {} edges, {} pending)", g.n(), g.m(), self.inner.pending_edges())
    }
}

/// Where [`SolveResult::report`] comes from: the library's report (converted to JSON only when
/// asked for), or the JSON text of an unpickled result (parsed by Python's `json`, which reads
/// back every float exactly).
enum ReportSource {
    Live {
        report: Box<cplsync::Report>,
        /// The graph's name and format, added to the JSON as `input` and `format`.
        input: String,
        format: Option<String>,
    },
    Text(String),
}

impl SolveResult {
    fn new(graph: &Bound<'_, PoseGraph>, solution: cplsync::Solution) -> PyResult<Self> {
        let r = solution.report;
        let g = graph.get();
        let halted = match to_json(&r.halted)? {
            serde_json::Value::String(s) => Some(s),
            _ => None,
        };
        debug_assert_eq!(solution.landmark_ids, g.graph.landmark_ids());
        Ok(SolveResult {
            graph: graph.clone().unbind(),
            poses: solution.poses,
            landmarks: solution.landmarks,
            world_frame: r.world_frame,
            numbers: [
                r.objective,
                r.lower_bound,
                r.dual_bound,
                r.suboptimality_bound,
                r.relative_suboptimality_bound,
                r.lambda_min,
                r.lambda_min_lower_bound,
                r.eta,
                r.chi2,
            ],
            certified: r.certified,
            rank: r.rank,
            iterations: r.iterations,
            halted,
            chi2_gap: r.chi2_gap.clone(),
            robust: r.robust.as_ref().map(|x| (x.inlier.clone(), x.weights.clone())),
            report: ReportSource::Live {
                report: Box::new(r),
                input: g.graph.name().to_string(),
                format: g.format.map(|f| f.to_string()),
            },
            covariances: OnceLock::new(),
        })
    }

    /// An unpickled result, reading the report's certificate, rank, iterations, halt,
    /// chi-square gap and world frame.
    fn from_text(
        py: Python<'_>,
        graph: Py<PoseGraph>,
        poses: Vec<Pose>,
        landmarks: Vec<(f64, f64)>,
        numbers: [f64; NUMBERS.len()],
        text: String,
    ) -> PyResult<Self> {
        let report = json_loads(py, &text)?;
        let report = report
            .cast::<PyDict>()
            .map_err(|_| value_error("the report is not a dict"))?;
        let item = |key: &str| {
            report
                .get_item(key)?
                .ok_or_else(|| value_error(format!("no {key} in the report")))
        };
        let chi2_gap = item("chi2_gap")?;
        let chi2_gap = if chi2_gap.is_none() {
            None
        } else {
            let gap = chi2_gap
                .cast::<PyDict>()
                .map_err(|_| value_error("the report's chi2_gap is not a dict"))?;
            Some(chi2_gap_from_dict(gap)?)
        };
        // Reports written before robust solves existed have no `robust`: None.
        let robust = match report.get_item("robust")? {
            Some(r) if !r.is_none() => {
                let r = r.cast::<PyDict>().map_err(|_| value_error("the report's robust is not a dict"))?;
                let field = |key: &str| r.get_item(key)?.ok_or_else(|| value_error(format!("no robust.{key} in the report")));
                Some((field("inlier")?.extract()?, field("weights")?.extract()?))
            }
            _ => None,
        };
        Ok(SolveResult {
            robust,
            world_frame: item("world_frame")?.extract()?,
            landmarks,
            certified: item("certified")?.extract()?,
            rank: item("rank")?.extract()?,
            iterations: item("iterations")?.extract()?,
            halted: item("halted")?.extract()?,
            chi2_gap,
            graph,
            poses,
            numbers,
            report: ReportSource::Text(text),
            covariances: OnceLock::new(),
        })
    }

    /// The report as JSON text, with `input` and `format`.
    fn report_text(&self) -> PyResult<String> {
        match &self.report {
            ReportSource::Live {
                report,
                input,
                format,
            } => {
                let mut value = to_json(report)?;
                if let Some(map) = value.as_object_mut() {
                    map.insert("input".into(), input.clone().into());
                    map.insert("format".into(), format.clone().into());
                }
                json_text(&value)
            }
            ReportSource::Text(text) => Ok(text.clone()),
        }
    }

    fn number(&self, name: &str) -> f64 {
        let k = NUMBERS
            .iter()
            .position(|&n| n == name)
            .expect("a name of NUMBERS");
        self.numbers[k]
    }
}

#[pymethods]
impl SolveResult {
    /// The returned poses, an (n, 3) float64 array of (x, y, theta) in the order of
    /// :attr:`ids` (= ``graph.ids``): a new read-only array on each access (``.copy()`` it to
    /// modify). The gauge: the graph's fixed pose (else its first pose) sits at its initial
    /// estimate, or at the identity when it has none.
    #[getter]
    fn poses<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        read_only(poses_to_numpy(py, &self.poses))
    }

    /// The pose ids (read-only uint64 array), aligned with the rows of :attr:`poses`.
    #[getter]
    fn ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        read_only(PyArray1::from_slice(py, self.graph.get().graph.ids()))
    }

    /// The returned landmark positions, a (K, 2) float64 array of (x, y) in the order of
    /// :attr:`landmark_ids` (= ``graph.landmark_ids``), in the frame of :attr:`poses` (the
    /// world frame when :attr:`world_frame`); (0, 2) for a pose graph. A new read-only array on
    /// each access.
    #[getter]
    fn landmarks<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        read_only(landmarks_to_numpy(py, &self.landmarks))
    }

    /// The landmark ids (read-only uint64 array), aligned with the rows of :attr:`landmarks`.
    #[getter]
    fn landmark_ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        read_only(PyArray1::from_slice(
            py,
            self.graph.get().graph.landmark_ids(),
        ))
    }

    /// The returned position ``(x, y)`` of the landmark with id ``id``.
    ///
    /// Raises:
    ///     KeyError: no landmark has this id.
    fn landmark(&self, id: Id) -> PyResult<(f64, f64)> {
        let id = id.0;
        match self.graph.get().graph.landmark_index_of(id) {
            Some(k) => Ok(self.landmarks[k]),
            None => Err(PyKeyError::new_err(id)),
        }
    }

    /// Whether :attr:`poses` and :attr:`landmarks` are in the world frame: the graph has priors
    /// (``graph.has_priors``), which fix the gauge. Otherwise they are in the gauge of the
    /// graph's fixed (else first) pose. The same as ``report["world_frame"]``.
    #[getter]
    fn world_frame(&self) -> bool {
        self.world_frame
    }

    /// For ``solve(..., robust="tls")``: per edge (in the graph's edge order), whether it was
    /// accepted, i.e. used in the final least-squares problem that ``certified`` is about
    /// (read-only bool array); None for least-squares solves.
    #[getter]
    fn inliers<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<bool>>> {
        self.robust.as_ref().map(|(inlier, _)| read_only(PyArray1::from_slice(py, inlier)))
    }

    /// For ``solve(..., robust="tls")``: per edge, the final GNC weight in [0, 1] (1 for known
    /// inliers; read-only float64 array); None for least-squares solves. The rest of the robust
    /// report (threshold, GNC trace, TLS objective) is ``report["robust"]``.
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.robust.as_ref().map(|(_, w)| read_only(PyArray1::from_slice(py, w)))
    }

    /// The :class:`PoseGraph` that was solved.
    #[getter]
    fn graph(&self, py: Python<'_>) -> Py<PoseGraph> {
        self.graph.clone_ref(py)
    }

    /// Objective f of the returned poses (for ``objective="chi2"``: the minorant's objective at
    /// its own certified optimum, before the refinement on the chi-square; read :attr:`chi2`
    /// and :attr:`chi2_gap` then).
    #[getter]
    fn objective(&self) -> f64 {
        self.number("objective")
    }

    /// f_SDP = tr(Q Y Y^H) of the final staircase iterate: a lower bound on the optimum once
    /// certified.
    #[getter]
    fn lower_bound(&self) -> f64 {
        self.number("lower_bound")
    }

    /// max(tr(Lambda) + n min(lambda_min_lower_bound, 0), 0): a lower bound on the optimum that
    /// holds whether or not the solution is certified (f* >= 0 since f is a sum of squares).
    #[getter]
    fn dual_bound(&self) -> f64 {
        self.number("dual_bound")
    }

    /// ``objective - dual_bound``, an upper bound on ``f(poses) - f*``.
    #[getter]
    fn suboptimality_bound(&self) -> f64 {
        self.number("suboptimality_bound")
    }

    /// ``suboptimality_bound / objective`` (meaningless when the objective is at round-off
    /// level, ``report["round_off_level"]``: read ``suboptimality_bound`` then).
    #[getter]
    fn relative_suboptimality_bound(&self) -> f64 {
        self.number("relative_suboptimality_bound")
    }

    /// Estimate of lambda_min(S), S = Q - Lambda.
    #[getter]
    fn lambda_min(&self) -> f64 {
        self.number("lambda_min")
    }

    /// Proven lower bound on lambda_min(S) (from a successful Cholesky factorization).
    #[getter]
    fn lambda_min_lower_bound(&self) -> f64 {
        self.number("lambda_min_lower_bound")
    }

    /// The certificate tolerance eta = max(tolerance * f / n, 1e-13 * scale).
    #[getter]
    fn eta(&self) -> f64 {
        self.number("eta")
    }

    /// g2o's chi-square of the returned poses, ``sum_e e^T I_e e`` with the file's full
    /// information matrices and g2o's ``EdgeSE2`` error ``e = t2v(Z^-1 X_i^-1 X_j)`` (the angle
    /// residual wrapped to (-pi, pi]; no factor 1/2), for every solve: the number to compare
    /// with g2o, GTSAM (twice its ``error``, up to the SE(2) logarithm's translation part) or
    /// Ceres. The same as ``report["chi2"]``.
    #[getter]
    fn chi2(&self) -> f64 {
        self.number("chi2")
    }

    /// For ``solve(..., objective="chi2")``: the certified lower bound on the minimum of the
    /// chi-square and the gap of the returned poses, a :class:`Chi2Gap`
    /// (``chi2_gap.chi2 == chi2``); None for the default ``objective="isotropic"``. The same
    /// numbers as ``report["chi2_gap"]``.
    #[getter]
    fn chi2_gap(&self) -> Option<Chi2Gap> {
        self.chi2_gap.clone().map(|gap| Chi2Gap { gap })
    }

    /// True iff S >= -eta I was proven and the rounded poses attain the relaxation's value: the
    /// poses are then globally optimal within ``suboptimality_bound``.
    #[getter]
    fn certified(&self) -> bool {
        self.certified
    }

    /// Why the solve stopped early: ``"time_limit"`` when ``time_limit`` ran out (the poses are
    /// then the best so far and not certified), else None. The same as ``report["halted"]``.
    #[getter]
    fn halted(&self) -> Option<&str> {
        self.halted.as_deref()
    }

    /// Final rank of the Riemannian staircase.
    #[getter]
    fn rank(&self) -> usize {
        self.rank
    }

    /// Trust-region iterations over all staircase levels.
    #[getter]
    fn iterations(&self) -> usize {
        self.iterations
    }

    /// Seconds per phase: a dict with keys ``read`` (reading the file, for graphs from
    /// :func:`cplsync.read`; else 0), ``build``, ``init``, ``optimize``, ``verify``, ``round`` and
    /// ``total`` (including ``read``).
    #[getter]
    fn timings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        match &self.report {
            ReportSource::Live { report, .. } => to_python(py, &to_json(&report.timings)?),
            ReportSource::Text(text) => json_loads(py, text)?.get_item("timings"),
        }
    }

    /// The full report as a dict, with the keys of the CLI's ``--report`` JSON: bounds,
    /// certificate, ``halted``, ``threads`` (the thread count used), ``timings``, ``levels``
    /// (one per staircase rank, with per-iteration traces), ``objective_model`` (the objective
    /// certified), ``chi2`` and ``chi2_gap`` (None, or the fields of :class:`Chi2Gap` with
    /// ``lower_bounds`` as ``[rule, bound]`` lists), the counts ``n``, ``m``, ``landmarks``,
    /// ``observations`` and ``priors``, ``world_frame`` (:attr:`world_frame`), plus ``input``
    /// (the graph's name) and ``format`` (``"g2o"``/``"TORO"``, or None). Non-finite numbers
    /// are None.
    #[getter]
    fn report<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_loads(py, &self.report_text()?)
    }

    /// The marginal covariances of the returned poses and landmarks (:class:`Covariances`),
    /// computed on the first call (one sparse factorization and selected inversion; the GIL
    /// is released) and kept.
    ///
    /// They are those of the model that is solved and certified (README, *Covariances*): the
    /// inverse of $\tfrac12\nabla^2 f$ at the returned poses, in each pose's body frame
    /// (g2o's and GTSAM's coordinates), relative to the gauge pose (or absolute in the world
    /// frame of a graph with priors). For a robust solve, of the least-squares problem on the
    /// accepted edges.
    ///
    /// Raises:
    ///     ValueError: the result of ``objective="chi2"`` (not the model's optimum).
    ///     RuntimeError: the information matrix is not positive definite at the poses.
    fn covariances(&self, py: Python<'_>) -> PyResult<Py<Covariances>> {
        if let Some(c) = self.covariances.get() {
            return Ok(c.clone_ref(py));
        }
        if self.chi2_gap.is_some() {
            return Err(PyValueError::new_err(
                "covariances are those of the papers' model f, whose optimum objective=\"chi2\" does not return",
            ));
        }
        let graph = &self.graph.get().graph;
        let (poses, landmarks) = (&self.poses, &self.landmarks);
        let inlier = self.robust.as_ref().map(|(inlier, _)| inlier.as_slice());
        let cov = call(py, || match inlier {
            Some(inlier) => cplsync::covariances(&graph.with_edges(inlier)?, poses, landmarks),
            None => cplsync::covariances(graph, poses, landmarks),
        })?;
        let object = Py::new(py, Covariances::new(cov, self.poses.clone()))?;
        Ok(self.covariances.get_or_init(|| object).clone_ref(py))
    }

    /// The marginal covariance of pose ``id``, a (3, 3) array over ``(x, y, theta)``:
    /// ``frame="body"`` (default) in the pose's own frame, ``"world"`` with the position part
    /// rotated into the world frame. Shorthand for ``covariances().pose(id, frame)``.
    ///
    /// Raises:
    ///     KeyError: no pose has this id.
    ///     ValueError: an unknown frame, or as :meth:`covariances`.
    #[pyo3(signature = (id, frame = "body"))]
    fn covariance<'py>(&self, py: Python<'py>, id: Id, frame: &str) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let c = self.covariances(py)?;
        let c = c.bind(py).get();
        c.pose(py, id, frame)
    }

    /// Writes the optimized poses as g2o, exactly like the CLI's ``-o``: ``VERTEX_SE2`` lines with
    /// the original ids at full double precision, ``VERTEX_XY`` lines with the optimized
    /// landmark positions, ``FIX`` if any, then the graph's edges, landmark observations and
    /// priors (as :meth:`PoseGraph.write`). The file is replaced atomically.
    ///
    /// Raises:
    ///     OSError: the file cannot be written.
    fn write(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        write_graph(
            py,
            &self.graph.get().graph,
            &self.poses,
            Some(&self.landmarks),
            path,
        )
    }

    /// Writes the returned poses as a trajectory for evaluation tools (evo and others), exactly
    /// like the CLI's ``cplsync export`` (the library's ``cplsync::io::trajectory``): one line
    /// per pose in increasing id order, every number round-trip exact, the planar pose lifted
    /// to 3D with ``z = 0`` and the rotation by theta about z.
    ///
    /// * ``"tum"``: ``t x y z qx qy qz qw`` with ``z = qx = qy = 0``, ``qz = sin(theta/2)``,
    ///   ``qw = cos(theta/2)`` (sign chosen so that ``qw >= 0``); ``t`` is the pose's timestamp,
    ///   else its id (written as an integer).
    /// * ``"kitti"``: the 3x4 row-major ``[R | t]``, no time column (timestamps are an error).
    /// * ``"csv"``: header ``id,timestamp,x,y,theta``; the timestamp field is empty without
    ///   timestamps.
    ///
    /// Landmarks are not written (a trajectory has poses only). The file is replaced
    /// atomically: on any error nothing is written and an existing file is left untouched.
    ///
    /// Args:
    ///     path: output file (str or os.PathLike).
    ///     format: ``"tum"`` (default), ``"kitti"`` or ``"csv"`` (ASCII case ignored).
    ///     timestamps: the poses' times in seconds: None; a path to a timestamps file (``id
    ///         time`` per line, ``#`` comments allowed, as ``export --timestamps``); or a dict
    ///         (any mapping) pose id -> seconds. Every pose needs one; extra ids are fine.
    ///
    /// Raises:
    ///     ValueError: an unknown format, timestamps with ``"kitti"``, a pose without a timestamp
    ///         (the message names the first such id and the file, or ``timestamps`` for a dict),
    ///         a malformed timestamps file (``FILE:LINE: ...``), a dict key that is not a
    ///         non-negative integer or a value that is not a finite number, or a timestamps file
    ///         that is the output file.
    ///     OSError: the timestamps file cannot be read or the output cannot be written.
    #[pyo3(signature = (path, format="tum", timestamps=None))]
    fn to_trajectory(
        &self,
        py: Python<'_>,
        path: PathBuf,
        format: &str,
        timestamps: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let format = TrajectoryFormat::parse(format).map_err(to_py_err)?;
        let timestamps = timestamps.filter(|t| !t.is_none());
        if format == TrajectoryFormat::Kitti && timestamps.is_some() {
            return Err(value_error(
                "timestamps with format=\"kitti\": the KITTI format has no time column (use \
                 format=\"tum\" or \"csv\" to keep the times)",
            ));
        }
        let ids = self.graph.get().graph.ids();
        let poses: Vec<(u64, Pose)> = ids
            .iter()
            .copied()
            .zip(self.poses.iter().copied())
            .collect();
        let times = match timestamps {
            Some(t) => {
                let (times, source) = given_timestamps(py, t, &path)?;
                trajectory::check_timestamps(&poses, &times, &source).map_err(to_py_err)?;
                Some(times)
            }
            None => None,
        };
        call(py, || {
            cplsync::io::write_atomic(&path, |w| {
                trajectory::write_trajectory(&poses, times.as_ref(), format, w)
            })
        })
    }

    /// Writes the returned poses as a TUM trajectory: ``to_trajectory(path, "tum",
    /// timestamps)`` (see :meth:`to_trajectory`). evo reads it with
    /// ``evo.tools.file_interface.read_tum_trajectory_file``.
    ///
    /// Raises:
    ///     ValueError, OSError: as :meth:`to_trajectory`.
    #[pyo3(signature = (path, timestamps=None))]
    fn to_tum(
        &self,
        py: Python<'_>,
        path: PathBuf,
        timestamps: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        self.to_trajectory(py, path, "tum", timestamps)
    }

    /// The returned poses as a ``gtsam.Values`` of ``gtsam.Pose2`` keyed by the pose ids (and
    /// ``gtsam.Point2`` for the landmarks, keyed by the landmark ids, with ``landmarks=True``):
    /// see :func:`cplsync.gtsam.to_gtsam_values`. Needs the ``gtsam`` package.
    ///
    /// Raises:
    ///     ImportError: gtsam is not installed.
    ///     ValueError: with ``landmarks=True``, a landmark id that is also a pose id.
    #[pyo3(signature = (landmarks=true))]
    fn to_gtsam_values<'py>(
        slf: &Bound<'py, Self>,
        landmarks: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let py = slf.py();
        let kwargs = PyDict::new(py);
        kwargs.set_item("landmarks", landmarks)?;
        py.import(intern!(py, "cplsync.gtsam"))?
            .getattr(intern!(py, "to_gtsam_values"))?
            .call((slf,), Some(&kwargs))
    }

    /// Pickling: ``_result_from_state(state)`` with the graph, the poses, the report as JSON and
    /// the numbers of the getters (exact, non-finite ones included).
    fn __reduce__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyDict>,))> {
        let state = PyDict::new(py);
        state.set_item("version", STATE_VERSION)?;
        state.set_item("graph", self.graph.clone_ref(py))?;
        state.set_item("poses", poses_to_numpy(py, &self.poses))?;
        state.set_item("landmarks", landmarks_to_numpy(py, &self.landmarks))?;
        let numbers = PyDict::new(py);
        for (name, value) in NUMBERS.iter().zip(self.numbers) {
            numbers.set_item(name, value)?;
        }
        state.set_item("numbers", numbers)?;
        state.set_item("report", self.report_text()?)?;
        Ok((reconstructor(py, "_result_from_state")?, (state,)))
    }

    fn __repr__(&self) -> String {
        let g = &self.graph.get().graph;
        let chi2_gap = match &self.chi2_gap {
            Some(gap) => format!(", chi2_gap={:.3e}", gap.gap),
            None => String::new(),
        };
        let mut landmarks = String::new();
        if !self.landmarks.is_empty() {
            landmarks += &format!(", landmarks={}", self.landmarks.len());
        }
        if self.world_frame {
            landmarks += ", world_frame=True";
        }
        format!(
            "Result(n={}, m={}{landmarks}, objective={:.10}, lower_bound={:.10}, \
             suboptimality_bound={:.3e}, certified={}, rank={}, chi2={:.10}{chi2_gap})",
            g.n(),
            g.m(),
            self.number("objective"),
            self.number("lower_bound"),
            self.number("suboptimality_bound"),
            if self.certified { "True" } else { "False" },
            self.rank,
            self.number("chi2"),
        )
    }
}

/// Version of the pickle states of [`PoseGraph`], [`SolveResult`] and [`Chi2Gap`]: bump it when
/// their content changes, so that an old pickle is rejected with a message instead of misread
/// (2: the numbers of a Result gained `chi2`, its report `chi2` and `chi2_gap`; 3: landmarks,
/// observations and priors in a PoseGraph, landmark positions in a Result).
const STATE_VERSION: u32 = 3;

/// The module function that pickles call to rebuild an object (by reference: pickle stores
/// its module and name, so it must be the very object of the module).
fn reconstructor<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import(intern!(py, "cplsync._cplsync"))?.getattr(name)
}

/// The item `key` of the pickle state of `what`; ValueError if the state is not one this
/// version wrote.
fn state_item<'py>(
    state: &Bound<'py, PyDict>,
    key: &str,
    what: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let version: Option<u32> = match state.get_item("version")? {
        Some(v) => v.extract().ok(),
        None => None,
    };
    if version != Some(STATE_VERSION) {
        return Err(value_error(format!(
            "cannot unpickle this {what}: it was pickled by a version of cplsync with another \
             format (state version {version:?}, this version reads {STATE_VERSION})"
        )));
    }
    state.get_item(key)?.ok_or_else(|| {
        value_error(format!(
            "cannot unpickle this {what}: its state has no {key:?}"
        ))
    })
}

/// Rebuilds a pickled :class:`Result` (the target of ``Result.__reduce__``).
#[pyfunction]
fn _result_from_state(state: &Bound<'_, PyDict>) -> PyResult<SolveResult> {
    let what = "Result";
    let graph = state_item(state, "graph", what)?
        .cast_into::<PoseGraph>()
        .map_err(|_| value_error("cannot unpickle this Result: its graph is not a PoseGraph"))?;
    let n = graph.get().graph.n();
    let poses = pose_array(&state_item(state, "poses", what)?, "poses", n)?;
    let k = graph.get().graph.landmark_count();
    let landmarks = float_array(&state_item(state, "landmarks", what)?, "landmarks")?;
    if landmarks.shape != [k, 2] {
        return Err(value_error(format!(
            "cannot unpickle this Result: its landmarks have shape {:?}, not ({k}, 2)",
            landmarks.shape
        )));
    }
    let landmarks: Vec<(f64, f64)> = landmarks
        .data
        .chunks_exact(2)
        .map(|r| (r[0], r[1]))
        .collect();
    let numbers_item = state_item(state, "numbers", what)?;
    let numbers_dict = numbers_item
        .cast::<PyDict>()
        .map_err(|_| value_error("cannot unpickle this Result: its numbers are not a dict"))?;
    let mut numbers = [0.0; NUMBERS.len()];
    for (value, name) in numbers.iter_mut().zip(NUMBERS) {
        *value = numbers_dict
            .get_item(name)?
            .ok_or_else(|| value_error(format!("cannot unpickle this Result: no number {name:?}")))?
            .extract()?;
    }
    let text: String = state_item(state, "report", what)?.extract()?;
    let py = state.py();
    SolveResult::from_text(py, graph.unbind(), poses, landmarks, numbers, text).map_err(|e| {
        value_error(format!(
            "cannot unpickle this Result: its report: {}",
            e.value(py)
        ))
    })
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
/// The GIL is released while solving, so other Python threads keep running. Called from the
/// main thread, Ctrl-C (any signal handler that raises) interrupts it at the library's next
/// check (every iteration, inner CG step and factorization; see the package README for the
/// latency on large graphs), raising KeyboardInterrupt (the handler's exception).
///
/// Args:
///     graph: the PoseGraph. With landmarks (CPL-SLAM), the poses and the landmark positions
///         are solved for together (:attr:`Result.landmarks`); with priors, in the world frame
///         (:attr:`Result.world_frame`).
///     objective: what is minimized. ``"isotropic"`` (the default): the papers' isotropic
///         model (the objective of ``data/REFERENCE.tsv``), solved to a certified global
///         optimum. ``"chi2"``: the file's own chi-square with the full information matrices
///         (:attr:`Result.chi2`): the certified optimum of an isotropic minorant of it (weights
///         with ``I_e >= diag(a_e, a_e, b_e)``, so that chi2 >= the minorant everywhere),
///         refined by Levenberg-Marquardt on the chi-square; :attr:`Result.chi2_gap` then holds
///         a certified lower bound on the chi-square's minimum and the gap of the returned
///         poses. When some information matrix couples the angle with the translation, a
///         second minorant adapted to the refined poses is solved and the larger bound kept.
///         The other options apply to the minorants' solves. Graphs with landmarks or priors
///         support ``"isotropic"`` only (ValueError).
///     rank: first rank of the staircase (>= 1).
///     max_rank: highest rank tried before giving up on a certificate (>= rank).
///     tolerance: relative certificate tolerance (eta = max(tolerance * f / n, floor)); the
///         relative suboptimality bound of a certified solution is about this.
///     gradient_tolerance: relative gradient tolerance of each trust-region solve: stop when
///         |grad F(Y)| <= gradient_tolerance * F(Y) / sqrt(n) (positive).
///     threads: threads for the sparse factorizations and solves: a positive int, or None for
///         all cores. More than the machine's cores are clamped to them, with a RuntimeWarning;
///         ``report["threads"]`` says how many were used. Results agree across thread counts up
///         to round-off and are bitwise reproducible for a fixed count.
///     verbose: after solving, print the summary of the CLI's ``-v`` to ``sys.stderr``: one line
///         per staircase level and per trust-region iteration, then bounds, certificate and
///         timings.
///     relaxation: ``"complex"`` (CPL-Sync's complex SDP, the default) or ``"matrix"`` (SE-Sync's
///         real SDP on St(2, r)^n: the same problem, a looser relaxation; a baseline).
///     preconditioner: how a first level of rank 1 preconditions its inner CG: ``"tangent"``
///         (tangent coordinates, factored at the chordal rotations), ``"complex"``
///         ((Q + delta I)^-1, as at higher ranks) or ``"auto"`` (the default: tangent from 4000
///         poses). The report's ``tangent_preconditioner`` says which was used.
///     ordering: fill-reducing ordering of the sparse factorizations: ``"auto"`` (the default:
///         METIS nested dissection from 50 000 poses, AMD below), ``"amd"`` or ``"nd"`` (nested
///         dissection). The same as the CLI's ``--ordering``.
///     robust: None (the default) or ``"none"``: least squares; ``"tls"``: truncated least
///         squares against wrong loop closures, by graduated non-convexity with every weighted
///         step a certified solve (the certificate is of least squares on the accepted edges;
///         :attr:`Result.inliers`, :attr:`Result.weights`, ``report["robust"]``). Not for
///         graphs with landmarks or priors (ValueError).
///     inlier_threshold: with ``robust="tls"``, the threshold on each edge's whitened residual
///         r^2 (chi-square units, 3 dof); default the chi-square(3) quantile of 0.99 (11.345).
///     inlier_probability: with ``robust="tls"``, the threshold as a probability instead.
///     known_inliers: with ``robust="tls"``, the edges never rejected: ``"odometry"`` (the
///         default: edges between consecutive ids), ``"none"``, or a sequence of edge indices.
///     calibrate: with ``robust="tls"``, also run a strict GNC start at the threshold scaled to
///         the noise of the accepted loop closures and keep the answer of lower TLS objective
///         at the given threshold (default True).
///     weight_floor: with ``robust="tls"``, edges whose GNC weight is at most this leave each
///         weighted step's problem (default 1e-9). Larger (1e-3) is faster on graphs with many
///         loop closures and can lose long loops' inliers (the README's measurements).
///     latch_climbing: with ``robust="tls"``, after a GNC step climbed the staircase and still
///         was not certified, the rest of its pass stays at rank 1 (default False; about twice
///         as fast on M3500 with many outliers, and it can end in a wrong map: the README's
///         measurements).
///     time_limit: wall-clock budget in seconds (>= 0), or None (the default) for none. When it
///         runs out, the solve stops and returns the best poses so far, uncertified, with
///         :attr:`Result.halted` ``== "time_limit"`` (the only lower bound is then f* >= 0,
///         unless an earlier staircase level proved more).
///
/// Returns:
///     Result. A solve that ends without a certificate still returns (``certified`` is False
///     and ``suboptimality_bound`` says how far from optimal the poses can be).
///
/// Raises:
///     ValueError: invalid options (an ``objective`` other than ``"isotropic"`` or ``"chi2"``,
///         ``objective="chi2"`` or ``robust="tls"`` for a graph with landmarks or priors, ...).
///     RuntimeError: a numerical failure.
///     KeyboardInterrupt: Ctrl-C while solving (or whatever a signal handler raised).
#[pyfunction]
#[pyo3(signature = (graph, *, objective="isotropic", robust=None, inlier_threshold=None, inlier_probability=None, known_inliers=None, calibrate=true, weight_floor=None, latch_climbing=false, rank=1, max_rank=10, tolerance=1e-7, gradient_tolerance=1e-7, threads=None, verbose=false, relaxation="complex", preconditioner="auto", ordering="auto", time_limit=None))]
#[allow(clippy::too_many_arguments)]
fn solve(
    py: Python<'_>,
    graph: &Bound<'_, PoseGraph>,
    objective: &str,
    robust: Option<&str>,
    inlier_threshold: Option<f64>,
    inlier_probability: Option<f64>,
    known_inliers: Option<&Bound<'_, PyAny>>,
    calibrate: bool,
    weight_floor: Option<f64>,
    latch_climbing: bool,
    rank: i64,
    max_rank: i64,
    tolerance: f64,
    gradient_tolerance: f64,
    threads: Option<i64>,
    verbose: bool,
    relaxation: &str,
    preconditioner: &str,
    ordering: &str,
    time_limit: Option<f64>,
) -> PyResult<SolveResult> {
    let g = graph.get();
    let objective = parse_objective(objective)?;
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
    let ordering = match ordering {
        "auto" => OrderingChoice::Auto,
        "amd" => OrderingChoice::Amd,
        "nd" => OrderingChoice::NestedDissection,
        other => {
            return Err(PyValueError::new_err(format!(
                "ordering must be \"auto\", \"amd\" or \"nd\" (got {other:?})"
            )))
        }
    };
    let threads = threads.map(|t| positive(t, "threads")).transpose()?;
    let robust = robust_options(&g.graph, robust, inlier_threshold, inlier_probability, known_inliers, calibrate, weight_floor, latch_climbing)?;
    let options = Options {
        objective,
        robust,
        relaxation,
        rank1_preconditioner,
        ordering,
        initial_rank: positive(rank, "rank")?,
        max_rank: positive(max_rank, "max_rank")?,
        eta_relative: tolerance,
        gradient_tolerance,
        threads,
        time_limit,
        ..Options::default()
    };
    // Reject bad options before warning about the thread count.
    options.check().map_err(to_py_err)?;
    warn_threads(py, threads)?;
    let shared = Arc::clone(&g.graph);
    let mut solution =
        call_interruptible(py, options, move |options| cplsync::solve(&shared, options))?;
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
    SolveResult::new(graph, solution)
}

/// The robust options of `solve(robust=..., inlier_threshold=..., inlier_probability=...,
/// known_inliers=..., calibrate=...)`.
fn robust_options(
    graph: &cplsync::PoseGraph,
    robust: Option<&str>,
    threshold: Option<f64>,
    probability: Option<f64>,
    known: Option<&Bound<'_, PyAny>>,
    calibrate: bool,
    weight_floor: Option<f64>,
    latch_climbing: bool,
) -> PyResult<cplsync::Robust> {
    match robust {
        None | Some("none") => {
            if threshold.is_some() || probability.is_some() || known.is_some() || !calibrate || weight_floor.is_some() || latch_climbing {
                return Err(PyValueError::new_err(
                    "inlier_threshold, inlier_probability, known_inliers, calibrate, weight_floor and latch_climbing need robust=\"tls\"",
                ));
            }
            return Ok(cplsync::Robust::None);
        }
        Some("tls") => {}
        Some(other) => return Err(PyValueError::new_err(format!("robust must be None, \"none\" or \"tls\" (got {other:?})"))),
    }
    let threshold = match (threshold, probability) {
        (Some(_), Some(_)) => return Err(PyValueError::new_err("give inlier_threshold or inlier_probability, not both")),
        (Some(t), None) => t,
        (None, Some(p)) => cplsync::robust::residual::chi2_3_quantile(p)
            .ok_or_else(|| PyValueError::new_err(format!("inlier_probability must be strictly between 0 and 1 (got {p})")))?,
        (None, None) => cplsync::robust::residual::default_threshold(),
    };
    let known_inliers = match known {
        None => cplsync::KnownInliers::Odometry,
        Some(k) => match k.extract::<String>() {
            Ok(name) if name == "odometry" => cplsync::KnownInliers::Odometry,
            Ok(name) if name == "none" => cplsync::KnownInliers::None,
            Ok(name) => {
                return Err(PyValueError::new_err(format!(
                    "known_inliers must be \"odometry\", \"none\" or a sequence of edge indices (got {name:?})"
                )))
            }
            Err(_) => {
                let list: Vec<i64> = k.extract().map_err(|_| {
                    PyValueError::new_err("known_inliers must be \"odometry\", \"none\" or a sequence of edge indices")
                })?;
                let mut edges = Vec::with_capacity(list.len());
                for k in list {
                    match usize::try_from(k) {
                        Ok(k) if k < graph.m() => edges.push(k),
                        _ => {
                            return Err(PyValueError::new_err(format!(
                                "known_inliers: edge index {k} out of range (the graph has {} edges)",
                                graph.m()
                            )))
                        }
                    }
                }
                cplsync::KnownInliers::Edges(edges)
            }
        },
    };
    let defaults = cplsync::TlsOptions::default();
    let weight_floor = weight_floor.unwrap_or(defaults.weight_floor);
    let tls = cplsync::TlsOptions { threshold, known_inliers, calibrate, weight_floor, latch_climbing, ..defaults };
    tls.check(graph).map_err(to_py_err)?;
    Ok(cplsync::Robust::Tls(tls))
}

/// The objective named by `solve(objective=...)`.
fn parse_objective(objective: &str) -> PyResult<Objective> {
    match objective {
        "isotropic" => Ok(Objective::Isotropic),
        "chi2" => Ok(Objective::Chi2),
        other => Err(PyValueError::new_err(format!(
            "objective must be \"isotropic\" or \"chi2\" (got {other:?})"
        ))),
    }
}

/// A `RuntimeWarning` when `threads` asks for more threads than the machine has cores.
fn warn_threads(py: Python<'_>, threads: Option<usize>) -> PyResult<()> {
    if let Some(requested) = threads {
        let used = effective_threads(Some(requested));
        if used < requested {
            let message = format!(
                "threads={requested} exceeds the {used} cores of this machine: using {used} \
                 (more threads than cores only add contention)"
            );
            let category = py.get_type::<PyRuntimeWarning>();
            PyErr::warn(py, &category, &CString::new(message)?, 1)?;
        }
    }
    Ok(())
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
/// For a graph with landmarks the certificate is of the poses and the landmark positions
/// together: given ones (``landmarks``), or by default the best ones for the poses (each the
/// weighted mean of where its observations place it). For a graph with priors the poses are in
/// the world frame.
///
/// Args:
///     graph: the PoseGraph.
///     poses: the poses, one of
///         - an (n, 3) array of (x, y, theta) in the order of ``graph.ids`` (``ids`` None);
///         - an (n, 3) array with ``ids``, a one-dimensional array naming each row's pose id,
///           in any order;
///         - a dict (any mapping) pose id -> (x, y, theta) (``ids`` None).
///         Every pose of the graph is needed, each once.
///     ids: the pose id of each row of ``poses``, or None.
///     landmarks: the landmark positions, a (K, 2) array of (x, y) in the order of
///         ``graph.landmark_ids`` or a dict landmark id -> (x, y) with every landmark; None (the
///         default): the best positions for the poses.
///     tolerance: relative certificate tolerance, as in :func:`cplsync.solve`.
///
/// Returns:
///     Certificate.
///
/// Raises:
///     ValueError: ``poses`` (or ``landmarks``) of the wrong shape or not finite, an id that is
///         not in the graph or that appears twice (the message names it), a pose (or landmark)
///         of the graph missing, ``ids`` with a dict, or an invalid tolerance.
///     RuntimeError: a numerical failure.
#[pyfunction]
#[pyo3(signature = (graph, poses, ids=None, *, landmarks=None, tolerance=1e-7))]
fn certify(
    py: Python<'_>,
    graph: &Bound<'_, PoseGraph>,
    poses: &Bound<'_, PyAny>,
    ids: Option<&Bound<'_, PyAny>>,
    landmarks: Option<&Bound<'_, PyAny>>,
    tolerance: f64,
) -> PyResult<Certificate> {
    let g = graph.get();
    let poses = given_poses(&g.graph, poses, ids)?;
    let landmarks = landmarks
        .map(|l| given_landmarks(&g.graph, l, "landmarks"))
        .transpose()?;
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
    let report = call(py, || {
        cplsync::certify_with_landmarks(&shared, &poses, landmarks.as_deref(), &options)
    })?;
    Ok(Certificate { report })
}

/// The poses of `certify`, by internal index: an (n, 3) array in the graph's order, an array
/// with an `ids` array, or a mapping id -> (x, y, theta).
fn given_poses(
    graph: &cplsync::PoseGraph,
    poses: &Bound<'_, PyAny>,
    ids: Option<&Bound<'_, PyAny>>,
) -> PyResult<Vec<Pose>> {
    let n = graph.n();
    let mut slots: Vec<Option<Pose>> = vec![None; n];
    let mut place = |id: u64, row: &[f64], what: &str| -> PyResult<()> {
        let k = graph
            .index_of(id)
            .ok_or_else(|| value_error(format!("{what}: pose id {id} is not in the graph")))?;
        if slots[k].is_some() {
            return Err(value_error(format!(
                "{what}: pose id {id} appears more than once"
            )));
        }
        slots[k] = Some(Pose {
            x: row[0],
            y: row[1],
            theta: row[2],
        });
        Ok(())
    };
    if let Ok(mapping) = poses.cast::<PyMapping>() {
        if ids.is_some() {
            return Err(value_error(
                "ids: not used when poses is a dict (its keys are the pose ids)",
            ));
        }
        for item in mapping.items()?.iter() {
            let (key, value): (Bound<'_, PyAny>, Bound<'_, PyAny>) = item.extract()?;
            let id: u64 = key.extract().map_err(|_| {
                value_error(format!(
                    "poses: dict keys must be pose ids (non-negative integers), got {}",
                    key.repr().map(|r| r.to_string()).unwrap_or_default()
                ))
            })?;
            let name = format!("poses[{id}]");
            let pose = float_array(&value, &name)?;
            if pose.shape != [3] {
                return Err(value_error(format!(
                    "{name}: expected (x, y, theta), got shape {:?}",
                    pose.shape
                )));
            }
            place(id, &pose.data, "poses")?;
        }
    } else if let Some(ids) = ids {
        let ids = id_array(ids, "ids")?;
        let a = float_array(poses, "poses")?;
        if a.shape != [ids.len(), 3] {
            return Err(value_error(format!(
                "poses: expected an array of shape ({}, 3) (x, y, theta for each id in ids), got \
                 shape {:?}",
                ids.len(),
                a.shape
            )));
        }
        for (id, row) in ids.iter().zip(a.data.chunks_exact(3)) {
            place(*id, row, "ids")?;
        }
    } else {
        return pose_array(poses, "poses", n);
    }
    let missing: Vec<u64> = (0..n)
        .filter(|&k| slots[k].is_none())
        .map(|k| graph.ids()[k])
        .collect();
    if let Some(first) = missing.first() {
        return Err(value_error(format!(
            "poses: no pose for id {first} ({} of the graph's {n} poses missing; every pose is \
             needed)",
            missing.len()
        )));
    }
    Ok(slots
        .into_iter()
        .map(|p| p.expect("every slot filled"))
        .collect())
}

// ---------------------------------------------------------------------------------------------
// The chi-square: Chi2Gap, certify_chi2
// ---------------------------------------------------------------------------------------------

/// The name of a minorant rule, as in the JSON reports.
fn rule_name(rule: MinorantRule) -> &'static str {
    match rule {
        MinorantRule::Scaled => "scaled",
        MinorantRule::Adapted => "adapted",
    }
}

fn rule_from_name(name: &str) -> PyResult<MinorantRule> {
    match name {
        "scaled" => Ok(MinorantRule::Scaled),
        "adapted" => Ok(MinorantRule::Adapted),
        other => Err(value_error(format!(
            "chi2_gap: unknown minorant rule {other:?} (expected \"scaled\" or \"adapted\")"
        ))),
    }
}

/// The gap from a dict with the keys of [`Chi2Gap::to_dict`] (or of the report's JSON, where
/// non-finite numbers are None and `lower_bounds` holds lists).
fn chi2_gap_from_dict(d: &Bound<'_, PyDict>) -> PyResult<cplsync::Chi2Gap> {
    let item = |key: &str| {
        d.get_item(key)?
            .ok_or_else(|| value_error(format!("chi2_gap: no {key:?}")))
    };
    let number = |key: &str| -> PyResult<f64> {
        Ok(item(key)?.extract::<Option<f64>>()?.unwrap_or(f64::NAN))
    };
    let rule = match item("rule")?.extract::<Option<String>>()? {
        Some(name) => Some(rule_from_name(&name)?),
        None => None,
    };
    let mut lower_bounds = Vec::new();
    for pair in item("lower_bounds")?.try_iter()? {
        let pair: Vec<Bound<'_, PyAny>> = pair?.extract()?;
        let [name, bound] = pair.as_slice() else {
            return Err(value_error(
                "chi2_gap: lower_bounds must hold (rule, bound) pairs",
            ));
        };
        let bound: Option<f64> = bound.extract()?;
        lower_bounds.push((
            rule_from_name(&name.extract::<String>()?)?,
            bound.unwrap_or(f64::NAN),
        ));
    }
    Ok(cplsync::Chi2Gap {
        chi2: number("chi2")?,
        lower_bound: number("lower_bound")?,
        gap: number("gap")?,
        relative_gap: number("relative_gap")?,
        angle_term: number("angle_term")?,
        dropped_information: number("dropped_information")?,
        minorant_gap: number("minorant_gap")?,
        rule,
        lower_bounds,
        minorant_certified: item("minorant_certified")?.extract()?,
        round_off_level: match d.get_item("round_off_level")? {
            Some(v) => v.extract::<Option<f64>>()?.unwrap_or(f64::NAN),
            None => 0.0,
        },
        start_chi2: number("start_chi2")?,
        refine_iterations: item("refine_iterations")?.extract()?,
        minorant_seconds: number("minorant_seconds")?,
        refine_seconds: number("refine_seconds")?,
    })
}

/// A certified lower bound on the minimum of g2o's chi-square (:attr:`Result.chi2`) and the gap
/// of given poses: :attr:`Result.chi2_gap` of ``solve(..., objective="chi2")``, and what
/// :func:`cplsync.certify_chi2` returns.
///
/// The bound comes from an isotropic minorant of the chi-square: weights ``(a_e, b_e)`` with
/// ``I_e >= diag(a_e, a_e, b_e)``, so that ``chi2(p) >= f_m(p)`` for every set of poses p, and
/// the minorant's certified dual bound is a lower bound on its minimum, hence on the
/// chi-square's. ``gap = chi2 - lower_bound`` bounds ``chi2(poses) - min chi2`` and splits
/// exactly into ``angle_term + dropped_information + minorant_gap``. Read-only; picklable.
#[pyclass(module = "cplsync", frozen, skip_from_py_object)]
#[derive(Clone)]
struct Chi2Gap {
    gap: cplsync::Chi2Gap,
}

#[pymethods]
impl Chi2Gap {
    /// g2o's chi-square of the poses (those returned by the solve, or given to
    /// :func:`cplsync.certify_chi2`).
    #[getter]
    fn chi2(&self) -> f64 {
        self.gap.chi2
    }

    /// Certified: ``chi2(p) >= lower_bound`` for every set of poses p (the dual bound of the
    /// minorant named by :attr:`rule`), whether or not the minorant's solve was certified.
    #[getter]
    fn lower_bound(&self) -> f64 {
        self.gap.lower_bound
    }

    /// ``chi2 - lower_bound`` (at least 0): an upper bound on ``chi2 - min chi2``.
    #[getter]
    fn gap(&self) -> f64 {
        self.gap.gap
    }

    /// ``gap / chi2`` (0 when the gap is 0).
    #[getter]
    fn relative_gap(&self) -> f64 {
        self.gap.relative_gap
    }

    /// The part of the gap no quadratic minorant avoids: ``sum_e b_e (phi_e^2 - 4
    /// sin^2(phi_e / 2))`` over the angle residuals phi_e (about ``b_e phi_e^4 / 12`` per
    /// edge).
    #[getter]
    fn angle_term(&self) -> f64 {
        self.gap.angle_term
    }

    /// The information the isotropic minorant drops (anisotropy, angle-translation coupling):
    /// ``sum_e e^T (I_e - diag(a_e, a_e, b_e)) e`` at the poses.
    #[getter]
    fn dropped_information(&self) -> f64 {
        self.gap.dropped_information
    }

    /// The minorant's value at the poses minus :attr:`lower_bound`: how far the poses are from
    /// the minorant's certified optimum, measured in the minorant.
    #[getter]
    fn minorant_gap(&self) -> f64 {
        self.gap.minorant_gap
    }

    /// The rule of the minorant whose bound is :attr:`lower_bound`: ``"scaled"`` (the largest
    /// multiple of ``(lambda_min(I_xy), I_33)`` that I dominates) or ``"adapted"`` (the
    /// frontier point that maximizes the minorant at the poses' residuals, tried when some
    /// information matrix couples the angle with the translation); None if no minorant was
    /// solved.
    #[getter]
    fn rule(&self) -> Option<&'static str> {
        self.gap.rule.map(rule_name)
    }

    /// The lower bound of every minorant solved, in order: a list of ``(rule, bound)`` tuples
    /// (:attr:`lower_bound` is the largest).
    #[getter]
    fn lower_bounds(&self) -> Vec<(&'static str, f64)> {
        self.gap
            .lower_bounds
            .iter()
            .map(|&(rule, bound)| (rule_name(rule), bound))
            .collect()
    }

    /// Whether the minorant whose bound is used was certified at its own optimum (its bound is
    /// valid either way).
    #[getter]
    fn minorant_certified(&self) -> bool {
        self.gap.minorant_certified
    }

    /// The round-off level of the minorant's certificate: a ``chi2`` at or below it (a tree, a
    /// noise-free graph) is zero up to round-off, and ``relative_gap`` means nothing then.
    #[getter]
    fn round_off_level(&self) -> f64 {
        self.gap.round_off_level
    }

    /// The chi-square where the Levenberg-Marquardt refinement started (the minorant's
    /// optimum); equal to :attr:`chi2` for :func:`cplsync.certify_chi2`.
    #[getter]
    fn start_chi2(&self) -> f64 {
        self.gap.start_chi2
    }

    /// Levenberg-Marquardt steps tried (0 for :func:`cplsync.certify_chi2`).
    #[getter]
    fn refine_iterations(&self) -> usize {
        self.gap.refine_iterations
    }

    /// Seconds in the minorants' certified solves.
    #[getter]
    fn minorant_seconds(&self) -> f64 {
        self.gap.minorant_seconds
    }

    /// Seconds in the refinement (0 for :func:`cplsync.certify_chi2`).
    #[getter]
    fn refine_seconds(&self) -> f64 {
        self.gap.refine_seconds
    }

    /// Every attribute as a dict (``lower_bounds`` as a list of ``(rule, bound)`` tuples): the
    /// content of ``Result.report["chi2_gap"]``, with exact non-finite numbers.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let g = &self.gap;
        let d = PyDict::new(py);
        d.set_item("chi2", g.chi2)?;
        d.set_item("lower_bound", g.lower_bound)?;
        d.set_item("gap", g.gap)?;
        d.set_item("relative_gap", g.relative_gap)?;
        d.set_item("angle_term", g.angle_term)?;
        d.set_item("dropped_information", g.dropped_information)?;
        d.set_item("minorant_gap", g.minorant_gap)?;
        d.set_item("rule", self.rule())?;
        let bounds: Vec<Bound<'py, PyTuple>> = self
            .lower_bounds()
            .into_iter()
            .map(|pair| pair.into_pyobject(py))
            .collect::<PyResult<_>>()?;
        d.set_item("lower_bounds", PyList::new(py, bounds)?)?;
        d.set_item("minorant_certified", g.minorant_certified)?;
        d.set_item("round_off_level", g.round_off_level)?;
        d.set_item("start_chi2", g.start_chi2)?;
        d.set_item("refine_iterations", g.refine_iterations)?;
        d.set_item("minorant_seconds", g.minorant_seconds)?;
        d.set_item("refine_seconds", g.refine_seconds)?;
        Ok(d)
    }

    /// Pickling: ``_chi2_gap_from_state(state)`` with the version and :meth:`to_dict`.
    fn __reduce__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyDict>,))> {
        let state = self.to_dict(py)?;
        state.set_item("version", STATE_VERSION)?;
        Ok((reconstructor(py, "_chi2_gap_from_state")?, (state,)))
    }

    fn __repr__(&self) -> String {
        let g = &self.gap;
        let rule = g
            .rule
            .map_or("None".to_string(), |r| format!("'{}'", rule_name(r)));
        format!(
            "Chi2Gap(chi2={:.10}, lower_bound={:.10}, gap={:.3e}, relative_gap={:.3e}, \
             angle_term={:.3e}, dropped_information={:.3e}, minorant_gap={:.3e}, rule={rule})",
            g.chi2,
            g.lower_bound,
            g.gap,
            g.relative_gap,
            g.angle_term,
            g.dropped_information,
            g.minorant_gap,
        )
    }
}

/// Rebuilds a pickled :class:`Chi2Gap` (the target of ``Chi2Gap.__reduce__``).
#[pyfunction]
fn _chi2_gap_from_state(state: &Bound<'_, PyDict>) -> PyResult<Chi2Gap> {
    state_item(state, "chi2", "Chi2Gap")?;
    let gap = chi2_gap_from_dict(state).map_err(|e| {
        value_error(format!(
            "cannot unpickle this Chi2Gap: {}",
            e.value(state.py())
        ))
    })?;
    Ok(Chi2Gap { gap })
}

/// The certified chi-square gap of given poses (e.g. from g2o, GTSAM, Ceres): g2o's chi-square
/// of the poses with the file's full information matrices (:attr:`Result.chi2`), a certified
/// lower bound on its minimum over all poses, and their difference, which bounds how far the
/// poses are from the chi-square's minimum. The lower bound is the dual bound of an isotropic
/// minorant of the chi-square ("scaled" weights), and when some information matrix couples the
/// angle with the translation also of a minorant adapted to these poses' residuals (solved warm
/// from them); the larger is used. Each minorant is solved like :func:`cplsync.solve`, so this
/// costs about as much as a solve; the GIL is released and, called from the main thread,
/// Ctrl-C interrupts it (KeyboardInterrupt), as in :func:`cplsync.solve`.
///
/// Args:
///     graph: the PoseGraph.
///     poses: the poses, as in :func:`cplsync.certify`: an (n, 3) array of (x, y, theta) in
///         the order of ``graph.ids``; an (n, 3) array with ``ids``; or a dict (any mapping)
///         pose id -> (x, y, theta). Every pose of the graph is needed, each once.
///     ids: the pose id of each row of ``poses``, or None.
///     tolerance: relative certificate tolerance of the minorants' solves, as in
///         :func:`cplsync.solve`.
///     threads: threads of the minorants' solves, as in :func:`cplsync.solve` (None: all
///         cores).
///
/// Returns:
///     Chi2Gap, with ``start_chi2 == chi2`` and no refinement (``refine_iterations == 0``).
///
/// Raises:
///     ValueError: ``poses`` of the wrong shape or not finite, an id that is not in the graph
///         or that appears twice, a pose of the graph missing, ``ids`` with a dict, or invalid
///         options.
///     RuntimeError: a numerical failure.
///     KeyboardInterrupt: Ctrl-C while it runs (or whatever a signal handler raised).
#[pyfunction]
#[pyo3(signature = (graph, poses, ids=None, *, tolerance=1e-7, threads=None))]
fn certify_chi2(
    py: Python<'_>,
    graph: &Bound<'_, PoseGraph>,
    poses: &Bound<'_, PyAny>,
    ids: Option<&Bound<'_, PyAny>>,
    tolerance: f64,
    threads: Option<i64>,
) -> PyResult<Chi2Gap> {
    let g = graph.get();
    if g.graph.landmark_count() > 0 || g.graph.has_priors() {
        // As `solve(objective="chi2")` for such graphs (the library's message).
        return Err(value_error(
            "certify_chi2: graphs with landmarks or priors are solved in the isotropic model by \
             least squares only: the chi-square objective and the robust solve support \
             pose-to-pose edges alone",
        ));
    }
    let poses = given_poses(&g.graph, poses, ids)?;
    if !(tolerance.is_finite() && tolerance > 0.0) {
        return Err(value_error(format!(
            "tolerance must be finite and positive (got {tolerance})"
        )));
    }
    let threads = threads.map(|t| positive(t, "threads")).transpose()?;
    let options = Options {
        eta_relative: tolerance,
        threads,
        ..Options::default()
    };
    options.check().map_err(to_py_err)?;
    warn_threads(py, threads)?;
    let shared = Arc::clone(&g.graph);
    let gap = call_interruptible(py, options, move |options| {
        cplsync::certify_chi2(&shared, &poses, options)
    })?;
    Ok(Chi2Gap { gap })
}

/// One trial of the tightness study (the paper's Fig. 3; the worker function of
/// :func:`cplsync.study.tightness`): simulates the City graph of (``rmse``, ``trial``) and solves
/// it with each relaxation of ``settings`` (the JSON of the library's
/// ``simulate::tightness::TrialSettings``), single-threaded, with the GIL released. Returns the
/// rows (one per relaxation) as JSON, the rows of the CLI's ``trials.json``. ValueError for bad
/// settings.
#[pyfunction]
fn _tightness_trial(py: Python<'_>, settings: &str, rmse: f64, trial: usize) -> PyResult<String> {
    let settings: cplsync::simulate::tightness::TrialSettings = serde_json::from_str(settings)
        .map_err(|e| value_error(format!("tightness trial settings: {e}")))?;
    let rows = call(py, move || cplsync::simulate::tightness::run_trial(&settings, rmse, trial))?;
    serde_json::to_string(&rows)
        .map_err(|e| PyRuntimeError::new_err(format!("tightness trial rows: {e}")))
}

/// The compiled core of the ``cplsync`` package (import ``cplsync``, not this module).
#[pymodule]
fn _cplsync(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<PoseGraph>()?;
    m.add_class::<SolveResult>()?;
    m.add_class::<Certificate>()?;
    m.add_class::<Chi2Gap>()?;
    m.add_class::<Covariances>()?;
    m.add_class::<Incremental>()?;
    m.add_function(wrap_pyfunction!(read, m)?)?;
    m.add_function(wrap_pyfunction!(solve, m)?)?;
    m.add_function(wrap_pyfunction!(certify, m)?)?;
    m.add_function(wrap_pyfunction!(certify_chi2, m)?)?;
    m.add_function(wrap_pyfunction!(_pose_graph_from_state, m)?)?;
    m.add_function(wrap_pyfunction!(_result_from_state, m)?)?;
    m.add_function(wrap_pyfunction!(_chi2_gap_from_state, m)?)?;
    m.add_function(wrap_pyfunction!(_tightness_trial, m)?)?;
    Ok(())
}
