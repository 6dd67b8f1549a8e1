//! Rollout storage: per environment × step observations, unclipped actions, log-probs, values, rewards, dones.

use quadgain_protocol::mlp::Float;
use quadgain_protocol::{ACT_DIM, OBS_DIM};

use crate::gae::compute_gae;
use crate::loss::Minibatch;

/// One update's samples, `n_envs × n_steps`, stored env-major (sample `env·n_steps + step`,
/// the order of SB3's `swap_and_flatten`), so each env's fragment is contiguous.
///
/// `dones[k]` means step `k` ended its episode (the next stored observation of that env
/// starts a new one); `bootstrap_values[env]` is `V` of the observation after the fragment,
/// masked out by GAE where the fragment's last step is done.
#[derive(Debug, Clone)]
pub struct RolloutBuffer {
    n_envs: usize,
    n_steps: usize,
    /// Observations the actions were chosen on, `6` per sample.
    pub obs: Vec<f32>,
    /// Sampled actions **before** clipping, `6` per sample.
    pub actions: Vec<f32>,
    /// Behaviour log-probabilities of the unclipped actions.
    pub log_probs: Vec<f32>,
    /// Importance weight of each sample's surrogate term, `π_prox/μ` (see
    /// [`crate::assemble`]'s proximal pass); exactly 1 for a sample the current policy made.
    pub weights: Vec<f32>,
    /// Per env: its samples were made by an older policy ([`crate::assemble`] gives them the
    /// proximal log-probs and weights).
    pub lagged: Vec<bool>,
    /// Values at rollout time.
    pub values: Vec<f32>,
    /// Rewards (with `γ·V(terminal obs)` added on time-limit truncations).
    pub rewards: Vec<f32>,
    /// The step ended its episode (termination or truncation).
    pub dones: Vec<bool>,
    /// `V(s_{n_steps})` per env.
    pub bootstrap_values: Vec<f32>,
    /// GAE advantages, filled by [`Self::compute_returns_and_advantages`].
    pub advantages: Vec<f32>,
    /// Returns `A + V`, filled by [`Self::compute_returns_and_advantages`].
    pub returns: Vec<f32>,
    ready: bool,
}

impl RolloutBuffer {
    /// Zeroed storage for `n_envs · n_steps` samples.
    pub fn new(n_envs: usize, n_steps: usize) -> Self {
        let n = n_envs * n_steps;
        Self {
            n_envs,
            n_steps,
            obs: vec![0.0; n * OBS_DIM],
            actions: vec![0.0; n * ACT_DIM],
            log_probs: vec![0.0; n],
            weights: vec![1.0; n],
            lagged: vec![false; n_envs],
            values: vec![0.0; n],
            rewards: vec![0.0; n],
            dones: vec![false; n],
            bootstrap_values: vec![0.0; n_envs],
            advantages: vec![0.0; n],
            returns: vec![0.0; n],
            ready: false,
        }
    }

    /// Number of environments.
    pub fn n_envs(&self) -> usize {
        self.n_envs
    }

    /// Steps per environment.
    pub fn n_steps(&self) -> usize {
        self.n_steps
    }

    /// Number of samples, `n_envs · n_steps`.
    pub fn len(&self) -> usize {
        self.n_envs * self.n_steps
    }

    /// `true` if the buffer holds no sample.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Flat index of `(env, step)`.
    #[inline]
    pub fn index(&self, env: usize, step: usize) -> usize {
        debug_assert!(env < self.n_envs && step < self.n_steps);
        env * self.n_steps + step
    }

    /// Stores one transition; marks advantages stale.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub fn store(
        &mut self,
        env: usize,
        step: usize,
        obs: &[f32; OBS_DIM],
        action: &[f32; ACT_DIM],
        log_prob: f32,
        value: f32,
        reward: f32,
        done: bool,
    ) {
        let k = self.index(env, step);
        self.obs[k * OBS_DIM..(k + 1) * OBS_DIM].copy_from_slice(obs);
        self.actions[k * ACT_DIM..(k + 1) * ACT_DIM].copy_from_slice(action);
        self.log_probs[k] = log_prob;
        self.weights[k] = 1.0;
        self.values[k] = value;
        self.rewards[k] = reward;
        self.dones[k] = done;
        self.ready = false;
    }

    /// `true` once advantages and returns are up to date.
    pub fn is_ready(&self) -> bool {
        self.ready
    }

    /// GAE(λ) per env fragment (in `f32`, as SB3's numpy code), then returns `A + V`.
    pub fn compute_returns_and_advantages(&mut self, gamma: f64, gae_lambda: f64) {
        let n = self.n_steps;
        for env in 0..self.n_envs {
            let r = env * n..(env + 1) * n;
            compute_gae::<f32>(
                &self.rewards[r.clone()],
                &self.values[r.clone()],
                &self.dones[r.clone()],
                self.bootstrap_values[env],
                gamma as f32,
                gae_lambda as f32,
                &mut self.advantages[r.clone()],
                &mut self.returns[r],
            );
        }
        self.ready = true;
    }

    /// SB3's `explained_variance(values, returns)`: `1 − Var(R − V)/Var(R)` (population
    /// variances), `NaN` if `Var(R) = 0`.
    pub fn explained_variance(&self) -> f64 {
        let n = self.len() as f64;
        let mean = |f: &dyn Fn(usize) -> f64| (0..self.len()).map(f).sum::<f64>() / n;
        let r = |k: usize| f64::from(self.returns[k]);
        let e = |k: usize| f64::from(self.returns[k]) - f64::from(self.values[k]);
        let (mr, me) = (mean(&r), mean(&e));
        let var_r = mean(&|k| (r(k) - mr).powi(2));
        let var_e = mean(&|k| (e(k) - me).powi(2));
        if var_r == 0.0 {
            f64::NAN
        } else {
            1.0 - var_e / var_r
        }
    }

    /// Every sample's training inputs, one cache line each, into `out` (its storage reused):
    /// what [`PackedRollout::gather`] reads.
    pub fn pack_into(&self, out: &mut PackedRollout) {
        out.samples.clear();
        out.samples.extend((0..self.len()).map(|k| self.sample(k)));
    }

    /// Sample `k`'s training inputs.
    ///
    /// # Panics
    /// If `k` is out of range.
    fn sample(&self, k: usize) -> PackedSample {
        PackedSample {
            obs: self.obs[k * OBS_DIM..(k + 1) * OBS_DIM]
                .try_into()
                .expect("OBS_DIM values per sample"),
            action: self.actions[k * ACT_DIM..(k + 1) * ACT_DIM]
                .try_into()
                .expect("ACT_DIM values per sample"),
            log_prob: self.log_probs[k],
            weight: self.weights[k],
            advantage: self.advantages[k],
            ret: self.returns[k],
        }
    }

    /// Copies the samples at `indices` into `mb` (converting to `T`); allocates nothing.
    ///
    /// # Panics
    /// If `indices` is longer than `mb`'s capacity or an index is out of range.
    pub fn gather<T: Float>(&self, indices: &[usize], mb: &mut Minibatch<T>) {
        mb.set_len(indices.len());
        for (j, &k) in indices.iter().enumerate() {
            put(mb, j, &self.sample(k));
        }
    }
}

/// One sample's training inputs in one 64-byte cache line (16 `f32`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[repr(C, align(64))]
pub struct PackedSample {
    /// The observation.
    pub obs: [f32; OBS_DIM],
    /// The unclipped action.
    pub action: [f32; ACT_DIM],
    /// The log-prob the update's ratio starts from.
    pub log_prob: f32,
    /// The surrogate's importance weight.
    pub weight: f32,
    /// The GAE advantage (not normalised).
    pub advantage: f32,
    /// The return the value net regresses on.
    pub ret: f32,
}

const _: () = assert!(std::mem::size_of::<PackedSample>() == 64);

/// Samples ahead that [`PackedRollout::gather`] asks the cache for: the rollout does not stay
/// in L2 beside a 512-sample minibatch's activations, and one L3 miss per sample, taken in
/// turn, was the gather's whole cost.
const PREFETCH_AHEAD: usize = 8;

/// A hint to bring `s`'s cache line into L1 (no effect on any value).
#[inline(always)]
fn prefetch(s: &PackedSample) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch reads nothing architecturally and cannot fault; `s` is a valid
    // reference anyway.
    unsafe {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        _mm_prefetch::<_MM_HINT_T0>((s as *const PackedSample).cast::<i8>());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = s;
}

/// A rollout's training inputs sample by sample ([`RolloutBuffer::pack_into`]). A minibatch
/// gathers samples in random order: from the buffer's columns that touches six cache lines
/// per sample (obs, action, and four scalars, in an L3-sized rollout), from here one.
#[derive(Debug, Clone, Default)]
pub struct PackedRollout {
    samples: Vec<PackedSample>,
}

impl PackedRollout {
    /// Copies the samples at `indices` into `mb` (converting to `T`), the same values as
    /// [`RolloutBuffer::gather`]; allocates nothing.
    ///
    /// # Panics
    /// If `indices` is longer than `mb`'s capacity or an index is out of range.
    pub fn gather<T: Float>(&self, indices: &[usize], mb: &mut Minibatch<T>) {
        mb.set_len(indices.len());
        for (j, &k) in indices.iter().enumerate() {
            if let Some(&ahead) = indices.get(j + PREFETCH_AHEAD) {
                prefetch(&self.samples[ahead]);
            }
            put(mb, j, &self.samples[k]);
        }
    }
}

/// Row `j` of `mb` from `s` (converting to `T`).
#[inline(always)]
fn put<T: Float>(mb: &mut Minibatch<T>, j: usize, s: &PackedSample) {
    for (dst, &x) in mb.obs[j * OBS_DIM..(j + 1) * OBS_DIM]
        .iter_mut()
        .zip(&s.obs)
    {
        *dst = T::of_f64(f64::from(x));
    }
    for (dst, &x) in mb.actions[j * ACT_DIM..(j + 1) * ACT_DIM]
        .iter_mut()
        .zip(&s.action)
    {
        *dst = T::of_f64(f64::from(x));
    }
    mb.old_log_prob[j] = T::of_f64(f64::from(s.log_prob));
    mb.weights[j] = T::of_f64(f64::from(s.weight));
    mb.advantages[j] = T::of_f64(f64::from(s.advantage));
    mb.returns[j] = T::of_f64(f64::from(s.ret));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn env_major_fragments_and_gae_per_env() {
        // Two envs × 3 steps with the hand-worked GAE example of gae.rs in env 1
        // (γ = λ = 0.5: A = [1.25, 1, 3]); env 0 all zeros with a done at its last step.
        let mut b = RolloutBuffer::new(2, 3);
        let o = [0.0f32; 6];
        let a = [0.0f32; 6];
        for (t, (r, v, d)) in [(1.0, 0.5, false), (2.0, 1.0, true), (3.0, 2.0, false)]
            .into_iter()
            .enumerate()
        {
            b.store(1, t, &o, &a, 0.0, v, r, d);
            b.store(0, t, &o, &a, 0.0, 0.0, 0.0, t == 2);
        }
        b.bootstrap_values = vec![100.0, 4.0];
        assert!(!b.is_ready());
        b.compute_returns_and_advantages(0.5, 0.5);
        assert!(b.is_ready());
        // env 0: its last step is done, so the bootstrap 100 is masked: all zero.
        assert_eq!(&b.advantages[0..3], &[0.0, 0.0, 0.0]);
        assert_eq!(&b.advantages[3..6], &[1.25, 1.0, 3.0]);
        assert_eq!(&b.returns[3..6], &[1.75, 2.0, 5.0]);
        assert_eq!(b.index(1, 2), 5);
    }

    #[test]
    fn explained_variance_like_sb3() {
        let mut b = RolloutBuffer::new(1, 4);
        b.returns = vec![1.0, 2.0, 3.0, 4.0];
        b.values = b.returns.clone();
        assert_eq!(b.explained_variance(), 1.0);
        // V = R + c: residual variance 0 → 1 (explained variance ignores a constant bias).
        b.values = vec![2.0, 3.0, 4.0, 5.0];
        assert_eq!(b.explained_variance(), 1.0);
        // V = 0: Var(R − V) = Var(R) → 0.
        b.values = vec![0.0; 4];
        assert_eq!(b.explained_variance(), 0.0);
        // Var(R) = 1.25, R − V = [1, −1, 1, −1] has variance 1 → 1 − 1/1.25 = 0.2.
        b.values = vec![0.0, 3.0, 2.0, 5.0];
        assert!((b.explained_variance() - 0.2).abs() < 1e-12);
        b.returns = vec![1.0; 4];
        assert!(b.explained_variance().is_nan());
    }

    #[test]
    fn gather_copies_by_index() {
        let mut b = RolloutBuffer::new(1, 3);
        for t in 0..3 {
            let x = t as f32;
            b.store(0, t, &[x; 6], &[-x; 6], x * 0.1, x, 0.0, false);
        }
        b.advantages = vec![10.0, 11.0, 12.0];
        b.returns = vec![20.0, 21.0, 22.0];
        let mut mb = Minibatch::<f64>::new(4);
        b.gather(&[2, 0], &mut mb);
        assert_eq!(mb.len(), 2);
        assert_eq!(&mb.obs[..6], &[2.0; 6]);
        assert_eq!(&mb.actions[6..12], &[0.0; 6]);
        assert_eq!(&mb.advantages[..2], &[12.0, 10.0]);
        assert_eq!(&mb.returns[..2], &[22.0, 20.0]);
        assert!((mb.old_log_prob[0] - 0.2).abs() < 1e-7);
    }

    #[test]
    fn the_packed_gather_gives_the_columns_gather() {
        let (n_envs, n_steps) = (3, 7);
        let mut b = RolloutBuffer::new(n_envs, n_steps);
        for e in 0..n_envs {
            for t in 0..n_steps {
                let x = (e * 10 + t) as f32;
                let o: [f32; 6] = std::array::from_fn(|d| x + d as f32 * 0.01);
                let a: [f32; 6] = std::array::from_fn(|d| -x - d as f32 * 0.02);
                b.store(e, t, &o, &a, x * 0.1, x, 0.5 * x, t == 3);
            }
        }
        b.bootstrap_values = vec![1.0, 2.0, 3.0];
        b.weights = (0..b.len()).map(|k| 1.0 + k as f32 * 0.125).collect();
        b.compute_returns_and_advantages(0.9, 0.95);
        let mut packed = PackedRollout::default();
        b.pack_into(&mut packed);
        let indices = [20, 0, 7, 13, 3, 3, 19];
        let (mut want, mut got) = (Minibatch::<f32>::new(8), Minibatch::<f32>::new(8));
        b.gather(&indices, &mut want);
        packed.gather(&indices, &mut got);
        assert_eq!(got.len(), 7);
        assert_eq!(
            (&got.obs, &got.actions, &got.old_log_prob),
            (&want.obs, &want.actions, &want.old_log_prob)
        );
        assert_eq!(
            (&got.weights, &got.advantages, &got.returns),
            (&want.weights, &want.advantages, &want.returns)
        );
        // Packing again reuses the storage and follows the buffer.
        b.weights[20] = 9.0;
        b.pack_into(&mut packed);
        packed.gather(&[20], &mut got);
        assert_eq!(got.weights[0], 9.0);
    }
}
