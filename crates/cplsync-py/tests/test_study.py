"""The tightness study on a cluster (issue 16, item 5): ``python -m cplsync.study tightness
--scheduler ADDR`` on a local ``dask.distributed`` cluster gives the CLI's trials (all but the
timings), and ``cplsync study tightness --from-trials`` turns them into the CLI's tables.

The CLI is the binary named by ``CPLSYNC_BIN``, or built with cargo (as in test_cplsync.py)."""

import csv
import json
import math
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from dask.distributed import Client, LocalCluster

import cplsync.study
from test_cplsync import cli_binary  # noqa: F401  (a pytest fixture)

REPO = Path(__file__).resolve().parents[3]
SETTINGS = ["--trials", "2", "--rmse", "0.05,0.3", "--poses", "80"]




def table(path, drop=("seconds", "seconds_median")):
    """The rows of a TSV without its timing columns."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f, delimiter="\t"))
    assert rows, path
    return [{k: v for k, v in row.items() if k not in drop} for row in rows]


def test_study_on_a_dask_cluster_equals_the_cli(cli_binary, tmp_path):  # noqa: F811
    ours, theirs = tmp_path / "dask", tmp_path / "cli"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        proc = subprocess.run(
            [sys.executable, "-m", "cplsync.study", "tightness", "--scheduler", cluster.scheduler_address,
             *SETTINGS, "-o", str(ours)],
            capture_output=True, text=True, cwd=tmp_path,
        )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""
    # Count lines (stderr is a pipe), one per graph.
    assert [l for l in proc.stderr.splitlines() if l.endswith("/4 graphs")] == [f"{k}/4 graphs" for k in range(1, 5)]
    assert "rmse 0.05 complex: 2/2 exact" in proc.stderr

    res = subprocess.run([str(cli_binary), "study", "tightness", *SETTINGS, "-o", str(theirs)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    res = subprocess.run([str(cli_binary), "study", "tightness", "--from-trials", str(ours / "trials.json"), "-o", str(ours)],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    # The same graphs (seeds from rmse and trial), the same single-threaded solves: the same
    # rows and summary, to the printed digit, and the same settings.
    assert table(ours / "trials.tsv") == table(theirs / "trials.tsv")
    assert table(ours / "summary.tsv") == table(theirs / "summary.tsv")
    a, b = (json.loads((d / "trials.json").read_text()) for d in (ours, theirs))
    for key in ("rmse", "trials", "poses", "grid", "loop_probability", "tau", "relaxations", "max_rank", "seed"):
        assert a["config"][key] == b["config"][key], key
    assert (ours / "fig3a_success_rate.svg").exists()


def test_tightness_function(tmp_path):
    calls = []
    with ThreadPoolExecutor(2) as pool:
        rows = cplsync.study.tightness(
            rmse=[0.3, 0.05], trials=2, poses=80, relaxations=["matrix", "complex"], executor=pool,
            progress=lambda done, total: calls.append((done, total)), output=tmp_path,
        )
    assert calls == [(k, 4) for k in range(1, 5)]
    # Sorted as the CLI sorts: RMSE, trial, relaxation as listed.
    assert [(r["rmse"], r["trial"], r["relaxation"]) for r in rows] == [
        (rmse, t, relaxation) for rmse in (0.05, 0.3) for t in range(2) for relaxation in ("matrix", "complex")
    ]
    assert all(r["outcome"] in ("exact", "gap", "unverified", "error") for r in rows)
    assert all(r["outcome"] == "exact" for r in rows if r["rmse"] == 0.05)
    # Both relaxations solve the same graph of a trial.
    for k in range(0, len(rows), 2):
        assert rows[k]["seed"] == rows[k + 1]["seed"] and rows[k]["m"] == rows[k + 1]["m"]
        assert math.isclose(rows[k]["rounded_objective"], rows[k + 1]["rounded_objective"], rel_tol=1e-6) or not rows[k]["exact_recovery"]
    written = json.loads((tmp_path / "trials.json").read_text())
    assert written["trials"] == rows and written["config"]["jobs"] == 0


def test_tightness_bad_settings():
    with pytest.raises(ValueError, match="relaxations"):
        cplsync.study.tightness(rmse=[0.1], trials=1, poses=50, relaxations=["quaternion"])
    with pytest.raises(ValueError, match="trials"):
        cplsync.study.tightness(rmse=[0.1], trials=0, poses=50)
    # Checked by the library when the trial runs (on the worker), raised here.
    with pytest.raises(ValueError, match=r"angular RMSEs must be in \(0, 1.8\) rad \(got 2\)"):
        cplsync.study.tightness(rmse=[2.0], trials=1, poses=50, progress=False)
    proc = subprocess.run([sys.executable, "-m", "cplsync.study", "tightness", "--rmse", "0", "-o", "unused"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "angular RMSEs must be in (0, 1.8) rad" in proc.stderr, proc.stderr
