"""GTSAM both ways (issue 16, item 3): ``cplsync.from_gtsam`` / ``PoseGraph.from_gtsam``,
``Result.to_gtsam_values`` and ``cplsync.certify_gtsam`` (module ``cplsync.gtsam``).

Run with pytest after ``pip install crates/cplsync-py``; gtsam is a test dependency (installed
by ``ci.sh``).
"""

import subprocess
import sys
from pathlib import Path

import gtsam
import numpy as np
import pytest

import cplsync

REPO = Path(__file__).resolve().parents[3]
DATA = REPO / "data"


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def state(graph):
    """The edges of a PoseGraph (its pickle state: i, j, dx, dy, dtheta, information, kappa,
    tau, ...)."""
    return graph.__reduce__()[1][0]


def isotropic_objective(graph, poses):
    """cplsync's objective f (README, Conventions) of ``poses`` ((n, 3) in ``graph.ids`` order)
    for a pose graph without landmarks or priors, computed here from its definition:
    sum kappa |x_i x~_ij - x_j|^2 + tau |rho_j - rho_i - x_i rho~_ij|^2."""
    s = state(graph)
    index = {int(k): n for n, k in enumerate(graph.ids)}
    i = np.array([index[int(k)] for k in s["i"]])
    j = np.array([index[int(k)] for k in s["j"]])
    x = np.exp(1j * poses[:, 2])
    rho = poses[:, 0] + 1j * poses[:, 1]
    rotation = np.abs(x[i] * np.exp(1j * s["dtheta"]) - x[j]) ** 2
    translation = np.abs(rho[j] - rho[i] - x[i] * (s["dx"] + 1j * s["dy"])) ** 2
    return float(np.sum(s["kappa"] * rotation + s["tau"] * translation))


def poses_of(values, ids):
    return np.array([[p.x(), p.y(), p.theta()] for p in (values.atPose2(int(k)) for k in ids)])


@pytest.mark.parametrize("name", ["intel", "MIT", "CSAIL"])
def test_from_gtsam_is_the_file(name):
    """gtsam.readG2o of a file, through from_gtsam, is cplsync.read of it: ids, measurements,
    information, weights and initial estimates to 1e-12 (GTSAM keeps angles as cos/sin and the
    information as its square root R, so a few ulps differ)."""
    path = DATA / f"{name}.g2o"
    ours = cplsync.read(path)
    factors, values = gtsam.readG2o(str(path), is3D=False)
    has_vertices = not np.isnan(ours.initial).all()
    # Without VERTEX_SE2 lines GTSAM makes up initial values (cplsync has none): leave them out.
    theirs = cplsync.PoseGraph.from_gtsam(factors, values if has_vertices else None)
    assert isinstance(theirs, cplsync.PoseGraph)
    assert theirs.n == ours.n and theirs.m == ours.m
    assert np.array_equal(theirs.ids, np.sort(ours.ids))
    a, b = state(ours), state(theirs)
    for key in ("i", "j", "dx", "dy"):
        assert np.array_equal(a[key], b[key]), key
    assert np.max(np.abs(wrap(a["dtheta"] - b["dtheta"]))) <= 1e-12
    scale = np.max(np.abs(a["information"]), axis=1, keepdims=True)
    assert np.max(np.abs(a["information"] - b["information"]) / scale) <= 1e-12
    assert np.max(np.abs(a["kappa"] - b["kappa"]) / a["kappa"]) <= 1e-12
    # tau = 2/trace(inv(I_xy)) amplifies GTSAM's round-off in R^T R by the condition number of
    # I_xy (9e6 on some CSAIL edges): 1e-12 relative, or 1e-14 times that condition number.
    info = a["information"]
    i_xy = np.stack([info[:, [0, 1]], info[:, [1, 3]]], axis=1)
    tolerance = np.maximum(1e-12, 1e-14 * np.linalg.cond(i_xy))
    assert np.all(np.abs(a["tau"] - b["tau"]) / a["tau"] <= tolerance)
    if has_vertices:
        order = np.argsort(ours.ids)
        assert np.max(np.abs(theirs.initial[:, :2] - ours.initial[order, :2])) <= 1e-12
        assert np.max(np.abs(wrap(theirs.initial[:, 2] - ours.initial[order, 2]))) <= 1e-12
    else:
        assert np.isnan(theirs.initial).all()
    if name == "MIT":  # the same optimum (the graphs differ by round-off only)
        r, s = cplsync.solve(ours), cplsync.solve(theirs)
        assert r.certified and s.certified
        assert abs(r.objective - s.objective) <= 1e-9 * r.objective


def test_certify_gtsam_readme_snippet():
    """The README's three lines: GTSAM's Levenberg-Marquardt answer, certified or refuted in
    cplsync's model. Its objective and bounds are checked against cplsync's own optimum, and
    each optimizer is shown to win on its own objective."""
    graph, values = gtsam.readG2o(str(DATA / "intel.g2o"), is3D=False)
    answer = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    certificate = cplsync.certify_gtsam(graph, answer)

    pose_graph = cplsync.from_gtsam(graph, values)
    optimum = cplsync.solve(pose_graph)
    assert optimum.certified
    lm_poses = poses_of(answer, pose_graph.ids)
    # The certificate is of f (the isotropic model) at GTSAM's poses.
    f_lm = isotropic_objective(pose_graph, lm_poses)
    assert abs(certificate.objective - f_lm) <= 1e-9 * f_lm
    assert abs(optimum.objective - isotropic_objective(pose_graph, optimum.poses)) <= 1e-9 * optimum.objective
    # Its bounds are valid: dual_bound <= f* <= f(GTSAM's poses) = dual_bound + suboptimality_bound.
    assert certificate.dual_bound <= optimum.objective * (1 + 1e-9)
    assert certificate.objective >= optimum.objective * (1 - 1e-9)
    assert certificate.suboptimality_bound >= certificate.objective - optimum.objective - 1e-9 * optimum.objective
    # The two objectives differ: GTSAM's answer is worse in f, cplsync's optimum worse in
    # GTSAM's chi-square (graph.error), so GTSAM's answer is refuted with a gap here.
    ours_in_gtsam = optimum.to_gtsam_values()
    assert graph.error(answer) < graph.error(ours_in_gtsam)
    assert optimum.objective < certificate.objective
    assert not certificate.certified
    assert certificate.suboptimality_bound > 0


def loop_graph(keys, noise, seed=0):
    """A GTSAM loop of BetweenFactorPose2 with the given keys (a regular polygon, perturbed
    measurements) and its perturbed initial Values."""
    rng = np.random.default_rng(seed)
    n = len(keys)
    step = 2 * np.sin(np.pi / n)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for k in range(n):
        dx, dy, dtheta = np.array([step, 0, 2 * np.pi / n]) + 0.02 * rng.standard_normal(3)
        graph.add(gtsam.BetweenFactorPose2(keys[k], keys[(k + 1) % n], gtsam.Pose2(dx, dy, dtheta), noise(k)))
        angle = 2 * np.pi * k / n
        values.insert(keys[k], gtsam.Pose2(np.sin(angle) + 0.05, 1 - np.cos(angle), angle + 0.1))
    return graph, values


def test_symbol_keys_noise_models_and_round_trip():
    keys = [gtsam.symbol("x", k) for k in range(6)]
    models = [
        gtsam.noiseModel.Diagonal.Sigmas([0.1, 0.2, 0.05]),
        gtsam.noiseModel.Isotropic.Sigma(3, 0.3),
        gtsam.noiseModel.Unit.Create(3),
        gtsam.noiseModel.Gaussian.Information(np.array([[40.0, 5, 1], [5, 30, 2], [1, 2, 90]])),
    ]
    graph, values = loop_graph(keys, lambda k: models[k % len(models)])
    pose_graph = cplsync.PoseGraph.from_gtsam(graph, values)
    assert list(pose_graph.ids) == sorted(keys)  # the Symbol keys, unchanged
    assert pose_graph.ids.dtype == np.uint64
    s = state(pose_graph)
    for k in range(len(keys)):
        info = models[k % len(models)].information()
        assert np.allclose(s["kappa"][k], 2 * info[2, 2], rtol=1e-14)
        assert np.allclose(s["tau"][k], 2 / np.trace(np.linalg.inv(info[:2, :2])), rtol=1e-14)
    assert np.allclose(pose_graph.initial, poses_of(values, pose_graph.ids), rtol=0, atol=1e-15)

    result = cplsync.solve(pose_graph)
    assert result.certified
    solved = result.to_gtsam_values()
    assert isinstance(solved, gtsam.Values) and solved.size() == len(keys)
    back = poses_of(solved, result.ids)
    assert np.max(np.abs(back[:, :2] - result.poses[:, :2])) <= 1e-12
    assert np.max(np.abs(wrap(back[:, 2] - result.poses[:, 2]))) <= 1e-12
    # Round trip: the Values give the graph back with the optimum as its initial estimate, and
    # cplsync's own optimum, read back from GTSAM, is certified.
    again = cplsync.from_gtsam(graph, solved)
    assert np.max(np.abs(again.initial[:, :2] - result.poses[:, :2])) <= 1e-12
    certificate = cplsync.certify_gtsam(graph, solved)
    assert certificate.certified
    assert abs(certificate.objective - result.objective) <= 1e-9 * result.objective


def test_prior_factor_is_a_pose_prior():
    keys = list(range(5))
    graph, values = loop_graph(keys, lambda k: gtsam.noiseModel.Isotropic.Sigma(3, 0.1), seed=3)
    sigmas = np.array([0.01, 0.02, 0.005])
    graph.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(1.0, 2.0, 0.3), gtsam.noiseModel.Diagonal.Sigmas(sigmas)))
    pose_graph = cplsync.from_gtsam(graph, values)
    assert pose_graph.has_priors and pose_graph.m == 5
    priors = pose_graph.pose_priors
    assert list(priors["pose"]) == [0]
    assert np.allclose([priors["x"][0], priors["y"][0], priors["theta"][0]], [1.0, 2.0, 0.3], rtol=0, atol=1e-15)
    assert np.isclose(priors["kappa"][0], 2 / sigmas[2] ** 2, rtol=1e-14)
    assert np.isclose(priors["tau"][0], 2 / (sigmas[0] ** 2 + sigmas[1] ** 2), rtol=1e-14)
    result = cplsync.solve(pose_graph)
    assert result.certified and result.world_frame
    # In the world frame, pose 0 sits near its prior (the prior is 10x stiffer than the edges).
    assert np.linalg.norm(result.poses[0, :2] - [1.0, 2.0]) < 0.05


def test_landmarks_as_point2():
    ids = np.array([0, 1, 2, 3], dtype=np.uint64)
    graph = cplsync.PoseGraph.from_arrays(
        ids, np.roll(ids, -1), [1, 1, 1, 1], [0, 0, 0, 0], [np.pi / 2] * 4,
        landmark_obs=([0, 2], [100, 100], [0.5, 0.5], [0.5, 0.5]),
    )
    result = cplsync.solve(graph)
    values = result.to_gtsam_values()
    assert values.size() == 5
    assert np.allclose(values.atPoint2(100), result.landmark(100), rtol=0, atol=1e-15)
    assert result.to_gtsam_values(landmarks=False).size() == 4

    clash = cplsync.PoseGraph.from_arrays(
        ids, np.roll(ids, -1), [1, 1, 1, 1], [0, 0, 0, 0], [np.pi / 2] * 4,
        landmark_obs=([0, 2], [3, 3], [0.5, 0.5], [0.5, 0.5]),
    )
    with pytest.raises(ValueError, match="landmark 3 has the id of a pose"):
        cplsync.solve(clash).to_gtsam_values()


def unit(dim):
    return gtsam.noiseModel.Unit.Create(dim)


def test_unsupported_factors_are_listed():
    graph, values = loop_graph(list(range(4)), lambda k: unit(3))
    graph.add(gtsam.BetweenFactorPose3(10, 11, gtsam.Pose3(), unit(6)))
    graph.add(gtsam.BetweenFactorPose3(11, 12, gtsam.Pose3(), unit(6)))
    graph.add(gtsam.PriorFactorPose3(10, gtsam.Pose3(), unit(6)))
    graph.add(gtsam.BetweenFactorPoint2(20, 21, gtsam.Point2(1, 0), unit(2)))
    huber = gtsam.noiseModel.mEstimator.Huber.Create(1.0)
    graph.add(gtsam.BetweenFactorPose2(0, 2, gtsam.Pose2(), gtsam.noiseModel.Robust.Create(huber, unit(3))))
    graph.add(gtsam.BetweenFactorPose2(1, 3, gtsam.Pose2(), gtsam.noiseModel.Constrained.All(3)))
    with pytest.raises(ValueError) as error:
        cplsync.from_gtsam(graph, values)
    message = str(error.value)
    for part in [
        "BetweenFactorPoint2 (1)",
        "BetweenFactorPose3 (2)",
        "PriorFactorPose3 (1)",
        "BetweenFactorPose2 with a robust noise model (Huber) (1)",
        "BetweenFactorPose2 with a constrained noise model (zero sigmas) (1)",
        "3D factors (BetweenFactorPose3, PriorFactorPose3) are not supported",
        "Robust.noise()",
    ]:
        assert part in message, (part, message)


def test_pose3_graph():
    graph = gtsam.NonlinearFactorGraph()
    for k in range(3):
        graph.add(gtsam.BetweenFactorPose3(k, k + 1, gtsam.Pose3(), unit(6)))
    values = gtsam.Values()
    for k in range(4):
        values.insert(k, gtsam.Pose3())
    with pytest.raises(ValueError, match=r"unsupported factors: BetweenFactorPose3 \(3\).*planar.*3D factors"):
        cplsync.certify_gtsam(graph, values)


def test_bad_values():
    keys = [gtsam.symbol("x", k) for k in range(4)]
    graph, values = loop_graph(keys, lambda k: unit(3))
    missing = gtsam.Values()
    for key in keys[:2] + keys[3:]:
        missing.insert(key, values.atPose2(key))
    with pytest.raises(ValueError, match=r"values has no Pose2 for key x2 \(1 of the graph's 4 poses missing"):
        cplsync.from_gtsam(graph, missing)
    with pytest.raises(ValueError, match="values has no Pose2 for key x2"):
        cplsync.certify_gtsam(graph, missing)

    wrong = gtsam.Values(values)
    wrong.erase(keys[1])
    wrong.insert(keys[1], gtsam.Point2(0, 0))
    with pytest.raises(ValueError, match="the value of key x1 is not a Pose2"):
        cplsync.from_gtsam(graph, wrong)

    extra = gtsam.Values(values)
    extra.insert(gtsam.symbol("x", 9), gtsam.Pose2())
    with pytest.raises(ValueError, match="values has key x9, which no factor of the graph uses"):
        cplsync.from_gtsam(graph, extra)

    with pytest.raises(ValueError, match="values .the poses to certify. are needed"):
        cplsync.certify_gtsam(graph, None)
    with pytest.raises(ValueError, match="graph must be a gtsam.NonlinearFactorGraph"):
        cplsync.from_gtsam([], values)
    with pytest.raises(ValueError, match="no measurements|at least one"):
        cplsync.from_gtsam(gtsam.NonlinearFactorGraph())


def test_gtsam_is_optional(monkeypatch):
    """``import cplsync`` does not import gtsam, and without gtsam the functions say what they
    need."""
    code = "import sys, cplsync; assert 'gtsam' not in sys.modules, 'imported gtsam'"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    monkeypatch.setitem(sys.modules, "gtsam", None)  # makes `import gtsam` raise ImportError
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for call in (
        lambda: cplsync.from_gtsam(graph, values),
        lambda: cplsync.PoseGraph.from_gtsam(graph, values),
        lambda: cplsync.certify_gtsam(graph, values),
    ):
        with pytest.raises(ImportError, match="need the gtsam package: pip install gtsam"):
            call()
    result = cplsync.solve(cplsync.read(DATA / "MIT.g2o"))
    with pytest.raises(ImportError, match="pip install gtsam"):
        result.to_gtsam_values()
