"""Type stubs of the compiled module ``cplsync._cplsync`` (re-exported by ``cplsync``)."""

import os
from typing import Any, Dict, List, Literal, Mapping, Optional, Sequence, Tuple, Union, final

import numpy as np
import numpy.typing as npt

__version__: str
# The module's own __all__ (PyO3 lists every name added to the module, the private ones too).
__all__ = [
    "__version__",
    "PoseGraph",
    "Result",
    "Certificate",
    "Chi2Gap",
    "Covariances",
    "Incremental",
    "read",
    "solve",
    "certify",
    "certify_chi2",
    "_pose_graph_from_state",
    "_result_from_state",
    "_chi2_gap_from_state",
    "_tightness_trial",
]

_Path = Union[str, "os.PathLike[str]"]
_Ints = npt.ArrayLike
_Floats = npt.ArrayLike
_Rule = Literal["scaled", "adapted"]
# landmark_obs=: (pose, landmark, dx, dy[, information]) or a dict with those keys.
_Columns = Union[Sequence[Any], Mapping[str, Any]]
_Landmarks = Union[_Floats, Mapping[int, Sequence[float]]]

@final
class PoseGraph:
    """A planar pose graph: poses with the user's ids and relative measurements between them;
    optionally landmarks observed from the poses (CPL-SLAM) and priors in the world frame.

    Poses are in the order of :attr:`ids`; every (n, 3) pose array uses that order. Landmarks
    are in the order of :attr:`landmark_ids`; every (K, 2) landmark array uses that order.
    Immutable; picklable (multiprocessing, Dask), bit for bit.
    """

    @staticmethod
    def from_arrays(
        i: _Ints,
        j: _Ints,
        dx: _Floats,
        dy: _Floats,
        dtheta: _Floats,
        information: Optional[_Floats] = None,
        kappa: Optional[_Floats] = None,
        tau: Optional[_Floats] = None,
        ids: Optional[_Ints] = None,
        initial: Optional[_Floats] = None,
        fixed: Optional[int] = None,
        *,
        landmark_obs: Optional[_Columns] = None,
        landmark_ids: Optional[_Ints] = None,
        landmark_initial: Optional[_Floats] = None,
        position_priors: Optional[_Columns] = None,
        pose_priors: Optional[_Columns] = None,
    ) -> "PoseGraph":
        """Builds a graph from per-edge arrays: edge e measures pose j[e] in the frame of i[e].

        ``information``: (m, 3, 3) (or (3, 3)) symmetric positive definite, order (x, y, theta);
        or ``kappa`` and ``tau`` (scalars or length m); neither: identity information.
        ``ids``: the order of the poses (must contain every pose id used). ``initial``: (n, 3)
        initial estimates in the order of :attr:`ids`, NaN rows for none. ``fixed``: the id of
        the one pose that anchors the gauge (several are rejected; none with priors).

        ``landmark_obs``: landmark observations, a tuple ``(pose, landmark, dx, dy[,
        information])`` of length-k arrays or a dict with those keys: the position (dx, dy) of
        landmark ``landmark[k]`` in the frame of pose ``pose[k]``; ``information`` (k, 3)
        ``[I11, I12, I22]`` or (k, 2, 2) (or one for all), default identity. Landmark ids are
        their own namespace. ``landmark_ids``: the order of the landmarks. ``landmark_initial``:
        (K, 2) positions in the order of :attr:`landmark_ids`, NaN rows for none.
        ``position_priors``: ``(pose, x, y[, information 2x2])`` world positions (GPS);
        ``pose_priors``: ``(pose, x, y, theta[, information (k, 6) g2o order or (k, 3, 3)])``
        world poses; tuples or dicts, as ``landmark_obs``. With priors the solution is in the
        world frame. Raises ValueError on bad input (naming the argument) or a disconnected
        graph.
        """
    @staticmethod
    def from_gtsam(graph: Any, values: Optional[Any] = None) -> "PoseGraph":
        """A graph from a ``gtsam.NonlinearFactorGraph`` of ``BetweenFactorPose2`` (edges) and
        ``PriorFactorPose2`` (pose priors) factors with Gaussian noise models (information =
        ``model.information()``, order x, y, theta) and optional ``gtsam.Values`` of ``Pose2``
        initial estimates; ids = the GTSAM keys in increasing order. The same as
        :func:`cplsync.gtsam.from_gtsam`; needs gtsam (ImportError without). Raises ValueError
        for other factor types, robust/constrained noise models (listed with counts), 3D
        factors, a pose key without a Pose2 value, or a key of ``values`` no factor uses."""
    @property
    def n(self) -> int:
        """Number of poses."""
    @property
    def m(self) -> int:
        """Number of measurements."""
    @property
    def ids(self) -> npt.NDArray[np.uint64]:
        """Pose ids (uint64, length n) in the internal order; a new read-only array."""
    @property
    def initial(self) -> npt.NDArray[np.float64]:
        """(n, 3) initial estimates; NaN rows where missing; a new read-only array."""
    @property
    def fixed(self) -> Optional[int]:
        """The id of the fixed pose (``FIX``, ``fixed=``), or None."""
    @property
    def name(self) -> str:
        """File path, ``<stdin>`` or ``<arrays>``."""
    @property
    def format(self) -> Optional[str]:
        """``"g2o"`` or ``"TORO"`` for graphs read from a file, else None."""
    @property
    def num_landmarks(self) -> int:
        """Number of landmarks K (0 for a pose graph)."""
    @property
    def landmark_ids(self) -> npt.NDArray[np.uint64]:
        """Landmark ids (uint64, length K) in the internal order; a new read-only array."""
    @property
    def landmark_initial(self) -> npt.NDArray[np.float64]:
        """(K, 2) initial landmark positions (``VERTEX_XY``); NaN rows where missing; read-only."""
    @property
    def landmarks(self) -> npt.NDArray[np.float64]:
        """(K, 2) the graph's landmarks: their initial positions, as :attr:`landmark_initial`."""
    @property
    def observations(self) -> Dict[str, np.ndarray]:
        """Landmark observations, a dict of read-only arrays: ``pose``, ``landmark`` (uint64
        ids), ``dx``, ``dy``, ``information`` ((L, 3) ``[I11, I12, I22]``), ``nu`` (the weight
        ``2/trace(inv(I))``); accepted as ``landmark_obs=`` of :meth:`from_arrays`."""
    @property
    def position_priors(self) -> Dict[str, np.ndarray]:
        """Position priors: ``pose``, ``x``, ``y``, ``information`` ((k, 3)), ``nu``."""
    @property
    def pose_priors(self) -> Dict[str, np.ndarray]:
        """Pose priors: ``pose``, ``x``, ``y``, ``theta``, ``information`` ((k, 6) g2o order),
        ``kappa``, ``tau``."""
    @property
    def has_priors(self) -> bool:
        """Whether the graph has priors (its solutions are then in the world frame)."""
    def write(
        self, path: _Path, poses: Optional[_Floats] = None, landmarks: Optional[_Landmarks] = None
    ) -> None:
        """Writes g2o with ``poses`` (default: initial estimates, identity where missing) and
        ``landmarks`` ((K, 2) or dict id -> (x, y); default :attr:`landmark_initial`), with the
        observations and priors."""
    def __repr__(self) -> str: ...

@final
class Result:
    """The solution of :func:`solve`. Picklable: the pickle carries the poses, the report and
    the graph solved (which :meth:`write` needs). With ``objective="chi2"`` the poses minimize
    the chi-square, :attr:`chi2_gap` bounds their gap, and ``objective``, the bounds and the
    certificate are those of the isotropic minorant at its own optimum. With landmarks,
    :attr:`landmarks` are certified with the poses; with priors, both are in the world frame."""

    @property
    def poses(self) -> npt.NDArray[np.float64]:
        """(n, 3) poses (x, y, theta) in the order of :attr:`ids`; a new read-only array."""
    @property
    def ids(self) -> npt.NDArray[np.uint64]:
        """Pose ids aligned with :attr:`poses` (= ``graph.ids``); read-only."""
    @property
    def landmarks(self) -> npt.NDArray[np.float64]:
        """(K, 2) landmark positions (x, y) in the order of :attr:`landmark_ids`, in the frame
        of :attr:`poses`; (0, 2) for a pose graph; a new read-only array."""
    @property
    def landmark_ids(self) -> npt.NDArray[np.uint64]:
        """Landmark ids aligned with :attr:`landmarks` (= ``graph.landmark_ids``); read-only."""
    def landmark(self, id: int) -> Tuple[float, float]:
        """The position (x, y) of landmark ``id``; KeyError if there is none."""
    @property
    def world_frame(self) -> bool:
        """True when the graph has priors: poses and landmarks are in the world frame (else in
        the gauge of the fixed or first pose); = ``report["world_frame"]``."""
    @property
    def graph(self) -> PoseGraph:
        """The graph that was solved."""
    @property
    def halted(self) -> Optional[Literal["time_limit"]]:
        """``"time_limit"`` when ``time_limit`` stopped the solve (poses: the best so far, not
        certified), else None; the same as ``report["halted"]``."""
    @property
    def objective(self) -> float: ...
    @property
    def lower_bound(self) -> float: ...
    @property
    def dual_bound(self) -> float: ...
    @property
    def suboptimality_bound(self) -> float: ...
    @property
    def relative_suboptimality_bound(self) -> float: ...
    @property
    def lambda_min(self) -> float: ...
    @property
    def lambda_min_lower_bound(self) -> float: ...
    @property
    def eta(self) -> float: ...
    @property
    def chi2(self) -> float:
        """g2o's chi-square ``sum_e e^T I_e e`` of the returned poses (full information
        matrices, g2o's EdgeSE2 error, no factor 1/2), for every solve; = ``report["chi2"]``."""
    @property
    def inliers(self) -> Optional[np.ndarray]:
        """For ``robust="tls"``: per edge, accepted (bool array); None otherwise."""
    @property
    def weights(self) -> Optional[np.ndarray]:
        """For ``robust="tls"``: per edge, the final GNC weight (float64 array); None otherwise."""
    @property
    def chi2_gap(self) -> Optional["Chi2Gap"]:
        """For ``objective="chi2"``: the certified chi-square lower bound and gap of the
        returned poses (``chi2_gap.chi2 == chi2``); None for ``objective="isotropic"``."""
    @property
    def certified(self) -> bool: ...
    @property
    def rank(self) -> int: ...
    @property
    def iterations(self) -> int: ...
    @property
    def timings(self) -> Dict[str, float]:
        """Seconds: read, build, init, optimize, verify, round, total."""
    @property
    def report(self) -> Dict[str, Any]:
        """The full report (the CLI's ``--report`` JSON) as a dict; ``threads``: the thread
        count used; ``landmarks``, ``observations``, ``priors``: counts; ``world_frame``."""
    def write(self, path: _Path) -> None:
        """Writes the optimized poses (and landmark positions) and the graph's measurements as
        g2o (like the CLI's ``-o``)."""
    def to_trajectory(
        self,
        path: _Path,
        format: Literal["tum", "kitti", "csv"] = "tum",
        timestamps: Optional[Union[_Path, Mapping[int, float]]] = None,
    ) -> None:
        """Writes the poses as a trajectory (like ``cplsync export``), in increasing id order,
        numbers round-trip exact: ``"tum"`` (``t x y z qx qy qz qw``, z = qx = qy = 0, qw >= 0;
        t = timestamp, else the id), ``"kitti"`` (3x4 row-major ``[R | t]``, no time) or
        ``"csv"`` (``id,timestamp,x,y,theta``). ``timestamps``: a file of ``id time`` lines or a
        dict id -> seconds, one for every pose. Atomic: nothing is written on error. Raises
        ValueError (unknown format, timestamps with kitti, a pose without a timestamp, a
        malformed timestamps file) or OSError."""
    def to_tum(self, path: _Path, timestamps: Optional[Union[_Path, Mapping[int, float]]] = None) -> None:
        """``to_trajectory(path, "tum", timestamps)``: a TUM file for evo."""
    def covariances(self) -> "Covariances":
        """The marginal covariances of the returned poses and landmarks (computed once, then
        kept): the inverse of half the Hessian of the model's objective at the poses, in each
        pose's body frame, relative to the gauge pose (absolute with priors). Raises
        ValueError for an ``objective="chi2"`` result, RuntimeError when the information
        matrix is not positive definite."""
    def covariance(self, id: int, frame: Literal["body", "world"] = "body") -> npt.NDArray[np.float64]:
        """Pose ``id``'s (3, 3) covariance over (x, y, theta): ``covariances().pose(id, frame)``."""
    def to_gtsam_values(self, landmarks: bool = True) -> Any:
        """The poses as a ``gtsam.Values`` of ``Pose2`` keyed by the ids (and ``Point2`` per
        landmark with ``landmarks``); :func:`cplsync.gtsam.to_gtsam_values`. Needs gtsam."""
    def __repr__(self) -> str: ...

@final
class Covariances:
    """Marginal covariances of a solution (:meth:`Result.covariances`)."""

    @property
    def ids(self) -> npt.NDArray[np.uint64]:
        """Pose ids, aligned with :attr:`poses`."""
    @property
    def landmark_ids(self) -> npt.NDArray[np.uint64]:
        """Landmark ids, aligned with :attr:`landmarks`."""
    @property
    def poses(self) -> npt.NDArray[np.float64]:
        """Every pose's body-frame covariance, (n, 3, 3)."""
    @property
    def landmarks(self) -> npt.NDArray[np.float64]:
        """Every landmark's covariance, (K, 2, 2)."""
    @property
    def gauge(self) -> Optional[int]:
        """The pose held fixed (zero covariance), None in the world frame."""
    def pose(self, id: int, frame: Literal["body", "world"] = "body") -> npt.NDArray[np.float64]:
        """Pose ``id``'s (3, 3) covariance over (x, y, theta), body or world frame."""
    def landmark(self, id: int) -> npt.NDArray[np.float64]:
        """Landmark ``id``'s (2, 2) covariance."""
    def write(self, path: _Path) -> None:
        """Writes the TSV of ``cplsync solve --covariances``."""
    def __len__(self) -> int: ...
    def __repr__(self) -> str: ...

@final
class Incremental:
    """An incremental solver for online use: add poses and edges, update() re-solves and
    re-certifies from the current estimate."""

    def __new__(
        cls,
        name: str = "incremental",
        *,
        rank: int = 1,
        max_rank: int = 10,
        tolerance: float = 1e-7,
        gradient_tolerance: float = 1e-7,
        threads: Optional[int] = None,
        cold_fallback: bool = True,
        warm_start: bool = True,
    ) -> "Incremental": ...
    def add_pose(self, id: int, guess: Optional[Tuple[float, float, float]] = None) -> None:
        """Adds pose ``id`` with an optional guess (x, y, theta)."""
    def add_edge(
        self,
        i: int,
        j: int,
        dx: float,
        dy: float,
        dtheta: float,
        information: Optional[_Floats] = None,
        kappa: Optional[float] = None,
        tau: Optional[float] = None,
    ) -> int:
        """Adds the measurement of pose j in the frame of pose i; returns the edge index."""
    def add_observation(
        self, pose: int, landmark: int, dx: float, dy: float, information: Optional[_Floats] = None
    ) -> int:
        """Adds the observation (dx, dy) of a landmark from a pose; returns its index."""
    def add_position_prior(self, id: int, x: float, y: float, information: Optional[_Floats] = None) -> int:
        """Adds a world-frame position prior on a pose; returns its index."""
    def add_pose_prior(
        self,
        id: int,
        x: float,
        y: float,
        theta: float,
        information: Optional[_Floats] = None,
        kappa: Optional[float] = None,
        tau: Optional[float] = None,
    ) -> int:
        """Adds a world-frame prior on a pose; returns its index."""
    @property
    def landmarks(self) -> npt.NDArray[np.float64]:
        """The last update's landmark positions, (K, 2) in the order of landmark_ids."""
    @property
    def landmark_ids(self) -> npt.NDArray[np.uint64]:
        """Landmark ids in the order they were first observed."""
    def update(self) -> Dict[str, Any]:
        """Solves the graph so far from the current estimate; certified, objective, bounds,
        rank, iterations, n, m, seconds, fallback, cold, report."""
    @property
    def poses(self) -> npt.NDArray[np.float64]:
        """The current estimate, (n, 3) in the order of ids (NaN rows: none yet)."""
    @property
    def ids(self) -> npt.NDArray[np.uint64]:
        """Pose ids in the order they were added."""
    def pose(self, id: int) -> Optional[Tuple[float, float, float]]:
        """The current estimate of pose ``id`` (None: none yet)."""
    @property
    def graph(self) -> PoseGraph:
        """The graph so far (a copy)."""
    @property
    def pending_edges(self) -> int:
        """Edges added since the last update."""
    def __repr__(self) -> str: ...

@final
class Certificate:
    """The verdict of :func:`certify` on given poses."""

    @property
    def objective(self) -> float: ...
    @property
    def objective_optimal_translations(self) -> float: ...
    @property
    def stationarity(self) -> float: ...
    @property
    def relative_stationarity(self) -> float: ...
    @property
    def lambda_min(self) -> float: ...
    @property
    def lambda_min_lower_bound(self) -> float: ...
    @property
    def eta(self) -> float: ...
    @property
    def dual_bound(self) -> float: ...
    @property
    def suboptimality_bound(self) -> float: ...
    @property
    def relative_suboptimality_bound(self) -> float: ...
    @property
    def certified(self) -> bool: ...
    @property
    def report(self) -> Dict[str, Any]: ...
    def __repr__(self) -> str: ...

@final
class Chi2Gap:
    """A certified lower bound on the minimum of g2o's chi-square and the gap of given poses
    (:attr:`Result.chi2_gap`, :func:`certify_chi2`). ``gap = chi2 - lower_bound >= chi2 - min
    chi2``, and ``gap == angle_term + dropped_information + minorant_gap``. Read-only;
    picklable."""

    @property
    def chi2(self) -> float:
        """Chi-square of the poses."""
    @property
    def lower_bound(self) -> float:
        """Certified: chi2(p) >= lower_bound for all poses p (a minorant's dual bound)."""
    @property
    def gap(self) -> float:
        """``chi2 - lower_bound`` (>= 0)."""
    @property
    def relative_gap(self) -> float:
        """``gap / chi2`` (0 when the gap is 0)."""
    @property
    def angle_term(self) -> float:
        """``sum_e b_e (phi_e^2 - 4 sin^2(phi_e / 2))``: what no quadratic minorant avoids."""
    @property
    def dropped_information(self) -> float:
        """``sum_e e^T (I_e - diag(a_e, a_e, b_e)) e``: the information the minorant drops."""
    @property
    def minorant_gap(self) -> float:
        """The minorant at the poses minus ``lower_bound``."""
    @property
    def rule(self) -> Optional[_Rule]:
        """The minorant whose bound is used: "scaled" or "adapted"."""
    @property
    def lower_bounds(self) -> List[Tuple[_Rule, float]]:
        """``(rule, bound)`` of every minorant solved, in order."""
    @property
    def minorant_certified(self) -> bool:
        """Whether that minorant was certified at its own optimum (the bound holds either way)."""
    @property
    def round_off_level(self) -> float:
        """The minorant certificate's round-off level (``relative_gap`` means nothing below it)."""
    @property
    def start_chi2(self) -> float:
        """Chi-square where the refinement started (= ``chi2`` for :func:`certify_chi2`)."""
    @property
    def refine_iterations(self) -> int:
        """Levenberg-Marquardt steps tried (0 for :func:`certify_chi2`)."""
    @property
    def minorant_seconds(self) -> float:
        """Seconds in the minorants' solves."""
    @property
    def refine_seconds(self) -> float:
        """Seconds in the refinement."""
    def to_dict(self) -> Dict[str, Any]:
        """Every attribute as a dict (``lower_bounds`` as (rule, bound) tuples)."""
    def __repr__(self) -> str: ...

def read(path: _Path) -> PoseGraph:
    """Reads a g2o or TORO file (format detected). ValueError names ``FILE:LINE``; OSError on I/O."""

def solve(
    graph: PoseGraph,
    *,
    objective: Literal["isotropic", "chi2"] = "isotropic",
    robust: Optional[Literal["none", "tls"]] = None,
    inlier_threshold: Optional[float] = None,
    inlier_probability: Optional[float] = None,
    known_inliers: Union[Literal["odometry", "none"], Sequence[int], None] = None,
    calibrate: bool = True,
    weight_floor: Optional[float] = None,
    latch_climbing: bool = False,
    rank: int = 1,
    max_rank: int = 10,
    tolerance: float = 1e-7,
    gradient_tolerance: float = 1e-7,
    threads: Optional[int] = None,
    verbose: bool = False,
    relaxation: Literal["complex", "matrix"] = "complex",
    preconditioner: Literal["auto", "tangent", "complex"] = "auto",
    ordering: Literal["auto", "amd", "nd"] = "auto",
    time_limit: Optional[float] = None,
) -> Result:
    """Solves to certified global optimality, with the GIL released; Ctrl-C (in the main thread)
    raises KeyboardInterrupt. With landmarks, poses and landmark positions are solved together
    (``Result.landmarks``); with priors, in the world frame; such graphs take
    ``objective="isotropic"`` and ``robust=None`` only (ValueError otherwise). ``objective``: "isotropic" (default: the papers' model, certified
    optimum) or "chi2" (the file's chi-square: a certified isotropic minorant's optimum refined
    by Levenberg-Marquardt, with a certified gap in ``Result.chi2_gap``); anything else raises
    ValueError. ``robust="tls"``: truncated least squares against wrong loop closures (GNC,
    every weighted step a certified solve; the certificate is of least squares on the accepted
    edges, ``Result.inliers``; ``inlier_threshold`` on the whitened r^2 or ``inlier_probability``
    (default 0.99, chi-square 3 dof), ``known_inliers`` "odometry" (default), "none" or edge
    indices, ``calibrate`` the strict second start, ``weight_floor`` the GNC weight at or below which an
    edge leaves a step, default 1e-9; ``latch_climbing`` stops a pass's climbing of the staircase
    after a failed climb, faster and sometimes wrong, default False). ``gradient_tolerance``: relative gradient tolerance of each
    trust-region solve. ``threads``: threads for the sparse linear algebra (None = all cores;
    more than the cores are clamped, with a RuntimeWarning). ``verbose``: print the CLI's ``-v``
    summary to sys.stderr. ``relaxation``: "complex" (CPL-Sync, default) or "matrix" (SE-Sync's
    real SDP on St(2, r)^n, a looser baseline). ``preconditioner``: of a first level of rank 1,
    "tangent" (tangent coordinates), "complex" ((Q + delta I)^-1) or "auto" (default: tangent
    from 4000 poses). ``ordering``: "auto" (nested dissection from 50 000 poses, AMD below),
    "amd" or "nd". ``time_limit``: seconds; when it runs out, the best poses so far, uncertified,
    with ``halted == "time_limit"``."""

def certify(
    graph: PoseGraph,
    poses: Union[_Floats, Mapping[int, Sequence[float]]],
    ids: Optional[_Ints] = None,
    *,
    landmarks: Optional[_Landmarks] = None,
    tolerance: float = 1e-7,
) -> Certificate:
    """Certifies poses, or bounds their suboptimality: an (n, 3) array in the order of
    ``graph.ids``, an (n, 3) array with ``ids`` (any order), or a dict id -> (x, y, theta).
    Every pose of the graph is needed; an unknown or repeated id raises ValueError naming it.
    ``landmarks``: the landmark positions ((K, 2) in the order of ``graph.landmark_ids``, or a
    dict id -> (x, y) with every landmark); None: the best ones for the poses."""

def certify_chi2(
    graph: PoseGraph,
    poses: Union[_Floats, Mapping[int, Sequence[float]]],
    ids: Optional[_Ints] = None,
    *,
    tolerance: float = 1e-7,
    threads: Optional[int] = None,
) -> Chi2Gap:
    """The certified chi-square gap of poses computed elsewhere (given as for :func:`certify`):
    their chi-square, a certified lower bound on its minimum (isotropic minorants solved like
    :func:`solve`, so about a solve's cost; Ctrl-C interrupts), and the gap. Pose graphs only
    (ValueError for a graph with landmarks or priors)."""

# Private: the targets of the pickles' __reduce__ (state: the pickled dict), and the worker
# function of cplsync.study.tightness (settings and rows as JSON).
def _pose_graph_from_state(state: Dict[str, Any]) -> PoseGraph: ...
def _result_from_state(state: Dict[str, Any]) -> Result: ...
def _chi2_gap_from_state(state: Dict[str, Any]) -> Chi2Gap: ...
def _tightness_trial(settings: str, rmse: float, trial: int) -> str: ...
