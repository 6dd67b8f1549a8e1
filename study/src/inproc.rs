//! In-process training loop (rollouts + PPO in one thread): a test aid and the reference
//! semantics of the service.
//!
//! SB3's `collect_rollouts` / `train` cycle: each env keeps its episode across rollouts; per
//! step the policy samples `a ~ N(μ, σ²)`, the **unclipped** sample and its log-prob are
//! stored, the clipped action goes to the env; `V(s)` is computed with the same parameters.
//! After `n_steps`, `V(next obs)` bootstraps GAE, masked where the last step ended an episode.
//! Training stops once `env_steps ≥ total_timesteps`, checked after each rollout.
//!
//! Environment `e` is collected exactly as actor `e` of a service run with one environment per
//! actor collects it (the actor crate's [`Rollout`], sampler seeded from (seed, e, 0)), and the
//! fragments go through the same [`assemble`] as in the learner process: so this loop and a
//! sync service run with `n_envs` actors produce bit-identical parameters (a cross-process test
//! checks it).

use std::time::Instant;

use quadgain_actor::rollout::{Rollout, Shaping};
use quadgain_mdp::{QuadParams, Task};
use quadgain_protocol::OBS_DIM;
use quadgain_protocol::message::StepRecord;
use quadgain_protocol::mlp::ForwardScratch;
use serde::Serialize;

use quadgain_learner::assemble::{FragmentRef, assemble};
use quadgain_learner::config::{ConfigError, PpoConfig};
use quadgain_learner::ppo::{Ppo, UpdateStats};
use quadgain_learner::rollout_buffer::RolloutBuffer;
use quadgain_learner::stats::{EpisodeStats, WindowCounts};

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
    /// One single-env rollout per environment, as actor `e` would run it.
    rollouts: Vec<Rollout>,
    records: Vec<Vec<StepRecord>>,
    bootstrap: Vec<[[f32; OBS_DIM]; 1]>,
    buffer: RolloutBuffer,
    stats: EpisodeStats,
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
        Ok(Self::from_ppo(Ppo::new(config)?, params, task))
    }

    /// A run that starts from `ppo` as it stands (e.g. [`Ppo::from_checkpoint`]) with fresh
    /// environments and samplers, seeded from its config as [`InprocTrainer::with_env`] seeds
    /// them; the step count starts at 0.
    pub fn from_ppo(ppo: Ppo, params: QuadParams, task: Task) -> Self {
        let c = ppo.config().clone();
        Self {
            rollouts: (0..c.n_envs)
                .map(|e| {
                    let mut r = Rollout::new(1, params, task, c.seed, e as u32);
                    r.set_shaping(Shaping {
                        action_repeat: c.action_repeat,
                        reward_scale: c.reward_scale as f32,
                    });
                    r
                })
                .collect(),
            records: (0..c.n_envs)
                .map(|_| vec![StepRecord::default(); c.n_steps])
                .collect(),
            bootstrap: vec![[[0.0; OBS_DIM]; 1]; c.n_envs],
            buffer: RolloutBuffer::new(c.n_envs, c.n_steps),
            stats: EpisodeStats::new(),
            scratch: ForwardScratch::new(),
            env_steps: 0,
            start: Instant::now(),
            rollout_s: 0.0,
            update_s: 0.0,
            ppo,
        }
    }

    /// Use `threads` cores (1 or 2) for each PPO update; results are identical either way.
    pub fn set_threads(&mut self, threads: usize) {
        self.ppo.set_threads(threads);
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
        let (n_envs, n_steps) = (c.n_envs, c.n_steps);
        let (gamma, gae_lambda) = (c.gamma, c.gae_lambda);
        let (params, two_core) = self.ppo.params_and_two_core();
        for ((rollout, records), boot) in self
            .rollouts
            .iter_mut()
            .zip(&mut self.records)
            .zip(&mut self.bootstrap)
        {
            rollout.collect(params, n_steps, records, boot);
        }
        let fragments = self
            .records
            .iter()
            .zip(&self.bootstrap)
            .map(|(records, boot)| FragmentRef {
                n_envs: 1,
                records,
                bootstrap: boot,
                // The in-process loop is sync: every sample is the current policy's.
                lagged: false,
            });
        assemble(
            &mut self.buffer,
            fragments,
            params,
            &mut self.scratch,
            &mut self.stats,
            two_core,
        );
        self.buffer
            .compute_returns_and_advantages(gamma, gae_lambda);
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

#[cfg(test)]
mod tests {
    use super::*;
    use quadgain_learner::loss::{LossCoefs, LossWorkspace, Minibatch};

    #[test]
    fn a_trainer_from_a_fresh_learners_checkpoint_trains_like_a_fresh_trainer() {
        let config = PpoConfig {
            n_steps: 256,
            n_epochs: 2,
            ..PpoConfig::default()
        };
        let mut fresh = InprocTrainer::new(config.clone()).expect("valid config");
        let ckpt = Ppo::new(config).expect("valid config").checkpoint(0);
        // Through bincode too, as a checkpoint on disk would be.
        let origin = std::path::Path::new("in-memory");
        let bytes = ckpt.to_bytes(origin).expect("a checkpoint encodes");
        let ckpt = quadgain_protocol::checkpoint::Checkpoint::from_bytes(&bytes, origin)
            .expect("a checkpoint reads back");
        let ppo = Ppo::from_checkpoint(&ckpt).expect("a fresh checkpoint resumes");
        let mut resumed = InprocTrainer::from_ppo(ppo, QuadParams::default(), Task::training());
        for _ in 0..2 {
            fresh.train_step();
            resumed.train_step();
        }
        assert_eq!(fresh.ppo().params(), resumed.ppo().params());
        assert_eq!(fresh.env_steps(), resumed.env_steps());
    }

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
                (ws.ratios()[j] - 1.0).abs() < 1e-4,
                "sample {k}: ratio {}",
                ws.ratios()[j]
            );
            let v = ws.value_of(j);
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
