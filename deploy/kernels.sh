#!/usr/bin/env bash
# Does the learning result depend on the CPU's SIMD? The PPO update's matrix products go through
# quadgain_protocol::gemm on CPUs with AVX2 + FMA (the same bits as matrixmultiply's FMA kernels,
# without their packing) and through matrixmultiply elsewhere, which picks its kernel at run time
# (AVX-512, AVX2+FMA, AVX, SSE2). This builds
# quadgain-train-inproc three times -- the kernel this CPU picks, and matrixmultiply restricted
# to AVX2+FMA and to AVX (no FMA) through its build-time MMTEST_FEATURE switch, as on CPUs that
# have no more -- trains the same seeds with each and compares the tables byte for byte.
#
#   deploy/kernels.sh [SEEDS]     (comma-separated; default 0,1,2; e.g. "$(seq -s, 0 99)")
#
# Every build selects the workspace (`--workspace --bin`, not `-p`), so the three differ only in the
# kernel and the native one reuses the binaries' dependencies (docs/ci.md). Each restricted
# build has its own target directory (target/kernel-<features>, ~2 min to build
# the first time). A kernel the CPU lacks is skipped with a note (matrixmultiply falls back).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
seeds="${1:-0,1,2}"
work="$(mktemp -d "${TMPDIR:-/tmp}/quadgain-kernels-XXXXXX")"
trap 'rm -rf "$work"' EXIT

study() { # name binary: train, keep the table and the passing seeds, print the summary lines
  "$2" --quiet --seeds "$seeds" --out-dir "$work/$1" >"$work/$1.out"
  grep '^| [0-9]' "$work/$1.out" >"$work/$1.table"
  grep -E '^[0-9]+ of [0-9]+ seeds' "$work/$1.out" | sed 's/; passing: .*/)/' | sed "s/^/$1: /"
  grep '^mean over seeds' "$work/$1.out" | sed "s/^/$1: /"
  grep -oE 'passing: \[[0-9, ]*\]' "$work/$1.out" | grep -oE '[0-9]+' | LC_ALL=C sort >"$work/$1.passing"
}

has() { grep -qw "$1" /proc/cpuinfo; }
if has avx512f; then native="AVX-512"
elif has fma && has avx2; then native="AVX2+FMA"
elif has avx; then native="AVX"
else native="SSE2"; fi
echo "native: this CPU's best kernel is $native"
cargo build --release --quiet --manifest-path "$root/Cargo.toml" --workspace \
  --bin quadgain-train-inproc >&2
study native "$root/target/release/quadgain-train-inproc"
for features in fma,avx2 avx; do
  for f in ${features//,/ }; do
    if ! has "$f"; then
      echo "$features: skipped, this CPU has no $f"
      continue 2
    fi
  done
  # A CPU without FMA runs neither quadgain's own kernel (protocol::gemm needs AVX2 + FMA)
  # nor matrixmultiply's FMA kernels: the build for it turns quadgain's off too.
  own=()
  if [[ "$features" != *fma* ]]; then own=(--features quadgain-protocol/matrixmultiply-only); fi
  MMTEST_FEATURE="$features" CARGO_TARGET_DIR="$root/target/kernel-${features/,/-}" \
    cargo build --release --quiet --manifest-path "$root/Cargo.toml" --workspace \
    --bin quadgain-train-inproc "${own[@]}" >&2
  study "$features" "$root/target/kernel-${features/,/-}/release/quadgain-train-inproc"
  n="$(grep -c '^| [0-9]* | waypoints' "$work/native.table")"
  if cmp -s "$work/native.table" "$work/$features.table"; then
    echo "$features: bit-identical to the native kernel on all $n seeds"
  else
    echo "$features: differs from the native kernel; the rows that differ (native, then $features):"
    diff "$work/native.table" "$work/$features.table" | grep '^[<>]' | head -18 || true
    a="$(wc -l <"$work/native.passing")"
    b="$(wc -l <"$work/$features.passing")"
    both="$(LC_ALL=C comm -12 "$work/native.passing" "$work/$features.passing" | wc -l)"
    awk -v f="$features" -v n="$n" -v a="$a" -v b="$b" -v c="$both" 'BEGIN {
      printf "%s: %d seeds pass on both kernels (%d and %d pass on each; %.1f expected on both if the kernels drew independently)\n", f, c, a, b, a * b / n }'
  fi
done
