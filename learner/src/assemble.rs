//! Trajectory fragments → a PPO rollout buffer: values at rollout time, bootstrap values and
//! episode statistics. The learner process and the in-process loop share this one path.

use quadgain_protocol::OBS_DIM;
use quadgain_protocol::message::StepRecord;
use quadgain_protocol::mlp::{ForwardScratch, value, with_wide_simd};
use quadgain_protocol::outcome::Outcome;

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

/// `V(s)` of every stored observation with the single-observation pass (each value on its
/// own, so the same bits however the work is split): with `two_core`, the two halves of the
/// rollout on the two cores (the actors wait in sync mode; the update's own helper thread,
/// see [`crate::two_core`] for why not rayon's pool), compiled for 256-bit vectors where the
/// CPU has them. Nothing is allocated per sample (a scratch per half lives on the stack).
fn rollout_values(buffer: &mut RolloutBuffer, params: &[f32], two_core: Option<&mut TwoCore>) {
    let (obs, values) = (&buffer.obs, &mut buffer.values[..]);
    let part = |v: &mut [f32], o: &[f32]| {
        let mut scratch = ForwardScratch::new();
        with_wide_simd(
            #[inline(always)]
            || {
                for (vi, oi) in v.iter_mut().zip(o.chunks_exact(OBS_DIM)) {
                    let oi: &[f32; OBS_DIM] = oi
                        .try_into()
                        .expect("chunks_exact yields OBS_DIM-long observations");
                    *vi = value(params, oi, &mut scratch);
                }
            },
        )
    };
    match two_core {
        Some(tc) => {
            let half = values.len() / 2;
            let (v0, v1) = values.split_at_mut(half);
            let (o0, o1) = obs.split_at(half * OBS_DIM);
            tc.join(|| part(v0, o0), || part(v1, o1));
        }
        None => part(values, obs),
    }
}
