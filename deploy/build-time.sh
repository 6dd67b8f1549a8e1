#!/usr/bin/env bash
# How long a clean checkout's CI spends compiling: the build steps of deploy/test.sh, each timed,
# into an empty target directory, with the number of crates each step compiles (a crate a later
# step compiles again is a dependency whose features differ between the builds; docs/ci.md).
#
#   deploy/build-time.sh [DIR]     (default target/build-time; ~13 min on the project's 2 cores)
#
# DIR is emptied first; it must be absent or one this script made before.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
dir="${1:-$root/target/build-time}"
marker="$dir/.quadgain-build-time"
if [ -e "$dir" ] && [ ! -e "$marker" ]; then
  echo "error: DIR $dir exists and was not made by build-time.sh; give an absent directory" >&2
  exit 2
fi
rm -rf "$dir"
mkdir -p "$dir"
touch "$marker"
export CARGO_TARGET_DIR="$dir"
cd "$root"

step() { # label, then the cargo command: run it, print its seconds and compiled crates
  local label="$1" start log
  shift
  log="$dir/$label.log"
  start=$(date +%s)
  "$@" >"$log" 2>&1 || { echo "error: $label failed, see $log" >&2; exit 1; }
  printf '%-8s %5d s  %4d crates  (%s)\n' "$label" "$(($(date +%s) - start))" \
    "$(grep -cE '^ *(Compiling|Checking) ' "$log")" "$*"
}

echo "commit $(git rev-parse --short HEAD)$(git diff --quiet HEAD || echo ' + uncommitted changes'), $(nproc) cores"
total=$(date +%s)
step bins cargo build --release --workspace --bins
step tests cargo test --release --workspace --no-run
# What maturin compiles for deploy/python-test.sh: the Python package alone.
step python cargo build --release -p quadgain-python --lib # one-package-ok: as maturin does
step clippy cargo clippy --release --workspace --all-targets -- -D warnings
echo "total    $(($(date +%s) - total)) s"
