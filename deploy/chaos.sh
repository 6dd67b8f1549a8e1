#!/usr/bin/env bash
# Fault injection against a live training run: for a while, at random (seeded) moments, kill -9
# an actor, or SIGSTOP one for a few seconds and SIGCONT it, and optionally kill -9 the learner
# (with its launcher) and continue the run with `run-local.sh --resume`. Prints what it does.
#
#   deploy/chaos.sh (--run-id ID | --run-dir DIR) [--duration S] [--seed N]
#                   [--min-gap S] [--max-gap S] [--no-stop] [--no-kill] [--learner]
#
#   --duration S   how long to inject faults (default 60 s)
#   --seed N       seeds the choice of faults, victims and gaps (default 1)
#   --min-gap/--max-gap S  seconds between faults (default 1 and 5)
#   --no-kill      no kill -9 of actors;  --no-stop  no SIGSTOP/SIGCONT
#   --learner      once, halfway through: kill -9 the learner and its launcher, then resume the
#                  run in the background (deploy/run-local.sh --resume DIR --restart-actors;
#                  its output goes to DIR/logs/chaos-resume.log)
#
# Actors killed by chaos come back only if the run was started with --restart-actors. Each fault
# is one line on stdout: time since start, what, which process. At the end: the totals.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
run_id="" run_dir="" duration=60 seed=1 min_gap=1 max_gap=5 do_stop=1 do_kill=1 learner=0
while [ $# -gt 0 ]; do
  case "$1" in
    --run-id) run_id="$2"; shift 2 ;;
    --run-dir) run_dir="$2"; shift 2 ;;
    --duration) duration="$2"; shift 2 ;;
    --seed) seed="$2"; shift 2 ;;
    --min-gap) min_gap="$2"; shift 2 ;;
    --max-gap) max_gap="$2"; shift 2 ;;
    --no-stop) do_stop=0; shift ;;
    --no-kill) do_kill=0; shift ;;
    --learner) learner=1; shift ;;
    -h|--help) sed -n '2,19p' "$0"; exit 0 ;;
    *) echo "chaos.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
for v in duration seed min_gap max_gap; do
  case "${!v}" in ''|*[!0-9]*) echo "chaos.sh: --${v//_/-} must be a whole number, got '${!v}'" >&2; exit 2 ;; esac
done
[ "$max_gap" -ge "$min_gap" ] || { echo "chaos.sh: --max-gap must be >= --min-gap" >&2; exit 2; }

# The learner of the run: by run id, or by run directory (as the launcher passed it).
cmdline() { tr '\0' ' ' < "/proc/$1/cmdline" 2>/dev/null || true; }
find_learner() {
  for p in $(pgrep -f 'quadgain-learner --run-id' || true); do
    local c; c="$(cmdline "$p")"
    if [ -n "$run_id" ] && [[ "$c" == *"--run-id $run_id "* ]]; then echo "$p"; return; fi
    if [ -z "$run_id" ] && [ -n "$run_dir" ]; then
      local d; d="$(sed -n 's/.*--run-dir \([^ ]*\) .*/\1/p' <<<"$c")"
      local abs; abs="$(cd "/proc/$p/cwd" 2>/dev/null && realpath -m "$d" || echo "$d")"
      if [ "$abs" = "$(realpath -m "$run_dir")" ]; then echo "$p"; return; fi
    fi
  done
}
lp="$(find_learner)"
[ -n "$lp" ] || { echo "chaos.sh: no live learner for ${run_id:-$run_dir}" >&2; exit 1; }
c="$(cmdline "$lp")"
run_id="$(sed -n 's/.*--run-id \([^ ]*\) .*/\1/p' <<<"$c")"
if [ -z "$run_dir" ]; then
  d="$(sed -n 's/.*--run-dir \([^ ]*\) .*/\1/p' <<<"$c")"
  run_dir="$(cd "/proc/$lp/cwd" && realpath -m "$d")"
fi
echo "chaos: run $run_id in $run_dir, learner pid $lp, for ${duration} s, seed $seed"

actors() {
  for p in $(pgrep -f 'quadgain-actor --run-id' || true); do
    [[ "$(cmdline "$p")" == *"--run-id $run_id "* ]] && echo "$p"
  done
}
actor_id() { sed -n 's/.*--actor-id \([0-9]*\).*/\1/p' <<<"$(cmdline "$1")"; }

RANDOM=$seed
t0=$(date +%s)
kills=0 stops=0 learner_kills=0 learner_done=0
while :; do
  now=$(( $(date +%s) - t0 ))
  [ "$now" -lt "$duration" ] || break
  sleep $(( min_gap + RANDOM % (max_gap - min_gap + 1) ))
  now=$(( $(date +%s) - t0 ))
  if [ "$learner" = 1 ] && [ "$learner_done" = 0 ] && [ "$now" -ge $(( duration / 2 )) ]; then
    learner_done=1
    lp="$(find_learner)"
    if [ -n "$lp" ]; then
      parent="$(ps -o ppid= -p "$lp" | tr -d ' ')"
      if [[ "$(cmdline "$parent")" == *quadgain-run* ]]; then
        kill -9 "$parent" 2>/dev/null || true
        echo "t=${now}s kill -9 launcher pid $parent"
      fi
      kill -9 "$lp" 2>/dev/null || true
      learner_kills=$((learner_kills + 1))
      echo "t=${now}s kill -9 learner pid $lp; resuming"
      # Actors of the killed incarnation stop on their own (learner gone / new session).
      sleep 1
      mkdir -p "$run_dir/logs"
      # shellcheck disable=SC2086
      nohup "$here/run-local.sh" --resume "$run_dir" --run-id "$run_id" --restart-actors --no-eval \
        >>"$run_dir/logs/chaos-resume.log" 2>&1 &
      echo "t=${now}s started run-local.sh --resume $run_dir (pid $!; log $run_dir/logs/chaos-resume.log)"
      for _ in $(seq 1 100); do [ -n "$(find_learner)" ] && break; sleep 0.2; done
    fi
    continue
  fi
  mapfile -t pids < <(actors)
  [ "${#pids[@]}" -gt 0 ] || { echo "t=${now}s no actor alive"; continue; }
  p="${pids[$(( RANDOM % ${#pids[@]} ))]}"
  id="$(actor_id "$p")"
  choice=$(( RANDOM % 2 ))
  if [ "$do_kill" = 1 ] && { [ "$choice" = 0 ] || [ "$do_stop" = 0 ]; }; then
    kill -9 "$p" 2>/dev/null && { kills=$((kills + 1)); echo "t=${now}s kill -9 actor ${id:-?} pid $p"; }
  elif [ "$do_stop" = 1 ]; then
    hold=$(( 1 + RANDOM % 4 ))
    kill -STOP "$p" 2>/dev/null && {
      stops=$((stops + 1))
      echo "t=${now}s SIGSTOP actor ${id:-?} pid $p for ${hold} s"
      sleep "$hold"
      kill -CONT "$p" 2>/dev/null || true
      echo "t=$(( $(date +%s) - t0 ))s SIGCONT actor ${id:-?} pid $p"
    }
  fi
done
echo "chaos: done after ${duration} s: $kills actor kill(s), $stops stop(s), $learner_kills learner kill(s)"
