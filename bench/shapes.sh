#!/usr/bin/env bash
# The benchmark's graph kinds beyond the bundled datasets (issue 12): one long loop, long chains
# with few loop closures, a star and a grid, each beside a City of the same size, generated with
# `cplsync simulate` and timed with `cplsync bench` (whole process, CPU seconds from wait4).
#
# Usage: bash bench/shapes.sh [OUT_DIR] [RUNS]   (default OUT_DIR: a fresh temporary folder, RUNS 5)
# Environment: CPLSYNC (default target/release/cplsync), SIZES (default "10000 30000 100000").
# Side by side with the C++ peers: python3 bench/peers/side_by_side.py OUT_DIR/*.g2o (README there).
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${CPLSYNC:-target/release/cplsync}"
out="${1:-$(mktemp -d "${TMPDIR:-/tmp}/cplsync-shapes.XXXXXX")}"
runs="${2:-5}"
mkdir -p "$out"
for n in ${SIZES:-10000 30000 100000}; do
    grid=$(python3 -c "import math; print(max(2, math.ceil(math.sqrt($n / 5))))")
    "$bin" simulate city --poses "$n" --grid "$grid" --seed 0 -o "$out/city$n.g2o"
    "$bin" simulate cycle --poses "$n" --seed 0 -o "$out/cycle$n.g2o"
    "$bin" simulate chain --poses "$n" --loop-closures 1 --seed 0 -o "$out/chain${n}_1.g2o"
    "$bin" simulate chain --poses "$n" --loop-closures 3 --seed 0 -o "$out/chain${n}_3.g2o"
    "$bin" simulate star --poses "$n" --seed 0 -o "$out/star$n.g2o"
    "$bin" simulate grid --poses "$n" --seed 0 -o "$out/grid$n.g2o"
done
"$bin" bench --runs "$runs" --solve-arg=--threads=1 "$out"/*.g2o
echo "graphs in $out"
