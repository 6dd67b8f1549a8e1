//! What the PPO benchmarks share: the synthetic rollout they train on (`ppo`, `update_profile`,
//! `floors`) and the update's FLOP count (`ppo`, `floors`).

use quadgain_learner::synthetic::synthetic_rollout as synthetic;
use quadgain_learner::{Ppo, RolloutBuffer};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Multiply-add FLOPs (2·m·n·k per product) per sample of one minibatch step: forward of both
/// nets, and their backward without the input gradient. Element-wise work, tanh and Adam
/// are not counted.
#[allow(dead_code, reason = "update_profile counts no FLOPs")]
pub const FLOPS_PER_SAMPLE: u64 = {
    let fwd_pi = 2 * (64 * 6 + 64 * 64 + 6 * 64);
    let fwd_v = 2 * (64 * 6 + 64 * 64 + 64);
    let bwd_pi = 2 * (6 * 64 + 64 * 6 + 64 * 64 + 64 * 64 + 64 * 6);
    let bwd_v = 2 * (64 + 64 + 64 * 64 + 64 * 64 + 64 * 6);
    (fwd_pi + fwd_v + bwd_pi + bwd_v) as u64
};

/// A rollout of the config's shape: Gaussian observations, actions from the current policy,
/// Gaussian rewards, an episode end every 120 steps; advantages computed.
pub fn synthetic_rollout(ppo: &Ppo) -> RolloutBuffer {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    synthetic(ppo, &mut rng, 120, |_, rng| rng.sample(StandardNormal))
}
