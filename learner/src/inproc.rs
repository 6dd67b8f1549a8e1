//! In-process training loop (VecEnv + PPO in one thread): a test aid and the reference semantics.
//!
//! SB3's `collect_rollouts` / `train` cycle: each env keeps its episode across rollouts; per
//! step the policy samples `a ~ N(μ, σ²)` (seeded ChaCha8, stream 1; the learner's RNG is
//! stream 0), the **unclipped** sample and its log-prob and the value `V(s)` are stored, the
//! clipped action goes to the env. Time-limit truncations add `γ·V(terminal obs)` to the
//! reward (SPEC's endings are all terminations, so this never fires on the SPEC task). After
//! `n_steps`, `V(next obs)` bootstraps GAE, masked where the last step ended an episode.
//! Training stops once `env_steps ≥ total_timesteps`, checked after each rollout.

use std::time::Instant;

use quadgain_actor::{Outcome, QuadParams, Task, VecEnv, VecStep};
use quadgain_protocol::mlp::{ForwardScratch, clip_action, value};
use quadgain_protocol::{ACT_DIM, OBS_DIM};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::config::{ConfigError, PpoConfig};
use crate::policy::sample;
use crate::ppo::{Ppo, UpdateStats};
use crate::rollout_buffer::RolloutBuffer;
use crate::stats::{EpisodeStats, WindowCounts};

/// What one update of the in-process loop logs.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct UpdateLog {
    /// Updates completed (1-based).
    pub update: u64,
    /// Environment steps so far.
    pub env_steps: u64,
    /// The PPO statistics.
    pub train: UpdateStats,
    /// `rollout/ep_rew_mean` over the last 100 episodes.
    pub ep_rew_mean: Option<f64>,
    /// `rollout/ep_len_mean` over the last 100 episodes.
    pub ep_len_mean: Option<f64>,
    /// The monitoring window's counts, when this update closed one.
    pub window: Option<WindowCounts>,
    /// `time/fps`: environment steps per second since the start.
    pub fps: f64,
    /// Seconds spent collecting this update's rollout.
    pub rollout_s: f64,
    /// Seconds spent in this update's gradient steps.
    pub update_s: f64,
}

/// Environment, learner and buffers of one in-process run.
pub struct InprocTrainer {
    ppo: Ppo,
    env: VecEnv,
    step_out: VecStep,
    buffer: RolloutBuffer,
    stats: EpisodeStats,
    obs: Vec<f64>,
    actions: Vec<f64>,
    sampler: ChaCha8Rng,
    scratch: ForwardScratch<f32>,
    env_steps: u64,
    start: Instant,
    rollout_s: f64,
    update_s: f64,
}

impl InprocTrainer {
    /// SPEC's training task on the SPEC plant.
    pub fn new(config: PpoConfig) -> Result<Self, ConfigError> {
        Self::with_env(config, QuadParams::default(), Task::training())
    }

    /// Any plant and task.
    pub fn with_env(
        config: PpoConfig,
        params: QuadParams,
        task: Task,
    ) -> Result<Self, ConfigError> {
        let ppo = Ppo::new(config)?;
        let c = ppo.config().clone();
        let mut env = VecEnv::new(c.n_envs, params, task);
        let mut obs = vec![0.0; c.n_envs * OBS_DIM];
        env.reset(c.seed, &mut obs);
        let mut sampler = ChaCha8Rng::seed_from_u64(c.seed);
        sampler.set_stream(1);
        Ok(Self {
            step_out: VecStep::new(c.n_envs),
            buffer: RolloutBuffer::new(c.n_envs, c.n_steps),
            stats: EpisodeStats::new(),
            actions: vec![0.0; c.n_envs * ACT_DIM],
            scratch: ForwardScratch::new(),
            env_steps: 0,
            start: Instant::now(),
            rollout_s: 0.0,
            update_s: 0.0,
            ppo,
            env,
            obs,
            sampler,
        })
    }

    /// The learner.
    pub fn ppo(&self) -> &Ppo {
        &self.ppo
    }

    /// Episode statistics so far.
    pub fn stats(&self) -> &EpisodeStats {
        &self.stats
    }

    /// Environment steps taken.
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// Total seconds spent in rollouts and in updates.
    pub fn timings(&self) -> (f64, f64) {
        (self.rollout_s, self.update_s)
    }

    /// `true` once the step budget is used (SB3: checked after each rollout).
    pub fn done(&self) -> bool {
        self.env_steps >= self.ppo.config().total_timesteps
    }

    /// Collects one rollout of `n_steps` per env with the current policy and computes
    /// advantages. Allocates nothing.
    pub fn collect_rollout(&mut self) {
        let t0 = Instant::now();
        let c = self.ppo.config();
        let (n_envs, n_steps, gamma) = (c.n_envs, c.n_steps, c.gamma);
        let params = self.ppo.params();
        for t in 0..n_steps {
            for e in 0..n_envs {
                let o = obs_f32(&self.obs, e);
                let s = sample(params, &o, &mut self.scratch, &mut self.sampler);
                let mut clipped = s.action;
                clip_action(&mut clipped);
                for (dst, &a) in self.actions[e * ACT_DIM..(e + 1) * ACT_DIM]
                    .iter_mut()
                    .zip(&clipped)
                {
                    *dst = f64::from(a);
                }
                // Stash what the buffer needs; reward and done follow after the step.
                self.buffer
                    .store(e, t, &o, &s.action, s.log_prob, s.value, 0.0, false);
            }
            self.env.step(&self.actions, &mut self.step_out);
            for e in 0..n_envs {
                let out = &self.step_out;
                let mut reward = out.reward[e];
                let done = out.terminated[e] || out.truncated[e];
                if out.truncated[e] && !out.terminated[e] {
                    let term = obs_f32(&out.terminal_obs, e);
                    reward += gamma * f64::from(value(params, &term, &mut self.scratch));
                }
                let k = self.buffer.index(e, t);
                self.buffer.rewards[k] = reward as f32;
                self.buffer.dones[k] = done;
                if done {
                    let outcome = if out.truncated[e] && !out.terminated[e] {
                        Outcome::None
                    } else {
                        out.outcome[e]
                    };
                    self.stats
                        .record(outcome, out.episode_return[e], out.episode_len[e]);
                }
            }
            self.obs.copy_from_slice(&self.step_out.obs);
        }
        for e in 0..n_envs {
            let o = obs_f32(&self.obs, e);
            self.buffer.bootstrap_values[e] = value(params, &o, &mut self.scratch);
        }
        self.buffer
            .compute_returns_and_advantages(gamma, self.ppo.config().gae_lambda);
        self.env_steps += (n_envs * n_steps) as u64;
        self.rollout_s += t0.elapsed().as_secs_f64();
    }

    /// One rollout and one PPO update.
    pub fn train_step(&mut self) -> UpdateLog {
        let t0 = Instant::now();
        self.collect_rollout();
        let rollout_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let train = self.ppo.update(&self.buffer);
        let update_s = t1.elapsed().as_secs_f64();
        self.update_s += update_s;
        let update = self.ppo.policy_version();
        let window = update
            .is_multiple_of(self.ppo.config().monitor_window_updates as u64)
            .then(|| self.stats.take_window());
        UpdateLog {
            update,
            env_steps: self.env_steps,
            train,
            ep_rew_mean: self.stats.ep_rew_mean(),
            ep_len_mean: self.stats.ep_len_mean(),
            window,
            fps: self.env_steps as f64 / self.start.elapsed().as_secs_f64(),
            rollout_s,
            update_s,
        }
    }

    /// Trains until the step budget is used, calling `on_update` after each update.
    pub fn run(&mut self, mut on_update: impl FnMut(&UpdateLog)) {
        while !self.done() {
            let log = self.train_step();
            on_update(&log);
        }
    }
}

#[inline]
fn obs_f32(obs: &[f64], env: usize) -> [f32; OBS_DIM] {
    core::array::from_fn(|i| obs[env * OBS_DIM + i] as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::loss::{LossCoefs, LossWorkspace, Minibatch};

    #[test]
    fn stored_log_probs_and_values_match_the_loss_at_unchanged_params() {
        // Right after a rollout the learner's parameters are the behaviour policy's, so the
        // loss must see ratio = 1 and the rollout-time values for every stored sample: this
        // catches storing clipped actions, misaligned obs/actions or a wrong log-prob.
        let config = PpoConfig {
            n_steps: 256,
            ..PpoConfig::default()
        };
        let mut t = InprocTrainer::new(config).expect("valid config");
        t.collect_rollout();
        let b = &t.buffer;
        assert!(
            b.dones.iter().any(|&d| d),
            "some episode should end within 768 steps"
        );
        assert!(
            b.actions.iter().any(|a| a.abs() > 1.0),
            "actions must be stored unclipped"
        );
        let n = 64;
        let mut mb = Minibatch::<f32>::new(n);
        let mut ws = LossWorkspace::<f32>::new(n);
        let coefs = LossCoefs {
            clip_range: 0.2,
            vf_coef: 0.5,
            ent_coef: 0.0,
            normalize_advantage: true,
        };
        let idx: Vec<usize> = (0..b.len()).step_by(b.len() / n).take(n).collect();
        b.gather(&idx, &mut mb);
        let terms = ws.forward(t.ppo.params(), &mb, &coefs);
        for (j, &k) in idx.iter().enumerate() {
            assert!(
                (ws.ratio[j] - 1.0).abs() < 1e-4,
                "sample {k}: ratio {}",
                ws.ratio[j]
            );
            let v = ws.fwd.value.out[(0, j)];
            assert!(
                (v - b.values[k]).abs() < 1e-4,
                "sample {k}: value {v} vs {}",
                b.values[k]
            );
        }
        assert_eq!(terms.clip_fraction, 0.0);
        assert!(terms.approx_kl.abs() < 1e-6);
        assert_eq!(t.env_steps(), 768);
    }
}
