//! `PpoConfig`: every PPO hyperparameter of SPEC section 2, with validation.

use serde::{Deserialize, Serialize};

use crate::lr_schedule::LrSchedule;
use quadgain_protocol::action_map::{GainRanges, action_of_gains};

/// PPO hyperparameters. Defaults are the paper's settings (SPEC 2) and, where the paper is
/// silent, Stable-Baselines3's defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Environment steps to train for; rounded up to whole updates. Default 240 000.
    pub total_timesteps: u64,
    /// Parallel environments. Default 3.
    pub n_envs: usize,
    /// Steps per environment per update (rollout length). Default 2048.
    pub n_steps: usize,
    /// Minibatch size. Default 64.
    pub batch_size: usize,
    /// Passes over the rollout per update. Default 10.
    pub n_epochs: usize,
    /// Discount factor γ. Default 0.99.
    pub gamma: f64,
    /// GAE λ. Default 0.95.
    pub gae_lambda: f64,
    /// PPO clip range ε (ratio clipped to `[1 − ε, 1 + ε]`). Default 0.2.
    pub clip_range: f64,
    /// Entropy coefficient. Default 0.0.
    pub ent_coef: f64,
    /// Value-loss coefficient. Default 0.5.
    pub vf_coef: f64,
    /// Global gradient-norm clip. Default 0.5.
    pub max_grad_norm: f64,
    /// Adam learning rate (the start value of `lr_schedule`). Default 3·10⁻⁴.
    pub learning_rate: f64,
    /// How the learning rate moves over the run: `constant` (the paper's) or `linear`
    /// (SB3's linear decay to 0 over `n_updates`). Default `constant`.
    pub lr_schedule: LrSchedule,
    /// Adam β₁. Default 0.9.
    pub adam_beta1: f64,
    /// Adam β₂. Default 0.999.
    pub adam_beta2: f64,
    /// Adam ε. Default 1e-5 (SB3's, not torch's 1e-8).
    pub adam_eps: f64,
    /// Normalise advantages per minibatch (mean 0, ddof-1 std + 1e-8). Default true.
    pub normalize_advantage: bool,
    /// Initial value of every log-std entry. Default 0.0.
    pub log_std_init: f64,
    /// **Warm start** (not the paper's): the six gains `[Kpx, KpVx, Kpθ, Kpω, Kpy, KpVy]` the
    /// initial policy's mean should choose. The policy head's bias is set to their action
    /// (`a = 2·(gain − lo)/(hi − lo) − 1`, SPEC 1.3), so with the head's 0.01-gain weights the
    /// untrained policy flies close to these static gains. Each must lie in its SPEC 1.3
    /// range. Default none (zero bias: the baseline's action, as in the paper).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warm_start_gains: Option<[f64; 6]>,
    /// **Actor side.** Environment steps per recorded decision (frame skip): the actors hold
    /// each sampled action this many steps and record the sum of their rewards. `n_steps`,
    /// `total_timesteps` and `gamma` then count decisions, not environment steps. Default 1
    /// (the paper's: a decision every step).
    pub action_repeat: u32,
    /// **Actor side.** Factor on every reward before it is recorded (episode returns in the
    /// logs stay unscaled). Default 1.
    pub reward_scale: f64,
    /// Seed of parameter init, minibatch permutations and (in-process) action sampling.
    /// Default 0.
    pub seed: u64,
    /// Updates per monitoring window of the outcome counters (SPEC 2: 2 = 12 288 steps).
    /// Default 2.
    pub monitor_window_updates: usize,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            total_timesteps: 240_000,
            n_envs: 3,
            n_steps: 2048,
            batch_size: 64,
            n_epochs: 10,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_range: 0.2,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            learning_rate: 3e-4,
            lr_schedule: LrSchedule::Constant,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-5,
            normalize_advantage: true,
            log_std_init: 0.0,
            warm_start_gains: None,
            action_repeat: 1,
            reward_scale: 1.0,
            seed: 0,
            monitor_window_updates: 2,
        }
    }
}

/// A hyperparameter outside its allowed range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid PPO config: {field} = {value}; allowed: {allowed}")]
pub struct ConfigError {
    /// The field's name as in [`PpoConfig`].
    pub field: &'static str,
    /// The offending value, printed.
    pub value: String,
    /// The allowed range in words.
    pub allowed: &'static str,
}

fn check(
    ok: bool,
    field: &'static str,
    value: impl ToString,
    allowed: &'static str,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError {
            field,
            value: value.to_string(),
            allowed,
        })
    }
}

impl PpoConfig {
    /// Samples per update, `n_envs · n_steps`.
    pub fn rollout_size(&self) -> usize {
        self.n_envs * self.n_steps
    }

    /// Number of updates: training stops once the step count reaches `total_timesteps`,
    /// checked after each rollout (SB3), i.e. `ceil(total / rollout_size)`.
    pub fn n_updates(&self) -> u64 {
        self.total_timesteps.div_ceil(self.rollout_size() as u64)
    }

    /// The policy head's initial bias: the action of `warm_start_gains` (zero without).
    pub fn initial_action(&self) -> [f64; 6] {
        let Some(g) = self.warm_start_gains else {
            return [0.0; 6];
        };
        action_of_gains(&g, &GainRanges::SPEC)
    }

    /// Checks every field; the error names the first bad field and its allowed range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let finite_in = |x: f64, lo: f64, hi: f64| x.is_finite() && x >= lo && x <= hi;
        check(
            (1..=i64::MAX as u64).contains(&self.total_timesteps),
            "total_timesteps",
            self.total_timesteps,
            "1..=9223372036854775807 (TOML's integer range: the run's config.toml must hold it)",
        )?;
        check(
            (1..=1024).contains(&self.n_envs),
            "n_envs",
            self.n_envs,
            "1..=1024",
        )?;
        check(
            (1..=1 << 20).contains(&self.n_steps),
            "n_steps",
            self.n_steps,
            "1..=1048576",
        )?;
        check(
            self.rollout_size() <= 1 << 24,
            "n_steps",
            self.n_steps,
            "n_envs · n_steps <= 16777216",
        )?;
        check(
            self.batch_size >= 2 && self.batch_size <= self.rollout_size(),
            "batch_size",
            self.batch_size,
            "2..=n_envs·n_steps",
        )?;
        check(
            (1..=1000).contains(&self.n_epochs),
            "n_epochs",
            self.n_epochs,
            "1..=1000",
        )?;
        check(
            finite_in(self.gamma, 0.0, 1.0),
            "gamma",
            self.gamma,
            "[0, 1]",
        )?;
        check(
            finite_in(self.gae_lambda, 0.0, 1.0),
            "gae_lambda",
            self.gae_lambda,
            "[0, 1]",
        )?;
        check(
            self.clip_range.is_finite() && self.clip_range > 0.0 && self.clip_range < 1.0,
            "clip_range",
            self.clip_range,
            "(0, 1)",
        )?;
        check(
            finite_in(self.ent_coef, 0.0, 1.0),
            "ent_coef",
            self.ent_coef,
            "[0, 1]",
        )?;
        check(
            finite_in(self.vf_coef, 0.0, 100.0),
            "vf_coef",
            self.vf_coef,
            "[0, 100]",
        )?;
        check(
            self.max_grad_norm.is_finite() && self.max_grad_norm > 0.0,
            "max_grad_norm",
            self.max_grad_norm,
            "> 0, finite",
        )?;
        check(
            self.learning_rate.is_finite() && self.learning_rate > 0.0 && self.learning_rate < 1.0,
            "learning_rate",
            self.learning_rate,
            "(0, 1)",
        )?;
        check(
            self.adam_beta1.is_finite() && self.adam_beta1 >= 0.0 && self.adam_beta1 < 1.0,
            "adam_beta1",
            self.adam_beta1,
            "[0, 1)",
        )?;
        check(
            self.adam_beta2.is_finite() && self.adam_beta2 >= 0.0 && self.adam_beta2 < 1.0,
            "adam_beta2",
            self.adam_beta2,
            "[0, 1)",
        )?;
        check(
            self.adam_eps.is_finite() && self.adam_eps > 0.0 && self.adam_eps <= 1.0,
            "adam_eps",
            self.adam_eps,
            "(0, 1]",
        )?;
        check(
            finite_in(self.log_std_init, -20.0, 2.0),
            "log_std_init",
            self.log_std_init,
            "[-20, 2]",
        )?;
        if let Some(g) = self.warm_start_gains {
            check(
                GainRanges::SPEC
                    .to_array()
                    .iter()
                    .zip(g)
                    .all(|(r, v)| r.contains(v)),
                "warm_start_gains",
                format!("{g:?}"),
                "six gains, each in its SPEC 1.3 range: Kpx 0.5..=2, KpVx -0.5..=-0.1, \
                 Kpθ 5..=10, Kpω 10..=16, Kpy 0.5..=3, KpVy 5..=15",
            )?;
        }
        check(
            (1..=100).contains(&self.action_repeat),
            "action_repeat",
            self.action_repeat,
            "1..=100",
        )?;
        check(
            self.reward_scale.is_finite() && self.reward_scale > 0.0 && self.reward_scale <= 1000.0,
            "reward_scale",
            self.reward_scale,
            "(0, 1000]",
        )?;
        check(
            self.monitor_window_updates >= 1,
            "monitor_window_updates",
            self.monitor_window_updates,
            ">= 1",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_spec_and_valid() {
        let c = PpoConfig::default();
        c.validate().expect("defaults must validate");
        assert_eq!(c.rollout_size(), 6144);
        // 240 000 / 6144 = 39.06 → 40 updates, 245 760 steps (SPEC 2).
        assert_eq!(c.n_updates(), 40);
        assert_eq!(c.n_updates() * c.rollout_size() as u64, 245_760);
    }

    #[test]
    fn errors_name_the_field_and_range() {
        type Case = (fn(&mut PpoConfig), &'static str);
        let cases: [Case; 11] = [
            (|c| c.gamma = 1.5, "gamma"),
            (|c| c.clip_range = 0.0, "clip_range"),
            (|c| c.batch_size = 1, "batch_size"),
            (|c| c.learning_rate = f64::NAN, "learning_rate"),
            (|c| c.n_envs = 0, "n_envs"),
            (|c| c.adam_eps = -1.0, "adam_eps"),
            (|c| c.action_repeat = 0, "action_repeat"),
            (|c| c.reward_scale = 0.0, "reward_scale"),
            (|c| c.reward_scale = f64::INFINITY, "reward_scale"),
            (
                |c| c.warm_start_gains = Some([2.5, -0.3, 7.5, 13.0, 1.75, 10.0]),
                "warm_start_gains",
            ),
            (
                |c| c.warm_start_gains = Some([1.25, -0.3, 7.5, 13.0, 1.75, f64::NAN]),
                "warm_start_gains",
            ),
        ];
        for (mutate, field) in cases {
            let mut c = PpoConfig::default();
            mutate(&mut c);
            let e = c.validate().expect_err("must be rejected");
            assert_eq!(e.field, field);
            let msg = e.to_string();
            assert!(msg.contains(field) && msg.contains("allowed"), "{msg}");
        }
    }

    #[test]
    fn json_roundtrip_and_unknown_fields_rejected() {
        let c = PpoConfig {
            seed: 7,
            ..PpoConfig::default()
        };
        let s = serde_json::to_string(&c).expect("serialisable");
        assert_eq!(serde_json::from_str::<PpoConfig>(&s).expect("parses"), c);
        assert!(serde_json::from_str::<PpoConfig>(r#"{"gamma_typo": 1}"#).is_err());
        let partial: PpoConfig = serde_json::from_str(r#"{"seed": 3}"#).expect("defaults fill in");
        assert_eq!(partial.n_steps, 2048);
    }

    #[test]
    fn total_timesteps_beyond_tomls_integers_is_refused_by_name() {
        let too_many = PpoConfig {
            total_timesteps: 1 << 63,
            ..PpoConfig::default()
        };
        let e = too_many.validate().unwrap_err();
        assert_eq!(e.field, "total_timesteps");
        assert!(e.allowed.contains("9223372036854775807"), "{}", e.allowed);
        let most = PpoConfig {
            total_timesteps: i64::MAX as u64,
            ..PpoConfig::default()
        };
        assert!(most.validate().is_ok());
    }

    #[test]
    fn the_warm_start_action_inverts_the_gain_map() {
        assert_eq!(PpoConfig::default().initial_action(), [0.0; 6]);
        let baseline = PpoConfig {
            warm_start_gains: Some([1.25, -0.3, 7.5, 13.0, 1.75, 10.0]),
            ..PpoConfig::default()
        };
        for a in baseline.initial_action() {
            assert!(a.abs() < 1e-12, "the baseline gains are the action 0: {a}");
        }
        let corner = PpoConfig {
            warm_start_gains: Some([2.0, -0.5, 10.0, 10.0, 3.0, 15.0]),
            ..PpoConfig::default()
        };
        let a = corner.initial_action();
        let want = [1.0, -1.0, 1.0, -1.0, 1.0, 1.0];
        for (got, want) in a.iter().zip(want) {
            assert!((got - want).abs() < 1e-12, "{a:?}");
        }
        // Round trip through the contract's map.
        let g = quadgain_protocol::action_map::gains_of_action(&a, &GainRanges::SPEC);
        for (got, want) in g.iter().zip([2.0, -0.5, 10.0, 10.0, 3.0, 15.0]) {
            assert!((got - want).abs() < 1e-12, "{g:?}");
        }
    }
}
