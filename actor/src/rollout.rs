//! Collecting trajectory fragments: K environments stepped with a Gaussian policy, written
//! straight into caller-provided step records (a loaned shared-memory sample in the actor).

use quadgain_protocol::message::StepRecord;
use quadgain_protocol::mlp::{ForwardScratch, log_prob, log_std, policy_mean, value};
use quadgain_protocol::seed::sampler_seed;
use quadgain_protocol::{ACT_DIM, OBS_DIM};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use quadgain_mdp::env::{EpisodeSetup, Outcome};
use quadgain_mdp::params::QuadParams;
use quadgain_mdp::task::Task;
use quadgain_mdp::vec_env::{VecEnv, VecStep};

/// SplitMix64 finaliser: spreads nearby integers over the whole 64-bit range.
/// How far an actor's sampler streams got: see [`Rollout::sampler_position`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SamplerPosition {
    /// Environment steps taken, all environments together.
    pub env_steps: u64,
    /// ChaCha8 word position of each environment's sampler.
    pub word_pos: Vec<u128>,
    /// Reset seed of each environment's next episode (its episode-seed sequence); empty when
    /// not known (a position stored before this field existed).
    pub next_episode_seed: Vec<u64>,
}

/// How an actor turns environment steps into the records PPO trains on. The default (one env
/// step per record, rewards as the environment gives them) is the paper's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shaping {
    /// Environment steps per recorded decision (frame skip): the sampled action is held for
    /// this many steps and the record's reward is their sum (SB3's `MaxAndSkip` convention).
    /// Default 1.
    pub action_repeat: u32,
    /// Factor on every reward before it is recorded (the truncation bootstrap `γ·V` is added
    /// after, in the scaled units the value net learns). Episode returns stay unscaled.
    /// Default 1.
    pub reward_scale: f32,
}

impl Default for Shaping {
    fn default() -> Self {
        Self {
            action_repeat: 1,
            reward_scale: 1.0,
        }
    }
}

/// K environments, their samplers and every buffer one step needs; [`Rollout::collect`] writes a
/// whole fragment without allocating.
#[derive(Debug)]
pub struct Rollout {
    envs: VecEnv,
    step_out: VecStep,
    obs: Vec<f64>,
    actions: Vec<f64>,
    rngs: Vec<ChaCha8Rng>,
    scratch: ForwardScratch<f32>,
    env_steps: u64,
    /// Discount of the bootstrap folded into a truncated step's reward.
    gamma: f32,
    shaping: Shaping,
    /// Per env: the current record's decision already ended its episode (action repeat).
    finished: Vec<bool>,
    /// The run seed and actor id the samplers were seeded from (a stored state's identity).
    seed: u64,
    actor_id: u32,
}

/// Version of the [`Rollout::save_state`] encoding.
pub const ROLLOUT_STATE_FORMAT: u32 = 1;
/// Largest encoded state [`Rollout::restore_state`] decodes (64 envs are ~100 kB).
pub const MAX_ROLLOUT_STATE_BYTES: usize = 4 << 20;

/// A rollout's whole state as it is stored: its identity (format, seed, actor id, discount,
/// shaping) and everything a step changes — the environments mid-episode (plant, controller,
/// task, noise and wind processes with their generators, episode counters), the current
/// observations, the samplers' generators and the step count. `R` is the owned or borrowed
/// form of each part, so saving copies nothing and loading owns.
#[derive(serde::Serialize, serde::Deserialize)]
struct StoredRollout<E, S, O, G, F> {
    format: u32,
    seed: u64,
    actor_id: u32,
    gamma: f32,
    action_repeat: u32,
    reward_scale: f32,
    env_steps: u64,
    envs: E,
    step_out: S,
    obs: O,
    rngs: G,
    finished: F,
}

/// Why a stored rollout state was not restored.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    /// The bytes do not decode as a rollout state.
    #[error("the stored actor state does not decode: {0}")]
    Decode(String),
    /// The state is of another format, run or actor, or another number of environments.
    #[error("the stored actor state is for {what} {stored}, this rollout has {here}")]
    Mismatch {
        /// What differs.
        what: &'static str,
        /// The stored value.
        stored: String,
        /// This rollout's value.
        here: String,
    },
}

fn state_config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_ROLLOUT_STATE_BYTES>()
}

impl Rollout {
    /// `n_envs` copies of `task` on `params`, samplers seeded from (`seed`, `actor_id`, env id).
    pub fn new(n_envs: usize, params: QuadParams, task: Task, seed: u64, actor_id: u32) -> Self {
        Self::with_setup(
            n_envs,
            params,
            task,
            EpisodeSetup::default(),
            0.99,
            seed,
            actor_id,
        )
    }

    /// As [`Rollout::new`], with an episode setup (task family, reward). A step that hits its
    /// task's time limit is recorded as `done` (outcome `TIMEOUT`) with the value of its final
    /// observation folded into the reward, `r + gamma·V(s_final)` (Stable-Baselines3's
    /// handling of truncation), so GAE bootstraps it without a new wire field; `gamma` must be
    /// the learner's.
    pub fn with_setup(
        n_envs: usize,
        params: QuadParams,
        task: Task,
        setup: EpisodeSetup,
        gamma: f32,
        seed: u64,
        actor_id: u32,
    ) -> Self {
        let mut envs = VecEnv::with_setup(n_envs, params, task, setup);
        let mut obs = vec![0.0; n_envs * OBS_DIM];
        envs.reset(sampler_seed(seed, actor_id, u32::MAX), &mut obs);
        let rngs = (0..n_envs)
            .map(|e| ChaCha8Rng::seed_from_u64(sampler_seed(seed, actor_id, e as u32)))
            .collect();
        Self {
            step_out: VecStep::new(n_envs),
            actions: vec![0.0; n_envs * ACT_DIM],
            envs,
            obs,
            rngs,
            scratch: ForwardScratch::new(),
            env_steps: 0,
            gamma,
            shaping: Shaping::default(),
            finished: vec![false; n_envs],
            seed,
            actor_id,
        }
    }

    /// Encode this rollout's whole state into `out` (cleared first; its capacity is reused):
    /// [`Rollout::restore_state`] on a rollout of the same seed, actor id and shape continues
    /// exactly as this one would (every float is stored bit for bit).
    pub fn save_state(&self, out: &mut Vec<u8>) -> Result<(), StateError> {
        out.clear();
        let stored = StoredRollout {
            format: ROLLOUT_STATE_FORMAT,
            seed: self.seed,
            actor_id: self.actor_id,
            gamma: self.gamma,
            action_repeat: self.shaping.action_repeat,
            reward_scale: self.shaping.reward_scale,
            env_steps: self.env_steps,
            envs: &self.envs,
            step_out: &self.step_out,
            obs: &self.obs[..],
            rngs: &self.rngs[..],
            finished: &self.finished[..],
        };
        bincode::serde::encode_into_std_write(&stored, out, state_config())
            .map(|_| ())
            .map_err(|e| StateError::Decode(e.to_string()))
    }

    /// Continue from a state [`Rollout::save_state`] stored, if it is of this format, run
    /// seed, actor id, discount, shaping and number of environments; otherwise change nothing
    /// and say what differs.
    pub fn restore_state(&mut self, bytes: &[u8]) -> Result<(), StateError> {
        type Owned = StoredRollout<VecEnv, VecStep, Vec<f64>, Vec<ChaCha8Rng>, Vec<bool>>;
        let (st, used): (Owned, usize) = bincode::serde::decode_from_slice(bytes, state_config())
            .map_err(|e| StateError::Decode(e.to_string()))?;
        if used != bytes.len() {
            return Err(StateError::Decode(format!(
                "{} trailing bytes",
                bytes.len() - used
            )));
        }
        let n = self.rngs.len();
        let checks: [(&'static str, String, String); 7] = [
            (
                "format",
                st.format.to_string(),
                ROLLOUT_STATE_FORMAT.to_string(),
            ),
            ("run seed", st.seed.to_string(), self.seed.to_string()),
            (
                "actor id",
                st.actor_id.to_string(),
                self.actor_id.to_string(),
            ),
            ("gamma", st.gamma.to_string(), self.gamma.to_string()),
            (
                "action repeat",
                st.action_repeat.to_string(),
                self.shaping.action_repeat.to_string(),
            ),
            (
                "reward scale",
                st.reward_scale.to_string(),
                self.shaping.reward_scale.to_string(),
            ),
            (
                "environments",
                format!(
                    "{}/{}/{}/{}",
                    st.rngs.len(),
                    st.envs.n_envs(),
                    st.obs.len() / OBS_DIM,
                    st.finished.len()
                ),
                format!("{n}/{n}/{n}/{n}"),
            ),
        ];
        for (what, stored, here) in checks {
            if stored != here {
                return Err(StateError::Mismatch { what, stored, here });
            }
        }
        if st.obs.len() != n * OBS_DIM || st.step_out.obs.len() != n * OBS_DIM {
            return Err(StateError::Mismatch {
                what: "observation length",
                stored: format!("{}/{}", st.obs.len(), st.step_out.obs.len()),
                here: (n * OBS_DIM).to_string(),
            });
        }
        self.envs = st.envs;
        self.step_out = st.step_out;
        self.obs = st.obs;
        self.rngs = st.rngs;
        self.finished = st.finished;
        self.env_steps = st.env_steps;
        Ok(())
    }

    /// Sets the action repeat and reward scale ([`Shaping`]); the default is the paper's.
    ///
    /// # Panics
    /// If `action_repeat` is 0 (the run config validates it as 1..=100).
    pub fn set_shaping(&mut self, shaping: Shaping) {
        assert!(shaping.action_repeat >= 1, "action_repeat must be >= 1");
        self.shaping = shaping;
    }

    /// Number of environments.
    pub fn n_envs(&self) -> usize {
        self.rngs.len()
    }

    /// Environment steps taken so far, all environments together.
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// Where the sampler streams stand: the step counter and each environment's ChaCha word
    /// position. A restarted actor hands it to [`Rollout::continue_from`] so its noise continues
    /// exactly where the crashed process left off (its environments start new episodes).
    pub fn sampler_position(&self) -> SamplerPosition {
        SamplerPosition {
            env_steps: self.env_steps,
            word_pos: self.rngs.iter().map(|r| r.get_word_pos()).collect(),
            next_episode_seed: self.envs.next_seeds().to_vec(),
        }
    }

    /// Position every sampler at `pos` (taken from a rollout with the same seed, actor id and
    /// number of environments), and start each environment's next episode with the next seed
    /// of its episode-seed sequence (so a restarted actor flies new tasks, not its first ones
    /// again). Returns false, changing nothing, when `pos` has another number of environments.
    pub fn continue_from(&mut self, pos: &SamplerPosition) -> bool {
        let n = self.rngs.len();
        let seeds_fit = pos.next_episode_seed.is_empty() || pos.next_episode_seed.len() == n;
        if pos.word_pos.len() != n || !seeds_fit {
            return false;
        }
        for (r, &w) in self.rngs.iter_mut().zip(&pos.word_pos) {
            r.set_word_pos(w);
        }
        if !pos.next_episode_seed.is_empty() {
            self.envs.reset_each(&pos.next_episode_seed, &mut self.obs);
        }
        self.env_steps = pos.env_steps;
        true
    }

    /// Step every environment `n_steps` times with the policy in `params` (the flat layout of
    /// `quadgain_protocol::layout`; the value net may be absent). Step `t` of env `e` goes to
    /// `records[e * n_steps + t]`; the observation after the last step of env `e` goes to
    /// `bootstrap[e]`.
    ///
    /// # Panics
    /// If `records.len() != n_envs * n_steps` or `bootstrap.len() < n_envs`: the caller sizes
    /// both from the same settings.
    pub fn collect(
        &mut self,
        params: &[f32],
        n_steps: usize,
        records: &mut [StepRecord],
        bootstrap: &mut [[f32; OBS_DIM]],
    ) {
        let k = self.n_envs();
        assert_eq!(
            records.len(),
            k * n_steps,
            "fragment sized for n_envs × n_steps"
        );
        assert!(bootstrap.len() >= k, "one bootstrap observation per env");
        let log_std = log_std(params);
        let mut std = [0.0f32; ACT_DIM];
        for (s, ls) in std.iter_mut().zip(log_std) {
            *s = ls.exp();
        }
        for t in 0..n_steps {
            for e in 0..k {
                let rec = &mut records[e * n_steps + t];
                let mut obs = [0.0f32; OBS_DIM];
                for (o, x) in obs
                    .iter_mut()
                    .zip(&self.obs[e * OBS_DIM..(e + 1) * OBS_DIM])
                {
                    *o = *x as f32;
                }
                let mut mean = [0.0f32; ACT_DIM];
                policy_mean(params, &obs, &mut self.scratch, &mut mean);
                let mut action = [0.0f32; ACT_DIM];
                for i in 0..ACT_DIM {
                    let z: f32 = StandardNormal.sample(&mut self.rngs[e]);
                    action[i] = mean[i] + std[i] * z;
                }
                rec.obs = obs;
                rec.action = action;
                rec.log_prob = log_prob(&action, &mean, log_std);
                for (dst, a) in self.actions[e * ACT_DIM..(e + 1) * ACT_DIM]
                    .iter_mut()
                    .zip(&action)
                {
                    *dst = f64::from(*a);
                }
            }
            self.finished.fill(false);
            for rep in 0..self.shaping.action_repeat {
                self.envs.step(&self.actions, &mut self.step_out);
                for e in 0..k {
                    if self.finished[e] {
                        // This env's episode ended earlier in the repeat: the rest of the
                        // repeat flies its next episode's first steps unrecorded.
                        continue;
                    }
                    let rec = &mut records[e * n_steps + t];
                    let truncated = self.step_out.truncated[e];
                    let done = self.step_out.terminated[e] || truncated;
                    let r = self.step_out.reward[e] as f32 * self.shaping.reward_scale;
                    // rep 0 assigns (bit for bit the unrepeated reward), later reps add.
                    rec.reward = if rep == 0 { r } else { rec.reward + r };
                    if truncated {
                        let mut last = [0.0f32; OBS_DIM];
                        for (o, x) in last
                            .iter_mut()
                            .zip(&self.step_out.terminal_obs[e * OBS_DIM..(e + 1) * OBS_DIM])
                        {
                            *o = *x as f32;
                        }
                        rec.reward += self.gamma * value(params, &last, &mut self.scratch);
                    }
                    rec.done = u8::from(done);
                    // A time-limit truncation goes on the wire as a time-out (ran out of
                    // time); its reward already carries the bootstrap.
                    rec.outcome = if truncated {
                        Outcome::Timeout.code()
                    } else {
                        self.step_out.outcome[e].code()
                    };
                    rec.episode_return = if done {
                        self.step_out.episode_return[e] as f32
                    } else {
                        0.0
                    };
                    rec.episode_len = if done {
                        self.step_out.episode_len[e]
                    } else {
                        0
                    };
                    rec.reserved = [0; 6];
                    self.finished[e] = done;
                }
            }
            self.obs.copy_from_slice(&self.step_out.obs);
        }
        for (e, b) in bootstrap.iter_mut().take(k).enumerate() {
            for (dst, x) in b.iter_mut().zip(&self.obs[e * OBS_DIM..(e + 1) * OBS_DIM]) {
                *dst = *x as f32;
            }
        }
        self.env_steps += (k * n_steps) as u64 * u64::from(self.shaping.action_repeat);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadgain_protocol::layout::N_PARAMS;
    use quadgain_protocol::message::{FragmentExpectation, FragmentHeader, validate_fragment};

    fn params() -> Vec<f32> {
        // Small deterministic weights; log_std 0 (std 1) as at initialisation.
        let mut p: Vec<f32> = (0..N_PARAMS)
            .map(|i| ((i % 17) as f32 - 8.0) * 0.01)
            .collect();
        for ls in &mut p[quadgain_protocol::layout::LAYOUT.log_std.range()] {
            *ls = 0.0;
        }
        p
    }

    #[test]
    fn a_fragment_is_valid_and_reproducible() {
        let p = params();
        let collect = || {
            let mut r = Rollout::new(2, QuadParams::default(), Task::training(), 7, 1);
            let mut recs = vec![StepRecord::default(); 2 * 700];
            let mut boot = [[0.0f32; 6]; 2];
            r.collect(&p, 700, &mut recs, &mut boot);
            (recs, boot, r.env_steps())
        };
        let (recs, boot, steps) = collect();
        assert_eq!(steps, 1400);
        assert_eq!(collect().0, recs, "same seeds, same fragment");
        let mut h = FragmentHeader {
            n_envs: 2,
            n_steps: 700,
            ..FragmentHeader::default()
        };
        h.msg = quadgain_protocol::message::MsgHeader::new(
            quadgain_protocol::message::MAGIC_FRAGMENT,
            5,
            77,
            1,
            0,
            0,
        );
        h.bootstrap_obs[..2].copy_from_slice(&boot);
        let expect = FragmentExpectation {
            run_key: 5,
            session: 77,
            n_steps: 700,
            contract: 0,
        };
        assert_eq!(validate_fragment(&h, &recs, &expect), Ok(()));
        // 700 steps exceed the 600-step time limit: every env ended at least one episode.
        for e in 0..2 {
            let ends = recs[e * 700..(e + 1) * 700]
                .iter()
                .filter(|r| r.done == 1)
                .count();
            assert!(ends >= 1, "env {e} ended no episode in 700 steps");
        }
        // The two envs draw different noise.
        assert_ne!(recs[0].action, recs[700].action);
    }

    #[test]
    fn a_restarted_rollout_starts_the_next_episodes_of_its_sequence() {
        use quadgain_mdp::env::{RewardMode, TaskFamily};
        let setup = EpisodeSetup {
            family: TaskFamily::Mix,
            reward: RewardMode::BaselineNormalised,
            ..Default::default()
        };
        let p = vec![0.0f32; N_PARAMS];
        let mk = || Rollout::with_setup(2, QuadParams::REAL, Task::training(), setup, 0.99, 5, 1);
        let mut first = mk();
        let base = sampler_seed(5, 1, u32::MAX);
        let start = first.sampler_position().next_episode_seed;
        assert_eq!(start, [base.wrapping_add(2), base.wrapping_add(3)]);
        let mut recs = vec![StepRecord::default(); 2 * 3000];
        let mut boot = [[0.0f32; 6]; 2];
        // 30 s per env: mix episodes last at most 18 s, so each env ended at least one.
        first.collect(&p, 3000, &mut recs, &mut boot);
        let pos = first.sampler_position();
        assert!(
            pos.next_episode_seed
                .iter()
                .zip(&start)
                .all(|(a, b)| a != b)
        );
        drop(first); // the actor process dies here
        let mut restarted = mk();
        assert!(restarted.continue_from(&pos));
        let mut twin = VecEnv::with_setup(2, QuadParams::REAL, Task::training(), setup);
        let mut obs = vec![0.0; 12];
        twin.reset_each(&pos.next_episode_seed, &mut obs);
        assert_eq!(restarted.obs, obs, "the next episodes of the sequence");
        assert_eq!(restarted.envs.next_seeds(), twin.next_seeds());
        // A fresh rollout flies its first episodes again (other noise, other observations).
        assert_ne!(mk().obs, obs);
        // A position stored without episode seeds keeps the first episodes, as before.
        let old = SamplerPosition {
            next_episode_seed: Vec::new(),
            ..pos.clone()
        };
        let mut r = mk();
        assert!(r.continue_from(&old));
        assert_eq!(r.obs, mk().obs);
        assert_eq!(r.env_steps(), pos.env_steps);
        // Episode seeds for another number of environments are refused.
        let odd = SamplerPosition {
            next_episode_seed: vec![1],
            ..pos
        };
        assert!(!mk().continue_from(&odd));
    }

    #[test]
    fn a_restarted_sampler_continues_the_uninterrupted_stream_exactly() {
        // All-zero weights and log_std 0: the policy mean is exactly 0 and the std exactly 1,
        // so every recorded action is the raw normal draw, whatever the environment's state.
        let p = vec![0.0f32; N_PARAMS];
        let (k, n) = (3usize, 300usize);
        let fragment = |r: &mut Rollout| {
            let mut recs = vec![StepRecord::default(); k * n];
            let mut boot = [[0.0f32; 6]; 3];
            r.collect(&p, n, &mut recs, &mut boot);
            recs.iter().map(|x| x.action).collect::<Vec<_>>()
        };
        let mut straight = Rollout::new(k, QuadParams::default(), Task::training(), 11, 4);
        let frags: Vec<_> = (0..3).map(|_| fragment(&mut straight)).collect();

        let mut first = Rollout::new(k, QuadParams::default(), Task::training(), 11, 4);
        assert_eq!(fragment(&mut first), frags[0]);
        let pos = first.sampler_position();
        assert_eq!(pos.env_steps, (k * n) as u64);
        drop(first); // the actor process dies here
        let mut restarted = Rollout::new(k, QuadParams::default(), Task::training(), 11, 4);
        assert!(restarted.continue_from(&pos));
        assert_eq!(restarted.env_steps(), (k * n) as u64);
        assert_eq!(
            fragment(&mut restarted),
            frags[1],
            "fragment 2 continues the stream"
        );
        assert_eq!(fragment(&mut restarted), frags[2], "and so does fragment 3");
        // Without the position a restart would replay fragment 1's noise.
        let mut fresh = Rollout::new(k, QuadParams::default(), Task::training(), 11, 4);
        assert_eq!(fragment(&mut fresh), frags[0]);
        // Another environment count is refused.
        let mut other = Rollout::new(2, QuadParams::default(), Task::training(), 11, 4);
        assert!(!other.continue_from(&pos));
    }

    #[test]
    fn a_stored_state_continues_bit_for_bit_mid_episode_on_the_realistic_plant() {
        use quadgain_protocol::env_config::{PlantPreset, RewardMode, TaskFamily};
        let p = params();
        let setup = EpisodeSetup {
            family: TaskFamily::Mix,
            reward: RewardMode::BaselineNormalised,
            ..EpisodeSetup::default()
        };
        let make = || {
            let mut r = Rollout::with_setup(
                2,
                QuadParams::of_preset(PlantPreset::Real),
                Task::training(),
                setup,
                0.99,
                21,
                3,
            );
            r.set_shaping(Shaping {
                action_repeat: 2,
                reward_scale: 0.5,
            });
            r
        };
        // 137 steps: fragments end mid-episode, and mid-repeat of no decision.
        let n = 137;
        let fragment = |r: &mut Rollout| {
            let mut recs = vec![StepRecord::default(); 2 * n];
            let mut boot = [[0.0f32; 6]; 2];
            r.collect(&p, n, &mut recs, &mut boot);
            let bits: Vec<u32> = recs
                .iter()
                .flat_map(|x| {
                    x.obs
                        .iter()
                        .chain(&x.action)
                        .chain([&x.reward, &x.log_prob])
                })
                .map(|v| v.to_bits())
                .chain(boot.iter().flatten().map(|v| v.to_bits()))
                .collect();
            bits
        };
        let mut straight = make();
        let frags: Vec<_> = (0..3).map(|_| fragment(&mut straight)).collect();

        let mut first = make();
        assert_eq!(fragment(&mut first), frags[0]);
        let mut bytes = Vec::new();
        first.save_state(&mut bytes).unwrap();
        drop(first); // the whole run is killed here
        let mut resumed = make();
        resumed.restore_state(&bytes).unwrap();
        assert_eq!(
            resumed.env_steps(),
            (2 * n * 2) as u64,
            "2 envs, 2 steps a decision"
        );
        assert_eq!(
            fragment(&mut resumed),
            frags[1],
            "fragment 2 continues exactly"
        );
        assert_eq!(fragment(&mut resumed), frags[2], "and so does fragment 3");
        // The sampler position alone (a restart without the state) does not.
        let mut by_position = make();
        fragment(&mut by_position);
        let pos = by_position.sampler_position();
        let mut restarted = make();
        assert!(restarted.continue_from(&pos));
        assert_ne!(fragment(&mut restarted), frags[1]);

        // A state of another actor, seed or shape is refused and changes nothing.
        let mut other = Rollout::with_setup(
            2,
            QuadParams::of_preset(PlantPreset::Real),
            Task::training(),
            setup,
            0.99,
            21,
            4,
        );
        let e = other.restore_state(&bytes).unwrap_err();
        assert!(e.to_string().contains("actor id 3"), "{e}");
        assert_eq!(other.env_steps(), 0);
        let mut three = Rollout::new(3, QuadParams::default(), Task::training(), 21, 3);
        assert!(three.restore_state(&bytes).is_err());
        assert!(matches!(
            make().restore_state(&bytes[..bytes.len() - 1]),
            Err(StateError::Decode(_))
        ));
    }

    #[test]
    fn log_probs_match_the_gaussian_with_unit_std() {
        let p = params();
        let mut r = Rollout::new(1, QuadParams::default(), Task::training(), 3, 0);
        let mut recs = vec![StepRecord::default(); 5];
        let mut boot = [[0.0f32; 6]; 1];
        r.collect(&p, 5, &mut recs, &mut boot);
        let mut scratch = ForwardScratch::new();
        for rec in &recs {
            let mut mean = [0.0f32; 6];
            policy_mean(&p, &rec.obs, &mut scratch, &mut mean);
            // log N(a; μ, 1) = −½ Σ (a−μ)² − 3 ln 2π
            let sq: f32 = rec
                .action
                .iter()
                .zip(&mean)
                .map(|(a, m)| (a - m) * (a - m))
                .sum();
            let expected = -0.5 * sq - 3.0 * (2.0 * std::f32::consts::PI).ln();
            assert!(
                (rec.log_prob - expected).abs() < 1e-4,
                "{} vs {expected}",
                rec.log_prob
            );
        }
    }

    #[test]
    fn a_repeated_action_records_the_scaled_sum_of_its_steps() {
        use quadgain_mdp::env::{RewardMode, TaskFamily};
        // All-zero weights: mean 0, std 1, and V ≡ 0, so a truncation folds in nothing.
        let p = vec![0.0f32; N_PARAMS];
        let setup = EpisodeSetup {
            family: TaskFamily::Mix,
            reward: RewardMode::BaselineNormalised,
            ..Default::default()
        };
        let (repeat, scale) = (4u32, 0.5f32);
        let mut r = Rollout::with_setup(1, QuadParams::REAL, Task::training(), setup, 0.99, 8, 0);
        r.set_shaping(Shaping {
            action_repeat: repeat,
            reward_scale: scale,
        });
        let mut twin = VecEnv::with_setup(1, QuadParams::REAL, Task::training(), setup);
        let mut obs = vec![0.0; 6];
        twin.reset(sampler_seed(8, 0, u32::MAX), &mut obs);
        let n = 1000;
        let mut recs = vec![StepRecord::default(); n];
        let mut boot = [[0.0f32; 6]; 1];
        r.collect(&p, n, &mut recs, &mut boot);
        assert_eq!(r.env_steps(), 4000, "env steps count every repeated step");
        let mut out = VecStep::new(1);
        let mut ends = 0;
        for rec in &recs {
            // The record's observation is the twin's, so both fly the same flight.
            for (a, b) in rec.obs.iter().zip(&obs) {
                assert_eq!(*a, *b as f32);
            }
            let a: Vec<f64> = rec.action.iter().map(|&x| f64::from(x)).collect();
            let (mut sum, mut done, mut outcome) = (0.0f32, false, Outcome::None.code());
            for rep in 0..repeat {
                twin.step(&a, &mut out);
                if !done {
                    let x = out.reward[0] as f32 * scale;
                    sum = if rep == 0 { x } else { sum + x };
                    done = out.terminated[0] || out.truncated[0];
                    outcome = if out.truncated[0] {
                        Outcome::Timeout.code()
                    } else {
                        out.outcome[0].code()
                    };
                }
            }
            obs.copy_from_slice(&out.obs);
            assert_eq!(rec.reward, sum);
            assert_eq!(rec.done, u8::from(done));
            if done {
                ends += 1;
                assert_eq!(rec.outcome, outcome);
            }
        }
        assert!(ends >= 1, "4000 steps hold at least one time limit");
    }

    #[test]
    fn a_truncated_step_carries_its_bootstrap() {
        use quadgain_mdp::env::{RewardMode, TaskFamily};
        let p = params();
        let setup = EpisodeSetup {
            family: TaskFamily::Mix,
            reward: RewardMode::BaselineNormalised,
            ..Default::default()
        };
        let gamma = 0.9f32;
        let mut r = Rollout::with_setup(
            1,
            QuadParams::default(),
            Task::training(),
            setup,
            gamma,
            4,
            0,
        );
        // Replay the same episodes alongside in a VecEnv to know the unfolded rewards.
        let mut twin = VecEnv::with_setup(1, QuadParams::default(), Task::training(), setup);
        let mut obs = vec![0.0; 6];
        twin.reset(sampler_seed(4, 0, u32::MAX), &mut obs);
        let n = 4000;
        let mut recs = vec![StepRecord::default(); n];
        let mut boot = [[0.0f32; 6]; 1];
        r.collect(&p, n, &mut recs, &mut boot);
        let mut out = VecStep::new(1);
        let mut scratch = ForwardScratch::new();
        let mut truncations = 0;
        for rec in &recs {
            let a: Vec<f64> = rec.action.iter().map(|&x| f64::from(x)).collect();
            twin.step(&a, &mut out);
            if out.truncated[0] {
                truncations += 1;
                let mut last = [0.0f32; 6];
                for (o, x) in last.iter_mut().zip(&out.terminal_obs) {
                    *o = *x as f32;
                }
                let expected = out.reward[0] as f32 + gamma * value(&p, &last, &mut scratch);
                assert_eq!(rec.reward, expected);
                assert_eq!((rec.done, rec.outcome), (1, Outcome::Timeout.code()));
            } else {
                assert_eq!(rec.reward, out.reward[0] as f32);
                assert_eq!(rec.done, u8::from(out.terminated[0]));
            }
        }
        assert!(truncations >= 1, "4000 steps hold at least one time limit");
    }
}
