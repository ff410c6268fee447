"""cplsync: certifiably correct planar pose-graph optimization (CPL-Sync).

Give it a planar pose graph (g2o or TORO file, or numpy arrays); it returns the globally optimal
poses and a proof of global optimality, or, when the proof fails, a bound on how far from optimal
the returned poses can be.

>>> import cplsync
>>> graph = cplsync.read("data/intel.g2o")
>>> result = cplsync.solve(graph)
>>> result.certified, result.objective, result.poses.shape
(True, 52.348227..., (1728, 3))

Functions: :func:`read`, :func:`solve`, :func:`certify`. Classes: :class:`PoseGraph`,
:class:`Result`, :class:`Certificate`. Pose arrays are (n, 3) float64 arrays of (x, y, theta)
rows in the order of ``graph.ids``; the arrays the package returns are new read-only arrays
(``.copy()`` one to modify it). PoseGraph and Result can be pickled. Errors: ``ValueError`` for
bad input (file messages name ``FILE:LINE``), ``OSError`` for I/O, ``RuntimeError`` for
numerical failures, ``KeyboardInterrupt`` for Ctrl-C during :func:`solve`.

The algorithm lives in the Rust library ``cplsync``; this package is a thin binding
(``cplsync._cplsync``).
"""

from ._cplsync import Certificate, PoseGraph, Result, __version__, certify, read, solve

__all__ = ["Certificate", "PoseGraph", "Result", "__version__", "certify", "read", "solve"]
