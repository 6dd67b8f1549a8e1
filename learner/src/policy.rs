//! The policy as the environment sees it: Gaussian sampling for rollouts, the deterministic controller for evaluation.

use quadgain_actor::{Controller, Gains};
use quadgain_protocol::mlp::{
    ForwardScratch, deterministic_action, log_prob, log_std, policy_mean, value,
};
use quadgain_protocol::{ACT_DIM, OBS_DIM};
use rand::Rng;
use rand_distr::StandardNormal;

/// The evaluation controller: the policy's mean action clipped to `[-1, 1]`, mapped to gains.
#[derive(Debug, Clone)]
pub struct PolicyController {
    params: Vec<f32>,
    scratch: ForwardScratch<f32>,
}

impl PolicyController {
    /// A controller driven by `params` (the flat vector of [`quadgain_protocol::layout`]).
    ///
    /// # Panics
    /// If `params` is shorter than the policy part of the layout.
    pub fn new(params: Vec<f32>) -> Self {
        assert!(
            params.len() >= quadgain_protocol::layout::LAYOUT.policy_range().end,
            "PolicyController: parameter vector too short"
        );
        Self {
            params,
            scratch: ForwardScratch::new(),
        }
    }

    /// The deterministic action (clipped mean) for an observation.
    pub fn action(&mut self, observation: &[f64; OBS_DIM]) -> [f64; ACT_DIM] {
        let obs = observation.map(|x| x as f32);
        let mut a = [0.0f32; ACT_DIM];
        deterministic_action(&self.params, &obs, &mut self.scratch, &mut a);
        a.map(f64::from)
    }
}

impl Controller for PolicyController {
    fn gains(&mut self, observation: &[f64; 6]) -> Gains {
        Gains::from_action(&self.action(observation))
    }
}

/// One sampled step of the stochastic policy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// The action as sampled, unclipped (stored for the log-probability).
    pub action: [f32; ACT_DIM],
    /// `log π(action | obs)`.
    pub log_prob: f32,
    /// `V(obs)` at sampling time.
    pub value: f32,
}

/// Samples `a ~ N(μ(obs), diag(exp(log_std))²)` and evaluates its log-probability and the
/// value of `obs`; allocates nothing.
pub fn sample<R: Rng + ?Sized>(
    params: &[f32],
    obs: &[f32; OBS_DIM],
    scratch: &mut ForwardScratch<f32>,
    rng: &mut R,
) -> Sample {
    let mut mean = [0.0f32; ACT_DIM];
    policy_mean(params, obs, scratch, &mut mean);
    let ls = log_std(params);
    let mut action = [0.0f32; ACT_DIM];
    for i in 0..ACT_DIM {
        let eps: f32 = rng.sample(StandardNormal);
        action[i] = mean[i] + ls[i].exp() * eps;
    }
    Sample {
        action,
        log_prob: log_prob(&action, &mean, ls),
        value: value(params, obs, scratch),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn fresh_policy_is_near_baseline_and_samples_have_unit_spread() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let p = crate::init::init_params(&mut rng, 0.0);
        let mut c = PolicyController::new(p.clone());
        // Head gain 0.01: the mean action is ≈ 0, i.e. the baseline gains.
        let g = c.gains(&[0.3, -0.2, 0.05, 0.0, 1.0, 0.1]).to_array();
        let base = Gains::baseline().to_array();
        for (a, b) in g.iter().zip(base) {
            assert!((a - b).abs() < 0.1 * b.abs().max(1.0), "{g:?} vs {base:?}");
        }
        let mut s = ForwardScratch::new();
        let n = 4000;
        let mut sq = 0.0;
        let mut any_outside = false;
        for _ in 0..n {
            let smp = sample(&p, &[0.0; 6], &mut s, &mut rng);
            sq += smp.action.iter().map(|&x| f64::from(x * x)).sum::<f64>();
            any_outside |= smp.action.iter().any(|x| x.abs() > 1.0);
            let mut m = [0.0; 6];
            policy_mean(&p, &[0.0; 6], &mut s, &mut m);
            assert_eq!(smp.log_prob, log_prob(&smp.action, &m, log_std(&p)));
        }
        let var = sq / (6 * n) as f64;
        assert!((var - 1.0).abs() < 0.05, "sample variance {var}");
        assert!(any_outside, "samples must be stored unclipped");
    }
}
