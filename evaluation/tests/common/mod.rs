//! Helpers shared by the integration tests: where the golden data is and the tolerance.

use std::path::{Path, PathBuf};

/// Relative tolerance of golden comparisons.
pub const REL_TOL: f64 = 1e-9;
/// Absolute tolerance of golden comparisons.
pub const ABS_TOL: f64 = 1e-12;

/// `$QUADGAIN_GOLDEN_DIR`, else `<CARGO_MANIFEST_DIR>/../../shared/golden`.
pub fn golden_dir() -> PathBuf {
    match std::env::var_os("QUADGAIN_GOLDEN_DIR") {
        Some(d) => PathBuf::from(d),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/golden"),
    }
}

/// Within 1e-9 relative or 1e-12 absolute.
pub fn close(expected: f64, got: f64) -> bool {
    let diff = (expected - got).abs();
    diff <= ABS_TOL || diff <= REL_TOL * expected.abs()
}
