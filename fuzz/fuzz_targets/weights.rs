//! The actor's validation of a received weight broadcast, and use of accepted weights.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // Ok or a named rejection are both fine; only a panic (or an oracle assert) is a crash.
    let _ = quadgain_fuzz_entry::Target::Weights.run(data);
});
