//! The actor's collection step against its floor: one recorded step (env step, policy
//! inference, sampling, writing the record) beside the policy's forward pass alone; and the
//! state an actor encodes before every fragment beside the fragment it follows.

use criterion::{Criterion, Throughput, black_box, criterion_group, criterion_main};
use quadgain_actor::rollout::Rollout;
use quadgain_mdp::{QuadParams, Task};

mod common;

/// What one collected step costs — env step, policy inference, sampling, writing the record —
/// against its floor, the policy's forward pass alone (issue 5: within 2×).
fn rollout_step(c: &mut Criterion) {
    use quadgain_protocol::message::StepRecord;
    use quadgain_protocol::mlp::{ForwardScratch, policy_mean};
    let params = common::early_policy();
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

/// The cost exact resume adds per fragment — encoding the actor's whole state — against the
/// fragment's collection (the paper's fragment: 2048 steps of 1 env; and 512 steps × 8 envs
/// on the realistic plant, whose state carries noise and wind generators).
fn state_per_fragment(c: &mut Criterion) {
    use quadgain_protocol::env_config::PlantPreset;
    use quadgain_protocol::message::StepRecord;
    let params = common::early_policy();
    let mut g = c.benchmark_group("state");
    for (name, plant, k, n) in [
        ("paper_1env", QuadParams::default(), 1usize, 2048usize),
        (
            "real_8envs",
            QuadParams::of_preset(PlantPreset::Real),
            8,
            512,
        ),
    ] {
        let mut rollout = Rollout::new(k, plant, Task::training(), 0, 0);
        let mut records = vec![StepRecord::default(); k * n];
        let mut boot = [[0.0f32; 6]; 8];
        rollout.collect(&params, n, &mut records, &mut boot);
        g.bench_function(format!("collect_fragment_{name}"), |b| {
            b.iter(|| rollout.collect(black_box(&params), n, &mut records, &mut boot))
        });
        let mut buf = Vec::new();
        g.bench_function(format!("save_state_{name}"), |b| {
            b.iter(|| rollout.save_state(black_box(&mut buf)))
        });
    }
    g.finish();
}

criterion_group!(benches, rollout_step, state_per_fragment);
criterion_main!(benches);
