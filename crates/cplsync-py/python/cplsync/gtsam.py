"""GTSAM both ways: a GTSAM planar pose graph in, a certificate or ``gtsam.Values`` out.

>>> import gtsam, cplsync
>>> graph, values = gtsam.readG2o("data/intel.g2o", is3D=False)
>>> answer = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
>>> certificate = cplsync.certify_gtsam(graph, answer)     # is GTSAM's answer optimal?
>>> result = cplsync.solve(cplsync.PoseGraph.from_gtsam(graph, values))
>>> optimum = result.to_gtsam_values()                      # gtsam.Values of Pose2

Functions: :func:`from_gtsam` (also :meth:`cplsync.PoseGraph.from_gtsam`),
:func:`to_gtsam_values` (also :meth:`cplsync.Result.to_gtsam_values`), :func:`certify_gtsam`.

The ``gtsam`` package is optional: it is imported only inside these functions (``import
cplsync`` never imports it), and calling one without it raises an ImportError saying so.

Conversion rules:

* ``BetweenFactorPose2(i, j, measured, model)`` is the edge ``i -> j`` with the measurement
  ``(measured.x(), measured.y(), measured.theta())`` (the pose of ``j`` in the frame of ``i``,
  as g2o's ``EDGE_SE2``) and the information matrix of the noise model, ``model.information()``
  (``R^T R`` of its square-root information ``R``), in GTSAM's Pose2 tangent order (x, y,
  theta): the order of g2o's ``EDGE_SE2``, so ``gtsam.readG2o`` of a file and
  :func:`cplsync.read` of it give the same graph, up to round-off (GTSAM keeps an angle as its
  cosine and sine and the information as its square root ``R``, so ``R^T R`` differs from the
  file's matrix in the last digits, and ``tau`` by that times the condition number of
  ``I_xy``). Gaussian noise models of every kind
  (``Gaussian``, ``Diagonal``, ``Isotropic``, ``Unit``) are accepted; robust ones
  (``noiseModel.Robust``: a loss is not part of cplsync's least-squares model) and constrained
  ones (zero sigmas: infinite information) are not.
* ``PriorFactorPose2(i, prior, model)`` is a pose prior (``pose_priors=`` of
  :meth:`cplsync.PoseGraph.from_arrays`, g2o's ``EDGE_PRIOR_SE2``): with one, the solution is
  in the world frame (GTSAM's frame), without one in the gauge of the first pose.
* Every other factor type (3D factors such as ``BetweenFactorPose3``, landmark factors such as
  ``BearingRangeFactor2D``, ...) is rejected with one ValueError listing each unsupported type
  with its count. ``None`` slots (removed factors) are skipped.
* The ids are the GTSAM keys, unchanged (uint64; ``gtsam.symbol('x', 0)`` keys stay what they
  are), in increasing order (the order ``gtsam.Values`` iterates them): ``graph.ids`` is sorted,
  and without priors the pose with the smallest key anchors the gauge (it keeps its initial
  estimate, else the identity).
* Weights are cplsync's (README, Conventions): ``kappa = 2*I33`` and ``tau =
  2/trace(inv(I_xy))`` of each information matrix ``I``; its cross terms do not enter the model.
"""

from collections import Counter
from types import ModuleType
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import numpy.typing as npt

from ._cplsync import Certificate, PoseGraph, Result, certify

__all__ = ["certify_gtsam", "from_gtsam", "to_gtsam_values"]

# Typing: gtsam objects (NonlinearFactorGraph, Values, noise models, ...) are annotated
# ``Any``, as in ``_cplsync.pyi`` (``PoseGraph.from_gtsam``, ``Result.to_gtsam_values``): gtsam
# is optional and imported only inside the functions, so its classes are not available to
# annotations at runtime, and its stubs vary between releases.

#: A float array (information matrices, initial estimates).
_Array = npt.NDArray[np.float64]

#: Parts of GTSAM type names that mark a 3D (or camera) factor.
_THREE_D = ("Pose3", "Rot3", "Point3", "SO3", "Similarity3", "Unit3", "NavState", "Camera", "Cal3")


def _gtsam() -> ModuleType:
    """The ``gtsam`` module, or an ImportError that says what needs it."""
    try:
        import gtsam
    except ImportError as error:
        raise ImportError(
            "cplsync's GTSAM functions (from_gtsam, to_gtsam_values, certify_gtsam) need the "
            "gtsam package: pip install gtsam"
        ) from error
    return gtsam


def _key_name(gtsam: ModuleType, key: int) -> str:
    """A key as GTSAM prints it (``x3`` for a Symbol, ``5`` for an integer key)."""
    return str(gtsam.DefaultKeyFormatter(int(key)))


def _information(gtsam: ModuleType, model: Any) -> Tuple[Optional[_Array], Optional[str]]:
    """The 3x3 information matrix of a Gaussian noise model, or (None, reason) if the model
    is not one cplsync can use."""
    noise = gtsam.noiseModel
    if isinstance(model, noise.Robust):
        return None, f"a robust noise model ({type(model.robust()).__name__})"
    if not isinstance(model, noise.Gaussian):
        return None, f"a {type(model).__name__} noise model"
    if model.isConstrained():
        return None, "a constrained noise model (zero sigmas)"
    if model.dim() != 3:
        return None, f"a noise model of dimension {model.dim()}"
    return np.asarray(model.information(), dtype=float), None


def from_gtsam(graph: Any, values: Optional[Any] = None) -> PoseGraph:
    """Builds a :class:`cplsync.PoseGraph` from a GTSAM factor graph (module documentation).

    Args:
        graph: a ``gtsam.NonlinearFactorGraph`` of ``BetweenFactorPose2`` and
            ``PriorFactorPose2`` factors with Gaussian noise models.
        values: optional ``gtsam.Values`` with a ``Pose2`` for every pose key of the factors
            (e.g. the initial estimate given to GTSAM's optimizer): the graph's
            :attr:`~cplsync.PoseGraph.initial`. It may not hold other keys. None: no initial
            estimates.

    Returns:
        PoseGraph, with ``ids`` the pose keys in increasing order, one edge per
        ``BetweenFactorPose2`` (in factor order) and one pose prior per ``PriorFactorPose2``.

    Raises:
        ImportError: gtsam is not installed.
        ValueError: ``graph`` is not a NonlinearFactorGraph or ``values`` not a Values; factors
            other than BetweenFactorPose2/PriorFactorPose2, or noise models that are robust,
            constrained or not Gaussian (one message listing each kind with its count, and
            saying that 3D factors are not supported when there are any); a pose key without a
            ``Pose2`` in ``values``, or a key of ``values`` that no factor uses (the message
            names the key); and the errors of :meth:`cplsync.PoseGraph.from_arrays` (e.g. a
            disconnected graph, no BetweenFactorPose2).
    """
    gtsam = _gtsam()
    if not isinstance(graph, gtsam.NonlinearFactorGraph):
        raise ValueError(f"from_gtsam: graph must be a gtsam.NonlinearFactorGraph, got {type(graph).__name__}")
    if values is not None and not isinstance(values, gtsam.Values):
        raise ValueError(f"from_gtsam: values must be a gtsam.Values or None, got {type(values).__name__}")

    edges: Dict[str, List[Any]] = {"i": [], "j": [], "dx": [], "dy": [], "dtheta": [], "information": []}
    priors: Dict[str, List[Any]] = {"pose": [], "x": [], "y": [], "theta": [], "information": []}
    unsupported: "Counter[str]" = Counter()  # factor type -> count
    bad_noise: "Counter[Tuple[str, str]]" = Counter()  # (factor type, reason) -> count
    for k in range(graph.size()):
        factor = graph.at(k)
        if factor is None:
            continue
        kind = type(factor).__name__
        if isinstance(factor, gtsam.BetweenFactorPose2):
            target, pose = edges, factor.measured()
        elif isinstance(factor, gtsam.PriorFactorPose2):
            target, pose = priors, factor.prior()
        else:
            unsupported[kind] += 1
            continue
        info, reason = _information(gtsam, factor.noiseModel())
        if info is None:
            bad_noise[(kind, str(reason))] += 1
            continue
        keys = [int(key) for key in factor.keys()]
        if target is edges:
            edges["i"].append(keys[0])
            edges["j"].append(keys[1])
            edges["dx"].append(pose.x())
            edges["dy"].append(pose.y())
            edges["dtheta"].append(pose.theta())
        else:
            priors["pose"].append(keys[0])
            priors["x"].append(pose.x())
            priors["y"].append(pose.y())
            priors["theta"].append(pose.theta())
        target["information"].append(info)

    if unsupported or bad_noise:
        parts = [f"{kind} ({count})" for kind, count in sorted(unsupported.items())]
        parts += [f"{kind} with {reason} ({count})" for (kind, reason), count in sorted(bad_noise.items())]
        message = (
            "from_gtsam: unsupported factors: " + ", ".join(parts) + ". cplsync reads "
            "BetweenFactorPose2 and PriorFactorPose2 factors with Gaussian noise models "
            "(Gaussian, Diagonal, Isotropic, Unit)"
        )
        three_d = sorted(kind for kind in unsupported if any(mark in kind for mark in _THREE_D))
        if three_d:
            message += f"; it solves planar (SE(2)) pose graphs: 3D factors ({', '.join(three_d)}) are not supported"
        if bad_noise and any("robust" in reason for _, reason in bad_noise):
            message += (
                "; robust losses are not part of its least-squares model: give the factors their "
                "base noise model (Robust.noise()), or solve with cplsync.solve(graph, robust=\"tls\")"
            )
        raise ValueError(message)

    ids = sorted(set(edges["i"]) | set(edges["j"]) | set(priors["pose"]))
    initial: Optional[_Array] = None
    if values is not None:
        initial = np.empty((len(ids), 3))
        for row, key in enumerate(ids):
            if not values.exists(key):
                missing = sum(1 for other in ids if not values.exists(other))
                raise ValueError(
                    f"from_gtsam: values has no Pose2 for key {_key_name(gtsam, key)} ({missing} of "
                    f"the graph's {len(ids)} poses missing; every pose needs an initial estimate, or "
                    "give values=None)"
                )
            try:
                pose = values.atPose2(key)
            except RuntimeError as error:
                raise ValueError(
                    f"from_gtsam: the value of key {_key_name(gtsam, key)} is not a Pose2 ({error})"
                ) from None
            initial[row] = (pose.x(), pose.y(), pose.theta())
        known = set(ids)
        extra = [key for key in values.keys() if int(key) not in known]
        if extra:
            raise ValueError(
                f"from_gtsam: values has key {_key_name(gtsam, extra[0])}, which no factor of the "
                f"graph uses ({len(extra)} such keys): cplsync cannot place a pose without measurements"
            )

    def information(rows: List[_Array]) -> _Array:
        return np.array(rows, dtype=float).reshape(len(rows), 3, 3)

    return PoseGraph.from_arrays(
        np.array(edges["i"], dtype=np.uint64),
        np.array(edges["j"], dtype=np.uint64),
        np.array(edges["dx"], dtype=float),
        np.array(edges["dy"], dtype=float),
        np.array(edges["dtheta"], dtype=float),
        information=information(edges["information"]),
        ids=np.array(ids, dtype=np.uint64),
        initial=initial,
        pose_priors=None if not priors["pose"] else (
            np.array(priors["pose"], dtype=np.uint64),
            np.array(priors["x"], dtype=float),
            np.array(priors["y"], dtype=float),
            np.array(priors["theta"], dtype=float),
            information(priors["information"]),
        ),
    )


def to_gtsam_values(result: Result, landmarks: bool = True) -> Any:
    """The poses of a :class:`cplsync.Result` as a ``gtsam.Values``: a ``gtsam.Pose2(x, y,
    theta)`` per pose, keyed by its id (the GTSAM key it came from, for a graph of
    :func:`from_gtsam`); with ``landmarks`` (default) also a ``Point2`` per landmark, keyed by
    its id. ``Result.to_gtsam_values()`` is the same.

    The poses are in the result's frame: GTSAM's (world) frame when the graph has priors (e.g.
    a ``PriorFactorPose2``), else the gauge of the graph's first (smallest-key) pose, which
    keeps its initial estimate. ``Pose2`` keeps the angle as cos/sin, so ``theta()`` reads back
    the returned theta to about 1e-16, wrapped into (-pi, pi].

    Args:
        result: a :class:`cplsync.Result`.
        landmarks: whether to add the landmarks' positions (a pose graph has none).

    Returns:
        gtsam.Values.

    Raises:
        ImportError: gtsam is not installed.
        ValueError: with ``landmarks``, a landmark id that is also a pose id (CPL-SLAM's
            ``LANDMARK2`` landmarks have ids of their own; one Values cannot hold both: pass
            ``landmarks=False``).
    """
    gtsam = _gtsam()
    values = gtsam.Values()
    pose_ids = [int(key) for key in result.ids]
    for key, (x, y, theta) in zip(pose_ids, result.poses):
        values.insert(key, gtsam.Pose2(float(x), float(y), float(theta)))
    if landmarks:
        taken = set(pose_ids)
        for key, (x, y) in zip(result.landmark_ids, result.landmarks):
            key = int(key)
            if key in taken:
                raise ValueError(
                    f"to_gtsam_values: landmark {key} has the id of a pose (the graph's landmark ids "
                    "are a namespace of their own): one gtsam.Values cannot hold both; pass "
                    "landmarks=False, or read result.landmarks"
                )
            values.insert(key, gtsam.Point2(float(x), float(y)))
    return values


def certify_gtsam(graph: Any, values: Any, *, tolerance: float = 1e-7) -> Certificate:
    """Certifies the poses of ``values`` (e.g. GTSAM's Levenberg-Marquardt answer) for the GTSAM
    factor graph ``graph``: ``cplsync.certify(from_gtsam(graph, values), ...)``.

    **What is certified is cplsync's model, not GTSAM's objective.** The factor graph is read as
    :func:`from_gtsam` does, and each information matrix ``I`` becomes the isotropic weights
    ``kappa = 2*I33`` and ``tau = 2/trace(inv(I_xy))`` of the objective
    ``f = sum kappa |x_i x~_ij - x_j|^2 + tau |rho_j - rho_i - x_i rho~_ij|^2`` (README,
    Conventions; the CPL-Sync and SE-Sync papers' model). GTSAM's optimizers minimize the
    factors' own error, the full-information chi-square of the Pose2 tangent (cross terms,
    the anisotropy of ``I_xy`` and the angle itself rather than its chord), whose minimizer is
    generally not ``f``'s. So GTSAM's answer, even when it is GTSAM's global optimum, is in
    general *not* certified: the certificate then refutes it with a gap, and
    ``suboptimality_bound`` (>= f(values) - f*) says how far it is from ``f``'s optimum, often
    a small fraction of ``f``. It is certified (within that bound) when the two optima
    coincide to the certificate's tolerance (e.g. noise-free graphs) or GTSAM's answer is close
    enough. (On intel, GTSAM's LM answer has f = 54.504 against f* = 52.348: refuted, with
    ``suboptimality_bound`` 2.40.) For a bound closer to GTSAM's own objective, use
    :func:`cplsync.certify_chi2` with ``from_gtsam(graph, values)``: a certified gap on g2o's
    full-information chi-square, which differs from ``2 * graph.error(values)`` only in the
    error chart (g2o takes the error pose's (x, y, theta), GTSAM's Pose2 its Logmap).

    Args:
        graph: a ``gtsam.NonlinearFactorGraph`` (as :func:`from_gtsam`).
        values: a ``gtsam.Values`` with a ``Pose2`` for every pose of the graph (and no other
            keys): the poses to certify.
        tolerance: relative certificate tolerance, as in :func:`cplsync.certify`.

    Returns:
        Certificate (``certified``, ``objective`` = f(values), ``suboptimality_bound``, ...).

    Raises:
        ImportError: gtsam is not installed.
        ValueError: the errors of :func:`from_gtsam`, ``values`` None, or an invalid tolerance.
        RuntimeError: a numerical failure.
    """
    if values is None:
        raise ValueError("certify_gtsam: values (the poses to certify) are needed")
    pose_graph = from_gtsam(graph, values)
    return certify(pose_graph, pose_graph.initial, tolerance=tolerance)
