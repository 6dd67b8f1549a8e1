#!/usr/bin/env bash
# Issue 20's speed figures (README, "From Python"): steps/s of quadgain.QuadGainEnv and of
# QuadGainVectorEnv beside a pure-Python implementation of the same MDP, in the venv of
# deploy/python-test.sh; with --sb3, in deploy/sb3-crosscheck.sh's venv, also SB3's rollout
# time on each.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=target/python-venv
if [ "${1:-}" = "--sb3" ]; then
  venv=target/sb3-venv
  [ -x "$venv/bin/python" ] || { echo "error: run deploy/sb3-crosscheck.sh first (it makes $venv)" >&2; exit 2; }
fi
[ -x "$venv/bin/python" ] || deploy/python-test.sh >/dev/null
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --force-reinstall --no-deps ./python
exec "$venv/bin/python" deploy/python_speed.py
