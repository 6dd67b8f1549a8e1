//! The PPO loss of one minibatch (forward part), generic over float; see `backward` for its
//! gradient and the forward and backward passes together.
//!
//! Exactly Stable-Baselines3's `PPO.train` inner loop:
//!
//! ```text
//! Â      = (A − mean A) / (std₁ A + 1e-8)            (per minibatch, ddof = 1; if enabled, n > 1)
//! log π  = Σᵢ −(aᵢ − μᵢ)²/(2σᵢ²) − log σᵢ − ½ ln 2π    (σ = exp(log_std), a unclipped)
//! r      = exp(log π − log π_old)
//! L_pg   = −mean(w·min(r·Â, clip(r, 1 − ε, 1 + ε)·Â))      (w = 1 but for lagged samples)
//! L_v    = mean((R − V)²)                              (no value clipping)
//! L_ent  = −mean(H),  H = Σᵢ ½ + ½ ln 2π + log σᵢ
//! L      = L_pg + ent_coef·L_ent + vf_coef·L_v
//! ```

use nalgebra::{DMatrix, DMatrixView};
use quadgain_protocol::layout::{HIDDEN, LAYOUT, MlpLayout};
use quadgain_protocol::mlp::{BatchScratch, Float, HALF_LN_2PI, MlpActivations, entropy, log_std};
use quadgain_protocol::{ACT_DIM, OBS_DIM};

/// Loss coefficients.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossCoefs<T> {
    /// Clip range ε of the ratio.
    pub clip_range: T,
    /// Coefficient of the value loss.
    pub vf_coef: T,
    /// Coefficient of the entropy loss.
    pub ent_coef: T,
    /// Normalise advantages per minibatch.
    pub normalize_advantage: bool,
}

/// One minibatch in the layout the loss reads; storage for up to `capacity` samples.
#[derive(Debug, Clone)]
pub struct Minibatch<T> {
    /// Observations back to back, `6·len` used.
    pub obs: Vec<T>,
    /// Unclipped actions as sampled, `6·len` used.
    pub actions: Vec<T>,
    /// Behaviour log-probabilities of the actions (the proximal policy's for lagged samples).
    pub old_log_prob: Vec<T>,
    /// Importance weights of the surrogate terms (1 unless the sample is lagged).
    pub weights: Vec<T>,
    /// Advantages (not normalised).
    pub advantages: Vec<T>,
    /// Returns `A + V_old`, the value targets.
    pub returns: Vec<T>,
    len: usize,
}

impl<T: Float> Minibatch<T> {
    /// Zeroed storage for up to `capacity` samples, with `len = capacity`.
    pub fn new(capacity: usize) -> Self {
        Self {
            obs: vec![T::zero(); capacity * OBS_DIM],
            actions: vec![T::zero(); capacity * ACT_DIM],
            old_log_prob: vec![T::zero(); capacity],
            weights: vec![T::one(); capacity],
            advantages: vec![T::zero(); capacity],
            returns: vec![T::zero(); capacity],
            len: capacity,
        }
    }

    /// Samples in use.
    pub fn len(&self) -> usize {
        self.len
    }

    /// `true` if no sample is in use.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Largest `len`.
    pub fn capacity(&self) -> usize {
        self.returns.len()
    }

    /// Sets the number of samples in use.
    ///
    /// # Panics
    /// If `len > capacity`.
    pub fn set_len(&mut self, len: usize) {
        assert!(len <= self.capacity(), "minibatch len {len} > capacity");
        self.len = len;
    }
}

/// The loss terms of one minibatch, named as SB3 logs them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossTerms<T> {
    /// `L_pg`, the clipped surrogate (negated).
    pub policy_loss: T,
    /// `L_v`, mean squared value error (before `vf_coef`).
    pub value_loss: T,
    /// `L_ent = −mean(entropy)` (before `ent_coef`).
    pub entropy_loss: T,
    /// The total loss `L` that is differentiated.
    pub loss: T,
    /// `mean((r − 1) − log r)`.
    pub approx_kl: T,
    /// Fraction of samples with `|r − 1| > ε`.
    pub clip_fraction: T,
}

/// Preallocated buffers for the loss and its gradient on minibatches of up to `capacity`.
#[derive(Debug, Clone)]
pub struct LossWorkspace<T: Float> {
    pub(crate) fwd: BatchScratch<T>,
    pub(crate) adv: Vec<T>,
    pub(crate) log_ratio: Vec<T>,
    pub(crate) ratio: Vec<T>,
    pub(crate) d_mean: DMatrix<T>,
    pub(crate) d_value: DMatrix<T>,
    /// The policy network's backward product where the fused kernel does not apply (`f64`,
    /// a CPU without AVX2 + FMA, matrixmultiply on); otherwise each hidden layer's gradient is
    /// computed in place of its activations (`backward::mlp_backward`).
    pub(crate) scratch: DMatrix<T>,
    /// The value network's (its own, so both networks can run at once).
    pub(crate) scratch_v: DMatrix<T>,
}

impl<T: Float> LossWorkspace<T> {
    /// Buffers for minibatches of up to `capacity` samples.
    pub fn new(capacity: usize) -> Self {
        Self {
            fwd: BatchScratch::new(capacity),
            adv: vec![T::zero(); capacity],
            log_ratio: vec![T::zero(); capacity],
            ratio: vec![T::zero(); capacity],
            d_mean: DMatrix::zeros(ACT_DIM, capacity),
            d_value: DMatrix::zeros(1, capacity),
            scratch: DMatrix::zeros(HIDDEN, capacity),
            scratch_v: DMatrix::zeros(HIDDEN, capacity),
        }
    }

    /// Largest minibatch.
    pub fn capacity(&self) -> usize {
        self.adv.len()
    }

    /// The probability ratios `π/π_old` of the last [`LossWorkspace::forward`], per sample.
    pub fn ratios(&self) -> &[T] {
        &self.ratio
    }

    /// The value network's output for sample `j` of the last [`LossWorkspace::forward`].
    pub fn value_of(&self, j: usize) -> T {
        self.fwd.value.out[(0, j)]
    }

    /// Evaluates the loss of `mb` at `params`, keeping the intermediates that the backward
    /// pass of [`Self::loss_and_grad`] needs. Allocates nothing.
    ///
    /// # Panics
    /// If `mb.len()` exceeds the capacity or is 0, or `params.len() < N_PARAMS`.
    pub fn forward(
        &mut self,
        params: &[T],
        mb: &Minibatch<T>,
        coefs: &LossCoefs<T>,
    ) -> LossTerms<T> {
        let n = self.checked_len(mb);
        let p = policy_forward(
            &mut self.fwd.policy,
            &mut self.adv,
            &mut self.log_ratio,
            &mut self.ratio,
            params,
            mb,
            coefs,
        );
        let sq = value_forward(&mut self.fwd.value, &params[VALUE_START..], mb);
        combine_terms(p, sq, n, params, coefs)
    }

    /// `mb.len()`, checked to be in `1..=capacity`.
    pub(crate) fn checked_len(&self, mb: &Minibatch<T>) -> usize {
        let n = mb.len();
        assert!(
            n >= 1 && n <= self.capacity(),
            "minibatch of {n} vs capacity {}",
            self.capacity()
        );
        n
    }
}

/// Where the value network's parameters start: `params[..VALUE_START]` are the policy side's
/// (policy network and log_std), `params[VALUE_START..]` the value network's, so the two sides
/// can be handed one half each.
pub(crate) const VALUE_START: usize = LAYOUT.value.w1.offset;

/// The value network's layout within `params[VALUE_START..]`.
pub(crate) const VALUE_IN_HALF: MlpLayout = LAYOUT.value.shifted_down(VALUE_START);

/// The policy side's forward results: the summed surrogate, KL terms and clipped count.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PolicySums<T> {
    surr: T,
    kl: T,
    clipped: usize,
}

/// Policy network forward, advantage normalisation, ratios and surrogate sums; keeps what the
/// policy backward pass needs in `act`, `adv`, `log_ratio`, `ratio`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn policy_forward<T: Float>(
    act: &mut MlpActivations<T>,
    adv: &mut [T],
    log_ratio: &mut [T],
    ratio: &mut [T],
    params: &[T],
    mb: &Minibatch<T>,
    coefs: &LossCoefs<T>,
) -> PolicySums<T> {
    let n = mb.len();
    let nt = T::of_f64(n as f64);
    let x = DMatrixView::from_slice(&mb.obs[..n * OBS_DIM], OBS_DIM, n);
    act.forward(&LAYOUT.policy, params, &x);
    // Advantage normalisation (torch: std is the sample std, ddof = 1).
    let adv = &mut adv[..n];
    adv.copy_from_slice(&mb.advantages[..n]);
    if coefs.normalize_advantage && n > 1 {
        let mean = adv.iter().fold(T::zero(), |s, &a| s + a) / nt;
        let var = adv
            .iter()
            .fold(T::zero(), |s, &a| s + (a - mean) * (a - mean))
            / T::of_f64((n - 1) as f64);
        let denom = var.sqrt() + T::of_f64(1e-8);
        for a in adv.iter_mut() {
            *a = (*a - mean) / denom;
        }
    }
    // The decoupled objective's importance weights w·min(r·Â, clip(r)·Â) = min(r·wÂ,
    // clip(r)·wÂ) for w > 0: folded into Â after its normalisation (× 1 changes no bit).
    for (a, &w) in adv.iter_mut().zip(&mb.weights[..n]) {
        *a *= w;
    }

    let ls = log_std(params);
    let mut inv_var = [T::zero(); ACT_DIM];
    let mut log_norm = T::zero();
    for i in 0..ACT_DIM {
        inv_var[i] = (-(ls[i] + ls[i])).exp();
        log_norm += ls[i] + T::of_f64(HALF_LN_2PI);
    }
    let half = T::of_f64(0.5);
    let eps = coefs.clip_range;
    let (lo, hi) = (T::one() - eps, T::one() + eps);
    let means = &act.out;
    let (mut surr, mut kl, mut clipped) = (T::zero(), T::zero(), 0usize);
    for j in 0..n {
        let a = &mb.actions[j * ACT_DIM..(j + 1) * ACT_DIM];
        let mut quad = T::zero();
        for i in 0..ACT_DIM {
            let d = a[i] - means[(i, j)];
            quad += d * d * inv_var[i];
        }
        let log_prob = -half * quad - log_norm;
        let lr = log_prob - mb.old_log_prob[j];
        let r = lr.exp();
        log_ratio[j] = lr;
        ratio[j] = r;
        let s1 = r * adv[j];
        let s2 = r.clamp(lo, hi) * adv[j];
        surr += s1.min(s2);
        kl += (r - T::one()) - lr;
        if (r - T::one()).abs() > eps {
            clipped += 1;
        }
    }
    PolicySums { surr, kl, clipped }
}

/// Value network forward from its parameters `value_params` (`params[VALUE_START..]`);
/// returns `Σ (R − V)²` and keeps the activations in `act`.
pub(crate) fn value_forward<T: Float>(
    act: &mut MlpActivations<T>,
    value_params: &[T],
    mb: &Minibatch<T>,
) -> T {
    let n = mb.len();
    let x = DMatrixView::from_slice(&mb.obs[..n * OBS_DIM], OBS_DIM, n);
    act.forward(&VALUE_IN_HALF, value_params, &x);
    let values = &act.out;
    let mut sq = T::zero();
    for j in 0..n {
        let e = mb.returns[j] - values[(0, j)];
        sq += e * e;
    }
    sq
}

/// The loss terms of a minibatch of `n` from the sums of both networks' forward passes.
pub(crate) fn combine_terms<T: Float>(
    p: PolicySums<T>,
    sq: T,
    n: usize,
    params: &[T],
    coefs: &LossCoefs<T>,
) -> LossTerms<T> {
    let nt = T::of_f64(n as f64);
    let ls = log_std(params);
    let policy_loss = -p.surr / nt;
    let value_loss = sq / nt;
    let entropy_loss = -entropy(ls);
    LossTerms {
        policy_loss,
        value_loss,
        entropy_loss,
        loss: policy_loss + coefs.ent_coef * entropy_loss + coefs.vf_coef * value_loss,
        approx_kl: p.kl / nt,
        clip_fraction: T::of_f64(p.clipped as f64) / nt,
    }
}
