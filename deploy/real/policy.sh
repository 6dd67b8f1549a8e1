#!/bin/sh
# Train a configuration on the realistic plant for several seeds (through deploy/sweep.sh, i.e.
# the real launcher, learner and actor processes) and score every final policy on the
# evaluation suite beside the tuned static gains and the tuned schedule of this directory
# (docs/evaluation.md "Suite on the realistic plant", docs/sweep.md).
#
# usage: deploy/real/policy.sh [--out DIR] [--seeds "0 1 2"] [CONFIG.toml]
#   CONFIG  default deploy/real-mix.toml;  DIR  default runs/real-policy-<UTC timestamp>
# Writes DIR/<config>-s<seed>.suite.{md,json} (the final policy), quadgain-select's choice
# (RUN/selection.md, RUN/checkpoints/selected.ckpt) and its DIR/<config>-s<seed>.selected.suite.*,
# and DIR/policy-suite.md (two rows per seed: final, selected). A step that fails (a run that
# did not train, a suite or a selection that did not finish) gets a "failed: see FILE" row, the
# other seeds are still scored, and the script exits 1 at the end.
set -eu
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(dirname "$(dirname "$HERE")")
OUT="$ROOT/runs/real-policy-$(date -u +%Y%m%dT%H%M%SZ)"
SEEDS="0 1 2"
CONFIG="$ROOT/deploy/real-mix.toml"
while [ $# -gt 0 ]; do
  case "$1" in
    --out) OUT="$2"; shift 2 ;;
    --seeds) SEEDS="$2"; shift 2 ;;
    -h|--help) sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    -*) echo "policy.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
    *) CONFIG="$1"; shift ;;
  esac
done
[ -f "$CONFIG" ] || { echo "policy.sh: no config file $CONFIG" >&2; exit 2; }
"$ROOT/deploy/sweep.sh" --out "$OUT" --seeds "$SEEDS" "$CONFIG"
BIN="${CARGO_TARGET_DIR:-$ROOT/target}/release"
Q="$BIN/quadgain-eval"
FAILED=0
fail() { # the row's label, the file that says why
  echo "| $1 | failed: see $2 |"
  echo "policy.sh: $1 failed (see $2)" >&2
  FAILED=$((FAILED + 1))
}
# The tuned controllers deploy/real/make.sh writes (built into the evaluation crate).
DATA="$ROOT/evaluation/data/real"
NAME=$(basename "$CONFIG" .toml)
{
  echo "policy $NAME on the suite (deploy/real/policy.sh); % vs baseline / vs tuned static"
  echo
  sed -n 2,3p "$HERE/suite.md"
  for S in $SEEDS; do
    RUN="$OUT/$NAME-s$S"
    if [ ! -f "$RUN/checkpoints/latest.ckpt" ]; then
      fail "policy seed $S" "$RUN.log"
      continue
    fi
    if "$Q" --suite --env-config "$RUN/config.toml" --static "$DATA/static.json" \
      --schedule "$DATA/schedule.json" --checkpoint "$RUN/checkpoints/latest.ckpt" \
      --json "$RUN.suite.json" > "$RUN.suite.md" 2> "$RUN.suite.err"; then
      grep '^| policy' "$RUN.suite.md" | sed "s/^| policy /| policy seed $S, final /"
    else
      fail "policy seed $S, final" "$RUN.suite.err"
    fi
    # The checkpoint chosen on training-side data only (docs/sweep.md, "Checkpoint selection").
    if ! "$BIN/quadgain-select" "$RUN" > /dev/null 2> "$RUN.select.err"; then
      fail "policy seed $S, selected" "$RUN.select.err"
      continue
    fi
    U=$(sed -n 's/^chosen: update \([0-9]*\) .*/\1/p' "$RUN/selection.md")
    if "$Q" --suite --env-config "$RUN/config.toml" --static "$DATA/static.json" \
      --schedule "$DATA/schedule.json" --checkpoint "$RUN/checkpoints/selected.ckpt" \
      --json "$RUN.selected.suite.json" \
      > "$RUN.selected.suite.md" 2> "$RUN.selected.suite.err"; then
      grep '^| policy' "$RUN.selected.suite.md" | sed "s/^| policy /| policy seed $S, selected (update $U) /"
    else
      fail "policy seed $S, selected (update $U)" "$RUN.selected.suite.err"
    fi
  done
} > "$OUT/policy-suite.md"
cat "$OUT/policy-suite.md"
if [ "$FAILED" != 0 ]; then
  echo "policy.sh: $FAILED step(s) failed; their rows in $OUT/policy-suite.md say so" >&2
  exit 1
fi
