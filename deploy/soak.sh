#!/usr/bin/env bash
# Soak test (not in CI): 16 actors × 4 envs in async mode on this machine for a long time, then a
# report — RSS of every process after warm-up (flat within ±5 %), open file descriptors (flat),
# and the fragment ledger: fragments the actors delivered (their exit lines) = accepted +
# rejected + arrived-after-the-end (the learner's summary.json), exactly.
#
#   deploy/soak.sh [--duration S] [--warmup S] [--interval S] [--run-dir DIR]
#
#   --duration S  total time of the run (default 1800 = 30 min)
#   --warmup S    samples start after this (default 60)
#   --interval S  seconds between samples of /proc (default 30)
#   --run-dir DIR (default /tmp/quadgain-soak-<UTC time>); samples go to DIR/soak-samples.tsv
#
# Exit status 0 when all three hold, 1 otherwise. The run is stopped with SIGINT at the end (a
# resumable checkpoint stays).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
duration=1800 warmup=60 interval=30 run_dir=""
while [ $# -gt 0 ]; do
  case "$1" in
    --duration) duration="$2"; shift 2 ;;
    --warmup) warmup="$2"; shift 2 ;;
    --interval) interval="$2"; shift 2 ;;
    --run-dir) run_dir="$2"; shift 2 ;;
    -h|--help) sed -n '2,15p' "$0"; exit 0 ;;
    *) echo "soak.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
for v in duration warmup interval; do
  case "${!v}" in ''|*[!0-9]*|0) echo "soak.sh: --$v must be a positive whole number, got '${!v}'" >&2; exit 2 ;; esac
done
[ "$duration" -gt "$warmup" ] || { echo "soak.sh: --duration must exceed --warmup" >&2; exit 2; }
stamp="$(date -u +%Y%m%dT%H%M%SZ)"
run_dir="${run_dir:-/tmp/quadgain-soak-$stamp}"
run_id="soak-$stamp"
mkdir -p "$run_dir"
cfg="$run_dir/soak.toml"
# The paper's settings, but short fragments (more messages per minute) and no end in sight.
sed -e 's/^n_steps = .*/n_steps = 256/' -e 's/^total_timesteps = .*/total_timesteps = 1000000000000/' \
  "$here/paper.toml" > "$cfg"
echo "soak: run $run_id in $run_dir: 16 actors × 4 envs, async, ${duration} s (samples every ${interval} s after ${warmup} s)"
"$here/run-local.sh" --config "$cfg" --actors 16 --envs-per-actor 4 --mode async --no-eval \
  --run-dir "$run_dir" --run-id "$run_id" > "$run_dir/soak-launcher.log" 2>&1 &
launcher=$!
trap 'kill -INT $launcher 2>/dev/null || true' EXIT

pids_of_run() {
  for p in $(pgrep -f "quadgain-(learner|actor) --run-id $run_id " || true); do
    local name
    name="$(tr '\0' ' ' < "/proc/$p/cmdline" 2>/dev/null | awk '{n=$1; sub(".*/","",n); for(i=1;i<NF;i++) if($i=="--actor-id") n=n"-"$(i+1); print n}')"
    [ -n "$name" ] && echo "$p $name"
  done
}
samples="$run_dir/soak-samples.tsv"
printf 't_s\tpid\tprocess\trss_kib\tfds\n' > "$samples"
t0=$(date +%s)
sleep "$warmup"
while :; do
  t=$(( $(date +%s) - t0 ))
  while read -r p name; do
    rss="$(awk '/^VmRSS:/{print $2}' "/proc/$p/status" 2>/dev/null || true)"
    fds="$(ls "/proc/$p/fd" 2>/dev/null | wc -l)"
    [ -n "$rss" ] && printf '%s\t%s\t%s\t%s\t%s\n' "$t" "$p" "$name" "$rss" "$fds" >> "$samples"
  done < <(pids_of_run)
  [ $(( $(date +%s) - t0 + interval )) -le "$duration" ] || break
  sleep "$interval"
done
rest=$(( duration - ($(date +%s) - t0) ))
[ "$rest" -le 0 ] || sleep "$rest"
kill -INT "$launcher" 2>/dev/null || true
trap - EXIT
wait "$launcher" || true

echo
echo "== soak report: $run_id, ${duration} s, 16 actors × 4 envs, async (samples: $samples)"
ok=1
# RSS and FDs per process: first sample after warm-up, min, max. FDs are flat when the last
# sample equals the first and no sample exceeds it by more than one: an actor holds one more
# descriptor for a moment while it writes its sampler position (temporary file, then rename),
# which a sample can catch; a leak shows as a count that stays up.
awk -F'\t' 'NR>1 { k=$2" "$3; if(!(k in first)){first[k]=$4; fd0[k]=$5; lo[k]=$4; hi[k]=$4; flo[k]=$5; fhi[k]=$5; n[k]=0}
  n[k]++; if($4<lo[k])lo[k]=$4; if($4>hi[k])hi[k]=$4; if($5<flo[k])flo[k]=$5; if($5>fhi[k])fhi[k]=$5; last[k]=$4; fdl[k]=$5
  if($5!=fd0[k]) blips[k]++ }
  END { worst=0; bad=0; fdbad=0; wk="-";
    for(k in first){ d=100*(hi[k]-lo[k])/first[k]; if(d>worst){worst=d; wk=k}
      if(d>5) bad++; if(fdl[k]!=fd0[k] || fhi[k]>fd0[k]+1) fdbad++; if(blips[k]>0) fdblip++;
      printf "  %-24s samples %3d  RSS %7d..%7d KiB (%.2f %%)  FDs %d..%d (first %d, last %d, %d sample(s) off the first)\n", k, n[k], lo[k], hi[k], d, flo[k], fhi[k], fd0[k], fdl[k], blips[k]+0 }
    printf "RSS: widest spread %.2f %% (%s); %d process(es) beyond ±5 %%\n", worst, wk, bad
    printf "FDs: %d process(es) whose count grew; %d with a momentary change\n", fdbad, fdblip+0
    exit (bad>0 || fdbad>0) }' "$samples" || ok=0

# The ledger.
strip() { sed 's/\x1b\[[0-9;]*m//g'; }
sent=0 undelivered=0 nact=0
for f in "$run_dir"/logs/actor-*.log; do
  line="$(strip < "$f" | grep 'shutdown ordered by the learner' | tail -1 || true)"
  [ -n "$line" ] || { echo "ledger: $f has no exit line (actor did not end cleanly)"; ok=0; continue; }
  n="$(sed -n 's/.*fragments=\([0-9]*\).*/\1/p' <<<"$line")"
  u="$(sed -n 's/.*undelivered=\([0-9]*\).*/\1/p' <<<"$line")"
  sent=$((sent + n)); undelivered=$((undelivered + u)); nact=$((nact + 1))
done
summary="$run_dir/summary.json"
if [ -f "$summary" ]; then
  get() { sed -n "s/.*\"$1\": \([0-9]*\).*/\1/p" "$summary" | head -1; }
  acc="$(get fragments_accepted)" rej="$(get fragments_rejected)" late="$(get fragments_after_end)"
  trained="$(get fragments_trained)" dropped="$(get fragments_dropped)" unused="$(get fragments_unused)"
  updates="$(get updates)" steps="$(get env_steps)"
  recv=$((acc + rej + late))
  echo "ledger: sent $sent (by $nact actors; $undelivered more found the learner's buffer full and were made again)"
  echo "        = accepted $acc + rejected $rej + after the end $late = $recv"
  echo "        accepted = trained $trained + dropped stale $dropped + unused $unused = $((trained + dropped + unused))"
  echo "        learner: $updates updates, $steps env steps"
  if [ "$sent" = "$recv" ] && [ "$acc" = "$((trained + dropped + unused))" ]; then
    echo "ledger: exact"
  else
    echo "ledger: MISMATCH"; ok=0
  fi
else
  echo "ledger: no $summary (the learner did not wind down)"; ok=0
fi
[ "$ok" = 1 ] && echo "soak: PASS" || { echo "soak: FAIL"; exit 1; }
