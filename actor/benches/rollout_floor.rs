//! The rollout's floor (issue 19): what one recorded decision costs — the policy's forward
//! pass, `action_repeat` plant steps, sampling and the record — against its parts timed alone,
//! for the paper's setting and for `deploy/real-mix.toml`'s (realistic plant, "mix" tasks,
//! baseline-normalised reward, action repeat 5). Prints `floors:` lines (`deploy/bench.sh`).
//!
//! `cargo bench --workspace --bench rollout_floor`: plain timer, best of 5 rounds of
//! 2048 decisions each, one env (the actors' default).

use std::hint::black_box;
use std::time::Instant;

use quadgain_actor::rollout::{Rollout, Shaping};
use quadgain_mdp::env::EpisodeSetup;
use quadgain_mdp::task::Task;
use quadgain_mdp::vec_env::{VecEnv, VecStep};
use quadgain_mdp::{ACT_DIM, EnvConfig, QuadParams};
use quadgain_protocol::message::StepRecord;
use quadgain_protocol::mlp::{ForwardScratch, policy_mean};

mod common;

/// Decisions per round: one fragment of the paper run's (`ppo.n_steps`).
const N: usize = 2048;
/// Rounds; the fastest is reported (the others are this VM's interference).
const ROUNDS: usize = 5;

/// The fastest of [`ROUNDS`] timings of `f`, seconds.
fn best(mut f: impl FnMut()) -> f64 {
    f();
    (0..ROUNDS)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// One setting's decision cost against its parts, printed as `floors:` lines.
fn setting(name: &str, env: &EnvConfig, shaping: Shaping, updates: u64, actors: u64) {
    let plant = QuadParams::from_env(env).expect("the bench's settings are valid");
    let setup: EpisodeSetup = env.setup().expect("the bench's settings are valid");
    let params = common::early_policy();
    let mut rollout = Rollout::with_setup(1, plant, Task::training(), setup, 0.99, 0, 0);
    rollout.set_shaping(shaping);
    let mut records = vec![StepRecord::default(); N];
    let mut boot = [[0.0f32; 6]; 1];
    let collect = best(|| rollout.collect(black_box(&params), N, &mut records, &mut boot));
    // The parts alone, on what the rollout flew: its observations and its actions.
    let mut scratch = ForwardScratch::<f32>::new();
    let mut mean = [0.0f32; ACT_DIM];
    let forward = best(|| {
        for r in &records {
            policy_mean(
                black_box(&params),
                black_box(&r.obs),
                &mut scratch,
                &mut mean,
            );
        }
    });
    let repeat = shaping.action_repeat as usize;
    let mut envs = VecEnv::with_setup(1, plant, Task::training(), setup);
    let mut obs = vec![0.0f64; 6];
    envs.reset(7, &mut obs);
    let mut out = VecStep::new(1);
    let mut actions = [0.0f64; ACT_DIM];
    let plant_s = best(|| {
        for r in &records {
            for (a, x) in actions.iter_mut().zip(&r.action) {
                *a = f64::from(*x);
            }
            for _ in 0..repeat {
                envs.step(black_box(&actions), &mut out);
            }
        }
    });
    let per = |s: f64| s / N as f64 * 1e6;
    let floor = forward + plant_s;
    println!(
        "floors: rollout, {name}: {:.2} µs per decision ({repeat} plant step(s)); its floor, the \
         policy forward {:.2} µs + the plant {:.2} µs = {:.2} µs; {:.2}× the floor",
        per(collect),
        per(forward),
        per(plant_s),
        per(floor),
        collect / floor
    );
    // A sync run's collection: every update, `actors` fragments of N decisions on 2 cores.
    let decisions = (updates * actors * N as u64) as f64;
    println!(
        "floors: rollout, {name}: the run's {updates} updates × {actors} actors × {N} decisions \
         take {:.2} s of collection on two cores at this rate, {:.2} s at the floor",
        decisions * collect / N as f64 / 2.0,
        decisions * floor / N as f64 / 2.0,
    );
}

fn main() {
    setting("paper", &EnvConfig::default(), Shaping::default(), 40, 3);
    let (real_mix, shaping) = common::real_mix();
    setting("real-mix", &real_mix, shaping, 977, 3);
}
