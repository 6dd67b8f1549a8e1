//! What the actor's benches share: the policy they fly, and `deploy/real-mix.toml`'s setting.

use quadgain_actor::rollout::Shaping;
use quadgain_mdp::{EnvConfig, PlantPreset, RewardMode, TaskFamily};
use quadgain_protocol::layout::{LAYOUT, N_PARAMS};

/// Small deterministic weights and log_std 0, as a policy early in training.
pub fn early_policy() -> Vec<f32> {
    let mut params: Vec<f32> = (0..N_PARAMS)
        .map(|i| ((i % 17) as f32 - 8.0) * 0.01)
        .collect();
    params[LAYOUT.log_std.range()].fill(0.0);
    params
}

/// `deploy/real-mix.toml`'s environment and actor shaping: the realistic plant, the "mix"
/// tasks, the baseline-normalised reward, action repeat 5, rewards × 0.03.
#[allow(dead_code)] // not every bench flies real-mix (`rollout` does not)
pub fn real_mix() -> (EnvConfig, Shaping) {
    (
        EnvConfig {
            plant: PlantPreset::Real,
            task: TaskFamily::Mix,
            reward: RewardMode::BaselineNormalised,
            ..EnvConfig::default()
        },
        Shaping {
            action_repeat: 5,
            reward_scale: 0.03,
        },
    )
}
