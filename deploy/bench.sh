#!/usr/bin/env bash
# End-to-end benchmarks: the paper run (sync and async) with its time breakdown and CPU use, the
# PPO update against a 64³ gemm, a scaling table over 1, 2, 3, 4, 6, 8 actors × 1 and 4 envs per
# actor (training, and collection alone), a long run's memory, and the paper run without and
# with the live evaluator (--live-eval; ratio of training times), and the update beside the
# floor of its own matrix products (cargo bench --bench floors), and seed 0 of deploy/real-mix.toml
# in three alternated sync / async pairs (the realistic-plant targets judge the medians). Writes the Markdown report to
# docs/performance.md (and stdout) and copies its targets and scaling tables into README.md
# between the bench markers; arguments go to quadgain-bench (--help). Component
# benchmarks are criterion's:
#   cargo bench --workspace --bench env;  cargo bench --workspace --bench ppo
# (`--workspace` with the bench's name, not `-p`: the whole workspace's features, so the benches
# reuse the binaries' dependencies instead of compiling ~80 crates again; docs/ci.md.)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
cargo build --release --quiet --manifest-path "$root/Cargo.toml" --bins >&2
# The update/gemm ratio, measured first while nothing else runs.
ratio="$(cargo bench --quiet --manifest-path "$root/Cargo.toml" --workspace --bench ppo \
  -- --ratio-only 2>/dev/null | grep 'efficiency ratio')"
# The update's floors: its own products timed alone, the paper's minibatch and real-mix's.
floors=()
for batch in 64 512; do
  while IFS= read -r line; do floors+=(--floors-line "$line"); done < <(
    cargo bench --quiet --manifest-path "$root/Cargo.toml" --workspace --bench floors \
      -- --batch "$batch" 2>/dev/null | grep '^floors: ')
done
# The rollout's floor: a decision against its policy forward pass and plant steps timed alone.
while IFS= read -r line; do floors+=(--floors-line "$line"); done < <(
  cargo bench --quiet --manifest-path "$root/Cargo.toml" --workspace --bench rollout_floor \
    2>/dev/null | grep '^floors: ')
# The collection's tail: a sync round's three rollouts started at once on the two cores, as
# the kernel places them and pinned in rotating chunks (an experiment, not what the actor does).
for rotate in 0 8; do
  while IFS= read -r line; do floors+=(--floors-line "$line"); done < <(
    cargo bench --quiet --manifest-path "$root/Cargo.toml" --workspace --bench collection_tail \
      -- --rotate "$rotate" 2>/dev/null | grep '^floors: ')
done
# The ceiling of the 1 -> 2 actors target: two paper rollouts (1 and 4 envs each) back to back
# on the two cores at once, against one alone.
for envs in 1 4; do
  while IFS= read -r line; do floors+=(--floors-line "$line"); done < <(
    cargo bench --quiet --manifest-path "$root/Cargo.toml" --workspace --bench collection_tail \
      -- --actors 2 --setting paper --envs "$envs" 2>/dev/null | grep '^floors: collection without')
done
exec "$root/target/release/quadgain-bench" --out "$root/docs/performance.md" \
  --readme "$root/README.md" --update-ratio-line "$ratio" "${floors[@]}" \
  --real-mix "$root/deploy/real-mix.toml" --real-mix-pairs 3 "$@"
