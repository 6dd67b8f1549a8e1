//! Forward pass of the policy and value MLPs over the flat parameter vector, generic over float.
//!
//! Three paths with identical results (up to float rounding; the first two to the bit):
//! - **single observation** ([`policy_mean`], [`value`], [`deterministic_action`]): the actor's
//!   per-step cost; plain column-axpy loops over fixed sizes into a stack [`ForwardScratch`],
//!   no allocation, no nalgebra dispatch overhead.
//! - **lanes** ([`crate::mlp_lanes`]): the single-observation pass over many observations at
//!   once, 16 in the SIMD lanes, with the single pass's bits (the learner's values).
//! - **batch** ([`BatchScratch::forward_policy`], [`BatchScratch::forward_value`]): nalgebra
//!   views over the flat slice and `gemm` into preallocated matrices. Observations are the
//!   columns of a `6 × n` column-major matrix, i.e. `n` observations back to back. Layers whose
//!   output has more than five rows reach matrixmultiply's SIMD kernels (nalgebra's threshold);
//!   the one-row value head is a hand-written dot product instead.
//!
//! The float type is anything implementing [`Float`] (`f32` in production, `f64` for gradient
//! checks). See [`crate::layout`] for the parameter order and storage order.

use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut, RealField};

use crate::layout::{Group, HIDDEN, LAYOUT, MlpLayout};
use crate::{ACT_DIM, OBS_DIM};

/// The float types the networks run in: `f32` and `f64`.
pub trait Float: RealField + Copy + 'static {
    /// Conversion from `f64` (rounding for `f32`).
    fn of_f64(x: f64) -> Self;
    /// Conversion to `f64` (exact for both implementations).
    fn into_f64(self) -> f64;
    /// The hidden-layer activation `tanh`: exact (libm) for `f64`; for `f32` a branch-free
    /// rational approximation that vectorises (see [`tanh_f32`]).
    fn act_tanh(self) -> Self;
}

impl Float for f32 {
    #[inline]
    fn of_f64(x: f64) -> Self {
        x as f32
    }
    #[inline]
    fn into_f64(self) -> f64 {
        f64::from(self)
    }
    #[inline(always)]
    fn act_tanh(self) -> Self {
        tanh_f32(self)
    }
}

impl Float for f64 {
    #[inline]
    fn of_f64(x: f64) -> Self {
        x
    }
    #[inline]
    fn into_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn act_tanh(self) -> Self {
        self.tanh()
    }
}

pub use crate::activation::tanh_f32;

/// `0.5 · ln(2π)`, the per-dimension constant of the Gaussian log-density.
pub const HALF_LN_2PI: f64 = 0.918_938_533_204_672_7;

/// Hidden activations of one single-observation forward pass; reuse it across calls.
#[derive(Debug, Clone)]
pub struct ForwardScratch<T> {
    h1: [T; HIDDEN],
    h2: [T; HIDDEN],
}

impl<T: Float> ForwardScratch<T> {
    /// A zeroed scratch.
    pub fn new() -> Self {
        Self {
            h1: [T::zero(); HIDDEN],
            h2: [T::zero(); HIDDEN],
        }
    }
}

impl<T: Float> Default for ForwardScratch<T> {
    fn default() -> Self {
        Self::new()
    }
}

/// Rows of `y` a single-observation layer computes at once: 32 `f32` accumulators are 8 SSE or
/// 4 AVX registers, so the block stays in registers across the whole sum.
const ROW_BLOCK: usize = 32;

/// `y = W·x + b` for one input vector; `w` is `OUT × IN` column-major. Each `yᵢ` starts at
/// `bᵢ` and adds `wᵢₖ·xₖ` (a product, then a sum) for `k = 0, 1, …` in order; layers wider
/// than [`ROW_BLOCK`] go block by block, which changes no operation, only where the partial
/// sums live.
#[inline(always)]
fn dense<T: Float, const IN: usize, const OUT: usize>(
    w: &[T],
    b: &[T],
    x: &[T; IN],
    y: &mut [T; OUT],
) {
    let w = &w[..IN * OUT];
    if OUT.is_multiple_of(ROW_BLOCK) {
        for (blk, yb) in y.chunks_exact_mut(ROW_BLOCK).enumerate() {
            dense_rows::<T, IN, ROW_BLOCK>(w, OUT, blk * ROW_BLOCK, b, x, yb);
        }
    } else {
        dense_rows::<T, IN, OUT>(w, OUT, 0, b, x, y);
    }
}

/// Rows `first..first + R` of [`dense`], the partial sums in a local array (registers) rather
/// than in `y`; `w`'s columns are `out` long.
#[inline(always)]
fn dense_rows<T: Float, const IN: usize, const R: usize>(
    w: &[T],
    out: usize,
    first: usize,
    b: &[T],
    x: &[T; IN],
    y: &mut [T],
) {
    let mut acc = [T::zero(); R];
    acc.copy_from_slice(&b[first..first + R]);
    for (k, &xk) in x.iter().enumerate() {
        let col = &w[k * out + first..k * out + first + R];
        for (a, &wik) in acc.iter_mut().zip(col) {
            *a += wik * xk;
        }
    }
    y.copy_from_slice(&acc);
}

#[inline(always)]
fn tanh_in_place<T: Float>(v: &mut [T]) {
    for x in v {
        *x = x.act_tanh();
    }
}

/// The part of `params` that group `g` occupies.
#[inline(always)]
pub(crate) fn group<'a, T>(params: &'a [T], g: &Group) -> &'a [T] {
    &params[g.range()]
}

/// The two hidden layers of one net for one observation, left in `scratch.h2`.
#[inline(always)]
fn hidden<T: Float>(
    net: &MlpLayout,
    params: &[T],
    obs: &[T; OBS_DIM],
    scratch: &mut ForwardScratch<T>,
) {
    dense(
        group(params, &net.w1),
        group(params, &net.b1),
        obs,
        &mut scratch.h1,
    );
    tanh_in_place(&mut scratch.h1);
    dense(
        group(params, &net.w2),
        group(params, &net.b2),
        &scratch.h1,
        &mut scratch.h2,
    );
    tanh_in_place(&mut scratch.h2);
}

/// The policy's action mean `μ(obs)` for one observation (unclipped), compiled for 256-bit
/// vectors where the CPU has them ([`with_wide_simd`]; the same bits either way).
///
/// # Panics
/// If `params` is shorter than `LAYOUT.policy_range().end` (the value net may be absent).
#[inline]
pub fn policy_mean<T: Float>(
    params: &[T],
    obs: &[T; OBS_DIM],
    scratch: &mut ForwardScratch<T>,
    out: &mut [T; ACT_DIM],
) {
    with_wide_simd(
        #[inline(always)]
        || {
            let net = &LAYOUT.policy;
            hidden(net, params, obs, scratch);
            dense(
                group(params, &net.w3),
                group(params, &net.b3),
                &scratch.h2,
                out,
            );
        },
    )
}

/// The value estimate `V(obs)` for one observation, compiled like [`policy_mean`].
///
/// # Panics
/// If `params.len() < N_PARAMS`.
#[inline]
pub fn value<T: Float>(params: &[T], obs: &[T; OBS_DIM], scratch: &mut ForwardScratch<T>) -> T {
    with_wide_simd(
        #[inline(always)]
        || {
            let net = &LAYOUT.value;
            hidden(net, params, obs, scratch);
            let mut v = [T::zero(); 1];
            dense(
                group(params, &net.w3),
                group(params, &net.b3),
                &scratch.h2,
                &mut v,
            );
            v[0]
        },
    )
}

/// The deterministic action: the policy mean clipped to `[-1, 1]` (SPEC 1.4, evaluation).
///
/// # Panics
/// As [`policy_mean`].
#[inline]
pub fn deterministic_action<T: Float>(
    params: &[T],
    obs: &[T; OBS_DIM],
    scratch: &mut ForwardScratch<T>,
    out: &mut [T; ACT_DIM],
) {
    policy_mean(params, obs, scratch, out);
    clip_action(out);
}

/// Clips every entry of an action to `[-1, 1]` (what the environment receives).
#[inline]
pub fn clip_action<T: Float>(action: &mut [T; ACT_DIM]) {
    for a in action {
        *a = a.clamp(-T::one(), T::one());
    }
}

/// The state-independent log standard deviations of the policy.
///
/// # Panics
/// If `params` is shorter than `LAYOUT.policy_range().end`.
#[inline]
pub fn log_std<T: Float>(params: &[T]) -> &[T] {
    group(params, &LAYOUT.log_std)
}

/// Log-density of `action` under the diagonal Gaussian `N(mean, diag(exp(log_std))²)`:
/// `Σᵢ −(aᵢ − μᵢ)²/(2σᵢ²) − log σᵢ − ½ ln 2π`.
#[inline]
pub fn log_prob<T: Float>(action: &[T], mean: &[T], log_std: &[T]) -> T {
    let half_ln_2pi = T::of_f64(HALF_LN_2PI);
    let two = T::one() + T::one();
    let mut lp = T::zero();
    for ((&a, &m), &ls) in action.iter().zip(mean).zip(log_std) {
        let z = (a - m) / ls.exp();
        lp -= z * z / two + ls + half_ln_2pi;
    }
    lp
}

/// Entropy of the diagonal Gaussian: `Σᵢ ½ + ½ ln 2π + log σᵢ` (independent of the state).
#[inline]
pub fn entropy<T: Float>(log_std: &[T]) -> T {
    let c = T::of_f64(0.5 + HALF_LN_2PI);
    log_std.iter().fold(T::zero(), |acc, &ls| acc + c + ls)
}

/// Column-major view of a weight group as an `rows × cols` matrix.
#[inline]
pub fn weight_view<'a, T: Float>(params: &'a [T], g: &Group) -> DMatrixView<'a, T> {
    DMatrixView::from_slice(&params[g.range()], g.rows, g.cols)
}

/// Activations of one MLP over a batch, preallocated for up to `capacity` observations.
///
/// Column `j` of each matrix belongs to observation `j`; only the first `n` columns of the
/// last forward pass are meaningful.
#[derive(Debug, Clone)]
pub struct MlpActivations<T: Float> {
    /// `tanh(W1·x + b1)`, `64 × capacity`.
    pub h1: DMatrix<T>,
    /// `tanh(W2·h1 + b2)`, `64 × capacity`.
    pub h2: DMatrix<T>,
    /// `W3·h2 + b3`, `out × capacity`.
    pub out: DMatrix<T>,
}

impl<T: Float> MlpActivations<T> {
    fn new(output: usize, capacity: usize) -> Self {
        Self {
            h1: DMatrix::zeros(HIDDEN, capacity),
            h2: DMatrix::zeros(HIDDEN, capacity),
            out: DMatrix::zeros(output, capacity),
        }
    }

    /// Forward pass of one network (`net`) over the columns of `x` (`in × n`), overwriting the
    /// first `n` columns of these activations.
    pub fn forward(&mut self, net: &MlpLayout, params: &[T], x: &DMatrixView<'_, T>) {
        with_wide_simd(
            #[inline(always)]
            || self.forward_here(net, params, x),
        )
    }

    #[inline(always)]
    fn forward_here(&mut self, net: &MlpLayout, params: &[T], x: &DMatrixView<'_, T>) {
        let n = x.ncols();
        let w1 = weight_view(params, &net.w1);
        if !dense_act(
            &w1,
            group(params, &net.b1),
            x,
            &mut self.h1.columns_mut(0, n),
            true,
        ) {
            tanh_in_place(&mut self.h1.as_mut_slice()[..HIDDEN * n]);
        }
        let (w2, b2) = (weight_view(params, &net.w2), group(params, &net.b2));
        if !dense_act(
            &w2,
            b2,
            &self.h1.columns(0, n),
            &mut self.h2.columns_mut(0, n),
            true,
        ) {
            tanh_in_place(&mut self.h2.as_mut_slice()[..HIDDEN * n]);
        }
        if net.output() == 1 {
            // The value head: one dot product per observation, over contiguous slices (the
            // same order of operations as `dense_batch`'s narrow path, without its indexing).
            let w = group(params, &net.w3);
            let b = group(params, &net.b3)[0];
            let h2 = &self.h2.as_slice()[..HIDDEN * n];
            for (y, col) in self.out.as_mut_slice()[..n]
                .iter_mut()
                .zip(h2.chunks_exact(HIDDEN))
            {
                let mut acc = T::zero();
                for (&wk, &xk) in w.iter().zip(col) {
                    acc += wk * xk;
                }
                *y = b + acc;
            }
        } else {
            dense_act(
                &weight_view(params, &net.w3),
                group(params, &net.b3),
                &self.h2.columns(0, n),
                &mut self.out.columns_mut(0, n),
                false,
            );
        }
    }
}

/// `Y ← W·X + b·1ᵀ`, then `tanh` if `tanh` in the same pass where [`crate::gemm::gemm_fused`]
/// applies (`f32` on an AVX2 + FMA CPU; returns `true`), else [`dense_batch`] alone (returns
/// `false`: the caller's `tanh` pass gives the same bits).
#[inline]
fn dense_act<T: Float>(
    w: &DMatrixView<'_, T>,
    b: &[T],
    x: &DMatrixView<'_, T>,
    y: &mut DMatrixViewMut<'_, T>,
    tanh: bool,
) -> bool {
    let fused = crate::gemm::Fused {
        bias: Some(b),
        tanh,
        ..Default::default()
    };
    if crate::gemm::gemm_fused(y, w, x, fused) {
        return true;
    }
    dense_batch(w, b, x, y);
    false
}

/// Runs `f` inside a function compiled for AVX2 and FMA when the CPU has both (checked at run
/// time, a cached flag), else as it is. Loops that the compiler inlines into `f` then use
/// 256-bit vectors instead of SSE2's 128 bits, and `mul_add` (only [`tanh_f32`] uses it) is one
/// instruction instead of a call into libm. Element-wise `+ − × ÷ √`, `min`/`max` and `mul_add`
/// give the same bits at any vector width, and Rust never fuses a multiply and an add on its
/// own, so the results are bit-identical either way (tested in the learner); only the speed
/// differs.
/// [`set_wide_simd`]`(false)` turns the wide path off (for tests comparing the two).
#[inline(always)]
pub fn with_wide_simd<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if wide_simd_available() {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above), the only requirement
            // of calling a function compiled with `target_feature(enable = "avx2,fma")`.
            return unsafe { run_avx2(f) };
        }
    }
    f()
}

static WIDE_SIMD: AtomicBool = AtomicBool::new(true);

/// Whether [`with_wide_simd`] takes its 256-bit path: the CPU has AVX2 and FMA and
/// [`set_wide_simd`] has not turned it off.
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn wide_simd_available() -> bool {
    WIDE_SIMD.load(Ordering::Relaxed)
        && std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
}

/// Whether [`with_wide_simd`] may use AVX2 and FMA (default `true`; process-wide). Tests turn
/// it off to check that both paths give the same bits.
pub fn set_wide_simd(enabled: bool) {
    WIDE_SIMD.store(enabled, Ordering::Relaxed);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn run_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// `Y = W·X + b·1ᵀ` into a preallocated `Y`.
///
/// Outputs with more than five rows use [`crate::gemm::gemm`] (nalgebra's `gemm` bits, which
/// come from matrixmultiply above that size, without its packing); narrower outputs (the
/// value head) use dot products, which is what nalgebra's fallback would do less directly.
#[inline]
pub fn dense_batch<T: Float>(
    w: &DMatrixView<'_, T>,
    b: &[T],
    x: &DMatrixView<'_, T>,
    y: &mut DMatrixViewMut<'_, T>,
) {
    assert_eq!(w.ncols(), x.nrows(), "dense_batch: W columns vs X rows");
    assert_eq!(
        (y.nrows(), y.ncols()),
        (w.nrows(), x.ncols()),
        "dense_batch: output shape"
    );
    assert_eq!(b.len(), w.nrows(), "dense_batch: bias length");
    for mut col in y.column_iter_mut() {
        col.copy_from_slice(b);
    }
    if w.nrows() > 5 {
        crate::gemm::gemm(y, w, x, T::one());
    } else {
        for (mut ycol, xcol) in y.column_iter_mut().zip(x.column_iter()) {
            for (r, yr) in ycol.iter_mut().enumerate() {
                let mut acc = T::zero();
                for (k, &xk) in xcol.iter().enumerate() {
                    acc += w[(r, k)] * xk;
                }
                *yr += acc;
            }
        }
    }
}

/// Preallocated activations for batched forward passes of both networks.
#[derive(Debug, Clone)]
pub struct BatchScratch<T: Float> {
    /// Policy net activations; `out` is the action mean, `6 × capacity`.
    pub policy: MlpActivations<T>,
    /// Value net activations; `out` is the value, `1 × capacity`.
    pub value: MlpActivations<T>,
}

impl<T: Float> BatchScratch<T> {
    /// Room for batches of up to `capacity` observations.
    pub fn new(capacity: usize) -> Self {
        Self {
            policy: MlpActivations::new(ACT_DIM, capacity),
            value: MlpActivations::new(1, capacity),
        }
    }

    /// The largest batch this scratch holds.
    pub fn capacity(&self) -> usize {
        self.policy.h1.ncols()
    }

    fn obs_view<'a>(&self, obs: &'a [T]) -> DMatrixView<'a, T> {
        assert_eq!(obs.len() % OBS_DIM, 0, "observations come in groups of 6");
        let n = obs.len() / OBS_DIM;
        assert!(
            n <= self.capacity(),
            "batch of {n} exceeds scratch capacity {}",
            self.capacity()
        );
        DMatrixView::from_slice(obs, OBS_DIM, n)
    }

    /// Action means of `n = obs.len() / 6` observations (stored back to back); returns the
    /// `6 × n` mean matrix (column `j` = observation `j`).
    ///
    /// # Panics
    /// If `obs.len()` is not a multiple of 6, `n > capacity`, or `params` is shorter than
    /// `LAYOUT.policy_range().end`.
    pub fn forward_policy(&mut self, params: &[T], obs: &[T]) -> DMatrixView<'_, T> {
        let x = self.obs_view(obs);
        let n = x.ncols();
        self.policy.forward(&LAYOUT.policy, params, &x);
        self.policy.out.columns(0, n)
    }

    /// Values of `n = obs.len() / 6` observations; returns the `1 × n` value row.
    ///
    /// # Panics
    /// As [`Self::forward_policy`], and if `params.len() < N_PARAMS`.
    pub fn forward_value(&mut self, params: &[T], obs: &[T]) -> DMatrixView<'_, T> {
        let x = self.obs_view(obs);
        let n = x.ncols();
        self.value.forward(&LAYOUT.value, params, &x);
        self.value.out.columns(0, n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::N_PARAMS;

    /// Deterministic pseudo-random parameters in roughly ±0.3 (a splitmix-style hash).
    fn params(seed: u64) -> Vec<f64> {
        (0..N_PARAMS as u64)
            .map(|i| {
                let mut z = (i + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ seed;
                z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
                ((z >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.6
            })
            .collect()
    }

    /// Straightforward reference: index the flat vector by the documented formula.
    fn reference(net: &MlpLayout, p: &[f64], x: &[f64]) -> Vec<f64> {
        let layer = |w: &Group, b: &Group, x: &[f64], act: bool| -> Vec<f64> {
            (0..w.rows)
                .map(|i| {
                    let s: f64 =
                        p[b.offset + i] + (0..w.cols).map(|j| p[w.index(i, j)] * x[j]).sum::<f64>();
                    if act { s.tanh() } else { s }
                })
                .collect()
        };
        let h1 = layer(&net.w1, &net.b1, x, true);
        let h2 = layer(&net.w2, &net.b2, &h1, true);
        layer(&net.w3, &net.b3, &h2, false)
    }

    fn obs(k: usize) -> [f64; 6] {
        core::array::from_fn(|i| ((k * 7 + i * 3) % 11) as f64 / 5.0 - 1.0)
    }

    #[test]
    fn single_matches_reference() {
        let p = params(1);
        let mut s = ForwardScratch::new();
        for k in 0..5 {
            let o = obs(k);
            let mut mean = [0.0; 6];
            policy_mean(&p, &o, &mut s, &mut mean);
            let r = reference(&LAYOUT.policy, &p, &o);
            for i in 0..6 {
                assert!(
                    (mean[i] - r[i]).abs() < 1e-12,
                    "{i}: {} vs {}",
                    mean[i],
                    r[i]
                );
            }
            let v = value(&p, &o, &mut s);
            let rv = reference(&LAYOUT.value, &p, &o)[0];
            assert!((v - rv).abs() < 1e-12);
        }
    }

    #[test]
    fn batch_matches_single_f64_and_f32() {
        let p = params(2);
        let n = 70;
        let flat: Vec<f64> = (0..n).flat_map(obs).collect();
        let mut b = BatchScratch::new(80);
        let mut s = ForwardScratch::new();
        let means = b.forward_policy(&p, &flat).clone_owned();
        let values = b.forward_value(&p, &flat).clone_owned();
        assert_eq!(means.shape(), (6, n));
        for k in 0..n {
            let mut m = [0.0; 6];
            policy_mean(&p, &obs(k), &mut s, &mut m);
            for i in 0..6 {
                assert!((means[(i, k)] - m[i]).abs() < 1e-12);
            }
            assert!((values[(0, k)] - value(&p, &obs(k), &mut s)).abs() < 1e-12);
        }
        // f32 agrees with f64 to f32 precision.
        let p32: Vec<f32> = p.iter().map(|&x| x as f32).collect();
        let flat32: Vec<f32> = flat.iter().map(|&x| x as f32).collect();
        let mut b32 = BatchScratch::<f32>::new(n);
        let m32 = b32.forward_policy(&p32, &flat32).clone_owned();
        for k in 0..n {
            for i in 0..6 {
                assert!((f64::from(m32[(i, k)]) - means[(i, k)]).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn deterministic_action_is_clipped_mean() {
        let mut p = params(3);
        // Large output bias pushes some means outside [-1, 1].
        let b3 = LAYOUT.policy.b3;
        p[b3.offset] = 5.0;
        p[b3.offset + 1] = -5.0;
        let mut s = ForwardScratch::new();
        let (mut m, mut a) = ([0.0; 6], [0.0; 6]);
        policy_mean(&p, &obs(0), &mut s, &mut m);
        deterministic_action(&p, &obs(0), &mut s, &mut a);
        assert!(m[0] > 1.0 && m[1] < -1.0);
        assert_eq!(a[0], 1.0);
        assert_eq!(a[1], -1.0);
        for i in 2..6 {
            assert_eq!(a[i], m[i].clamp(-1.0, 1.0));
        }
    }

    #[test]
    fn tanh_f32_is_accurate() {
        // Dense grid over [-10, 10] plus tiny magnitudes, against f64 tanh of the same input.
        let mut max_abs = 0.0f64;
        let mut max_rel_small = 0.0f64;
        for i in 0..=2_000_000 {
            let x = (-10.0 + 20.0 * f64::from(i) / 2e6) as f32;
            let exact = f64::from(x).tanh();
            let err = (f64::from(tanh_f32(x)) - exact).abs();
            max_abs = max_abs.max(err);
            if exact.abs() < 0.5 && exact != 0.0 {
                max_rel_small = max_rel_small.max(err / exact.abs());
            }
        }
        for k in 1..120 {
            let x = 10f32.powf(-(k as f32) / 4.0);
            let exact = f64::from(x).tanh();
            let rel = (f64::from(tanh_f32(x)) - exact).abs() / exact;
            max_rel_small = max_rel_small.max(rel);
            assert_eq!(tanh_f32(-x), -tanh_f32(x), "odd symmetry");
        }
        assert!(max_abs < 5e-7, "max abs error {max_abs:e}");
        assert!(
            max_rel_small < 4.0 * f64::from(f32::EPSILON),
            "max rel error {max_rel_small:e}"
        );
        // Saturates three ulps below ±1 (fused; one ulp with the separate multiply and add of
        // before 2026-12-24), so 1 − h² stays positive.
        assert_eq!(tanh_f32(100.0), 1.0 - 1.5 * f32::EPSILON);
        assert_eq!(tanh_f32(100.0).to_bits(), 0x3f7f_fffd);
        assert_eq!(tanh_f32(-100.0), -tanh_f32(100.0));
        assert_eq!(tanh_f32(0.0), 0.0);
        assert_eq!(0.3f64.act_tanh(), 0.3f64.tanh());
    }

    #[test]
    fn log_prob_and_entropy_of_standard_normal() {
        // N(0, 1) in 6 dims at 0: −6·½ln2π; at a = 1 in every entry: extra −6·½.
        let zero = [0.0; 6];
        let lp0 = log_prob(&zero, &zero, &zero);
        assert!((lp0 + 6.0 * HALF_LN_2PI).abs() < 1e-12);
        let lp1 = log_prob(&[1.0; 6], &zero, &zero);
        assert!((lp1 - lp0 + 3.0).abs() < 1e-12);
        // σ = e: −(a−μ)²/(2e²) − 1 − ½ln2π per dim.
        let lp = log_prob(&[1.0], &[0.0], &[1.0]);
        let e2 = std::f64::consts::E.powi(2);
        assert!((lp - (-1.0 / (2.0 * e2) - 1.0 - HALF_LN_2PI)).abs() < 1e-12);
        assert!((entropy(&zero) - 6.0 * (0.5 + HALF_LN_2PI)).abs() < 1e-12);
        assert!((HALF_LN_2PI - 0.5 * (2.0 * std::f64::consts::PI).ln()).abs() < 1e-15);
    }
}
