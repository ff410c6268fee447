"""The paper's tightness study (Fig. 3, Section VII-B) on any executor, a cluster included.

``cplsync study tightness`` (the CLI) runs the study on the threads of one machine. This module
runs the same trials on any :class:`concurrent.futures.Executor` (a ``dask.distributed``
client's, a Ray pool, a process pool) and writes the CLI's ``trials.json``; the CLI then writes
the tables and the figures from it::

    python -m cplsync.study tightness --scheduler tcp://HOST:8786 -o out/   # the trials, on dask
    cplsync study tightness --from-trials out/trials.json -o out/           # tables and figures

Each trial is :func:`_run_trial`: the Rust library simulates the City graph of (rmse, trial) on
the worker (only the settings travel, never a graph) and solves it with each relaxation,
single-threaded. A trial's seed depends only on the base seed, the RMSE and the trial number,
so the rows equal the CLI's for the same settings (all but the ``seconds`` column).
"""

import argparse
import concurrent.futures as cf
import json
import math
import os
import sys
import time
from typing import Any, Dict, List, Optional, Sequence

from . import _cplsync
from .batch import _ProgressArg, _available_cores, _progress_callback

__all__ = ["tightness", "DEFAULT_RMSE", "main"]

#: The CLI's default angular RMSEs (rad): 0.05, 0.10, ..., 0.35.
DEFAULT_RMSE = tuple(5 * k / 100 for k in range(1, 8))
#: The CLI's threshold of exact recovery on the relative gap.
EXACT_THRESHOLD = 1e-6
_RELAXATIONS = ("complex", "matrix")


def _run_trial(settings_json: str, rmse: float, trial: int) -> List[Dict[str, Any]]:
    """One trial (the function the workers run): the rows of each relaxation, as dicts with
    the columns of the CLI's ``trials.json`` (NaN where the CLI writes null)."""
    rows = json.loads(_cplsync._tightness_trial(settings_json, rmse, trial))
    for row in rows:
        for key, value in row.items():
            if value is None:
                row[key] = math.nan
    return rows


def tightness(
    rmse: Sequence[float] = DEFAULT_RMSE,
    trials: int = 50,
    poses: int = 3000,
    grid: Optional[int] = None,
    loop_probability: float = 0.1,
    tau: float = 88.89,
    relaxations: Sequence[str] = _RELAXATIONS,
    max_rank: int = 20,
    seed: int = 0,
    *,
    executor: Optional[cf.Executor] = None,
    progress: _ProgressArg = None,
    output: Optional["os.PathLike[str] | str"] = None,
) -> List[Dict[str, Any]]:
    """Runs the tightness study (``cplsync study tightness``) on ``executor``.

    The settings are those of the CLI, with its defaults: ``len(rmse) * trials`` simulated City
    graphs of ``poses`` poses on a ``grid`` x ``grid`` grid (default ``ceil(sqrt(poses / 5))``),
    each solved with every relaxation (``"complex"``, ``"matrix"``) up to rank ``max_rank``.

    Args:
        executor: any :class:`concurrent.futures.Executor` (``client.get_executor()`` of a
            ``dask.distributed`` client for a cluster); used, not shut down. None: a thread
            pool with one thread per core.
        progress: as in :func:`cplsync.solve_many` (counts graphs).
        output: a directory (created if missing): writes ``trials.json`` there, the CLI's file
            (settings, exact threshold, wall seconds, rows), from which ``cplsync study
            tightness --from-trials DIR/trials.json -o DIR`` writes the tables and figures.

    Returns:
        The rows, one per graph and relaxation, sorted as the CLI sorts them (RMSE, trial,
        relaxation as listed): dicts with the CLI's columns (``outcome``: ``exact``, ``gap``,
        ``unverified`` or ``error``; ``relative_gap``, ``rank``, ``seconds``, ...).

    Raises:
        ValueError: bad settings (also those the library rejects when a trial starts: the
            first such error is raised and the trials not started are cancelled).
    """
    rmse = [float(r) for r in rmse]
    relaxations = list(relaxations)
    if not rmse:
        raise ValueError("tightness: rmse needs at least one value")
    if trials < 1:
        raise ValueError(f"tightness: trials must be at least 1 (got {trials})")
    if not relaxations or any(r not in _RELAXATIONS for r in relaxations):
        raise ValueError(f"tightness: relaxations must be some of {_RELAXATIONS} (got {relaxations})")
    if grid is None:
        grid = max(2, math.ceil(math.sqrt(poses / 5)))
    settings = {
        "poses": poses,
        "grid": grid,
        "loop_probability": loop_probability,
        "tau": tau,
        "relaxations": relaxations,
        "max_rank": max_rank,
        "seed": seed,
    }
    settings_json = json.dumps(settings)
    tasks = [(r, t) for r in rmse for t in range(trials)]
    report = _progress_callback(progress, len(tasks))
    own = executor is None
    pool = cf.ThreadPoolExecutor(max_workers=_available_cores(), thread_name_prefix="cplsync-study") if executor is None else executor
    start = time.monotonic()
    rows: List[Dict[str, Any]] = []
    futures = [pool.submit(_run_trial, settings_json, r, t) for r, t in tasks]
    try:
        for done, future in enumerate(cf.as_completed(futures), 1):
            rows.extend(future.result())
            if report is not None:
                report(done, len(tasks))
    except BaseException:
        for future in futures:
            future.cancel()
        raise
    finally:
        if own:
            pool.shutdown(wait=True, cancel_futures=True)
    wall = time.monotonic() - start
    rows.sort(key=lambda row: (row["rmse"], row["trial"], relaxations.index(row["relaxation"])))
    if output is not None:
        os.makedirs(output, exist_ok=True)
        # jobs: the parallel trials of the default pool; 0 (unknown) for a given executor.
        config = dict(settings, rmse=rmse, trials=trials, jobs=_available_cores() if own else 0)
        document = {"config": config, "exact_threshold": EXACT_THRESHOLD, "wall_seconds": wall, "trials": rows}
        path = os.path.join(output, "trials.json")
        temporary = path + ".tmp"
        with open(temporary, "w") as f:
            # NaN as null, as the CLI writes it (and reads it back as NaN).
            json.dump(_nan_to_none(document), f, indent=2, allow_nan=False)
            f.write("\n")
        os.replace(temporary, path)
    return rows


def _nan_to_none(value: Any) -> Any:
    """``value`` with NaN and infinite floats replaced by None (JSON null), recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_nan_to_none(v) for v in value]
    return value


def _summary(rows: List[Dict[str, Any]], relaxations: Sequence[str]) -> str:
    """Success rate per (RMSE, relaxation): ``rmse 0.05 complex: 3/3 exact``, one per line."""
    lines = []
    for r in sorted({row["rmse"] for row in rows}):
        for relaxation in relaxations:
            these = [row for row in rows if row["rmse"] == r and row["relaxation"] == relaxation]
            exact = sum(row["outcome"] == "exact" for row in these)
            lines.append(f"rmse {r:g} {relaxation}: {exact}/{len(these)} exact")
    return "\n".join(lines) + "\n"


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m cplsync.study tightness [--scheduler ADDR] -o DIR [settings]``: the study on
    a dask.distributed scheduler (``--scheduler``; the ``distributed`` package is needed then)
    or on this machine's threads, then ``trials.json`` in DIR. Returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m cplsync.study", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    p = commands.add_parser("tightness", help="the paper's Fig. 3 (trials.json for `cplsync study tightness --from-trials`)")
    p.add_argument("--scheduler", metavar="ADDR", help="a dask.distributed scheduler (tcp://HOST:8786); default: this machine's threads")
    p.add_argument("--quick", action="store_true", help="3 RMSEs x 3 trials of 500 poses, as the CLI's --quick")
    p.add_argument("--trials", type=int)
    p.add_argument("--rmse", type=lambda s: [float(x) for x in s.split(",")])
    p.add_argument("--poses", type=int)
    p.add_argument("--grid", type=int)
    p.add_argument("--loop-prob", type=float, default=0.1)
    p.add_argument("--tau", type=float, default=88.89)
    p.add_argument("--relaxations", type=lambda s: s.split(","), default=list(_RELAXATIONS))
    p.add_argument("--max-rank", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", required=True, metavar="DIR")
    args = parser.parse_args(argv)
    settings = dict(
        rmse=args.rmse or ([0.05, 0.2, 0.4] if args.quick else list(DEFAULT_RMSE)),
        trials=args.trials or (3 if args.quick else 50),
        poses=args.poses or (500 if args.quick else 3000),
        grid=args.grid,
        loop_probability=args.loop_prob,
        tau=args.tau,
        relaxations=args.relaxations,
        max_rank=args.max_rank,
        seed=args.seed,
    )
    try:
        if args.scheduler:
            from dask.distributed import Client

            with Client(args.scheduler) as client:
                rows = tightness(**settings, executor=client.get_executor(), progress=True, output=args.output)
        else:
            rows = tightness(**settings, progress=True, output=args.output)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    sys.stderr.write(_summary(rows, settings["relaxations"]))
    path = os.path.join(args.output, "trials.json")
    print(f"{len(rows)} solves; wrote {path}; tables and figures: cplsync study tightness --from-trials {path} -o {args.output}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
