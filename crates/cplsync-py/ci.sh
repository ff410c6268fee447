#!/usr/bin/env bash
# Builds and tests the Python package the way a user gets it: `maturin build --release` makes the
# wheel (one abi3 wheel for CPython 3.9+), which is installed in a fresh venv with the test
# dependencies for pytest on tests/ and mypy's stubtest, and in a second fresh venv whose PATH has
# no Rust toolchain, where it is imported and solves a bundled graph (issue 16, item 6). Exits
# non-zero on any failure, including pytest collecting no tests.
#
# Usage: bash crates/cplsync-py/ci.sh [extra pytest arguments]
# Environment: PYTHON (default python3); CARGO_TARGET_DIR is honoured (default: the workspace's
# target/), so the Rust build is shared with `cargo build --release` of the workspace;
# CPLSYNC_BIN may name a prebuilt `cplsync` binary for the CLI-agreement tests (else the tests
# build it with cargo).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
python="${PYTHON:-python3}"
# The interpreter itself (not a pyenv shim, which needs its PATH): the clean venv starts from it.
base_python="$("$python" -c 'import sys; print(sys.executable)')"

work="$(mktemp -d "${TMPDIR:-/tmp}/cplsync-py-ci.XXXXXX")"
trap 'rm -rf "$work"' EXIT
venv="$work/venv"

start=$SECONDS
echo "== cplsync-py: venv in $venv ($("$base_python" --version 2>&1))"
"$base_python" -m venv "$venv"
pip=("$venv/bin/python" -m pip --disable-pip-version-check)

# Test dependencies: the tools the interop tests check against (issue 16): GTSAM (from_gtsam,
# certify_gtsam, Marginals), evo (APE/RPE of our TUM export), dask.distributed (solve_many and the
# tightness study on a local cluster); maturin builds the wheel, mypy checks the stubs. The
# package itself needs only numpy.
echo "== pip install pytest numpy gtsam evo dask[distributed] maturin mypy"
t=$SECONDS
"${pip[@]}" install --quiet pytest numpy gtsam evo "dask[distributed]" "maturin>=1.5,<2" mypy
echo "   in $((SECONDS - t)) s"

echo "== maturin build --release (CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-<workspace target/>})"
t=$SECONDS
(cd "$here" && "$venv/bin/maturin" build --release --quiet --interpreter "$venv/bin/python" --out "$work/wheels")
wheels=("$work/wheels"/*.whl)
if [ "${#wheels[@]}" -ne 1 ]; then
    echo "cplsync-py: expected one wheel, got: ${wheels[*]}" >&2
    exit 1
fi
wheel="${wheels[0]}"
echo "   $(basename "$wheel") ($(du -k "$wheel" | cut -f1) KiB) in $((SECONDS - t)) s"
case "$(basename "$wheel")" in
    *-abi3-*) ;;
    *) echo "cplsync-py: $(basename "$wheel") is not an abi3 wheel" >&2; exit 1 ;;
esac
"${pip[@]}" install --quiet "$wheel"

# Import from the installed wheel, not from the source tree.
cd "$work"
"$venv/bin/python" - <<'EOF'
import cplsync, cplsync._cplsync as ext
print(f"   cplsync {cplsync.__version__} from {ext.__file__}")
assert "site-packages" in ext.__file__, ext.__file__
EOF

echo "== mypy.stubtest cplsync (the stubs against the installed module)"
t=$SECONDS
"$venv/bin/python" -m mypy.stubtest cplsync
echo "   in $((SECONDS - t)) s"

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

# The wheel on a machine without Rust: a second fresh venv, a PATH without cargo or rustc (checked),
# binary packages only (nothing may be compiled), then import and a certified solve.
echo "== the wheel in a clean venv without a Rust toolchain"
t=$SECONDS
clean="$work/clean"
env PATH=/usr/bin:/bin CARGO_HOME=/nonexistent RUSTUP_HOME=/nonexistent bash -euo pipefail -c '
    for tool in cargo rustc maturin; do
        if command -v "$tool" >/dev/null; then
            echo "cplsync-py: $tool is on the clean PATH ($(command -v "$tool"))" >&2
            exit 1
        fi
    done
    "$1" -m venv "$2"
    "$2/bin/python" -m pip --disable-pip-version-check install --quiet --only-binary :all: "$3"
    cd "$2"
    "$2/bin/python" - "$4" <<EOF
import sys, cplsync, cplsync._cplsync as ext
assert ext.__file__.startswith(sys.prefix), ext.__file__
result = cplsync.solve(cplsync.read(sys.argv[1]))
assert result.certified, result
print(f"   clean venv: cplsync {cplsync.__version__} from {ext.__file__}: intel certified, f = {result.objective:.6f}")
EOF
' clean-venv "$base_python" "$clean" "$wheel" "$repo/data/intel.g2o"
echo "   in $((SECONDS - t)) s"
echo "== cplsync-py: OK in $((SECONDS - start)) s"
