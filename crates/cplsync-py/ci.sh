#!/usr/bin/env bash
# Builds and tests the Python package the way a user installs it: a fresh venv, `pip install` of
# this directory (pip fetches maturin and numpy from PyPI; cargo compiles the extension), then
# pytest on tests/. Exits non-zero on any failure, including pytest collecting no tests.
#
# Usage: bash crates/cplsync-py/ci.sh [extra pytest arguments]
# Environment: PYTHON (default python3); CARGO_TARGET_DIR is honoured (default: the workspace's
# target/), so the Rust build is shared with `cargo build --release` of the workspace;
# CPLSYNC_BIN may name a prebuilt `cplsync` binary for the CLI-agreement test (else the test
# builds it with cargo).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
python="${PYTHON:-python3}"

work="$(mktemp -d "${TMPDIR:-/tmp}/cplsync-py-ci.XXXXXX")"
trap 'rm -rf "$work"' EXIT
venv="$work/venv"

start=$SECONDS
echo "== cplsync-py: venv in $venv ($("$python" --version 2>&1))"
"$python" -m venv "$venv"
pip=("$venv/bin/python" -m pip --disable-pip-version-check)

# Test dependencies: the tools the interop tests check against (issue 16): GTSAM (from_gtsam,
# certify_gtsam, Marginals), evo (APE/RPE of our TUM export), dask.distributed (solve_many on a
# local cluster). The package itself needs only numpy.
echo "== pip install pytest numpy gtsam evo dask[distributed]"
"${pip[@]}" install --quiet pytest numpy gtsam evo "dask[distributed]"

echo "== pip install $here (CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-<workspace target/>})"
t=$SECONDS
"${pip[@]}" install "$here"
echo "   built and installed in $((SECONDS - t)) s"

# Import from the installed wheel, not from the source tree.
cd "$work"
"$venv/bin/python" - <<'EOF'
import cplsync, cplsync._cplsync as ext
print(f"   cplsync {cplsync.__version__} from {ext.__file__}")
assert "site-packages" in ext.__file__, ext.__file__
EOF

echo "== pytest"
status=0
"$venv/bin/python" -m pytest -p no:cacheprovider -v "$here/tests" "$@" || status=$?
if [ "$status" -eq 5 ]; then
    echo "cplsync-py: pytest collected no tests" >&2
    exit 1
fi
if [ "$status" -ne 0 ]; then
    echo "cplsync-py: pytest failed (exit $status)" >&2
    exit "$status"
fi
echo "== cplsync-py: OK in $((SECONDS - start)) s"
