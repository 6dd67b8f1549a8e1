#!/usr/bin/env bash
# The main job: trains the paper's PPO gain scheduler with one learner and N actor processes
# that share memory through iceoryx2, then evaluates the final policy (the paper's table on
# stdout; eval.json, plots/, metrics.jsonl, tb/ and checkpoints/ in the run directory).
# --live-eval also starts the live evaluator, which scores every policy version as training
# broadcasts it into eval_curve.jsonl.
#
#   deploy/run-local.sh [--actors N] [--envs-per-actor K] [--mode sync|async] [--steps N]
#                       [--seed S] [--run-dir DIR] [--run-id ID] [--resume DIR] [--config FILE]
#                       [--restart-actors] [--live-eval] [--no-eval]
#                       [--bridge-listen tcp/ADDR:PORT [--remote-actors M]
#                        (--tls-cert F --tls-key F --tls-ca F | --insecure-plain-tcp)]
#   deploy/run-local.sh --clean [--all]   (remove the leftovers of runs no process serves)
#
# --bridge-listen also starts the learner-host bridge for actors on other machines
# (deploy/run-actors.sh there; docs/deploy.md): --actors are the actors started here (ids
# 0..N-1), --remote-actors M the ones that join through the bridge (ids N..N+M-1).
#
# Builds the release binaries first if they are missing or stale (not with QUADGAIN_NO_BUILD=1:
# the tests set it, their bins are built already). Ctrl-C stops every process and leaves a
# resumable checkpoint (continue with --resume DIR).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"

if [ "${QUADGAIN_NO_BUILD:-0}" != 1 ]; then
  cargo build --release --quiet --manifest-path "$root/Cargo.toml" --bins >&2
fi

args=("$@")
has_config=0
for a in "$@"; do
  case "$a" in --config|--config=*|--resume|--resume=*|--clean) has_config=1 ;; esac
done
if [ "$has_config" = 0 ]; then
  args+=(--config "$here/paper.toml")
fi
exec "${CARGO_TARGET_DIR:-$root/target}/release/quadgain-run" "${args[@]}"
