//! Run-config loading (RunConfig::from_toml).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // Ok or a named rejection are both fine; only a panic (or an oracle assert) is a crash.
    let _ = quadgain_fuzz_entry::Target::RunConfig.run(data);
});
