//! Orthogonal initialisation of the flat parameter vector (torch's `orthogonal_`, SB3's gains).

use nalgebra::DMatrix;
use quadgain_protocol::layout::{Group, LAYOUT, N_PARAMS};
use rand::Rng;
use rand_distr::StandardNormal;

use crate::config::PpoConfig;

/// Gain of the hidden layers, √2.
pub const HIDDEN_GAIN: f64 = std::f64::consts::SQRT_2;
/// Gain of the action-mean head.
pub const POLICY_HEAD_GAIN: f64 = 0.01;
/// Gain of the value head.
pub const VALUE_HEAD_GAIN: f64 = 1.0;

/// A `rows × cols` matrix with orthonormal columns (if `rows ≥ cols`) or rows (otherwise),
/// times `gain`, as `torch.nn.init.orthogonal_`: QR of a standard-normal matrix, signs fixed by
/// the diagonal of R so the result is uniformly (Haar) distributed.
pub fn orthogonal<R: Rng + ?Sized>(
    rows: usize,
    cols: usize,
    gain: f64,
    rng: &mut R,
) -> DMatrix<f64> {
    let (m, n) = (rows.max(cols), rows.min(cols));
    let a = DMatrix::<f64>::from_fn(m, n, |_, _| rng.sample(StandardNormal));
    let qr = a.qr();
    let mut q = qr.q();
    let r = qr.r();
    for j in 0..n {
        if r[(j, j)] < 0.0 {
            q.column_mut(j).neg_mut();
        }
    }
    let w = if rows >= cols { q } else { q.transpose() };
    w * gain
}

fn fill(params: &mut [f32], g: &Group, w: &DMatrix<f64>) {
    debug_assert_eq!((w.nrows(), w.ncols()), (g.rows, g.cols));
    // Both are column-major, so the storage orders agree element for element.
    for (p, &x) in params[g.range()].iter_mut().zip(w.as_slice()) {
        *p = x as f32;
    }
}

/// A fresh parameter vector: orthogonal weights (gain √2 hidden, 0.01 policy head, 1.0 value
/// head), zero biases, every log-std entry `log_std_init`. Layers are drawn in storage order.
pub fn init_params<R: Rng + ?Sized>(rng: &mut R, log_std_init: f32) -> Vec<f32> {
    let mut p = vec![0.0f32; N_PARAMS];
    for (net, head_gain) in [
        (&LAYOUT.policy, POLICY_HEAD_GAIN),
        (&LAYOUT.value, VALUE_HEAD_GAIN),
    ] {
        for (g, gain) in [
            (&net.w1, HIDDEN_GAIN),
            (&net.w2, HIDDEN_GAIN),
            (&net.w3, head_gain),
        ] {
            let w = orthogonal(g.rows, g.cols, gain, rng);
            fill(&mut p, g, &w);
        }
    }
    p[LAYOUT.log_std.range()].fill(log_std_init);
    p
}

/// The initial parameters of a run: [`init_params`] with `config.log_std_init`, and the policy
/// head's bias set to [`PpoConfig::initial_action`] (the warm start; zero by default, so a
/// paper run's parameters are exactly [`init_params`]'s).
pub fn init_for<R: Rng + ?Sized>(config: &PpoConfig, rng: &mut R) -> Vec<f32> {
    let mut p = init_params(rng, config.log_std_init as f32);
    if config.warm_start_gains.is_some() {
        for (b, a) in p[LAYOUT.policy.b3.range()]
            .iter_mut()
            .zip(config.initial_action())
        {
            *b = a as f32;
        }
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn view(p: &[f32], g: &Group) -> DMatrix<f64> {
        DMatrix::from_iterator(g.rows, g.cols, p[g.range()].iter().map(|&x| f64::from(x)))
    }

    /// ‖WᵀW − gain²·I‖_max for tall/square W, ‖WWᵀ − gain²·I‖_max for wide W.
    fn gram_error(w: &DMatrix<f64>, gain: f64) -> f64 {
        let gram = if w.nrows() >= w.ncols() {
            w.transpose() * w
        } else {
            w * w.transpose()
        };
        let eye = DMatrix::<f64>::identity(gram.nrows(), gram.ncols()) * (gain * gain);
        (gram - eye).amax()
    }

    #[test]
    fn weights_are_scaled_orthogonal_in_the_right_orientation() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let p = init_params(&mut rng, 0.0);
        let checks = [
            (LAYOUT.policy.w1, HIDDEN_GAIN),      // 64×6: WᵀW = 2·I₆
            (LAYOUT.policy.w2, HIDDEN_GAIN),      // 64×64
            (LAYOUT.policy.w3, POLICY_HEAD_GAIN), // 6×64: WWᵀ = 1e-4·I₆
            (LAYOUT.value.w1, HIDDEN_GAIN),
            (LAYOUT.value.w2, HIDDEN_GAIN),
            (LAYOUT.value.w3, VALUE_HEAD_GAIN), // 1×64: ‖w‖² = 1
        ];
        for (g, gain) in checks {
            let w = view(&p, &g);
            // f32 storage: relative error ~1e-7 of gain².
            let err = gram_error(&w, gain) / (gain * gain);
            assert!(err < 1e-5, "{}: relative Gram error {err}", g.name);
        }
        // The wrong orientation is *not* orthogonal for non-square layers (64×6 has rank 6).
        let w1 = view(&p, &LAYOUT.policy.w1);
        assert!((&w1 * w1.transpose() - DMatrix::<f64>::identity(64, 64) * 2.0).amax() > 0.5);
        // Biases zero, log_std at its init value.
        for g in [
            LAYOUT.policy.b1,
            LAYOUT.policy.b2,
            LAYOUT.policy.b3,
            LAYOUT.value.b1,
            LAYOUT.value.b2,
            LAYOUT.value.b3,
        ] {
            assert!(
                p[g.range()].iter().all(|&x| x == 0.0),
                "{} not zero",
                g.name
            );
        }
        let p2 = init_params(&mut ChaCha8Rng::seed_from_u64(0), -0.5);
        assert!(p2[LAYOUT.log_std.range()].iter().all(|&x| x == -0.5));
    }

    #[test]
    fn a_warm_start_sets_the_head_bias_to_the_gains_action_and_nothing_else() {
        let paper = PpoConfig::default();
        let base = init_params(&mut ChaCha8Rng::seed_from_u64(4), 0.0);
        assert_eq!(init_for(&paper, &mut ChaCha8Rng::seed_from_u64(4)), base);
        // Hand-derived actions: Kpx 2.0 → +1, KpVx −0.3 → 0, Kpθ 6.25 → −0.5, Kpω 10 → −1,
        // Kpy 2.375 → +0.5, KpVy 10 → 0 (SPEC 1.3 ranges).
        let warm = PpoConfig {
            warm_start_gains: Some([2.0, -0.3, 6.25, 10.0, 2.375, 10.0]),
            ..PpoConfig::default()
        };
        let p = init_for(&warm, &mut ChaCha8Rng::seed_from_u64(4));
        let b3 = &p[LAYOUT.policy.b3.range()];
        let want = [1.0f32, 0.0, -0.5, -1.0, 0.5, 0.0];
        for (got, want) in b3.iter().zip(want) {
            assert!((got - want).abs() < 1e-6, "{b3:?}");
        }
        let differing = p.iter().zip(&base).filter(|(a, b)| a != b).count();
        assert!(
            differing <= 6,
            "only the head bias may change, {differing} did"
        );
        // The untrained policy's mean is the bias up to the 0.01-gain head's output.
        let mut scratch = quadgain_protocol::mlp::ForwardScratch::<f32>::new();
        let mut mean = [0.0f32; 6];
        quadgain_protocol::mlp::policy_mean(&p, &[0.1; 6], &mut scratch, &mut mean);
        for (m, w) in mean.iter().zip(want) {
            assert!((m - w).abs() < 0.05, "{mean:?}");
        }
    }

    #[test]
    fn seeded_and_seed_dependent() {
        let a = init_params(&mut ChaCha8Rng::seed_from_u64(1), 0.0);
        let b = init_params(&mut ChaCha8Rng::seed_from_u64(1), 0.0);
        let c = init_params(&mut ChaCha8Rng::seed_from_u64(2), 0.0);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn orthogonal_is_not_biased_to_identity() {
        // Sign fixing by diag(R): a square draw is Haar, so its trace averages ~0, not n.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mean_trace: f64 = (0..50)
            .map(|_| orthogonal(8, 8, 1.0, &mut rng).trace())
            .sum::<f64>()
            / 50.0;
        assert!(mean_trace.abs() < 1.5, "mean trace {mean_trace}");
    }
}
