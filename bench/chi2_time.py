#!/usr/bin/env python3
"""Time of a chi-square solve against a default solve of the same graph (issue 13's goal: within 2x).

Usage: python3 bench/chi2_time.py --cplsync target/release/cplsync [--runs 5] [--threads 1] FILE...

Each graph is solved `--runs` times with each objective, interleaved (default, chi2, default, ...),
each run a separate process; the solve time is the report's timings.total minus timings.read (the
file is read once per run either way), the process CPU time (user + sys) comes from wait4
(microseconds). Prints a markdown table of medians and their ratios, with the chi-square solve's
split (minorant solves, refinement) and its relative gap.
"""
import argparse
import json
import os
import statistics
import subprocess
import tempfile


def run(cplsync, path, objective, threads, report):
    """(solve seconds from the report, the process's CPU seconds from wait4, the report)."""
    cmd = [cplsync, "solve", path, "--report", report, "--threads", str(threads)]
    if objective == "chi2":
        cmd += ["--objective", "chi2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    if status != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit status {status}")
    with open(report) as f:
        r = json.load(f)
    return r["timings"]["total"] - r["timings"]["read"], usage.ru_utime + usage.ru_stime, r


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cplsync", required=True)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("files", nargs="+")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        report = os.path.join(tmp, "r.json")
        print("| graph | default solve (s) | chi2 solve (s) | ratio | process CPU (s): default / chi2 | ratio | minorants (s) | refinement (s, steps) | relative gap |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for path in a.files:
            base, chi, minor, refine, cpu_base, cpu_chi = [], [], [], [], [], []
            last = None
            for _ in range(a.runs):
                t, cpu, _ = run(a.cplsync, path, "isotropic", a.threads, report)
                base.append(t)
                cpu_base.append(cpu)
                t, cpu, r = run(a.cplsync, path, "chi2", a.threads, report)
                chi.append(t)
                cpu_chi.append(cpu)
                g = r["chi2_gap"]
                minor.append(g["minorant_seconds"])
                refine.append(g["refine_seconds"])
                last = g
            b, c = statistics.median(base), statistics.median(chi)
            pb, pc = statistics.median(cpu_base), statistics.median(cpu_chi)
            name = os.path.basename(path).rsplit(".", 1)[0]
            print(f"| {name} | {b:.4f} | {c:.4f} | {c / b:.2f} | {pb:.4f} / {pc:.4f} | {pc / pb:.2f} | "
                  f"{statistics.median(minor):.4f} | {statistics.median(refine):.4f} ({last['refine_iterations']}) | "
                  f"{last['relative_gap']:.2e} |")


if __name__ == "__main__":
    main()
