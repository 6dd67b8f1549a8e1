#!/usr/bin/env bash
# Regenerates docs/results/ — the README's results section: the seed-0 paper run's report
# (report.md with the evaluation table, the figures, and the tuned static gains static.json).
#
#   deploy/results.sh [RUN_DIR]     (default: a new directory under /tmp, kept for inspection)
#
# Runs deploy/run-local.sh --seed 0 (sync, 3 actor processes, deploy/paper.toml), then copies
# the report's figures and report.md (palette PNGs: about 250 KB in all).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
run_dir="${1:-$(mktemp -d /tmp/quadgain-results.XXXXXX)/run}"

"$here/run-local.sh" --seed 0 --mode sync --actors 3 --run-dir "$run_dir"

out="$root/docs/results"
mkdir -p "$out"
rm -f "$out"/*.png "$out"/report.md "$out"/static.json
cp "$run_dir"/report/*.png "$run_dir/report/report.md" "$out/"
cp "$run_dir/static.json" "$out/static.json"
chmod 644 "$out"/*
echo "docs/results/ regenerated from $run_dir ($(du -sh "$out" | cut -f1))" >&2
