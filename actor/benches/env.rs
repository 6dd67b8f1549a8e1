//! Environment throughput: QuadEnv steps, VecEnv steps for K = 1, 4, 16, and the controller
//! and RK4 dynamics alone.

use criterion::{BenchmarkId, Criterion, Throughput, black_box, criterion_group, criterion_main};
use quadgain_actor::dynamics::{DT_S, State, Thrusts, rk4_step};
use quadgain_actor::{Gains, QuadEnv, QuadParams, Reference, Task, VecEnv, VecStep, controller};

/// Actions that vary from step to step, so episodes end (and reset) at varied times.
fn action(k: u64) -> [f64; 6] {
    let a = ((k % 11) as f64 - 5.0) / 5.0;
    [a, -a, 0.5 * a, 0.0, a, -0.5 * a]
}

fn env_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("quad_env");
    g.throughput(Throughput::Elements(1));
    let mut env = QuadEnv::new(QuadParams::default(), Task::training());
    let mut k = 0u64;
    g.bench_function("step", |b| {
        b.iter(|| {
            k += 1;
            let r = env.step(black_box(&action(k)));
            if r.terminated {
                env.reset(k);
            }
            black_box(r)
        })
    });
    // The same on SPEC 5.2's "real" plant (rotor lag in the RK4 state, noise draws), in the
    // same run, so the ratio step_real / step is the price of the realistic plant.
    let mut env = QuadEnv::new(QuadParams::REAL, Task::training());
    g.bench_function("step_real", |b| {
        b.iter(|| {
            k += 1;
            let r = env.step(black_box(&action(k)));
            if r.terminated {
                env.reset(k);
            }
            black_box(r)
        })
    });
    // SPEC 5.3's setup on "real": a mix task per episode and the baseline-normalised reward,
    // whose reset draws the task and flies the baseline over the whole horizon; amortised
    // over the episode here.
    let setup = quadgain_actor::EpisodeSetup {
        family: quadgain_actor::TaskFamily::Mix,
        reward: quadgain_actor::RewardMode::BaselineNormalised,
        ..Default::default()
    };
    let mut env = QuadEnv::with_setup(QuadParams::REAL, Task::training(), setup);
    g.bench_function("step_real_mix_normalised", |b| {
        b.iter(|| {
            k += 1;
            let r = env.step(black_box(&action(k)));
            if r.terminated || r.truncated {
                env.reset(k);
            }
            black_box(r)
        })
    });
    g.finish();
}

fn vec_env_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("vec_env_step");
    for n in [1usize, 4, 16] {
        g.throughput(Throughput::Elements(n as u64));
        let mut venv = VecEnv::new(n, QuadParams::default(), Task::training());
        let mut out = VecStep::new(n);
        let mut actions = vec![0.0; n * 6];
        let mut k = 0u64;
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                k += 1;
                for (i, chunk) in actions.chunks_exact_mut(6).enumerate() {
                    chunk.copy_from_slice(&action(k + i as u64));
                }
                venv.step(black_box(&actions), &mut out);
                black_box(&out);
            })
        });
    }
    g.finish();
}

fn parts(c: &mut Criterion) {
    let p = QuadParams::default();
    let s = State {
        px: 0.3,
        py: 0.7,
        theta: 0.05,
        vx: 0.2,
        vy: -0.1,
        omega: 0.3,
    };
    let r = Reference {
        x_m: 1.0,
        y_m: 1.0,
        vx_m_s: 0.1,
        vy_m_s: 0.0,
    };
    let gains = Gains::baseline();
    let mut g = c.benchmark_group("parts");
    g.throughput(Throughput::Elements(1));
    g.bench_function("controller", |b| {
        b.iter(|| {
            let obs = controller::observation(black_box(&s), black_box(&r), black_box(&gains));
            let t = controller::thrusts_from_errors(&p, s.theta, &obs, &gains);
            black_box((obs, t))
        })
    });
    let t = Thrusts {
        t1_n: 12.0,
        t2_n: 12.6,
    };
    g.bench_function("rk4_step", |b| {
        b.iter(|| black_box(rk4_step(black_box(&p), black_box(&s), black_box(&t), DT_S)))
    });
    g.finish();
}

/// What one collected step costs — env step, policy inference, sampling, writing the record —
/// against its floor, the policy's forward pass alone (issue 5: within 2×).
fn rollout_step(c: &mut Criterion) {
    use quadgain_actor::rollout::Rollout;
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

criterion_group!(benches, env_step, vec_env_step, parts, rollout_step);
criterion_main!(benches);
