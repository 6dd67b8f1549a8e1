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

# --all-targets: the bins are built with the features the tests unify (dev-dependencies included), so
# the test build after it reuses every crate instead of building the dependencies a second time.
cargo build --release --workspace --all-targets
cargo test --release --workspace -- --test-threads=2
cargo fmt --all --check
cargo clippy --release --workspace --all-targets -- -D warnings
