#!/bin/sh
# Tune the static gains and the gain schedule on the realistic plant (SPEC 5.2) with the mix
# objective, then fly the evaluation suite; writes static.json and schedule.json into
# evaluation/data/real/ (the evaluation crate builds them in as the `real` plant's tuned
# controllers) and suite.json and suite.md next to this script (docs/evaluation.md, "Suite on
# the realistic plant").
# Deterministic: rerunning rewrites the same bytes (on any number of threads).
# usage: deploy/real/make.sh [path/to/quadgain-eval]   (default target/release/quadgain-eval)
set -eu
HERE=$(cd "$(dirname "$0")" && pwd)
Q=${1:-$HERE/../../target/release/quadgain-eval}
DATA=$HERE/../../evaluation/data/real
START=$(date +%s)
"$Q" --tune-static --plant real --objective mix --out "$DATA/static.json" >/dev/null
"$Q" --tune-schedule --plant real --objective mix --from "$DATA/static.json" \
     --out "$DATA/schedule.json" >/dev/null
echo "tuning: $(( $(date +%s) - START )) s"
"$Q" --suite --plant real --static "$DATA/static.json" --schedule "$DATA/schedule.json" \
     --json "$HERE/suite.json" --plots "$HERE" > "$HERE/suite.md"
cat "$HERE/suite.md"
