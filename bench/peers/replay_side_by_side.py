#!/usr/bin/env python3
"""Online replay side by side: `cplsync replay` against GTSAM's ISAM2 (issue 17).

Both are fed a g2o graph pose by pose in increasing id order, each pose with its edges to
earlier poses. ISAM2 (default parameters; a tight prior on the first pose for its gauge) gets
one `update` per new pose with its edges, as its users run it (the new pose's guess composes
its odometry onto ISAM2's current estimate of the neighbour; the latency counts building the
factors, that estimate and `update`, not the Python parsing of the file); cplsync updates (solves and
certifies) after every pose that closes a loop and every 100 odometry edges, as `cplsync
replay` does by default. Per-update latency is CPU time (user + sys of this process for ISAM2,
from time.process_time_ns; the cplsync replay's own per-update rusage), whole-replay CPU time
from the children's rusage (os.wait4). Runs are interleaved: cplsync, ISAM2, cplsync, ...

ISAM2's final poses are then certified with `cplsync certify` (our objective), and its
chi-square compared with ours.

Needs: the cplsync binary (--cplsync), Python with gtsam (pip install gtsam) and cplsync.
Usage: python3 bench/peers/replay_side_by_side.py data/intel.g2o data/M3500.g2o -k 3 -o OUT.json
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

ISAM2_CHILD = r'''
import json, sys, time
import gtsam, numpy as np
path, out, factorization = sys.argv[1], sys.argv[2], sys.argv[3]
edges = {}
first = None
for line in open(path):
    f = line.split()
    if f and f[0] == "EDGE_SE2":
        i, j = int(f[1]), int(f[2])
        dx, dy, dth, i11, i12, i13, i22, i23, i33 = map(float, f[3:12])
        info = np.array([[i11, i12, i13], [i12, i22, i23], [i13, i23, i33]])
        edges.setdefault(max(i, j), []).append((i, j, gtsam.Pose2(dx, dy, dth), info))
ids = sorted(set(k for k in edges) | set(min(e[0], e[1]) for es in edges.values() for e in es))
params = gtsam.ISAM2Params()
if factorization != "default":
    params.setFactorization(factorization)
isam = gtsam.ISAM2(params)
known = set()
lat = []
for k in ids:
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    guess = None
    if not known:
        graph.add(gtsam.PriorFactorPose2(k, gtsam.Pose2(), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
        guess = gtsam.Pose2()
    t = time.process_time_ns()
    for i, j, z, info in edges.get(k, []):
        graph.add(gtsam.BetweenFactorPose2(i, j, z, gtsam.noiseModel.Gaussian.Information(info)))
        other = i if j == k else j
        if guess is None and other in known:
            # The new pose from odometry composed onto the current estimate of its neighbour.
            p = isam.calculateEstimatePose2(other)
            guess = p.compose(z) if j == k else p.compose(z.inverse())
    values.insert(k, guess if guess is not None else gtsam.Pose2())
    isam.update(graph, values)
    lat.append((time.process_time_ns() - t) * 1e-9)
    known.add(k)
current = isam.calculateEstimate()
estimate = {key: current.atPose2(key) for key in current.keys()}
with open(out, "w") as fh:
    for key in sorted(estimate):
        p = estimate[key]
        fh.write(f"VERTEX_SE2 {key} {p.x()!r} {p.y()!r} {p.theta()!r}\n")
print(json.dumps({"latencies": lat}))
'''


def run_timed(args):
    """Runs a child and returns (stdout, stderr, cpu seconds) with rusage from os.wait4."""
    r, w = os.pipe()
    re_, we = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.dup2(w, 1)
        os.dup2(we, 2)
        os.close(r)
        os.close(re_)
        os.environ["OMP_NUM_THREADS"] = "1"
        os.environ["OPENBLAS_NUM_THREADS"] = "1"
        os.execvp(args[0], args)
    os.close(w)
    os.close(we)
    with os.fdopen(r) as fo, os.fdopen(re_) as fe:
        out = fo.read()
        err = fe.read()
    _, status, usage = os.wait4(pid, 0)
    if status != 0:
        raise RuntimeError(f"{args}: exit {status}: {err[-2000:]}")
    return out, err, usage.ru_utime + usage.ru_stime


def quantiles(lat):
    s = sorted(lat)
    q = lambda p: s[min(len(s) - 1, round(p * (len(s) - 1)))]
    return {"n": len(s), "median": q(0.5), "p99": q(0.99), "max": s[-1], "sum": sum(s)}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("graphs", nargs="+")
    ap.add_argument("--cplsync", default="target/release/cplsync")
    ap.add_argument("-k", type=int, default=3, help="runs of each (interleaved)")
    ap.add_argument("-o", "--output", help="JSON with every figure")
    ap.add_argument("--isam2-factorization", default="default", choices=["default", "QR", "CHOLESKY"],
                    help="ISAM2Params factorization (default: GTSAM's, Cholesky; QR survives the "
                         "ill-conditioned information of CSAIL, MIT and manhattan, where Cholesky throws)")
    args = ap.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        child = os.path.join(tmp, "isam2_child.py")
        with open(child, "w") as fh:
            fh.write(ISAM2_CHILD)
        for graph in args.graphs:
            name = os.path.basename(graph).rsplit(".", 1)[0]
            ours, theirs = [], []
            for run in range(args.k):
                report = os.path.join(tmp, f"{name}.jsonl")
                _, err, cpu = run_timed([args.cplsync, "replay", graph, "--threads", "1", "--report", report])
                lines = [json.loads(l) for l in open(report)]
                ours.append({"cpu": cpu, "lat": [l["cpu_seconds"] for l in lines],
                             "certified": sum(l["certified"] for l in lines), "updates": len(lines),
                             "objective": lines[-1]["objective"]})
                poses = os.path.join(tmp, f"{name}.isam2.g2o")
                try:
                    out, _, cpu = run_timed([sys.executable, child, graph, poses, args.isam2_factorization])
                except RuntimeError as error:
                    # ISAM2 can throw (IndeterminateSystemException on ill-conditioned graphs).
                    failure = str(error).strip().splitlines()[-12:]
                    print(f"{name} run {run}: cplsync {ours[-1]['cpu']:.3f} s, ISAM2 FAILED", file=sys.stderr)
                    theirs.append({"failed": "\n".join(failure)})
                    continue
                theirs.append({"cpu": cpu, "lat": json.loads(out)["latencies"], "poses": poses})
                print(f"{name} run {run}: cplsync {ours[-1]['cpu']:.3f} s, ISAM2 {theirs[-1]['cpu']:.3f} s", file=sys.stderr)
            if any("failed" in r for r in theirs):
                c = {"cpu_median": statistics.median(r["cpu"] for r in ours), "latency": quantiles(ours[-1]["lat"]),
                     "updates": ours[-1]["updates"], "certified_updates": ours[-1]["certified"]}
                results[name] = {"cplsync": c, "isam2": {"failed": theirs[-1].get("failed", "")}}
                print(f"{name}: cplsync {c['cpu_median']:.3f} s ({c['updates']} updates, {c['certified_updates']} certified; "
                      f"median {c['latency']['median']*1e3:.2f} ms, p99 {c['latency']['p99']*1e3:.2f} ms, "
                      f"max {c['latency']['max']*1e3:.1f} ms) | ISAM2 failed: {theirs[-1].get('failed', '')[:300]}")
                continue
            # ISAM2's final answer in our objective.
            _, err, _ = run_timed([args.cplsync, "certify", graph, theirs[-1]["poses"], "--report", os.path.join(tmp, "c.json")])
            cert = json.load(open(os.path.join(tmp, "c.json")))
            row = {
                "cplsync": {"cpu_median": statistics.median(r["cpu"] for r in ours),
                            "latency": quantiles(ours[-1]["lat"]), "updates": ours[-1]["updates"],
                            "certified_updates": ours[-1]["certified"], "final_objective": ours[-1]["objective"]},
                "isam2": {"cpu_median": statistics.median(r["cpu"] for r in theirs),
                          "latency": quantiles(theirs[-1]["lat"]), "updates": len(theirs[-1]["lat"]),
                          "final_objective": cert["objective"], "certified": cert["certified"],
                          "relative_excess": cert["objective"] / ours[-1]["objective"] - 1.0},
            }
            results[name] = row
            c, i = row["cplsync"], row["isam2"]
            print(f"{name}: cplsync {c['cpu_median']:.3f} s ({c['updates']} updates, {c['certified_updates']} certified; "
                  f"median {c['latency']['median']*1e3:.2f} ms, p99 {c['latency']['p99']*1e3:.2f} ms, max {c['latency']['max']*1e3:.1f} ms) | "
                  f"ISAM2 {i['cpu_median']:.3f} s ({i['updates']} updates; median {i['latency']['median']*1e3:.2f} ms, "
                  f"p99 {i['latency']['p99']*1e3:.2f} ms, max {i['latency']['max']*1e3:.1f} ms; final f {i['relative_excess']*100:.2f}% above ours, "
                  f"certified {i['certified']})")
    if args.output:
        with open(args.output, "w") as fh:
            json.dump({"machine": os.uname().nodename, "date": time.strftime("%Y-%m-%d %H:%M"), "results": results}, fh, indent=1)


if __name__ == "__main__":
    main()
