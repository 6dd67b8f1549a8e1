//! Environment throughput: QuadEnv steps, VecEnv steps for K = 1, 4, 16, and the controller
//! and RK4 dynamics alone.

use criterion::{BenchmarkId, Criterion, Throughput, black_box, criterion_group, criterion_main};
use quadgain_mdp::dynamics::{DT_S, Thrusts, rk4_step};
use quadgain_mdp::{
    Gains, QuadEnv, QuadParams, Reference, State, Task, VecEnv, VecStep, controller,
};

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
    let setup = quadgain_mdp::EpisodeSetup {
        family: quadgain_mdp::TaskFamily::Mix,
        reward: quadgain_mdp::RewardMode::BaselineNormalised,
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

criterion_group!(benches, env_step, vec_env_step, parts);
criterion_main!(benches);
