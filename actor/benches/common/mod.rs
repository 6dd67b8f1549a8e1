//! What the actor's benches share: the policy they fly.

use quadgain_protocol::layout::{LAYOUT, N_PARAMS};

/// Small deterministic weights and log_std 0, as a policy early in training.
pub fn early_policy() -> Vec<f32> {
    let mut params: Vec<f32> = (0..N_PARAMS)
        .map(|i| ((i % 17) as f32 - 8.0) * 0.01)
        .collect();
    params[LAYOUT.log_std.range()].fill(0.0);
    params
}
