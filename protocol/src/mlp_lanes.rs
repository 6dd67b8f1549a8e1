//! The single-observation passes ([`crate::mlp::value`], [`crate::mlp::policy_mean`]) over many
//! observations at once, one observation per SIMD lane: the same operations in the same order
//! for every output, so the same bits, at a fraction of the cost.
//!
//! Why it is faster: the single pass sums each output over its inputs in one dependent chain
//! per output row, so a 64-row layer keeps four 8-lane chains busy and its 6-row and 1-row heads
//! run one chain of 64 dependent adds each. With the observations in lanes every chain is
//! [`LANES`] observations wide and [`ROWS`] rows run side by side, so the multiplies, not the
//! adds' latency, set the pace, and the heads cost what their arithmetic costs.
//!
//! Same bits: output `i` of a layer starts at `bᵢ` and adds `wᵢₖ·xₖ` (a product, then a sum,
//! never fused) for `k = 0, 1, …` in order, exactly as [`crate::mlp`]'s `dense`; the activation
//! is [`crate::activation::tanh_f32`] of each element, eight at a time by the same operations.
//! Lanes beyond the last observation carry zeros and are dropped. `f32` only: the learner's
//! and the actors' type (`f64` gradient checks use the single pass).

use crate::layout::{HIDDEN, LAYOUT, MlpLayout};
use crate::mlp::{ForwardScratch, group, policy_mean, value};
use crate::{ACT_DIM, OBS_DIM};

/// Observations per block: two 256-bit vectors of `f32`.
pub const LANES: usize = 16;
/// Output rows computed side by side: `ROWS × LANES` accumulators are eight 256-bit registers,
/// which leaves room for the inputs and the broadcast weights.
pub const ROWS: usize = 4;

/// `V(o)` of every observation of `obs` (`OBS_DIM` values each, back to back) into `out`, the
/// same bits as [`crate::mlp::value`] of each: in lanes where the CPU has AVX2 and FMA (and
/// [`crate::mlp::set_wide_simd`] allows it), else by the single pass itself.
///
/// # Panics
/// If `obs.len() != out.len() * OBS_DIM` or `params.len() < N_PARAMS`.
pub fn values(params: &[f32], obs: &[f32], out: &mut [f32]) {
    assert_eq!(obs.len(), out.len() * OBS_DIM, "one value per observation");
    #[cfg(target_arch = "x86_64")]
    if crate::mlp::wide_simd_available() {
        // SAFETY: the CPU has AVX and FMA (checked by `wide_simd_available`), the only requirement.
        unsafe { x86::heads::<1>(&LAYOUT.value, params, obs, out) };
        return;
    }
    let mut scratch = ForwardScratch::new();
    for (o, v) in obs.chunks_exact(OBS_DIM).zip(out) {
        let o: &[f32; OBS_DIM] = o.try_into().expect("chunks_exact yields OBS_DIM values");
        *v = value(params, o, &mut scratch);
    }
}

/// The policy mean `μ(o)` of every observation of `obs` into `out` (`ACT_DIM` values each, back
/// to back), the same bits as [`crate::mlp::policy_mean`] of each; in lanes as [`values`].
///
/// # Panics
/// If `obs.len() / OBS_DIM != out.len() / ACT_DIM`, either is not a whole number of rows, or
/// `params` is shorter than `LAYOUT.policy_range().end`.
pub fn policy_means(params: &[f32], obs: &[f32], out: &mut [f32]) {
    assert!(
        obs.len().is_multiple_of(OBS_DIM)
            && out.len().is_multiple_of(ACT_DIM)
            && obs.len() / OBS_DIM == out.len() / ACT_DIM,
        "one mean per observation"
    );
    #[cfg(target_arch = "x86_64")]
    if crate::mlp::wide_simd_available() {
        // SAFETY: as in `values`.
        unsafe { x86::heads::<ACT_DIM>(&LAYOUT.policy, params, obs, out) };
        return;
    }
    let mut scratch = ForwardScratch::new();
    for (o, m) in obs.chunks_exact(OBS_DIM).zip(out.chunks_exact_mut(ACT_DIM)) {
        let o: &[f32; OBS_DIM] = o.try_into().expect("chunks_exact yields OBS_DIM values");
        let m: &mut [f32; ACT_DIM] = m.try_into().expect("chunks_exact yields ACT_DIM values");
        policy_mean(params, o, &mut scratch, m);
    }
}

/// The lanes on AVX (with FMA for `tanh`): each block of [`LANES`] observations is two
/// `__m256` per input.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{HIDDEN, LANES, MlpLayout, OBS_DIM, ROWS, group};
    use crate::activation::tanh_f32x8;
    use std::arch::x86_64::*;

    /// One value per lane.
    type Lanes = [__m256; 2];

    /// `y = W·x + b` for every lane; `w` is `OUT × IN` column-major (the layout's order). Each
    /// output starts at `bᵢ` and adds `wᵢₖ·xₖ` (multiply, then add) for `k` in order.
    #[target_feature(enable = "avx,fma")]
    #[inline]
    fn dense<const IN: usize, const OUT: usize>(
        w: &[f32],
        b: &[f32],
        x: &[Lanes; IN],
        y: &mut [Lanes; OUT],
    ) {
        let w = &w[..IN * OUT];
        let b = &b[..OUT];
        let full = OUT / ROWS * ROWS;
        let mut first = 0;
        while first < full {
            let mut acc = [[_mm256_setzero_ps(); 2]; ROWS];
            for (a, &bi) in acc.iter_mut().zip(&b[first..first + ROWS]) {
                *a = [_mm256_set1_ps(bi); 2];
            }
            for (k, xk) in x.iter().enumerate() {
                let col = &w[k * OUT + first..k * OUT + first + ROWS];
                for (a, &wik) in acc.iter_mut().zip(col) {
                    let wv = _mm256_set1_ps(wik);
                    a[0] = _mm256_add_ps(a[0], _mm256_mul_ps(wv, xk[0]));
                    a[1] = _mm256_add_ps(a[1], _mm256_mul_ps(wv, xk[1]));
                }
            }
            y[first..first + ROWS].copy_from_slice(&acc);
            first += ROWS;
        }
        for (i, yi) in y.iter_mut().enumerate().skip(full) {
            let mut a = [_mm256_set1_ps(b[i]); 2];
            for (k, xk) in x.iter().enumerate() {
                let wv = _mm256_set1_ps(w[k * OUT + i]);
                a[0] = _mm256_add_ps(a[0], _mm256_mul_ps(wv, xk[0]));
                a[1] = _mm256_add_ps(a[1], _mm256_mul_ps(wv, xk[1]));
            }
            *yi = a;
        }
    }

    #[target_feature(enable = "avx,fma")]
    #[inline]
    fn tanh_in_place<const N: usize>(v: &mut [Lanes; N]) {
        for x in v.iter_mut().flatten() {
            // SAFETY: this function is compiled for AVX and FMA, all that `tanh_f32x8` needs.
            *x = unsafe { tanh_f32x8(*x) };
        }
    }

    /// The hidden activations of one block.
    struct Hidden {
        h1: [Lanes; HIDDEN],
        h2: [Lanes; HIDDEN],
    }

    /// The two hidden layers of `net` for the lanes of `x`, left in `h.h2`.
    #[target_feature(enable = "avx,fma")]
    #[inline]
    fn hidden(net: &MlpLayout, params: &[f32], x: &[Lanes; OBS_DIM], h: &mut Hidden) {
        dense(group(params, &net.w1), group(params, &net.b1), x, &mut h.h1);
        tanh_in_place(&mut h.h1);
        dense(
            group(params, &net.w2),
            group(params, &net.b2),
            &h.h1,
            &mut h.h2,
        );
        tanh_in_place(&mut h.h2);
    }

    /// Block `chunk` (up to [`LANES`] observations) transposed into lanes; the lanes after the
    /// last observation are zero.
    #[target_feature(enable = "avx,fma")]
    #[inline]
    fn load(chunk: &[f32]) -> [Lanes; OBS_DIM] {
        let mut t = [[0.0f32; LANES]; OBS_DIM];
        for (l, o) in chunk.chunks_exact(OBS_DIM).enumerate() {
            for (tk, &ok) in t.iter_mut().zip(o) {
                tk[l] = ok;
            }
        }
        t.map(|tk| {
            let (lo, hi) = tk.split_at(8);
            // SAFETY: `lo` and `hi` are 8 floats each; the loads are unaligned.
            unsafe { [_mm256_loadu_ps(lo.as_ptr()), _mm256_loadu_ps(hi.as_ptr())] }
        })
    }

    /// The lanes of `v` as floats.
    #[target_feature(enable = "avx,fma")]
    #[inline]
    fn store(v: &Lanes) -> [f32; LANES] {
        let mut out = [0.0f32; LANES];
        let (lo, hi) = out.split_at_mut(8);
        // SAFETY: `lo` and `hi` are 8 floats each; the stores are unaligned.
        unsafe {
            _mm256_storeu_ps(lo.as_mut_ptr(), v[0]);
            _mm256_storeu_ps(hi.as_mut_ptr(), v[1]);
        }
        out
    }

    /// [`super::values`] (`OUT` = 1, the value net) and [`super::policy_means`] (`OUT` =
    /// `ACT_DIM`, the policy) on AVX: `net`'s head of every observation of `obs`, `OUT`
    /// values each, back to back into `out`.
    #[target_feature(enable = "avx,fma")]
    pub(super) fn heads<const OUT: usize>(
        net: &MlpLayout,
        params: &[f32],
        obs: &[f32],
        out: &mut [f32],
    ) {
        let zero = [_mm256_setzero_ps(); 2];
        let mut h = Hidden {
            h1: [zero; HIDDEN],
            h2: [zero; HIDDEN],
        };
        let mut y = [zero; OUT];
        for (chunk, o) in obs.chunks(LANES * OBS_DIM).zip(out.chunks_mut(LANES * OUT)) {
            hidden(net, params, &load(chunk), &mut h);
            dense(
                group(params, &net.w3),
                group(params, &net.b3),
                &h.h2,
                &mut y,
            );
            let lanes = y.map(|yi| store(&yi));
            for (l, row) in o.chunks_exact_mut(OUT).enumerate() {
                for (oi, yi) in row.iter_mut().zip(&lanes) {
                    *oi = yi[l];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::N_PARAMS;
    use crate::mlp::set_wide_simd;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Parameters and observations of several scales, some saturating the activations.
    fn case(seed: u64, n: usize, scale: f32) -> (Vec<f32>, Vec<f32>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let params = (0..N_PARAMS)
            .map(|_| rng.random_range(-scale..scale))
            .collect();
        let obs = (0..n * OBS_DIM)
            .map(|_| rng.random_range(-3.0..3.0))
            .collect();
        (params, obs)
    }

    fn check(seed: u64, n: usize, scale: f32) {
        let (params, obs) = case(seed, n, scale);
        let mut vs = vec![f32::NAN; n];
        let mut ms = vec![f32::NAN; n * ACT_DIM];
        values(&params, &obs, &mut vs);
        policy_means(&params, &obs, &mut ms);
        let mut scratch = ForwardScratch::new();
        for (i, o) in obs.chunks_exact(OBS_DIM).enumerate() {
            let o: &[f32; OBS_DIM] = o.try_into().expect("chunks_exact yields OBS_DIM");
            let v = value(&params, o, &mut scratch);
            assert_eq!(
                vs[i].to_bits(),
                v.to_bits(),
                "value {i} of {n} (seed {seed})"
            );
            let mut m = [0.0f32; ACT_DIM];
            policy_mean(&params, o, &mut scratch, &mut m);
            for (a, (&got, &want)) in ms[i * ACT_DIM..].iter().zip(&m).enumerate() {
                assert_eq!(
                    got.to_bits(),
                    want.to_bits(),
                    "mean {i}.{a} of {n} (seed {seed})"
                );
            }
        }
    }

    #[test]
    fn same_bits_as_the_single_pass_for_every_block_shape() {
        // Whole blocks, a partial last block, fewer than one block, none; small weights (the
        // activations' linear range) and large ones (saturated).
        for (seed, n) in [(1, 64), (2, 37), (3, 5), (4, 1), (5, 0), (6, 2048 + 3)] {
            check(seed, n, 0.3);
            check(seed + 100, n, 4.0);
        }
    }

    #[test]
    fn same_bits_without_wide_simd() {
        set_wide_simd(false);
        check(7, 50, 0.3);
        set_wide_simd(true);
        check(7, 50, 0.3);
    }

    #[test]
    fn a_wrong_output_length_is_refused() {
        let (params, obs) = case(8, 4, 0.3);
        let r = std::panic::catch_unwind(|| values(&params, &obs, &mut [0.0f32; 3]));
        assert!(r.is_err());
    }
}
