#!/bin/sh
# Tune the static gains and the gain schedule on the realistic plant (SPEC 5.2) with the mix
# objective, then fly the evaluation suite; writes static.json and schedule.json into
# evaluation/data/real/ (the evaluation crate builds them in as the `real` plant's tuned
# controllers: rebuild, `cargo build --release --workspace --bins`, for the binaries to use the
# new ones) and suite.json and suite.md next to this script (docs/evaluation.md, "Suite on
# the realistic plant").
# Every file is made in a scratch directory first and moved into place only once all of them
# are made: a failure or Ctrl-C halfway leaves the committed files as they were, in step.
# Deterministic: rerunning rewrites the same bytes (on any number of threads).
# usage: deploy/real/make.sh [path/to/quadgain-eval]   (default target/release/quadgain-eval)
set -eu
HERE=$(cd "$(dirname "$0")" && pwd)
Q=${1:-$HERE/../../target/release/quadgain-eval}
DATA=$HERE/../../evaluation/data/real
NEW=$(mktemp -d)
trap 'rm -rf "$NEW"' EXIT
START=$(date +%s)
"$Q" --tune-static --plant real --objective mix --out "$NEW/static.json" >/dev/null
"$Q" --tune-schedule --plant real --objective mix --from "$NEW/static.json" \
     --out "$NEW/schedule.json" >/dev/null
echo "tuning: $(( $(date +%s) - START )) s"
mkdir "$NEW/plots"
"$Q" --suite --plant real --static "$NEW/static.json" --schedule "$NEW/schedule.json" \
     --json "$NEW/suite.json" --plots "$NEW/plots" > "$NEW/suite.md"
mv "$NEW/static.json" "$NEW/schedule.json" "$DATA/"
mv "$NEW/suite.json" "$NEW/suite.md" "$HERE/"
for f in "$NEW/plots/"*; do
  [ -e "$f" ] && mv "$f" "$HERE/"
done
cat "$HERE/suite.md"
