"""cplsync: certifiably correct planar pose-graph optimization (CPL-Sync).

Give it a planar pose graph (g2o or TORO file, or numpy arrays); it returns the globally optimal
poses and a proof of global optimality, or, when the proof fails, a bound on how far from optimal
the returned poses can be.

>>> import cplsync
>>> graph = cplsync.read("data/intel.g2o")
>>> result = cplsync.solve(graph)
>>> result.certified, result.objective, result.poses.shape
(True, 52.348227..., (1728, 3))

Functions: :func:`read`, :func:`solve`, :func:`certify`, :func:`certify_chi2`,
:func:`solve_many` (many graphs on threads, processes or a cluster; ``cplsync.study`` runs the
paper's tightness study the same way). Classes:
:class:`PoseGraph`, :class:`Result`, :class:`Certificate`, :class:`Chi2Gap`,
:class:`Covariances` (``Result.covariances()``: marginal covariances of the optimum),
:class:`Incremental` (online use: a growing graph re-certified at every update). ``solve(graph,
objective="chi2")`` minimizes the file's own chi-square (g2o's, with the full information
matrices) instead of the papers' isotropic model and bounds its gap (``Result.chi2_gap``);
``Result.chi2`` is the chi-square of the returned poses for every solve. Graphs may have
landmarks (CPL-SLAM: ``PoseGraph.from_arrays(..., landmark_obs=...)`` or g2o's
``VERTEX_XY``/``EDGE_SE2_XY``/``LANDMARK2``), solved and certified with the poses
(``Result.landmarks``), and priors (``position_priors=``, ``pose_priors=``, g2o's
``EDGE_PRIOR_SE2_XY``/``EDGE_PRIOR_SE2``), which put the solution in the world frame
(``Result.world_frame``). Pose arrays are (n, 3) float64 arrays of (x, y, theta)
rows in the order of ``graph.ids``, landmark arrays (K, 2) arrays of (x, y) in the order of
``graph.landmark_ids``; the arrays the package returns are new read-only arrays
(``.copy()`` one to modify it). PoseGraph and Result can be pickled. Errors: ``ValueError`` for
bad input (file messages name ``FILE:LINE``), ``OSError`` for I/O, ``RuntimeError`` for
numerical failures, ``KeyboardInterrupt`` for Ctrl-C during :func:`solve`.

Interop: ``Result.to_trajectory(path, format="tum"|"kitti"|"csv", timestamps=None)`` /
``Result.to_tum`` write trajectories for evo; :func:`from_gtsam` (also
``PoseGraph.from_gtsam``), ``Result.to_gtsam_values`` and :func:`certify_gtsam` convert GTSAM
planar graphs and Values (module :mod:`cplsync.gtsam`; the ``gtsam`` package is needed only
when they are called).

The algorithm lives in the Rust library ``cplsync``; this package is a thin binding
(``cplsync._cplsync``).
"""

from ._cplsync import (
    Certificate,
    Chi2Gap,
    Covariances,
    Incremental,
    PoseGraph,
    Result,
    __version__,
    certify,
    certify_chi2,
    read,
    solve,
)
from .batch import solve_many
from .gtsam import certify_gtsam, from_gtsam  # gtsam itself is imported only when they are called

__all__ = [
    "Certificate",
    "Chi2Gap",
    "Covariances",
    "Incremental",
    "PoseGraph",
    "Result",
    "__version__",
    "certify",
    "certify_chi2",
    "certify_gtsam",
    "from_gtsam",
    "read",
    "solve",
    "solve_many",
]
