#!/usr/bin/env bash
# The project's test command: builds the release binaries the cross-process tests start, then
# runs every test of the workspace with optimised code (learning and cross-process tests need it),
# then checks formatting and lints.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ ! -d ../shared/golden ] && [ -z "${QUADGAIN_GOLDEN_DIR:-}" ]; then
  echo "error: ../shared/golden (the SPEC's reference episodes) is missing beside this checkout;" >&2
  echo "       set QUADGAIN_GOLDEN_DIR to its location" >&2
  exit 2
fi

# Each step's wall time, printed at the end (CI must stay under 20 minutes; docs/ci.md).
times=()
step() { # label, then the command
  local label="$1" start
  shift
  start=$(date +%s)
  "$@"
  times+=("$label $(($(date +%s) - start)) s")
}

# The bins exactly as deploy/run-local.sh builds them, so the cross-process tests that start
# run-local.sh find them fresh. The tests and the Python package resolve every dependency with
# the same features (build-features/, checked by deploy/tests/features.rs), so nothing is
# compiled twice.
step "binaries" cargo build --release --workspace --bins
step "cargo test" cargo test --release --workspace -- --test-threads=2
# The Python package (python/): built into a venv of its own, its pytest suite run.
step "python" deploy/python-test.sh
step "fmt" cargo fmt --all --check
step "clippy" cargo clippy --release --workspace --all-targets -- -D warnings
echo "deploy/test.sh passed; wall time per step:"
printf '  %s\n' "${times[@]}"
