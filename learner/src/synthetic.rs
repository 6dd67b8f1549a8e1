//! A synthetic rollout for tests and benchmarks: Gaussian observations, actions sampled from
//! the current policy, values from the current value net, advantages computed.

use crate::{Ppo, RolloutBuffer};
use quadgain_protocol::layout::LAYOUT;
use quadgain_protocol::mlp::{ForwardScratch, log_prob, policy_mean, value};
use rand::Rng;
use rand_distr::StandardNormal;

/// A rollout of `ppo`'s configured shape. Per step it draws the observation (6 normals), the
/// action (6 normals around the policy mean), then asks `reward(action, rng)`; an episode ends
/// every `episode_len` steps. Bootstrap values stay 0.
pub fn synthetic_rollout<R: Rng>(
    ppo: &Ppo,
    rng: &mut R,
    episode_len: usize,
    mut reward: impl FnMut(&[f32; 6], &mut R) -> f32,
) -> RolloutBuffer {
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
            let r = reward(&a, rng);
            let v = value(p, &o, &mut s);
            let done = t % episode_len == episode_len - 1;
            b.store(env, t, &o, &a, log_prob(&a, &m, ls), v, r, done);
        }
    }
    b.compute_returns_and_advantages(c.gamma, c.gae_lambda);
    b
}
