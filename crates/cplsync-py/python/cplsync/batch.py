"""Many graphs at once: :func:`solve_many` on a thread pool, a process pool or a cluster.

The Rust solve releases the GIL, so the default thread pool solves graphs in parallel in one
process. Any :class:`concurrent.futures.Executor` works instead: a ``ProcessPoolExecutor``, a
``dask.distributed`` client's ``client.get_executor()``, loky, ``mpi4py.futures``, Ray through
a small Executor over ``ObjectRef.future()``. What is shipped to
the workers is the module-level function :func:`_solve_item` (pickled by reference: the workers
need ``cplsync`` installed), the item (a pickled :class:`PoseGraph`, or a path that the worker
reads) and the keyword arguments of :func:`cplsync.solve`; what comes back is a pickled
:class:`Result`.
"""

import concurrent.futures as cf
import os
import sys
import time
from typing import Any, Callable, Iterable, List, Optional, Sequence, Union

from ._cplsync import PoseGraph, Result, read, solve

__all__ = ["solve_many", "Progress"]

_Item = Union[PoseGraph, str, "os.PathLike[str]"]
_ProgressArg = Union[None, bool, Callable[[int, int], Any]]


def _solve_item(item: _Item, solve_kwargs: dict) -> Result:
    """Solves one item of :func:`solve_many` (the function the workers run): a PoseGraph as
    given, a path read with :func:`cplsync.read` first."""
    graph = item if isinstance(item, PoseGraph) else read(item)
    return solve(graph, **solve_kwargs)


def _describe(index: int, item: _Item) -> str:
    """``item 3 (data/intel.g2o)``: how errors name an item of :func:`solve_many`."""
    if isinstance(item, PoseGraph):
        return f"item {index} (PoseGraph {item.name!r}, {item.n} poses)"
    return f"item {index} ({os.fspath(item)})"


def _available_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


class Progress:
    """The progress display of :func:`solve_many` (and of :func:`cplsync.study.tightness`): on
    a terminal (``stream.isatty()``), one bar redrawn in place, ``[#####-----] 3/12 graphs
    4.1 s``; otherwise one count line per finished item, ``3/12 graphs``. Writes to ``stream``
    (default ``sys.stderr``) only; never to stdout.

    Args:
        total: the number of items.
        unit: what is counted (``"graphs"``).
        stream: a text stream (default ``sys.stderr``).
        bar: draw a bar (True), count lines (False) or decide by ``stream.isatty()`` (None).
    """

    WIDTH = 30

    def __init__(self, total: int, unit: str = "graphs", stream: Any = None, bar: Optional[bool] = None) -> None:
        self.total = total
        self.unit = unit
        self.stream = sys.stderr if stream is None else stream
        if bar is None:
            isatty = getattr(self.stream, "isatty", None)
            bar = bool(isatty and isatty())
        self.bar = bar
        self.done = 0
        self.start = time.monotonic()

    def update(self, done: int, total: int) -> None:
        """Shows that ``done`` of ``total`` items are finished (the progress callable's
        signature)."""
        self.done, self.total = done, total
        if self.bar:
            filled = self.WIDTH * done // max(total, 1)
            bar = "#" * filled + "-" * (self.WIDTH - filled)
            seconds = time.monotonic() - self.start
            end = "\n" if done >= total else ""
            self.stream.write(f"\r[{bar}] {done}/{total} {self.unit} {seconds:.1f} s{end}")
        else:
            self.stream.write(f"{done}/{total} {self.unit}\n")
        self.stream.flush()

    __call__ = update


def _progress_callback(progress: _ProgressArg, total: int) -> Optional[Callable[[int, int], Any]]:
    """The callable that :func:`solve_many`'s ``progress`` argument stands for, or None."""
    if progress is None:
        isatty = getattr(sys.stderr, "isatty", None)
        return Progress(total) if isatty is not None and isatty() else None
    if progress is True:
        return Progress(total)
    if progress is False:
        return None
    if callable(progress):
        return progress
    raise TypeError(f"progress must be None, True, False or a callable (got {progress!r})")


def solve_many(
    graphs_or_paths: Iterable[_Item],
    executor: Optional[cf.Executor] = None,
    *,
    progress: _ProgressArg = None,
    return_exceptions: bool = False,
    max_workers: Optional[int] = None,
    **solve_kwargs: Any,
) -> List[Any]:
    """Solves many pose graphs, in parallel, and returns their results in input order.

    Each item is a :class:`PoseGraph` or a path (``str`` or ``os.PathLike``) of a g2o/TORO file,
    read by the worker with :func:`cplsync.read` (relative paths are made absolute first, so a
    worker with another working directory finds them; a cluster's workers need the same file
    system). Every item is solved with ``cplsync.solve(graph, **solve_kwargs)``.

    Args:
        graphs_or_paths: the items (any iterable; it is consumed once).
        executor: any :class:`concurrent.futures.Executor` (its ``submit`` returns
            :class:`concurrent.futures.Future` objects): a ``ThreadPoolExecutor`` or
            ``ProcessPoolExecutor``, ``dask.distributed.Client(...).get_executor()``, loky,
            ``mpi4py.futures``; for Ray, an Executor whose ``submit`` returns
            ``ray.remote(fn).remote(...).future()``. It is used, not shut down. None (the
            default): a thread pool of ``max_workers`` threads, shut down before returning
            (the solve releases the GIL, so threads solve in parallel).
        progress: None (the default): a bar on stderr when stderr is a terminal, else nothing;
            True: a bar on a terminal, else one count line per finished graph (``3/12
            graphs``) on stderr; False: nothing; a callable: called as ``progress(done,
            total)`` once per finished item (``total`` times in all, from the calling thread).
        return_exceptions: False (the default): the first item to fail (in completion order)
            raises its exception (``ValueError``, ``OSError``, ... as :func:`cplsync.solve` and
            :func:`cplsync.read` raise them, with a note naming the item and its path on Python
            3.11+), after cancelling the items not started yet. True: the exception takes the
            item's place in the returned list and the others are solved.
        max_workers: threads of the default pool (default: the cores available, at most one
            per item). With an ``executor``, ValueError: size the executor instead.
        **solve_kwargs: keyword arguments of :func:`cplsync.solve` (``objective=``,
            ``robust=``, ``max_rank=``, ...). ``threads`` defaults to 1 when solves run in
            parallel (an ``executor``, or a default pool of several threads: parallel solves
            use the cores better than parallel factorizations); one solve at a time (one item,
            or ``max_workers=1``) gets all cores, as :func:`cplsync.solve` does. Pass
            ``threads=`` to choose.

    Returns:
        A list with one :class:`Result` per item, in input order (with
        ``return_exceptions=True``, an exception instead of the result of a failed item).

    Raises:
        TypeError: a single graph or path instead of an iterable of them, an item that is
            neither a PoseGraph nor a path, or a bad ``progress``.
        ValueError, OSError, RuntimeError: the first failure, as described above.
        KeyboardInterrupt: Ctrl-C while waiting (items not started are cancelled).
    """
    if isinstance(graphs_or_paths, (str, bytes, os.PathLike, PoseGraph)):
        # A single item would be iterated (a path by its characters): ask for a list.
        raise TypeError(
            "solve_many: graphs_or_paths must be an iterable of PoseGraphs or paths, "
            f"not a single {type(graphs_or_paths).__name__} (pass [item])"
        )
    items: List[_Item] = []
    for index, item in enumerate(graphs_or_paths):
        if isinstance(item, PoseGraph):
            items.append(item)
        elif isinstance(item, (str, os.PathLike)):
            items.append(os.path.abspath(os.fspath(item)))
        else:
            raise TypeError(
                f"solve_many: item {index} is a {type(item).__name__}, not a PoseGraph or a path"
            )
    if executor is not None and max_workers is not None:
        raise ValueError("solve_many: max_workers is for the default thread pool; size the executor instead")
    if max_workers is not None and max_workers < 1:
        raise ValueError(f"solve_many: max_workers must be at least 1 (got {max_workers})")
    workers = max_workers if max_workers is not None else max(1, min(len(items), _available_cores()))
    if "threads" not in solve_kwargs and (executor is not None or workers > 1):
        solve_kwargs["threads"] = 1
    report = _progress_callback(progress, len(items))
    if not items:
        return []
    if executor is not None:
        return _run(executor, items, solve_kwargs, report, return_exceptions)
    pool = cf.ThreadPoolExecutor(max_workers=workers, thread_name_prefix="cplsync-solve_many")
    try:
        return _run(pool, items, solve_kwargs, report, return_exceptions)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _run(
    executor: cf.Executor,
    items: Sequence[_Item],
    solve_kwargs: dict,
    report: Optional[Callable[[int, int], Any]],
    return_exceptions: bool,
) -> List[Any]:
    """Submits every item, collects the results in input order, reports progress."""
    futures = {executor.submit(_solve_item, item, solve_kwargs): k for k, item in enumerate(items)}
    results: List[Any] = [None] * len(items)
    done = 0
    try:
        for future in cf.as_completed(futures):
            k = futures[future]
            try:
                results[k] = future.result()
            except Exception as e:
                if not return_exceptions:
                    if hasattr(e, "add_note"):
                        e.add_note(f"in cplsync.solve_many: {_describe(k, items[k])}")
                    raise
                results[k] = e
            done += 1
            if report is not None:
                report(done, len(items))
    except BaseException:
        for future in futures:
            future.cancel()
        raise
    return results
