"""Tests of trajectory export in the Python package: ``Result.to_trajectory`` / ``Result.to_tum``
(issue 16, item 1), a binding of the library's ``cplsync::io::trajectory``.

Run with pytest after ``pip install crates/cplsync-py``. The CLI-agreement test uses the
``cplsync`` binary (``CPLSYNC_BIN``, else built with cargo; see test_cplsync.py).
"""

import subprocess
from pathlib import Path

import numpy as np
import pytest

import cplsync
from test_cplsync import cli_binary  # noqa: F401  (a pytest fixture)

REPO = Path(__file__).resolve().parents[3]
DATA = REPO / "data"


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


@pytest.fixture(scope="module")
def intel():
    return cplsync.solve(cplsync.read(DATA / "intel.g2o"))


@pytest.fixture(scope="module")
def scattered():
    """A small solved loop with unsorted, non-contiguous ids (one above 2^63)."""
    ids = np.array([10, 3, 7, 2**63 + 5, 42], dtype=np.uint64)
    rng = np.random.default_rng(4)
    dx = np.full(5, 2 * np.sin(np.pi / 5)) + 0.01 * rng.standard_normal(5)  # a noisy pentagon
    dy = 0.01 * rng.standard_normal(5)
    dtheta = np.full(5, 2 * np.pi / 5) + 0.01 * rng.standard_normal(5)
    graph = cplsync.PoseGraph.from_arrays(ids, np.roll(ids, -1), dx, dy, dtheta, ids=ids)
    return cplsync.solve(graph)


def sorted_poses(result):
    """(ids, poses) of a result in increasing id order: the order of every trajectory file."""
    order = np.argsort(result.ids)
    return result.ids[order], result.poses[order]


def read_tum(path):
    rows = np.loadtxt(path, ndmin=2)
    assert rows.shape[1] == 8
    return rows


def yaw_of(qx, qy, qz, qw):
    assert np.all(qx == 0) and np.all(qy == 0)
    return 2 * np.arctan2(qz, qw)


def test_tum_round_trip(intel, tmp_path):
    path = tmp_path / "est.tum"
    intel.to_tum(path)
    rows = read_tum(path)
    ids, poses = sorted_poses(intel)
    assert rows.shape == (intel.graph.n, 8)
    # Without timestamps the time is the id, written as an integer.
    assert np.array_equal(rows[:, 0], ids.astype(float))
    assert path.read_text().splitlines()[5].split()[0] == str(ids[5])
    # Positions are written round-trip exact; z = qx = qy = 0; unit quaternions with qw >= 0.
    assert np.array_equal(rows[:, 1:3], poses[:, :2])
    assert np.all(rows[:, 3] == 0)
    q = rows[:, 4:]
    assert np.all(q[:, 3] >= 0)
    assert np.allclose(np.linalg.norm(q, axis=1), 1, atol=1e-15)
    assert np.max(np.abs(wrap(yaw_of(*q.T) - poses[:, 2]))) <= 1e-12


def test_same_bytes_as_cli_export(intel, cli_binary, tmp_path):  # noqa: F811
    solution = tmp_path / "sol.g2o"
    intel.write(solution)
    times = tmp_path / "t.tsv"
    times.write_text("".join(f"{k} {1e9 + 0.1 * int(k)!r}\n" for k in intel.ids))
    for fmt, stamps in [("tum", None), ("kitti", None), ("csv", None), ("tum", times), ("csv", times)]:
        ours, theirs = tmp_path / f"py.{fmt}", tmp_path / f"cli.{fmt}"
        intel.to_trajectory(ours, fmt, timestamps=stamps)
        args = [str(cli_binary), "export", str(solution), "-o", str(theirs), "--format", fmt]
        if stamps is not None:
            args += ["--timestamps", str(stamps)]
        proc = subprocess.run(args, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        assert ours.read_bytes() == theirs.read_bytes(), (fmt, stamps)


def test_unsorted_ids_and_dict_timestamps(scattered, tmp_path):
    ids, poses = sorted_poses(scattered)
    assert not np.array_equal(scattered.ids, ids)  # the graph's order is not the file's
    times = {int(k): 1.7e9 + 0.001 * n + 1 / 3 for n, k in enumerate(scattered.ids)}
    times[123456] = 5.0  # extra ids are fine
    path = tmp_path / "t.tum"
    scattered.to_trajectory(path, "TUM", timestamps=times)
    lines = path.read_text().splitlines()
    rows = read_tum(path)
    assert [float(line.split()[0]) for line in lines] == [times[int(k)] for k in ids]
    assert np.array_equal(rows[:, 1:3], poses[:, :2])
    assert np.max(np.abs(wrap(yaw_of(*rows[:, 4:].T) - poses[:, 2]))) <= 1e-12

    csv = tmp_path / "t.csv"
    scattered.to_trajectory(csv, "csv", timestamps=times)
    header, *body = csv.read_text().splitlines()
    assert header == "id,timestamp,x,y,theta"
    fields = [line.split(",") for line in body]
    assert [int(f[0]) for f in fields] == [int(k) for k in ids]
    assert [float(f[1]) for f in fields] == [times[int(k)] for k in ids]
    assert np.array_equal(np.array([[float(v) for v in f[2:]] for f in fields]), poses)

    scattered.to_trajectory(csv, "csv")
    assert all(line.split(",")[1] == "" for line in csv.read_text().splitlines()[1:])


def test_timestamps_file(scattered, tmp_path):
    stamps = tmp_path / "times.tsv"
    ids = [int(k) for k in scattered.ids]
    stamps.write_text("# id time\n" + "".join(f"{k}\t{100.25 + n}\r\n" for n, k in enumerate(ids)) + "\n")
    path = tmp_path / "t.tum"
    scattered.to_tum(str(path), timestamps=str(stamps))
    by_id = {k: 100.25 + n for n, k in enumerate(ids)}
    assert list(read_tum(path)[:, 0]) == [by_id[k] for k in sorted(ids)]


def test_kitti(intel, tmp_path):
    path = tmp_path / "k.txt"
    intel.to_trajectory(path, "kitti")
    rows = np.loadtxt(path)
    _, poses = sorted_poses(intel)
    assert rows.shape == (intel.graph.n, 12)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    zero, one = np.zeros_like(c), np.ones_like(c)
    expected = np.stack([c, -s, zero, poses[:, 0], s, c, zero, poses[:, 1], zero, zero, one, zero], axis=1)
    assert np.array_equal(rows, expected)


def assert_untouched(path, content):
    if content is None:
        assert not path.exists(), f"{path} was written"
    else:
        assert path.read_text() == content


@pytest.mark.parametrize("existing", [None, "old content\n"])
def test_bad_input_writes_nothing(scattered, tmp_path, existing):
    out = tmp_path / "out.tum"
    if existing is not None:
        out.write_text(existing)
    ids = sorted(int(k) for k in scattered.ids)
    missing_one = {k: 1.0 for k in ids[1:]}
    bad_file = tmp_path / "bad.tsv"
    bad_file.write_text(f"{ids[0]} 1.0\n{ids[1]} soon\n")
    short_file = tmp_path / "short.tsv"
    short_file.write_text(f"{ids[0]} 1.0\n")
    cases = [
        (dict(format="g2o"), "unknown trajectory format `g2o`: expected one of tum, kitti, csv"),
        (dict(format="kitti", timestamps={k: 1.0 for k in ids}), "KITTI format has no time column"),
        (dict(timestamps=missing_one), f"timestamps: no timestamp for pose {ids[0]}"),
        (dict(timestamps=str(short_file)), f"{short_file}: no timestamp for pose {ids[1]} (and 3 other poses)"),
        (dict(timestamps=bad_file), f"{bad_file}:2: timestamp `soon` is not a number"),
        (dict(timestamps={-1: 0.0}), "dict keys must be pose ids"),
        (dict(timestamps={"a": 0.0}), "dict keys must be pose ids"),
        (dict(timestamps={**{k: 1.0 for k in ids}, ids[2]: float("nan")}), f"timestamps[{ids[2]}]: NaN is not finite"),
        (dict(timestamps={**{k: 1.0 for k in ids}, ids[2]: "noon"}), f"timestamps[{ids[2]}]: expected a number"),
        (dict(timestamps=3.5), "timestamps: expected None, a path"),
        (dict(timestamps=out), "would replace the timestamps file"),
    ]
    for kwargs, message in cases:
        if kwargs.get("timestamps") is out and existing is None:
            continue  # the output must exist to be the timestamps file
        with pytest.raises(ValueError) as error:
            scattered.to_trajectory(out, **kwargs)
        assert message in str(error.value), (kwargs, str(error.value))
        assert_untouched(out, existing)
    with pytest.raises(FileNotFoundError):
        scattered.to_tum(out, timestamps=tmp_path / "nowhere.tsv")
    assert_untouched(out, existing)
    with pytest.raises(FileNotFoundError):
        scattered.to_tum(tmp_path / "no" / "dir.tum")
