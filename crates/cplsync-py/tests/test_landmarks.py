"""Tests of landmarks and priors (CPL-SLAM) in the Python package ``cplsync``.

Run with pytest after ``pip install crates/cplsync-py`` (``crates/cplsync-py/ci.sh`` does both).
"""

import pickle
from pathlib import Path

import numpy as np
import pytest

import cplsync
from test_cplsync import REFERENCE  # data/REFERENCE.tsv: n = poses + landmarks, m = all measurements

REPO = Path(__file__).resolve().parents[3]
DATA = REPO / "data"


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def relative_position(pose, point):
    """The position of ``point`` (x, y) in the frame of ``pose`` (x, y, theta)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    d = np.asarray(point, dtype=float) - pose[:2]
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])


def in_frame_of(frame, poses):
    """``poses`` (k, 3) expressed in the frame of the pose ``frame``."""
    xy = np.array([relative_position(frame, p[:2]) for p in poses])
    return np.c_[xy, wrap(poses[:, 2] - frame[2])]


class World:
    """A small SLAM problem with known truth: n poses on a loop (odometry edges and one loop
    closure), K landmarks, each pose observing some of them. ``noise`` perturbs every
    measurement; 0 gives exact measurements."""

    def __init__(self, n=12, K=6, noise=0.0, seed=0):
        rng = np.random.default_rng(seed)
        t = np.linspace(0, 2 * np.pi, n, endpoint=False)
        self.truth = np.c_[4 * np.cos(t) + 1.5, 3 * np.sin(t) - 2.0, wrap(t + np.pi / 2 + 0.3)]
        self.landmark_truth = rng.uniform(-5, 5, (K, 2))
        self.landmark_id = 1000 + 7 * np.arange(K)  # ids unrelated to their order
        self.i = np.r_[np.arange(n), 0]
        self.j = np.r_[(np.arange(n) + 1) % n, n // 2]
        rel = np.array([relative_position(self.truth[a], self.truth[b, :2]) for a, b in zip(self.i, self.j)])
        self.dx = rel[:, 0] + noise * rng.standard_normal(len(self.i))
        self.dy = rel[:, 1] + noise * rng.standard_normal(len(self.i))
        self.dtheta = wrap(self.truth[self.j, 2] - self.truth[self.i, 2]) + noise * rng.standard_normal(len(self.i))
        pose, landmark = [], []
        for a in range(n):
            for k in range(K):
                if (a + k) % 3 != 1:
                    pose.append(a)
                    landmark.append(k)
        self.pose = np.array(pose)
        self.landmark = np.array(landmark)
        obs = np.array([relative_position(self.truth[a], self.landmark_truth[k]) for a, k in zip(pose, landmark)])
        self.odx = obs[:, 0] + noise * rng.standard_normal(len(pose))
        self.ody = obs[:, 1] + noise * rng.standard_normal(len(pose))
        # Anisotropic, correlated information: [I11, I12, I22].
        self.info = np.tile([4.0, 0.5, 2.0], (len(pose), 1))

    def landmark_obs(self):
        return (self.pose, self.landmark_id[self.landmark], self.odx, self.ody, self.info)

    def graph(self, **kw):
        kw.setdefault("landmark_obs", self.landmark_obs())
        return cplsync.PoseGraph.from_arrays(self.i, self.j, self.dx, self.dy, self.dtheta, **kw)

    def landmarks_by_id(self, ids):
        """The true landmark positions in the order of the landmark ids ``ids``."""
        index = {int(v): k for k, v in enumerate(self.landmark_id)}
        return self.landmark_truth[[index[int(v)] for v in ids]]


# ------------------------------------------------------------------------------------------------
# Graphs with landmarks from arrays
# ------------------------------------------------------------------------------------------------


def test_noise_free_landmarks_solved_exactly():
    w = World()
    g = w.graph()
    assert (g.n, g.m, g.num_landmarks) == (12, 13, 6)
    assert g.landmark_ids.dtype == np.uint64
    # First appearance: pose 0 sees landmarks 0, 2, 3, 5; then pose 1 sees 1 (and 0, 3, 4...).
    assert g.landmark_ids.tolist() == [int(w.landmark_id[k]) for k in (0, 2, 3, 5, 1, 4)]
    assert g.landmark_initial.shape == (6, 2) and np.isnan(g.landmark_initial).all()
    assert not g.has_priors
    assert "landmarks=6" in repr(g)
    obs = g.observations
    assert sorted(obs) == ["dx", "dy", "information", "landmark", "nu", "pose"]
    np.testing.assert_array_equal(obs["pose"], w.pose)
    np.testing.assert_array_equal(obs["landmark"], w.landmark_id[w.landmark])
    np.testing.assert_array_equal(obs["information"], w.info)
    # nu = 2 / trace(inv(I)) = 2 det(I) / (I11 + I22).
    np.testing.assert_allclose(obs["nu"], 2 * (4.0 * 2.0 - 0.25) / 6.0, rtol=1e-15)

    r = cplsync.solve(g)
    assert r.certified and not r.world_frame
    assert r.objective < 1e-12 and r.suboptimality_bound < 1e-9
    # The gauge: the first pose at the identity (it has no initial estimate); the truth in its
    # frame.
    np.testing.assert_allclose(r.poses, in_frame_of(w.truth[0], w.truth), atol=1e-9)
    np.testing.assert_array_equal(r.landmark_ids, g.landmark_ids)
    expected = np.array([relative_position(w.truth[0], p) for p in w.landmarks_by_id(g.landmark_ids)])
    assert r.landmarks.shape == (6, 2)
    np.testing.assert_allclose(r.landmarks, expected, atol=1e-9)
    for k, lid in enumerate(g.landmark_ids.tolist()):
        assert r.landmark(lid) == tuple(r.landmarks[k])
    with pytest.raises(KeyError):
        r.landmark(5)
    report = r.report
    assert (report["n"], report["m"], report["landmarks"], report["observations"], report["priors"]) == (12, 13, 6, 48, 0)
    assert report["world_frame"] is False
    assert "landmarks=6" in repr(r)
    for array in (r.landmarks, r.landmark_ids, g.landmark_ids, g.landmark_initial, *g.observations.values()):
        assert not array.flags.writeable


def test_landmark_obs_forms_are_equivalent():
    w = World(noise=0.02, seed=1)
    reference = cplsync.solve(w.graph())
    pose, landmark, dx, dy, info = w.landmark_obs()
    full = np.empty((len(pose), 2, 2))
    full[:, 0, 0], full[:, 0, 1], full[:, 1, 0], full[:, 1, 1] = info[:, 0], info[:, 1], info[:, 1], info[:, 2]
    forms = [
        {"pose": pose, "landmark": landmark, "dx": dx, "dy": dy, "information": info},
        [pose.tolist(), landmark.tolist(), dx.tolist(), dy.tolist(), info.tolist()],
        (pose, landmark, dx, dy, full),
        (pose, landmark, dx, dy, [4.0, 0.5, 2.0]),
        (pose, landmark, dx, dy, [[4.0, 0.5], [0.5, 2.0]]),
        w.graph().observations,  # the graph's own view (its "nu" is ignored)
    ]
    for form in forms:
        r = cplsync.solve(w.graph(landmark_obs=form))
        assert r.certified
        assert r.objective == pytest.approx(reference.objective, rel=1e-12)
        np.testing.assert_allclose(r.landmarks, reference.landmarks, rtol=0, atol=1e-9)
    # No information: the identity (nu = 1).
    g = w.graph(landmark_obs=(pose, landmark, dx, dy))
    np.testing.assert_array_equal(g.observations["information"], np.tile([1.0, 0.0, 1.0], (len(pose), 1)))
    np.testing.assert_array_equal(g.observations["nu"], np.ones(len(pose)))
    assert cplsync.solve(w.graph(landmark_obs={"pose": pose, "landmark": landmark, "dx": dx, "dy": dy})).certified


def test_landmark_order_and_initial_positions(tmp_path):
    w = World(noise=0.01, seed=2)
    order = np.sort(w.landmark_id)[::-1]
    initial = np.full((6, 2), np.nan)
    initial[1] = [0.5, -0.25]
    initial[4] = [3.0, 2.0]
    g = w.graph(landmark_ids=order, landmark_initial=initial)
    np.testing.assert_array_equal(g.landmark_ids, order)
    np.testing.assert_array_equal(g.landmark_initial, initial)
    np.testing.assert_array_equal(g.landmarks, initial)  # the alias
    r = cplsync.solve(g)
    np.testing.assert_array_equal(r.landmark_ids, order)
    default = cplsync.solve(w.graph())
    for lid in order.tolist():
        assert r.landmark(lid) == pytest.approx(default.landmark(lid), abs=1e-9)
    # landmark_initial=g.landmark_initial round-trips.
    again = w.graph(landmark_ids=g.landmark_ids, landmark_initial=g.landmark_initial)
    np.testing.assert_array_equal(again.landmark_initial, initial)

    # The graph's file has VERTEX_XY lines for the landmarks with a position only.
    g.write(tmp_path / "g.g2o")
    text = (tmp_path / "g.g2o").read_text()
    assert text.count("VERTEX_XY ") == 2 and text.count("EDGE_SE2_XY ") == 48
    back = cplsync.read(tmp_path / "g.g2o")
    assert back.num_landmarks == 6
    for k, lid in enumerate(back.landmark_ids.tolist()):
        row = initial[list(order).index(lid)]
        np.testing.assert_array_equal(back.landmark_initial[k], row)


def test_result_write_reads_back(tmp_path):
    w = World(noise=0.02, seed=3)
    g = w.graph()
    r = cplsync.solve(g)
    r.write(tmp_path / "out.g2o")
    text = (tmp_path / "out.g2o").read_text()
    assert text.count("VERTEX_SE2 ") == 12 and text.count("VERTEX_XY ") == 6
    assert text.count("EDGE_SE2 ") == 13 and text.count("EDGE_SE2_XY ") == 48
    back = cplsync.read(tmp_path / "out.g2o")
    np.testing.assert_array_equal(back.ids, g.ids)
    np.testing.assert_array_equal(back.landmark_ids, g.landmark_ids)
    np.testing.assert_array_equal(back.initial, r.poses)  # exact numbers
    np.testing.assert_array_equal(back.landmark_initial, r.landmarks)
    for key in ("pose", "landmark", "dx", "dy", "information", "nu"):
        np.testing.assert_array_equal(back.observations[key], g.observations[key])
    again = cplsync.solve(back)
    assert again.certified and again.objective == pytest.approx(r.objective, rel=1e-9)
    # The solution is optimal for the written graph: certified as given.
    assert cplsync.certify(back, back.initial, landmarks=back.landmark_initial).certified

    # PoseGraph.write with given landmark positions (array or dict).
    g.write(tmp_path / "a.g2o", poses=r.poses, landmarks=r.landmarks)
    g.write(tmp_path / "b.g2o", poses=r.poses,
            landmarks={int(k): tuple(p) for k, p in zip(r.landmark_ids, r.landmarks)})
    assert (tmp_path / "a.g2o").read_bytes() == (tmp_path / "out.g2o").read_bytes()
    assert (tmp_path / "b.g2o").read_bytes() == (tmp_path / "out.g2o").read_bytes()
    with pytest.raises(ValueError, match=r"landmarks: expected an array of shape \(6, 2\)"):
        g.write(tmp_path / "c.g2o", landmarks=r.landmarks[:5])


def test_landmark_ids_colliding_with_pose_ids_are_written_as_landmark2(tmp_path):
    w = World(noise=0.01, seed=4)
    pose, _, dx, dy, info = w.landmark_obs()
    g = w.graph(landmark_obs=(pose, w.landmark, dx, dy, info))  # landmark ids 0..5, pose ids 0..11
    r = cplsync.solve(g)
    assert r.certified and r.landmarks.shape == (6, 2)
    r.write(tmp_path / "out.g2o")
    text = (tmp_path / "out.g2o").read_text()
    assert text.count("LANDMARK2 ") == 48 and "EDGE_SE2_XY" not in text
    back = cplsync.read(tmp_path / "out.g2o")
    np.testing.assert_array_equal(back.landmark_ids, g.landmark_ids)
    assert cplsync.solve(back).objective == pytest.approx(r.objective, rel=1e-9)


# ------------------------------------------------------------------------------------------------
# Priors
# ------------------------------------------------------------------------------------------------


def test_position_priors_give_world_frame_poses():
    w = World()
    gps = np.array([0, 4, 8])
    g = w.graph(position_priors=(gps, w.truth[gps, 0], w.truth[gps, 1]))
    assert g.has_priors and "priors=3" in repr(g)
    np.testing.assert_array_equal(g.position_priors["pose"], gps)
    np.testing.assert_array_equal(g.position_priors["information"], np.tile([1.0, 0.0, 1.0], (3, 1)))
    r = cplsync.solve(g)
    assert r.certified and r.world_frame and r.report["world_frame"] is True
    assert r.report["priors"] == 3 and "world_frame=True" in repr(r)
    # No alignment: the truth itself.
    np.testing.assert_allclose(r.poses[:, :2], w.truth[:, :2], atol=1e-9)
    np.testing.assert_allclose(wrap(r.poses[:, 2] - w.truth[:, 2]), 0, atol=1e-9)
    np.testing.assert_allclose(r.landmarks, w.landmarks_by_id(r.landmark_ids), atol=1e-9)

    # With noisy measurements and priors, the poses are near the truth, still without alignment.
    noisy = World(noise=0.01, seed=5)
    rng = np.random.default_rng(6)
    fixes = noisy.truth[gps, :2] + 0.01 * rng.standard_normal((3, 2))
    r = cplsync.solve(noisy.graph(position_priors={"pose": gps, "x": fixes[:, 0], "y": fixes[:, 1],
                                                   "information": np.tile([1e4, 0.0, 1e4], (3, 1))}))
    assert r.certified and r.world_frame
    assert np.abs(r.poses[:, :2] - noisy.truth[:, :2]).max() < 0.2
    assert np.abs(wrap(r.poses[:, 2] - noisy.truth[:, 2])).max() < 0.05
    assert np.abs(r.landmarks - noisy.landmarks_by_id(r.landmark_ids)).max() < 0.2


def test_pose_priors():
    w = World()
    g = cplsync.PoseGraph.from_arrays(w.i, w.j, w.dx, w.dy, w.dtheta,
                                      pose_priors=([3], [w.truth[3, 0]], [w.truth[3, 1]], [w.truth[3, 2]]))
    assert g.has_priors and g.num_landmarks == 0
    prior = g.pose_priors
    assert sorted(prior) == ["information", "kappa", "pose", "tau", "theta", "x", "y"]
    np.testing.assert_array_equal(prior["information"], [[1.0, 0.0, 0.0, 1.0, 0.0, 1.0]])
    assert (prior["kappa"][0], prior["tau"][0]) == (2.0, 1.0)
    r = cplsync.solve(g)
    assert r.certified and r.world_frame
    np.testing.assert_allclose(r.poses[:, :2], w.truth[:, :2], atol=1e-9)
    np.testing.assert_allclose(wrap(r.poses[:, 2] - w.truth[:, 2]), 0, atol=1e-9)
    assert r.landmarks.shape == (0, 2)
    # Information as (k, 6) g2o upper triangles or (k, 3, 3) matrices: the same graph.
    six = np.array([[10.0, 1.0, 0.5, 20.0, 0.2, 30.0]])
    full = np.array([[[10.0, 1.0, 0.5], [1.0, 20.0, 0.2], [0.5, 0.2, 30.0]]])
    a = w.graph(pose_priors=([3], [1.0], [2.0], [0.5], six))
    b = w.graph(pose_priors={"pose": [3], "x": [1.0], "y": [2.0], "theta": [0.5], "information": full})
    np.testing.assert_array_equal(a.pose_priors["information"], six)
    np.testing.assert_array_equal(b.pose_priors["information"], six)
    assert cplsync.solve(a).objective == cplsync.solve(b).objective


def test_pickle_graph_and_result_with_landmarks_and_priors(tmp_path):
    w = World(noise=0.02, seed=7)
    initial = np.full((6, 2), np.nan)
    initial[2] = [1.0, 2.0]
    g = w.graph(landmark_initial=initial, position_priors=([0, 6], [1.0, 2.0], [0.0, -1.0], [2.0, 0.3, 1.0]),
                pose_priors=([5], [0.5], [0.25], [0.1], np.diag([3.0, 3.0, 7.0])))
    back = pickle.loads(pickle.dumps(g))
    assert repr(back) == repr(g)
    np.testing.assert_array_equal(back.landmark_ids, g.landmark_ids)
    np.testing.assert_array_equal(back.landmark_initial, g.landmark_initial)
    for view in ("observations", "position_priors", "pose_priors"):
        a, b = getattr(g, view), getattr(back, view)
        assert sorted(a) == sorted(b)
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    r, rb = cplsync.solve(g, threads=1), cplsync.solve(back, threads=1)
    assert r.objective == rb.objective
    np.testing.assert_array_equal(r.landmarks, rb.landmarks)
    g.write(tmp_path / "a.g2o")
    back.write(tmp_path / "b.g2o")
    assert (tmp_path / "a.g2o").read_bytes() == (tmp_path / "b.g2o").read_bytes()

    result = pickle.loads(pickle.dumps(r))
    np.testing.assert_array_equal(result.landmarks, r.landmarks)
    np.testing.assert_array_equal(result.landmark_ids, r.landmark_ids)
    assert result.world_frame and result.report == r.report and repr(result) == repr(r)
    assert not result.landmarks.flags.writeable
    r.write(tmp_path / "r.g2o")
    result.write(tmp_path / "s.g2o")
    assert (tmp_path / "r.g2o").read_bytes() == (tmp_path / "s.g2o").read_bytes()


# ------------------------------------------------------------------------------------------------
# Bad input and unsupported options
# ------------------------------------------------------------------------------------------------


def test_bad_landmark_input():
    w = World()
    pose, landmark, dx, dy, info = w.landmark_obs()
    k = len(pose)

    def bad(match, **kw):
        with pytest.raises(ValueError, match=match):
            w.graph(**kw)

    bad(r"landmark_obs: dx: expected a one-dimensional array of length 48", landmark_obs=(pose, landmark, dx[:-1], dy))
    bad(r"landmark_obs: pose and landmark differ in length \(48 and 47\)", landmark_obs=(pose, landmark[:-1], dx, dy))
    bad(r"landmark_obs: information: expected an array of shape \(48, 3\)", landmark_obs=(pose, landmark, dx, dy, info[:, :2]))
    bad(r"landmark_obs: information: expected an array of shape \(48, 3\)", landmark_obs=(pose, landmark, dx, dy, info[:5]))
    bad(r"landmark_obs: expected a tuple \(pose, landmark, dx, dy, information\)", landmark_obs=(pose, landmark, dx))
    bad(r"landmark_obs: expected a tuple", landmark_obs=np.zeros((5, k)))
    bad(r'landmark_obs: unknown key "theta"', landmark_obs={"pose": pose, "landmark": landmark, "dx": dx, "dy": dy, "theta": dx})
    bad(r'landmark_obs: no "dy"', landmark_obs={"pose": pose, "landmark": landmark, "dx": dx})
    bad(r"landmark_obs: landmark: landmark ids must be non-negative integers", landmark_obs=(pose, -landmark, dx, dy))
    bad(r"landmark_obs: pose: pose ids must be an integer array", landmark_obs=(pose + 0.5, landmark, dx, dy))
    asymmetric = np.tile([[4.0, 0.5], [0.0, 2.0]], (k, 1, 1))
    bad(r"landmark_obs: information\[0\] is not symmetric", landmark_obs=(pose, landmark, dx, dy, asymmetric))
    not_pd = info.copy()
    not_pd[2] = [1.0, 2.0, 1.0]
    bad(r"landmark_obs\[2\]: information matrix is not positive definite", landmark_obs=(pose, landmark, dx, dy, not_pd))
    nan = dx.copy()
    nan[3] = np.nan
    bad(r"landmark_obs\[3\]: measurement is not finite", landmark_obs=(pose, landmark, nan, dy))
    ids = np.unique(landmark)
    bad(rf"landmark_obs\[0\]: landmark id {landmark[0]} is not in landmark_ids", landmark_ids=ids[ids != landmark[0]])
    bad(rf"landmark_ids: landmark id {ids[0]} appears more than once", landmark_ids=np.r_[ids, ids[:1]])
    bad(r"landmark 99 is never observed", landmark_ids=np.r_[ids, 99])
    bad(r"landmark_obs\[48\]: pose id 50 is not in ids", ids=np.arange(12),
        landmark_obs=(np.r_[pose, 50], np.r_[landmark, landmark[0]], np.r_[dx, 1.0], np.r_[dy, 1.0]))
    bad(r"landmark_initial: expected an array of shape \(6, 2\)", landmark_initial=np.zeros((5, 2)))
    partly = np.full((6, 2), np.nan)
    partly[1, 0] = 1.0
    bad(r"landmark_initial\[1\] \(landmark id \d+\) is not finite", landmark_initial=partly)
    bad(r"position_priors: information: expected an array of shape \(2, 3\)",
        position_priors=([0, 1], [0.0, 1.0], [0.0, 0.0], np.eye(3)))
    bad(r"position_priors: y: expected a one-dimensional array of length 2", position_priors=([0, 1], [0.0, 1.0], [0.0]))
    bad(r"position_priors\[1\]: information matrix is not positive definite",
        position_priors=([0, 1], [0.0, 1.0], [0.0, 0.0], [[1.0, 0.0, 1.0], [1.0, 0.0, -1.0]]))
    bad(r"pose_priors: information: expected an array of shape \(1, 6\)", pose_priors=([0], [0.0], [0.0], [0.0], [1.0, 0.0, 1.0]))
    bad(r"pose_priors: expected a tuple \(pose, x, y, theta, information\)", pose_priors=([0], [0.0], [0.0]))
    bad(r"pose_priors\[0\]: measurement is not finite", pose_priors=([0], [np.inf], [0.0], [0.0]))
    bad(r"position_priors\[0\]: pose id 99 is not in ids", ids=np.arange(12), position_priors=([99], [0.0], [0.0]))
    bad(r"FIX 0 and priors", fixed=0, position_priors=([3], [0.0], [0.0]))
    # A landmark seen from nowhere connected: a disconnected graph.
    bad(r"disconnected", landmark_obs=(np.r_[pose, 40], np.r_[landmark, 5000], np.r_[dx, 1.0], np.r_[dy, 1.0]))


def test_chi2_and_robust_reject_landmarks_and_priors():
    w = World(noise=0.01)
    message = "graphs with landmarks or priors are solved in the isotropic model by least squares only"
    priors_only = cplsync.PoseGraph.from_arrays(w.i, w.j, w.dx, w.dy, w.dtheta, position_priors=([0], [0.0], [0.0]))
    for g in (w.graph(), priors_only):
        with pytest.raises(ValueError, match=message):
            cplsync.solve(g, objective="chi2")
        with pytest.raises(ValueError, match=message):
            cplsync.solve(g, robust="tls")
        with pytest.raises(ValueError, match=message):
            cplsync.certify_chi2(g, cplsync.solve(g).poses)
    # Without landmarks and priors both still work.
    plain = cplsync.PoseGraph.from_arrays(w.i, w.j, w.dx, w.dy, w.dtheta)
    assert cplsync.solve(plain, objective="chi2").chi2_gap is not None


# ------------------------------------------------------------------------------------------------
# certify with landmarks
# ------------------------------------------------------------------------------------------------


def test_certify_with_and_without_landmarks():
    w = World(noise=0.02, seed=8)
    g = w.graph()
    r = cplsync.solve(g)
    best = cplsync.certify(g, r.poses)  # the best landmark positions for the poses
    given = cplsync.certify(g, r.poses, landmarks=r.landmarks)
    by_dict = cplsync.certify(g, r.poses, landmarks={int(k): p for k, p in zip(r.landmark_ids, r.landmarks)})
    for c in (best, given, by_dict):
        assert c.certified
        assert c.objective == pytest.approx(r.objective, rel=1e-9)
        assert c.dual_bound <= c.objective
    assert by_dict.report == given.report
    assert given.report["landmarks"] == 6 and given.report["observations"] == 48

    # Moved landmarks: not optimal, and the gap says by how much at least.
    moved = r.landmarks + 0.5
    c = cplsync.certify(g, r.poses, landmarks=moved)
    assert not c.certified
    assert c.objective > r.objective + 1.0
    assert c.suboptimality_bound >= c.objective - r.objective - 1e-9
    # Without landmarks the moved ones are replaced by the best: certified again.
    assert cplsync.certify(g, r.poses).certified

    # Priors: poses in the world frame.
    gp = w.graph(position_priors=([0, 6], w.truth[[0, 6], 0], w.truth[[0, 6], 1]))
    rp = cplsync.solve(gp)
    assert cplsync.certify(gp, rp.poses, landmarks=rp.landmarks).certified
    assert cplsync.certify(gp, rp.poses).certified
    shifted = rp.poses.copy()
    shifted[:, 0] += 1.0  # the same relative poses, moved away from the priors
    assert not cplsync.certify(gp, shifted).certified

    with pytest.raises(ValueError, match=r"landmarks: expected an array of shape \(6, 2\)"):
        cplsync.certify(g, r.poses, landmarks=r.landmarks[:, :1])
    with pytest.raises(ValueError, match="landmarks: landmark id 3 is not in the graph"):
        cplsync.certify(g, r.poses, landmarks={3: (0.0, 0.0)})
    with pytest.raises(ValueError, match=r"landmarks: no position for landmark id \d+ \(5 of the graph's 6"):
        cplsync.certify(g, r.poses, landmarks={int(r.landmark_ids[0]): (0.0, 0.0)})
    inf = r.landmarks.copy()
    inf[2, 1] = np.inf
    with pytest.raises(ValueError, match=rf"landmarks: the position of landmark id {r.landmark_ids[2]} is not finite"):
        cplsync.certify(g, r.poses, landmarks=inf)
    with pytest.raises(ValueError, match=r"landmarks\[\d+\]: expected \(x, y\)"):
        cplsync.certify(g, r.poses, landmarks={int(k): (0.0, 0.0, 0.0) for k in r.landmark_ids})


# ------------------------------------------------------------------------------------------------
# The bundled landmark datasets (CPL-SLAM's benchmarks, LANDMARK2 records)
# ------------------------------------------------------------------------------------------------


def test_victoria_park_certified():
    g = cplsync.read(DATA / "victoriaPark.g2o")
    assert (g.n, g.m, g.num_landmarks, len(g.observations["pose"])) == (6969, 6968, 151, 3640)
    assert not g.has_priors
    r = cplsync.solve(g)
    assert r.certified and not r.world_frame
    assert r.objective == pytest.approx(466.030492387, rel=1e-6)
    assert r.landmarks.shape == (151, 2) and np.isfinite(r.landmarks).all()
    assert r.report["landmarks"] == 151 and r.report["observations"] == 3640
    for landmarks in (None, r.landmarks):
        c = cplsync.certify(g, r.poses, landmarks=landmarks)
        assert c.certified
        assert c.objective == pytest.approx(466.030492387, rel=1e-6)


@pytest.mark.parametrize("name", ["victoriaPark", "cityTrees10000"])
def test_landmark_dataset_certified_at_reference(name):
    n, m, f_star = REFERENCE[name]
    g = cplsync.read(DATA / f"{name}.g2o")
    assert g.num_landmarks > 0
    assert (g.n + g.num_landmarks, g.m + len(g.observations["pose"])) == (n, m)
    r = cplsync.solve(g)
    assert r.certified, r
    assert r.objective == pytest.approx(f_star, rel=1e-6)
    assert r.lower_bound == pytest.approx(f_star, rel=1e-6)
    assert r.dual_bound <= r.lower_bound * (1 + 1e-12)
    assert r.poses.shape == (g.n, 3) and r.landmarks.shape == (g.num_landmarks, 2)
