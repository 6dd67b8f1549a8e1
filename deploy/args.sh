# Helpers shared by deploy/run-hosts.sh and deploy/run-actors.sh (sourced; the caller sets
# `prog` first): flag checks (a bad flag exits 2 naming it, as every quadgain binary does) and
# a bounded wait for processes to exit.
die() {
  echo "$prog: $*" >&2
  exit 2
}
need_value() { [ $# -ge 2 ] || die "$1 needs a value"; }
is_uint() { [[ "$1" =~ ^[0-9]+$ ]] && [ "${#1}" -le 6 ]; }

# wait_gone TRIES INTERVAL_S PID...: return once none of the PIDs is alive, or after TRIES
# looks INTERVAL_S apart.
wait_gone() {
  local tries="$1" interval="$2" p alive
  shift 2
  for _ in $(seq "$tries"); do
    alive=0
    for p in "$@"; do kill -0 "$p" 2>/dev/null && alive=1; done
    [ "$alive" = 0 ] && return
    sleep "$interval"
  done
}
