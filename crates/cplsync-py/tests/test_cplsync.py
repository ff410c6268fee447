"""Tests of the Python package ``cplsync`` (the PyO3 binding of the Rust library).

Run with pytest after ``pip install crates/cplsync-py`` (``crates/cplsync-py/ci.sh`` does both in
a fresh venv). The CLI-agreement test uses the ``cplsync`` binary named by ``CPLSYNC_BIN``, or
builds it with ``cargo build --release -p cplsync-cli`` (honouring ``CARGO_TARGET_DIR``).
"""

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import cplsync

REPO = Path(__file__).resolve().parents[3]
DATA = REPO / "data"


def reference():
    """dataset -> (n, m, f_star) from data/REFERENCE.tsv (for landmark datasets n counts poses
    and landmarks, m every measurement)."""
    table = {}
    for line in (DATA / "REFERENCE.tsv").read_text().splitlines():
        if not line.strip() or line.startswith("#") or line.startswith("dataset\t"):
            continue
        name, n, m, f_star = line.split("\t")
        table[name] = (int(n), int(m), float(f_star))
    return table


REFERENCE = reference()


@pytest.fixture(scope="module")
def solved():
    """Solutions of the bundled datasets, computed once per module (name -> (graph, result))."""
    cache = {}

    def get(name):
        if name not in cache:
            graph = cplsync.read(DATA / f"{name}.g2o")
            cache[name] = (graph, cplsync.solve(graph))
        return cache[name]

    return get


def edge_arrays(path):
    """The EDGE_SE2 lines of a g2o file as numpy arrays (i, j, dx, dy, dtheta, information)."""
    rows = [line.split()[1:] for line in Path(path).read_text().splitlines() if line.startswith("EDGE_SE2")]
    a = np.array(rows, dtype=float)
    i, j = a[:, 0].astype(np.uint64), a[:, 1].astype(np.uint64)
    u = a[:, 5:11]  # I11 I12 I13 I22 I23 I33
    info = np.empty((len(a), 3, 3))
    info[:, 0, 0], info[:, 0, 1], info[:, 0, 2] = u[:, 0], u[:, 1], u[:, 2]
    info[:, 1, 1], info[:, 1, 2], info[:, 2, 2] = u[:, 3], u[:, 4], u[:, 5]
    info[:, 1, 0], info[:, 2, 0], info[:, 2, 1] = u[:, 1], u[:, 2], u[:, 4]
    return i, j, a[:, 2], a[:, 3], a[:, 4], info


def square(information=None, **kw):
    """A 4-pose loop with slightly inconsistent measurements."""
    kw.setdefault("i", np.array([0, 1, 2, 3, 0], dtype=np.int64))
    kw.setdefault("j", np.array([1, 2, 3, 0, 2], dtype=np.int64))
    kw.setdefault("dx", np.array([1.0, 1.02, 0.97, 1.01, 1.0]))
    kw.setdefault("dy", np.array([0.0, 0.01, -0.02, 0.0, 1.0]))
    kw.setdefault("dtheta", np.array([1.57, 1.58, 1.56, 1.575, 3.14]))
    return cplsync.PoseGraph.from_arrays(information=information, **kw)


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


# ------------------------------------------------------------------------------------------------
# Round trips and equivalences
# ------------------------------------------------------------------------------------------------


def test_from_arrays_write_read_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    ids = np.array([10, 3, 7, 2**63 + 5, 42], dtype=np.uint64)
    i = ids[[0, 1, 2, 3, 4, 0]]
    j = ids[[1, 2, 3, 4, 0, 2]]
    m = len(i)
    graph = cplsync.PoseGraph.from_arrays(
        i, j, rng.normal(size=m), rng.normal(size=m), rng.normal(size=m), kappa=3.0, tau=np.full(m, 0.5)
    )
    assert (graph.n, graph.m) == (5, 6)
    np.testing.assert_array_equal(graph.ids, ids)
    assert graph.ids.dtype == np.uint64
    assert np.isnan(graph.initial).all() and graph.initial.shape == (5, 3)

    # Without poses: identity for poses without an initial estimate.
    graph.write(tmp_path / "a.g2o")
    back = cplsync.read(tmp_path / "a.g2o")
    assert (back.n, back.m, back.format) == (graph.n, graph.m, "g2o")
    np.testing.assert_array_equal(back.ids, graph.ids)
    np.testing.assert_array_equal(back.initial, np.zeros((5, 3)))

    # With poses: written at full precision, read back bit for bit; same objective.
    poses = rng.normal(size=(5, 3)) * 1e3
    graph.write(str(tmp_path / "b.g2o"), poses=poses)
    back = cplsync.read(str(tmp_path / "b.g2o"))
    np.testing.assert_array_equal(back.initial, poses)
    assert cplsync.solve(back).objective == pytest.approx(cplsync.solve(graph).objective, rel=1e-12)


def test_ids_fix_the_order_of_poses():
    graph = square(ids=[3, 2, 1, 0])
    np.testing.assert_array_equal(graph.ids, [3, 2, 1, 0])
    default = square()
    np.testing.assert_array_equal(default.ids, [0, 1, 2, 3])
    a, b = cplsync.solve(graph), cplsync.solve(default)
    assert a.objective == pytest.approx(b.objective, rel=1e-10)
    np.testing.assert_array_equal(a.ids, graph.ids)


def test_information_and_kappa_tau_are_equivalent():
    i, j, dx, dy, dtheta, info = edge_arrays(DATA / "intel.g2o")
    kappa = 2 * info[:, 2, 2]
    tau = 2 / np.trace(np.linalg.inv(info[:, :2, :2]), axis1=1, axis2=2)
    with_info = cplsync.solve(cplsync.PoseGraph.from_arrays(i, j, dx, dy, dtheta, information=info))
    with_kt = cplsync.solve(cplsync.PoseGraph.from_arrays(i, j, dx, dy, dtheta, kappa=kappa, tau=tau))
    assert with_info.certified and with_kt.certified
    assert with_info.objective == pytest.approx(with_kt.objective, rel=1e-9)
    # ... and both equal the objective of the file itself.
    from_file = cplsync.solve(cplsync.read(DATA / "intel.g2o"))
    assert with_info.objective == pytest.approx(from_file.objective, rel=1e-9)


def test_identity_information_by_default():
    default = cplsync.solve(square())
    identity = cplsync.solve(square(information=np.eye(3)))
    explicit = cplsync.solve(square(kappa=2.0, tau=1.0))
    assert default.objective > 0
    assert default.objective == pytest.approx(identity.objective, rel=1e-12)
    assert default.objective == pytest.approx(explicit.objective, rel=1e-12)


def test_toro_is_detected(tmp_path):
    path = tmp_path / "loop.graph"
    path.write_text(
        "VERTEX2 0 0 0 0\n"
        "EDGE2 0 1 1 0 1.57 1 0 1 1 0 0\n"
        "EDGE2 1 2 1 0 1.57 1 0 1 1 0 0\n"
        "EDGE2 2 0 1 0 3.14 1 0 1 1 0 0\n"
    )
    graph = cplsync.read(path)
    assert (graph.format, graph.n, graph.m) == ("TORO", 3, 3)
    assert "TORO" in repr(graph)


# ------------------------------------------------------------------------------------------------
# Bad input
# ------------------------------------------------------------------------------------------------


def test_nan_measurement():
    with pytest.raises(ValueError, match="edge 1: measurement is not finite"):
        square(dx=np.array([1.0, np.nan, 1.0, 1.0, 1.0]))


def test_negative_information():
    info = np.tile(np.eye(3), (5, 1, 1))
    info[2] = -np.eye(3)
    with pytest.raises(ValueError, match="edge 2: information matrix is not positive definite"):
        square(information=info)
    with pytest.raises(ValueError, match="weights must be finite and positive"):
        square(kappa=np.array([1.0, 1.0, -1.0, 1.0, 1.0]), tau=1.0)


def test_asymmetric_information():
    info = np.tile(np.eye(3), (5, 1, 1))
    info[4, 0, 1] = 0.5
    with pytest.raises(ValueError, match=r"information\[4\] is not symmetric"):
        square(information=info)


def test_self_loop():
    with pytest.raises(ValueError, match="self-loop on pose 2"):
        square(j=np.array([1, 2, 2, 0, 2]))


def test_disconnected():
    with pytest.raises(ValueError, match="disconnected"):
        cplsync.PoseGraph.from_arrays([0, 2], [1, 3], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0])
    # An id listed in `ids` but in no edge is a component of its own.
    with pytest.raises(ValueError, match="disconnected"):
        square(ids=[0, 1, 2, 3, 99])


def test_mismatched_lengths():
    with pytest.raises(ValueError, match="i and j differ in length"):
        square(j=np.array([1, 2, 3, 0]))
    with pytest.raises(ValueError, match=r"dtheta: expected a one-dimensional array of length m = 5"):
        square(dtheta=np.zeros(4))
    with pytest.raises(ValueError, match=r"tau: expected a scalar or an array of shape \(5,\)"):
        square(kappa=1.0, tau=np.ones(3))


def test_wrong_information_shape():
    with pytest.raises(ValueError, match=r"information: expected an array of shape \(5, 3, 3\)"):
        square(information=np.ones((5, 6)))
    with pytest.raises(ValueError, match=r"information: expected an array of shape \(5, 3, 3\)"):
        square(information=np.tile(np.eye(3), (4, 1, 1)))


def test_bad_ids_and_dtypes():
    with pytest.raises(ValueError, match="non-negative"):
        square(i=np.array([0, 1, 2, 3, -1]))
    with pytest.raises(ValueError, match="integer array"):
        square(i=np.array([0.0, 1.0, 2.0, 3.0, 0.0]))
    with pytest.raises(ValueError, match="real numeric array"):
        square(dx=np.array(["a", "b", "c", "d", "e"]))
    with pytest.raises(ValueError, match="kappa and tau must be given together"):
        square(kappa=1.0)
    with pytest.raises(ValueError, match="not both"):
        square(information=np.eye(3), kappa=1.0, tau=1.0)
    with pytest.raises(ValueError, match="edge 0: pose id 0 is not in ids"):
        square(ids=[1, 2, 3])
    with pytest.raises(ValueError, match="appears more than once"):
        square(ids=[0, 1, 2, 3, 1])
    with pytest.raises(ValueError, match="no measurements"):
        cplsync.PoseGraph.from_arrays([], [], [], [], [])


def test_bad_options_and_pose_arrays(tmp_path):
    graph = square()
    with pytest.raises(ValueError, match="rank must be a positive integer"):
        cplsync.solve(graph, rank=0)
    # Option errors name the Python arguments, not the library's fields.
    with pytest.raises(ValueError, match="max_rank must be at least rank$"):
        cplsync.solve(graph, rank=5, max_rank=3)
    with pytest.raises(ValueError, match=r"^invalid option: tolerance must be finite and positive \(got -1\)"):
        cplsync.solve(graph, tolerance=-1.0)
    with pytest.raises(ValueError, match="tolerance must be finite and positive"):
        cplsync.Incremental(tolerance=float("nan"))
    # A rank beyond any use is clamped (n + 1), not allocated.
    assert cplsync.solve(graph, rank=100000, max_rank=100000).certified
    with pytest.raises(ValueError, match="threads must be a positive integer"):
        cplsync.solve(graph, threads=0)
    with pytest.raises(TypeError):
        cplsync.solve(graph, threads="many")
    with pytest.raises(ValueError, match=r"expected an array of shape \(4, 3\)"):
        cplsync.certify(graph, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="not finite"):
        cplsync.certify(graph, np.full((4, 3), np.nan))
    with pytest.raises(ValueError, match=r"expected an array of shape \(4, 3\)"):
        graph.write(tmp_path / "x.g2o", poses=np.zeros(12))
    assert not (tmp_path / "x.g2o").exists()


def test_malformed_file(tmp_path):
    path = tmp_path / "broken_input.g2o"
    path.write_text(
        "VERTEX_SE2 0 0 0 0\n"
        "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n"
        "EDGE_SE2 1 2 1 zero 0 1 0 0 1 0 1\n"
    )
    with pytest.raises(ValueError) as info:
        cplsync.read(path)
    message = str(info.value)
    assert "broken_input.g2o" in message and "broken_input.g2o:3:" in message, message


def test_disconnected_file(tmp_path):
    path = tmp_path / "two_parts.g2o"
    path.write_text("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 2 3 1 0 0 1 0 0 1 0 1\n")
    with pytest.raises(ValueError, match="two_parts.g2o: the graph is disconnected"):
        cplsync.read(path)


def test_missing_file(tmp_path):
    missing = tmp_path / "no_such_file.g2o"
    with pytest.raises(OSError) as info:
        cplsync.read(missing)
    assert isinstance(info.value, FileNotFoundError)
    assert info.value.filename == str(missing)
    assert "no_such_file.g2o" in str(info.value)


def test_unwritable_output(tmp_path):
    result = cplsync.solve(square())
    with pytest.raises(FileNotFoundError):
        result.write(tmp_path / "no_such_dir" / "out.g2o")
    with pytest.raises(OSError):
        square().write(tmp_path)  # a directory


# ------------------------------------------------------------------------------------------------
# The bundled datasets
# ------------------------------------------------------------------------------------------------


def test_reference_lists_every_dataset():
    assert sorted(p.stem for p in DATA.glob("*.g2o")) == sorted(REFERENCE)


@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_dataset_certified_at_reference(name, solved):
    n, m, f_star = REFERENCE[name]
    graph, result = solved(name)
    # Landmark datasets: n counts poses and landmarks, m every measurement (REFERENCE.tsv).
    assert (graph.n + graph.num_landmarks, graph.m + len(graph.observations["pose"])) == (n, m)
    assert result.certified, result
    assert result.objective == pytest.approx(f_star, rel=1e-6)
    assert result.lower_bound == pytest.approx(f_star, rel=1e-6)
    assert result.dual_bound <= result.lower_bound * (1 + 1e-12)
    # The certificate's guarantee: f - f* <= gap tolerance * f + n * eta.
    assert 0 <= result.suboptimality_bound <= 1e-6 * result.objective + n * result.eta
    assert result.poses.shape == (graph.n, 3) and result.poses.dtype == np.float64
    assert result.landmarks.shape == (graph.num_landmarks, 2)
    np.testing.assert_array_equal(result.ids, graph.ids)


def test_result_fields_and_report(solved):
    graph, r = solved("intel")
    assert set(r.timings) == {"read", "build", "init", "optimize", "verify", "round", "total"}
    assert r.timings["read"] > 0 and r.timings["total"] >= r.timings["read"]
    report = r.report
    for key in ("objective", "lower_bound", "dual_bound", "suboptimality_bound", "lambda_min",
                "lambda_min_lower_bound", "eta", "certified", "rank", "iterations", "levels", "timings"):
        assert key in report, key
    assert report["objective"] == r.objective and report["certified"] is True
    assert report["input"].endswith("intel.g2o") and report["format"] == "g2o"
    assert (report["n"], report["m"]) == (graph.n, graph.m)
    assert r.rank == 1 and r.iterations > 0 and r.eta > 0
    assert r.lambda_min_lower_bound >= -r.eta
    assert r.relative_suboptimality_bound == pytest.approx(r.suboptimality_bound / r.objective)
    assert "certified=True" in repr(r)


def test_threads():
    graph = cplsync.read(DATA / "M3500.g2o")
    one, again, two = (cplsync.solve(graph, threads=t) for t in (1, 1, 2))
    assert one.certified and two.certified
    # Bitwise reproducible for a fixed thread count; equal up to round-off across counts.
    assert one.objective == again.objective
    np.testing.assert_array_equal(one.poses, again.poses)
    assert two.objective == pytest.approx(one.objective, rel=1e-9)
    np.testing.assert_allclose(two.poses[:, :2], one.poses[:, :2], rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", ["MIT", "intel"])
def test_matrix_relaxation_certifies_the_same_optimum(name, solved):
    graph, c = solved(name)
    m = cplsync.solve(graph, relaxation="matrix")
    assert m.certified, m
    assert m.objective == pytest.approx(c.objective, rel=1e-8)
    assert m.lower_bound == pytest.approx(c.lower_bound, rel=1e-8)
    assert m.dual_bound <= m.lower_bound * (1 + 1e-12)
    np.testing.assert_allclose(m.poses[:, :2], c.poses[:, :2], rtol=0, atol=1e-5)
    assert np.max(np.abs(wrap(m.poses[:, 2] - c.poses[:, 2]))) < 1e-6
    # The default is the complex relaxation, bitwise.
    explicit = cplsync.solve(graph, relaxation="complex")
    assert explicit.objective == c.objective
    np.testing.assert_array_equal(explicit.poses, c.poses)


def test_rank1_preconditioners_certify_the_same_optimum():
    graph = cplsync.read(DATA / "M3500.g2o")
    t = cplsync.solve(graph, preconditioner="tangent", threads=1)
    c = cplsync.solve(graph, preconditioner="complex", threads=1)
    a = cplsync.solve(graph, threads=1)
    assert t.certified and c.certified
    assert t.report["tangent_preconditioner"] and not c.report["tangent_preconditioner"]
    # Auto: the complex one below 4000 poses (M3500 has 3500), bitwise.
    assert a.objective == c.objective
    assert t.objective == pytest.approx(c.objective, rel=1e-9)
    assert t.report["inner_iterations"] < c.report["inner_iterations"]
    with pytest.raises(ValueError, match="preconditioner"):
        cplsync.solve(graph, preconditioner="jacobi")


def test_bad_relaxation():
    with pytest.raises(ValueError, match="relaxation"):
        cplsync.solve(square(), relaxation="quaternion")


def test_verbose_prints_summary(capsys):
    cplsync.solve(square(), verbose=True)
    err = capsys.readouterr().err
    assert "rank 1: cost" in err and "    it   1: f " in err and "CERTIFIED globally optimal" in err
    assert "<arrays>: n = 4, m = 5" in err
    cplsync.solve(square())
    assert capsys.readouterr().err == ""


# ------------------------------------------------------------------------------------------------
# Agreement with the CLI
# ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def cli_binary():
    """The `cplsync` binary: $CPLSYNC_BIN, else built with cargo from this repository."""
    env = os.environ.get("CPLSYNC_BIN")
    if env:
        assert Path(env).is_file(), f"CPLSYNC_BIN={env} is not a file"
        return Path(env)
    proc = subprocess.run(
        ["cargo", "build", "--release", "-p", "cplsync-cli", "--message-format=json-render-diagnostics"],
        cwd=REPO, stdout=subprocess.PIPE, check=True, text=True,
    )
    for line in proc.stdout.splitlines():
        message = json.loads(line)
        if message.get("reason") == "compiler-artifact" and message.get("executable"):
            if message["target"]["name"] == "cplsync":
                return Path(message["executable"])
    pytest.fail("cargo did not report the cplsync executable")


def test_agrees_with_cli(cli_binary, tmp_path, solved):
    out, report = tmp_path / "out.g2o", tmp_path / "r.json"
    proc = subprocess.run(
        [str(cli_binary), "solve", str(DATA / "intel.g2o"), "--report", str(report), "-o", str(out)],
        capture_output=True, text=True,
    )
    assert proc.returncode == 0, proc.stderr
    cli = json.loads(report.read_text())
    graph, r = solved("intel")
    assert cli["certified"] is True and r.certified
    assert r.objective == pytest.approx(cli["objective"], rel=1e-9, abs=0)
    assert r.lower_bound == pytest.approx(cli["lower_bound"], rel=1e-9, abs=0)
    cli_graph = cplsync.read(out)
    np.testing.assert_array_equal(cli_graph.ids, graph.ids)
    theirs = cli_graph.initial
    ours = r.poses
    np.testing.assert_allclose(ours[:, :2], theirs[:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(wrap(ours[:, 2] - theirs[:, 2]), 0, rtol=0, atol=1e-9)

    # Result.write writes the same kind of file as `-o`.
    mine = tmp_path / "mine.g2o"
    r.write(mine)
    ours_lines = mine.read_text().splitlines()
    cli_lines = out.read_text().splitlines()
    assert len(ours_lines) == len(cli_lines)
    assert [l for l in ours_lines if not l.startswith("VERTEX")] == [l for l in cli_lines if not l.startswith("VERTEX")]
    np.testing.assert_array_equal(cplsync.read(mine).initial, ours)


# ------------------------------------------------------------------------------------------------
# certify
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["intel", "CSAIL"])
def test_certify_solution(name, solved):
    graph, r = solved(name)
    c = cplsync.certify(graph, r.poses)
    assert c.certified, c
    assert c.objective == pytest.approx(r.objective, rel=1e-9)
    assert c.objective_optimal_translations == pytest.approx(r.objective, rel=1e-6)
    assert 0 <= c.suboptimality_bound <= 1e-6 * c.objective + graph.n * c.eta
    assert c.dual_bound <= c.objective
    assert c.relative_stationarity < 1e-3
    report = c.report
    assert report["certified"] is True and report["n"] == graph.n
    assert "certified=True" in repr(c)


@pytest.mark.parametrize("name", ["intel", "MIT"])
def test_initial_guess_not_certified(name, solved):
    graph, r = solved(name)
    initial = graph.initial
    assert not np.isnan(initial).any()
    c = cplsync.certify(graph, initial)
    assert not c.certified, c
    assert c.objective > 1.5 * r.objective
    assert c.suboptimality_bound > 0.1 * r.objective
    # The dual bound is a lower bound on the optimum whatever the poses.
    assert c.dual_bound <= r.objective * (1 + 1e-9)


def test_missing_initial_estimates_are_nan():
    graph = cplsync.read(DATA / "CSAIL.g2o")
    assert graph.initial.shape == (graph.n, 3) and np.isnan(graph.initial).all()


def test_perturbed_optimum_not_certified(solved):
    graph, r = solved("intel")
    rng = np.random.default_rng(7)
    poses = r.poses.copy()
    poses[:, 2] += rng.normal(scale=0.05, size=graph.n)
    c = cplsync.certify(graph, poses)
    assert not c.certified, c
    assert c.suboptimality_bound > 0
    assert c.objective > r.objective
    assert c.dual_bound <= r.objective * (1 + 1e-9)


# ------------------------------------------------------------------------------------------------
# Process-level behaviour
# ------------------------------------------------------------------------------------------------


def test_one_liner_from_repo_root():
    code = "import cplsync; r = cplsync.solve(cplsync.read('data/intel.g2o')); print(r.certified)"
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "True\n"


def test_gil_released_while_solving():
    graph = cplsync.read(DATA / "city10000.g2o")
    window = {}

    def worker():
        window["start"] = time.perf_counter()
        window["result"] = cplsync.solve(graph)
        window["end"] = time.perf_counter()

    ticks = []
    thread = threading.Thread(target=worker)
    thread.start()
    while thread.is_alive():
        ticks.append(time.perf_counter())
        time.sleep(0.002)
    thread.join()
    assert window["result"].certified
    during = [t for t in ticks if window["start"] < t < window["end"]]
    duration = window["end"] - window["start"]
    # With the GIL held for the whole solve the main thread could not tick at all in that window
    # (except in a switch interval at its edges); released, it ticks about every 2 ms.
    assert len(during) >= 5, (len(during), duration)
    # The ticks cover the window: no gap longer than half of it.
    gaps = np.diff([window["start"], *during, window["end"]])
    assert gaps.max() < 0.5 * duration, (gaps.max(), duration)


# ------------------------------------------------------------------------------------------------
# Ctrl-C
# ------------------------------------------------------------------------------------------------


def city(poses, grid, seed=0, sigma_t=0.05, sigma_r=0.01):
    """A Manhattan-world graph like the CLI's `simulate city` (the binding has no simulator): a
    random walk on a grid x grid lattice (unit steps, turns of +-90 degrees, turned back at the
    border), odometry between consecutive poses and a loop closure between consecutive visits of
    each lattice point, with Gaussian noise."""
    rng = np.random.default_rng(seed)
    x, y, h = (np.empty(poses, dtype=np.int64) for _ in range(3))
    moves = ((1, 0), (0, 1), (-1, 0), (0, -1))
    turns = rng.choice([0, 1, -1], size=poses, p=[0.6, 0.2, 0.2])
    cx = cy = grid // 2
    ch = 0
    for k in range(poses):
        x[k], y[k], h[k] = cx, cy, ch
        ch = (ch + turns[k]) % 4
        if not (0 <= cx + moves[ch][0] < grid and 0 <= cy + moves[ch][1] < grid):
            ch = (ch + 2) % 4
        cx, cy = cx + moves[ch][0], cy + moves[ch][1]
    theta = h * (np.pi / 2)
    cell = x * grid + y
    order = np.lexsort((np.arange(poses), cell))
    same = cell[order[1:]] == cell[order[:-1]]
    li, lj = order[:-1][same], order[1:][same]
    keep = lj - li > 1
    i = np.concatenate([np.arange(poses - 1), li[keep]])
    j = np.concatenate([np.arange(1, poses), lj[keep]])
    c, s = np.cos(theta[i]), np.sin(theta[i])
    ddx, ddy = x[j] - x[i], y[j] - y[i]
    m = len(i)
    dx = c * ddx + s * ddy + rng.normal(scale=sigma_t, size=m)
    dy = -s * ddx + c * ddy + rng.normal(scale=sigma_t, size=m)
    dtheta = theta[j] - theta[i] + rng.normal(scale=sigma_r, size=m)
    info = np.diag([1 / sigma_t**2, 1 / sigma_t**2, 1 / sigma_r**2])
    return cplsync.PoseGraph.from_arrays(i, j, dx, dy, dtheta, information=info)


# The child of test_ctrl_c_interrupts_solve: solves a graph of 3 10^4 poses several times, each
# time printing "solving CASE" and then how the solve ended. Its rotations are noisy enough for
# 17 trust-region iterations, during which the library polls its interrupt check often: on the
# 2 shared cores of the development machine the solve takes 4-5.5 s and the longest time
# between two polls is 0.7-1.3 s (building the data matrices and factoring them for the
# certificate). A City of 10^5..3 10^5 poses would take longer, but the library does not poll
# inside those phases, which then take 2-10 s: see crates/cplsync-py/README.md.
CTRL_C_CHILD = r"""
import signal, sys, time
# A process started from a background job (`cmd &` in a script, nohup) inherits SIGINT ignored,
# and Python then installs no KeyboardInterrupt handler: restore the interactive default.
signal.signal(signal.SIGINT, signal.default_int_handler)
sys.path.insert(0, sys.argv[1])
import numpy as np
import cplsync
from test_cplsync import city, square

graph = city(30_000, 70, sigma_r=0.3)

class Custom(Exception):
    pass

def custom(signum, frame):
    raise Custom("raised by a SIGINT handler")

handled = []

def count(signum, frame):
    handled.append(time.perf_counter())

def run(case, **kw):
    print("solving", case, flush=True)
    start = time.perf_counter()
    try:
        r = cplsync.solve(graph, **kw)
        print("finished", case, r.certified, f"{time.perf_counter() - start:.3f}", flush=True)
    except BaseException as e:
        print("raised", case, type(e).__name__, f"{time.perf_counter() - start:.3f}", flush=True)
    return time.perf_counter()

run("one-thread", threads=1)        # the library polls on the calling thread
run("all-threads")                  # it polls in its pool; the calling thread runs the handlers
signal.signal(signal.SIGINT, custom)
run("custom-handler")
signal.signal(signal.SIGUSR1, count)
start = time.perf_counter()
end = run("handler-that-returns")
print("handled", f"{handled[0] - start:.3f}" if handled else None, f"{end - start:.3f}", flush=True)
signal.signal(signal.SIGINT, signal.default_int_handler)
print("after", cplsync.solve(square()).certified, flush=True)
"""


def test_ctrl_c_interrupts_solve():
    """SIGINT 1 s into a solve of 3 10^4 poses raises KeyboardInterrupt within 2 s (with one
    thread, where the library polls on the calling thread, and with all, where it polls in its
    pool), a custom SIGINT handler's exception propagates instead, a handler that returns does
    not stop the solve but runs while it computes, and the next solve works."""
    proc = subprocess.Popen(
        [sys.executable, "-c", CTRL_C_CHILD, str(Path(__file__).parent)],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    latencies = {}
    try:
        for case, sig, expected in [
            ("one-thread", signal.SIGINT, "raised one-thread KeyboardInterrupt"),
            ("all-threads", signal.SIGINT, "raised all-threads KeyboardInterrupt"),
            ("custom-handler", signal.SIGINT, "raised custom-handler Custom"),
            ("handler-that-returns", signal.SIGUSR1, "finished handler-that-returns True"),
        ]:
            line = proc.stdout.readline()
            assert line.split() == ["solving", case], (line, proc.stderr.read() if not line else "")
            time.sleep(1.0)
            sent = time.perf_counter()
            proc.send_signal(sig)
            line = proc.stdout.readline()
            latency = time.perf_counter() - sent
            # "finished" for a SIGINT case: the solve ended before the signal (a machine much
            # faster than the one this was sized on): the graph must then grow.
            assert line.startswith(expected), (case, line)
            if sig == signal.SIGINT:
                latencies[case] = latency
                assert latency < 2.0, (case, latency)
        line = proc.stdout.readline().split()
        # The SIGUSR1 handler ran while the solve computed (1 s in, promptly), not at its end.
        assert line[0] == "handled" and line[1] != "None", line
        handled, end = float(line[1]), float(line[2])
        assert 1.0 <= handled < 3.0 and handled < end - 0.1, line
        assert proc.stdout.readline() == "after True\n"
        assert proc.wait(timeout=60) == 0, proc.stderr.read()
    finally:
        proc.kill()
        proc.wait()
    print("Ctrl-C latencies (s):", {k: round(v, 3) for k, v in latencies.items()})


# ------------------------------------------------------------------------------------------------
# Options: time_limit, gradient_tolerance, ordering, threads
# ------------------------------------------------------------------------------------------------


def test_time_limit():
    graph = cplsync.read(DATA / "M3500.g2o")
    f_star = REFERENCE["M3500"][2]
    free = cplsync.solve(graph, threads=1)
    assert free.certified and free.halted is None and free.report["halted"] is None
    for limit in (0.0, 1e-3):
        r = cplsync.solve(graph, threads=1, time_limit=limit)
        assert r.halted == "time_limit" and r.report["halted"] == "time_limit", (limit, r)
        assert not r.certified
        assert r.poses.shape == (graph.n, 3) and np.isfinite(r.poses).all()
        # The best poses so far: a valid estimate, not better than the optimum; the bounds stay
        # honest (f* >= dual_bound, here the trivial 0 or what an earlier test proved).
        assert np.isfinite(r.objective) and r.objective >= f_star * (1 - 1e-9)
        assert 0 <= r.dual_bound <= f_star * (1 + 1e-9)
        assert r.suboptimality_bound == pytest.approx(r.objective - r.dual_bound)
    # A generous limit changes nothing, bitwise.
    generous = cplsync.solve(graph, threads=1, time_limit=1e6)
    assert generous.halted is None and generous.certified
    assert generous.objective == free.objective
    np.testing.assert_array_equal(generous.poses, free.poses)
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="time_limit must be non-negative"):
            cplsync.solve(graph, time_limit=bad)


def test_gradient_tolerance():
    graph = cplsync.read(DATA / "intel.g2o")
    default = cplsync.solve(graph)
    loose = cplsync.solve(graph, gradient_tolerance=1e-3)
    # The first level's absolute tolerance is gradient_tolerance * F(Y0) / sqrt(n), from the
    # same start.
    ratio = loose.report["levels"][0]["gradient_tolerance"] / default.report["levels"][0]["gradient_tolerance"]
    assert ratio == pytest.approx(1e4, rel=1e-9)
    assert loose.iterations <= default.iterations
    assert cplsync.solve(graph, gradient_tolerance=1e-7).objective == default.objective
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="gradient_tolerance must be finite and positive"):
            cplsync.solve(graph, gradient_tolerance=bad)


def test_ordering():
    graph = cplsync.read(DATA / "intel.g2o")
    auto, amd, nd = (cplsync.solve(graph, ordering=o, threads=1) for o in ("auto", "amd", "nd"))
    assert amd.certified and nd.certified
    # auto is AMD below 50 000 poses, bitwise; nested dissection gives another factor.
    assert auto.objective == amd.objective and auto.report["factor_nnz"] == amd.report["factor_nnz"]
    assert nd.report["factor_nnz"] != amd.report["factor_nnz"]
    assert nd.objective == pytest.approx(amd.objective, rel=1e-9)
    with pytest.raises(ValueError, match='ordering must be "auto", "amd" or "nd"'):
        cplsync.solve(graph, ordering="metis")


def test_threads_beyond_the_cores_warn():
    import warnings

    graph = square()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cores = cplsync.solve(graph).report["threads"]
        assert 1 <= cores <= os.cpu_count()
        assert cplsync.solve(graph, threads=1).report["threads"] == 1
        assert cplsync.solve(graph, threads=cores).report["threads"] == cores
    with pytest.warns(RuntimeWarning, match=rf"threads=100000 exceeds the {cores} cores of this machine: using {cores}"):
        r = cplsync.solve(graph, threads=100_000)
    assert r.report["threads"] == cores and r.certified


# ------------------------------------------------------------------------------------------------
# Read-only arrays, pickling
# ------------------------------------------------------------------------------------------------


def test_arrays_are_read_only(solved):
    graph, r = solved("intel")
    for array in (r.poses, r.ids, graph.ids, graph.initial):
        assert not array.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 99
    poses = r.poses.copy()
    poses[0, 0] = 99.0
    assert r.poses[0, 0] != 99.0


def same_graph(a, b):
    assert (a.n, a.m, a.name, a.format, a.fixed) == (b.n, b.m, b.name, b.format, b.fixed)
    np.testing.assert_array_equal(a.ids, b.ids)
    np.testing.assert_array_equal(a.initial, b.initial)  # NaN rows compare equal here


def test_pickle_pose_graph(tmp_path):
    import copy
    import pickle

    toro = tmp_path / "loop.graph"
    toro.write_text(
        "VERTEX2 0 0 0 0\n"
        "EDGE2 0 1 1 0 1.57 1 0 1 1 0 0\n"
        "EDGE2 1 2 1 0 1.57 1 0 1 1 0 0\n"
        "EDGE2 2 0 1 0 3.14 1 0 1 1 0 0\n"
    )
    i, j, dx, dy, dtheta, info = edge_arrays(DATA / "intel.g2o")
    ids = np.unique(np.concatenate([i, j]))
    mixed = cplsync.PoseGraph.from_arrays(
        i, j, dx, dy, dtheta, kappa=2 * info[:, 2, 2], tau=np.linspace(0.5, 3.0, len(i)), ids=ids[::-1],
        initial=np.where(np.arange(len(ids))[:, None] % 3 == 0, np.nan, 1.0 + np.arange(3 * len(ids)).reshape(-1, 3)),
        fixed=int(ids[5]),
    )
    for graph in (cplsync.read(DATA / "intel.g2o"), cplsync.read(toro), mixed, square(information=info[:5])):
        for protocol in (2, pickle.HIGHEST_PROTOCOL):
            back = pickle.loads(pickle.dumps(graph, protocol=protocol))
            same_graph(back, graph)
        same_graph(copy.deepcopy(graph), graph)
        # The same problem, bit for bit: the same solve.
        a, b = cplsync.solve(graph, threads=1), cplsync.solve(back, threads=1)
        assert a.objective == b.objective and a.lower_bound == b.lower_bound
        np.testing.assert_array_equal(a.poses, b.poses)
        # ... and the same file.
        graph.write(tmp_path / "a.g2o")
        back.write(tmp_path / "b.g2o")
        assert (tmp_path / "a.g2o").read_bytes() == (tmp_path / "b.g2o").read_bytes()
    with pytest.raises(ValueError, match="another format"):
        cplsync._cplsync._pose_graph_from_state({"version": 99})


def test_pickle_result(tmp_path, solved):
    import pickle

    graph, r = solved("intel")
    halted = cplsync.solve(graph, time_limit=0.0)
    for result in (r, halted):
        back = pickle.loads(pickle.dumps(result))
        for name in ("objective", "lower_bound", "dual_bound", "suboptimality_bound",
                     "relative_suboptimality_bound", "lambda_min", "lambda_min_lower_bound", "eta",
                     "certified", "halted", "rank", "iterations", "timings", "report"):
            a, b = getattr(result, name), getattr(back, name)
            assert a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b)), name
        np.testing.assert_array_equal(back.poses, result.poses)
        np.testing.assert_array_equal(back.ids, result.ids)
        assert not back.poses.flags.writeable
        assert repr(back) == repr(result)
        same_graph(back.graph, result.graph)
        # write() needs the graph: the pickle carries it.
        result.write(tmp_path / "a.g2o")
        back.write(tmp_path / "b.g2o")
        assert (tmp_path / "a.g2o").read_bytes() == (tmp_path / "b.g2o").read_bytes()
    assert pickle.loads(pickle.dumps(halted)).halted == "time_limit"
    # Results of one graph pickled together share one copy of it.
    both = pickle.loads(pickle.dumps([r, halted]))
    assert both[0].graph is both[1].graph
    with pytest.raises(ValueError, match="cannot unpickle this Result"):
        cplsync._cplsync._result_from_state({"version": 1})


@pytest.mark.parametrize("method", ["spawn", "fork"])
def test_solve_in_worker_processes(method, solved):
    """PoseGraphs go to worker processes and Results come back (pickled both ways). With fork,
    the child inherits the memory, not the threads, of a parent that has solved with several
    threads (the binding's solver thread): the child's solve must not wait for that thread."""
    import multiprocessing
    import warnings

    graph, r = solved("intel")
    cplsync.solve(square())  # starts the solver thread when there are several cores
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # 3.12+: fork() of a threaded process
        # On leaving the block the pool is terminated: a hung worker fails the test, not hangs it.
        with multiprocessing.get_context(method).Pool(2) as pool:
            pending = [pool.apply_async(cplsync.solve, (g,)) for g in (graph, square())]
            results = [p.get(timeout=60) for p in pending]
    assert results[0].certified and results[0].objective == pytest.approx(r.objective, rel=1e-9)
    np.testing.assert_array_equal(results[0].ids, graph.ids)
    assert results[1].objective == pytest.approx(cplsync.solve(square()).objective, rel=1e-9)


# ------------------------------------------------------------------------------------------------
# from_arrays(initial=, fixed=), certify by id
# ------------------------------------------------------------------------------------------------


def test_from_arrays_initial_and_fixed(tmp_path):
    file_graph = cplsync.read(DATA / "intel.g2o")
    i, j, dx, dy, dtheta, info = edge_arrays(DATA / "intel.g2o")
    # initial=graph.initial round-trips; the graph is then the file's.
    graph = cplsync.PoseGraph.from_arrays(i, j, dx, dy, dtheta, information=info, initial=file_graph.initial)
    np.testing.assert_array_equal(graph.initial, file_graph.initial)
    assert graph.fixed is None
    assert cplsync.solve(graph).objective == pytest.approx(cplsync.solve(file_graph).objective, rel=1e-12)

    # NaN rows: no estimate. The fixed pose keeps its initial estimate (the gauge); without one
    # it is the first pose that does.
    initial = np.full((4, 3), np.nan)
    initial[0] = [5.0, 5.0, 0.5]
    initial[2] = [10.0, -3.0, 1.0]
    fixed = square(initial=initial, fixed=2)
    assert fixed.fixed == 2
    np.testing.assert_array_equal(fixed.initial, initial)
    r = cplsync.solve(fixed)
    np.testing.assert_allclose(r.poses[2], initial[2], rtol=0, atol=1e-9)
    free = cplsync.solve(square(initial=initial))
    np.testing.assert_allclose(free.poses[0], initial[0], rtol=0, atol=1e-9)
    assert r.objective == pytest.approx(free.objective, rel=1e-9)
    fixed.write(tmp_path / "f.g2o")
    text = (tmp_path / "f.g2o").read_text()
    assert "FIX 2\n" in text
    back = cplsync.read(tmp_path / "f.g2o")
    assert back.fixed == 2

    with pytest.raises(ValueError, match=r"initial: expected an array of shape \(4, 3\)"):
        square(initial=np.zeros((3, 3)))
    partly = initial.copy()
    partly[1] = [1.0, np.nan, 0.0]
    with pytest.raises(ValueError, match=r"initial\[1\] \(pose id 1\) is not finite"):
        square(initial=partly)
    with pytest.raises(ValueError, match="fixed: pose id 99 is not in the graph"):
        square(fixed=99)
    with pytest.raises(ValueError, match="fixed: one pose id only"):
        square(fixed=[1, 2])
    with pytest.raises(ValueError, match="fixed: expected one pose id"):
        square(fixed=-1)


def test_certify_poses_by_id(solved):
    graph, r = solved("intel")
    reference = cplsync.certify(graph, r.poses)
    ids = graph.ids
    by_dict = cplsync.certify(graph, {int(k): tuple(p) for k, p in zip(ids, r.poses)})
    perm = np.random.default_rng(3).permutation(graph.n)
    by_ids = cplsync.certify(graph, r.poses[perm], ids[perm])
    by_keyword = cplsync.certify(graph, r.poses[perm], ids=ids[perm].astype(np.int64))
    for c in (by_dict, by_ids, by_keyword):
        assert c.certified
        assert c.report == reference.report

    with pytest.raises(ValueError, match="pose id 999999 is not in the graph"):
        cplsync.certify(graph, {**{int(k): p for k, p in zip(ids, r.poses)}, 999999: (0, 0, 0)})
    with pytest.raises(ValueError, match="ids: pose id 999999 is not in the graph"):
        cplsync.certify(graph, r.poses, np.where(np.arange(graph.n) == 7, 999999, ids))
    with pytest.raises(ValueError, match=rf"no pose for id {ids[0]} \(1 of the graph's {graph.n} poses missing"):
        cplsync.certify(graph, {int(k): p for k, p in zip(ids[1:], r.poses[1:])})
    with pytest.raises(ValueError, match=rf"ids: pose id {ids[1]} appears more than once"):
        cplsync.certify(graph, r.poses, np.where(np.arange(graph.n) == 0, ids[1], ids))
    with pytest.raises(ValueError, match=r"poses: expected an array of shape \(3, 3\)"):
        cplsync.certify(graph, r.poses, ids[:3])
    with pytest.raises(ValueError, match="ids: not used when poses is a dict"):
        cplsync.certify(graph, {0: (0, 0, 0)}, ids[:1])
    with pytest.raises(ValueError, match=r"poses\[0\]: expected \(x, y, theta\)"):
        cplsync.certify(graph, {0: (0, 0)})
    with pytest.raises(ValueError, match="dict keys must be pose ids"):
        cplsync.certify(graph, {"zero": (0, 0, 0)})


def test_type_stub_matches_the_module():
    """The parameters (names, kinds, defaults) of every function and method in the type stub
    are those of the compiled module, and the stub lists every public name of it."""
    import ast
    import inspect

    import cplsync._cplsync as ext

    stub = ast.parse((Path(cplsync.__file__).parent / "_cplsync.pyi").read_text())

    def parameters(node):
        a = node.args
        positional = a.posonlyargs + a.args
        defaults = [None] * (len(positional) - len(a.defaults)) + list(a.defaults)
        out = [(p.arg, ast.literal_eval(d) if d is not None else inspect.Parameter.empty)
               for p, d in zip(positional, defaults) if p.arg != "self"]
        out += [(p.arg, ast.literal_eval(d) if d is not None else inspect.Parameter.empty)
                for p, d in zip(a.kwonlyargs, a.kw_defaults)]
        return out, [p.arg for p in a.kwonlyargs]

    def runtime(f):
        sig = inspect.signature(f)
        ps = [p for p in sig.parameters.values() if p.name != "self"]
        return ([(p.name, p.default) for p in ps],
                [p.name for p in ps if p.kind is inspect.Parameter.KEYWORD_ONLY])

    checked = 0
    for node in stub.body:
        if isinstance(node, ast.FunctionDef):
            assert parameters(node) == runtime(getattr(ext, node.name)), node.name
            checked += 1
        elif isinstance(node, ast.ClassDef):
            cls = getattr(ext, node.name)
            for item in node.body:
                if isinstance(item, ast.FunctionDef) and not item.name.startswith("__"):
                    decorators = [getattr(d, "id", None) for d in item.decorator_list]
                    if "property" in decorators:
                        continue  # properties: covered by the comparison of names below
                    assert parameters(item) == runtime(getattr(cls, item.name)), (node.name, item.name)
                    checked += 1
            public = {k for k in dir(cls) if not k.startswith("_")}
            stubbed = {i.name for i in node.body if isinstance(i, ast.FunctionDef)}
            dunder = {name for name in stubbed if name.startswith("__")}
            assert all(hasattr(cls, name) for name in dunder), (node.name, dunder)
            assert public == stubbed - dunder, (node.name, public ^ (stubbed - dunder))
    assert checked >= 6
    public = {k for k in dir(ext) if not k.startswith("_")}
    stubbed = {n.name for n in stub.body if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and not n.name.startswith("_")}
    assert public == stubbed, public ^ stubbed


# ------------------------------------------------------------------------------------------------
# The chi-square: Result.chi2, solve(objective="chi2"), certify_chi2
# ------------------------------------------------------------------------------------------------


def g2o_chi2(graph, poses, i, j, dx, dy, dtheta, info):
    """g2o's chi-square sum_e e^T I_e e of `poses` (rows in the order of graph.ids), computed
    here from its definition: e = t2v(Z^-1 X_i^-1 X_j), i.e. e_t = R_z^T (R_i^T (t_j - t_i) -
    t_z) and e_theta = wrap(theta_j - theta_i - theta_z)."""
    index = {int(k): row for row, k in enumerate(graph.ids)}
    pi = poses[[index[int(k)] for k in i]]
    pj = poses[[index[int(k)] for k in j]]
    c, s = np.cos(pi[:, 2]), np.sin(pi[:, 2])
    d = pj[:, :2] - pi[:, :2]
    ux = c * d[:, 0] + s * d[:, 1] - dx
    uy = -s * d[:, 0] + c * d[:, 1] - dy
    cz, sz = np.cos(dtheta), np.sin(dtheta)
    e = np.stack([cz * ux + sz * uy, -sz * ux + cz * uy, wrap(pj[:, 2] - pi[:, 2] - dtheta)], axis=1)
    return float(np.einsum("ei,eij,ej->", e, info, e))


@pytest.fixture(scope="module")
def chi2_solved(solved):
    """name -> (graph, default solve, solve with objective="chi2"), computed once per module."""
    cache = {}

    def get(name):
        if name not in cache:
            graph, default = solved(name)
            cache[name] = (graph, default, cplsync.solve(graph, objective="chi2"))
        return cache[name]

    return get


def check_split(gap):
    """The identities every Chi2Gap satisfies."""
    assert math.isfinite(gap.chi2) and gap.chi2 > 0
    assert 0 <= gap.lower_bound <= gap.chi2
    assert gap.gap == pytest.approx(gap.chi2 - gap.lower_bound, rel=1e-12, abs=0)
    assert gap.relative_gap == pytest.approx(gap.gap / gap.chi2, rel=1e-12, abs=0)
    total = gap.angle_term + gap.dropped_information + gap.minorant_gap
    assert total == pytest.approx(gap.gap, rel=1e-9, abs=1e-9 * gap.chi2)
    # I_e >= diag(a_e, a_e, b_e) and phi^2 >= 4 sin^2(phi / 2): both terms are non-negative.
    assert gap.angle_term >= 0 and gap.dropped_information >= -1e-12 * gap.chi2
    rules = [rule for rule, _ in gap.lower_bounds]
    assert rules and set(rules) <= {"scaled", "adapted"}
    assert all(isinstance(pair, tuple) and len(pair) == 2 for pair in gap.lower_bounds)
    # The bound used is the largest of the minorants', and it is the chosen rule's.
    assert gap.lower_bound == max(bound for _, bound in gap.lower_bounds)
    assert (gap.rule, gap.lower_bound) in gap.lower_bounds
    assert gap.minorant_seconds > 0


@pytest.mark.parametrize("name", ["intel", "CSAIL"])
def test_chi2_of_default_solve(name, solved):
    graph, r = solved(name)
    assert math.isfinite(r.chi2) and r.chi2 > 0
    assert r.chi2_gap is None and r.report["chi2_gap"] is None
    assert r.report["chi2"] == r.chi2
    # g2o's chi-square of the returned poses, as defined (full information matrices, no 1/2).
    expected = g2o_chi2(graph, r.poses, *edge_arrays(DATA / f"{name}.g2o"))
    assert r.chi2 == pytest.approx(expected, rel=1e-9)
    assert f"chi2={r.chi2:.10f}" in repr(r) and "chi2_gap" not in repr(r)


@pytest.mark.parametrize("name", ["intel", "CSAIL"])
def test_chi2_objective(name, chi2_solved):
    """intel's information matrices couple the angle with the translation (two minorants,
    scaled and adapted); CSAIL's are anisotropic but uncoupled (the scaled minorant only)."""
    graph, default, r = chi2_solved(name)
    gap = r.chi2_gap
    assert isinstance(gap, cplsync.Chi2Gap)
    check_split(gap)
    # The refined poses do better on the chi-square than the isotropic optimum, which weighs
    # these anisotropic measurements by two numbers each (intel 46.3 -> 45.0, CSAIL 20158 ->
    # 40.6 on the development machine)...
    assert r.chi2 <= default.chi2 * (1 + 1e-9)
    assert r.chi2 < 0.99 * default.chi2
    assert gap.chi2 == r.chi2
    assert r.chi2 == pytest.approx(g2o_chi2(graph, r.poses, *edge_arrays(DATA / f"{name}.g2o")), rel=1e-9)
    # ... and the lower bound holds for every set of poses: these, the default solve's, the
    # refinement's start.
    assert gap.lower_bound <= default.chi2 and gap.lower_bound <= gap.start_chi2
    assert gap.chi2 <= gap.start_chi2 * (1 + 1e-12)
    rules = [rule for rule, _ in gap.lower_bounds]
    # One certified minorant: adapted where the information couples angle and translation.
    assert rules == (["adapted"] if name == "intel" else ["scaled"])
    assert gap.refine_iterations > 0 and gap.refine_seconds > 0
    # The report, the certificate and the bounds are the chosen minorant's.
    assert r.dual_bound == gap.lower_bound
    assert gap.minorant_certified == r.certified
    assert "minorant" in r.report["objective_model"]
    assert r.poses.shape == (graph.n, 3) and np.isfinite(r.poses).all()
    # The report holds the same numbers; to_dict() every field.
    report = r.report
    assert report["chi2"] == r.chi2
    d = gap.to_dict()
    assert set(d) == {
        "chi2", "lower_bound", "gap", "relative_gap", "angle_term", "dropped_information",
        "minorant_gap", "rule", "lower_bounds", "minorant_certified", "round_off_level", "start_chi2",
        "refine_iterations", "minorant_seconds", "refine_seconds",
    }
    assert {**d, "lower_bounds": [list(p) for p in d["lower_bounds"]]} == report["chi2_gap"]
    for key, value in d.items():
        assert getattr(gap, key) == value, key
    assert repr(gap).startswith(f"Chi2Gap(chi2={gap.chi2:.10f}, lower_bound={gap.lower_bound:.10f}")
    assert f"rule='{gap.rule}'" in repr(gap) and "chi2_gap=" in repr(r)
    with pytest.raises(AttributeError):
        gap.chi2 = 0.0


def test_chi2_objective_isotropic_information():
    """With isotropic information diag(t, t, w) the minorant drops nothing (but the library's
    relative safety shrink of 1e-10 of the weights): the gap is the angle term and the minorant's
    own gap."""
    graph = square(information=np.diag([4.0, 4.0, 9.0]))
    default, r = cplsync.solve(graph), cplsync.solve(graph, objective="chi2")
    gap = r.chi2_gap
    check_split(gap)
    assert 0 <= gap.dropped_information <= 1e-9 * gap.chi2
    assert [rule for rule, _ in gap.lower_bounds] == ["scaled"]
    assert r.chi2 <= default.chi2 * (1 + 1e-9)
    i, j = np.array([0, 1, 2, 3, 0]), np.array([1, 2, 3, 0, 2])
    dx, dy = np.array([1.0, 1.02, 0.97, 1.01, 1.0]), np.array([0.0, 0.01, -0.02, 0.0, 1.0])
    dtheta = np.array([1.57, 1.58, 1.56, 1.575, 3.14])
    info = np.tile(np.diag([4.0, 4.0, 9.0]), (5, 1, 1))
    assert r.chi2 == pytest.approx(g2o_chi2(graph, r.poses, i, j, dx, dy, dtheta, info), rel=1e-9)
    assert default.chi2 == pytest.approx(g2o_chi2(graph, default.poses, i, j, dx, dy, dtheta, info), rel=1e-9)


def test_certify_chi2(chi2_solved):
    graph, default, r = chi2_solved("intel")
    c = cplsync.certify_chi2(graph, default.poses)
    assert isinstance(c, cplsync.Chi2Gap)
    check_split(c)
    assert c.chi2 == pytest.approx(default.chi2, rel=1e-12)
    assert c.lower_bound <= c.chi2
    # No refinement: the poses are taken as they are.
    assert c.start_chi2 == c.chi2 and c.refine_iterations == 0 and c.refine_seconds == 0
    assert [rule for rule, _ in c.lower_bounds] == ["scaled", "adapted"]
    # The bound holds for every set of poses, e.g. those of the chi-square solve; the scaled
    # minorant does not depend on the poses.
    assert c.lower_bound <= r.chi2 * (1 + 1e-12)
    # certify_chi2's scaled bound is below its adapted one here (30.7 against 38-40 measured).
    assert c.lower_bounds[0][1] < c.lower_bounds[1][1] == c.lower_bound
    # Poses given by id (dict, or rows in any order with ids) give the same numbers.
    ids = graph.ids
    perm = np.random.default_rng(5).permutation(graph.n)
    for other in (
        cplsync.certify_chi2(graph, {int(k): tuple(p) for k, p in zip(ids, default.poses)}),
        cplsync.certify_chi2(graph, default.poses[perm], ids[perm], threads=1),
    ):
        assert other.chi2 == pytest.approx(c.chi2, rel=1e-12)
        assert other.lower_bound == pytest.approx(c.lower_bound, rel=1e-9)
    # The chi-square solve's own poses: the chi-square of that Result.
    own = cplsync.certify_chi2(graph, r.poses)
    assert own.chi2 == pytest.approx(r.chi2, rel=1e-12)
    assert own.lower_bound <= own.chi2
    # Poses far from optimal: a large gap, and still the same valid bound below the optimum.
    initial = cplsync.certify_chi2(graph, graph.initial)
    check_split(initial)
    assert initial.chi2 > 1.5 * r.chi2 and initial.gap > 0.3 * initial.chi2
    assert initial.lower_bound <= r.chi2 * (1 + 1e-12)
    assert "Chi2Gap(" in repr(c) and "rule='" in repr(c)

    with pytest.raises(ValueError, match=rf"expected an array of shape \({graph.n}, 3\)"):
        cplsync.certify_chi2(graph, default.poses[:-1])
    with pytest.raises(ValueError, match="finite"):
        cplsync.certify_chi2(graph, np.full((graph.n, 3), np.nan))
    with pytest.raises(ValueError, match="pose id 999999 is not in the graph"):
        cplsync.certify_chi2(graph, default.poses, np.where(np.arange(graph.n) == 7, 999999, ids))
    with pytest.raises(ValueError, match="tolerance must be finite and positive"):
        cplsync.certify_chi2(graph, default.poses, tolerance=0.0)
    with pytest.raises(ValueError, match="threads must be a positive integer"):
        cplsync.certify_chi2(graph, default.poses, threads=0)


def test_bad_objective():
    graph = square()
    for bad in ("bogus", "Chi2", "g2o", ""):
        with pytest.raises(ValueError, match=r'objective must be "isotropic" or "chi2" \(got '):
            cplsync.solve(graph, objective=bad)
    with pytest.raises(TypeError):
        cplsync.solve(graph, objective=2)
    # The default is the isotropic objective, bitwise.
    a, b = cplsync.solve(graph, threads=1), cplsync.solve(graph, objective="isotropic", threads=1)
    assert a.objective == b.objective and a.chi2 == b.chi2 and b.chi2_gap is None
    np.testing.assert_array_equal(a.poses, b.poses)


def test_pickle_chi2(chi2_solved):
    import pickle

    graph, default, r = chi2_solved("intel")
    for result in (default, r):
        back = pickle.loads(pickle.dumps(result))
        assert back.chi2 == result.chi2 and repr(back) == repr(result)
        assert back.report == result.report
        if result.chi2_gap is None:
            assert back.chi2_gap is None
        else:
            assert back.chi2_gap.to_dict() == result.chi2_gap.to_dict()
    gap = pickle.loads(pickle.dumps(r.chi2_gap))
    assert isinstance(gap, cplsync.Chi2Gap) and gap.to_dict() == r.chi2_gap.to_dict()
    assert repr(gap) == repr(r.chi2_gap)
    with pytest.raises(ValueError, match="cannot unpickle this Chi2Gap"):
        cplsync._cplsync._chi2_gap_from_state({"version": 1})


# --- robust: truncated least squares against wrong loop closures ---------------------------


@pytest.fixture(scope="session")
def corrupted_intel(cli_binary, tmp_path_factory):
    """intel with random wrong loop closures at rate 0.3 (`cplsync simulate outliers`), and the
    truth labels."""
    d = tmp_path_factory.mktemp("outliers")
    out, labels = d / "intel_out.g2o", d / "labels.tsv"
    subprocess.run(
        [str(cli_binary), "simulate", "outliers", str(DATA / "intel.g2o"), "-o", str(out), "--rate", "0.3",
         "--kind", "random", "--seed", "2", "--labels", str(labels)],
        check=True, capture_output=True,
    )
    truth = np.loadtxt(labels, skiprows=1, usecols=3).astype(bool)
    return cplsync.read(out), truth


def test_robust_tls_rejects_the_outliers(corrupted_intel):
    graph, truth = corrupted_intel
    clean = cplsync.solve(cplsync.read(DATA / "intel.g2o"))
    r = cplsync.solve(graph, robust="tls")
    assert r.inliers.dtype == bool and r.inliers.shape == (graph.m,)
    np.testing.assert_array_equal(r.inliers, truth)
    assert r.weights.shape == (graph.m,) and np.all((r.weights >= 0) & (r.weights <= 1))
    assert r.certified and abs(r.objective - clean.objective) <= 1e-6 * clean.objective
    robust = r.report["robust"]
    assert robust["kind"] == "tls" and robust["accepted"] == truth.sum()
    assert robust["steps"] and robust["steps"][0]["mu"] == 0.0
    # Least-squares solves have no labels.
    assert clean.inliers is None and clean.weights is None and clean.report["robust"] is None
    # Pickling keeps them.
    import pickle

    back = pickle.loads(pickle.dumps(r))
    np.testing.assert_array_equal(back.inliers, r.inliers)
    np.testing.assert_array_equal(back.weights, r.weights)


def test_robust_weight_floor_keeps_the_labels(corrupted_intel):
    graph, truth = corrupted_intel
    r = cplsync.solve(graph, robust="tls", weight_floor=1e-3)
    np.testing.assert_array_equal(r.inliers, truth)


def test_robust_latched_climbing_keeps_the_labels(corrupted_intel):
    graph, truth = corrupted_intel
    r = cplsync.solve(graph, robust="tls", latch_climbing=True)
    np.testing.assert_array_equal(r.inliers, truth)
    assert r.certified


def test_robust_known_inliers(corrupted_intel):
    graph, truth = corrupted_intel
    wrong = int(np.flatnonzero(~truth)[0])
    r = cplsync.solve(graph, robust="tls", known_inliers=[wrong], calibrate=False)
    assert r.inliers[wrong] and r.weights[wrong] == 1.0 and r.report["robust"]["known_inliers"] == 1


def test_robust_bad_options(corrupted_intel):
    graph, _ = corrupted_intel
    for kwargs, message in [
        (dict(robust="huber"), "robust must be"),
        (dict(robust="tls", inlier_threshold=-1.0), "threshold"),
        (dict(robust="tls", inlier_threshold=float("nan")), "threshold"),
        (dict(robust="tls", inlier_probability=1.5), "inlier_probability"),
        (dict(robust="tls", inlier_threshold=3.0, inlier_probability=0.9), "not both"),
        (dict(robust="tls", known_inliers="all"), "known_inliers"),
        (dict(robust="tls", known_inliers=[graph.m]), "out of range"),
        (dict(robust="tls", known_inliers=[-1]), "out of range"),
        (dict(inlier_threshold=3.0), "need robust"),
        (dict(weight_floor=1e-3), "need robust"),
        (dict(latch_climbing=True), "need robust"),
        (dict(robust="tls", weight_floor=0.0), "weight_floor"),
        (dict(robust="tls", weight_floor=1.5), "weight_floor"),
    ]:
        with pytest.raises(ValueError, match=message):
            cplsync.solve(graph, **kwargs)


def test_ids_out_of_range_are_value_errors():
    # PyO3's own conversion would raise OverflowError for a negative or too large id.
    result = cplsync.solve(square())
    inc = cplsync.Incremental()
    for call in [
        lambda: result.covariance(-1),
        lambda: result.covariances().pose(2**64),
        lambda: inc.add_pose(-1),
        lambda: inc.add_observation(0, -3, 1.0, 0.0),
    ]:
        with pytest.raises(ValueError, match=r"is out of range: ids are integers from 0 to 2\*\*64 - 1"):
            call()
    with pytest.raises(TypeError, match="not a bool"):
        inc.add_pose(True)
    with pytest.raises(ValueError, match="fixed: expected one pose id"):
        square(fixed=True)
    with pytest.raises(KeyError):
        result.covariance(99)
