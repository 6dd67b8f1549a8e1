# Flag checking shared by deploy/run-hosts.sh and deploy/run-actors.sh (sourced; the caller
# sets `prog` first). A bad flag exits 2 naming it, as every quadgain binary does.
die() {
  echo "$prog: $*" >&2
  exit 2
}
need_value() { [ $# -ge 2 ] || die "$1 needs a value"; }
is_uint() { [[ "$1" =~ ^[0-9]+$ ]] && [ "${#1}" -le 6 ]; }
