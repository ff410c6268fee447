#!/usr/bin/env python3
"""Side-by-side CPU-time benchmark: cplsync against the C++ CPL-Sync, SE-Sync and CPL-SLAM.

For every graph, the solvers run as separate processes, interleaved round-robin
(run 1: cplsync, CPL-Sync, SE-Sync, CPL-SLAM; run 2: ...), K runs each. CPL-SLAM
(fantaosha/CPL-SLAM) also reads landmark graphs (LANDMARK2 lines); the other peers
do not. The time of a run is the child's CPU seconds, user + sys, from the rusage that
os.wait4 returns (microsecond resolution); peak RSS comes from the same rusage.
Every child gets OMP_NUM_THREADS=1, OMP_THREAD_LIMIT=1 and OPENBLAS_NUM_THREADS=1.
The solvers' stdout/stderr go to a log file, never to the terminal.

Standard library only. See README.md beside this file.
"""

import argparse
import datetime
import hashlib
import json
import math
import os
import platform
import re
import select
import shlex
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.abspath(os.path.join(HERE, "..", ".."))

THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    # CHOLMOD (SuiteSparse 5.x) has OpenMP loops with an explicit num_threads(...)
    # clause, which OMP_NUM_THREADS does not cap: without this it starts 3 more threads.
    "OMP_THREAD_LIMIT": "1",
    "OPENBLAS_NUM_THREADS": "1",
}

OURS = "cplsync"
CPL = "CPL-Sync C++"
SE = "SE-Sync C++"
SLAM = "CPL-SLAM C++"
PEERS = (CPL, SE, SLAM)
# Peers whose readers know LANDMARK2 lines. The others print "unrecognized type" per line and
# then solve a different problem (SE-Sync C++: F = 2e-06 on victoriaPark) or never finish
# (CPL-Sync C++), so on graphs with landmarks they are not run (cell "n/a").
LANDMARK_PEERS = (SLAM,)

# peers' final objective line, e.g. "Value of rounded pose estimates F(x): 52.3482"
PEER_OBJ_RE = re.compile(r"Value of rounded pose estimates F\(x\):\s*([-+0-9.eEinfa]+)")
PEER_CERT = "Found global optimum!"
# peers' own total time (wall clock inside the solver, excludes reading the file), last match:
# "Total elapsed computation time: 6.002e-01 seconds"
PEER_TIME_RE = re.compile(r"Total elapsed computation time:\s*([-+0-9.eE]+)\s*seconds")


# ---------------------------------------------------------------- helpers


def machine_info():
    model = "?"
    phys = set()
    pid = core = None
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                k, _, v = line.partition(":")
                k, v = k.strip(), v.strip()
                if k == "model name" and model == "?":
                    model = v
                elif k == "physical id":
                    pid = v
                elif k == "core id":
                    core = v
                elif not k:
                    if core is not None:
                        phys.add((pid, core))
                    pid = core = None
        if core is not None:
            phys.add((pid, core))
    except OSError:
        pass
    mem = "?"
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemTotal:"):
                    mem = "%.1f GiB" % (int(line.split()[1]) / 1048576)
                    break
    except OSError:
        pass
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = None
    return {
        "cpu_model": model,
        "logical_cpus": os.cpu_count(),
        "physical_cores": len(phys) or None,
        "usable_cpus": affinity,
        "memory": mem,
        "kernel": platform.release(),
        "python": platform.python_version(),
        "loadavg": _loadavg(),
        "date_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"),
    }


def _loadavg():
    try:
        with open("/proc/loadavg") as f:
            return " ".join(f.read().split()[:3])
    except OSError:
        return "?"


def sha256(path):
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        return h.hexdigest()
    except OSError:
        return None


def graph_size(path):
    """(n, m, landmarks): distinct pose ids plus distinct landmark ids (LANDMARK2 ids are
    their own namespace, as in CPL-SLAM's reader), measurement lines (g2o EDGE_SE2, TORO
    EDGE2, LANDMARK2) -- the convention of REFERENCE.tsv -- and the landmark count."""
    ids, lms, m = set(), set(), 0
    try:
        with open(path) as f:
            for line in f:
                p = line.split(None, 3)
                if not p:
                    continue
                tag = p[0]
                if tag in ("VERTEX_SE2", "VERTEX2") and len(p) > 1:
                    ids.add(p[1])
                elif tag in ("EDGE_SE2", "EDGE2") and len(p) > 2:
                    ids.add(p[1])
                    ids.add(p[2])
                    m += 1
                elif tag == "LANDMARK2" and len(p) > 2:
                    ids.add(p[1])
                    lms.add(p[2].split(None, 1)[0])
                    m += 1
    except OSError:
        return None, None, None
    return len(ids) + len(lms), m, len(lms)


def load_reference(paths):
    """dataset name -> f_star from REFERENCE.tsv files (dataset, n, m, f_star)."""
    ref = {}
    for p in paths:
        try:
            with open(p) as f:
                for line in f:
                    if line.startswith("#") or not line.strip():
                        continue
                    c = line.rstrip("\n").split("\t")
                    if len(c) >= 4 and c[0] != "dataset":
                        try:
                            ref[c[0]] = float(c[3])
                        except ValueError:
                            pass
        except OSError:
            pass
    return ref


_SUBREAPER = None


def _become_subreaper():
    """Make this process a child subreaper (Linux prctl PR_SET_CHILD_SUBREAPER).

    A child's ru_maxrss starts at the RSS of the process it was forked from (the
    high-water mark survives exec), so a solver forked straight from this Python
    process would never report less than Python's own ~20 MB. Instead each solver is
    forked by a small /bin/sh that exits at once; the orphaned solver is re-parented
    to us (the subreaper), and we wait4 on it directly. The forked subshell waits on a
    pipe before it execs the solver, and we release it only after the launcher has exited:
    a solver that exits within microseconds (e.g. a parse error) would otherwise be reaped
    by the launcher itself, and wait4 here would fail with ECHILD.
    """
    global _SUBREAPER
    if _SUBREAPER is None:
        _SUBREAPER = False
        try:
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            _SUBREAPER = libc.prctl(36, 1, 0, 0, 0) == 0  # PR_SET_CHILD_SUBREAPER
        except Exception:
            _SUBREAPER = False
    return _SUBREAPER


# $1: output file, $2: read end of the go-pipe; the subshell execs the solver once the
# launcher is gone (see _become_subreaper).
_LAUNCH = ('o=$1; f=$2; shift 2; '
           '(read _ <&"$f"; eval "exec $f<&-"; exec "$@") </dev/null >"$o" 2>&1 & echo $!')


def run_once(argv, cwd, env, timeout, out_path):
    """Run argv with stdout+stderr to out_path; cpu, wall, peak RSS and status."""
    t0 = time.monotonic()
    if _become_subreaper():
        go_r, go_w = os.pipe()
        try:
            sh = subprocess.Popen(["/bin/sh", "-c", _LAUNCH, "sh", out_path, str(go_r)] + argv,
                                  cwd=cwd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                  start_new_session=True, pass_fds=(go_r,))
            os.close(go_r)
            go_r = None
            line = sh.stdout.read()
            sh.stdout.close()
            sh.wait()
            pid = int(line.split()[0])
            os.write(go_w, b"go\n")  # the launcher has exited: now the subshell may exec
        except (OSError, ValueError, IndexError) as e:
            return {"status": "fail", "detail": "cannot start: %s" % e, "cpu": None,
                    "wall": None, "rss_mb": None, "rc": None}
        finally:
            for fd in (go_r, go_w):
                if fd is not None:
                    os.close(fd)
        pgid = sh.pid  # the solver stays in the launcher's process group
        p = None
    else:
        try:
            with open(out_path, "wb") as out:
                p = subprocess.Popen(argv, cwd=cwd, env=env, stdin=subprocess.DEVNULL,
                                     stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        except OSError as e:
            return {"status": "fail", "detail": "cannot start: %s" % e, "cpu": None,
                    "wall": None, "rss_mb": None, "rc": None}
        pid = pgid = p.pid
    try:
        return _wait(pid, pgid, p, t0, timeout)
    except KeyboardInterrupt:  # don't leave the solver running (it is in its own session)
        try:
            os.killpg(pgid, signal.SIGKILL)
            os.wait4(pid, 0)
        except OSError:
            pass
        raise


def _wait(pid, pgid, p, t0, timeout):
    timed_out = False
    remaining = max(0.0, timeout - (time.monotonic() - t0))
    # pidfd: wait with a timeout, without polling and without a kill race (the
    # child is not reaped until wait4 below, so its pid and process group stay valid).
    fd = None
    try:
        fd = os.pidfd_open(pid)
    except (AttributeError, OSError):
        fd = None
    if fd is not None:
        try:
            r, _, _ = select.select([fd], [], [], remaining)
            if not r:
                timed_out = True
        finally:
            os.close(fd)
    else:  # fallback: poll without reaping
        deadline = time.monotonic() + remaining
        while True:
            try:
                if os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT):
                    break
            except ChildProcessError:
                break
            if time.monotonic() > deadline:
                timed_out = True
                break
            time.sleep(0.005)
    if timed_out:
        try:
            os.killpg(pgid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    try:
        _, status, ru = os.wait4(pid, 0)
    except ChildProcessError:  # reaped by someone else: no rusage to report
        return {"status": "fail", "detail": "lost the child (reaped elsewhere; no rusage)", "cpu": None,
                "wall": time.monotonic() - t0, "rss_mb": None, "rc": None}
    wall = time.monotonic() - t0
    rc = os.waitstatus_to_exitcode(status)
    if p is not None:
        p.returncode = rc  # reaped here; keep Popen from waiting again
    res = {
        "cpu": ru.ru_utime + ru.ru_stime,
        "user": ru.ru_utime,
        "sys": ru.ru_stime,
        "wall": wall,
        "rss_mb": ru.ru_maxrss / 1024.0,  # Linux: KiB
        "rc": rc,
    }
    if timed_out:
        res["status"], res["detail"] = "timeout", "killed after %g s" % timeout
    elif rc < 0:
        res["status"], res["detail"] = "fail", "signal %s" % signal.Signals(-rc).name
    elif rc != 0:
        res["status"], res["detail"] = "fail", "exit code %d" % rc
    else:
        res["status"], res["detail"] = "ok", ""
    return res


def fmt_s(x):
    if x is None:
        return "-"
    if x >= 100:
        return "%.1f" % x
    if x >= 10:
        return "%.2f" % x
    return "%.3f" % x


def geomean(xs):
    xs = [x for x in xs if x and x > 0 and math.isfinite(x)]
    return math.exp(sum(math.log(x) for x in xs) / len(xs)) if xs else None


# ---------------------------------------------------------------- solvers


class Solver:
    def __init__(self, name, exe, template):
        self.name, self.exe, self.template = name, exe, template

    def argv(self, graph, tmp):
        fields = {"exe": self.exe, "graph": graph, "tmp": tmp,
                  "out": os.path.join(tmp, "out.g2o"), "report": os.path.join(tmp, "report.json")}
        return [a.format(**fields) for a in shlex.split(self.template)]

    def self_time(self, log_text):
        """The solver's own reported total time in seconds (peers only), or None."""
        if self.name == OURS:
            return None
        ms = PEER_TIME_RE.findall(log_text)
        try:
            return float(ms[-1]) if ms else None
        except ValueError:
            return None

    def parse(self, log_text, tmp):
        """(objective, certified) from this run; objective None if not found."""
        if self.name == OURS:
            try:
                with open(os.path.join(tmp, "report.json")) as f:
                    r = json.load(f)
                return r.get("objective"), r.get("certified")
            except (OSError, ValueError):
                return None, None
        ms = PEER_OBJ_RE.findall(log_text)
        obj = None
        if ms:
            try:
                obj = float(ms[-1])
            except ValueError:
                obj = None
        return obj, (PEER_CERT in log_text)


def default_exe(env_name, *candidates):
    v = os.environ.get(env_name)
    if v:
        return v
    for c in candidates:
        if c and os.path.exists(c):
            return c
    return candidates[-1] if candidates else None


def main():
    peers_prefix = os.environ.get("PEERS_PREFIX", "/work/peers")
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Command templates are split like a shell line and formatted with {exe} {graph} "
               "{tmp} {out} {report} ({tmp}: a fresh temporary folder per run, also the cwd).")
    ap.add_argument("graphs", nargs="+", help="g2o files")
    ap.add_argument("-k", "--runs", type=int, default=5, help="runs per solver and graph (default 5)")
    ap.add_argument("--timeout", type=float, default=300.0, help="per-run timeout in seconds (default 300)")
    ap.add_argument("--warmup", type=int, default=0, help="untimed runs per solver and graph before the timed ones")
    ap.add_argument("--keep-going", action="store_true",
                    help="keep running a solver on a graph after it timed out there (default: its remaining runs on that graph are skipped)")
    ap.add_argument("--peers-prefix", default=peers_prefix,
                    help="peers' prefix; default executables PREFIX/bin/CPL-Sync, PREFIX/bin/SE-Sync, PREFIX/bin/CPL-SLAM (env PEERS_PREFIX; default %(default)s)")
    ap.add_argument("--cplsync", default=None,
                    help="our binary (env CPLSYNC_BIN; default REPO/target/release/cplsync)")
    ap.add_argument("--cplsync-cmd", default=os.environ.get(
        "CPLSYNC_CMD", "{exe} solve {graph} -o {out} --report {report} --threads 1"),
        help="command template for cplsync (env CPLSYNC_CMD; default %(default)r)")
    ap.add_argument("--cpl-sync", default=None, help="C++ CPL-Sync executable (env CPL_SYNC_BIN)")
    ap.add_argument("--cpl-sync-cmd", default=os.environ.get("CPL_SYNC_CMD", "{exe} {graph}"),
                    help="command template for C++ CPL-Sync (env CPL_SYNC_CMD; default %(default)r)")
    ap.add_argument("--se-sync", default=None, help="C++ SE-Sync executable (env SE_SYNC_BIN)")
    ap.add_argument("--se-sync-cmd", default=os.environ.get("SE_SYNC_CMD", "{exe} {graph}"),
                    help="command template for C++ SE-Sync (env SE_SYNC_CMD; default %(default)r)")
    ap.add_argument("--cpl-slam", default=None, help="C++ CPL-SLAM executable (env CPL_SLAM_BIN)")
    ap.add_argument("--cpl-slam-cmd", default=os.environ.get("CPL_SLAM_CMD", "{exe} {graph}"),
                    help="command template for C++ CPL-SLAM (env CPL_SLAM_CMD; default %(default)r)")
    ap.add_argument("--skip", action="append", default=[], choices=["cpl-sync", "se-sync", "cpl-slam"],
                    help="leave a peer out of the run and the table")
    ap.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                    help="extra environment variable for every child")
    ap.add_argument("--log", default=None,
                    help="log of every run's output (default ./side_by_side-<UTC time>.log)")
    ap.add_argument("--markdown", default=None, help="also write the printed report to this file")
    ap.add_argument("--tsv", default=None, help="write one row per graph and solver")
    ap.add_argument("--json", default=None, help="write everything, every run, as JSON")
    ap.add_argument("--reference", action="append", default=None,
                    help="REFERENCE.tsv (dataset, n, m, f_star) to compare objectives with "
                         "(default: REFERENCE.tsv beside each graph)")
    args = ap.parse_args()
    if args.runs < 1:
        ap.error("--runs must be >= 1")

    ours_exe = args.cplsync or default_exe("CPLSYNC_BIN", os.path.join(REPO, "target", "release", "cplsync"))
    cpl_exe = args.cpl_sync or default_exe("CPL_SYNC_BIN", os.path.join(args.peers_prefix, "bin", "CPL-Sync"))
    se_exe = args.se_sync or default_exe("SE_SYNC_BIN", os.path.join(args.peers_prefix, "bin", "SE-Sync"))
    slam_exe = args.cpl_slam or default_exe("CPL_SLAM_BIN", os.path.join(args.peers_prefix, "bin", "CPL-SLAM"))

    solvers = [Solver(OURS, ours_exe, args.cplsync_cmd)]
    if "cpl-sync" not in args.skip:
        solvers.append(Solver(CPL, cpl_exe, args.cpl_sync_cmd))
    if "se-sync" not in args.skip:
        solvers.append(Solver(SE, se_exe, args.se_sync_cmd))
    if "cpl-slam" not in args.skip:
        solvers.append(Solver(SLAM, slam_exe, args.cpl_slam_cmd))
    for s in solvers:
        if not (s.exe and os.access(s.exe, os.X_OK)):
            print("warning: %s executable %r not found or not executable; its runs will fail"
                  % (s.name, s.exe), file=sys.stderr)

    env = dict(os.environ)
    env.update(THREAD_ENV)
    for kv in args.env:
        k, sep, v = kv.partition("=")
        if not sep:
            ap.error("--env wants KEY=VALUE")
        env[k] = v

    graphs = [os.path.abspath(g) for g in args.graphs]
    refs = args.reference
    if refs is None:
        refs = sorted({os.path.join(os.path.dirname(g), "REFERENCE.tsv") for g in graphs})
    reference = load_reference(refs)

    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%d-%H%M%S")
    log_path = os.path.abspath(args.log or "side_by_side-%s.log" % stamp)
    machine = machine_info()
    meta = {
        "machine": machine,
        "runs": args.runs, "warmup": args.warmup, "timeout_s": args.timeout,
        "order": "round-robin per run: " + ", ".join(s.name for s in solvers),
        "thread_env": THREAD_ENV, "extra_env": args.env,
        "timer": "child CPU s = ru_utime + ru_stime from os.wait4; peak RSS = ru_maxrss",
        "rss_method": ("solver forked by a short-lived /bin/sh, waited for by this process as child subreaper"
                       if _become_subreaper() else
                       "solver forked from Python directly: peak RSS is floored at Python's own RSS"),
        "solvers": {s.name: {"exe": s.exe, "realpath": os.path.realpath(s.exe) if s.exe else None,
                             "sha256": sha256(s.exe) if s.exe else None,
                             "command": s.template} for s in solvers},
        "log": log_path,
    }

    results = []  # per graph
    with open(log_path, "w") as log:
        log.write("# side_by_side.py %s\n# %s\n\n" % (machine["date_utc"], json.dumps(meta)))
        for gi, g in enumerate(graphs):
            name = os.path.splitext(os.path.basename(g))[0]
            n, m, n_lm = graph_size(g)
            entry = {"graph": name, "path": g, "n": n, "m": m, "landmarks": n_lm,
                     "f_ref": reference.get(name), "solvers": {}}
            per = {s.name: {"runs": [], "stopped": None, "objective": None, "certified": None}
                   for s in solvers}
            for s in solvers:
                if n_lm and s.name in PEERS and s.name not in LANDMARK_PEERS:
                    per[s.name]["stopped"] = "no LANDMARK2 support"
            print("[%d/%d] %s (n=%s, m=%s%s)" % (gi + 1, len(graphs), name, n, m,
                                                 ", landmarks=%d" % n_lm if n_lm else ""),
                  file=sys.stderr, flush=True)
            total = args.warmup + args.runs
            for r in range(total):
                timed = r >= args.warmup
                for s in solvers:
                    st = per[s.name]
                    if st["stopped"]:
                        continue
                    tmp = tempfile.mkdtemp(prefix="sbs-")
                    try:
                        argv = s.argv(g, tmp)
                        outp = os.path.join(tmp, "_output.txt")
                        res = run_once(argv, tmp, env, args.timeout, outp)
                        with open(outp, "rb") as f:
                            text = f.read().decode("utf-8", "replace")
                        obj, cert = s.parse(text, tmp)
                        if res["status"] == "ok" and obj is None:
                            res["status"], res["detail"] = "fail", "no objective found in its output"
                        if res["status"] == "fail" and res["rc"] is not None:
                            why = last_line(text)
                            if why:  # e.g. "exit code 1: error: unknown record LANDMARK2"
                                res["detail"] += ": " + why
                        res["objective"], res["certified"] = obj, cert
                        res["self_time"] = s.self_time(text)
                        log.write("===== %s | %s | %s %d | %s\n$ %s\n" % (
                            name, s.name, "run" if timed else "warmup",
                            (r - args.warmup + 1) if timed else r + 1,
                            datetime.datetime.now(datetime.timezone.utc).strftime("%H:%M:%S"),
                            " ".join(shlex.quote(a) for a in argv)))
                        log.write(text)
                        if not text.endswith("\n"):
                            log.write("\n")
                        log.write("----- status %s %s | cpu %.6f s (user %s, sys %s) | wall %.3f s | peak RSS %s MB | objective %s | certified %s | self-reported %s s\n\n" % (
                            res["status"], res["detail"], res["cpu"] or 0.0, res.get("user"), res.get("sys"),
                            res["wall"] or 0.0, "%.1f" % res["rss_mb"] if res["rss_mb"] is not None else "-",
                            obj, cert, res["self_time"]))
                        log.flush()
                    finally:
                        shutil.rmtree(tmp, ignore_errors=True)
                    print("  %-13s %s %d: %-7s cpu %s s  rss %s MB  f %s" % (
                        s.name, "run" if timed else "warmup", (r - args.warmup + 1) if timed else r + 1,
                        res["status"], fmt_s(res["cpu"]),
                        "%.0f" % res["rss_mb"] if res["rss_mb"] is not None else "-", obj),
                        file=sys.stderr, flush=True)
                    if timed:
                        st["runs"].append(res)
                    if res["status"] == "ok":
                        st["objective"], st["certified"] = obj, cert
                    if res["status"] == "timeout" and not args.keep_going:
                        st["stopped"] = "timeout"
            for s in solvers:
                st = per[s.name]
                ok = [x for x in st["runs"] if x["status"] == "ok"]
                bad = [x for x in st["runs"] if x["status"] != "ok"]
                summ = {
                    "runs": st["runs"], "ok": len(ok), "attempted": len(st["runs"]),
                    "skipped_after_timeout": args.runs - len(st["runs"]),
                    "median_cpu": statistics.median([x["cpu"] for x in ok]) if ok else None,
                    "min_cpu": min(x["cpu"] for x in ok) if ok else None,
                    "max_cpu": max(x["cpu"] for x in ok) if ok else None,
                    "median_wall": statistics.median([x["wall"] for x in ok]) if ok else None,
                    "median_self_time": (statistics.median([x["self_time"] for x in ok])
                                         if ok and all(x.get("self_time") is not None for x in ok) else None),
                    "max_rss_mb": max(x["rss_mb"] for x in ok) if ok else None,
                    "objective": st["objective"], "certified": st["certified"],
                    "failures": sorted({x["detail"] or x["status"] for x in bad}),
                }
                if st["stopped"] == "no LANDMARK2 support":
                    summ["status"], summ["skipped_after_timeout"] = "n/a", 0
                    summ["failures"] = [st["stopped"]]
                elif not ok:
                    summ["status"] = "timeout" if any(x["status"] == "timeout" for x in bad) else "fail"
                elif bad:
                    summ["status"] = "partial"
                else:
                    summ["status"] = "ok"
                f_ref = entry["f_ref"]
                if f_ref and summ["objective"] is not None:
                    summ["rel_err_vs_ref"] = (summ["objective"] - f_ref) / abs(f_ref)
                entry["solvers"][s.name] = summ
            # ratio
            ours = entry["solvers"][OURS]
            cands = [(entry["solvers"][p]["median_cpu"], p) for p in PEERS
                     if p in entry["solvers"] and entry["solvers"][p]["status"] == "ok"]
            best = min(cands) if cands else None
            entry["best_peer"] = best[1] if best else None
            entry["best_peer_cpu"] = best[0] if best else None
            entry["ratio"] = (best[0] / ours["median_cpu"]
                              if best and ours["status"] == "ok" and ours["median_cpu"] > 0 else None)
            results.append(entry)

    meta["loadavg_end"] = _loadavg()
    report = render(results, solvers, meta, args)
    print(report)
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(report + "\n")
    if args.tsv:
        write_tsv(args.tsv, results, solvers)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"meta": meta, "results": results}, f, indent=1)
    return 0


def last_line(text, width=100):
    """The last non-empty line of a solver's output, shortened, safe in a table cell."""
    for line in reversed(text.splitlines()):
        line = " ".join(line.split())
        if line:
            line = line.replace("|", "/")
            return line if len(line) <= width else line[:width - 3] + "..."
    return ""


def cell(summ, timeout, runs):
    if summ is None:
        return "not run"
    st = summ["status"]
    if st == "ok":
        return fmt_s(summ["median_cpu"])
    if st == "partial":
        return "%s (%d/%d ok; %s)" % (fmt_s(summ["median_cpu"]), summ["ok"], summ["attempted"],
                                       "; ".join(summ["failures"]))
    if st == "n/a":
        return "n/a (%s)" % "; ".join(summ["failures"])
    if st == "timeout":
        return "TIMEOUT (>%g s; %d run(s) tried)" % (timeout, summ["attempted"])
    return "FAIL: %s (%d/%d runs)" % ("; ".join(summ["failures"]), summ["attempted"] - summ["ok"],
                                     summ["attempted"])


def render(results, solvers, meta, args):
    mc = meta["machine"]
    names = [s.name for s in solvers]
    peer_names = [p for p in PEERS if p in names]
    out = []
    out.append("## cplsync vs C++ peers: CPU seconds (user + sys), median of %d, 1 thread" % args.runs)
    out.append("")
    out.append("- date: %s" % mc["date_utc"])
    out.append("- machine: %s, %s logical CPUs (%s physical cores, %s usable), %s, Linux %s" % (
        mc["cpu_model"], mc["logical_cpus"], mc["physical_cores"], mc["usable_cpus"], mc["memory"], mc["kernel"]))
    out.append("- load average (1, 5, 15 min) at start: %s; at end: %s" % (mc["loadavg"], meta.get("loadavg_end", "?")))
    out.append("- runs: %s; per-run timeout %g s; warmup %d; env %s" % (
        meta["order"], args.timeout, args.warmup,
        " ".join("%s=%s" % kv for kv in THREAD_ENV.items()) + ("" if not args.env else " " + " ".join(args.env))))
    for s in solvers:
        info = meta["solvers"][s.name]
        out.append("- %s: `%s` (sha256 %s)" % (s.name, s.template.replace("{exe}", info["realpath"] or "?"),
                                            (info["sha256"] or "?")[:12]))
    out.append("")
    hdr = ["graph", "n", "cplsync"] + peer_names + ["best peer", "best peer / cplsync"]
    out.append("| " + " | ".join(hdr) + " |")
    out.append("|---|---:|" + "---:|" * (1 + len(peer_names)) + "---|---:|")
    ratios = []
    for e in results:
        row = [e["graph"], str(e["n"])]
        row.append(cell(e["solvers"].get(OURS), args.timeout, args.runs))
        for p in peer_names:
            row.append(cell(e["solvers"].get(p), args.timeout, args.runs))
        row.append(e["best_peer"] or "none")
        row.append("%.2f" % e["ratio"] if e["ratio"] is not None else "n/a")
        if e["ratio"] is not None:
            ratios.append(e["ratio"])
        out.append("| " + " | ".join(row) + " |")
    gm = geomean(ratios)
    out.append("")
    out.append("Geometric mean of best peer / cplsync: %s over %d of %d graphs (> 1: cplsync is faster)." % (
        "%.2f" % gm if gm else "n/a", len(ratios), len(results)))
    out.append("")
    out.append("### Peak RSS (MB, max over runs) and objective (last successful run)")
    out.append("")
    hdr2 = ["graph", "f_ref"]
    for nme in names:
        hdr2 += [nme + " RSS", nme + " f", nme + " cert"]
    out.append("| " + " | ".join(hdr2) + " |")
    out.append("|---|---:|" + "---:|---:|---|" * len(names))
    for e in results:
        row = [e["graph"], "%.10g" % e["f_ref"] if e["f_ref"] else "-"]
        for nme in names:
            s = e["solvers"][nme]
            row.append("%.0f" % s["max_rss_mb"] if s["max_rss_mb"] is not None else "-")
            f = s["objective"]
            if f is None:
                row.append("-")
            else:
                txt = "%.10g" % f
                if "rel_err_vs_ref" in s:
                    txt += " (%+.1e)" % s["rel_err_vs_ref"]
                row.append(txt)
            row.append({True: "yes", False: "no", None: "-"}[s["certified"]])
        out.append("| " + " | ".join(row) + " |")
    out.append("")
    out.append("Peers print their objective rounded (CPL-Sync C++: 4 significant digits, SE-Sync C++: 6, "
               "CPL-SLAM C++: 4, or 12 with /work/peers/bin/CPL-SLAM-full); "
               "(±x) is the relative difference to f_ref. 'cert' is the solver's own claim "
               "(cplsync: report 'certified'; peers: 'Found global optimum!' printed).")
    out.append("Log of every run: %s" % meta["log"])
    return "\n".join(out)


def write_tsv(path, results, solvers):
    cols = ["graph", "n", "m", "solver", "status", "ok_runs", "attempted_runs", "median_cpu_s", "min_cpu_s",
            "max_cpu_s", "median_wall_s", "max_rss_mb", "objective", "certified", "f_ref",
            "best_peer", "ratio_best_peer_over_cplsync", "cpu_s_all_runs", "failures",
            "median_self_reported_s"]
    with open(path, "w") as f:
        f.write("\t".join(cols) + "\n")
        for e in results:
            for s in solvers:
                r = e["solvers"][s.name]
                vals = [e["graph"], e["n"], e["m"], s.name, r["status"], r["ok"], r["attempted"],
                        r["median_cpu"], r["min_cpu"], r["max_cpu"], r["median_wall"], r["max_rss_mb"],
                        r["objective"], r["certified"], e["f_ref"], e["best_peer"], e["ratio"],
                        ",".join("%.6f" % x["cpu"] if x["cpu"] is not None else "-" for x in r["runs"]),
                        "; ".join(r["failures"]), r["median_self_time"]]
                f.write("\t".join("" if v is None else str(v) for v in vals) + "\n")


if __name__ == "__main__":
    sys.exit(main())
