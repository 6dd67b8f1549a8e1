//! The synthetic rollout the PPO benchmarks train on (shared by `ppo` and `update_profile`).

use quadgain_learner::{Ppo, RolloutBuffer};
use quadgain_protocol::layout::LAYOUT;
use quadgain_protocol::mlp::{ForwardScratch, log_prob, policy_mean, value};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// A rollout of the config's shape: Gaussian observations, actions from the current policy,
/// Gaussian rewards, an episode end every 120 steps; advantages computed.
pub fn synthetic_rollout(ppo: &Ppo) -> RolloutBuffer {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let c = ppo.config();
    let mut b = RolloutBuffer::new(c.n_envs, c.n_steps);
    let mut s = ForwardScratch::new();
    let p = ppo.params();
    let ls = &p[LAYOUT.log_std.range()];
    for env in 0..c.n_envs {
        for t in 0..c.n_steps {
            let o: [f32; 6] = core::array::from_fn(|_| rng.sample(StandardNormal));
            let mut m = [0.0f32; 6];
            policy_mean(p, &o, &mut s, &mut m);
            let a: [f32; 6] =
                core::array::from_fn(|i| m[i] + ls[i].exp() * rng.sample::<f32, _>(StandardNormal));
            let v = value(p, &o, &mut s);
            let r: f32 = rng.sample(StandardNormal);
            b.store(env, t, &o, &a, log_prob(&a, &m, ls), v, r, t % 120 == 119);
        }
    }
    b.compute_returns_and_advantages(c.gamma, c.gae_lambda);
    b
}
