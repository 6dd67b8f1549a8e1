//! The PPO update: epochs of shuffled minibatches, global grad-norm clip, Adam; SB3's logged stats.

use quadgain_protocol::checkpoint::{Checkpoint, CheckpointHeader, RngState};
use quadgain_protocol::layout::{LAYOUT, N_PARAMS};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::adam::{Adam, AdamConfig, AdamStep};
use crate::config::{ConfigError, PpoConfig};
use crate::init::init_for;
use crate::loss::{LossCoefs, LossTerms, LossWorkspace, Minibatch, VALUE_START};
use crate::rollout_buffer::{PackedRollout, RolloutBuffer};
use crate::two_core::TwoCore;

/// What one update logs, under SB3's names (`train/…`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct UpdateStats {
    /// `train/entropy_loss`: mean over all minibatches of all epochs.
    pub entropy_loss: f64,
    /// `train/policy_gradient_loss`: mean over all minibatches.
    pub policy_gradient_loss: f64,
    /// `train/value_loss`: mean over all minibatches (before `vf_coef`).
    pub value_loss: f64,
    /// `train/approx_kl`: mean of `mean((r − 1) − log r)` over the minibatches of the
    /// **last** epoch (SB3 resets its list every epoch).
    pub approx_kl: f64,
    /// `train/clip_fraction`: mean over all minibatches of the fraction with `|r − 1| > ε`.
    pub clip_fraction: f64,
    /// `train/loss`: total loss of the last minibatch.
    pub loss: f64,
    /// `train/explained_variance` over the rollout (rollout-time values vs returns).
    pub explained_variance: f64,
    /// `train/std`: `mean(exp(log_std))` after the update.
    pub std: f64,
    /// `train/learning_rate`.
    pub learning_rate: f64,
    /// `train/n_updates`: gradient epochs so far (SB3 counts epochs).
    pub n_updates: u64,
    /// Mean global gradient norm before clipping (not logged by SB3; for diagnostics).
    pub grad_norm: f64,
}

impl UpdateStats {
    /// The statistics logged for an update skipped by `run.bench_collect_only`: all zero.
    pub fn skipped() -> Self {
        Self {
            entropy_loss: 0.0,
            policy_gradient_loss: 0.0,
            value_loss: 0.0,
            approx_kl: 0.0,
            clip_fraction: 0.0,
            loss: 0.0,
            explained_variance: 0.0,
            std: 0.0,
            learning_rate: 0.0,
            n_updates: 0,
            grad_norm: 0.0,
        }
    }
}

/// Why a learner could not be built from a checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum PpoError {
    /// The stored run configuration is not valid JSON of a [`PpoConfig`].
    #[error("checkpoint run config does not parse: {0}")]
    ConfigJson(#[from] serde_json::Error),
    /// The configuration is out of range.
    #[error(transparent)]
    Config(#[from] ConfigError),
}

/// The learner: parameters, optimiser, RNG and every preallocated workspace.
#[derive(Debug, Clone)]
pub struct Ppo {
    config: PpoConfig,
    params: Vec<f32>,
    adam: Adam,
    rng: ChaCha8Rng,
    coefs: LossCoefs<f32>,
    ws: LossWorkspace<f32>,
    mb: Minibatch<f32>,
    /// The next minibatch, gathered on the second core while this one trains (two cores).
    mb_next: Minibatch<f32>,
    /// The rollout being trained on, one cache line per sample (the minibatches' source).
    packed: PackedRollout,
    grad: Vec<f32>,
    perm: Vec<usize>,
    epochs_done: u64,
    updates_done: u64,
    /// Run the policy and value networks of each minibatch on two cores.
    parallel: bool,
    /// The second core's thread (started at the first two-core update).
    two_core: TwoCore,
}

fn adam_config(c: &PpoConfig) -> AdamConfig {
    AdamConfig {
        lr: c.learning_rate,
        beta1: c.adam_beta1,
        beta2: c.adam_beta2,
        eps: c.adam_eps,
    }
}

impl Ppo {
    /// A fresh learner: validates `config`, seeds its RNG with `config.seed` and draws the
    /// orthogonal initialisation from it.
    pub fn new(config: PpoConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let params = init_for(&config, &mut rng);
        Ok(Self::assemble(
            config,
            params,
            Adam::new(N_PARAMS, AdamConfig::default()),
            rng,
            0,
        ))
    }

    fn assemble(
        config: PpoConfig,
        params: Vec<f32>,
        adam: Adam,
        rng: ChaCha8Rng,
        updates: u64,
    ) -> Self {
        let adam = Adam::from_state(adam.state().clone(), adam_config(&config));
        let bs = config.batch_size;
        Self {
            coefs: LossCoefs {
                clip_range: config.clip_range as f32,
                vf_coef: config.vf_coef as f32,
                ent_coef: config.ent_coef as f32,
                normalize_advantage: config.normalize_advantage,
            },
            ws: LossWorkspace::new(bs),
            mb: Minibatch::new(bs),
            mb_next: Minibatch::new(bs),
            packed: PackedRollout::default(),
            grad: vec![0.0; N_PARAMS],
            perm: Vec::with_capacity(config.rollout_size()),
            parallel: false,
            two_core: TwoCore::default(),
            epochs_done: updates * config.n_epochs as u64,
            updates_done: updates,
            config,
            params,
            adam,
            rng,
        }
    }

    /// Use `threads` cores (1 or 2) for the update: with 2, each minibatch's policy network
    /// and value network run at once. The results are bit-identical either way; 2 pays when
    /// nothing else needs the second core during the update (sync mode).
    pub fn set_threads(&mut self, threads: usize) {
        self.parallel = threads >= 2;
        if !self.parallel {
            // Ends the helper thread, if one runs.
            self.two_core = TwoCore::default();
        }
    }

    /// **Benchmark only** (`run.bench_collect_only`): counts an update without changing
    /// anything else, so the policy version advances and actors keep collecting.
    pub fn skip_update_for_bench(&mut self) {
        self.updates_done += 1;
        self.epochs_done += self.config.n_epochs as u64;
    }

    /// The configuration.
    pub fn config(&self) -> &PpoConfig {
        &self.config
    }

    /// The current flat parameter vector ([`quadgain_protocol::layout`]).
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// The policy version: the number of updates applied (0 = initial parameters).
    pub fn policy_version(&self) -> u64 {
        self.updates_done
    }

    /// The parameters, and the update's second core when it runs on two (for the learner's
    /// value pass over a rollout, [`crate::assemble::assemble`]).
    pub fn params_and_two_core(&mut self) -> (&[f32], Option<&mut TwoCore>) {
        let tc = self.parallel.then_some(&mut self.two_core);
        (&self.params, tc)
    }

    /// The optimiser.
    pub fn adam(&self) -> &Adam {
        &self.adam
    }

    /// One PPO update on a rollout whose advantages are computed: `n_epochs` passes, each
    /// over a fresh random permutation in minibatches of `batch_size` (the last one smaller
    /// if it does not divide), with per-minibatch advantage normalisation, global
    /// gradient-norm clipping and one Adam step per minibatch. Allocates nothing per
    /// minibatch (nor at all, once `perm` and the packed rollout have grown to the rollout
    /// size).
    ///
    /// # Panics
    /// If the buffer's advantages are stale (call
    /// [`RolloutBuffer::compute_returns_and_advantages`] first) or it is empty.
    pub fn update(&mut self, buffer: &RolloutBuffer) -> UpdateStats {
        self.update_in(buffer, Order::Shuffled)
    }

    /// [`Ppo::update`] with the minibatch order given instead of drawn: epoch `e` visits the
    /// samples in the order `permutations[e]` (Stable-Baselines3's `permutations` of
    /// `golden/sb3_update_seed0.json`, for the differential test against SB3's own update).
    /// The learner's RNG is not advanced.
    ///
    /// # Panics
    /// As [`Ppo::update`]; and unless there is one permutation of `0..buffer.len()` per epoch.
    pub fn update_with_permutations(
        &mut self,
        buffer: &RolloutBuffer,
        permutations: &[Vec<usize>],
    ) -> UpdateStats {
        assert_eq!(
            permutations.len(),
            self.config.n_epochs,
            "one permutation per epoch"
        );
        for p in permutations {
            let mut seen = vec![false; buffer.len()];
            assert!(
                p.len() == buffer.len()
                    && p.iter()
                        .all(|&k| k < seen.len() && !std::mem::replace(&mut seen[k], true)),
                "each permutation must hold every sample index once"
            );
        }
        self.update_in(buffer, Order::Given(permutations))
    }

    fn update_in(&mut self, buffer: &RolloutBuffer, order: Order<'_>) -> UpdateStats {
        assert!(
            buffer.is_ready(),
            "PPO update on a rollout without advantages"
        );
        let n = buffer.len();
        assert!(n > 0, "PPO update on an empty rollout");
        let c = &self.config;
        let lr = c
            .lr_schedule
            .rate(c.learning_rate, self.updates_done, c.n_updates());
        self.adam.set_lr(lr);
        self.perm.clear();
        self.perm.extend(0..n);
        buffer.pack_into(&mut self.packed);
        let sums = if self.parallel {
            self.minibatches_two_cores(buffer, order)
        } else {
            self.minibatches_one_core(order)
        };
        self.updates_done += 1;
        let c = sums.count as f64;
        let ls = &self.params[LAYOUT.log_std.range()];
        UpdateStats {
            entropy_loss: sums.entropy / c,
            policy_gradient_loss: sums.policy / c,
            value_loss: sums.value / c,
            approx_kl: sums.approx_kl,
            clip_fraction: sums.clip_fraction / c,
            loss: sums.last_loss,
            explained_variance: buffer.explained_variance(),
            std: ls.iter().map(|&x| f64::from(x.exp())).sum::<f64>() / ls.len() as f64,
            learning_rate: self.adam.config().lr,
            n_updates: self.epochs_done,
            grad_norm: sums.grad_norm / c,
        }
    }

    /// The sample order of `epoch` into `perm`: numpy's permutation in SB3, a Fisher–Yates
    /// shuffle of `0..n` here (the only use of the RNG in an update), or the given one.
    fn draw_order(&mut self, order: Order<'_>, epoch: usize) {
        match order {
            Order::Shuffled => self.perm.shuffle(&mut self.rng),
            Order::Given(perms) => self.perm.copy_from_slice(&perms[epoch]),
        }
    }

    /// The update's minibatches on one core: gather, loss and gradient, clip, Adam step.
    fn minibatches_one_core(&mut self, order: Order<'_>) -> UpdateSums {
        let bs = self.config.batch_size;
        let max_norm = self.config.max_grad_norm;
        let mut sums = UpdateSums::default();
        for epoch in 0..self.config.n_epochs {
            self.draw_order(order, epoch);
            let mut kl = KlMean::default();
            for chunk in self.perm.chunks(bs) {
                self.packed.gather(chunk, &mut self.mb);
                let t = self
                    .ws
                    .loss_and_grad(&self.params, &self.mb, &self.coefs, &mut self.grad);
                let (policy_sq, value_sq) = halves_sum_squares(&self.grad);
                let norm = grad_norm(policy_sq, value_sq);
                let c = clip_scale(norm, max_norm);
                if c != 1.0 {
                    for g in self.grad.iter_mut() {
                        *g *= c;
                    }
                }
                self.adam.step(&mut self.params, &self.grad);
                sums.add(&t, norm);
                kl.add(t.approx_kl);
            }
            sums.approx_kl = kl.mean();
            self.epochs_done += 1;
        }
        sums
    }

    /// The same minibatches on two cores, the same bits: one fork per minibatch. The policy
    /// side (network and log_std) runs on this core, the value network on the helper; each
    /// first applies the previous minibatch's Adam step to its own half of the parameters
    /// (begun once that gradient's norm was known), and after its gradient sums the squares
    /// of its half while that half is in its cache. The helper then gathers the next
    /// minibatch, so between two forks only the norm's square root and the step's scalars
    /// remain. The last step is applied after the loop.
    fn minibatches_two_cores(&mut self, buffer: &RolloutBuffer, order: Order<'_>) -> UpdateSums {
        let bs = self.config.batch_size;
        let max_norm = self.config.max_grad_norm;
        let per_epoch = buffer.len().div_ceil(bs);
        let total = per_epoch * self.config.n_epochs;
        let chunk = |i: usize| (i % per_epoch) * bs..((i % per_epoch + 1) * bs).min(buffer.len());
        let mut sums = UpdateSums::default();
        let mut kl = KlMean::default();
        let mut pending: Option<AdamStep> = None;
        self.draw_order(order, 0);
        self.packed.gather(&self.perm[chunk(0)], &mut self.mb);
        for i in 0..total {
            let epoch_ends = (i + 1).is_multiple_of(per_epoch);
            if epoch_ends && i + 1 < total {
                // The next epoch's order, drawn now (the same draws, taken a minibatch early)
                // so the helper can gather its first minibatch; this one is gathered already.
                self.draw_order(order, (i + 1) / per_epoch);
            }
            let next = (i + 1 < total).then(|| &self.perm[chunk(i + 1)]);
            let mb_next = &mut self.mb_next;
            let packed = &self.packed;
            let step = pending.take();
            let (policy, value) = self.adam.moments_split_at(VALUE_START);
            let (t, policy_sq, value_sq) = self.ws.loss_and_grad_parallel(
                &mut self.two_core,
                &mut self.params,
                &self.mb,
                &self.coefs,
                &mut self.grad,
                |p, g| {
                    if let Some(s) = step {
                        s.apply(p, g, policy.m, policy.v);
                    }
                },
                |p, g| {
                    if let Some(s) = step {
                        s.apply(p, g, value.m, value.v);
                    }
                },
                sum_squares,
                |g| {
                    let sq = sum_squares(g);
                    if let Some(next) = next {
                        packed.gather(next, mb_next);
                    }
                    sq
                },
            );
            std::mem::swap(&mut self.mb, &mut self.mb_next);
            let norm = grad_norm(policy_sq, value_sq);
            pending = Some(self.adam.begin_step(clip_scale(norm, max_norm)));
            sums.add(&t, norm);
            kl.add(t.approx_kl);
            if epoch_ends {
                sums.approx_kl = std::mem::take(&mut kl).mean();
                self.epochs_done += 1;
            }
        }
        if let Some(step) = pending {
            self.adam.apply_parallel(
                step,
                &mut self.two_core,
                &mut self.params,
                &self.grad,
                VALUE_START,
            );
        }
        sums
    }

    /// A checkpoint of the learner's full state; `env_steps` is the caller's step count.
    pub fn checkpoint(&self, env_steps: u64) -> Checkpoint {
        Checkpoint {
            header: CheckpointHeader {
                run_config: serde_json::to_string(&self.config)
                    .expect("PpoConfig has only plain fields and always serialises"),
                policy_version: self.policy_version(),
                env_steps,
                update_index: self.updates_done,
            },
            params: self.params.clone(),
            adam: self.adam.state().clone(),
            rng: RngState {
                seed: self.rng.get_seed(),
                stream: self.rng.get_stream(),
                word_pos: self.rng.get_word_pos(),
            },
            // The service adds the run's (episode statistics, actor states).
            resume: Default::default(),
        }
    }

    /// Resumes a learner from a (verified) checkpoint: same parameters, optimiser state,
    /// RNG position and update count.
    pub fn from_checkpoint(ckpt: &Checkpoint) -> Result<Self, PpoError> {
        let config: PpoConfig = serde_json::from_str(&ckpt.header.run_config)?;
        config.validate()?;
        let mut rng = ChaCha8Rng::from_seed(ckpt.rng.seed);
        rng.set_stream(ckpt.rng.stream);
        rng.set_word_pos(ckpt.rng.word_pos);
        let adam = Adam::from_state(ckpt.adam.clone(), adam_config(&config));
        Ok(Self::assemble(
            config,
            ckpt.params.clone(),
            adam,
            rng,
            ckpt.header.update_index,
        ))
    }
}

/// How an update orders each epoch's samples.
#[derive(Clone, Copy)]
enum Order<'a> {
    /// A fresh shuffle of the previous epoch's order, from the learner's RNG.
    Shuffled,
    /// Epoch `e` takes `perms[e]`.
    Given(&'a [Vec<usize>]),
}

/// The sums over an update's minibatches that its [`UpdateStats`] are made of.
#[derive(Debug, Clone, Copy, Default)]
struct UpdateSums {
    entropy: f64,
    policy: f64,
    value: f64,
    clip_fraction: f64,
    grad_norm: f64,
    count: usize,
    /// The loss of the last minibatch.
    last_loss: f64,
    /// The mean approximate KL of the last epoch (SB3 logs that one).
    approx_kl: f64,
}

impl UpdateSums {
    fn add(&mut self, t: &LossTerms<f32>, norm: f64) {
        self.entropy += f64::from(t.entropy_loss);
        self.policy += f64::from(t.policy_loss);
        self.value += f64::from(t.value_loss);
        self.clip_fraction += f64::from(t.clip_fraction);
        self.grad_norm += norm;
        self.count += 1;
        self.last_loss = f64::from(t.loss);
    }
}

/// The mean approximate KL over one epoch's minibatches.
#[derive(Debug, Clone, Copy, Default)]
struct KlMean {
    sum: f64,
    count: usize,
}

impl KlMean {
    fn add(&mut self, kl: f32) {
        self.sum += f64::from(kl);
        self.count += 1;
    }

    fn mean(self) -> f64 {
        self.sum / self.count as f64
    }
}

/// `Σ g²` of a full gradient's two halves, the policy side's (`..VALUE_START`) and the value
/// network's, each by [`sum_squares`]: the two-core update sums each half on the core that
/// computed it, and the one-core update the same way, so both give the same norm.
pub fn halves_sum_squares(grad: &[f32]) -> (f64, f64) {
    let (policy, value) = grad[..N_PARAMS].split_at(VALUE_START);
    (sum_squares(policy), sum_squares(value))
}

/// torch's `clip_grad_norm_` norm `‖grad‖₂` from the halves' [`halves_sum_squares`], in `f64`.
pub fn grad_norm(policy_sq: f64, value_sq: f64) -> f64 {
    (policy_sq + value_sq).sqrt()
}

/// torch's `clip_grad_norm_` factor for a gradient of norm `norm`: `max_norm / (norm +
/// 1e-6)` in `f32` when that is below 1, else exactly 1.
pub fn clip_scale(norm: f64, max_norm: f64) -> f32 {
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 { coef as f32 } else { 1.0 }
}

/// `Σ g²` in `f64`, in eight interleaved partial sums (element `i` into sum `i mod 8`) added
/// pairwise at the end: a fixed order, so the same bits on every CPU and thread count, and
/// vectorised (a single running sum is a chain of dependent additions: 18 720 of them per
/// minibatch, 3 cycles each).
pub fn sum_squares(grad: &[f32]) -> f64 {
    let mut acc = [0.0f64; 8];
    let chunks = grad.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for (a, &g) in acc.iter_mut().zip(c) {
            let g = f64::from(g);
            *a += g * g;
        }
    }
    for (a, &g) in acc.iter_mut().zip(rest) {
        let g = f64::from(g);
        *a += g * g;
    }
    ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_grad_norm_like_torch() {
        // A gradient of (3, 4) split over the two halves: ‖·‖ = 5 > 0.5, scaled by
        // 0.5/(5 + 1e-6) → (0.3, 0.4) up to 1e-7.
        let mut g = vec![0.0f32; N_PARAMS];
        g[0] = 3.0;
        g[N_PARAMS - 1] = 4.0;
        let (p, v) = halves_sum_squares(&g);
        assert_eq!((p, v), (9.0, 16.0));
        let norm = grad_norm(p, v);
        assert_eq!(norm, 5.0);
        let c = clip_scale(norm, 0.5);
        assert!((3.0 * c - 0.3).abs() < 1e-6 && (4.0 * c - 0.4).abs() < 1e-6);
        // Below the limit: exactly 1, so the gradient is untouched.
        assert_eq!(
            clip_scale(grad_norm(0.03f64.powi(2), 0.04f64.powi(2)), 0.5),
            1.0
        );
    }

    #[test]
    fn sum_squares_is_exact_on_integers_and_close_to_a_long_sum() {
        // 1² + 2² + … + 20 001² = n(n+1)(2n+1)/6, exact in f64 (below 2⁵³), over a length
        // that leaves a remainder of 1 after the chunks of 8.
        let n = 20_001u64;
        let g: Vec<f32> = (1..=n).map(|i| i as f32).collect();
        assert_eq!(sum_squares(&g), (n * (n + 1) * (2 * n + 1) / 6) as f64);
        // Random values: within a few ulps of the exactly rounded sum (f64 of exact squares).
        use rand::Rng;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let g: Vec<f32> = (0..18_723)
            .map(|_| rng.random_range(-1.0f32..1.0))
            .collect();
        let serial: f64 = g.iter().map(|&x| f64::from(x) * f64::from(x)).sum();
        assert!((sum_squares(&g) - serial).abs() <= 1e-12 * serial);
    }

    /// A synthetic rollout: actions from the current policy, a reward that prefers actions
    /// near a target, values from the current value net.
    fn rollout(ppo: &Ppo, rng: &mut ChaCha8Rng) -> RolloutBuffer {
        crate::synthetic::synthetic_rollout(ppo, rng, 50, |a, _| {
            -a.iter().map(|x| (x - 0.5).powi(2)).sum::<f32>()
        })
    }

    fn small() -> PpoConfig {
        PpoConfig {
            n_envs: 2,
            n_steps: 256,
            n_epochs: 4,
            // A bandit: every step's return is its own reward.
            gamma: 0.0,
            seed: 5,
            ..PpoConfig::default()
        }
    }

    #[test]
    fn quadgains_kernels_give_matrixmultiplys_update_bits() {
        // protocol::gemm's kernel and fused stores vs nalgebra/matrixmultiply and the separate
        // passes, over whole updates (minibatches of 64 and 512, one and two threads).
        let run = |own: bool, batch_size: usize, threads: usize| {
            quadgain_protocol::gemm::set_own_kernel(own);
            let mut ppo = Ppo::new(PpoConfig {
                batch_size,
                ..small()
            })
            .expect("valid config");
            ppo.set_threads(threads);
            let mut rng = ChaCha8Rng::seed_from_u64(11);
            for _ in 0..2 {
                let buf = rollout(&ppo, &mut rng);
                ppo.update(&buf);
            }
            quadgain_protocol::gemm::set_own_kernel(true);
            let s = ppo.adam().state();
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            (bits(ppo.params()), bits(&s.m), bits(&s.v))
        };
        for (batch, threads) in [(64, 1), (512, 2)] {
            let ours = run(true, batch, threads);
            let theirs = run(false, batch, threads);
            assert!(ours == theirs, "batch {batch}, {threads} thread(s)");
        }
    }

    #[test]
    fn a_last_minibatch_of_one_to_five_samples_trains_on_one_thread_and_two() {
        // The backward pass of a minibatch of ≤ 5 samples takes the small-shape path of
        // protocol::gemm with a transposed W: nalgebra's own small path wrote out of bounds
        // there (a segfault, or a corrupted heap and non-finite weights). Every remainder 1..=5.
        let rollout_size = small().rollout_size();
        for rest in 1..=5 {
            // A minibatch size leaving `rest` samples for the last minibatch.
            let batch = (rest + 1..=rollout_size)
                .find(|b| rollout_size % b == rest)
                .expect("some minibatch size leaves each remainder 1..=5");
            for threads in [1, 2] {
                let mut ppo = Ppo::new(PpoConfig {
                    batch_size: batch,
                    ..small()
                })
                .expect("valid config");
                ppo.set_threads(threads);
                let mut rng = ChaCha8Rng::seed_from_u64(3);
                let buf = rollout(&ppo, &mut rng);
                ppo.update(&buf);
                assert!(
                    ppo.params().iter().all(|p| p.is_finite()),
                    "batch {batch} (last minibatch {rest}), {threads} thread(s)"
                );
            }
        }
    }

    #[test]
    fn wide_simd_gives_bit_identical_updates() {
        // The forward, backward and Adam loops compiled for AVX2 (where the CPU has it) vs
        // the baseline SSE2 build of the same loops: every bit of the state must agree.
        let run = |wide: bool| {
            quadgain_protocol::mlp::set_wide_simd(wide);
            let mut ppo = Ppo::new(small()).expect("valid config");
            let mut rng = ChaCha8Rng::seed_from_u64(9);
            let mut stats = Vec::new();
            for _ in 0..2 {
                let buf = rollout(&ppo, &mut rng);
                stats.push(ppo.update(&buf));
            }
            quadgain_protocol::mlp::set_wide_simd(true);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let s = ppo.adam().state();
            (bits(ppo.params()), bits(&s.m), bits(&s.v), stats)
        };
        let (narrow, wide) = (run(false), run(true));
        assert_eq!(narrow.3, wide.3, "statistics differ");
        assert!(narrow.0 == wide.0, "parameters differ");
        assert!(
            narrow.1 == wide.1 && narrow.2 == wide.2,
            "Adam moments differ"
        );
    }

    #[test]
    fn a_skipped_update_advances_the_version_and_changes_nothing_else() {
        let mut ppo = Ppo::new(small()).expect("valid config");
        let (params, step) = (ppo.params().to_vec(), ppo.adam().state().step);
        ppo.skip_update_for_bench();
        ppo.skip_update_for_bench();
        assert_eq!(ppo.policy_version(), 2);
        assert_eq!(ppo.params(), &params[..]);
        assert_eq!(ppo.adam().state().step, step);
        assert_eq!(ppo.checkpoint(0).header.update_index, 2);
    }

    #[test]
    fn two_threads_give_bit_identical_updates() {
        let mut a = Ppo::new(small()).expect("valid config");
        let mut b = Ppo::new(small()).expect("valid config");
        b.set_threads(2);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for _ in 0..3 {
            let buf = rollout(&a, &mut rng);
            let (sa, sb) = (a.update(&buf), b.update(&buf));
            assert_eq!(sa, sb, "statistics differ");
            let differing = a
                .params()
                .iter()
                .zip(b.params())
                .filter(|(x, y)| x.to_bits() != y.to_bits())
                .count();
            assert_eq!(differing, 0, "{differing} parameters differ");
        }
    }

    #[test]
    fn update_improves_a_bandit_and_logs_sane_stats() {
        let mut ppo = Ppo::new(small()).expect("valid config");
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut first = None;
        let mut last = None;
        for _ in 0..15 {
            let b = rollout(&ppo, &mut rng);
            let mean_r = b.rewards.iter().map(|&r| f64::from(r)).sum::<f64>() / b.len() as f64;
            first.get_or_insert(mean_r);
            last = Some(mean_r);
            let s = ppo.update(&b);
            assert!(s.approx_kl.is_finite() && s.approx_kl >= 0.0, "{s:?}");
            assert!((0.0..=1.0).contains(&s.clip_fraction));
            assert!(s.value_loss >= 0.0 && s.std > 0.0);
            assert_eq!(s.learning_rate, 3e-4);
        }
        // Reward −Σ(a − 0.5)², E = Σ σ² + (μ − 0.5)² = 7.5 at init (σ = 1, μ ≈ 0): the mean
        // moves towards 0.5 and σ shrinks (by at most lr per Adam step in log σ).
        let (first, last) = (first.unwrap_or_default(), last.unwrap_or_default());
        println!("mean reward {first} → {last}");
        assert!(last > first + 1.0, "mean reward {first} → {last}");
        assert_eq!(ppo.policy_version(), 15);
        assert_eq!(ppo.adam().state().step, 15 * 4 * (512 / 64));
    }

    #[test]
    fn checkpoint_resume_is_bit_identical() {
        let mut a = Ppo::new(small()).expect("valid config");
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let b1 = rollout(&a, &mut rng);
        a.update(&b1);
        let ckpt = a.checkpoint(512);
        let mut b = Ppo::from_checkpoint(&ckpt).expect("own checkpoint");
        assert_eq!(b.policy_version(), 1);
        let b2 = rollout(&a, &mut rng);
        let sa = a.update(&b2);
        let sb = b.update(&b2);
        assert_eq!(a.params(), b.params(), "resumed learner diverged");
        assert_eq!(sa, sb);
        let mut bad = ckpt.clone();
        bad.header.run_config = "{\"gamma\": 3.0}".into();
        assert!(
            matches!(Ppo::from_checkpoint(&bad), Err(PpoError::Config(e)) if e.field == "gamma")
        );
    }
}
