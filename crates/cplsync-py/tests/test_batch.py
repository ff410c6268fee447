"""Tests of :func:`cplsync.solve_many` (issue 16, item 5): many graphs on a thread pool, a process
pool and a local ``dask.distributed`` cluster, results in input order and equal to solving one by
one; errors naming the item; progress."""

import io
import os
import pickle
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from dask.distributed import Client, LocalCluster

import cplsync
from cplsync.batch import Progress

REPO = Path(__file__).resolve().parents[3]
DATA = REPO / "data"
# Small bundled graphs (808 to 1728 poses): a few tenths of a second each.
NAMES = ["MIT", "CSAIL", "intel"]


@pytest.fixture(scope="module")
def one_by_one():
    """name -> the result of cplsync.solve(read(name), threads=1)."""
    return {name: cplsync.solve(cplsync.read(DATA / f"{name}.g2o"), threads=1) for name in NAMES}


def same_result(a, b):
    """The same solve: objective, certificate and poses to 1e-12."""
    assert a.certified == b.certified
    assert abs(a.objective - b.objective) <= 1e-12 * abs(b.objective)
    assert abs(a.lower_bound - b.lower_bound) <= 1e-12 * abs(b.lower_bound)
    np.testing.assert_array_equal(a.ids, b.ids)
    np.testing.assert_allclose(a.poses, b.poses, rtol=0, atol=1e-12)


def test_thread_pool_matches_one_by_one(one_by_one):
    paths = [DATA / f"{name}.g2o" for name in NAMES]
    results = cplsync.solve_many(paths, progress=False)
    assert len(results) == len(NAMES)
    for name, result in zip(NAMES, results):
        assert result.certified
        # Each parallel solve uses one thread unless asked otherwise.
        assert result.report["threads"] == 1
        same_result(result, one_by_one[name])


def test_mixed_graphs_and_paths_in_input_order(one_by_one):
    items = [
        cplsync.read(DATA / "intel.g2o"),
        str(DATA / "MIT.g2o"),
        DATA / "CSAIL.g2o",
        cplsync.read(DATA / "MIT.g2o"),
    ]
    results = cplsync.solve_many(items, max_workers=2, progress=False)
    for name, result in zip(["intel", "MIT", "CSAIL", "MIT"], results):
        same_result(result, one_by_one[name])
        assert result.graph.n == one_by_one[name].graph.n


def test_relative_paths_are_resolved_by_the_caller(one_by_one, monkeypatch):
    monkeypatch.chdir(REPO)
    with ThreadPoolExecutor(1) as pool:
        results = cplsync.solve_many(["data/MIT.g2o"], executor=pool, progress=False)
    same_result(results[0], one_by_one["MIT"])


def test_solve_kwargs_and_threads_are_passed():
    graph = cplsync.read(DATA / "MIT.g2o")
    [a, b] = cplsync.solve_many([graph, graph], progress=False, threads=2, max_rank=3)
    assert a.report["threads"] == min(2, os.cpu_count())
    assert a.objective == b.objective
    # One solve at a time on the default pool: all cores, as cplsync.solve.
    [c] = cplsync.solve_many([graph], progress=False)
    cores = cplsync.solve(graph).report["threads"]
    assert c.report["threads"] == cores
    assert [r.report["threads"] for r in cplsync.solve_many([graph] * 2, max_workers=1, progress=False)] == [cores] * 2
    # A given executor: one thread per solve.
    with ThreadPoolExecutor(1) as pool:
        [d] = cplsync.solve_many([graph], pool, progress=False)
    assert d.report["threads"] == 1


def test_process_pool(one_by_one):
    with ProcessPoolExecutor(2) as pool:
        results = cplsync.solve_many([DATA / f"{name}.g2o" for name in NAMES], executor=pool, progress=False)
    for name, result in zip(NAMES, results):
        same_result(result, one_by_one[name])


def test_dask_distributed_cluster(one_by_one):
    # Worker processes (spawned by dask's nanny): the function, the graphs and the results
    # cross process boundaries by pickle, as on a real cluster.
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            items = [DATA / "MIT.g2o", cplsync.read(DATA / "CSAIL.g2o"), str(DATA / "intel.g2o")]
            calls = []
            results = cplsync.solve_many(items, client.get_executor(), progress=lambda d, t: calls.append((d, t)))
            assert len(client.scheduler_info()["workers"]) == 2
    assert calls == [(1, 3), (2, 3), (3, 3)]
    for name, result in zip(NAMES, results):
        assert result.certified
        same_result(result, one_by_one[name])


def test_bad_path_names_it(tmp_path):
    missing = tmp_path / "no_such_graph.g2o"
    with pytest.raises(FileNotFoundError) as info:
        cplsync.solve_many([DATA / "MIT.g2o", missing], progress=False)
    assert str(missing) in str(info.value)
    bad = tmp_path / "bad.g2o"
    bad.write_text("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 nonsense\n")
    with pytest.raises(ValueError) as info:
        cplsync.solve_many([bad], progress=False)
    assert f"{bad}:2" in str(info.value)
    if hasattr(info.value, "__notes__"):
        assert info.value.__notes__ == [f"in cplsync.solve_many: item 0 ({bad})"]


def test_return_exceptions(tmp_path, one_by_one):
    missing = tmp_path / "missing.g2o"
    results = cplsync.solve_many([missing, DATA / "MIT.g2o"], progress=False, return_exceptions=True)
    assert isinstance(results[0], FileNotFoundError) and str(missing) in str(results[0])
    same_result(results[1], one_by_one["MIT"])


def test_bad_arguments():
    with pytest.raises(TypeError, match="item 1 is a int"):
        cplsync.solve_many([DATA / "MIT.g2o", 3])
    # A single path or graph is not iterated (a str by its characters).
    for single in [str(DATA / "MIT.g2o"), DATA / "MIT.g2o", cplsync.read(DATA / "MIT.g2o")]:
        with pytest.raises(TypeError, match=r"not a single .*pass \[item\]"):
            cplsync.solve_many(single)
    with pytest.raises(TypeError, match="progress"):
        cplsync.solve_many([DATA / "MIT.g2o"], progress="yes")
    with pytest.raises(ValueError, match="max_workers"), ThreadPoolExecutor(1) as pool:
        cplsync.solve_many([DATA / "MIT.g2o"], pool, max_workers=2)
    with pytest.raises(ValueError, match="max_rank"):
        cplsync.solve_many([DATA / "MIT.g2o"], progress=False, max_rank=0)
    assert cplsync.solve_many([], progress=False) == []


def test_progress_callable_called_once_per_item():
    calls = []
    graph = cplsync.read(DATA / "MIT.g2o")
    cplsync.solve_many([graph] * 5, progress=lambda done, total: calls.append((done, total)), max_workers=2)
    assert calls == [(k, 5) for k in range(1, 6)]


def test_progress_display():
    lines = io.StringIO()
    graph = cplsync.read(DATA / "MIT.g2o")
    # Not a terminal: count lines.
    progress = Progress(3, stream=lines)
    assert not progress.bar
    cplsync.solve_many([graph] * 3, progress=progress)
    assert lines.getvalue() == "1/3 graphs\n2/3 graphs\n3/3 graphs\n"

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    screen = Terminal()
    bar = Progress(2, stream=screen)
    assert bar.bar
    bar(1, 2)
    bar(2, 2)
    text = screen.getvalue()
    assert text.startswith("\r[" + "#" * 15 + "-" * 15 + "] 1/2 graphs ")
    assert "\r[" + "#" * 30 + "] 2/2 graphs " in text and text.endswith(" s\n")


def test_results_pickle_back():
    # What a cluster sends back: equal after a round trip.
    [r] = cplsync.solve_many([DATA / "MIT.g2o"], progress=False)
    back = pickle.loads(pickle.dumps(r))
    assert back.objective == r.objective and back.certified


def test_the_solve_releases_the_gil():
    # While a solve runs on a worker thread of solve_many, the calling thread keeps running
    # Python: the solve holds no GIL. (Load-independent; the wall-clock speedup of two threads
    # over one, 1.8-1.95x on 2 idle cores, is measured, not asserted: CI machines are shared.)
    import threading

    graph = cplsync.read(DATA / "M3500.g2o")
    done = threading.Event()
    ticks = 0

    def run():
        try:
            cplsync.solve_many([graph, graph], max_workers=1, progress=False)
        finally:
            done.set()

    worker = threading.Thread(target=run)
    start = time.perf_counter()
    worker.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    worker.join()
    seconds = time.perf_counter() - start
    # A solve that held the GIL would let this loop run about once (at its end).
    assert seconds > 0.05 and ticks >= 10, (seconds, ticks)
