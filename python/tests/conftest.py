"""Shared helpers of the Python package's tests: where the golden data is, and its tolerance."""

import os
from pathlib import Path

#: Relative and absolute tolerance of golden comparisons (as the Rust golden tests).
REL_TOL = 1e-9
ABS_TOL = 1e-12


def golden_dir() -> Path:
    """``$QUADGAIN_GOLDEN_DIR``, else ``shared/golden`` beside the checkout."""
    env = os.environ.get("QUADGAIN_GOLDEN_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[3] / "shared" / "golden"


def close(expected: float, got: float) -> bool:
    """Within 1e-9 relative or 1e-12 absolute."""
    diff = abs(expected - got)
    return diff <= ABS_TOL or diff <= REL_TOL * abs(expected)
