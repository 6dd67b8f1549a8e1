//! A batch of [`QuadEnv`]s stepped together with automatic reset, like Stable-Baselines3's VecEnv.

use crate::env::{EpisodeSetup, Outcome, QuadEnv};
use crate::params::QuadParams;
use crate::task::Task;
use quadgain_protocol::{ACT_DIM, OBS_DIM};

/// Per-step outputs of a [`VecEnv`], preallocated by [`VecStep::new`] and overwritten in
/// place by [`VecEnv::step`]. Per-env slices of `obs`/`terminal_obs` are `OBS_DIM` long.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VecStep {
    /// Observation to act on next, `n_envs·6`: for an env whose episode just ended, the first
    /// observation of its new episode (auto-reset).
    pub obs: Vec<f64>,
    /// Observation right after this step, before any auto-reset, `n_envs·6`: the final
    /// observation of an env that terminated or was truncated (the state to bootstrap a
    /// truncation from), otherwise equal to its slice of `obs`.
    pub terminal_obs: Vec<f64>,
    /// Reward of this step.
    pub reward: Vec<f64>,
    /// The episode terminated on this step (and the env was reset).
    pub terminated: Vec<bool>,
    /// The episode hit its task's time limit on this step (and the env was reset); always
    /// false on the paper's tasks (SPEC 1.4 endings are all terminations).
    pub truncated: Vec<bool>,
    /// How the episode ended, `Outcome::None` if it goes on.
    pub outcome: Vec<Outcome>,
    /// Sum of the finished episode's rewards (this step's included); 0 if none finished.
    pub episode_return: Vec<f64>,
    /// Steps of the finished episode; 0 if none finished.
    pub episode_len: Vec<u32>,
}

impl VecStep {
    /// Buffers for `n_envs` environments.
    pub fn new(n_envs: usize) -> Self {
        VecStep {
            obs: vec![0.0; n_envs * OBS_DIM],
            terminal_obs: vec![0.0; n_envs * OBS_DIM],
            reward: vec![0.0; n_envs],
            terminated: vec![false; n_envs],
            truncated: vec![false; n_envs],
            outcome: vec![Outcome::None; n_envs],
            episode_return: vec![0.0; n_envs],
            episode_len: vec![0; n_envs],
        }
    }

    /// Number of environments these buffers are sized for.
    pub fn n_envs(&self) -> usize {
        self.reward.len()
    }
}

/// `n_envs` copies of one task on one plant, stepped in lock-step.
///
/// Seeds: [`VecEnv::reset`] with `seed` gives env `i` seed `seed + i`; its `k`-th auto-reset
/// after that uses `seed + i + k·n_envs` (wrapping), so no two episodes share a seed.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct VecEnv {
    envs: Vec<QuadEnv>,
    episode_return: Vec<f64>,
    episode_len: Vec<u32>,
    next_seed: Vec<u64>,
}

impl VecEnv {
    /// `n_envs` environments, reset with seed 0.
    pub fn new(n_envs: usize, params: QuadParams, task: Task) -> Self {
        Self::with_setup(n_envs, params, task, EpisodeSetup::default())
    }

    /// `n_envs` environments with an episode setup (task family, reward), reset with seed 0.
    pub fn with_setup(n_envs: usize, params: QuadParams, task: Task, setup: EpisodeSetup) -> Self {
        let mut v = VecEnv {
            envs: (0..n_envs)
                .map(|_| QuadEnv::with_setup(params, task, setup))
                .collect(),
            episode_return: vec![0.0; n_envs],
            episode_len: vec![0; n_envs],
            next_seed: vec![0; n_envs],
        };
        let mut scratch = vec![0.0; n_envs * OBS_DIM];
        v.reset(0, &mut scratch);
        v
    }

    /// Number of environments.
    pub fn n_envs(&self) -> usize {
        self.envs.len()
    }

    /// The environments, read-only.
    pub fn envs(&self) -> &[QuadEnv] {
        &self.envs
    }

    /// Reset every env (env `i` with `seed + i`) and write the first observations.
    ///
    /// # Panics
    /// If `obs_out.len() != n_envs·6`.
    pub fn reset(&mut self, seed: u64, obs_out: &mut [f64]) {
        self.reset_with(|i| seed.wrapping_add(i as u64), obs_out, "VecEnv::reset");
    }

    /// Reset seed of each env's next episode (env `i`'s sequence is `s_i, s_i + n, …`).
    pub fn next_seeds(&self) -> &[u64] {
        &self.next_seed
    }

    /// Reset env `i` with `seeds[i]` (continuing its sequence from there) and write the first
    /// observations.
    ///
    /// # Panics
    /// If `seeds.len() != n_envs` or `obs_out.len() != n_envs·6`.
    pub fn reset_each(&mut self, seeds: &[u64], obs_out: &mut [f64]) {
        assert_eq!(
            seeds.len(),
            self.envs.len(),
            "VecEnv::reset_each: one seed per env"
        );
        self.reset_with(|i| seeds[i], obs_out, "VecEnv::reset_each");
    }

    /// Reset env `i` with `seed_of(i)`, its sequence going on from there in steps of `n_envs`.
    fn reset_with(&mut self, seed_of: impl Fn(usize) -> u64, obs_out: &mut [f64], who: &str) {
        let n = self.envs.len();
        assert_eq!(
            obs_out.len(),
            n * OBS_DIM,
            "{who}: obs_out must be n_envs·6 long"
        );
        for (i, (env, out)) in self
            .envs
            .iter_mut()
            .zip(obs_out.chunks_exact_mut(OBS_DIM))
            .enumerate()
        {
            let s = seed_of(i);
            out.copy_from_slice(&env.reset(s));
            self.next_seed[i] = s.wrapping_add(n as u64);
            self.episode_return[i] = 0.0;
            self.episode_len[i] = 0;
        }
    }

    /// Step every env with its slice of `actions` (`n_envs·6`, any reals: clipped to
    /// `[-1, 1]` inside), writing into `out`; terminated envs are reset at once. Allocates
    /// nothing.
    ///
    /// # Panics
    /// If `actions` is not `n_envs·6` long or `out` was made for another `n_envs`.
    pub fn step(&mut self, actions: &[f64], out: &mut VecStep) {
        let n = self.envs.len();
        assert_eq!(
            actions.len(),
            n * ACT_DIM,
            "VecEnv::step: actions must be n_envs·6 long"
        );
        assert_eq!(
            out.n_envs(),
            n,
            "VecEnv::step: VecStep made for another n_envs"
        );
        for (i, (env, action)) in self
            .envs
            .iter_mut()
            .zip(actions.chunks_exact(ACT_DIM))
            .enumerate()
        {
            let mut a = [0.0; ACT_DIM];
            a.copy_from_slice(action);
            let r = env.step(&a);
            self.episode_return[i] += r.reward;
            self.episode_len[i] += 1;
            let slot = i * OBS_DIM..(i + 1) * OBS_DIM;
            out.terminal_obs[slot.clone()].copy_from_slice(&r.observation);
            out.reward[i] = r.reward;
            out.terminated[i] = r.terminated;
            out.truncated[i] = r.truncated;
            out.outcome[i] = r.outcome;
            if r.terminated || r.truncated {
                out.episode_return[i] = self.episode_return[i];
                out.episode_len[i] = self.episode_len[i];
                self.episode_return[i] = 0.0;
                self.episode_len[i] = 0;
                let seed = self.next_seed[i];
                self.next_seed[i] = seed.wrapping_add(n as u64);
                out.obs[slot].copy_from_slice(&env.reset(seed));
            } else {
                out.episode_return[i] = 0.0;
                out.episode_len[i] = 0;
                out.obs[slot].copy_from_slice(&r.observation);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_single_envs_and_auto_resets() {
        // Env 0 gets actions that deviate at once on a far step; compare with QuadEnv.
        let task = Task::step_to(10.5, 0.5);
        let mut v = VecEnv::new(2, QuadParams::default(), task);
        let mut obs = vec![0.0; 12];
        v.reset(5, &mut obs);
        assert_eq!(v.envs()[1].seed(), 6);
        let mut single = QuadEnv::new(QuadParams::default(), task);
        let first = single.reset(0);
        assert_eq!(&obs[..6], &first);
        let mut out = VecStep::new(2);
        let actions = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0, -5.0, 1.0, 1.0, 1.0, 1.0];
        v.step(&actions, &mut out);
        let r = single.step(&[0.0; 6]);
        assert!(out.terminated.iter().all(|&t| t));
        assert_eq!(out.outcome, vec![Outcome::Deviation; 2]);
        assert_eq!(&out.terminal_obs[..6], &r.observation);
        assert_eq!(
            &out.obs[..6],
            &first,
            "auto-reset gives the new episode's first obs"
        );
        assert_eq!(out.episode_return, vec![-5.0, -5.0]);
        assert_eq!(out.episode_len, vec![1, 1]);
        assert_eq!(
            v.envs()[0].seed(),
            7,
            "second episode of env 0: 5 + 0 + 1·2"
        );
        assert_eq!(v.envs()[0].time_s(), 0.0);
    }

    #[test]
    fn episode_totals_only_when_done() {
        let mut v = VecEnv::new(3, QuadParams::default(), Task::training());
        let mut out = VecStep::new(3);
        let mut single = QuadEnv::new(QuadParams::default(), Task::training());
        let mut total = 0.0;
        let mut len = 0;
        loop {
            v.step(&[0.0; 18], &mut out);
            let r = single.step(&[0.0; 6]);
            total += r.reward;
            len += 1;
            assert_eq!(out.reward, vec![r.reward; 3]);
            if r.terminated {
                assert_eq!(out.episode_return, vec![total; 3]);
                assert_eq!(out.episode_len, vec![len; 3]);
                break;
            }
            assert_eq!(out.episode_return, vec![0.0; 3]);
            assert_eq!(out.episode_len, vec![0; 3]);
            assert_eq!(out.obs, out.terminal_obs);
        }
        assert_eq!(
            len, 151,
            "baseline succeeds on the training task at step 151 (golden)"
        );
        assert!(out.truncated.iter().all(|&t| !t));
    }

    #[test]
    fn truncation_resets_and_keeps_the_final_observation() {
        use crate::env::{RewardMode, TaskFamily};
        let setup = EpisodeSetup {
            family: TaskFamily::Mix,
            reward: RewardMode::BaselineNormalised,
            ..Default::default()
        };
        let mut v = VecEnv::with_setup(2, QuadParams::default(), Task::training(), setup);
        let mut obs = vec![0.0; 12];
        v.reset(10, &mut obs);
        let limit = (v.envs()[0].task().time_limit_s.unwrap() / 0.01).round() as u32;
        let mut single = QuadEnv::with_setup(QuadParams::default(), Task::training(), setup);
        single.reset(10);
        let mut out = VecStep::new(2);
        for n in 1..=limit {
            v.step(&[0.0; 12], &mut out);
            let r = single.step(&[0.0; 6]);
            assert_eq!(out.truncated[0], n == limit);
            assert!(!out.terminated[0]);
            assert_eq!(&out.terminal_obs[..6], &r.observation);
        }
        assert_eq!(out.episode_len[0], limit);
        assert_eq!(
            v.envs()[0].seed(),
            12,
            "second episode of env 0: 10 + 0 + 1·2"
        );
        assert_eq!(*v.envs()[0].task(), crate::mix::mix_task(12));
        assert_eq!(&out.obs[..6], &single.reset(12));
    }
}
