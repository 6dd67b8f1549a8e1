//! The single-observation forward passes (`policy_mean`, `value`) against the same passes over
//! many observations in SIMD lanes (`mlp_lanes`): ns per observation, whether the lanes give
//! the same bits, and a CRC of the outputs so two builds can be checked for the same results.
//!
//! `cargo bench --workspace --bench single_pass`: plain timer, best of 7 rounds of 4096 calls
//! over 4096 fixed observations.

use std::hint::black_box;
use std::time::Instant;

use quadgain_protocol::layout::{LAYOUT, N_PARAMS};
use quadgain_protocol::mlp::{ForwardScratch, policy_mean, value};
use quadgain_protocol::mlp_lanes;
use quadgain_protocol::{ACT_DIM, OBS_DIM};

/// Observations per round.
const N: usize = 4096;
/// Rounds; the fastest is reported (the others are this VM's interference).
const ROUNDS: usize = 7;

fn main() {
    // Parameters and observations of a trained-looking scale, fixed (no RNG needed).
    let mut params: Vec<f32> = (0..N_PARAMS)
        .map(|i| (((i * 7919) % 211) as f32 - 105.0) * 0.002)
        .collect();
    params[LAYOUT.log_std.range()].fill(0.0);
    let obs: Vec<[f32; OBS_DIM]> = (0..N)
        .map(|n| std::array::from_fn(|i| (((n * 31 + i * 17) % 97) as f32 - 48.0) * 0.03))
        .collect();
    let mut scratch = ForwardScratch::<f32>::new();
    let mut means = vec![[0.0f32; ACT_DIM]; N];
    let mut values = vec![0.0f32; N];
    let best = |mut f: Box<dyn FnMut() + '_>| {
        f();
        (0..ROUNDS)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
            / N as f64
            * 1e9
    };
    let p = &params;
    let o = &obs;
    let policy_ns = best(Box::new(|| {
        for (x, m) in o.iter().zip(means.iter_mut()) {
            policy_mean(black_box(p), x, &mut scratch, m);
        }
    }));
    let mut scratch = ForwardScratch::<f32>::new();
    let value_ns = best(Box::new(|| {
        for (x, v) in o.iter().zip(values.iter_mut()) {
            *v = value(black_box(p), x, &mut scratch);
        }
    }));
    let flat: Vec<f32> = obs.iter().flatten().copied().collect();
    let mut lane_means = vec![0.0f32; N * ACT_DIM];
    let mut lane_values = vec![0.0f32; N];
    let lanes_policy_ns = best(Box::new(|| {
        mlp_lanes::policy_means(black_box(p), &flat, &mut lane_means)
    }));
    let lanes_value_ns = best(Box::new(|| {
        mlp_lanes::values(black_box(p), &flat, &mut lane_values)
    }));
    let same = lane_values
        .iter()
        .zip(&values)
        .all(|(a, b)| a.to_bits() == b.to_bits())
        && lane_means
            .iter()
            .zip(means.iter().flatten())
            .all(|(a, b)| a.to_bits() == b.to_bits());
    let mut h = crc32fast::Hasher::new();
    for m in &means {
        for x in m {
            h.update(&x.to_bits().to_le_bytes());
        }
    }
    for v in &values {
        h.update(&v.to_bits().to_le_bytes());
    }
    println!(
        "single pass: policy_mean {policy_ns:.1} ns, value {value_ns:.1} ns per observation; \
         in lanes: {lanes_policy_ns:.1} ns ({:.2}× faster), {lanes_value_ns:.1} ns ({:.2}× \
         faster), {} bits; output crc32 {:08x}",
        policy_ns / lanes_policy_ns,
        value_ns / lanes_value_ns,
        if same { "the same" } else { "DIFFERENT" },
        h.finalize()
    );
}
