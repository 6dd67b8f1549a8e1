#!/usr/bin/env bash
# An actor host of a run across machines (docs/deploy.md): starts an actor-host bridge that
# connects to the learner host's bridge (deploy/run-local.sh --bridge-listen … --remote-actors M
# there) and N actors with ids K..K+N-1 that join the run through it; waits for the actors and
# exits with their status (0 when every actor exited 0, else the first failure's code).
# Ctrl-C (or SIGTERM) stops the actors and the bridge.
#
#   deploy/run-actors.sh --run-id ID --connect tcp/HOST:PORT --actors N --first-actor-id K
#                        (--tls-cert F --tls-key F --tls-ca F | --insecure-plain-tcp)
#                        [--envs-per-actor E] [--join-timeout-s S] [--log-dir DIR]
#
# Actor ids must be distinct across all hosts of the run, and the learner host's --actors plus
# every actor host's N must add up to what the learner expects. Logs: DIR (default
# /tmp/quadgain-actors-ID), bridge.log and actor-<id>.log. Builds the release binaries first,
# like run-local.sh, unless QUADGAIN_NO_BUILD=1.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
prog="run-actors.sh"

# shellcheck source=deploy/args.sh
. "$here/args.sh"
usage() {
  sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//' >&2
  exit 2
}

run_id="" connect="" actors="" first="" envs="" join_timeout=120 log_dir=""
tls_cert="" tls_key="" tls_ca="" plain=0
while [ $# -gt 0 ]; do
  case "$1" in
    --run-id) need_value "$@"; run_id="$2"; shift 2 ;;
    --connect) need_value "$@"; connect="$2"; shift 2 ;;
    --actors) need_value "$@"; actors="$2"; shift 2 ;;
    --first-actor-id) need_value "$@"; first="$2"; shift 2 ;;
    --envs-per-actor) need_value "$@"; envs="$2"; shift 2 ;;
    --join-timeout-s) need_value "$@"; join_timeout="$2"; shift 2 ;;
    --log-dir) need_value "$@"; log_dir="$2"; shift 2 ;;
    --tls-cert) need_value "$@"; tls_cert="$2"; shift 2 ;;
    --tls-key) need_value "$@"; tls_key="$2"; shift 2 ;;
    --tls-ca) need_value "$@"; tls_ca="$2"; shift 2 ;;
    --insecure-plain-tcp) plain=1; shift ;;
    -h|--help) usage ;;
    *) die "unknown argument $1 (--help lists the flags)" ;;
  esac
done

[ -n "$run_id" ] || die "--run-id is required (the learner host's run id)"
[ -n "$connect" ] || die "--connect tcp/HOST:PORT is required (the learner host's --bridge-listen)"
[[ "$connect" =~ ^tcp/[^/]+:[0-9]+$ ]] || die "--connect $connect: not tcp/HOST:PORT"
port="${connect##*:}"
{ [ "${#port}" -le 5 ] && [ "$port" -ge 1 ] && [ "$port" -le 65535 ]; } ||
  die "--connect $connect: the port is 1..=65535"
[ -n "$actors" ] || die "--actors N is required"
{ is_uint "$actors" && [ "$actors" -ge 1 ] && [ "$actors" -le 64 ]; } ||
  die "--actors $actors: 1..=64"
[ -n "$first" ] || die "--first-actor-id K is required (ids K..K+N-1; distinct across hosts)"
{ is_uint "$first" && [ $((first + actors)) -le 1024 ]; } ||
  die "--first-actor-id $first: 0..=$((1024 - actors)) with --actors $actors (ids below 1024)"
if [ -n "$envs" ]; then
  { is_uint "$envs" && [ "$envs" -ge 1 ] && [ "$envs" -le 32 ]; } || die "--envs-per-actor $envs: 1..=32"
fi
{ is_uint "$join_timeout" && [ "$join_timeout" -ge 1 ] && [ "$join_timeout" -le 3600 ]; } ||
  die "--join-timeout-s $join_timeout: 1..=3600"
security=()
if [ "$plain" = 1 ]; then
  [ -z "$tls_cert$tls_key$tls_ca" ] || die "--insecure-plain-tcp conflicts with the --tls-* flags"
  security=(--insecure-plain-tcp)
  echo "$prog: WARNING: plain TCP, unauthenticated (closed test networks only)" >&2
else
  for f in tls_cert tls_key tls_ca; do
    flag="--${f//_/-}"
    [ -n "${!f}" ] || die "$flag is missing (--tls-cert, --tls-key and --tls-ca, or --insecure-plain-tcp)"
    [ -f "${!f}" ] || die "$flag ${!f}: no such file"
  done
  security=(--tls-cert "$tls_cert" --tls-key "$tls_key" --tls-ca "$tls_ca")
fi
log_dir="${log_dir:-/tmp/quadgain-actors-$run_id}"
mkdir -p -m 700 "$log_dir"

if [ "${QUADGAIN_NO_BUILD:-0}" != 1 ]; then
  cargo build --release --quiet --manifest-path "$root/Cargo.toml" --bins >&2
fi
bin="${CARGO_TARGET_DIR:-$root/target}/release"

bridge_pid=""
actor_pids=()
stop_all() {
  local p
  for p in "${actor_pids[@]}"; do kill -INT "$p" 2>/dev/null || true; done
  # The actors leave first (a LEAVE crosses the bridge), then the bridge goes.
  wait_gone 50 0.1 "${actor_pids[@]}"
  for p in "${actor_pids[@]}"; do kill -KILL "$p" 2>/dev/null || true; done
  if [ -n "$bridge_pid" ]; then
    kill -TERM "$bridge_pid" 2>/dev/null || true
    wait_gone 30 0.1 "$bridge_pid"
    kill -KILL "$bridge_pid" 2>/dev/null || true
  fi
  wait 2>/dev/null || true
}
trap stop_all EXIT
trap 'echo "$prog: interrupted; stopping the actors and the bridge" >&2; exit 130' INT TERM

"$bin/quadgain-bridge" --run-id "$run_id" --role actor-host --connect "$connect" "${security[@]}" \
  2>"$log_dir/bridge.log" &
bridge_pid=$!
last=$((first + actors - 1))
echo "$prog: run $run_id — actor-host bridge pid $bridge_pid → $connect; actors $first..$last; logs in $log_dir" >&2
envs_args=()
[ -n "$envs" ] && envs_args=(--envs "$envs")
for ((id = first; id <= last; id++)); do
  "$bin/quadgain-actor" --run-id "$run_id" --actor-id "$id" --join-timeout-s "$join_timeout" \
    "${envs_args[@]}" 2>"$log_dir/actor-$id.log" &
  actor_pids+=($!)
done

# Until every actor has exited; the bridge's death ends the wait too (the actors would only
# time out).
status=0
declare -A id_of
for i in "${!actor_pids[@]}"; do id_of[${actor_pids[$i]}]=$((first + i)); done
pending=("${actor_pids[@]}")
while [ "${#pending[@]}" -gt 0 ]; do
  done_pid=""
  set +e
  wait -n -p done_pid "${pending[@]}" "$bridge_pid"
  st=$?
  set -e
  if [ "$done_pid" = "$bridge_pid" ]; then
    echo "$prog: the bridge exited (status $st; see $log_dir/bridge.log); stopping the actors" >&2
    bridge_pid=""
    [ "$status" = 0 ] && status=1
    break
  fi
  [ -n "$done_pid" ] || break
  echo "$prog: actor ${id_of[$done_pid]} exited with status $st" >&2
  if [ "$st" != 0 ] && [ "$status" = 0 ]; then status=$st; fi
  rest=()
  for p in "${pending[@]}"; do [ "$p" = "$done_pid" ] || rest+=("$p"); done
  pending=("${rest[@]}")
done
exit "$status"
