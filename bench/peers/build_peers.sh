#!/usr/bin/env bash
# Build the two C++ peer solvers (fantaosha/CPL-Sync and david-m-rosen/SE-Sync)
# from scratch into PREFIX, single-threaded Release builds (-O3 -march=native,
# OpenMP off). See README.md beside this file for how to obtain the sources.
#
# Usage:
#   build_peers.sh [options] PREFIX
#     --cpl-sync SRC          fantaosha/CPL-Sync: a git directory (bare mirror,
#                             e.g. /work/.mirror/fantaosha+CPL-Sync/repo) or a
#                             source folder (checkout / extracted archive)
#     --se-sync SRC           david-m-rosen/SE-Sync: git directory or source folder
#     --optimization SRC      david-m-rosen/Optimization (SE-Sync submodule
#                             C++/Optimization): git directory or folder; may be
#                             omitted if the SE-Sync source folder already has it
#     --preconditioners SRC   david-m-rosen/Preconditioners (submodule
#                             C++/Preconditioners); same rule
#     --jobs N                parallel compile jobs (default: nproc)
#     --clean                 delete PREFIX/src and PREFIX/build first if present
#     --install-deps          apt-get install the build dependencies first (root)
#     --check FILE.g2o        after building, run both executables on FILE once
#                             and print the objective each one reports
#
# From a git directory only C++/, LICENSE and README.md are exported with
# `git archive` (equivalent to a sparse checkout without data/: data/3D has
# blobs missing from the mirror). SE-Sync's submodules are exported at the
# commits that SE-Sync's tree pins; if a submodule git dir lacks that commit,
# its HEAD is used and a warning is printed.
#
# Result:
#   PREFIX/bin/CPL-Sync  -> PREFIX/build/CPL-Sync/bin/CPL-Sync   (usage: CPL-Sync FILE.g2o)
#   PREFIX/bin/SE-Sync   -> PREFIX/build/SE-Sync/bin/SE-Sync     (usage: SE-Sync FILE.g2o)
#   PREFIX/BUILD_INFO.txt  commits, compiler, flags
#   PREFIX/logs/*.log      configure/build logs
# The executables keep RPATHs into PREFIX/build/*/lib: do not move PREFIX.
# Run them with OMP_NUM_THREADS=1 OMP_THREAD_LIMIT=1 OPENBLAS_NUM_THREADS=1
# (CHOLMOD has OpenMP loops with explicit num_threads clauses: without
# OMP_THREAD_LIMIT=1 it starts 3 extra threads even with OMP_NUM_THREADS=1).
set -euo pipefail

die() { echo "build_peers.sh: $*" >&2; exit 1; }

CPL_SRC= SE_SRC= OPT_SRC= PRE_SRC= JOBS=$(nproc) CLEAN=0 DEPS=0 CHECK= PREFIX=
while [ $# -gt 0 ]; do
  case "$1" in
    --cpl-sync) CPL_SRC=$2; shift 2 ;;
    --se-sync) SE_SRC=$2; shift 2 ;;
    --optimization) OPT_SRC=$2; shift 2 ;;
    --preconditioners) PRE_SRC=$2; shift 2 ;;
    --jobs) JOBS=$2; shift 2 ;;
    --clean) CLEAN=1; shift ;;
    --install-deps) DEPS=1; shift ;;
    --check) CHECK=$2; shift 2 ;;
    -h|--help) sed -n '2,38p' "$0"; exit 0 ;;
    -*) die "unknown option $1" ;;
    *) [ -z "$PREFIX" ] || die "only one PREFIX"; PREFIX=$1; shift ;;
  esac
done
[ -n "$PREFIX" ] || die "PREFIX missing (see --help)"
[ -n "$CPL_SRC" ] || die "--cpl-sync SRC missing"
[ -n "$SE_SRC" ] || die "--se-sync SRC missing"

if [ "$DEPS" = 1 ]; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
    cmake g++ make git libeigen3-dev libsuitesparse-dev libopenblas-dev liblapack-dev
fi
for t in cmake g++ git tar; do command -v $t >/dev/null || die "$t not found (try --install-deps)"; done

mkdir -p "$PREFIX"
PREFIX=$(cd "$PREFIX" && pwd)
if [ -e "$PREFIX/src" ] || [ -e "$PREFIX/build" ]; then
  [ "$CLEAN" = 1 ] || die "$PREFIX/src or $PREFIX/build exists (use --clean to rebuild from scratch)"
  rm -rf "$PREFIX/src" "$PREFIX/build" "$PREFIX/bin"
fi
mkdir -p "$PREFIX/src" "$PREFIX/build" "$PREFIX/bin" "$PREFIX/logs" "$PREFIX/.home"
# CMake's export(PACKAGE) writes into ~/.cmake: give it a writable private HOME.
export HOME="$PREFIX/.home"
INFO="$PREFIX/BUILD_INFO.txt"
: > "$INFO"

is_gitdir() { git --git-dir="$1" rev-parse --git-dir >/dev/null 2>&1 && [ ! -e "$1/.git" ]; }
gitdir_of() { # a bare/mirror git dir, or a checkout's .git; empty if neither
  if is_gitdir "$1"; then echo "$1"; elif [ -d "$1/.git" ]; then echo "$1/.git"; fi
}

# export SRC (git dir or folder) at COMMIT (git only) into DEST, only PATHS (git only)
export_src() {
  local src=$1 dest=$2 commit=$3; shift 3
  mkdir -p "$dest"
  if is_gitdir "$src"; then
    # git archive reads the whole tree and complains about the data/3D blobs
    # that the mirror lacks (exit status stays 0); drop just those lines.
    git --git-dir="$src" archive "$commit" -- "$@" 2> "$dest.archive.err" | tar -x -C "$dest"
    grep -v "^error: invalid object .* for 'data/" "$dest.archive.err" >&2 || true
    rm -f "$dest.archive.err"
  else
    [ -d "$src" ] || die "$src is neither a git directory nor a folder"
    # copy the folder without its data/ (not needed; 3D blobs may be missing) and .git
    tar -C "$src" --exclude=./.git --exclude=./data -cf - . | tar -x -C "$dest"
  fi
}

describe() { # name src [commit]
  local g; g=$(gitdir_of "$2")
  if [ -n "$g" ]; then
    echo "$1: $2 commit $(git --git-dir="$g" rev-parse "${3:-HEAD}")" >> "$INFO"
  else
    echo "$1: $2 (plain folder, no git metadata)" >> "$INFO"
  fi
}

# ---- sources ---------------------------------------------------------------
echo "== exporting sources into $PREFIX/src"
export_src "$CPL_SRC" "$PREFIX/src/CPL-Sync" HEAD C++ LICENSE README.md
describe CPL-Sync "$CPL_SRC"
export_src "$SE_SRC" "$PREFIX/src/SE-Sync" HEAD C++ LICENSE README.md
describe SE-Sync "$SE_SRC"

sub_export() { # submodule-name src
  local name=$1 src=$2 dest="$PREFIX/src/SE-Sync/C++/$1" pin= g
  g=$(gitdir_of "$SE_SRC")
  if [ -n "$g" ]; then pin=$(git --git-dir="$g" ls-tree HEAD "C++/$name" | awk '$2=="commit"{print $3}'); fi
  if [ -z "$src" ]; then
    [ -f "$dest/CMakeLists.txt" ] || die "SE-Sync's C++/$name is empty: pass --$(echo "$name" | tr A-Z a-z) SRC"
    echo "$name: taken from the SE-Sync source folder" >> "$INFO"; return
  fi
  rm -rf "$dest"; mkdir -p "$dest"
  if is_gitdir "$src"; then
    local c=${pin:-HEAD}
    if ! git --git-dir="$src" cat-file -e "$c^{commit}" 2>/dev/null; then
      echo "WARNING: $name: pinned commit $c not in $src, using HEAD" >&2; c=HEAD
    fi
    git --git-dir="$src" archive "$c" | tar -x -C "$dest"
    echo "$name: $src commit $(git --git-dir="$src" rev-parse "$c") (SE-Sync pins ${pin:-?})" >> "$INFO"
  else
    export_src "$src" "$dest" HEAD
    describe "$name" "$src"
  fi
}
sub_export Optimization "$OPT_SRC"
sub_export Preconditioners "$PRE_SRC"

# ---- local changes to the peers' sources ---------------------------------------
# None are needed with Debian 12 (g++ 12.2, CMake 3.25, Eigen 3.4, SuiteSparse 5.12).
# (If one becomes necessary, apply it here to $PREFIX/src/... and record it in $INFO.)
echo "local source changes: none" >> "$INFO"

# ---- configure + build ---------------------------------------------------------
FLAGS="-march=native"   # Release adds -O3 -DNDEBUG
COMMON=(-DCMAKE_BUILD_TYPE=Release "-DCMAKE_CXX_FLAGS=$FLAGS" "-DCMAKE_C_FLAGS=$FLAGS" -DENABLE_OPENMP=OFF -DENABLE_PROFILING=OFF)
{
  echo "compiler: $(g++ --version | head -1)"
  echo "cmake: $(cmake --version | head -1)"
  echo "eigen (system, SE-Sync): $(dpkg-query -W -f='${Version}' libeigen3-dev 2>/dev/null || echo ?)"
  echo "suitesparse: $(dpkg-query -W -f='${Version}' libsuitesparse-dev 2>/dev/null || echo ?)"
  echo "openblas: $(dpkg-query -W -f='${Version}' libopenblas-dev 2>/dev/null || echo ?)"
  echo "cmake flags: ${COMMON[*]}"
  echo "CPL-Sync: its own bundled Eigen, Spectra, Optimization (C++/Eigen ...); ENABLE_FAST_INSTRUCTIONS=ON (its default)"
  echo "SE-Sync: system Eigen; ENABLE_VECTORIZATION=OFF (-march=native comes from CMAKE_CXX_FLAGS)"
} >> "$INFO"

build() { # name srcdir
  local name=$1 s=$2 b="$PREFIX/build/$1"
  echo "== configuring $name"
  cmake -S "$s" -B "$b" "${COMMON[@]}" > "$PREFIX/logs/$name.configure.log" 2>&1 \
    || { tail -30 "$PREFIX/logs/$name.configure.log"; die "configure of $name failed"; }
  echo "== building $name (jobs $JOBS; log $PREFIX/logs/$name.build.log)"
  cmake --build "$b" -j "$JOBS" > "$PREFIX/logs/$name.build.log" 2>&1 \
    || { tail -30 "$PREFIX/logs/$name.build.log"; die "build of $name failed"; }
  [ -x "$b/bin/$name" ] || die "$b/bin/$name was not produced"
  ln -sf "$b/bin/$name" "$PREFIX/bin/$name"
}
build CPL-Sync "$PREFIX/src/CPL-Sync/C++"
build SE-Sync "$PREFIX/src/SE-Sync/C++"

echo
echo "built:"
echo "  $PREFIX/bin/CPL-Sync   (CPL-Sync FILE.g2o)"
echo "  $PREFIX/bin/SE-Sync    (SE-Sync FILE.g2o)"

if [ -n "$CHECK" ]; then
  export OMP_NUM_THREADS=1 OMP_THREAD_LIMIT=1 OPENBLAS_NUM_THREADS=1
  for e in CPL-Sync SE-Sync; do
    out=$(cd "$PREFIX/logs" && "$PREFIX/bin/$e" "$CHECK" 2>&1) || die "$e failed on $CHECK"
    printf '%s on %s: %s | %s\n' "$e" "$CHECK" \
      "$(printf '%s\n' "$out" | grep -m1 'Value of rounded pose estimates F(x)' || echo 'no objective printed')" \
      "$(printf '%s\n' "$out" | grep -m1 -o 'Found global optimum!' || echo 'NOT certified')"
  done
fi
