//! The hidden layers' `tanh` for `f32`, as a scalar function and as the same arithmetic on eight
//! lanes (for the matrix kernel's fused store), with one set of coefficients.

/// `|x|` beyond which [`tanh_f32`] is evaluated at the bound (`tanh` rounds to ±1 there).
const CLAMP: f32 = 7.905_311;
/// Numerator coefficients, highest power of `x²` first (the result is `x·p(x²)/q(x²)`).
const P: [f32; 7] = [
    -2.760_768_5e-16,
    2.000_188e-13,
    -8.604_672e-11,
    5.122_297e-8,
    1.485_722_4e-5,
    6.372_619e-4,
    4.893_524_6e-3,
];
/// Denominator coefficients, highest power first.
const Q: [f32; 4] = [1.198_258_4e-6, 1.185_347_1e-4, 2.268_434_6e-3, 4.893_525e-3];

/// `tanh` for `f32` as Eigen's `generic_fast_tanh_float`: the [13/6] odd/even rational
/// minimax approximation on `[-7.905, 7.905]` (beyond which `tanh` rounds to ±1), each Horner
/// step one fused multiply-add (`mul_add`: one rounding, the same bits on every CPU; a CPU
/// without FMA computes it in libm, slowly).
/// Absolute error below 5e-7 everywhere (≤ 4 ulp near saturation, ~1 ulp near 0; tested),
/// about 15× faster than libm's `tanhf` in a loop because it vectorises. PyTorch's own
/// float32 CPU `tanh` is a vectorised approximation too (SLEEF, 1 ulp).
///
/// The steps were a multiply and an add each until 2026-12-24. Fused, they make the whole
/// update 3–5 % faster (the eight-lane form in its forward pass; docs/update-kernels.md), and
/// every seed was redrawn (README, "Results").
#[inline(always)]
pub fn tanh_f32(x: f32) -> f32 {
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let mut p = x2.mul_add(P[0], P[1]);
    for &c in &P[2..] {
        p = p.mul_add(x2, c);
    }
    p *= x;
    let mut q = x2.mul_add(Q[0], Q[1]);
    for &c in &Q[2..] {
        q = q.mul_add(x2, c);
    }
    p / q
}

/// [`tanh_f32`] on eight lanes: the same operations in the same order (the same fused
/// multiply-adds), so the same bits, NaN included.
///
/// # Safety
/// The CPU has AVX and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx,fma")]
#[inline]
pub(crate) unsafe fn tanh_f32x8(x: std::arch::x86_64::__m256) -> std::arch::x86_64::__m256 {
    use std::arch::x86_64::*;
    let s = _mm256_set1_ps;
    // clamp: max(lo, x) returns x when x is NaN (the second operand), and so does min(hi, ·).
    let x = _mm256_min_ps(s(CLAMP), _mm256_max_ps(s(-CLAMP), x));
    let x2 = _mm256_mul_ps(x, x);
    let mut p = _mm256_fmadd_ps(x2, s(P[0]), s(P[1]));
    for &c in &P[2..] {
        p = _mm256_fmadd_ps(p, x2, s(c));
    }
    p = _mm256_mul_ps(p, x);
    let mut q = _mm256_fmadd_ps(x2, s(Q[0]), s(Q[1]));
    for &c in &Q[2..] {
        q = _mm256_fmadd_ps(q, x2, s(c));
    }
    _mm256_div_ps(p, q)
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    #[test]
    fn eight_lanes_give_the_scalar_bits() {
        assert!(
            std::arch::is_x86_feature_detected!("avx")
                && std::arch::is_x86_feature_detected!("fma"),
            "the test machine has AVX and FMA"
        );
        let mut xs: Vec<f32> = vec![
            0.0,
            -0.0,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE / 4.0,
            CLAMP,
            -CLAMP,
            100.0,
        ];
        // Every 4099th f32 bit pattern: all exponents and signs.
        xs.extend((0..u32::MAX / 4099).map(|i| f32::from_bits(i * 4099)));
        xs.resize(xs.len().next_multiple_of(8), 0.5);
        for chunk in xs.chunks_exact(8) {
            let mut out = [0.0f32; 8];
            // SAFETY: AVX and FMA are present (asserted); the loads and stores are of 8 f32s.
            unsafe {
                use std::arch::x86_64::*;
                let v = tanh_f32x8(_mm256_loadu_ps(chunk.as_ptr()));
                _mm256_storeu_ps(out.as_mut_ptr(), v);
            }
            for (&x, &y) in chunk.iter().zip(&out) {
                let want = tanh_f32(x);
                assert!(
                    want.to_bits() == y.to_bits() || (want.is_nan() && y.is_nan()),
                    "tanh({x:e}) = {want:e}, lanes {y:e}"
                );
            }
        }
    }
}
