//! The collection's tail on this machine: a sync round's rollouts, one per actor process, all
//! started at once (as a weight broadcast starts them), against one rollout alone. Three equal
//! rollouts on two cores take 1.5 rollouts if the kernel spreads them, 2 if it leaves two
//! sharing one core to the end. Real processes, `deploy/real-mix.toml`'s setting, each round
//! started through pipes (blocking reads, no polling).
//!
//! `cargo bench --workspace --bench collection_tail [-- --actors 3 --rounds 40
//! --rotate K]`. With `--rotate K` each rollout runs in K chunks, and before chunk j a process
//! pins itself to the (id + j)-th of its allowed CPUs. That is an experiment in placing the
//! rollouts from user space, not something the actor does.

use std::io::{Read, Write};
use std::process::{Child, Command, Stdio};
use std::time::Instant;

use quadgain_actor::rollout::{Rollout, Shaping};
use quadgain_mdp::task::Task;
use quadgain_mdp::{EnvConfig, PlantPreset, QuadParams, RewardMode, TaskFamily};
use quadgain_protocol::message::StepRecord;

mod common;

/// Decisions per rollout: one fragment of the real-mix run's (`ppo.n_steps`).
const N: usize = 2048;

/// The bench's options.
struct Options {
    actors: usize,
    rounds: usize,
    rotate: usize,
}

fn options() -> Options {
    let args: Vec<String> = std::env::args().collect();
    let value = |flag: &str, default: usize| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .map_or(default, |v| {
                v.parse()
                    .unwrap_or_else(|_| panic!("{flag} takes a whole number, got {v}"))
            })
    };
    let o = Options {
        actors: value("--actors", 3),
        rounds: value("--rounds", 40),
        rotate: value("--rotate", 0),
    };
    assert!(
        (1..=16).contains(&o.actors) && (1..=10_000).contains(&o.rounds) && o.rotate <= 64,
        "--actors 1..=16, --rounds 1..=10000, --rotate 0..=64"
    );
    o
}

/// The CPUs this process may run on.
fn allowed_cpus() -> Vec<usize> {
    // SAFETY: the set is ours and sized by its type; sched_getaffinity fills it.
    unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        if libc::sched_getaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return vec![0];
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect()
    }
}

fn pin(cpu: usize) {
    // SAFETY: as above; a failed pin leaves the process where it was (the bench says so).
    unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            eprintln!("collection_tail: could not pin to CPU {cpu}");
        }
    }
}

/// A child: one real-mix rollout of [`N`] decisions per byte on stdin, a byte on stdout when
/// done; ends at EOF.
fn child(id: usize, rotate: usize) {
    let env = EnvConfig {
        plant: PlantPreset::Real,
        task: TaskFamily::Mix,
        reward: RewardMode::BaselineNormalised,
        ..EnvConfig::default()
    };
    let plant = QuadParams::from_env(&env).expect("the bench's setting is valid");
    let setup = env.setup().expect("the bench's setting is valid");
    let params = common::early_policy();
    let mut rollout = Rollout::with_setup(1, plant, Task::training(), setup, 0.995, 0, id as u32);
    rollout.set_shaping(Shaping {
        action_repeat: 5,
        reward_scale: 0.03,
    });
    let mut records = vec![StepRecord::default(); N];
    let mut boot = [[0.0f32; 6]; 1];
    let cpus = allowed_cpus();
    let (mut stdin, mut stdout) = (std::io::stdin().lock(), std::io::stdout().lock());
    let mut byte = [0u8; 1];
    while stdin.read_exact(&mut byte).is_ok() {
        if rotate > 1 {
            for (j, chunk) in records.chunks_mut(N.div_ceil(rotate)).enumerate() {
                pin(cpus[(id + j) % cpus.len()]);
                let n = chunk.len();
                rollout.collect(&params, n, chunk, &mut boot);
            }
        } else {
            rollout.collect(&params, N, &mut records, &mut boot);
        }
        if stdout
            .write_all(b"d")
            .and_then(|()| stdout.flush())
            .is_err()
        {
            return;
        }
    }
}

/// Starts the children's rollouts `ids` at once; seconds until the last is done.
fn round(children: &mut [Child], ids: &[usize]) -> f64 {
    let t = Instant::now();
    for &i in ids {
        let stdin = children[i]
            .stdin
            .as_mut()
            .expect("the child's stdin is piped");
        stdin
            .write_all(b"g")
            .and_then(|()| stdin.flush())
            .expect("the child reads its stdin");
    }
    let mut byte = [0u8; 1];
    for &i in ids {
        children[i]
            .stdout
            .as_mut()
            .expect("the child's stdout is piped")
            .read_exact(&mut byte)
            .expect("the child answers each round");
    }
    t.elapsed().as_secs_f64()
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

fn main() {
    if let Ok(id) = std::env::var("QUADGAIN_TAIL_CHILD") {
        let rotate = std::env::var("QUADGAIN_TAIL_ROTATE")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(0);
        child(id.parse().expect("the parent sets a numeric id"), rotate);
        return;
    }
    let o = options();
    let exe = std::env::current_exe().expect("the bench knows its own path");
    let mut children: Vec<Child> = (0..o.actors)
        .map(|id| {
            Command::new(&exe)
                .env("QUADGAIN_TAIL_CHILD", id.to_string())
                .env("QUADGAIN_TAIL_ROTATE", o.rotate.to_string())
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .spawn()
                .expect("the bench can start itself")
        })
        .collect();
    let all: Vec<usize> = (0..o.actors).collect();
    // Warm-up, then alternate: one rollout alone (each child in turn), all at once.
    round(&mut children, &all);
    let (mut alone, mut together) = (Vec::new(), Vec::new());
    for r in 0..o.rounds {
        alone.push(round(&mut children, &[r % o.actors]));
        std::thread::sleep(std::time::Duration::from_millis(5));
        together.push(round(&mut children, &all));
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    // EOF on its stdin ends each child.
    for c in &mut children {
        drop(c.stdin.take());
        let _ = c.wait();
    }
    let cores = allowed_cpus().len().max(1);
    let (one, makespan) = (median(alone), median(together));
    let spread = one * o.actors as f64 / cores.min(o.actors) as f64;
    let packed = one * o.actors.div_ceil(cores) as f64;
    println!(
        "floors: collection tail: {} real-mix rollouts of {N} decisions at once on {cores} core(s){}: \
         median {:.2} ms against {:.2} ms alone; spread evenly they would take {:.2} ms, left \
         where they start {:.2} ms: {:.2}× the even spread ({} rounds)",
        o.actors,
        if o.rotate > 1 {
            format!(", pinned in {} rotating chunks", o.rotate)
        } else {
            String::new()
        },
        makespan * 1e3,
        one * 1e3,
        spread * 1e3,
        packed * 1e3,
        makespan / spread,
        o.rounds
    );
}
