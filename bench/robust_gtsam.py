#!/usr/bin/env python3
"""Wrong loop closures: cplsync `solve --robust tls` side by side with GTSAM 4.3's GNC (TLS).

For every (dataset, kind, rate, seed) of the grid, `cplsync simulate outliers` adds wrong loop
closures to a clean graph (with the truth per edge); then, alternately per trial (ours first, then
GTSAM, so that load changes on a shared machine hit both):

  ours:  cplsync solve CORRUPTED.g2o --robust tls -o OURS.g2o --labels OURS.tsv --report OURS.json
  GTSAM: GncLMOptimizer (GncLossType.TLS, GncLMParams defaults, LevenbergMarquardtParams defaults
         inside) on BetweenFactorPose2 + noiseModel.Gaussian.Information(I) per edge and a
         PriorFactorPose2 (sigma 1e-6) on the first pose at its initial value; known inliers: the
         odometry edges (consecutive ids) and the prior; inlier thresholds
         setInlierCostThresholdsAtProbability(0.99), i.e. factor error 0.5 * Mahalanobis^2 <=
         0.5 * chi2inv(0.99, 3) = 5.6724 (Mahalanobis^2 <= 11.3449, our r^2 threshold; checked on
         every run); initial values: the corrupted file's VERTEX_SE2 lines (the clean file's own
         estimates when it has one for every pose, else the clean certified optimum, which is what
         the simulator writes). An edge is an inlier when GNC's final weight (getWeights) is > 0.5.

Both run as child processes whose CPU time (user + sys, microseconds) comes from os.wait4; a child
still running after --timeout seconds is killed and reported as a timeout. Each answer is scored
with `cplsync eval` (ATE after alignment; precision / recall of the outlier detection, positive =
outlier) against its own method's clean reference: for ours the certified clean optimum (`cplsync
solve CLEAN.g2o`), for GTSAM its own LM on the clean graph from the same initial values (GTSAM
minimizes the file's chi-square with Logmap residuals, not our isotropic model). The "clean
objective ratio" is the clean graph's objective at the returned poses over the clean optimum's, in
each method's own objective: `cplsync certify CLEAN.g2o OURS.g2o` over the clean solve's objective
for ours; the clean graph's GTSAM error at GNC's poses over that at the clean LM optimum for GTSAM.

Usage (the script creates the venv with `gtsam==4.3.0`, numpy and scipy from PyPI if it is missing,
then re-executes itself inside it; the default grid takes about 20 minutes on 2 cores):

    python3 bench/robust_gtsam.py --cplsync target/release/cplsync

or, with an existing environment that has gtsam 4.3.0, numpy and scipy:

    /tmp/gtsam-venv/bin/python bench/robust_gtsam.py --cplsync target/release/cplsync \\
        --datasets CSAIL --kinds random --rates 0.2 --seeds 1 --out /tmp/try.md

Options: --datasets CSAIL,intel,... (names of data/*.g2o; default: the grid below), --kinds
random,local,grouped, --rates 0.5,0.8, --seeds 1,2,3 (--datasets/--kinds/--rates form a product;
without any of them the default grid is: CSAIL random 0.5 and 0.8, intel random 0.5, M3500 random
0.2, seeds 1,2,3), --timeout S (per solve, default 600), --data DIR (default data/ next to bench/),
--workdir DIR (default: a fresh temporary directory), --out FILE (default
bench/results/robust_gtsam.md; the per-trial TSV goes next to it with the suffix .tsv; `-` for
none), --venv DIR (default /tmp/gtsam-venv).
"""

import argparse
import datetime
import hashlib
import json
import os
import platform
import shlex
import signal
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
GTSAM_VERSION = "4.3.0"
DEFAULT_GRID = [("CSAIL", "random", 0.5), ("CSAIL", "random", 0.8), ("intel", "random", 0.5),
                ("M3500", "random", 0.2)]
PROBABILITY = 0.99
CHILD_FLAG = "--gtsam-child"  # hidden mode: one GTSAM GNC run (see gtsam_child)


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cplsync", default=os.path.join(REPO, "target", "release", "cplsync"))
    ap.add_argument("--data", default=os.path.join(REPO, "data"))
    ap.add_argument("--datasets", default=None)
    ap.add_argument("--kinds", default=None)
    ap.add_argument("--rates", default=None)
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per solve (ours and GTSAM)")
    ap.add_argument("--threads", type=int, default=None,
                    help="ours: `solve --threads N` (default: its own default, every core); GTSAM's PyPI wheel is "
                         "single-threaded, so --threads 1 compares CPU time at one thread each")
    ap.add_argument("--venv", default="/tmp/gtsam-venv")
    ap.add_argument("--workdir", default=None)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "robust_gtsam.md"))
    return ap.parse_args()


def ensure_env(venv):
    """Re-execute inside a venv with gtsam 4.3.0, numpy and scipy (creating it if needed)."""
    try:
        import importlib.metadata as md

        import gtsam  # noqa: F401
        import numpy  # noqa: F401
        import scipy  # noqa: F401

        if md.version("gtsam") == GTSAM_VERSION:
            return
    except Exception:
        pass
    if os.environ.get("ROBUST_GTSAM_REEXEC"):
        sys.exit(f"{sys.executable} lacks gtsam=={GTSAM_VERSION}/numpy/scipy even after setup")
    py = os.path.join(venv, "bin", "python")
    if not os.path.exists(py):
        print(f"creating venv {venv} (gtsam=={GTSAM_VERSION}, scipy)", flush=True)
        subprocess.run([sys.executable, "-m", "venv", venv], check=True)
    subprocess.run([py, "-m", "pip", "install", "-q", f"gtsam=={GTSAM_VERSION}", "numpy", "scipy"], check=True)
    os.environ["ROBUST_GTSAM_REEXEC"] = "1"
    os.execv(py, [py, os.path.abspath(__file__)] + sys.argv[1:])


CHILD = len(sys.argv) > 1 and sys.argv[1] == CHILD_FLAG
if not CHILD:
    ARGS = parse_args()
    ensure_env(ARGS.venv)

import gtsam  # noqa: E402
import numpy as np  # noqa: E402

if not CHILD:
    from scipy.stats import chi2 as _chi2  # noqa: E402

    CHI2_3_99 = float(_chi2.ppf(PROBABILITY, 3))  # 11.3449, cplsync's default r^2 threshold


# ----------------------------------------------------------------------------------------------
# g2o files


class Graph:
    """EDGE_SE2 lines (in file order) and VERTEX_SE2 lines of a g2o file."""

    def __init__(self, path):
        verts, rows = {}, []
        with open(path) as fh:
            for line in fh:
                t = line.split()
                if not t or t[0].startswith("#"):
                    continue
                if t[0] == "VERTEX_SE2":
                    verts[int(t[1])] = [float(x) for x in t[2:5]]
                elif t[0] == "EDGE_SE2":
                    rows.append([float(x) for x in t[1:12]])
                else:
                    raise ValueError(f"{path}: unexpected line {t[0]}")
        E = np.array(rows)
        self.ids_i = E[:, 0].astype(np.int64)
        self.ids_j = E[:, 1].astype(np.int64)
        self.ids = np.unique(np.concatenate([self.ids_i, self.ids_j]))
        self.z = E[:, 2:5].copy()
        u = E[:, 5:11]
        I = np.empty((len(E), 3, 3))
        I[:, 0, 0], I[:, 0, 1], I[:, 0, 2] = u[:, 0], u[:, 1], u[:, 2]
        I[:, 1, 0], I[:, 1, 1], I[:, 1, 2] = u[:, 1], u[:, 3], u[:, 4]
        I[:, 2, 0], I[:, 2, 1], I[:, 2, 2] = u[:, 2], u[:, 4], u[:, 5]
        self.I = I
        self.n, self.m = len(self.ids), len(E)
        self.vertices = verts

    def odometry(self):
        """Indices of the edges between consecutive ids (cplsync's `--known-inliers odometry`)."""
        return [k for k in range(self.m) if abs(int(self.ids_j[k]) - int(self.ids_i[k])) == 1]

    def initial(self):
        missing = [int(k) for k in self.ids if int(k) not in self.vertices]
        assert not missing, f"no VERTEX_SE2 for {len(missing)} poses (e.g. {missing[0]})"
        return {int(k): self.vertices[int(k)] for k in self.ids}


def to_values(P):
    v = gtsam.Values()
    for k, (x, y, th) in P.items():
        v.insert(int(k), gtsam.Pose2(float(x), float(y), float(th)))
    return v


def from_values(G, v):
    out = {}
    for k in G.ids:
        p = v.atPose2(int(k))
        out[int(k)] = (p.x(), p.y(), p.theta())
    return out


def write_poses(path, P):
    with open(path, "w") as fh:
        for k in sorted(P):
            x, y, th = P[k]
            fh.write(f"VERTEX_SE2 {k} {x:.17g} {y:.17g} {th:.17g}\n")


def read_poses(path):
    P = {}
    with open(path) as fh:
        for line in fh:
            t = line.split()
            if t and t[0] == "VERTEX_SE2":
                P[int(t[1])] = tuple(float(x) for x in t[2:5])
    return P


def read_labels(path):
    with open(path) as fh:
        rows = [ln.split("\t") for ln in fh.read().splitlines()]
    assert rows[0] == ["edge", "from", "to", "inlier", "weight"], (path, rows[0])
    return [(int(r[0]), int(r[1]), int(r[2]), int(r[3]), float(r[4])) for r in rows[1:]]


def gtsam_graph(G, P0=None):
    """BetweenFactorPose2 per edge (factor index = edge index), then, given P0, a PriorFactorPose2
    (sigma 1e-6) on the first pose at P0 (factor index m) to fix the gauge."""
    graph = gtsam.NonlinearFactorGraph()
    for a, b, z, I in zip(G.ids_i, G.ids_j, G.z, G.I):
        graph.add(gtsam.BetweenFactorPose2(int(a), int(b), gtsam.Pose2(*map(float, z)),
                                           gtsam.noiseModel.Gaussian.Information(I)))
    if P0 is not None:
        k0 = int(G.ids[0])
        graph.add(gtsam.PriorFactorPose2(k0, gtsam.Pose2(*map(float, P0[k0])),
                                         gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    return graph


# ----------------------------------------------------------------------------------------------
# the GTSAM child (hidden mode): python robust_gtsam.py --gtsam-child CORRUPTED.g2o OUT.g2o OUT.tsv OUT.json


def gtsam_child(corrupted, out_g2o, out_tsv, out_json):
    cpu = {"import": time.process_time()}  # interpreter start + numpy and gtsam imports
    G = Graph(corrupted)
    P0 = G.initial()
    graph = gtsam_graph(G, P0)
    known = G.odometry() + [G.m]  # the odometry edges and the prior (factor index m)
    params = gtsam.GncLMParams()  # LevenbergMarquardtParams defaults inside
    params.setLossType(gtsam.GncLossType.TLS)
    params.setKnownInliers(known)
    cpu["build"] = time.process_time()
    w0 = time.perf_counter()
    opt = gtsam.GncLMOptimizer(graph, to_values(P0), params)
    opt.setInlierCostThresholdsAtProbability(PROBABILITY)
    thr = np.asarray(opt.getInlierCostThresholds()).ravel()
    assert thr.shape == (G.m + 1,) and thr.min() == thr.max(), "thresholds differ between factors"
    result = opt.optimize()
    wall = time.perf_counter() - w0
    cpu["optimize"] = time.process_time()
    weights = np.asarray(opt.getWeights()).ravel()
    assert weights.shape == (G.m + 1,)
    P = from_values(G, result)
    write_poses(out_g2o, P)
    with open(out_tsv, "w") as fh:
        fh.write("edge\tfrom\tto\tinlier\tweight\n")
        for k in range(G.m):
            fh.write(f"{k}\t{G.ids_i[k]}\t{G.ids_j[k]}\t{int(weights[k] > 0.5)}\t{weights[k]:.17g}\n")
    cpu["write"] = time.process_time()
    loops = np.setdiff1d(np.arange(G.m), np.array(known[:-1], dtype=np.int64))
    wl = weights[loops]
    info = dict(
        threshold=float(thr[0]), dims=sorted({int(graph.at(k).dim()) for k in range(graph.size())}),
        known_inliers=len(known),
        known_weights_min=float(weights[known].min()),
        loop_closures=int(len(loops)), accepted=int((wl > 0.5).sum()),
        fractional=int(((wl > 1e-4) & (wl < 1 - 1e-4)).sum()),
        error_final=float(graph.error(result)), optimize_wall=wall,
        cpu={k: float(v) for k, v in cpu.items()},
        gnc_params=dict(maxIterations=params.maxIterations, lambdaStep=params.lambdaStep,
                        relativeCostTol=params.relativeCostTol, weightsTol=params.weightsTol,
                        scheduler=str(params.scheduler), lossType=str(params.lossType)),
    )
    with open(out_json, "w") as fh:
        json.dump(info, fh, indent=1)


if CHILD:
    gtsam_child(*sys.argv[2:6])
    sys.exit(0)


# ----------------------------------------------------------------------------------------------
# processes


def run_timed(cmd, log, timeout):
    """Run cmd as a child; return (exit code or None on timeout, CPU seconds user+sys, wall seconds).
    CPU time from os.wait4's rusage (the child and its threads)."""
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        p = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT)
        timed_out = False
        while True:
            pid, status, ru = os.wait4(p.pid, os.WNOHANG)
            if pid == p.pid:
                break
            if time.perf_counter() - t0 > timeout:
                os.kill(p.pid, signal.SIGKILL)
                pid, status, ru = os.wait4(p.pid, 0)
                timed_out = True
                break
            time.sleep(0.01)
    wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)  # reaped here; keep Popen from waiting again
    cpu = ru.ru_utime + ru.ru_stime
    return (None if timed_out else p.returncode), cpu, wall


def run(cmd, log):
    with open(log, "w") as fh:
        subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, check=True)


def lm_clean(graph, P0, timeout=600.0):
    """GTSAM LM on the clean graph (prior on the first pose at P0) from P0: maxIterations 1000, relative
    and absolute error tolerances 1e-12 (as bench/chi2_gtsam.py), NonlinearOptimizer::defaultOptimize's
    loop with a wall-clock cap."""
    p = gtsam.LevenbergMarquardtParams()
    p.setMaxIterations(1000)
    p.setRelativeErrorTol(1e-12)
    p.setAbsoluteErrorTol(1e-12)
    t0 = time.perf_counter()
    opt = gtsam.LevenbergMarquardtOptimizer(graph, to_values(P0), p)
    new = opt.error()
    timed_out = False
    if new > p.getErrorTol():
        while True:
            cur = new
            opt.iterate()
            new = opt.error()
            if opt.iterations() >= p.getMaxIterations():
                break
            if gtsam.checkConvergence(p, cur, new) or not np.isfinite(cur):
                break
            if time.perf_counter() - t0 > timeout:
                timed_out = True
                break
    return opt.values(), opt.iterations(), time.perf_counter() - t0, timed_out


# ----------------------------------------------------------------------------------------------


def median(xs):
    xs = [x for x in xs if x is not None]
    return float(np.median(xs)) if xs else None


def maximum(xs):
    xs = [x for x in xs if x is not None]
    return max(xs) if xs else None


def main():
    args = ARGS
    cpl = os.path.abspath(args.cplsync)
    if not os.access(cpl, os.X_OK):
        sys.exit(f"cplsync binary not found: {cpl}")
    seeds = [int(s) for s in args.seeds.split(",") if s]
    if args.datasets or args.kinds or args.rates:
        ds = (args.datasets or "CSAIL").split(",")
        ks = (args.kinds or "random").split(",")
        rs = [float(r) for r in (args.rates or "0.5").split(",")]
        grid = [(d, k, r) for d in ds for k in ks for r in rs]
    else:
        grid = DEFAULT_GRID
    wd = os.path.abspath(args.workdir or tempfile.mkdtemp(prefix="robust_gtsam."))
    os.makedirs(wd, exist_ok=True)
    started = datetime.datetime.now(datetime.timezone.utc)
    load0 = os.getloadavg()
    print(f"work dir {wd}", flush=True)

    clean = {}  # dataset -> clean facts
    gt_ref = {}  # (dataset, sha of initial vertices) -> GTSAM clean LM reference
    trials, verify = [], {}
    for name, kind, rate in grid:
        src = os.path.join(args.data, f"{name}.g2o")
        if name not in clean:
            C = Graph(src)
            opt_g2o, opt_json = os.path.join(wd, f"{name}.clean_opt.g2o"), os.path.join(wd, f"{name}.clean_opt.json")
            run([cpl, "solve", src, "-o", opt_g2o, "--report", opt_json], os.path.join(wd, f"{name}.clean_opt.log"))
            rep = json.load(open(opt_json))
            clean[name] = dict(G=C, opt_g2o=opt_g2o, f=rep["objective"], certified=rep["certified"],
                               vertices=len(C.vertices), graph=gtsam_graph(C))
            print(f"== {name}: n = {C.n}, m = {C.m}, VERTEX_SE2 lines {len(C.vertices)}; clean optimum "
                  f"{rep['objective']:.10g} (certified {rep['certified']})", flush=True)
        c = clean[name]
        for seed in seeds:
            tag = f"{name}.{kind}.{rate:g}.s{seed}"
            base = os.path.join(wd, tag)
            corrupted, truth = base + ".g2o", base + ".truth.tsv"
            run([cpl, "simulate", "outliers", src, "-o", corrupted, "--rate", f"{rate:g}", "--kind", kind,
                 "--seed", str(seed), "--labels", truth], base + ".simulate.log")
            G = Graph(corrupted)
            tl = read_labels(truth)
            assert len(tl) == G.m and all(int(G.ids_i[k]) == f and int(G.ids_j[k]) == t for k, f, t, _, _ in tl)
            assert np.array_equal(G.ids_i[:c["G"].m], c["G"].ids_i) and np.array_equal(G.ids_j[:c["G"].m], c["G"].ids_j)
            P0 = G.initial()
            n_out = sum(1 for r in tl if r[3] == 0)
            row = dict(dataset=name, kind=kind, rate=rate, seed=seed, n=G.n, m=G.m, outliers=n_out,
                       loop_closures=G.m - len(G.odometry()))

            # --- ours (timed child)
            ours_g2o, ours_tsv, ours_json = base + ".ours.g2o", base + ".ours.tsv", base + ".ours.json"
            cmd = [cpl, "solve", corrupted, "--robust", "tls", "-o", ours_g2o, "--labels", ours_tsv,
                   "--report", ours_json]
            if args.threads is not None:
                cmd += ["--threads", str(args.threads)]
            rc, cpu, wall = run_timed(cmd, base + ".ours.log", args.timeout)
            row.update(ours_rc=rc, ours_cpu=cpu, ours_wall=wall, ours_timeout=rc is None)
            # --- GTSAM (timed child, right after ours)
            gt_g2o, gt_tsv, gt_json = base + ".gtsam.g2o", base + ".gtsam.tsv", base + ".gtsam.json"
            cmd = [sys.executable, os.path.abspath(__file__), CHILD_FLAG, corrupted, gt_g2o, gt_tsv, gt_json]
            rc2, cpu2, wall2 = run_timed(cmd, base + ".gtsam.log", args.timeout)
            row.update(gtsam_rc=rc2, gtsam_cpu=cpu2, gtsam_wall=wall2, gtsam_timeout=rc2 is None)
            for who, code in (("ours", rc), ("gtsam", rc2)):
                if code not in (None, 0):
                    sys.exit(f"{tag}: {who} failed (exit {code}), see {base}.{who}.log")

            # --- scoring (untimed)
            if rc == 0:
                rep = json.load(open(ours_json))
                rb = rep["robust"]
                assert abs(rb["threshold"] - CHI2_3_99) <= 1e-9 * CHI2_3_99, rb["threshold"]
                assert rb["known_inliers"] == len(G.odometry()), (rb["known_inliers"], len(G.odometry()))
                row.update(ours_certified=rep["certified"], ours_noise_scale=rb.get("noise_scale"),
                           ours_detection_threshold=rb.get("detection_threshold"), ours_threshold=rb["threshold"],
                           ours_gnc_iterations=rb.get("iterations"), ours_report_total=rep["timings"]["total"])
                ev = os.path.join(wd, tag + ".ours.eval.json")
                run([cpl, "eval", ours_g2o, c["opt_g2o"], "--labels", truth, "--estimated-labels", ours_tsv,
                     "--graph", corrupted, "--report", ev], base + ".ours.eval.log")
                row.update(score(json.load(open(ev)), "ours"))
                cj = base + ".ours.certify.json"
                run([cpl, "certify", src, ours_g2o, "--report", cj], base + ".ours.certify.log")
                cr = json.load(open(cj))
                row.update(ours_clean_f=cr["objective"], ours_ratio=cr["objective"] / c["f"],
                           ours_clean_certified=cr["certified"])
            if rc2 == 0:
                gi = json.load(open(gt_json))
                # GTSAM's threshold on the factor error 0.5 Mahalanobis^2: 0.5 chi2inv(0.99, 3) expected
                assert gi["dims"] == [3] and abs(gi["threshold"] - 0.5 * CHI2_3_99) <= 1e-12 * CHI2_3_99, gi
                verify.setdefault("threshold", set()).add(round(gi["threshold"], 12))
                verify.setdefault("expected", set()).add(round(0.5 * CHI2_3_99, 12))
                verify.setdefault("params", json.dumps(gi["gnc_params"], sort_keys=True))
                verify.setdefault("known_min_weight", []).append(gi["known_weights_min"])
                assert gi["known_inliers"] == len(G.odometry()) + 1  # the odometry and the prior
                row.update(gtsam_known=gi["known_inliers"], gtsam_fractional=gi["fractional"],
                           gtsam_cpu_import=gi["cpu"]["import"],
                           gtsam_cpu_optimize=gi["cpu"]["optimize"] - gi["cpu"]["build"],
                           gtsam_optimize_wall=gi["optimize_wall"])
                key = (name, hashlib.sha256(repr(sorted(P0.items())).encode()).hexdigest())
                if key not in gt_ref:
                    ref_values, its, secs, to = lm_clean(gtsam_graph(c["G"], P0), P0)
                    ref_g2o = os.path.join(wd, f"{name}.gtsam_clean_lm.{len(gt_ref)}.g2o")
                    write_poses(ref_g2o, from_values(c["G"], ref_values))
                    gt_ref[key] = dict(g2o=ref_g2o, error=c["graph"].error(ref_values), iterations=its,
                                       seconds=secs, timed_out=to)
                    print(f"   GTSAM clean LM reference: error {gt_ref[key]['error']:.10g}, {its} its, "
                          f"{secs:.2f} s{' TIMEOUT' if to else ''}", flush=True)
                ref = gt_ref[key]
                ev = os.path.join(wd, tag + ".gtsam.eval.json")
                run([cpl, "eval", gt_g2o, ref["g2o"], "--labels", truth, "--estimated-labels", gt_tsv,
                     "--graph", corrupted, "--report", ev], base + ".gtsam.eval.log")
                row.update(score(json.load(open(ev)), "gtsam"))
                err = c["graph"].error(to_values(read_poses(gt_g2o)))
                row.update(gtsam_clean_error=err, gtsam_ratio=err / ref["error"])
            if rc == 0 and rc2 == 0:
                row["speed_ratio"] = row["gtsam_cpu"] / row["ours_cpu"]
            trials.append(row)
            print(f"   {tag}: {n_out} outliers | ours P {row.get('ours_precision', float('nan')):.3f} "
                  f"R {row.get('ours_recall', float('nan')):.3f} ratio {row.get('ours_ratio', float('nan')):.4g} "
                  f"cpu {cpu:.2f} s{' TIMEOUT' if rc is None else ''} | GTSAM P "
                  f"{row.get('gtsam_precision', float('nan')):.3f} R {row.get('gtsam_recall', float('nan')):.3f} "
                  f"ratio {row.get('gtsam_ratio', float('nan')):.4g} cpu {cpu2:.2f} s"
                  f"{' TIMEOUT' if rc2 is None else ''}", flush=True)

    finished = datetime.datetime.now(datetime.timezone.utc)
    md = render(args, grid, seeds, trials, clean, gt_ref, verify, wd, started, finished, load0, os.getloadavg())
    print()
    print(md)
    if args.out != "-":
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as fh:
            fh.write(md)
        tsv = os.path.splitext(args.out)[0] + ".tsv"
        write_tsv(tsv, trials)
        print(f"wrote {args.out} and {tsv}")


def score(ev, who):
    d, a = ev["detection"], ev["ate"]
    return {f"{who}_precision": d["precision"], f"{who}_recall": d["recall"], f"{who}_fp": d["false_positives"],
            f"{who}_fn": d["false_negatives"], f"{who}_tp": d["true_positives"],
            f"{who}_exact": int(d["false_positives"] == 0 and d["false_negatives"] == 0),
            f"{who}_ate_t": a["translation_rmse"], f"{who}_ate_r": a["rotation_rmse"]}


TSV_COLUMNS = ["dataset", "kind", "rate", "seed", "n", "m", "loop_closures", "outliers",
               "ours_precision", "ours_recall", "ours_tp", "ours_fp", "ours_fn", "ours_exact", "ours_ratio",
               "ours_ate_t", "ours_ate_r", "ours_cpu", "ours_wall", "ours_timeout", "ours_certified",
               "ours_noise_scale", "ours_detection_threshold", "ours_gnc_iterations",
               "gtsam_precision", "gtsam_recall", "gtsam_tp", "gtsam_fp", "gtsam_fn", "gtsam_exact", "gtsam_ratio",
               "gtsam_ate_t", "gtsam_ate_r", "gtsam_cpu", "gtsam_wall", "gtsam_timeout", "gtsam_cpu_import",
               "gtsam_cpu_optimize", "gtsam_fractional", "speed_ratio"]


def write_tsv(path, trials):
    def cell(v):
        if v is None:
            return ""
        if isinstance(v, bool):
            return str(int(v))
        if isinstance(v, float):
            return f"{v:.10g}"
        return str(v)

    with open(path, "w") as fh:
        fh.write("\t".join(TSV_COLUMNS) + "\n")
        for r in trials:
            fh.write("\t".join(cell(r.get(c)) for c in TSV_COLUMNS) + "\n")


def cpu_model():
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "?"


def f3(x, spec=".3f"):
    return "n/a" if x is None else format(x, spec)


def render(args, grid, seeds, trials, clean, gt_ref, verify, wd, started, finished, load0, load1):
    import importlib.metadata as md

    def sha(path):
        with open(path, "rb") as fh:
            return hashlib.sha256(fh.read()).hexdigest()[:16]

    cpl = os.path.abspath(args.cplsync)
    ver = subprocess.run([cpl, "--version"], capture_output=True, text=True).stdout.strip()
    nproc = subprocess.run(["nproc"], capture_output=True, text=True).stdout.strip()
    L = []
    L.append("# Wrong loop closures: cplsync `--robust tls` vs GTSAM 4.3 GNC (TLS)")
    L.append("")
    L.append(f"Date: {started:%Y-%m-%d %H:%M} UTC (run took {(finished - started).total_seconds():.0f} s). "
             f"Machine: `{cpu_model()}` (/proc/cpuinfo), nproc {nproc}, {platform.platform()}; load average "
             f"{load0[0]:.2f} at the start, {load1[0]:.2f} at the end (the machine is shared).")
    L.append(f"Software: {ver} (binary `{cpl}`, sha256 {sha(cpl)}...), gtsam {md.version('gtsam')} (PyPI "
             f"wheel, single-threaded: no TBB), numpy {np.__version__}, Python {platform.python_version()}.")
    L.append("")
    L.append("Command:")
    L.append("")
    L.append("```")
    L.append("python3 bench/robust_gtsam.py " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    L.append("```")
    L.append("")
    L.append("Per trial (dataset D, kind K, rate P, seed S; files in the work directory):")
    L.append("")
    L.append("```")
    L.append("cplsync solve D.g2o -o D.clean_opt.g2o --report D.clean_opt.json        # once per dataset")
    L.append("cplsync simulate outliers D.g2o -o C.g2o --rate P --kind K --seed S --labels C.truth.tsv")
    L.append("cplsync solve C.g2o --robust tls -o C.ours.g2o --labels C.ours.tsv --report C.ours.json   # timed")
    L.append(f"{os.path.basename(sys.executable)} bench/robust_gtsam.py {CHILD_FLAG} C.g2o C.gtsam.g2o C.gtsam.tsv "
             "C.gtsam.json   # timed: GTSAM GNC")
    L.append("cplsync eval C.ours.g2o D.clean_opt.g2o --labels C.truth.tsv --estimated-labels C.ours.tsv "
             "--graph C.g2o --report C.ours.eval.json")
    L.append("cplsync certify D.g2o C.ours.g2o --report C.ours.certify.json")
    L.append("cplsync eval C.gtsam.g2o D.gtsam_clean_lm.g2o --labels C.truth.tsv --estimated-labels C.gtsam.tsv "
             "--graph C.g2o --report C.gtsam.eval.json")
    L.append("```")
    L.append("")
    thr = sorted(verify.get("threshold", []))
    exp = sorted(verify.get("expected", []))
    kmin = min(verify.get("known_min_weight", [1.0]))
    L.append("GTSAM setup: `GncLMParams()` (LevenbergMarquardtParams defaults inside: maxIterations 100, "
             "relative/absolute error decrease 1e-5, lambdaInitial 1e-5), `setLossType(GncLossType.TLS)`, "
             "`setKnownInliers(odometry edge indices + [index of the prior])`; GNC parameters as run: "
             f"`{verify.get('params', '?')}`. One BetweenFactorPose2 per EDGE_SE2 line (factor index = edge "
             "index) with `noiseModel.Gaussian.Information(I)` (I the file's full 3x3 information), then a "
             "PriorFactorPose2 (sigma 1e-6) on the first pose at its initial value. "
             "`GncLMOptimizer.setInlierCostThresholdsAtProbability(0.99)`: `getInlierCostThresholds()` was "
             f"{', '.join(f'{t:.10g}' for t in thr) or '?'} for every factor of every run (asserted equal to "
             f"0.5 * chi2inv(0.99, 3) = {', '.join(f'{t:.10g}' for t in exp) or '?'}; it is also the "
             "constructor's default), against the factor error 0.5 * Mahalanobis^2: an edge is an inlier "
             "when its Mahalanobis^2 (GTSAM's Logmap residual, full information) is <= 11.3449, the number "
             "ours uses on its r^2. Initial values: the corrupted file's VERTEX_SE2 lines (below). Labels: "
             "inlier when the final `getWeights()` entry is > 0.5 (GNC's TLS weights lie in [0, 1]; column "
             "\"fractional\" of the TSV counts loop closures ending strictly between 1e-4 and 1 - 1e-4); "
             f"the known inliers' weights stayed 1 (min {kmin:.6g}).")
    L.append("")
    L.append("Ours: `--robust tls` with its defaults: threshold r^2 <= 11.3449 (chi-square(3) 0.99 quantile) on "
             "the isotropic model's whitened residual (kappa = 2 I33, tau = 2/tr(I_xy^-1)), known inliers = "
             "the odometry, and a noise-scale calibration pass (GNC at the threshold times the median "
             "accepted r^2 over the chi-square(3) median); it does not use the file's vertices (chordal "
             "initialization). Threads: " + (f"`--threads {args.threads}`" if args.threads is not None
                                              else "its default (every core)") + ".")
    L.append("")
    L.append("Initial values and references per dataset:")
    L.append("")
    L.append("| dataset | n | m | VERTEX_SE2 lines in the clean file | initial values of GTSAM (the corrupted "
             "file's vertices) | certified clean optimum (ours) | GTSAM clean LM from them: error, its, s |")
    L.append("| --- | ---: | ---: | ---: | --- | ---: | ---: |")
    for name, c in clean.items():
        refs = [r for (d, _), r in gt_ref.items() if d == name]
        init = "the file's own estimates" if c["vertices"] >= c["G"].n else "the clean certified optimum"
        cells = "; ".join(f"{r['error']:.10g}, {r['iterations']}, {r['seconds']:.2f}"
                          f"{' (timeout)' if r['timed_out'] else ''}" for r in refs) or "n/a"
        L.append(f"| {name} | {c['G'].n} | {c['G'].m} | {c['vertices']} | {init} | {c['f']:.10g} "
                 f"({'certified' if c['certified'] else 'NOT certified'}) | {cells} |")
    L.append("")
    L.append("Each cell: ours / GTSAM. precision, recall: medians over the seeds (positive = outlier; "
             "precision = rejected outliers / rejected edges, recall = rejected outliers / outliers, all "
             "edges). exact: trials with every outlier rejected and no inlier rejected. clean ratio: clean "
             "graph's objective at the returned poses / at the method's clean optimum, each in its own "
             "objective (ours: isotropic model, via `cplsync certify`; GTSAM: its graph error), median (max). "
             "ATE: translation RMSE after alignment against the method's own clean reference, median. CPU: "
             "user + sys of the whole process (os.wait4), median (max); GTSAM's includes about "
             f"{f3(median([r.get('gtsam_cpu_import') for r in trials]), '.2f')} s of Python start-up and "
             "imports (median; GncLMOptimizer construction + optimize() alone in the last column). "
             "speed: median over the trials of GTSAM CPU / ours CPU (both finished).")
    L.append("")
    L.append("| dataset | kind | rate | outliers / loop closures | seeds | precision | recall | exact | clean ratio "
             "| ATE transl. | CPU s | timeouts | speed GTSAM/ours | GTSAM optimize CPU s |")
    L.append("| --- | --- | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name, kind, rate in grid:
        rs = [r for r in trials if (r["dataset"], r["kind"], r["rate"]) == (name, kind, rate)]
        if not rs:
            continue

        def pair(key, spec=".3f", agg=median):
            return " / ".join(f3(agg([r.get(f"{w}_{key}") for r in rs]), spec) for w in ("ours", "gtsam"))

        def med_max(key, spec):
            out = []
            for w in ("ours", "gtsam"):
                xs = [r.get(f"{w}_{key}") for r in rs]
                out.append(f"{f3(median(xs), spec)} ({f3(maximum(xs), spec)})")
            return " / ".join(out)

        exact = " / ".join(f"{sum(r.get(f'{w}_exact', 0) for r in rs)}/{len(rs)}" for w in ("ours", "gtsam"))
        tos = " / ".join(str(sum(1 for r in rs if r[f"{w}_timeout"])) for w in ("ours", "gtsam"))
        outl = "/".join(sorted({str(r["outliers"]) for r in rs})) + " / " + \
               "/".join(sorted({str(r["loop_closures"]) for r in rs}))
        L.append(f"| {name} | {kind} | {rate:g} | {outl} | {','.join(str(r['seed']) for r in rs)} | "
                 f"{pair('precision')} | {pair('recall')} | {exact} | {med_max('ratio', '.6g')} | "
                 f"{pair('ate_t', '.3g')} | {med_max('cpu', '.2f')} | {tos} | "
                 f"{f3(median([r.get('speed_ratio') for r in rs]), '.2f')} | "
                 f"{f3(median([r.get('gtsam_cpu_optimize') for r in rs]), '.2f')} |")
    L.append("")
    L.append("Per trial (also in the TSV next to this file, with more columns):")
    L.append("")
    L.append("| trial | outliers | ours: TP, FP, FN, clean ratio, ATE, CPU s | GTSAM: TP, FP, FN, fractional "
             "weights, clean ratio, ATE, CPU s |")
    L.append("| --- | ---: | ---: | ---: |")
    for r in trials:
        def cells(w, extra=""):
            if r[f"{w}_timeout"]:
                return f"timeout after {r[f'{w}_wall']:.0f} s"
            return (f"{r[f'{w}_tp']}, {r[f'{w}_fp']}, {r[f'{w}_fn']}, {extra}{r[f'{w}_ratio']:.6g}, "
                    f"{r[f'{w}_ate_t']:.3g}, {r[f'{w}_cpu']:.2f}")
        L.append(f"| {r['dataset']} {r['kind']} {r['rate']:g} seed {r['seed']} | {r['outliers']} | {cells('ours')} | "
                 f"{cells('gtsam', str(r.get('gtsam_fractional', '')) + ', ')} |")
    L.append("")
    L.append(f"Outputs of this run (graphs, poses, labels, reports, logs): `{wd}`.")
    L.append("")
    return "\n".join(L)


if __name__ == "__main__":
    main()
