#!/usr/bin/env python3
"""Time of a chi-square solve against a default solve of the same graph (issue 13's goal: within 2x).

Usage: python3 bench/chi2_time.py --cplsync target/release/cplsync [--runs 5] [--threads 1] FILE...

Each graph is solved `--runs` times with each objective, interleaved (default, chi2, default, ...),
each run a separate process; the solve time is the report's timings.total minus timings.read (the
file is read once per run either way). Prints a markdown table of medians and their ratio, with the
chi-square solve's split (minorant solves, refinement) and its relative gap.
"""
import argparse
import json
import os
import statistics
import subprocess
import tempfile


def run(cplsync, path, objective, threads, report):
    cmd = [cplsync, "solve", path, "--report", report, "--threads", str(threads)]
    if objective == "chi2":
        cmd += ["--objective", "chi2"]
    subprocess.run(cmd, check=True, stderr=subprocess.DEVNULL)
    with open(report) as f:
        r = json.load(f)
    return r["timings"]["total"] - r["timings"]["read"], r


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cplsync", required=True)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("files", nargs="+")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        report = os.path.join(tmp, "r.json")
        print("| graph | default solve (s) | chi2 solve (s) | ratio | minorants (s) | refinement (s, steps) | minorants solved | relative gap |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|")
        for path in a.files:
            base, chi, minor, refine = [], [], [], []
            last = None
            for _ in range(a.runs):
                base.append(run(a.cplsync, path, "isotropic", a.threads, report)[0])
                t, r = run(a.cplsync, path, "chi2", a.threads, report)
                chi.append(t)
                g = r["chi2_gap"]
                minor.append(g["minorant_seconds"])
                refine.append(g["refine_seconds"])
                last = g
            b, c = statistics.median(base), statistics.median(chi)
            name = os.path.basename(path).rsplit(".", 1)[0]
            print(f"| {name} | {b:.4f} | {c:.4f} | {c / b:.2f} | {statistics.median(minor):.4f} | "
                  f"{statistics.median(refine):.4f} ({last['refine_iterations']}) | {len(last['lower_bounds'])} | "
                  f"{last['relative_gap']:.2e} |")


if __name__ == "__main__":
    main()
