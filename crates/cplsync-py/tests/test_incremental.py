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
            np.testing.assert_allclose(inc.poses[:, :2], batch.poses[:, :2], atol=1e-5)
            turn = np.angle(np.exp(1j * (inc.poses[:, 2] - batch.poses[:, 2])))
            np.testing.assert_allclose(turn, 0.0, atol=1e-5)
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
    with pytest.raises(ValueError, match="pose 12 has no measurements"):
        inc.update()
    with pytest.raises(KeyError):
        inc.pose(13)
    assert "3 poses" in repr(inc)


def test_landmarks_and_priors_online():
    # A square walked twice, a landmark in the middle seen from every corner, a GPS fix.
    inc = cplsync.Incremental(threads=1)
    steps = 8
    for k in range(steps):
        inc.add_pose(k)
        if k:
            inc.add_edge(k - 1, k, 1.0, 0.0, np.pi / 2, kappa=20.0, tau=10.0)
        # The landmark at the square's centre (0.5, 0.5) from the corner poses, in their frame.
        inc.add_observation(k, 7, 0.5, 0.5, information=np.eye(2) * 4.0)
    with pytest.raises(ValueError, match="pose 99 was not added"):
        inc.add_observation(99, 7, 0.0, 0.0)
    u = inc.update()
    assert u["certified"] and u["report"]["landmarks"] == 1 and not u["report"]["world_frame"]
    np.testing.assert_allclose(inc.landmarks, [[0.5, 0.5]], atol=1e-9)
    assert list(inc.landmark_ids) == [7]
    # Two GPS fixes (one leaves the rotation about it free): the square, moved by (10, 20).
    inc.add_position_prior(1, 11.0, 20.0, information=[100.0, 0.0, 100.0])
    inc.add_position_prior(3, 10.0, 21.0, information=[100.0, 0.0, 100.0])
    u = inc.update()
    assert u["certified"] and u["report"]["world_frame"]
    batch = cplsync.solve(inc.graph, threads=1)
    assert abs(u["objective"] - batch.objective) <= 1e-9 * max(batch.objective, 1e-12) + 1e-12
    np.testing.assert_allclose(inc.poses[:, :2], batch.poses[:, :2], atol=1e-7)
    turn = np.angle(np.exp(1j * (inc.poses[:, 2] - batch.poses[:, 2])))  # headings: +-pi alike
    np.testing.assert_allclose(turn, 0.0, atol=1e-7)
    np.testing.assert_allclose(inc.poses[0], [10.0, 20.0, 0.0], atol=1e-7)
    np.testing.assert_allclose(inc.landmarks, [[10.5, 20.5]], atol=1e-7)


def test_a_pose_prior_and_poses_joined_only_through_a_landmark():
    # Exact data: a pose prior puts pose 0 at (5, -2, 0.3) in the world frame.
    inc = cplsync.Incremental(threads=1)
    inc.add_pose(0)
    inc.add_pose(1)
    inc.add_edge(0, 1, 1.0, 0.0, 0.0, kappa=10.0, tau=10.0)
    inc.add_observation(0, 5, 2.0, 0.0)
    inc.add_observation(1, 5, 1.0, 0.0)
    assert inc.add_pose_prior(0, 5.0, -2.0, 0.3, information=np.eye(3) * 50.0) == 0
    with pytest.raises(ValueError, match="not both"):
        inc.add_pose_prior(1, 0.0, 0.0, 0.0, information=np.eye(3), kappa=1.0, tau=1.0)
    with pytest.raises(ValueError, match="pose 9 was not added"):
        inc.add_pose_prior(9, 0.0, 0.0, 0.0)
    u = inc.update()
    assert u["certified"] and u["report"]["world_frame"] and u["objective"] < 1e-20
    np.testing.assert_allclose(inc.poses[0], [5.0, -2.0, 0.3], atol=1e-9)
    # Pose 2 sees the landmark but has no edge: it has no estimate, so the update is cold.
    inc.add_pose(2)
    inc.add_observation(2, 5, 0.5, 0.0)
    inc.add_observation(2, 6, 0.0, 1.0)
    inc.add_observation(1, 6, 0.0, 1.0)
    assert inc.pose(2) is None
    u = inc.update()
    assert u["certified"] and u["cold"] and not u["fallback"]
    batch = cplsync.solve(inc.graph, threads=1)
    assert abs(u["objective"] - batch.objective) <= 1e-9 * max(batch.objective, 1e-12) + 1e-15
