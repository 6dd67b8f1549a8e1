//! Trajectory fragments → a PPO rollout buffer: values at rollout time, bootstrap values and
//! episode statistics, and for samples an older policy made the proximal log-probabilities
//! and importance weights of the decoupled PPO objective. The learner process and the
//! in-process loop share this one path.

use quadgain_protocol::message::StepRecord;
use quadgain_protocol::mlp::{ForwardScratch, log_prob, log_std, value};
use quadgain_protocol::mlp_lanes;
use quadgain_protocol::outcome::Outcome;
use quadgain_protocol::{ACT_DIM, OBS_DIM};

use crate::rollout_buffer::RolloutBuffer;
use crate::stats::EpisodeStats;
use crate::two_core::TwoCore;

/// One actor's fragment as received: `n_envs × n_steps` records, environment-major, and the
/// observation after the last step of each environment.
#[derive(Debug, Clone, Copy)]
pub struct FragmentRef<'a> {
    /// Environments in the fragment.
    pub n_envs: usize,
    /// The records, `n_envs × n_steps`.
    pub records: &'a [StepRecord],
    /// Bootstrap observations, at least `n_envs`.
    pub bootstrap: &'a [[f32; OBS_DIM]],
    /// Made by an older policy than the one being trained (async mode's one-version lag):
    /// its samples get the proximal policy's log-probabilities and importance weights.
    pub lagged: bool,
}

/// Episodes that ended in one update, by outcome.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OutcomeCounts {
    /// Episodes that reached the goal.
    pub successes: u32,
    /// Episodes that strayed more than 10 m.
    pub deviations: u32,
    /// Episodes that ran out of time.
    pub timeouts: u32,
}

/// Fill `buffer` from `fragments` in the order given (buffer env `k` is the `k`-th environment
/// over all fragments): observations, unclipped actions, behaviour log-probs, rewards and done
/// flags as recorded; `V(s)` and the bootstrap `V(s_n)` computed with `params` (the policy the
/// samples were made with in sync mode), the rollout's values on both cores with `two_core`.
/// Finished episodes go into `stats`.
///
/// Samples of a [`FragmentRef::lagged`] fragment were drawn from an older behaviour policy μ.
/// For them the decoupled PPO objective (Hilton et al. 2021, "Batch size-invariance for policy
/// optimization") takes the current policy `params` as the proximal policy: the log-prob the
/// update's ratio starts from is `log π_prox(a|s)`, so its clip range is centred on the policy
/// being trained, and the sample's surrogate is weighted by `π_prox(a|s)/μ(a|s)`, so the
/// estimate stays one of the behaviour data. Samples of the current policy keep their
/// recorded log-prob and a weight of exactly 1.
///
/// # Panics
/// If the buffer's shape does not match the fragments (the caller sizes it from them).
pub fn assemble<'a>(
    buffer: &mut RolloutBuffer,
    fragments: impl IntoIterator<Item = FragmentRef<'a>>,
    params: &[f32],
    scratch: &mut ForwardScratch<f32>,
    stats: &mut EpisodeStats,
    two_core: Option<&mut TwoCore>,
) -> OutcomeCounts {
    let n_steps = buffer.n_steps();
    let mut counts = OutcomeCounts::default();
    let mut env = 0;
    for f in fragments {
        assert_eq!(f.records.len(), f.n_envs * n_steps, "fragment shape");
        for e in 0..f.n_envs {
            for t in 0..n_steps {
                let r = &f.records[e * n_steps + t];
                let done = r.done == 1;
                // V(s) is filled in below, for all samples at once.
                buffer.store(env, t, &r.obs, &r.action, r.log_prob, 0.0, r.reward, done);
                if done {
                    let o = Outcome::from_code(r.outcome).unwrap_or_default();
                    match o {
                        Outcome::Success => counts.successes += 1,
                        Outcome::Deviation => counts.deviations += 1,
                        Outcome::Timeout => counts.timeouts += 1,
                        Outcome::None => {}
                    }
                    stats.record(o, f64::from(r.episode_return), r.episode_len);
                }
            }
            buffer.bootstrap_values[env] = value(params, &f.bootstrap[e], scratch);
            buffer.lagged[env] = f.lagged;
            env += 1;
        }
    }
    assert_eq!(
        env,
        buffer.n_envs(),
        "fragments fill every env of the buffer"
    );
    rollout_values(buffer, params, two_core);
    counts
}

/// Samples whose policy means [`rollout_values`] computes at once (a stack buffer of 6 kB).
const MEANS_CHUNK: usize = 16 * mlp_lanes::LANES;

/// `V(s)` of every stored observation, and for the samples of lagged envs the proximal
/// log-prob and weight ([`proximal`]), by the single-observation passes in SIMD lanes
/// ([`mlp_lanes`]: each value the same bits as on its own, however the work is split): with
/// `two_core`, the two halves of the rollout on the two cores (the actors wait in sync mode;
/// the update's own helper thread, see [`crate::two_core`] for why not rayon's pool). Nothing
/// is allocated (the means of a chunk of lagged samples live on the stack).
fn rollout_values(buffer: &mut RolloutBuffer, params: &[f32], two_core: Option<&mut TwoCore>) {
    let n_steps = buffer.n_steps();
    let lagged = &buffer.lagged;
    let samples = Samples {
        first: 0,
        obs: &buffer.obs,
        actions: &buffer.actions,
        log_probs: &mut buffer.log_probs,
        weights: &mut buffer.weights,
        values: &mut buffer.values,
    };
    let log_std = log_std(params);
    let part = |s: Samples<'_>| {
        mlp_lanes::values(params, s.obs, s.values);
        let n = s.values.len();
        let mut means = [0.0f32; MEANS_CHUNK * ACT_DIM];
        // Env by env (each env's samples are contiguous), the lagged ones chunk by chunk.
        let mut i = 0;
        while i < n {
            let env = (s.first + i) / n_steps;
            let end = ((env + 1) * n_steps - s.first).min(n);
            if lagged[env] {
                for start in (i..end).step_by(MEANS_CHUNK) {
                    let c = (end - start).min(MEANS_CHUNK);
                    let means = &mut means[..c * ACT_DIM];
                    mlp_lanes::policy_means(
                        params,
                        &s.obs[start * OBS_DIM..(start + c) * OBS_DIM],
                        means,
                    );
                    let rows = means
                        .chunks_exact(ACT_DIM)
                        .zip(s.actions[start * ACT_DIM..].chunks_exact(ACT_DIM))
                        .zip(s.log_probs[start..start + c].iter_mut())
                        .zip(s.weights[start..start + c].iter_mut());
                    for (((mean, a), lp), w) in rows {
                        proximal(mean, a, log_std, lp, w);
                    }
                }
            }
            i = end;
        }
    };
    match two_core {
        Some(tc) => {
            let half = samples.values.len() / 2;
            let (s0, s1) = samples.split_at(half);
            tc.join(|| part(s0), || part(s1));
        }
        None => part(samples),
    }
}

/// The per-sample columns of a rollout buffer from sample `first` on, for [`rollout_values`].
struct Samples<'a> {
    first: usize,
    obs: &'a [f32],
    actions: &'a [f32],
    log_probs: &'a mut [f32],
    weights: &'a mut [f32],
    values: &'a mut [f32],
}

impl<'a> Samples<'a> {
    /// The samples before `mid` and from `mid` on.
    fn split_at(self, mid: usize) -> (Samples<'a>, Samples<'a>) {
        let (o0, o1) = self.obs.split_at(mid * OBS_DIM);
        let (a0, a1) = self.actions.split_at(mid * ACT_DIM);
        let (l0, l1) = self.log_probs.split_at_mut(mid);
        let (w0, w1) = self.weights.split_at_mut(mid);
        let (v0, v1) = self.values.split_at_mut(mid);
        (
            Samples {
                first: self.first,
                obs: o0,
                actions: a0,
                log_probs: l0,
                weights: w0,
                values: v0,
            },
            Samples {
                first: self.first + mid,
                obs: o1,
                actions: a1,
                log_probs: l1,
                weights: w1,
                values: v1,
            },
        )
    }
}

/// The decoupled objective's proximal log-probability `log π_prox(a|s)` of one sample (the
/// proximal policy's mean `mean` at its observation and its `log_std`), written over its
/// behaviour log-probability `log μ(a|s)` in `log_prob_io`, and its importance weight
/// `π_prox/μ`.
#[inline(always)]
fn proximal(
    mean: &[f32],
    action: &[f32],
    log_std: &[f32],
    log_prob_io: &mut f32,
    weight: &mut f32,
) {
    let prox = log_prob(action, mean, log_std);
    *weight = (f64::from(prox) - f64::from(*log_prob_io)).exp() as f32;
    *log_prob_io = prox;
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadgain_protocol::mlp::policy_mean;
    use rand::Rng;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Two one-env fragments of 3 steps made by some older policy, whose behaviour
    /// log-probabilities are recorded as given.
    fn records() -> Vec<StepRecord> {
        (0..3)
            .map(|t| StepRecord {
                obs: [0.1 * t as f32, -0.2, 0.3, 0.05, -0.1, 0.2],
                action: [0.3, -0.1 * t as f32, 0.2, 0.0, 0.4, -0.3],
                log_prob: -7.0 - 0.25 * t as f32,
                reward: 1.0,
                ..StepRecord::default()
            })
            .collect()
    }

    /// A buffer assembled from one one-env fragment of `recs` per entry of `lagged` (lagged or
    /// not), with a zero bootstrap observation each.
    fn assembled(
        recs: &[StepRecord],
        lagged: &[bool],
        params: &[f32],
        two_core: Option<&mut TwoCore>,
    ) -> RolloutBuffer {
        let boot = [[0.0f32; OBS_DIM]];
        let mut buffer = RolloutBuffer::new(lagged.len(), recs.len());
        let fragments = lagged.iter().map(|&lagged| FragmentRef {
            n_envs: 1,
            records: recs,
            bootstrap: &boot,
            lagged,
        });
        assemble(
            &mut buffer,
            fragments,
            params,
            &mut ForwardScratch::new(),
            &mut EpisodeStats::new(),
            two_core,
        );
        buffer
    }

    /// Every value and proximal log-prob the same bits as the single-observation pass gives
    /// for its sample alone: envs longer than a chunk of means, a lagged env cut by the split
    /// into halves, a length no multiple of the lanes.
    #[test]
    fn values_and_proximal_log_probs_are_the_single_pass_bits_however_split() {
        let params = crate::init::init_params(&mut ChaCha8Rng::seed_from_u64(9), 0.0);
        let n_steps = MEANS_CHUNK + 44 + 3;
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let recs: Vec<StepRecord> = (0..n_steps)
            .map(|_| StepRecord {
                obs: std::array::from_fn(|_| rng.random_range(-2.0..2.0)),
                action: std::array::from_fn(|_| rng.random_range(-1.5..1.5)),
                log_prob: rng.random_range(-9.0..-5.0),
                ..StepRecord::default()
            })
            .collect();
        let lagged = [false, true, true];
        let fill = |two_core| assembled(&recs, &lagged, &params, two_core);
        let mut scratch = ForwardScratch::new();
        for buffer in [fill(None), fill(Some(&mut TwoCore::default()))] {
            for (e, &lag) in lagged.iter().enumerate() {
                for (t, r) in recs.iter().enumerate() {
                    let k = buffer.index(e, t);
                    let v = value(&params, &r.obs, &mut scratch);
                    assert_eq!(buffer.values[k].to_bits(), v.to_bits(), "value {e}.{t}");
                    let mut mean = [0.0f32; ACT_DIM];
                    policy_mean(&params, &r.obs, &mut scratch, &mut mean);
                    let lp = if lag {
                        log_prob(&r.action, &mean, log_std(&params))
                    } else {
                        r.log_prob
                    };
                    assert_eq!(
                        buffer.log_probs[k].to_bits(),
                        lp.to_bits(),
                        "log-prob {e}.{t}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_lagged_fragment_gets_the_proximal_log_probs_and_weights_a_current_one_keeps_its_own() {
        let params = crate::init::init_params(&mut ChaCha8Rng::seed_from_u64(3), 0.0);
        let recs = records();
        let fill = |two_core| assembled(&recs, &[false, true], &params, two_core);
        let buffer = fill(None);
        // On two cores (the lagged env is the second half, which starts at sample 3): the same.
        let both = fill(Some(&mut TwoCore::default()));
        assert_eq!(
            (&both.log_probs, &both.weights, &both.values),
            (&buffer.log_probs, &buffer.weights, &buffer.values)
        );
        let mut scratch = ForwardScratch::new();
        for (t, r) in recs.iter().enumerate() {
            // Env 0 is current: the recorded log-prob, weight exactly 1.
            let k = buffer.index(0, t);
            assert_eq!((buffer.log_probs[k], buffer.weights[k]), (r.log_prob, 1.0));
            // Env 1 is lagged: log π(a|s) of `params`, and π/μ.
            let mut mean = [0.0f32; ACT_DIM];
            policy_mean(&params, &r.obs, &mut scratch, &mut mean);
            let prox = log_prob(&r.action, &mean, log_std(&params));
            let k = buffer.index(1, t);
            assert_eq!(buffer.log_probs[k], prox);
            let want = (f64::from(prox) - f64::from(r.log_prob)).exp();
            assert!((f64::from(buffer.weights[k]) - want).abs() <= 1e-6 * want);
            assert!(
                buffer.weights[k] != 1.0,
                "the test's behaviour log-probs are not π's"
            );
        }
    }
}
