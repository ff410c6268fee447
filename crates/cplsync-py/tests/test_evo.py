"""Agreement with evo (issue 16, item 2): evo reads our TUM and KITTI exports, and its APE/RPE
equal ``cplsync eval``'s ATE/RPE.

The exact correspondence (also in the README, "GTSAM and evo"), for planar trajectories
exported as TUM (z = 0, rotation about z), matched by timestamp = id:

* ``cplsync eval``'s ATE (translation and heading RMSE after the best rigid SE(2) alignment of
  the positions, closed-form 2D Umeyama without scale) = evo's APE with
  ``PoseRelation.translation_part`` / ``PoseRelation.rotation_angle_rad`` after
  ``traj_est.align(traj_ref, correct_scale=False)`` (SE(3) Umeyama without scale), **provided
  the 2x2 cross-covariance of the centred positions, sum_k q'_k p'_k^T, has a positive
  determinant**. evo's SE(3) Umeyama may also rotate by pi about a horizontal axis, which
  maps the plane onto itself as a mirror image; it does so when the mirror image fits the
  positions better (determinant < 0, an estimate that is "inside out"). SE(2) has no mirror,
  so there evo's translation APE is smaller than ours and its rotation errors are near pi
  (test_evo_mirrors_where_se2_cannot). Applying cplsync's alignment (the report's
  ``ate.alignment``) with evo's ``transform`` instead of evo's Umeyama gives our ATE always.
* ``cplsync eval``'s RPE (consecutive ids) = evo's RPE with ``delta=1``, ``delta_unit=frames``
  (consecutive frames) and the same two relations, when the ids are contiguous (then frames in
  time order are consecutive ids; with gaps, evo pairs across a gap and ``cplsync eval`` skips
  it). evo's rotation error is the angle of the SO(3) log, |wrap(dtheta_est - dtheta_ref)| for
  rotations about z: the same squares as ours.

Run with pytest after ``pip install crates/cplsync-py``; evo is a test dependency (installed by
``ci.sh``). The ``cplsync`` binary comes from ``CPLSYNC_BIN`` or cargo (see test_cplsync.py).
"""

import copy
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from evo.core import metrics, sync
from evo.core.metrics import PoseRelation, StatisticsType, Unit
from evo.tools import file_interface

import cplsync
from test_cplsync import cli_binary  # noqa: F401  (a pytest fixture)

REPO = Path(__file__).resolve().parents[3]
DATA = REPO / "data"
TOLERANCE = 1e-9


def close(a, b):
    """Equal to 1e-9, relative to the larger magnitude (absolute below 1)."""
    return abs(a - b) <= TOLERANCE * max(1.0, abs(a), abs(b))


def run(cli, *args):
    proc = subprocess.run([str(cli), *map(str, args)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return proc


def evo_errors(ref_path, est_path, alignment=None):
    """evo's APE (after ``alignment``, a 4x4 matrix; None: evo's Umeyama without scale) and RPE
    (delta = 1 frame) RMSEs of the TUM files, and the alignment used."""
    ref = file_interface.read_tum_trajectory_file(str(ref_path))
    est = file_interface.read_tum_trajectory_file(str(est_path))
    ref, est = sync.associate_trajectories(ref, est)
    aligned = copy.deepcopy(est)
    if alignment is None:
        rotation, translation, scale = aligned.align(ref, correct_scale=False)
        assert scale == 1.0
        alignment = np.eye(4)
        alignment[:3, :3], alignment[:3, 3] = rotation, translation
    else:
        aligned.transform(alignment)
    out = {"alignment": alignment, "n": ref.num_poses}
    for name, relation in [("t", PoseRelation.translation_part), ("r", PoseRelation.rotation_angle_rad)]:
        ape = metrics.APE(relation)
        ape.process_data((ref, aligned))
        out[f"ape_{name}"] = ape.get_statistic(StatisticsType.rmse)
        rpe = metrics.RPE(relation, delta=1, delta_unit=Unit.frames, all_pairs=False)
        rpe.process_data((ref, est))
        out[f"rpe_{name}"] = rpe.get_statistic(StatisticsType.rmse)
        out["rpe_pairs"] = len(rpe.error)
    return out


def se2_matrix(alignment):
    """The report's alignment (theta, tx, ty) as a 4x4 rotation about z and translation."""
    c, s = np.cos(alignment["theta"]), np.sin(alignment["theta"])
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:2, 3] = alignment["tx"], alignment["ty"]
    return m


def cross_covariance_det(estimate, reference):
    p = estimate[:, :2] - estimate[:, :2].mean(axis=0)
    q = reference[:, :2] - reference[:, :2].mean(axis=0)
    return np.linalg.det(q.T @ p)


@pytest.mark.parametrize("name", ["intel", "MIT"])
def test_evo_agrees_with_eval(name, cli_binary, tmp_path):  # noqa: F811
    graph = cplsync.read(DATA / f"{name}.g2o")
    result = cplsync.solve(graph)
    solution, estimate, reference, report = (tmp_path / f for f in ("sol.g2o", "est.tum", "ref.tum", "r.json"))
    result.write(solution)
    result.to_tum(estimate)
    # The reference: the file's own initial estimate (its VERTEX_SE2 lines), exported by the CLI.
    run(cli_binary, "export", DATA / f"{name}.g2o", "-o", reference, "--format", "tum")
    run(cli_binary, "eval", solution, DATA / f"{name}.g2o", "--report", report)
    ours = json.loads(report.read_text())

    # The preconditions of the correspondence (module documentation).
    ids = np.sort(graph.ids)
    assert np.array_equal(ids, np.arange(ids[0], ids[0] + graph.n, dtype=np.uint64)), "ids not contiguous"
    assert cross_covariance_det(result.poses, graph.initial) > 0

    evo = evo_errors(reference, estimate)
    assert evo["n"] == ours["ate"]["poses"] == graph.n
    assert evo["rpe_pairs"] == ours["rpe"]["pairs"] == graph.n - 1
    a = ours["ate"]["alignment"]
    assert np.allclose(evo["alignment"], se2_matrix(a), rtol=0, atol=TOLERANCE)
    comparisons = {
        "ATE translation": (evo["ape_t"], ours["ate"]["translation_rmse"]),
        "ATE rotation": (evo["ape_r"], ours["ate"]["rotation_rmse"]),
        "RPE translation": (evo["rpe_t"], ours["rpe"]["translation_rmse"]),
        "RPE rotation": (evo["rpe_r"], ours["rpe"]["rotation_rmse"]),
    }
    for what, (theirs, mine) in comparisons.items():
        assert mine > 0, what  # a comparison of zeros would prove nothing
        assert close(theirs, mine), f"{name} {what}: evo {theirs!r}, cplsync eval {mine!r}"


def test_evo_mirrors_where_se2_cannot(cli_binary, tmp_path):  # noqa: F811
    """An estimate that is the mirror image of the reference (y -> -y, theta -> -theta): evo's
    SE(3) Umeyama aligns it exactly by a rotation of pi about the x axis (translation APE 0,
    every rotation error pi); the best SE(2) alignment cannot, and cplsync eval reports the
    residual. With cplsync's alignment applied in evo, evo's APE is ours again."""
    graph = cplsync.read(DATA / "intel.g2o")
    reference = graph.initial
    mirrored = reference * [1, -1, -1]
    assert cross_covariance_det(mirrored, reference) < 0
    est_g2o, est_tum, ref_tum, report = (tmp_path / f for f in ("m.g2o", "m.tum", "ref.tum", "r.json"))
    graph.write(est_g2o, poses=mirrored)
    run(cli_binary, "export", est_g2o, "-o", est_tum, "--format", "tum")
    run(cli_binary, "export", DATA / "intel.g2o", "-o", ref_tum, "--format", "tum")
    run(cli_binary, "eval", est_g2o, DATA / "intel.g2o", "--report", report)
    ours = json.loads(report.read_text())["ate"]

    evo = evo_errors(ref_tum, est_tum)
    assert np.isclose(evo["alignment"][2, 2], -1)  # z flipped: a rotation about a horizontal axis
    assert evo["ape_t"] <= 1e-9 * ours["translation_rmse"]
    assert ours["translation_rmse"] > 1.0  # metres: intel spans about 40 m
    assert close(evo["ape_r"], np.pi)

    evo_se2 = evo_errors(ref_tum, est_tum, alignment=se2_matrix(ours["alignment"]))
    assert close(evo_se2["ape_t"], ours["translation_rmse"])
    assert close(evo_se2["ape_r"], ours["rotation_rmse"])


def test_evo_reads_our_exports(tmp_path):
    """evo reads our TUM and KITTI files to the same poses (z = 0, rotation about z) to 1e-9."""
    result = cplsync.solve(cplsync.read(DATA / "MIT.g2o"))
    order = np.argsort(result.ids)
    ids, poses = result.ids[order], result.poses[order]
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    expected = np.tile(np.eye(4), (len(ids), 1, 1))
    expected[:, 0, 0], expected[:, 0, 1], expected[:, 1, 0], expected[:, 1, 1] = c, -s, s, c
    expected[:, 0, 3], expected[:, 1, 3] = poses[:, 0], poses[:, 1]

    tum, kitti = tmp_path / "est.tum", tmp_path / "est.kitti"
    times = {int(k): 1.6e9 + 0.05 * n for n, k in enumerate(ids)}
    result.to_tum(tum, timestamps=times)
    result.to_trajectory(kitti, "kitti")
    for path, read in [(tum, file_interface.read_tum_trajectory_file), (kitti, file_interface.read_kitti_poses_file)]:
        trajectory = read(str(path))
        se3 = np.array(trajectory.poses_se3)
        assert se3.shape == expected.shape
        assert np.max(np.abs(se3 - expected)) <= TOLERANCE, path.name
        yaw = np.arctan2(se3[:, 1, 0], se3[:, 0, 0])
        assert np.max(np.abs((yaw - poses[:, 2] + np.pi) % (2 * np.pi) - np.pi)) <= TOLERANCE
    assert np.array_equal(file_interface.read_tum_trajectory_file(str(tum)).timestamps, [times[int(k)] for k in ids])


def test_readme_evo_plot_lines(tmp_path, monkeypatch):
    # The README's lines from a result to an evo plot (matplotlib without a display).
    import matplotlib

    matplotlib.use("Agg")
    monkeypatch.setenv("HOME", str(tmp_path))  # evo writes its settings file under ~/.evo
    import matplotlib.pyplot as plt
    from evo.tools import plot

    result = cplsync.solve(cplsync.read(DATA / "intel.g2o"))
    tum, png = tmp_path / "estimate.tum", tmp_path / "estimate.png"
    result.to_tum(tum)
    trajectory = file_interface.read_tum_trajectory_file(str(tum))
    fig = plt.figure()
    plot.traj(plot.prepare_axis(fig, plot.PlotMode.xy), plot.PlotMode.xy, trajectory, label="cplsync")
    fig.savefig(png)
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    np.testing.assert_array_equal(trajectory.positions_xyz[:, :2], result.poses[:, :2])
