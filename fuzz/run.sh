#!/usr/bin/env bash
# Runs every cargo-fuzz target in turn for SECONDS seconds each (default 600), one at a time at
# the lowest priority, with libFuzzer's memory and per-input time limits. New inputs go to
# fuzz/work/<target>/ (not committed); the committed seeds in fuzz/corpus/<target>/ are read.
# Crashes land in fuzz/artifacts/<target>/. Logs: fuzz/work/<target>.log (the last lines are
# libFuzzer's final stats: executions, coverage, peak RSS).
#
# usage: fuzz/run.sh [SECONDS] [TARGET...]
# Needs cargo-fuzz (`cargo install cargo-fuzz`). On a stable toolchain, RUSTC_BOOTSTRAP=1 lets
# cargo-fuzz use the AddressSanitizer flags it passes to rustc.
set -euo pipefail
cd "$(dirname "$0")"
secs=${1:-600}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(fragment weights control_member checkpoint run_config)
declare -A max_len=([fragment]=20000 [weights]=40000 [control_member]=256 [checkpoint]=131072 [run_config]=4096)
export RUSTC_BOOTSTRAP=1
for t in "${targets[@]}"; do
  mkdir -p "work/$t"
  echo "== $t: ${secs}s, max_len ${max_len[$t]}" | tee "work/$t.log"
  rc=0
  nice -n 19 cargo fuzz run "$t" "work/$t" "corpus/$t" -- \
    -max_total_time="$secs" -rss_limit_mb=2048 -malloc_limit_mb=512 -timeout=10 \
    -max_len="${max_len[$t]}" -print_final_stats=1 >>"work/$t.log" 2>&1 || rc=$?
  echo "== $t: exit $rc" | tee -a "work/$t.log"
  tail -n 30 "work/$t.log" | grep -E '^(#[0-9]+.*DONE|Done|stat::)' || true
done
