"""The incremental solver (issue 17): cplsync.Incremental fed pose by pose equals the batch
solve after every update; bad calls raise clear errors."""

from pathlib import Path

import numpy as np
import pytest

import cplsync

DATA = Path(__file__).resolve().parents[3] / "data"


def edges_of(path, n):
    """The EDGE_SE2 lines of a g2o file among its first n poses: (i, j, dx, dy, dtheta, info)."""
    out = []
    for line in Path(path).read_text().splitlines():
        f = line.split()
        if f and f[0] == "EDGE_SE2" and max(int(f[1]), int(f[2])) < n:
            i11, i12, i13, i22, i23, i33 = map(float, f[6:12])
            info = np.array([[i11, i12, i13], [i12, i22, i23], [i13, i23, i33]])
            out.append((int(f[1]), int(f[2]), float(f[3]), float(f[4]), float(f[5]), info))
    return out


def test_updates_equal_batch_solves_on_intel():
    n = 300
    edges = edges_of(DATA / "intel.g2o", n)
    arriving = {}
    for e in edges:
        arriving.setdefault(max(e[0], e[1]), []).append(e)
    inc = cplsync.Incremental("intel", threads=1)
    updates = 0
    for k in range(n):
        inc.add_pose(k)
        closes_loop = False
        for i, j, dx, dy, dth, info in arriving.get(k, []):
            inc.add_edge(i, j, dx, dy, dth, information=info)
            closes_loop |= abs(i - j) != 1
        if closes_loop or k == n - 1:
            u = inc.update()
            batch = cplsync.solve(inc.graph, threads=1)
            assert u["certified"] and batch.certified
            assert abs(u["objective"] - batch.objective) <= 1e-9 * batch.objective
            assert (u["n"], u["m"]) == (inc.graph.n, inc.graph.m) and inc.pending_edges == 0
            np.testing.assert_allclose(inc.poses, batch.poses, atol=1e-5)
            assert u["report"]["certified"] is True
            updates += 1
    assert updates >= 10
    assert inc.pose(0) == (0.0, 0.0, 0.0), "the first pose without a guess is the gauge at the identity"


def test_odometry_is_composed_and_errors_are_clear():
    inc = cplsync.Incremental()
    inc.add_pose(10, guess=(1.0, 2.0, 0.5))
    inc.add_pose(11)
    assert inc.pose(11) is None and np.isnan(inc.poses[1]).all()
    inc.add_edge(10, 11, 2.0, 0.0, 0.25, kappa=10.0, tau=5.0)
    x, y, theta = inc.pose(11)
    assert abs(x - (1.0 + 2.0 * np.cos(0.5))) < 1e-15 and abs(theta - 0.75) < 1e-15
    assert inc.update()["certified"]
    with pytest.raises(ValueError, match="added before"):
        inc.add_pose(10)
    with pytest.raises(ValueError, match="pose 99 was not added"):
        inc.add_edge(10, 99, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="not both"):
        inc.add_edge(10, 11, 1.0, 0.0, 0.0, information=np.eye(3), kappa=1.0, tau=1.0)
    with pytest.raises(ValueError, match="self-loop"):
        inc.add_edge(11, 11, 1.0, 0.0, 0.0)
    inc.add_pose(12)
    with pytest.raises(ValueError, match="pose 12 has no estimate"):
        inc.update()
    with pytest.raises(KeyError):
        inc.pose(13)
    assert "3 poses" in repr(inc)
