//! Adam optimiser with torch's bias correction and SB3's ε = 1e-5.

use quadgain_protocol::checkpoint::AdamState;

use crate::two_core::TwoCore;

/// Adam hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay β₁.
    pub beta1: f64,
    /// Second-moment decay β₂.
    pub beta2: f64,
    /// ε added to the bias-corrected RMS.
    pub eps: f64,
}

impl Default for AdamConfig {
    /// lr 3e-4, β 0.9/0.999, ε 1e-5 (SB3's PPO defaults).
    fn default() -> Self {
        Self {
            lr: 3e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-5,
        }
    }
}

/// Adam over one flat `f32` parameter vector, as `torch.optim.Adam` (single-tensor path):
///
/// ```text
/// t += 1
/// m ← m + (1 − β₁)(g − m)            v ← β₂·v + (1 − β₂)·g²
/// p ← p − lr/(1 − β₁ᵗ) · m / (√v / √(1 − β₂ᵗ) + ε)
/// ```
/// Bias corrections and the step size are computed in `f64` (Python floats in torch), the
/// element-wise work in `f32`.
#[derive(Debug, Clone)]
pub struct Adam {
    config: AdamConfig,
    state: AdamState,
}

impl Adam {
    /// Zero moments for `n` parameters.
    pub fn new(n: usize, config: AdamConfig) -> Self {
        Self {
            config,
            state: AdamState::zeros(n),
        }
    }

    /// Resumes from a saved state.
    ///
    /// # Panics
    /// If `m` and `v` differ in length.
    pub fn from_state(state: AdamState, config: AdamConfig) -> Self {
        assert_eq!(state.m.len(), state.v.len(), "Adam state: m and v lengths");
        Self { config, state }
    }

    /// The moments and step count (for checkpoints).
    pub fn state(&self) -> &AdamState {
        &self.state
    }

    /// The hyperparameters.
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }

    /// Sets the learning rate (for schedules).
    pub fn set_lr(&mut self, lr: f64) {
        self.config.lr = lr;
    }

    /// One optimisation step with gradient `grad`; allocates nothing.
    ///
    /// # Panics
    /// If `params`, `grad` and the state differ in length.
    pub fn step(&mut self, params: &mut [f32], grad: &[f32]) {
        self.check_lengths(params, grad);
        let step = self.begin_step(1.0);
        let (m, v) = (&mut self.state.m[..], &mut self.state.v[..]);
        step.apply(params, grad, m, v);
    }

    /// Begins a step: `t += 1`, and the step's scalars, to be applied with
    /// [`AdamStep::apply`] (to all parameters, in parts in any order) before the next
    /// `begin_step`. Each gradient element is multiplied by `grad_scale` first (a gradient
    /// clip's coefficient; 1 leaves it exact).
    pub fn begin_step(&mut self, grad_scale: f32) -> AdamStep {
        let c = self.config;
        self.state.step += 1;
        let t = self.state.step as f64;
        let bias1 = 1.0 - c.beta1.powf(t);
        let bias2_sqrt = (1.0 - c.beta2.powf(t)).sqrt();
        AdamStep {
            step_size: (c.lr / bias1) as f32,
            bias2_sqrt: bias2_sqrt as f32,
            one_minus_b1: (1.0 - c.beta1) as f32,
            b2: c.beta2 as f32,
            one_minus_b2: (1.0 - c.beta2) as f32,
            eps: c.eps as f32,
            grad_scale,
        }
    }

    /// The moments `(m, v)` of the parameters `..at` and of `at..`, for applying a step in
    /// two parts.
    ///
    /// # Panics
    /// If `at` exceeds the length.
    pub fn moments_split_at(&mut self, at: usize) -> (Moments<'_>, Moments<'_>) {
        let (m0, m1) = self.state.m.split_at_mut(at);
        let (v0, v1) = self.state.v.split_at_mut(at);
        (Moments { m: m0, v: v0 }, Moments { m: m1, v: v1 })
    }

    /// Applies a begun `step` to all parameters, `..split` on this core and `split..` on
    /// `two_core`'s helper: the same bits as one part, since every element is computed on its
    /// own.
    ///
    /// # Panics
    /// As [`Self::step`], and if `split` exceeds the length.
    pub fn apply_parallel(
        &mut self,
        step: AdamStep,
        two_core: &mut TwoCore,
        params: &mut [f32],
        grad: &[f32],
        split: usize,
    ) {
        self.check_lengths(params, grad);
        let (p0, p1) = params.split_at_mut(split);
        let (g0, g1) = grad.split_at(split);
        let (a, b) = self.moments_split_at(split);
        two_core.join(
            || step.apply(p0, g0, a.m, a.v),
            || step.apply(p1, g1, b.m, b.v),
        );
    }

    fn check_lengths(&self, params: &[f32], grad: &[f32]) {
        let n = self.state.m.len();
        assert!(
            params.len() == n && grad.len() == n,
            "Adam::step: params {} / grad {} / state {n}",
            params.len(),
            grad.len()
        );
    }
}

/// The first and second moments of a run of parameters ([`Adam::moments_split_at`]).
#[derive(Debug)]
pub struct Moments<'a> {
    /// First moments.
    pub m: &'a mut [f32],
    /// Second moments.
    pub v: &'a mut [f32],
}

/// One Adam step's scalars (after its `t += 1`; [`Adam::begin_step`]), in `f32` as the
/// element-wise work uses them.
#[derive(Debug, Clone, Copy)]
pub struct AdamStep {
    step_size: f32,
    bias2_sqrt: f32,
    one_minus_b1: f32,
    b2: f32,
    one_minus_b2: f32,
    eps: f32,
    grad_scale: f32,
}

impl AdamStep {
    /// The step on `params` with gradient `grad` (times the step's gradient scale) and those
    /// parameters' moments `m`, `v`. Every element is computed on its own, so any partition of
    /// the parameters gives the same bits, and 256-bit vectors the scalar code's (tested).
    ///
    /// # Panics
    /// If the four slices differ in length.
    pub fn apply(&self, params: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32]) {
        let n = params.len();
        assert!(
            grad.len() == n && m.len() == n && v.len() == n,
            "AdamStep::apply: params {n} / grad {} / m {} / v {}",
            grad.len(),
            m.len(),
            v.len()
        );
        let s = *self;
        // x / 1 is x, exactly: from the step where √(1 − β₂ᵗ) rounds to 1 in f32 (16 628 with
        // SB3's β₂ = 0.999, 57 % of the paper run's steps) the division by it, one of the
        // divider's three operations per element here, is left out with the same bits.
        let unit_bias2 = s.bias2_sqrt == 1.0;
        quadgain_protocol::mlp::with_wide_simd(
            #[inline(always)]
            || {
                if unit_bias2 {
                    s.elements::<true>(params, grad, m, v);
                } else {
                    s.elements::<false>(params, grad, m, v);
                }
            },
        )
    }

    /// [`Self::apply`]'s loop; with `UNIT_BIAS2` (`bias2_sqrt` is 1) without the division by
    /// it.
    #[inline(always)]
    fn elements<const UNIT_BIAS2: bool>(
        self,
        params: &mut [f32],
        grad: &[f32],
        m: &mut [f32],
        v: &mut [f32],
    ) {
        let s = self;
        for (((p, &g), m), v) in params
            .iter_mut()
            .zip(grad)
            .zip(m.iter_mut())
            .zip(v.iter_mut())
        {
            let g = g * s.grad_scale;
            *m += s.one_minus_b1 * (g - *m);
            *v = s.b2 * *v + s.one_minus_b2 * g * g;
            let root = v.sqrt();
            let denom = if UNIT_BIAS2 {
                root
            } else {
                root / s.bias2_sqrt
            } + s.eps;
            *p -= s.step_size * *m / denom;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_two_steps() {
        // lr = 0.1, β = 0.9/0.999, ε = 1e-5; p₀ = 1, g₁ = 1, g₂ = −2; a second parameter
        // with zero gradient must not move (m = v = 0 → 0/ε = 0).
        //
        // Step 1: m = 0.1·1 = 0.1; v = 0.001·1 = 0.001; 1−β₁ = 0.1; 1−β₂ = 0.001;
        //   m̂ = 1, √v/√(1−β₂) = 1, denom = 1.00001;
        //   p₁ = 1 − 0.1·1/1.00001 = 1 − 0.0999990000099999 = 0.9000009999900001.
        // Step 2: m = 0.9·0.1 + 0.1·(−2) = −0.11; v = 0.999·0.001 + 0.001·4 = 0.004999;
        //   1−β₁² = 0.19; 1−β₂² = 0.001999;
        //   √(0.004999/0.001999) = √2.50075037… = 1.5813761017…, denom = 1.5813861017…;
        //   Δ = 0.1/0.19 · (−0.11)/1.5813861017 = −0.0366101212…;
        //   p₂ = 0.90000099999 + 0.0366101212 = 0.9366111212.
        let cfg = AdamConfig {
            lr: 0.1,
            ..AdamConfig::default()
        };
        let mut adam = Adam::new(2, cfg);
        let mut p = [1.0f32, 0.5];
        adam.step(&mut p, &[1.0, 0.0]);
        assert!((p[0] - 0.900_001).abs() < 1e-6, "{}", p[0]);
        assert_eq!(p[1], 0.5);
        assert!((adam.state().m[0] - 0.1).abs() < 1e-7);
        assert!((adam.state().v[0] - 0.001).abs() < 1e-9);
        adam.step(&mut p, &[-2.0, 0.0]);
        assert!((p[0] - 0.936_611_1).abs() < 1e-6, "{}", p[0]);
        assert_eq!(p[1], 0.5);
        assert!((adam.state().m[0] + 0.11).abs() < 1e-7);
        assert!((adam.state().v[0] - 0.004_999).abs() < 1e-9);
        assert_eq!(adam.state().step, 2);
    }

    #[test]
    fn vectorised_step_equals_a_scalar_loop_bit_for_bit() {
        // The production loop (AVX2 where the CPU has it) against the same formula one
        // element at a time, over 1003 parameters (not a multiple of any vector width) with
        // gradients from 1e-8 to 1e3 of both signs and zeros: three steps, then steps past
        // 16 628, where √(1 − β₂ᵗ) is 1 in f32 and `apply` leaves its division out.
        let n = 1003;
        let grads = |k: usize| -> Vec<f32> {
            (0..n)
                .map(|i| {
                    let e = ((i * 7 + k * 3) % 12) as i32 - 8;
                    let sign = if (i + k).is_multiple_of(3) { -1.0 } else { 1.0 };
                    if i.is_multiple_of(17) {
                        0.0
                    } else {
                        sign * 10f32.powi(e) * 1.37
                    }
                })
                .collect()
        };
        let cfg = AdamConfig::default();
        let mut adam = Adam::new(n, cfg);
        let mut p: Vec<f32> = (0..n).map(|i| (i as f32 * 0.37).sin()).collect();
        let (mut q, mut m, mut v) = (p.clone(), vec![0.0f32; n], vec![0.0f32; n]);
        for k in (1..=3).chain(16_620..=16_640) {
            if k > 3 {
                // Jump to step k − 1 as a resumed run does (the moments carry on).
                let mut state = adam.state().clone();
                state.step = k as u64 - 1;
                adam = Adam::from_state(state, cfg);
            }
            let g = grads(k);
            adam.step(&mut p, &g);
            let t = k as f64;
            let step_size = (cfg.lr / (1.0 - cfg.beta1.powf(t))) as f32;
            let bias2_sqrt = (1.0 - cfg.beta2.powf(t)).sqrt() as f32;
            for i in 0..n {
                // One element per iteration, through black_box so nothing is vectorised.
                let gi = std::hint::black_box(g[i]);
                m[i] += (1.0 - cfg.beta1) as f32 * (gi - m[i]);
                v[i] = cfg.beta2 as f32 * v[i] + (1.0 - cfg.beta2) as f32 * gi * gi;
                let denom = v[i].sqrt() / bias2_sqrt + cfg.eps as f32;
                q[i] -= step_size * m[i] / denom;
            }
            let same =
                |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(same(&p, &q), "step {k}: parameters differ");
            assert!(
                same(&adam.state().m, &m) && same(&adam.state().v, &v),
                "step {k}: moments"
            );
        }
    }

    #[test]
    fn first_step_moves_by_lr_whatever_the_gradient_scale() {
        // Bias correction makes |Δp₁| = lr·|g|/(|g| + ε) ≈ lr for |g| ≫ ε.
        for g in [1e-2f32, 1.0, 1e3] {
            let mut adam = Adam::new(1, AdamConfig::default());
            let mut p = [0.0f32];
            adam.step(&mut p, &[g]);
            let expect = 3e-4 * f64::from(g) / (f64::from(g) + 1e-5);
            assert!((f64::from(-p[0]) - expect).abs() < 1e-9, "g={g}: {}", p[0]);
        }
    }
}
