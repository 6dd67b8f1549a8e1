//! A fixed number of `QuadEnv::step` calls, for instruction counts under callgrind:
//! `valgrind --tool=callgrind target/release/examples/step_loop [STEPS] [ideal|real]`
//! (the per-step cost is the difference of two step counts, which cancels the start-up).

use quadgain_mdp::{QuadEnv, QuadParams, Task};
use std::hint::black_box;

fn main() {
    let steps: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(200_000);
    let params = match std::env::args().nth(2).as_deref() {
        None | Some("ideal") => QuadParams::SPEC,
        Some("real") => QuadParams::REAL,
        Some(other) => {
            eprintln!("unknown plant {other:?}: allowed ideal, real");
            std::process::exit(2);
        }
    };
    let mut env = QuadEnv::new(params, Task::training());
    let mut sum = 0.0;
    for k in 0..steps {
        let a = ((k % 11) as f64 - 5.0) / 5.0;
        let r = env.step(black_box(&[a, -a, 0.5 * a, 0.0, a, -0.5 * a]));
        sum += r.reward;
        if r.terminated {
            env.reset(k);
        }
    }
    println!("{sum}");
}
