//! PPO update time and GFLOP/s against a dense 64×64×64 f32 matmul, and policy inference cost.
//!
//! Criterion's "thrpt" for the update and matmul groups is in GFLOP/s (elements = FLOPs). At
//! the end the same quantities are re-measured with a plain timer and the ratio
//! update-GFLOP/s ÷ matmul-GFLOP/s is printed.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput};
use nalgebra::DMatrix;
use quadgain_learner::{Ppo, PpoConfig};
use quadgain_protocol::mlp::{BatchScratch, ForwardScratch, policy_mean, value};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

mod common;
use common::{FLOPS_PER_SAMPLE, synthetic_rollout};

fn matrices() -> (DMatrix<f32>, DMatrix<f32>, DMatrix<f32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut m = || DMatrix::<f32>::from_fn(64, 64, |_, _| rng.sample(StandardNormal));
    (m(), m(), DMatrix::zeros(64, 64))
}

fn time_per_iter(mut f: impl FnMut(), min: Duration) -> f64 {
    f();
    let start = Instant::now();
    let mut n = 0u32;
    while start.elapsed() < min {
        f();
        n += 1;
    }
    start.elapsed().as_secs_f64() / f64::from(n)
}

/// The update (one and two threads) and the gemm reference timed with a plain timer in one
/// run, and their ratio: the line `deploy/bench.sh` puts in `docs/performance.md`.
fn ratios(ppo: &mut Ppo, buffer: &quadgain_learner::RolloutBuffer, update_flops: u64) {
    let (a, bm, mut out) = matrices();
    let mut t_update = |threads: usize| {
        ppo.set_threads(threads);
        let t = time_per_iter(
            || {
                black_box(ppo.update(buffer));
            },
            Duration::from_secs(3),
        );
        ppo.set_threads(1);
        t
    };
    let t1 = t_update(1);
    let t2 = t_update(2);
    let t_mm = time_per_iter(
        || out.gemm(1.0, black_box(&a), black_box(&bm), 0.0),
        Duration::from_secs(1),
    );
    let gf_update = update_flops as f64 / t1 / 1e9;
    let gf_mm = (2 * 64 * 64 * 64) as f64 / t_mm / 1e9;
    println!(
        "\nPPO update: {:.1} ms, {:.2} GFLOP/s ({:.2} GFLOP counted); 64³ f32 gemm: {:.2} µs, {:.2} GFLOP/s; \
         update/gemm efficiency ratio {:.2}; two threads {:.1} ms ({:.2}× one thread)",
        t1 * 1e3,
        gf_update,
        update_flops as f64 / 1e9,
        t_mm * 1e6,
        gf_mm,
        gf_update / gf_mm,
        t2 * 1e3,
        t1 / t2
    );
}

fn main() {
    let config = PpoConfig::default();
    let samples = config.rollout_size() as u64;
    let update_flops = samples * config.n_epochs as u64 * FLOPS_PER_SAMPLE;
    let mut ppo = Ppo::new(config).expect("SPEC defaults are valid");
    let buffer = synthetic_rollout(&ppo);
    if std::env::args().any(|a| a == "--ratio-only") {
        // Only the plain-timer figures (deploy/bench.sh), no criterion groups.
        ratios(&mut ppo, &buffer, update_flops);
        return;
    }
    let mut c = Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .configure_from_args();

    {
        let mut g = c.benchmark_group("ppo_update");
        g.sample_size(10);
        g.throughput(Throughput::Elements(update_flops));
        g.bench_function("6144x10_epochs_mb64", |b| {
            b.iter(|| black_box(ppo.update(&buffer)))
        });
        ppo.set_threads(2);
        g.bench_function("6144x10_epochs_mb64_2threads", |b| {
            b.iter(|| black_box(ppo.update(&buffer)))
        });
        ppo.set_threads(1);
        g.finish();
    }
    let (a, bm, mut out) = matrices();
    {
        let mut g = c.benchmark_group("matmul_f32");
        g.throughput(Throughput::Elements(2 * 64 * 64 * 64));
        g.bench_function("64x64x64_gemm", |b| {
            b.iter(|| out.gemm(1.0, black_box(&a), black_box(&bm), 0.0))
        });
        g.finish();
    }
    let params = ppo.params().to_vec();
    let obs = [0.3f32, -0.2, 0.05, 0.01, 0.7, -0.1];
    let mut scratch = ForwardScratch::<f32>::new();
    let batch_obs: Vec<f32> = (0..64 * 6).map(|i| ((i % 13) as f32 - 6.0) / 6.0).collect();
    let mut batch = BatchScratch::<f32>::new(64);
    {
        let mut g = c.benchmark_group("inference");
        g.throughput(Throughput::Elements(1));
        g.bench_function("policy_mean_1obs", |b| {
            let mut m = [0.0f32; 6];
            b.iter(|| policy_mean(&params, black_box(&obs), &mut scratch, &mut m))
        });
        g.bench_function("policy_mean_and_value_1obs", |b| {
            let mut m = [0.0f32; 6];
            b.iter(|| {
                policy_mean(&params, black_box(&obs), &mut scratch, &mut m);
                black_box(value(&params, black_box(&obs), &mut scratch))
            })
        });
        g.throughput(Throughput::Elements(64));
        g.bench_function("policy_mean_batch64", |b| {
            b.iter(|| {
                batch.forward_policy(&params, black_box(&batch_obs));
            })
        });
        g.finish();
    }
    c.final_summary();

    // The ratio, from a plain timer (criterion does not hand its estimates back).
    ratios(&mut ppo, &buffer, update_flops);
}
