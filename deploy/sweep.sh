#!/usr/bin/env bash
# A hyperparameter sweep through the real launcher: every config × every seed is trained by
# quadgain-run (sequentially: each run uses both cores), its final checkpoint is scored by
# quadgain-eval on the run's own plant (3 trajectories, noise seed 0, the 80-step safety
# envelope), and one table is written: OUT/sweep.csv and OUT/sweep.md.
#
#   deploy/sweep.sh [--out DIR] [--seeds "0 1 2"] [--steps N] [--ref WP,CIRCLE,FIG8] CONFIG.toml...
#
#   --out DIR     where runs and tables go (default runs/sweep-<UTC timestamp>)
#   --seeds LIST  seeds of every config, space-separated (default "0 1 2")
#   --steps N     override every config's ppo.total_timesteps (default: the config's)
#   --ref A,B,C   reference ISE per trajectory for the "% vs ref" columns (default SPEC 5.4's
#                 best safe static gains on real: 0.095,0.143,0.179)
#
# Columns: config, seed, env steps, wall s (training only), ISE per trajectory, % vs the
# reference per trajectory and their mean, and the safety envelope's divergences (of 80).
# A run that fails is recorded as "failed" and the sweep goes on; an interrupted one (Ctrl-C,
# SIGTERM) stops the sweep, exit 130, each finished row kept in sweep.csv (the interrupted run
# resumes with quadgain-run --resume DIR). An --out that already holds a sweep is refused
# (exit 2): its table is not overwritten. Reproducible: the configs are files
# (deploy/sweep/*.toml) and every run's seed is in the table.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"

out="$root/runs/sweep-$(date -u +%Y%m%dT%H%M%SZ)"
seeds="0 1 2"
steps=""
ref="0.095,0.143,0.179"
configs=()
value() { # a flag and what follows it: exit 2 naming the flag if nothing does
  [ $# -ge 2 ] || { echo "sweep.sh: $1 needs a value (see --help)" >&2; exit 2; }
}
while [ $# -gt 0 ]; do
  case "$1" in
    --out) value "$@"; out="$2"; shift 2 ;;
    --seeds) value "$@"; seeds="$2"; shift 2 ;;
    --steps) value "$@"; steps="$2"; shift 2 ;;
    --ref) value "$@"; ref="$2"; shift 2 ;;
    -h|--help) sed -n '2,21p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    -*) echo "sweep.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
    *) configs+=("$1"); shift ;;
  esac
done
if [ ${#configs[@]} -eq 0 ]; then
  echo "sweep.sh: no config given (see --help)" >&2
  exit 2
fi
for c in "${configs[@]}"; do
  [ -f "$c" ] || { echo "sweep.sh: config $c does not exist" >&2; exit 2; }
done
IFS=, read -r ref_wp ref_ci ref_f8 <<<"$ref"
for r in "$ref_wp" "$ref_ci" "$ref_f8"; do
  # Positive: a reference of 0 would divide by zero in every row.
  { [[ "$r" =~ ^[0-9]*\.?[0-9]+$ ]] && [ "$(echo "$r > 0" | bc -l)" = 1 ]; } ||
    { echo "sweep.sh: --ref needs three positive numbers, got $ref" >&2; exit 2; }
done
for s in $seeds; do
  [[ "$s" =~ ^[0-9]+$ ]] || { echo "sweep.sh: --seeds needs whole numbers, got $s" >&2; exit 2; }
done
[ -z "$steps" ] || [[ "$steps" =~ ^[1-9][0-9]*$ ]] ||
  { echo "sweep.sh: --steps needs a positive whole number, got $steps" >&2; exit 2; }
if [ -e "$out/sweep.csv" ]; then
  echo "sweep.sh: $out already holds a sweep (sweep.csv); give another --out" >&2
  exit 2
fi

cargo build --release --quiet --manifest-path "$root/Cargo.toml" --bins >&2
bin="${CARGO_TARGET_DIR:-$root/target}/release"
run="$bin/quadgain-run"
evalbin="$bin/quadgain-eval"

mkdir -p "$out"
csv="$out/sweep.csv"
echo "config,seed,env_steps,wall_s,ise_waypoints,ise_circle,ise_figure_eight,pct_waypoints,pct_circle,pct_figure_eight,pct_mean,safety_diverged" >"$csv"

for c in "${configs[@]}"; do
  name="$(basename "$c" .toml)"
  for s in $seeds; do
    dir="$out/$name-s$s"
    extra=()
    [ -n "$steps" ] && extra+=(--steps "$steps")
    echo "sweep: $name seed $s -> $dir" >&2
    t0=$(date +%s.%N)
    rc=0
    "$run" --config "$c" --seed "$s" --run-dir "$dir" --no-eval "${extra[@]}" >"$dir.log" 2>&1 || rc=$?
    if [ "$rc" = 130 ]; then
      echo "sweep: interrupted during $name seed $s (resume it: quadgain-run --resume $dir); the finished rows are in $csv" >&2
      exit 130
    fi
    if [ "$rc" != 0 ]; then
      echo "$name,$s,failed,,,,,,,,," >>"$csv"
      echo "sweep: $name seed $s failed (see $dir.log)" >&2
      continue
    fi
    t1=$(date +%s.%N)
    if ! "$evalbin" --checkpoint "$dir/checkpoints/latest.ckpt" --env-config "$dir/config.toml" \
      --json "$dir/eval.json" >"$dir.eval.txt" 2>&1; then
      echo "$name,$s,eval-failed,,,,,,,,," >>"$csv"
      continue
    fi
    jq -r --arg name "$name" --arg seed "$s" \
      --argjson steps "$(jq .env_steps "$dir/summary.json")" \
      --arg wall "$(echo "$t1 - $t0" | bc -l)" \
      --argjson r0 "$ref_wp" --argjson r1 "$ref_ci" --argjson r2 "$ref_f8" '
      [.trajectories[].ise] as $i
      | [($i[0] / $r0 - 1) * 100, ($i[1] / $r1 - 1) * 100, ($i[2] / $r2 - 1) * 100] as $p
      | [$name, $seed, $steps, ($wall | tonumber * 10 | round / 10),
         ($i[] * 10000 | round / 10000),
         ($p[] * 10 | round / 10), (($p | add / 3) * 10 | round / 10),
         .safety.diverged] | @csv' "$dir/eval.json" | tr -d '"' >>"$csv"
    tail -n 1 "$csv" >&2
  done
done

md="$out/sweep.md"
{
  echo "ISE on real (quadgain-eval, noise seed 0); % vs reference ISE $ref_wp / $ref_ci / $ref_f8"
  echo
  echo "| config | seed | steps | wall s | ISE wp | ISE circle | ISE fig8 | % wp | % circle | % fig8 | % mean | safety div. |"
  echo "|---|---|---|---|---|---|---|---|---|---|---|---|"
  tail -n +2 "$csv" | awk -F, '{ printf "|"; for (i = 1; i <= NF; i++) printf " %s |", $i; printf "\n" }'
} >"$md"
cat "$md"
