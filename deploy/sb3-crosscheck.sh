#!/usr/bin/env bash
# Issue 20's cross-check (not CI): Stable-Baselines3 with SPEC 2's settings trained for the full
# 245 760 steps on quadgain.QuadGainEnv and evaluated with quadgain.evaluate, beside SPEC 4's
# figures. Makes its own venv (target/sb3-venv) with SB3, torch and the quadgain package.
#   deploy/sb3-crosscheck.sh [SEED]      (default 0)
set -euo pipefail
cd "$(dirname "$0")/.."
python="${QUADGAIN_PYTHON:-python3}"
venv=target/sb3-venv
[ -x "$venv/bin/python" ] || "$python" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
  "stable-baselines3==2.9.2" "gymnasium>=1.1,<2" "numpy>=1.24" "maturin>=1.5,<2"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --force-reinstall \
  --no-deps ./python
cargo build --release --quiet --bins
exec "$venv/bin/python" deploy/sb3_crosscheck.py "$@"
