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

# The bins exactly as deploy/run-local.sh builds them (no dev-dependency features), so the
# cross-process tests that start run-local.sh find them fresh instead of rebuilding zenoh.
cargo build --release --workspace --bins
cargo test --release --workspace -- --test-threads=2
# The Python package (python/): built into a venv of its own, its pytest suite run.
deploy/python-test.sh
cargo fmt --all --check
cargo clippy --release --workspace --all-targets -- -D warnings
