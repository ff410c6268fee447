"""Marginal covariances (issue 16, item 4): Result.covariances()/covariance(), the TSV of the
CLI, and agreement with GTSAM's Marginals on graphs whose information is isotropic, where the
model we solve and a GTSAM graph with the noise model diag(tau, tau, kappa) are the same
problem (README, *Covariances*)."""

import math
import pickle
import subprocess
from pathlib import Path

import gtsam
import numpy as np
import pytest

import cplsync
from test_cplsync import cli_binary  # noqa: F401  (a pytest fixture)

REPO = Path(__file__).resolve().parents[3]
DATA = REPO / "data"


def gtsam_graph_of_our_model(path, gauge, gauge_pose, prior_sigma=1e-6):
    """The GTSAM graph of the model that cplsync solves for a g2o file with isotropic
    information (I11 = I22, no cross terms): BetweenFactorPose2 with information
    diag(tau, tau, kappa), tau = I11 and kappa = 2 I33 (README, Conventions), plus a tight
    prior on the gauge pose (GTSAM needs one; ours is held fixed exactly)."""
    graph = gtsam.NonlinearFactorGraph()
    for line in Path(path).read_text().splitlines():
        f = line.split()
        if not f or f[0] != "EDGE_SE2":
            continue
        i, j = int(f[1]), int(f[2])
        dx, dy, dth, i11, i12, i13, i22, i23, i33 = map(float, f[3:12])
        assert i11 == i22 and i12 == i13 == i23 == 0.0, line
        noise = gtsam.noiseModel.Gaussian.Information(np.diag([i11, i22, 2.0 * i33]))
        graph.add(gtsam.BetweenFactorPose2(i, j, gtsam.Pose2(dx, dy, dth), noise))
    graph.add(gtsam.PriorFactorPose2(gauge, gauge_pose, gtsam.noiseModel.Isotropic.Sigma(3, prior_sigma)))
    return graph


def test_covariances_of_a_bundled_graph():
    graph = cplsync.read(DATA / "intel.g2o")
    result = cplsync.solve(graph)
    cov = result.covariances()
    assert cov is result.covariances(), "computed once and kept"
    assert len(cov) == graph.n and cov.poses.shape == (graph.n, 3, 3) and cov.landmarks.shape == (0, 2, 2)
    np.testing.assert_array_equal(cov.ids, graph.ids)
    assert cov.gauge == int(graph.ids[0])
    assert not cov.pose(cov.gauge).any(), "the gauge pose is held fixed"
    with pytest.raises(ValueError):
        cov.poses[1, 0, 0] = 1.0  # read-only
    for k in (1, 100, graph.n - 1):
        c = cov.poses[k]
        np.testing.assert_array_equal(c, c.T)
        assert np.linalg.eigvalsh(c).min() > 0.0
        id = int(graph.ids[k])
        np.testing.assert_array_equal(result.covariance(id), c)
        # World frame: the position block turned by the pose's heading.
        theta = result.poses[k, 2]
        t = np.array([[math.cos(theta), -math.sin(theta), 0], [math.sin(theta), math.cos(theta), 0], [0, 0, 1]])
        np.testing.assert_allclose(result.covariance(id, frame="world"), t @ c @ t.T, rtol=1e-12, atol=1e-18)
    # Uncertainty grows away from the gauge along the trajectory.
    assert np.trace(cov.poses[-1][:2, :2]) > np.trace(cov.poses[1][:2, :2])
    with pytest.raises(KeyError):
        result.covariance(10**9)
    with pytest.raises(ValueError, match="frame"):
        result.covariance(1, frame="map")
    # Pickled results compute them again, equally.
    again = pickle.loads(pickle.dumps(result)).covariances()
    np.testing.assert_array_equal(again.poses, cov.poses)


def test_the_tsv_is_the_clis(tmp_path, cli_binary):  # noqa: F811
    graph = cplsync.read(DATA / "victoriaPark.g2o")
    result = cplsync.solve(graph)
    cov = result.covariances()
    assert cov.landmarks.shape == (graph.num_landmarks, 2, 2)
    lid = int(graph.landmark_ids[3])
    np.testing.assert_array_equal(cov.landmark(lid), cov.landmarks[3])
    assert np.linalg.eigvalsh(cov.landmark(lid)).min() > 0.0
    ours = tmp_path / "py.tsv"
    cov.write(ours)
    cli = tmp_path / "cli.tsv"
    subprocess.run([cli_binary, "solve", str(DATA / "victoriaPark.g2o"), "--covariances", str(cli)], check=True, capture_output=True)
    assert ours.read_text() == cli.read_text()
    rows = [line.split("\t") for line in ours.read_text().splitlines()[1:]]
    assert len(rows) == graph.n + graph.num_landmarks
    k = 5
    assert rows[k][:2] == ["pose", str(int(graph.ids[k]))]
    c = cov.poses[k]
    assert [float(v) for v in rows[k][2:]] == [c[0, 0], c[0, 1], c[0, 2], c[1, 1], c[1, 2], c[2, 2]]


def test_chi2_results_have_no_model_covariances():
    result = cplsync.solve(cplsync.read(DATA / "intel.g2o"), objective="chi2")
    with pytest.raises(ValueError, match="chi2"):
        result.covariances()


def test_covariances_equal_gtsam_marginals_on_noise_free_data():
    # Exact measurements: every residual is zero, so our exact Hessian, GTSAM's Gauss-Newton
    # one and both charts agree; only GTSAM's gauge prior (sigma 1e-6) separates them.
    rng = np.random.default_rng(3)
    n = 30
    truth = [gtsam.Pose2(rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-3, 3)) for _ in range(n)]
    pairs = [(k, k + 1) for k in range(n - 1)] + [tuple(rng.choice(n, 2, replace=False)) for _ in range(15)]
    i = np.array([p[0] for p in pairs])
    j = np.array([p[1] for p in pairs])
    rel = [truth[a].between(truth[b]) for a, b in pairs]
    tau = rng.uniform(1.0, 50.0, len(pairs))
    kappa = rng.uniform(5.0, 200.0, len(pairs))
    graph = cplsync.PoseGraph.from_arrays(
        i, j, [r.x() for r in rel], [r.y() for r in rel], [r.theta() for r in rel], kappa=kappa, tau=tau
    )
    result = cplsync.solve(graph)
    assert result.certified and result.objective < 1e-12
    cov = result.covariances()
    g = gtsam.NonlinearFactorGraph()
    for e, (a, b) in enumerate(pairs):
        noise = gtsam.noiseModel.Gaussian.Information(np.diag([tau[e], tau[e], kappa[e]]))
        g.add(gtsam.BetweenFactorPose2(int(a), int(b), rel[e], noise))
    values = result.to_gtsam_values()
    g.add(gtsam.PriorFactorPose2(cov.gauge, values.atPose2(cov.gauge), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    marginals = gtsam.Marginals(g, values)
    for id in graph.ids:
        id = int(id)
        if id == cov.gauge:
            continue
        np.testing.assert_allclose(cov.pose(id), marginals.marginalCovariance(id), rtol=1e-6, atol=1e-9)


def test_covariances_agree_with_gtsam_marginals_on_m3500():
    # M3500's information is isotropic: GTSAM with diag(tau, tau, kappa) is our model. At our
    # optimum the two differ only by what the residuals make of the Hessians (GTSAM's
    # Gauss-Newton J^T J and chart vs our exact Hessian): measured 3.1e-3 relative at most over
    # 206 poses (city10000: 9.4e-4), while a convention error (a factor 2 anywhere) is > 5e-2.
    path = DATA / "M3500.g2o"
    graph = cplsync.read(path)
    result = cplsync.solve(graph)
    assert result.certified
    cov = result.covariances()
    values = result.to_gtsam_values()
    g = gtsam_graph_of_our_model(path, cov.gauge, values.atPose2(cov.gauge))
    marginals = gtsam.Marginals(g, values)
    worst = 0.0
    for id in [int(graph.ids[k]) for k in (1, 10, 500, 1700, 2500, 3499)]:
        ours = cov.pose(id)
        theirs = marginals.marginalCovariance(id)
        worst = max(worst, np.abs(ours - theirs).max() / np.abs(theirs).max())
    assert worst < 1e-2, worst
    # And not by accident: the file's own rotation information (kappa = I33, not 2 I33) gives
    # a GTSAM answer far from ours.
    half = gtsam.NonlinearFactorGraph()
    for k in range(g.size() - 1):
        f = g.at(k)
        info = np.linalg.inv(f.noiseModel().covariance())
        info[2, 2] /= 2.0
        half.add(gtsam.BetweenFactorPose2(f.keys()[0], f.keys()[1], f.measured(), gtsam.noiseModel.Gaussian.Information(info)))
    half.add(g.at(g.size() - 1))
    other = gtsam.Marginals(half, values).marginalCovariance(int(graph.ids[2500]))
    assert np.abs(other - cov.pose(int(graph.ids[2500]))).max() > 0.05 * np.abs(other).max()


def test_readme_gtsam_lines(tmp_path):
    # The README's lines: a GTSAM graph to the certified optimum, a covariance, a TUM file.
    graph, values = gtsam.readG2o(str(DATA / "intel.g2o"), False)
    key = 100
    result = cplsync.solve(cplsync.from_gtsam(graph, values))
    covariance = result.covariance(key)
    result.to_tum(str(tmp_path / "estimate.tum"))
    assert result.certified and covariance.shape == (3, 3)
    # The same as from the file (GTSAM keeps square-root information: tau to ~1e-12).
    same = cplsync.solve(cplsync.read(DATA / "intel.g2o")).covariance(key)
    np.testing.assert_allclose(covariance, same, rtol=1e-8)
    rows = (tmp_path / "estimate.tum").read_text().splitlines()
    assert len(rows) == values.size() and rows[key].split()[0] == str(key)
