//! Hand-written gradient of the PPO loss (see `loss`) with respect to every parameter.
//!
//! Per sample `j` (n samples), with `u = (a − μ)/σ²` and `σ² = exp(2·log_std)`:
//!
//! ```text
//! ∂L/∂log π_j = −(1/n)·r_j·Â_j   if r_j·Â_j ≤ clip(r_j)·Â_j (the unclipped term is the min)
//!             = 0                 otherwise (clipped: constant in the parameters)
//! ∂L/∂μ_ij    = ∂L/∂log π_j · u_ij
//! ∂L/∂log σ_i = Σ_j ∂L/∂log π_j · ((a_ij − μ_ij)²/σ_i² − 1) − ent_coef
//! ∂L/∂V_j     = −vf_coef · 2(R_j − V_j)/n
//! ```
//!
//! then back through each MLP (`Y = W·X + b`, `h = tanh z`, `tanh' = 1 − h²`):
//! `∂W = G·Xᵀ`, `∂b = G·1`, `∂X = Wᵀ·G`. The products go through `quadgain_protocol::gemm`
//! on transposed strided views (no copies of the activations): matrixmultiply's bits without
//! its packing, for all layers wider than five rows.
//!
//! [`LossWorkspace::loss_and_grad`] and [`LossWorkspace::loss_and_grad_parallel`] (both
//! networks at once) run `loss`'s forward pass and this one on a minibatch.

use nalgebra::{DMatrix, DMatrixViewMut, Dyn, MatrixView};
use quadgain_protocol::gemm::{Fused, gemm, gemm_fused};
use quadgain_protocol::layout::{Group, HIDDEN, LAYOUT, MlpLayout, N_PARAMS};
use quadgain_protocol::mlp::{Float, MlpActivations, log_std};
use quadgain_protocol::{ACT_DIM, OBS_DIM};

use crate::loss::{
    LossCoefs, LossTerms, LossWorkspace, Minibatch, VALUE_IN_HALF, VALUE_START, combine_terms,
    policy_forward, value_forward,
};
use crate::two_core::TwoCore;

/// A strided view of the transpose of the `rows × cols` column-major matrix in `data`.
type TView<'a, T> = MatrixView<'a, T, Dyn, Dyn, Dyn, Dyn>;

fn transposed<T: Float>(data: &[T], rows: usize, cols: usize) -> TView<'_, T> {
    MatrixView::from_slice_with_strides_generic(
        &data[..rows * cols],
        Dyn(cols),
        Dyn(rows),
        Dyn(rows),
        Dyn(1),
    )
}

/// The slice of `grad` holding group `g` (`g`'s layout is that of the slice).
fn at<'a, T>(grad: &'a mut [T], g: &Group) -> &'a mut [T] {
    &mut grad[g.range()]
}

fn grad_view<'a, T: Float>(grad: &'a mut [T], g: &Group) -> DMatrixViewMut<'a, T> {
    DMatrixViewMut::from_slice(at(grad, g), g.rows, g.cols)
}

/// `∂b = Σ_j G[:, j]` into `grad[b]`, for `G` stored column-major in `g` (`out.len()` rows):
/// each element summed over `j` in order, over contiguous columns so that it vectorises.
fn bias_grad<T: Float>(g: &[T], out: &mut [T]) {
    out.fill(T::zero());
    for col in g.chunks_exact(out.len()) {
        for (o, &x) in out.iter_mut().zip(col) {
            *o += x;
        }
    }
}

/// `h ← G ⊙ (1 − h²)`: the gradient `G` through a `tanh` layer, in place of its output `h`.
fn through_tanh<T: Float>(h: &mut DMatrix<T>, g: &DMatrix<T>, n: usize) {
    let len = HIDDEN * n;
    for (hv, &gv) in h.as_mut_slice()[..len].iter_mut().zip(&g.as_slice()[..len]) {
        *hv = gv * (T::one() - *hv * *hv);
    }
}

/// `h ← (Wᵀ·G) ⊙ (1 − h²)`: the gradient through a `tanh` layer written in place of its output
/// `h`, and its bias gradient `∂b = Σ_j h[:, j]` after. In one pass where `gemm_fused` applies
/// (`f32` on an AVX2 + FMA CPU), else the product into `scratch`, [`through_tanh`] and
/// [`bias_grad`]; the same bits.
fn through_tanh_product<T: Float>(
    h: &mut DMatrix<T>,
    scratch: &mut DMatrix<T>,
    wt: &TView<'_, T>,
    g: &MatrixView<'_, T, Dyn, Dyn, nalgebra::U1, Dyn>,
    b_grad: &mut [T],
    n: usize,
) {
    let fused = Fused {
        tanh_grad_in_place: true,
        column_sums: Some(&mut *b_grad),
        ..Fused::default()
    };
    if gemm_fused(&mut h.columns_mut(0, n), wt, g, fused) {
        return;
    }
    gemm(&mut scratch.columns_mut(0, n), wt, g, T::zero());
    through_tanh(h, scratch, n);
    bias_grad(&h.as_slice()[..HIDDEN * n], b_grad);
}

/// Back-propagates `d_out` (`out × n`, ∂L/∂output) through one MLP, writing the gradients of
/// all six groups of `net` into `grad`. `params` and `grad` are the same part of the parameter
/// and gradient vectors, `net` its layout (so the two networks can work on their own halves at
/// the same time). The gradients through the hidden layers are written in place of their
/// activations `act.h2` and `act.h1`, which it consumes; `scratch` (`64 × n`) serves where the
/// fused kernel does not apply.
#[allow(clippy::too_many_arguments)]
fn mlp_backward<T: Float>(
    net: &MlpLayout,
    params: &[T],
    x: &[T],
    act: &mut MlpActivations<T>,
    d_out: &DMatrix<T>,
    scratch: &mut DMatrix<T>,
    n: usize,
    grad: &mut [T],
) {
    quadgain_protocol::mlp::with_wide_simd(
        #[inline(always)]
        || mlp_backward_here(net, params, x, act, d_out, scratch, n, grad),
    )
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn mlp_backward_here<T: Float>(
    net: &MlpLayout,
    params: &[T],
    x: &[T],
    act: &mut MlpActivations<T>,
    d_out: &DMatrix<T>,
    scratch: &mut DMatrix<T>,
    n: usize,
    grad: &mut [T],
) {
    let out = net.output();
    let d_out_n = d_out.columns(0, n);

    // Output layer: ∂W3 = G·h2ᵀ, ∂b3 = G·1, then ∂z2 = (W3ᵀ·G) ⊙ (1 − h2²) in h2's place.
    bias_grad(&d_out.as_slice()[..out * n], at(grad, &net.b3));
    if out > 5 {
        gemm(
            &mut grad_view(grad, &net.w3),
            &d_out_n,
            &transposed(act.h2.as_slice(), HIDDEN, n),
            T::zero(),
        );
        let w3t = transposed(&params[net.w3.range()], out, HIDDEN);
        through_tanh_product(&mut act.h2, scratch, &w3t, &d_out_n, at(grad, &net.b2), n);
    } else {
        // One-row head: a dot product per weight and an outer product (nalgebra would take
        // its slow per-column path for these shapes anyway).
        assert_eq!(out, 1, "heads of 2..=5 outputs are not used");
        let g = &d_out.as_slice()[..n];
        let gw = at(grad, &net.w3);
        gw.fill(T::zero());
        for (j, &gj) in g.iter().enumerate() {
            for (w, &h) in gw
                .iter_mut()
                .zip(&act.h2.as_slice()[j * HIDDEN..(j + 1) * HIDDEN])
            {
                *w += gj * h;
            }
        }
        // `(W3ᵀ·g) ⊙ (1 − h2²)` element by element, each `h` read before it is replaced.
        let w3 = &params[net.w3.range()];
        for (j, &gj) in g.iter().enumerate() {
            for (h, &w) in act.h2.as_mut_slice()[j * HIDDEN..(j + 1) * HIDDEN]
                .iter_mut()
                .zip(w3)
            {
                *h = w * gj * (T::one() - *h * *h);
            }
        }
        bias_grad(&act.h2.as_slice()[..HIDDEN * n], at(grad, &net.b2));
    }

    // Second layer (∂b2 is done): ∂W2 = ∂z2·h1ᵀ, then ∂z1 in h1's place.
    let dz2 = act.h2.columns(0, n);
    gemm(
        &mut grad_view(grad, &net.w2),
        &dz2,
        &transposed(act.h1.as_slice(), HIDDEN, n),
        T::zero(),
    );
    let w2t = transposed(&params[net.w2.range()], HIDDEN, HIDDEN);
    through_tanh_product(&mut act.h1, scratch, &w2t, &dz2, at(grad, &net.b1), n);

    // First layer (∂b1 is done; the input gradient is not needed).
    let dz1 = act.h1.columns(0, n);
    gemm(
        &mut grad_view(grad, &net.w1),
        &dz1,
        &transposed(x, OBS_DIM, n),
        T::zero(),
    );
}

impl<T: Float> LossWorkspace<T> {
    /// The gradient of the loss evaluated by the last [`Self::forward`] (same `params`, `mb`
    /// and `coefs`), written to `grad` (`N_PARAMS` long, every element overwritten).
    /// Allocates nothing. It consumes that forward pass's hidden activations (the gradients
    /// through them take their place), so each call needs a forward pass of its own: outside
    /// the crate only [`Self::loss_and_grad`] pairs them.
    ///
    /// # Panics
    /// If `grad.len() < N_PARAMS` or `mb` is larger than the last forward pass's.
    pub(crate) fn backward(
        &mut self,
        params: &[T],
        mb: &Minibatch<T>,
        coefs: &LossCoefs<T>,
        grad: &mut [T],
    ) {
        let (g_policy, g_value) = grad[..N_PARAMS].split_at_mut(VALUE_START);
        policy_backward(
            &mut self.fwd.policy,
            &self.adv,
            &self.ratio,
            &mut self.d_mean,
            &mut self.scratch,
            params,
            mb,
            coefs,
            g_policy,
        );
        value_backward(
            &mut self.fwd.value,
            &mut self.d_value,
            &mut self.scratch_v,
            &params[VALUE_START..],
            mb,
            coefs,
            g_value,
        );
    }

    /// [`Self::forward`] then the backward pass (which consumes the forward pass's hidden
    /// activations): the loss and its gradient (written to `grad`, every element overwritten).
    pub fn loss_and_grad(
        &mut self,
        params: &[T],
        mb: &Minibatch<T>,
        coefs: &LossCoefs<T>,
        grad: &mut [T],
    ) -> LossTerms<T> {
        let terms = self.forward(params, mb, coefs);
        self.backward(params, mb, coefs, grad);
        terms
    }

    /// The same loss and gradient, bit for bit, with the policy side (network and log_std,
    /// forward and backward) on this core and the value network on `two_core`'s helper: the
    /// two share nothing but the read-only inputs, and each reads and writes its own half of
    /// `params` and `grad` (split at `LAYOUT.value.w1.offset`).
    ///
    /// Before its forward pass each side calls its `before` closure with its half of `params`
    /// (mutable) and of `grad` (the previous gradient, still there): so the previous
    /// minibatch's optimiser step can be applied half by half inside this one fork instead of
    /// a fork of its own. After its gradient each side calls its `after` closure with its
    /// half of the new gradient; their results come back beside the loss terms.
    #[allow(clippy::too_many_arguments)]
    pub fn loss_and_grad_parallel<P, V, AP, AV, RP, RV>(
        &mut self,
        two_core: &mut TwoCore,
        params: &mut [T],
        mb: &Minibatch<T>,
        coefs: &LossCoefs<T>,
        grad: &mut [T],
        before_policy: P,
        before_value: V,
        after_policy: AP,
        after_value: AV,
    ) -> (LossTerms<T>, RP, RV)
    where
        T: Send + Sync,
        P: FnOnce(&mut [T], &[T]) + Send,
        V: FnOnce(&mut [T], &[T]) + Send,
        AP: FnOnce(&[T]) -> RP + Send,
        AV: FnOnce(&[T]) -> RV + Send,
        RP: Send,
        RV: Send,
    {
        let n = self.checked_len(mb);
        let (g_policy, g_value) = grad[..N_PARAMS].split_at_mut(VALUE_START);
        let (p_policy, p_value) = params[..N_PARAMS].split_at_mut(VALUE_START);
        let (fwd_p, fwd_v) = (&mut self.fwd.policy, &mut self.fwd.value);
        let (adv, log_ratio, ratio) = (&mut self.adv, &mut self.log_ratio, &mut self.ratio);
        let (d_mean, scratch) = (&mut self.d_mean, &mut self.scratch);
        let (d_value, scratch_v) = (&mut self.d_value, &mut self.scratch_v);
        let ((p, rp), (sq, rv)) = two_core.join(
            || {
                before_policy(p_policy, g_policy);
                let p_policy = &*p_policy;
                let p = policy_forward(fwd_p, adv, log_ratio, ratio, p_policy, mb, coefs);
                policy_backward(
                    fwd_p, adv, ratio, d_mean, scratch, p_policy, mb, coefs, g_policy,
                );
                (p, after_policy(g_policy))
            },
            || {
                before_value(p_value, g_value);
                let p_value = &*p_value;
                let sq = value_forward(fwd_v, p_value, mb);
                value_backward(fwd_v, d_value, scratch_v, p_value, mb, coefs, g_value);
                (sq, after_value(g_value))
            },
        );
        (combine_terms(p, sq, n, params, coefs), rp, rv)
    }
}

/// Gradient of the policy side (surrogate and entropy) w.r.t. the policy network and log_std,
/// written to `grad`: the parameters `0..LAYOUT.value.w1.offset`. Reads what
/// [`crate::loss::policy_forward`] left in `act`, `adv` and `ratio`, and consumes `act`'s hidden
/// activations (see [`mlp_backward`]).
#[allow(clippy::too_many_arguments)]
pub(crate) fn policy_backward<T: Float>(
    act: &mut MlpActivations<T>,
    adv: &[T],
    ratio: &[T],
    d_mean: &mut DMatrix<T>,
    scratch: &mut DMatrix<T>,
    params: &[T],
    mb: &Minibatch<T>,
    coefs: &LossCoefs<T>,
    grad: &mut [T],
) {
    let n = mb.len();
    let nt = T::of_f64(n as f64);
    let ls = log_std(params);
    let mut inv_var = [T::zero(); ACT_DIM];
    for i in 0..ACT_DIM {
        inv_var[i] = (-(ls[i] + ls[i])).exp();
    }
    let (lo, hi) = (T::one() - coefs.clip_range, T::one() + coefs.clip_range);

    // Policy head: ∂L/∂μ into d_mean, ∂L/∂log σ accumulated directly.
    let mut g_ls = [T::zero(); ACT_DIM];
    {
        let means = &act.out;
        for j in 0..n {
            let (r, adv) = (ratio[j], adv[j]);
            let unclipped_is_min = r * adv <= r.clamp(lo, hi) * adv;
            let d_logp = if unclipped_is_min {
                -(r * adv) / nt
            } else {
                T::zero()
            };
            let a = &mb.actions[j * ACT_DIM..(j + 1) * ACT_DIM];
            for i in 0..ACT_DIM {
                let d = a[i] - means[(i, j)];
                d_mean[(i, j)] = d_logp * d * inv_var[i];
                g_ls[i] += d_logp * (d * d * inv_var[i] - T::one());
            }
        }
    }
    for (g, &gl) in grad[LAYOUT.log_std.range()].iter_mut().zip(&g_ls) {
        // ∂(ent_coef·L_ent)/∂log σ_i = ent_coef·(−1).
        *g = gl - coefs.ent_coef;
    }
    let x = &mb.obs[..n * OBS_DIM];
    mlp_backward(&LAYOUT.policy, params, x, act, d_mean, scratch, n, grad);
}

/// Gradient of `vf_coef·L_v` w.r.t. the value network, from its parameters `value_params`
/// (`params[VALUE_START..]`) into `grad`, the same half of the gradient. Reads the activations
/// [`crate::loss::value_forward`] left, and consumes the hidden ones (see [`mlp_backward`]).
#[allow(clippy::too_many_arguments)]
pub(crate) fn value_backward<T: Float>(
    act: &mut MlpActivations<T>,
    d_value: &mut DMatrix<T>,
    scratch: &mut DMatrix<T>,
    value_params: &[T],
    mb: &Minibatch<T>,
    coefs: &LossCoefs<T>,
    grad: &mut [T],
) {
    let n = mb.len();
    let nt = T::of_f64(n as f64);
    // Value head: ∂(vf_coef·L_v)/∂V_j.
    let two = T::one() + T::one();
    for j in 0..n {
        let e = mb.returns[j] - act.out[(0, j)];
        d_value[(0, j)] = -coefs.vf_coef * two * e / nt;
    }
    let x = &mb.obs[..n * OBS_DIM];
    mlp_backward(
        &VALUE_IN_HALF,
        value_params,
        x,
        act,
        d_value,
        scratch,
        n,
        grad,
    );
}

#[cfg(test)]
mod tests {
    //! Central finite differences in f64 against the hand-written gradient.
    use super::*;
    use quadgain_protocol::layout::N_PARAMS;
    use quadgain_protocol::mlp::{ForwardScratch, log_prob, policy_mean};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::StandardNormal;

    const N: usize = 64;

    /// Parameters like a policy some way into training: orthogonal init, then perturbed so
    /// the policy head and log_std are not at their special initial values.
    fn params(rng: &mut ChaCha8Rng) -> Vec<f64> {
        let p32 = crate::init::init_params(rng, 0.0);
        p32.iter()
            .map(|&x| f64::from(x) + 0.05 * rng.sample::<f64, _>(StandardNormal))
            .collect()
    }

    /// A minibatch whose ratios spread over [0.55, 1.45], none within 0.02 of a clip edge,
    /// with advantages of both signs, so every branch of the clipped surrogate occurs.
    fn minibatch(p: &[f64], rng: &mut ChaCha8Rng) -> Minibatch<f64> {
        let mut mb = Minibatch::<f64>::new(N);
        let mut s = ForwardScratch::new();
        for j in 0..N {
            let mut o = [0.0; 6];
            for v in &mut o {
                *v = rng.sample::<f64, _>(StandardNormal);
            }
            let mut mean = [0.0; 6];
            policy_mean(p, &o, &mut s, &mut mean);
            let mut a = [0.0; 6];
            for (i, v) in a.iter_mut().enumerate() {
                *v = mean[i] + log_std(p)[i].exp() * rng.sample::<f64, _>(StandardNormal);
            }
            let ratio = loop {
                let r: f64 = rng.random_range(0.55..1.45);
                if (r - 0.8).abs() > 0.02 && (r - 1.2).abs() > 0.02 {
                    break r;
                }
            };
            mb.obs[j * 6..(j + 1) * 6].copy_from_slice(&o);
            mb.actions[j * 6..(j + 1) * 6].copy_from_slice(&a);
            mb.old_log_prob[j] = log_prob(&a, &mean, log_std(p)) - ratio.ln();
            mb.advantages[j] = rng.sample::<f64, _>(StandardNormal) * 2.0 + 0.3;
            mb.returns[j] = rng.sample::<f64, _>(StandardNormal);
        }
        mb
    }

    fn coefs() -> LossCoefs<f64> {
        LossCoefs {
            clip_range: 0.2,
            vf_coef: 0.5,
            ent_coef: 0.01,
            normalize_advantage: true,
        }
    }

    /// Wrong gradients that the check must catch, proving that it can fail. The production
    /// gradient has no hook for them: [`break_gradient`] makes each one from the outside.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    enum Fault {
        /// The correct gradient.
        None,
        /// Pass the surrogate's gradient through clipped samples too.
        IgnoreClip,
        /// Forget the entropy term's gradient on log_std.
        DropEntropy,
        /// Use `−(R − V)/n` instead of `−2(R − V)/n` for the value loss.
        ValueHalf,
        /// Use `1 − h` instead of `1 − h²` as tanh's derivative in the first hidden layer.
        TanhDerivative,
    }

    /// Overwrites `grad` (the correct gradient at the last forward pass of `ws`) with the wrong
    /// one of `fault`. The first three are the backward pass run with coefficients that drop
    /// one factor of the derivative (nothing is clipped with an infinite clip range; no
    /// entropy term without `ent_coef`; half of `vf_coef` is `1·(R − V)` for `2·(R − V)`), while
    /// the forward pass, and so the loss the check differentiates, keeps `c`. The last one
    /// redoes both networks' first layers from `∂L/∂z2` with `1 − h1` for `tanh'`.
    fn break_gradient(
        ws: &mut LossWorkspace<f64>,
        fault: Fault,
        p: &[f64],
        mb: &Minibatch<f64>,
        c: &LossCoefs<f64>,
        grad: &mut [f64],
    ) {
        let wrong = match fault {
            Fault::None => return,
            Fault::IgnoreClip => LossCoefs {
                clip_range: f64::INFINITY,
                ..*c
            },
            Fault::DropEntropy => LossCoefs {
                ent_coef: 0.0,
                ..*c
            },
            Fault::ValueHalf => LossCoefs {
                vf_coef: c.vf_coef / 2.0,
                ..*c
            },
            Fault::TanhDerivative => {
                // The backward pass left `∂L/∂z2` in place of `h2`; `h1` comes from a
                // forward pass of its own.
                let mut fresh = LossWorkspace::<f64>::new(mb.len());
                fresh.forward(p, mb, c);
                let x = &mb.obs[..mb.len() * OBS_DIM];
                first_layer_with_tanh_prime_1_minus_h(
                    &LAYOUT.policy,
                    p,
                    x,
                    &fresh.fwd.policy.h1,
                    &ws.fwd.policy.h2,
                    mb.len(),
                    grad,
                );
                first_layer_with_tanh_prime_1_minus_h(
                    &LAYOUT.value,
                    p,
                    x,
                    &fresh.fwd.value.h1,
                    &ws.fwd.value.h2,
                    mb.len(),
                    grad,
                );
                return;
            }
        };
        // A backward pass consumes its forward pass's activations.
        ws.forward(p, mb, c);
        ws.backward(p, mb, &wrong, grad);
    }

    /// `∂W1`, `∂b1` of `net` into `grad` (the whole gradient vector) from `dz2 = ∂L/∂z2` (what
    /// the backward pass leaves in place of `h2`) and the forward pass's `h1`, with
    /// `∂z1 = (W2ᵀ·dz2) ⊙ (1 − h1)`.
    fn first_layer_with_tanh_prime_1_minus_h(
        net: &MlpLayout,
        p: &[f64],
        x: &[f64],
        h1: &DMatrix<f64>,
        dz2: &DMatrix<f64>,
        n: usize,
        grad: &mut [f64],
    ) {
        let w2 = &p[net.w2.range()];
        let mut dz1 = DMatrix::<f64>::zeros(HIDDEN, n);
        for j in 0..n {
            for r in 0..HIDDEN {
                let back: f64 = (0..HIDDEN).map(|k| w2[k + r * HIDDEN] * dz2[(k, j)]).sum();
                dz1[(r, j)] = back * (1.0 - h1[(r, j)]);
            }
        }
        for r in 0..HIDDEN {
            grad[net.b1.offset + r] = (0..n).map(|j| dz1[(r, j)]).sum();
            for col in 0..OBS_DIM {
                grad[net.w1.offset + r + col * HIDDEN] =
                    (0..n).map(|j| dz1[(r, j)] * x[j * OBS_DIM + col]).sum();
            }
        }
    }

    struct GroupError {
        name: &'static str,
        /// max |analytic − numeric| / max |numeric| over the group.
        rel: f64,
    }

    /// Central differences (h = 1e-6) for every parameter, compared group by group.
    /// The analytic gradient against central differences, group by group; `weighted` gives
    /// the samples importance weights spread over [0.5, 1.5) (the decoupled objective).
    fn check(weighted: bool, fault: Fault) -> Vec<GroupError> {
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let p = params(&mut rng);
        let mut mb = minibatch(&p, &mut rng);
        if weighted {
            for (j, w) in mb.weights.iter_mut().enumerate() {
                *w = 0.5 + j as f64 / N as f64;
            }
        }
        let c = coefs();
        let mut ws = LossWorkspace::<f64>::new(N);
        let mut grad = vec![f64::NAN; N_PARAMS];
        let terms = ws.loss_and_grad(&p, &mb, &c, &mut grad);
        break_gradient(&mut ws, fault, &p, &mb, &c, &mut grad);
        // The branches the check must cover are really present.
        let clipped = (0..N)
            .filter(|&j| {
                let (r, a) = (ws.ratio[j], ws.adv[j]);
                r * a > r.clamp(0.8, 1.2) * a
            })
            .count();
        assert!(
            (8..=N - 8).contains(&clipped),
            "{clipped} clipped samples of {N}"
        );
        assert!(terms.clip_fraction > 0.1);

        let h = 1e-6;
        let mut q = p.clone();
        let mut numeric = vec![0.0; N_PARAMS];
        for k in 0..N_PARAMS {
            q[k] = p[k] + h;
            let up = ws.forward(&q, &mb, &c).loss;
            q[k] = p[k] - h;
            let down = ws.forward(&q, &mb, &c).loss;
            q[k] = p[k];
            numeric[k] = (up - down) / (2.0 * h);
        }
        LAYOUT
            .groups()
            .iter()
            .map(|g| {
                let r = g.range();
                let scale = numeric[r.clone()]
                    .iter()
                    .fold(0.0f64, |m, x| m.max(x.abs()));
                let err = r
                    .clone()
                    .fold(0.0f64, |m, k| m.max((grad[k] - numeric[k]).abs()));
                assert!(scale > 0.0, "{}: zero gradient, nothing checked", g.name);
                GroupError {
                    name: g.name,
                    rel: err / scale,
                }
            })
            .collect()
    }

    #[test]
    fn gradient_matches_finite_differences_for_every_group() {
        for e in check(false, Fault::None) {
            println!("{:16} rel err {:.2e}", e.name, e.rel);
            assert!(e.rel < 1e-6, "{}: relative error {:.3e}", e.name, e.rel);
        }
    }

    #[test]
    fn gradient_of_the_weighted_objective_matches_finite_differences() {
        for e in check(true, Fault::None) {
            assert!(e.rel < 1e-6, "{}: relative error {:.3e}", e.name, e.rel);
        }
    }

    /// Weights of 2 double the surrogate and the policy network's gradient exactly (a
    /// power of two scales without rounding) and leave the value network's untouched.
    #[test]
    fn a_weight_of_two_doubles_the_surrogate_and_the_policy_gradient_exactly() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let p = params(&mut rng);
        let mut mb = minibatch(&p, &mut rng);
        let c = coefs();
        let mut ws = LossWorkspace::<f64>::new(N);
        let (mut g1, mut g2) = (vec![0.0; N_PARAMS], vec![0.0; N_PARAMS]);
        let t1 = ws.loss_and_grad(&p, &mb, &c, &mut g1);
        mb.weights.fill(2.0);
        let t2 = ws.loss_and_grad(&p, &mb, &c, &mut g2);
        assert_eq!(t2.policy_loss, 2.0 * t1.policy_loss);
        assert_eq!(t2.value_loss, t1.value_loss);
        assert_eq!(t2.clip_fraction, t1.clip_fraction);
        let net = LAYOUT.policy.w1.offset..LAYOUT.policy.b3.range().end;
        for k in net {
            assert_eq!(g2[k], 2.0 * g1[k], "policy parameter {k}");
        }
        for k in VALUE_START..N_PARAMS {
            assert_eq!(g2[k], g1[k], "value parameter {k}");
        }
    }

    #[test]
    fn gradient_check_catches_broken_gradients() {
        // Each fault must make the check fail in the groups it touches, and only there.
        let cases: [(Fault, &[&str]); 4] = [
            (
                Fault::IgnoreClip,
                &[
                    "policy.w1",
                    "policy.b1",
                    "policy.w2",
                    "policy.b2",
                    "policy.w3",
                    "policy.b3",
                    "policy.log_std",
                ],
            ),
            (Fault::DropEntropy, &["policy.log_std"]),
            (
                Fault::ValueHalf,
                &[
                    "value.w1", "value.b1", "value.w2", "value.b2", "value.w3", "value.b3",
                ],
            ),
            (
                Fault::TanhDerivative,
                &["policy.w1", "policy.b1", "value.w1", "value.b1"],
            ),
        ];
        for (fault, broken) in cases {
            for e in check(false, fault) {
                let fails = e.rel >= 1e-6;
                assert_eq!(
                    fails,
                    broken.contains(&e.name),
                    "{fault:?}: group {} rel err {:.3e}",
                    e.name,
                    e.rel
                );
            }
        }
    }

    #[test]
    fn f32_gradient_agrees_with_f64() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let p = params(&mut rng);
        let mb = minibatch(&p, &mut rng);
        let mut g64 = vec![0.0; N_PARAMS];
        LossWorkspace::<f64>::new(N).loss_and_grad(&p, &mb, &coefs(), &mut g64);

        let p32: Vec<f32> = p.iter().map(|&x| x as f32).collect();
        let mut mb32 = Minibatch::<f32>::new(N);
        let cast = |s: &[f64], d: &mut [f32]| d.iter_mut().zip(s).for_each(|(d, &s)| *d = s as f32);
        cast(&mb.obs, &mut mb32.obs);
        cast(&mb.actions, &mut mb32.actions);
        cast(&mb.old_log_prob, &mut mb32.old_log_prob);
        cast(&mb.advantages, &mut mb32.advantages);
        cast(&mb.returns, &mut mb32.returns);
        let c32 = LossCoefs {
            clip_range: 0.2f32,
            vf_coef: 0.5,
            ent_coef: 0.01,
            normalize_advantage: true,
        };
        let mut g32 = vec![0.0f32; N_PARAMS];
        LossWorkspace::<f32>::new(N).loss_and_grad(&p32, &mb32, &c32, &mut g32);
        let scale = g64.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let err = g64
            .iter()
            .zip(&g32)
            .fold(0.0f64, |m, (a, &b)| m.max((a - f64::from(b)).abs()));
        assert!(
            err / scale < 1e-4,
            "f32 vs f64 gradient: {:.3e}",
            err / scale
        );
    }
}
