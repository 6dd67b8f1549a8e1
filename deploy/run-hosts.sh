#!/usr/bin/env bash
# The paper run across N "hosts" on this machine (docs/deploy.md): each host is a Linux network
# namespace with a mount namespace of its own (private /dev/shm and /tmp, so no shared memory
# crosses hosts), joined to host 0 by a veth pair; traffic only on addresses inside them
# (10.214.<i>.1 on host 0 ↔ 10.214.<i>.2 on host i). Host 0 runs the learner and a learner-host
# bridge (deploy/run-local.sh --bridge-listen …), hosts 1..N-1 an actor-host bridge and their
# actors each (deploy/run-actors.sh). The bridges use TLS with mutual authentication, with
# throwaway credentials made for this run (quadgain-certs) and removed after it
# (--insecure-plain-tcp: plain TCP instead).
#
#   sudo deploy/run-hosts.sh --hosts N [--actors-per-host K] [--envs-per-actor E]
#                            [--config FILE] [--run-dir DIR] [--run-id ID] [--port P]
#                            [--no-eval] [--insecure-plain-tcp] [other run-local.sh flags]
#
# Actors: K on every actor host (ids 0.., host by host), or by default the configuration's
# run.actors (the paper's 3) spread over the N-1 actor hosts; the learner expects their total.
# Prints the learner's ledger and, unless --no-eval, the evaluation table (run-local.sh's
# output). Removes its namespaces at the end, also on Ctrl-C or an error. Needs root, ip
# (iproute2), unshare and nsenter (util-linux). Builds the release binaries first like
# run-local.sh, unless QUADGAIN_NO_BUILD=1.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
prog="run-hosts.sh"

# shellcheck source=deploy/args.sh
. "$here/args.sh"

[ "$(id -u)" = 0 ] || die "needs root (it makes network and mount namespaces): sudo $0 $*"
for t in ip unshare nsenter; do
  command -v "$t" >/dev/null || die "$t is missing (apt-get install iproute2 util-linux)"
done

hosts="" per_host="" envs="" config="" run_dir="" run_id="" port=7447 plain=0 no_eval=0
pass=()
while [ $# -gt 0 ]; do
  case "$1" in
    --hosts) need_value "$@"; hosts="$2"; shift 2 ;;
    --actors-per-host) need_value "$@"; per_host="$2"; shift 2 ;;
    --envs-per-actor) need_value "$@"; envs="$2"; shift 2 ;;
    --config) need_value "$@"; config="$2"; shift 2 ;;
    --run-dir) need_value "$@"; run_dir="$2"; shift 2 ;;
    --run-id) need_value "$@"; run_id="$2"; shift 2 ;;
    --port) need_value "$@"; port="$2"; shift 2 ;;
    --insecure-plain-tcp) plain=1; shift ;;
    --no-eval) no_eval=1; shift ;;
    --actors|--remote-actors|--bridge-listen|--tls-cert|--tls-key|--tls-ca|--resume|--clean)
      die "$1 is set by $prog itself (see --help)" ;;
    -h|--help) sed -n '2,21p' "$0" | sed 's/^# \{0,1\}//' >&2; exit 2 ;;
    *) pass+=("$1"); shift ;;
  esac
done

[ -n "$hosts" ] || die "--hosts N is required (2..=64: host 0 is the learner's)"
{ is_uint "$hosts" && [ "$hosts" -ge 2 ] && [ "$hosts" -le 64 ]; } || die "--hosts $hosts: 2..=64"
n_actor_hosts=$((hosts - 1))
config="${config:-$here/paper.toml}"
[ -f "$config" ] || die "--config $config: no such file"
config="$(cd "$(dirname "$config")" && pwd)/$(basename "$config")"
if [ -n "$per_host" ]; then
  { is_uint "$per_host" && [ "$per_host" -ge 1 ]; } || die "--actors-per-host $per_host: at least 1"
  total=$((per_host * n_actor_hosts))
else
  # The configuration's [run] actors (the paper's 3, also the default when it sets none).
  total="$(awk '/^\[/{sec=$0} sec=="[run]" && $1=="actors" && $2=="=" {print $3; exit}' "$config")"
  total="${total:-3}"
  is_uint "$total" || die "$config: [run] actors = $total is not a count; give --actors-per-host"
  [ "$total" -ge "$n_actor_hosts" ] ||
    die "$config has $total actor(s), too few for $n_actor_hosts actor hosts; give --actors-per-host"
fi
[ "$total" -le 64 ] || die "$total actors in all: at most 64 (--hosts × --actors-per-host)"
if [ -n "$envs" ]; then
  { is_uint "$envs" && [ "$envs" -ge 1 ] && [ "$envs" -le 32 ]; } || die "--envs-per-actor $envs: 1..=32"
fi
{ is_uint "$port" && [ "$port" -ge 1 ] && [ "$port" -le 65535 ]; } || die "--port $port: 1..=65535"

stamp="$(date -u +%Y%m%dT%H%M%SZ)"
run_dir="${run_dir:-$PWD/runs/hosts-$stamp}"
mkdir -p "$(dirname "$run_dir")"
run_dir="$(cd "$(dirname "$run_dir")" && pwd)/$(basename "$run_dir")"
run_id="${run_id:-hosts-$stamp-$$}"
bin="${CARGO_TARGET_DIR:-$root/target}/release"
mkdir -p "$(dirname "$bin")"
bin="$(cd "$(dirname "$bin")" && pwd)/release"
# Every host has its own /tmp: what its processes need must live elsewhere.
case "$run_dir/" in /tmp/*) die "--run-dir $run_dir: /tmp is private to each host; pick a directory elsewhere" ;; esac
case "$bin/" in /tmp/*) die "the binaries ($bin) are under /tmp, which is private to each host; use a CARGO_TARGET_DIR elsewhere" ;; esac
case "$config" in /tmp/*) die "--config $config: /tmp is private to each host; put it elsewhere" ;; esac

if [ "${QUADGAIN_NO_BUILD:-0}" != 1 ]; then
  cargo build --release --quiet --manifest-path "$root/Cargo.toml" --bins >&2
fi

tag="qgdep$$"
ns() { echo "$tag-$1"; }
creds="/run/quadgain-hosts-$$"
host_pids=()
cleaned=0
cleanup() {
  [ "$cleaned" = 1 ] && return
  cleaned=1
  local i p
  # Ask first (the learner leaves a resumable checkpoint), then make sure.
  for p in "${host_pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  wait_gone 100 0.2 "${host_pids[@]}"
  for ((i = 0; i < hosts; i++)); do
    [ -e "/run/netns/$(ns "$i")" ] || continue
    for p in $(ip netns pids "$(ns "$i")" 2>/dev/null); do kill -KILL "$p" 2>/dev/null || true; done
  done
  wait 2>/dev/null || true
  for ((i = 0; i < hosts; i++)); do
    [ -e "/run/netns/$(ns "$i")" ] && { ip netns del "$(ns "$i")" || echo "$prog: cannot delete namespace $(ns "$i")" >&2; }
  done
  rm -rf "$creds"
  echo "$prog: namespaces $tag-0..$((hosts - 1)) removed" >&2
}
trap cleanup EXIT
trap 'echo "$prog: interrupted; stopping every host" >&2; exit 130' INT TERM

# The hosts: namespaces, loopback up, a veth pair from host 0 to each actor host.
for ((i = 0; i < hosts; i++)); do
  ip netns add "$(ns "$i")"
  ip -n "$(ns "$i")" link set lo up
done
for ((i = 1; i < hosts; i++)); do
  ip link add "h$i" netns "$(ns 0)" type veth peer name h0 netns "$(ns "$i")"
  ip -n "$(ns 0)" addr add "10.214.$i.1/30" dev "h$i"
  ip -n "$(ns "$i")" addr add "10.214.$i.2/30" dev h0
  ip -n "$(ns 0)" link set "h$i" up
  ip -n "$(ns "$i")" link set h0 up
done

# Throwaway credentials: host 0 is certified for every address its actor hosts dial.
sec=()
security_note="TLS with mutual authentication, credentials made for this run"
if [ "$plain" = 1 ]; then
  security_note="PLAIN TCP, unauthenticated (--insecure-plain-tcp; the veths are closed to the world)"
else
  mkdir -m 700 "$creds"
  learner_names="10.214.1.1"
  for ((i = 2; i < hosts; i++)); do learner_names+=",10.214.$i.1"; done
  certs_args=(--out "$creds/tls" --host "$learner_names")
  for ((i = 1; i < hosts; i++)); do certs_args+=(--host "10.214.$i.2"); done
  "$bin/quadgain-certs" "${certs_args[@]}" 2>/dev/null ||
    die "quadgain-certs failed (run: $bin/quadgain-certs ${certs_args[*]})"
fi
tls_for() { # host index → its bridge's security flags, into sec
  if [ "$plain" = 1 ]; then
    sec=(--insecure-plain-tcp)
  elif [ "$1" = 0 ]; then
    sec=(--tls-cert "$creds/tls/10.214.1.1.pem" --tls-key "$creds/tls/10.214.1.1.key" --tls-ca "$creds/tls/ca.pem")
  else
    sec=(--tls-cert "$creds/tls/10.214.$1.2.pem" --tls-key "$creds/tls/10.214.$1.2.key" --tls-ca "$creds/tls/ca.pem")
  fi
}

# Run a command on host i: its network namespace, a new mount namespace with fresh /dev/shm
# and /tmp; every process of the host descends from it, so they share that mount namespace.
on_host() {
  local i="$1"
  shift
  ip netns exec "$(ns "$i")" unshare --mount --propagation private -- \
    env -i PATH="$PATH" HOME=/root CARGO_TARGET_DIR="$(dirname "$bin")" QUADGAIN_NO_BUILD=1 \
    ${RUST_LOG:+RUST_LOG="$RUST_LOG"} \
    sh -c 'mount -t tmpfs tmpfs /dev/shm && mount -t tmpfs tmpfs /tmp && exec "$@"' sh "$@"
}

envs_args=()
[ -n "$envs" ] && envs_args=(--envs-per-actor "$envs")
eval_args=()
[ "$no_eval" = 1 ] && eval_args=(--no-eval)
mkdir -p "$run_dir"
echo "$prog: $hosts hosts ($tag-0..$((hosts - 1))), $total actor(s) on $n_actor_hosts actor host(s); bridges: $security_note" >&2
echo "$prog: run $run_id in $run_dir" >&2

tls_for 0
on_host 0 "$here/run-local.sh" --config "$config" --run-dir "$run_dir" --run-id "$run_id" \
  --actors 0 --remote-actors "$total" --bridge-listen "tcp/0.0.0.0:$port" "${sec[@]}" \
  "${envs_args[@]}" "${eval_args[@]}" "${pass[@]}" &
learner_pid=$!
host_pids+=("$learner_pid")

next_id=0
for ((i = 1; i < hosts; i++)); do
  if [ -n "$per_host" ]; then
    k="$per_host"
  else
    # Spread evenly, the first hosts taking one more.
    k=$((total / n_actor_hosts + (i <= total % n_actor_hosts ? 1 : 0)))
  fi
  tls_for "$i"
  mkdir -p "$run_dir/logs/host-$i"
  echo "$prog: host $i (10.214.$i.2): actors $next_id..$((next_id + k - 1))" >&2
  on_host "$i" "$here/run-actors.sh" --run-id "$run_id" --connect "tcp/10.214.$i.1:$port" \
    --actors "$k" --first-actor-id "$next_id" "${sec[@]}" "${envs_args[@]}" \
    --log-dir "$run_dir/logs/host-$i" &
  host_pids+=($!)
  next_id=$((next_id + k))
done

set +e
wait "$learner_pid"
status=$?
set -e
# The actors end on the learner's shutdown order (their host's bridge passes it on).
failed_hosts=0
for ((i = 1; i < hosts; i++)); do
  p="${host_pids[$i]}"
  wait_gone 150 0.2 "$p"
  set +e
  kill -0 "$p" 2>/dev/null && { echo "$prog: host $i's actors did not exit within 30 s of the learner" >&2; kill -TERM "$p"; }
  wait "$p"
  st=$?
  set -e
  if [ "$st" != 0 ]; then
    failed_hosts=$((failed_hosts + 1))
    echo "$prog: host $i's actors exited with status $st (logs in $run_dir/logs/host-$i)" >&2
  fi
done
if [ "$no_eval" = 1 ]; then
  echo "$prog: training only (--no-eval): no evaluation table" >&2
fi
if [ "$status" = 0 ] && [ "$failed_hosts" != 0 ]; then status=1; fi
echo "$prog: learner host exited with status $status; run directory $run_dir" >&2
exit "$status"
