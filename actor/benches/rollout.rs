//! The actor's collection step against its floor: one recorded step (env step, policy
//! inference, sampling, writing the record) beside the policy's forward pass alone.

use criterion::{Criterion, Throughput, black_box, criterion_group, criterion_main};
use quadgain_actor::rollout::Rollout;
use quadgain_mdp::{QuadParams, Task};

/// What one collected step costs — env step, policy inference, sampling, writing the record —
/// against its floor, the policy's forward pass alone (issue 5: within 2×).
fn rollout_step(c: &mut Criterion) {
    use quadgain_protocol::layout::{LAYOUT, N_PARAMS};
    use quadgain_protocol::message::StepRecord;
    use quadgain_protocol::mlp::{ForwardScratch, policy_mean};
    // Small deterministic weights, log_std 0, as a policy early in training.
    let mut params: Vec<f32> = (0..N_PARAMS)
        .map(|i| ((i % 17) as f32 - 8.0) * 0.01)
        .collect();
    params[LAYOUT.log_std.range()].fill(0.0);
    const N: usize = 2048;
    let mut g = c.benchmark_group("rollout");
    g.throughput(Throughput::Elements(N as u64));
    let mut rollout = Rollout::new(1, QuadParams::default(), Task::training(), 0, 0);
    let mut records = vec![StepRecord::default(); N];
    let mut boot = [[0.0f32; 6]; 1];
    g.bench_function("collect_2048_steps_1env", |b| {
        b.iter(|| rollout.collect(black_box(&params), N, &mut records, &mut boot))
    });
    let mut scratch = ForwardScratch::<f32>::new();
    let obs = [0.3f32, -0.2, 0.05, 0.01, 0.7, -0.1];
    g.bench_function("policy_mean_2048_times", |b| {
        let mut m = [0.0f32; 6];
        b.iter(|| {
            for _ in 0..N {
                policy_mean(black_box(&params), black_box(&obs), &mut scratch, &mut m);
            }
        })
    });
    g.finish();
}

criterion_group!(benches, rollout_step);
criterion_main!(benches);
