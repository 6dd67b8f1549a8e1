//! The synthetic rollout the PPO benchmarks train on (shared by `ppo` and `update_profile`).

use quadgain_learner::synthetic::synthetic_rollout as synthetic;
use quadgain_learner::{Ppo, RolloutBuffer};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// A rollout of the config's shape: Gaussian observations, actions from the current policy,
/// Gaussian rewards, an episode end every 120 steps; advantages computed.
pub fn synthetic_rollout(ppo: &Ppo) -> RolloutBuffer {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    synthetic(ppo, &mut rng, 120, |_, rng| rng.sample(StandardNormal))
}
