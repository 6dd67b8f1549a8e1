#!/usr/bin/env bash
# The Python package's tests (issue 20): builds `quadgain` (python/, PyO3 + maturin) into a
# venv of its own under target/, with gymnasium, numpy and pytest from PyPI (no torch), and
# runs python/tests. deploy/test.sh calls it; it needs CPython >= 3.11 with venv and pip.
set -euo pipefail
cd "$(dirname "$0")/.."

python="${QUADGAIN_PYTHON:-python3}"
if ! "$python" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
  echo "error: $python is missing or older than 3.11 (set QUADGAIN_PYTHON)" >&2
  exit 2
fi
venv=target/python-venv
if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
  "maturin>=1.5,<2" "gymnasium>=1.1,<2" "numpy>=1.24" "pytest>=8"
# Built by maturin through cargo, into the workspace's target directory (release profile);
# with the venv's maturin (no isolated build environment to download it into each time; its
# PEP 517 hook runs `maturin` from PATH).
PATH="$PWD/$venv/bin:$PATH" "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --force-reinstall \
  --no-deps --no-build-isolation ./python
exec "$venv/bin/python" -m pytest -q -p no:cacheprovider python/tests
