#!/usr/bin/env bash
# Is one revision's PPO update faster than another's? Builds the update_profile bench at both
# revisions, checks that they end in the same state (its CRC of the parameters and Adam
# moments: a bit-identical change must not move it), then runs the two binaries alternated
# (A B, B A, A B, ...) and prints the ratio of the medians of their wall times and how many
# pairs B won. Alternating is what makes the ratio mean anything on a shared VM whose speed
# drifts by tens of per cent from minute to minute (docs/update-kernels.md).
#
#   deploy/ab-update.sh REV_A REV_B [PAIRS] [-- UPDATE_PROFILE_ARGS]
#
# PAIRS defaults to 40; UPDATE_PROFILE_ARGS (`[updates] [threads] [batch]`, see
# learner/benches/update_profile.rs) to `10 2`, the paper's minibatch on two threads. Each
# revision is checked out into a temporary worktree and built with the main target directory,
# so only the workspace's own crates compile again (~1 min each).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
usage() { echo "usage: deploy/ab-update.sh REV_A REV_B [PAIRS] [-- UPDATE_PROFILE_ARGS]" >&2; exit 2; }
[ $# -ge 2 ] || usage
rev_a="$1" rev_b="$2"
shift 2
pairs=40
if [ $# -gt 0 ] && [ "$1" != "--" ]; then pairs="$1"; shift; fi
[[ "$pairs" =~ ^[1-9][0-9]*$ ]] || { echo "PAIRS must be a whole number ≥ 1, got '$pairs'" >&2; exit 2; }
[ $# -eq 0 ] || { [ "$1" = "--" ] || usage; shift; }
args=("$@")
[ ${#args[@]} -gt 0 ] || args=(10 2)

work="$(mktemp -d "${TMPDIR:-/tmp}/quadgain-ab-XXXXXX")"
cleanup() {
  for side in a b; do
    [ -d "$work/$side" ] && git -C "$root" worktree remove --force "$work/$side" >/dev/null 2>&1
  done
  rm -rf "$work"
}
trap cleanup EXIT

build() { # side rev: the update_profile binary of rev, copied to $work/side.bin
  git -C "$root" worktree add --quiet --detach "$work/$1" "$2"
  local exe
  exe="$(CARGO_TARGET_DIR="$root/target" cargo bench --quiet --manifest-path "$work/$1/Cargo.toml" \
    --workspace --bench update_profile --no-run --message-format=json 2>/dev/null |
    grep -o '"executable":"[^"]*update_profile[^"]*"' | tail -1 | cut -d'"' -f4)"
  [ -n "$exe" ] || { echo "building update_profile at $2 failed" >&2; exit 1; }
  cp "$exe" "$work/$1.bin"
}
build a "$rev_a"
build b "$rev_b"

crc_a="$("$work/a.bin" "${args[@]}")"
crc_b="$("$work/b.bin" "${args[@]}")"
echo "A $rev_a: $crc_a"
echo "B $rev_b: $crc_b"
[ "$crc_a" = "$crc_b" ] || echo "note: the two end in different states (a change of rounding)"

run() { # side: one timed run, seconds
  local t0 t1
  t0="$(date +%s%N)"
  "$work/$1.bin" "${args[@]}" >/dev/null
  t1="$(date +%s%N)"
  awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.6f\n", (b - a) / 1e9 }'
}
: >"$work/times"
for ((i = 0; i < pairs; i++)); do
  if ((i % 2 == 0)); then ta="$(run a)"; tb="$(run b)"; else tb="$(run b)"; ta="$(run a)"; fi
  echo "$ta $tb" >>"$work/times"
done
median() { sort -g | awk '{v[NR] = $1} END {print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }
med_a="$(cut -d' ' -f1 "$work/times" | median)"
med_b="$(cut -d' ' -f2 "$work/times" | median)"
wins="$(awk '$2 < $1 {n++} END {print n + 0}' "$work/times")"
awk -v a="$med_a" -v b="$med_b" -v w="$wins" -v n="$pairs" -v args="${args[*]}" 'BEGIN {
  printf "update_profile %s: median A %.3f s, B %.3f s; B/A %.3f, B faster in %d of %d pairs\n",
    args, a, b, b / a, w, n }'
