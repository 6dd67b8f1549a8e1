#!/usr/bin/env bash
# End-to-end benchmarks: the paper run (sync and async) with its time breakdown and CPU use, and
# the paper run without and with the live evaluator (--live-eval; ratio of training times), and
# a scaling table over 1, 2, 3, 4, 6, 8 actors × 1 and 4 envs per actor. Writes the Markdown
# report to docs/performance.md (and stdout). Component benchmarks are criterion's:
#   cargo bench -p quadgain-actor --bench env;  cargo bench -p quadgain-learner --bench ppo
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
cargo build --release --quiet --manifest-path "$root/Cargo.toml" --bins >&2
exec "$root/target/release/quadgain-bench" --out "$root/docs/performance.md" "$@"
