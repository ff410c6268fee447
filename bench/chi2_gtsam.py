#!/usr/bin/env python3
"""Chi-square benchmark against GTSAM 4.3's Levenberg-Marquardt (issue 13).

Question: does `cplsync solve G.g2o --objective chi2` reach a chi-square <= the one GTSAM's LM reaches
(a) from the file's own initial estimates and (b) from cplsync's chordal initialization
(`cplsync init`), on every bundled planar graph?

Usage (the script creates the venv with `gtsam==4.3.0` and `scipy` from PyPI if it is missing, then
re-executes itself inside it; the whole run takes a few minutes on 2 cores):

    python3 bench/chi2_gtsam.py --cplsync /work/main/target/release/cplsync \
        --datasets /work/shared/datasets --venv /tmp/gtsam-venv

or, with an existing environment that has gtsam 4.3.0, numpy and scipy:

    /tmp/gtsam-venv/bin/python bench/chi2_gtsam.py --cplsync target/release/cplsync

Options: --graphs CSAIL,MIT,... (default: the seven pose graphs; victoriaPark has landmarks and is
skipped), --timeout S (wall-clock cap of each GTSAM LM run, default 120 s; a capped run is reported
as such), --workdir DIR (default: a fresh temporary directory), --out FILE (default:
bench/results/chi2_gtsam.md next to this script; `-` for none).

Every set of poses is evaluated with ONE formula, g2o's chi-square (no factor 1/2):
    chi2 = sum over EDGE_SE2 lines of e^T I e,
    e = (R_z^T (R_i^T (t_j - t_i) - t_z), wrap(theta_j - theta_i - theta_z)), wrap to (-pi, pi],
I the full symmetric 3x3 information from the file's upper triangle I11 I12 I13 I22 I23 I33.
The numpy evaluator below is checked against the `chi2` field of cplsync's JSON report (1e-9 relative).

GTSAM side: BetweenFactorPose2(i, j, Pose2(dx, dy, dtheta), noiseModel.Gaussian.Information(I)) per
edge (Pose2's tangent order is (x, y, theta), the file's order) and a PriorFactorPose2 (sigma 1e-6) on
the first pose at its starting value to fix the gauge. The script checks, on every graph, that
gtsam.readG2o builds the same graph (same error, same initial values) and that 2 * graph.error equals
the Logmap chi-square computed in numpy: in the PyPI wheel of GTSAM 4.3.0 the BetweenFactorPose2
error is Pose2.Logmap(z^-1 x_i^-1 x_j), not g2o's (x, y, theta) of the same relative pose: the two agree
to first order in the rotation residuals only, and their minima differ (a lot where the translation
information is very anisotropic, e.g. MIT, CSAIL, manhattan).
LevenbergMarquardtParams: defaults, maxIterations 1000, relative and absolute error tolerances 1e-12;
the loop is NonlinearOptimizer::defaultOptimize's (iterate, gtsam.checkConvergence), written out so
that each run can be capped by --timeout.

Besides GTSAM from cplsync's chi2 answer, the script also runs a few exact Gauss-Newton steps on the
g2o chi-square itself (numpy/scipy, analytic Jacobian, gauge fixed at the first pose, backtracking) from
each answer: "GN polish". GTSAM's LM minimizes the Logmap chi-square, so it can move away from a g2o
minimum; the GN polish shows directly whether the g2o chi-square of an answer can still be lowered.
"""

import argparse
import datetime
import hashlib
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
GRAPHS = ["CSAIL", "MIT", "intel", "manhattan", "M3500", "kitti_05", "city10000"]
GTSAM_VERSION = "4.3.0"


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cplsync", default=os.path.join(REPO, "target", "release", "cplsync"))
    ap.add_argument("--datasets", default="/work/shared/datasets")
    ap.add_argument("--venv", default="/tmp/gtsam-venv")
    ap.add_argument("--graphs", default=",".join(GRAPHS))
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds per GTSAM LM run")
    ap.add_argument("--workdir", default=None)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "chi2_gtsam.md"))
    return ap.parse_args()


def ensure_env(args):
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
    if os.environ.get("CHI2_GTSAM_REEXEC"):
        sys.exit(f"{sys.executable} lacks gtsam=={GTSAM_VERSION}/numpy/scipy even after setup")
    py = os.path.join(args.venv, "bin", "python")
    if not os.path.exists(py):
        print(f"creating venv {args.venv} (gtsam=={GTSAM_VERSION}, scipy)", flush=True)
        subprocess.run([sys.executable, "-m", "venv", args.venv], check=True)
    subprocess.run([py, "-m", "pip", "install", "-q", f"gtsam=={GTSAM_VERSION}", "numpy", "scipy"], check=True)
    os.environ["CHI2_GTSAM_REEXEC"] = "1"
    os.execv(py, [py, os.path.abspath(__file__)] + sys.argv[1:])


ARGS = parse_args()
ensure_env(ARGS)

import gtsam  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402
import scipy.sparse as sp  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402


# ----------------------------------------------------------------------------------------------
# g2o parsing and the chi-square (numpy, vectorized)


class Graph:
    def __init__(self, path):
        verts, rows = {}, []
        with open(path) as fh:
            for line in fh:
                t = line.split()
                if not t:
                    continue
                if t[0] == "VERTEX_SE2":
                    verts[int(t[1])] = [float(x) for x in t[2:5]]
                elif t[0] == "EDGE_SE2":
                    rows.append([float(x) for x in t[1:12]])
                elif not t[0].startswith("#"):
                    raise ValueError(f"{path}: unexpected line {t[0]}")
        E = np.array(rows)
        self.ids_i = E[:, 0].astype(np.int64)
        self.ids_j = E[:, 1].astype(np.int64)
        self.ids = np.unique(np.concatenate([self.ids_i, self.ids_j]))
        index = {int(k): n for n, k in enumerate(self.ids)}
        self.index = index
        self.i = np.array([index[int(k)] for k in self.ids_i])
        self.j = np.array([index[int(k)] for k in self.ids_j])
        self.z = E[:, 2:5].copy()
        u = E[:, 5:11]
        I = np.empty((len(E), 3, 3))
        I[:, 0, 0], I[:, 0, 1], I[:, 0, 2] = u[:, 0], u[:, 1], u[:, 2]
        I[:, 1, 0], I[:, 1, 1], I[:, 1, 2] = u[:, 1], u[:, 3], u[:, 4]
        I[:, 2, 0], I[:, 2, 1], I[:, 2, 2] = u[:, 2], u[:, 4], u[:, 5]
        self.I = I
        self.L = np.linalg.cholesky(I)  # I = L L^T; whitened residual L^T e
        self.n, self.m = len(self.ids), len(E)
        self.vertices = verts
        self.has_vertices = len(verts) > 0

    def file_initial(self):
        """The file's VERTEX_SE2 estimates; without any, readG2o's rule: for each edge in file order,
        an unseen first pose gets the identity, an unseen second pose x_i * z (odometry)."""
        P = np.full((self.n, 3), np.nan)
        if self.has_vertices:
            for k, v in self.verts_items():
                P[self.index[k]] = v
        else:
            for a, b, z in zip(self.i, self.j, self.z):
                if np.isnan(P[a, 0]):
                    P[a] = 0.0
                if np.isnan(P[b, 0]):
                    c, s = np.cos(P[a, 2]), np.sin(P[a, 2])
                    P[b] = [P[a, 0] + c * z[0] - s * z[1], P[a, 1] + s * z[0] + c * z[1],
                            wrap(P[a, 2] + z[2])]
        assert not np.isnan(P).any(), "pose without an initial estimate"
        return P

    def verts_items(self):
        return [(k, v) for k, v in self.vertices.items() if k in self.index]


def wrap(a):
    """Wrap angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def residuals(G, P):
    """g2o's EDGE_SE2 error per edge: (R_z^T (R_i^T (t_j - t_i) - t_z), wrap(th_j - th_i - th_z))."""
    ci, si = np.cos(P[G.i, 2]), np.sin(P[G.i, 2])
    dx, dy = P[G.j, 0] - P[G.i, 0], P[G.j, 1] - P[G.i, 1]
    bx = ci * dx + si * dy - G.z[:, 0]
    by = -si * dx + ci * dy - G.z[:, 1]
    cz, sz = np.cos(G.z[:, 2]), np.sin(G.z[:, 2])
    return np.stack([cz * bx + sz * by, -sz * bx + cz * by, wrap(P[G.j, 2] - P[G.i, 2] - G.z[:, 2])], 1)


def chi2(G, P):
    e = residuals(G, P)
    return float(np.einsum("ei,eij,ej->", e, G.I, e))


def logmap_chi2(G, P):
    """The same sum with e replaced by Pose2.Logmap of the error pose (GTSAM's BetweenFactor error)."""
    e = residuals(G, P)
    th = e[:, 2]
    small = np.abs(th) < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th * th / 6.0, np.sin(th) / ths)  # V = [[a, -b], [b, a]]
    b = np.where(small, th / 2.0, (1.0 - np.cos(th)) / ths)
    det = a * a + b * b
    v = np.stack([(a * e[:, 0] + b * e[:, 1]) / det, (-b * e[:, 0] + a * e[:, 1]) / det, th], 1)
    return float(np.einsum("ei,eij,ej->", v, G.I, v))


def jacobian(G, P):
    """Sparse Jacobian of the whitened residuals L^T e (3m x 3n) w.r.t. (x, y, theta) of every pose."""
    ci, si = np.cos(P[G.i, 2]), np.sin(P[G.i, 2])
    cz, sz = np.cos(G.z[:, 2]), np.sin(G.z[:, 2])
    dx, dy = P[G.j, 0] - P[G.i, 0], P[G.j, 1] - P[G.i, 1]
    m = G.m
    Rz_T = np.stack([np.stack([cz, sz], 1), np.stack([-sz, cz], 1)], 1)  # (m,2,2)
    Ri_T = np.stack([np.stack([ci, si], 1), np.stack([-si, ci], 1)], 1)
    A = Rz_T @ Ri_T  # d e_t / d t_j
    dRi_T = np.stack([np.stack([-si, ci], 1), np.stack([-ci, -si], 1)], 1)
    dth = (Rz_T @ (dRi_T @ np.stack([dx, dy], 1)[:, :, None]))[:, :, 0]  # d e_t / d th_i
    Ji = np.zeros((m, 3, 3))
    Jj = np.zeros((m, 3, 3))
    Ji[:, :2, :2] = -A
    Ji[:, :2, 2] = dth
    Ji[:, 2, 2] = -1.0
    Jj[:, :2, :2] = A
    Jj[:, 2, 2] = 1.0
    LT = np.transpose(G.L, (0, 2, 1))
    Wi, Wj = LT @ Ji, LT @ Jj
    rows = np.repeat(np.arange(3 * m).reshape(m, 3, 1), 3, axis=2)
    ci_ = (3 * G.i)[:, None, None] + np.arange(3)[None, None, :]
    cj_ = (3 * G.j)[:, None, None] + np.arange(3)[None, None, :]
    ci_ = np.broadcast_to(ci_, (m, 3, 3))
    cj_ = np.broadcast_to(cj_, (m, 3, 3))
    data = np.concatenate([Wi.ravel(), Wj.ravel()])
    r = np.concatenate([rows.ravel(), rows.ravel()])
    c = np.concatenate([ci_.ravel(), cj_.ravel()])
    return sp.csr_matrix((data, (r, c)), shape=(3 * m, 3 * G.n))


def whitened(G, P):
    e = residuals(G, P)
    return np.einsum("eji,ej->ei", G.L, e).ravel()  # L^T e


def check_jacobian(G, P, rng):
    J = jacobian(G, P)
    d = rng.standard_normal(3 * G.n) * 1e-6
    fd = (whitened(G, P + d.reshape(-1, 3)) - whitened(G, P - d.reshape(-1, 3))) / 2.0
    lin = J @ d
    err = np.abs(fd - lin).max() / max(np.abs(lin).max(), 1e-300)
    assert err < 1e-5, f"analytic Jacobian disagrees with finite differences ({err:.2e})"
    return err


def check_gtsam_jacobians(G, graph, P, count=5):
    """GTSAM's linearization of BetweenFactorPose2 vs central differences of its whitened error
    (perturbations through Pose2.retract, GTSAM's own chart), on the edges with the largest rotation
    residuals below 2 rad: shows that GTSAM's LM is exact Gauss-Newton on its own (Logmap) error."""
    th = np.abs(residuals(G, P)[:, 2])
    cand = np.where(th < 2.0)[0]
    picks = cand[np.argsort(-th[cand])[:count]]
    values = to_values(G, P)
    worst = 0.0
    for k in picks:
        f = graph.at(int(k))
        A, _ = f.linearize(values).jacobian()
        num = np.zeros_like(A)
        h = 1e-6
        for col, key in enumerate(f.keys()):
            base = values.atPose2(key)
            for d in range(3):
                dv = np.zeros(3)
                dv[d] = h
                vp, vm = gtsam.Values(values), gtsam.Values(values)
                vp.update(key, base.retract(dv))
                vm.update(key, base.retract(-dv))
                num[:, 3 * col + d] = (f.whitenedError(vp) - f.whitenedError(vm)) / (2 * h)
        worst = max(worst, np.abs(A - num).max() / max(np.abs(A).max(), 1e-300))
    assert worst < 1e-5, f"GTSAM's Jacobian disagrees with central differences ({worst:.2e})"
    return worst, float(th[picks].max()) if len(picks) else 0.0


def gn_polish(G, P, steps=50):
    """Gauss-Newton on the g2o chi-square (gauge: first pose fixed), backtracking line search.
    Returns (chi2 after, GN-predicted decrease at the start, steps taken)."""
    P = P.copy()
    f = chi2(G, P)
    predicted0 = None
    taken = 0
    for _ in range(steps):
        J = jacobian(G, P)[:, 3:]
        r = whitened(G, P)
        g = J.T @ r
        H = (J.T @ J).tocsc()
        delta = spla.spsolve(H, -g)
        predicted = float(-(g @ delta))  # |r|^2 - |r + J delta|^2 = -2 g.d - |J d|^2 = -g.d
        if predicted0 is None:
            predicted0 = predicted
        if not (predicted > 1e-14 * f):
            break
        alpha, improved = 1.0, False
        for _ in range(30):
            Q = P.copy()
            Q[1:] += alpha * delta.reshape(-1, 3)
            fq = chi2(G, Q)
            if fq < f:
                improved = True
                break
            alpha *= 0.5
        if not improved:
            break
        rel = (f - fq) / f
        P, f, taken = Q, fq, taken + 1
        if rel < 1e-15:
            break
    return f, (predicted0 or 0.0), taken


# ----------------------------------------------------------------------------------------------
# GTSAM


def to_values(G, P):
    v = gtsam.Values()
    for n, k in enumerate(G.ids):
        v.insert(int(k), gtsam.Pose2(float(P[n, 0]), float(P[n, 1]), float(P[n, 2])))
    return v


def from_values(G, v):
    P = np.empty((G.n, 3))
    for n, k in enumerate(G.ids):
        p = v.atPose2(int(k))
        P[n] = (p.x(), p.y(), p.theta())
    return P


def gtsam_graph(G):
    graph = gtsam.NonlinearFactorGraph()
    for a, b, z, I in zip(G.ids_i, G.ids_j, G.z, G.I):
        graph.add(gtsam.BetweenFactorPose2(int(a), int(b), gtsam.Pose2(*map(float, z)),
                                           gtsam.noiseModel.Gaussian.Information(I)))
    return graph


def lm_params():
    p = gtsam.LevenbergMarquardtParams()
    p.setMaxIterations(1000)
    p.setRelativeErrorTol(1e-12)
    p.setAbsoluteErrorTol(1e-12)
    return p


def run_lm(G, graph, P0, timeout):
    """GTSAM LM from poses P0 (gauge fixed by a tight prior on the first pose at P0).
    The loop is NonlinearOptimizer::defaultOptimize's, with a wall-clock cap."""
    g = gtsam.NonlinearFactorGraph(graph)
    k0 = int(G.ids[0])
    g.add(gtsam.PriorFactorPose2(k0, gtsam.Pose2(*map(float, P0[0])), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    params = lm_params()
    t0 = time.perf_counter()
    opt = gtsam.LevenbergMarquardtOptimizer(g, to_values(G, P0), params)
    new = opt.error()
    timed_out = False
    if new > params.getErrorTol():
        while True:
            cur = new
            opt.iterate()
            new = opt.error()
            if opt.iterations() >= params.getMaxIterations():
                break
            if gtsam.checkConvergence(params, cur, new) or not np.isfinite(cur):
                break
            if time.perf_counter() - t0 > timeout:
                timed_out = True
                break
    secs = time.perf_counter() - t0
    P = from_values(G, opt.values())
    return dict(P=P, chi2=chi2(G, P), iterations=opt.iterations(), seconds=secs, timed_out=timed_out,
                gtsam_error=graph.error(opt.values()), lambda_=opt.lambda_())


# ----------------------------------------------------------------------------------------------
# cplsync


def read_poses(G, path):
    P = np.full((G.n, 3), np.nan)
    with open(path) as fh:
        for line in fh:
            t = line.split()
            if t and t[0] == "VERTEX_SE2":
                P[G.index[int(t[1])]] = [float(x) for x in t[2:5]]
    assert not np.isnan(P).any(), f"{path}: missing poses"
    return P


def run(cmd, log, timeout=600):
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, check=True, timeout=timeout)
    return time.perf_counter() - t0


# ----------------------------------------------------------------------------------------------


def rel(a, b):
    return abs(a - b) / max(abs(b), 1e-300)


def fmt(x):
    return f"{x:.12g}"


def main():
    args = ARGS
    cpl = os.path.abspath(args.cplsync)
    if not os.access(cpl, os.X_OK):
        sys.exit(f"cplsync binary not found: {cpl}")
    wd = args.workdir or tempfile.mkdtemp(prefix="chi2_gtsam.")
    os.makedirs(wd, exist_ok=True)
    graphs = [g for g in args.graphs.split(",") if g]
    rng = np.random.default_rng(13)
    started = datetime.datetime.now(datetime.timezone.utc)
    print(f"work dir {wd}", flush=True)

    rows, conv, cmds = [], [], []
    for name in graphs:
        path = os.path.join(args.datasets, f"{name}.g2o")
        G = Graph(path)
        print(f"== {name}: n = {G.n}, m = {G.m}, VERTEX_SE2 lines: {len(G.vertices)}", flush=True)
        P_file = G.file_initial()

        # cplsync: chordal init, chi2 solve, default (isotropic) solve
        init_out = os.path.join(wd, f"{name}.init.g2o")
        chi_out, chi_rep = os.path.join(wd, f"{name}.chi2.g2o"), os.path.join(wd, f"{name}.chi2.json")
        iso_out, iso_rep = os.path.join(wd, f"{name}.iso.g2o"), os.path.join(wd, f"{name}.iso.json")
        c_init = [cpl, "init", path, "-o", init_out]
        c_chi = [cpl, "solve", path, "--objective", "chi2", "-o", chi_out, "--report", chi_rep]
        c_iso = [cpl, "solve", path, "-o", iso_out, "--report", iso_rep]
        cmds += [c_init, c_chi, c_iso]
        run(c_init, os.path.join(wd, f"{name}.init.log"))
        wall_chi = run(c_chi, os.path.join(wd, f"{name}.chi2.log"))
        run(c_iso, os.path.join(wd, f"{name}.iso.log"))
        P_init = read_poses(G, init_out)
        P_chi = read_poses(G, chi_out)
        P_iso = read_poses(G, iso_out)
        rep = json.load(open(chi_rep))
        rep_iso = json.load(open(iso_rep))

        # the evaluator against cplsync's own chi2 (same formula, its returned poses)
        c_chi2, c_iso2 = chi2(G, P_chi), chi2(G, P_iso)
        assert rel(c_chi2, rep["chi2"]) <= 1e-9, (name, c_chi2, rep["chi2"])
        assert rel(c_iso2, rep_iso["chi2"]) <= 1e-9, (name, c_iso2, rep_iso["chi2"])
        jac_err = check_jacobian(G, P_chi, rng)

        # GTSAM graph: our own, checked against readG2o and against the Logmap chi-square
        graph = gtsam_graph(G)
        rg, rv = gtsam.readG2o(path, False)
        P_rg = from_values(G, rv)
        assert rg.size() == G.m
        assert np.abs(P_rg - P_file).max() <= 1e-9 * (1 + np.abs(P_file).max()), "readG2o initial values differ"
        v_file = to_values(G, P_file)
        e_mine, e_rg = graph.error(v_file), rg.error(v_file)
        assert rel(e_rg, e_mine) <= 1e-12, (name, e_rg, e_mine)
        checks = {}
        for label, P in (("file", P_file), ("chordal", P_init), ("cplsync chi2", P_chi)):
            e2 = 2.0 * graph.error(to_values(G, P))
            lc, gc = logmap_chi2(G, P), chi2(G, P)
            assert rel(e2, lc) <= 1e-9, (name, label, e2, lc)
            checks[label] = (e2, lc, gc)
        conv.append((name, checks, e_rg, e_mine))
        gt_jac = check_gtsam_jacobians(G, graph, P_file)

        # GTSAM LM runs
        lm = {}
        for label, P0 in (("file", P_file), ("chordal", P_init), ("cplsync", P_chi)):
            r = run_lm(G, graph, P0, args.timeout)
            r["polish"] = gn_polish(G, r["P"])
            lm[label] = r
            print(f"   GTSAM LM from {label:8s}: chi2 {fmt(r['chi2'])}  its {r['iterations']}  "
                  f"{r['seconds']:.2f} s{'  TIMEOUT' if r['timed_out'] else ''}  "
                  f"graph.error {fmt(r['gtsam_error'])}  (2*error {fmt(2 * r['gtsam_error'])})", flush=True)
        polish_chi = gn_polish(G, P_chi)
        cg = rep["chi2_gap"]
        row = dict(name=name, n=G.n, m=G.m, has_vertices=G.has_vertices,
                   file_chi2=chi2(G, P_file), file_err=graph.error(v_file),
                   chordal_chi2=chi2(G, P_init), lm=lm, iso_chi2=c_iso2, iso_f=rep_iso["objective"],
                   chi2=c_chi2, lb=cg["lower_bound"], rel_gap=cg["relative_gap"],
                   secs=rep["timings"]["total"], wall=wall_chi, certified=cg.get("minorant_certified"),
                   refine_its=cg.get("refine_iterations"), start_chi2=cg.get("start_chi2"),
                   polish=polish_chi, chi_err=graph.error(to_values(G, P_chi)), jac_err=jac_err,
                   gt_jac=gt_jac)
        best = min(lm["file"]["chi2"], lm["chordal"]["chi2"])
        row["ok"] = c_chi2 <= best * (1 + 1e-12)
        ev = np.linalg.eigvalsh(G.I[:, :2, :2])
        row["aniso"] = float((ev[:, 1] / ev[:, 0]).max())
        row["margin"] = (best - c_chi2) / c_chi2
        rows.append(row)
        print(f"   file init chi2 {fmt(row['file_chi2'])}   cplsync chi2 {fmt(c_chi2)} (report {fmt(rep['chi2'])})  "
              f"LB {fmt(row['lb'])}  gap {row['rel_gap']:.3e}  iso chi2 {fmt(c_iso2)}  "
              f"<= both GTSAM: {'yes' if row['ok'] else 'NO'}  GN polish {fmt(polish_chi[0])}", flush=True)

    finished = datetime.datetime.now(datetime.timezone.utc)
    md = render(args, rows, conv, cmds, wd, started, finished)
    print()
    print(md)
    if args.out != "-":
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as fh:
            fh.write(md)
        print(f"wrote {args.out}")


def lscpu_model():
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        line = next((ln for ln in out.splitlines() if "Model name" in ln), "?")
        return " ".join(line.split())
    except Exception:
        return "?"


def render(args, rows, conv, cmds, wd, started, finished):
    import importlib.metadata as md

    def sha(path):
        with open(path, "rb") as fh:
            return hashlib.sha256(fh.read()).hexdigest()[:16]

    cpl = os.path.abspath(args.cplsync)
    ver = subprocess.run([cpl, "--version"], capture_output=True, text=True).stdout.strip()
    mtime = datetime.datetime.fromtimestamp(os.path.getmtime(cpl), datetime.timezone.utc)
    L = []
    L.append("# Chi-square: cplsync `--objective chi2` vs GTSAM 4.3 Levenberg-Marquardt (issue 13)")
    L.append("")
    L.append(f"Date: {started:%Y-%m-%d %H:%M} UTC (run took {(finished - started).total_seconds():.0f} s). "
             f"Machine: `{lscpu_model()}`, {os.cpu_count()} cores, {platform.platform()}.")
    L.append(f"Software: {ver} (binary sha256 {sha(cpl)}..., built {mtime:%Y-%m-%d %H:%M} UTC), "
             f"gtsam {md.version('gtsam')} (PyPI wheel), numpy {np.__version__}, scipy {scipy.__version__}, "
             f"Python {platform.python_version()}.")
    L.append("")
    L.append("Command:")
    L.append("")
    L.append("```")
    L.append("python3 bench/chi2_gtsam.py " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    L.append("```")
    L.append("")
    L.append("cplsync commands per graph G (outputs in a fresh temporary directory):")
    L.append("")
    L.append("```")
    L.append("cplsync init G.g2o -o G.init.g2o")
    L.append("cplsync solve G.g2o --objective chi2 -o G.chi2.g2o --report G.chi2.json")
    L.append("cplsync solve G.g2o -o G.iso.g2o --report G.iso.json")
    L.append("```")
    L.append("")
    L.append("Every chi2 below is g2o's: sum over EDGE_SE2 of e^T I e, e = (R_z^T (R_i^T (t_j - t_i) - t_z), "
             "wrap(th_j - th_i - th_z)), full 3x3 information, no factor 1/2, evaluated in numpy on the poses "
             "each method returns (it agrees with cplsync's report `chi2` to 1e-9 relative, asserted for both "
             "cplsync solves on every graph). GTSAM: BetweenFactorPose2 with Gaussian.Information(I), a prior "
             "(sigma 1e-6) on the first pose at its start value, LevenbergMarquardtParams defaults with "
             f"maxIterations 1000 and relative/absolute error tolerance 1e-12, capped at {args.timeout:g} s "
             "per run. GTSAM seconds: optimizer construction + iterations; cplsync seconds: the report's "
             "`timings.total` (read, minorant solves and certificate, LM refinement).")
    L.append("")
    L.append("| graph | chi2 of the file's initial estimates | GTSAM LM from file init: chi2, its, s "
             "| GTSAM LM from our chordal init: chi2, its, s | cplsync isotropic optimum's chi2 "
             "| cplsync --objective chi2: chi2, certified lower bound, relative gap, s "
             "| cplsync <= both GTSAM? |")
    L.append("| --- | ---: | ---: | ---: | ---: | ---: | :---: |")
    for r in rows:
        def lmcell(x):
            t = " (timeout)" if x["timed_out"] else ""
            return f"{fmt(x['chi2'])}, {x['iterations']}, {x['seconds']:.2f}{t}"
        dag = "" if r["has_vertices"] else " †"
        L.append(f"| {r['name']} | {fmt(r['file_chi2'])}{dag} | {lmcell(r['lm']['file'])} | "
                 f"{lmcell(r['lm']['chordal'])} | {fmt(r['iso_chi2'])} | "
                 f"{fmt(r['chi2'])}, {fmt(r['lb'])}, {r['rel_gap']:.3e}, {r['secs']:.2f} | "
                 f"{'yes' if r['ok'] else '**no**'} |")
    L.append("")
    L.append("† The file has no VERTEX_SE2 lines; its \"initial estimates\" are those gtsam.readG2o makes "
             "(edges in file order: an unseen first pose gets the identity, an unseen second pose x_i z_ij, "
             "i.e. odometry dead reckoning here). The script checks that readG2o returns exactly these poses "
             "(and, for files with VERTEX_SE2 lines, the file's poses).")
    L.append("")
    bad = [r for r in rows if not r["ok"]]
    lowered = [r for r in rows if r["lm"]["cplsync"]["chi2"] < r["chi2"]]
    polished = [r for r in rows if r["polish"][0] < r["chi2"] * (1 - 1e-12)]
    L.append("Summary (generated from the numbers of this run):")
    L.append("")
    if bad:
        L.append("- cplsync's chi2 is NOT <= both GTSAM values on: " + ", ".join(
            f"{r['name']} (cplsync {fmt(r['chi2'])}, GTSAM file {fmt(r['lm']['file']['chi2'])}, "
            f"chordal {fmt(r['lm']['chordal']['chi2'])})" for r in bad) + ".")
    else:
        L.append(f"- cplsync's chi2 is <= both GTSAM LM results on all {len(rows)} graphs "
                 f"(smallest margin {min(r['margin'] for r in rows):.2e} relative, on "
                 f"{min(rows, key=lambda r: r['margin'])['name']}).")
    if lowered:
        L.append("- GTSAM LM started from cplsync's answer LOWERS its g2o chi2 on: " + ", ".join(
            f"{r['name']} ({fmt(r['chi2'])} -> {fmt(r['lm']['cplsync']['chi2'])})" for r in lowered) + ".")
    else:
        L.append("- GTSAM LM started from cplsync's answer never lowers its g2o chi2 (it moves to the minimum "
                 "of GTSAM's Logmap chi-square, which raises g2o's; table below).")
    if polished:
        L.append("- Gauss-Newton on the g2o chi2 lowers cplsync's answer on: " + ", ".join(
            f"{r['name']} ({fmt(r['chi2'])} -> {fmt(r['polish'][0])})" for r in polished) + ".")
    else:
        L.append("- Gauss-Newton on the g2o chi2 itself cannot lower cplsync's answer on any graph (largest "
                 f"predicted decrease {max(r['polish'][1] for r in rows):.1e}): the refinement ran to "
                 "convergence.")
    timeouts = [f"{r['name']} ({k})" for r in rows for k in ("file", "chordal", "cplsync") if r["lm"][k]["timed_out"]]
    L.append("- GTSAM runs stopped by the timeout: " + (", ".join(timeouts) if timeouts else "none") + ".")
    L.append("")
    L.append("Margin = (min of the two GTSAM chi2 - cplsync chi2) / cplsync chi2 (positive: cplsync lower):")
    L.append("")
    L.append("| graph | n | m | max cond(I_xy) | margin | cplsync LM refinement: start chi2 -> chi2 (steps) "
             "| minorant certified | cplsync wall s |")
    L.append("| --- | ---: | ---: | ---: | ---: | ---: | :---: | ---: |")
    for r in rows:
        L.append(f"| {r['name']} | {r['n']} | {r['m']} | {r['aniso']:.3g} | {r['margin']:+.3e} | "
                 f"{fmt(r['start_chi2'])} -> {fmt(r['chi2'])} ({r['refine_its']}) | {r['certified']} | "
                 f"{r['wall']:.2f} |")
    L.append("")
    L.append("max cond(I_xy): the largest ratio of the eigenvalues of an edge's 2x2 translation information "
             "(how anisotropic the translation noise is; it governs how far the Logmap chi-square that GTSAM "
             "minimizes departs from g2o's, see the last section).")
    L.append("")
    L.append("## Can cplsync's chi2 answer be lowered further?")
    L.append("")
    L.append("GTSAM LM started from cplsync's `--objective chi2` poses, and a Gauss-Newton polish of the g2o "
             "chi-square itself (numpy/scipy, exact Jacobian, first pose fixed, backtracking, <= 50 steps): "
             "predicted = the GN model's decrease at cplsync's poses (r^T J (J^T J)^-1 J^T r).")
    L.append("")
    L.append("| graph | cplsync chi2 | GTSAM LM from it: chi2, its, s | change by GTSAM | "
             "GN polish: predicted decrease | GN polish: chi2 (steps) | change by GN |")
    L.append("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        x = r["lm"]["cplsync"]
        pc, pred, steps = r["polish"]
        L.append(f"| {r['name']} | {fmt(r['chi2'])} | {fmt(x['chi2'])}, {x['iterations']}, {x['seconds']:.2f}"
                 f"{' (timeout)' if x['timed_out'] else ''} | {x['chi2'] - r['chi2']:+.3e} "
                 f"({(x['chi2'] - r['chi2']) / r['chi2']:+.2e} rel) | {pred:.3e} | {fmt(pc)} ({steps}) | "
                 f"{pc - r['chi2']:+.3e} ({(pc - r['chi2']) / r['chi2']:+.2e} rel) |")
    L.append("")
    L.append("The same g2o Gauss-Newton polish applied to GTSAM's answers (the g2o minimum next to them; "
             "GTSAM's LM minimizes the Logmap chi-square, see below; GN steps taken in parentheses):")
    L.append("")
    L.append("| graph | GTSAM from file init -> GN polish | GTSAM from chordal -> GN polish "
             "| GTSAM from cplsync -> GN polish | cplsync chi2 -> GN polish |")
    L.append("| --- | ---: | ---: | ---: | ---: |")
    for r in rows:
        cells = [f"{fmt(r['lm'][k]['chi2'])} -> {fmt(r['lm'][k]['polish'][0])} ({r['lm'][k]['polish'][2]})"
                 for k in ("file", "chordal", "cplsync")]
        L.append(f"| {r['name']} | " + " | ".join(cells)
                 + f" | {fmt(r['chi2'])} -> {fmt(r['polish'][0])} ({r['polish'][2]}) |")
    L.append("")
    L.append("## GTSAM's own error, for the record")
    L.append("")
    L.append("graph.error(values) of the graph without the gauge prior (GTSAM minimizes it; it is half of "
             "the Logmap chi-square, not of g2o's):")
    L.append("")
    L.append("| graph | at file init | GTSAM from file init | GTSAM from chordal | at cplsync chi2 answer "
             "| GTSAM from cplsync |")
    L.append("| --- | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        L.append(f"| {r['name']} | {fmt(r['file_err'])} | {fmt(r['lm']['file']['gtsam_error'])} | "
                 f"{fmt(r['lm']['chordal']['gtsam_error'])} | {fmt(r['chi_err'])} | "
                 f"{fmt(r['lm']['cplsync']['gtsam_error'])} |")
    L.append("")
    L.append("## GTSAM's information convention and readG2o (checked on every graph)")
    L.append("")
    L.append("- `gtsam.readG2o(path)` (GTSAM 4.3.0) reads EDGE_SE2's six numbers as the upper triangle of the "
             "information in (x, y, theta) order, I11 I12 I13 I22 I23 I33, and makes "
             "`noiseModel.Gaussian.Information(I)` (load2D with NoiseFormatG2O; a diagonal I becomes a "
             "Diagonal model): the graph it builds has the same error as ours (BetweenFactorPose2 with "
             "Gaussian.Information of the file's full matrix) to 1e-12 relative at the file's initial "
             "estimates, and its initial Values are the file's VERTEX_SE2 poses (or odometry, see †). It "
             "adds no gauge prior. So readG2o is right, and building the graph by hand is equivalent.")
    L.append("- GTSAM's BetweenFactorPose2 error in this wheel is Pose2.Logmap(z^-1 x_i^-1 x_j) (as GTSAM's "
             "Pose2::ChartAtOrigin is with GTSAM_SLOW_BUT_CORRECT_EXPMAP), not the (x, y, theta) of that pose that g2o uses: "
             "2 * graph.error equals the numpy Logmap chi-square (same I, tangent (V(theta)^-1 t, theta)) to "
             "1e-9 relative at the file init, the chordal init and cplsync's answer (asserted), while the g2o "
             "chi-square differs at second order in the residuals:")
    L.append("")
    L.append("| graph | point | 2 * graph.error | numpy Logmap chi2 | g2o chi2 | (2*error - g2o)/g2o |")
    L.append("| --- | --- | ---: | ---: | ---: | ---: |")
    for name, checks, _, _ in conv:
        for label, (e2, lc, gc) in checks.items():
            L.append(f"| {name} | {label} | {fmt(e2)} | {fmt(lc)} | {fmt(gc)} | {(e2 - gc) / gc:+.2e} |")
    L.append("")
    L.append("  Both use the same relative pose and information; the Logmap's translation part is "
             "V(theta)^-1 t, i.e. t rotated by about -theta/2 and scaled by (theta/2)/sin(theta/2), with theta "
             "the rotation residual. The two chi-squares therefore agree to first order in theta only: close "
             "where rotation residuals are small or the translation information is nearly isotropic, far apart "
             "where a loop closure has both a sizable rotation residual and a very anisotropic I_xy (MIT: "
             "cond(I_xy) up to the value in the table above, so the Logmap can nearly cancel a y residual by "
             "rotating it into x). GTSAM's LM minimizes the Logmap chi-square exactly (its Jacobians match "
             "central differences of its whitened error through Pose2.retract, checked on each graph's five "
             "edges with the largest rotation residuals (< 2 rad) at the file init: max relative deviation "
             f"{max(r['gt_jac'][0] for r in rows):.1e}), so it converges to a minimum of a different function "
             "than g2o's chi-square; its answers' g2o chi2 is above the g2o minimum next to them, which the "
             "GN polish table shows.")
    L.append("- The analytic Jacobian of the g2o residual used by the GN polish is checked against central "
             "differences on every graph (max relative deviation "
             f"{max(r['jac_err'] for r in rows):.1e}).")
    L.append("")
    L.append(f"Outputs of this run (poses, reports, logs): `{wd}`.")
    L.append("")
    return "\n".join(L)


if __name__ == "__main__":
    main()
