//! The collection's tail on this machine: a sync round's rollouts, one per actor process, all
//! started at once (as a weight broadcast starts them), against one rollout alone. Three equal
//! rollouts on two cores take 1.5 rollouts if the kernel spreads them, 2 if it leaves two
//! sharing one core to the end. Real processes, `deploy/real-mix.toml`'s setting, each round
//! started through pipes (blocking reads, no polling).
//!
//! A second figure is the rate of collecting without pause, as actors do in async mode: each
//! child collects rollouts back to back for [`WINDOW`] and reports its decisions per second,
//! one alone and all at once, alternated round by round. With `--actors 2` the sum at once
//! against one alone is the most a second actor can add on this machine (its vCPUs slow each
//! other down when both are busy): the ceiling beside which `deploy/bench.sh` prints the 1 → 2
//! actors target.
//!
//! `cargo bench --workspace --bench collection_tail [-- --actors 3 --rounds 40
//! --rotate K --setting real-mix|paper --envs K]`. With `--rotate K` each rollout runs in K
//! chunks, and before chunk j a process pins itself to the (id + j)-th of its allowed CPUs.
//! That is an experiment in placing the rollouts from user space, not something the actor does.
//! `--setting paper` runs the paper's plant and tasks (the scaling tables' runs) instead of
//! real-mix's; `--envs K` gives each rollout K environments (default 1).

use std::io::{Read, Write};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use quadgain_actor::rollout::{Rollout, Shaping};
use quadgain_mdp::task::Task;
use quadgain_mdp::{EnvConfig, QuadParams};
use quadgain_protocol::message::StepRecord;

mod common;

/// Decisions per env and rollout: one fragment of the runs' (`ppo.n_steps`).
const N: usize = 2048;
/// How long a child collects back to back for the rate figure; the children's start a few
/// hundred µs apart, well under 1 % of it.
const WINDOW: Duration = Duration::from_millis(200);
/// Rounds of the rate figure (each one alone, then all at once).
const RATE_ROUNDS: usize = 10;
/// A child's command: one rollout, answered with its own time in seconds.
const ONE_ROLLOUT: u8 = b'g';
/// A child's command: rollouts back to back for [`WINDOW`], answered with decisions per
/// second.
const FOR_A_WINDOW: u8 = b'w';

/// Which run's rollouts the children make.
#[derive(Clone, Copy, PartialEq)]
enum Setting {
    /// `deploy/real-mix.toml`'s: the realistic plant, the "mix" tasks, action repeat 5.
    RealMix,
    /// The paper's (`RunConfig::default()`, the scaling tables' runs).
    Paper,
}

impl Setting {
    fn name(self) -> &'static str {
        match self {
            Setting::RealMix => "real-mix",
            Setting::Paper => "paper",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        [Setting::RealMix, Setting::Paper]
            .into_iter()
            .find(|x| x.name() == s)
    }

    /// The environment and the actor's shaping of this setting.
    fn env(self) -> (EnvConfig, Shaping) {
        match self {
            Setting::RealMix => common::real_mix(),
            Setting::Paper => (EnvConfig::default(), Shaping::default()),
        }
    }
}

/// The bench's options.
struct Options {
    actors: usize,
    rounds: usize,
    rotate: usize,
    setting: Setting,
    envs: usize,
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
    let setting = args
        .iter()
        .position(|a| a == "--setting")
        .and_then(|i| args.get(i + 1))
        .map_or(Setting::RealMix, |v| {
            Setting::parse(v)
                .unwrap_or_else(|| panic!("--setting takes real-mix or paper, got {v}"))
        });
    let o = Options {
        actors: value("--actors", 3),
        rounds: value("--rounds", 40),
        rotate: value("--rotate", 0),
        setting,
        envs: value("--envs", 1),
    };
    assert!(
        (1..=16).contains(&o.actors)
            && (1..=10_000).contains(&o.rounds)
            && o.rotate <= 64
            && (1..=16).contains(&o.envs),
        "--actors 1..=16, --rounds 1..=10000, --rotate 0..=64, --envs 1..=16"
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

/// A child: per command byte on stdin ([`ONE_ROLLOUT`], [`FOR_A_WINDOW`]) one rollout of [`N`]
/// decisions per env or a window of them, answered on stdout with an `f64`'s little-endian
/// bytes when done; ends at EOF.
fn child(id: usize, rotate: usize, setting: Setting, envs: usize) {
    let (env, shaping) = setting.env();
    let plant = QuadParams::from_env(&env).expect("the bench's setting is valid");
    let setup = env.setup().expect("the bench's setting is valid");
    let params = common::early_policy();
    let mut rollout =
        Rollout::with_setup(envs, plant, Task::training(), setup, 0.995, 0, id as u32);
    rollout.set_shaping(shaping);
    let mut records = vec![StepRecord::default(); N * envs];
    let mut boot = vec![[0.0f32; 6]; envs];
    let cpus = allowed_cpus();
    let (mut stdin, mut stdout) = (std::io::stdin().lock(), std::io::stdout().lock());
    let mut byte = [0u8; 1];
    let mut one_rollout = || {
        if rotate > 1 {
            // Chunks of whole decisions for every env: records are env-major, so each chunk
            // collects into a buffer of its own length (the bench's records are never read).
            let step = N.div_ceil(rotate);
            for (j, t0) in (0..N).step_by(step).enumerate() {
                pin(cpus[(id + j) % cpus.len()]);
                let n = step.min(N - t0);
                rollout.collect(&params, n, &mut records[..n * envs], &mut boot);
            }
        } else {
            rollout.collect(&params, N, &mut records, &mut boot);
        }
    };
    while stdin.read_exact(&mut byte).is_ok() {
        let t = Instant::now();
        let answer = if byte[0] == FOR_A_WINDOW {
            let mut rollouts = 0u32;
            while t.elapsed() < WINDOW {
                one_rollout();
                rollouts += 1;
            }
            f64::from(rollouts) * (N * envs) as f64 / t.elapsed().as_secs_f64()
        } else {
            one_rollout();
            t.elapsed().as_secs_f64()
        };
        if stdout
            .write_all(&answer.to_le_bytes())
            .and_then(|()| stdout.flush())
            .is_err()
        {
            return;
        }
    }
}

/// Gives the children `ids` the command `what` at once; seconds until the last answered, and
/// each one's answer (in the order of `ids`).
fn round(children: &mut [Child], ids: &[usize], what: u8) -> (f64, Vec<f64>) {
    let t = Instant::now();
    for &i in ids {
        let stdin = children[i]
            .stdin
            .as_mut()
            .expect("the child's stdin is piped");
        stdin
            .write_all(&[what])
            .and_then(|()| stdin.flush())
            .expect("the child reads its stdin");
    }
    let own = ids
        .iter()
        .map(|&i| {
            let mut bytes = [0u8; 8];
            children[i]
                .stdout
                .as_mut()
                .expect("the child's stdout is piped")
                .read_exact(&mut bytes)
                .expect("the child answers each round");
            f64::from_le_bytes(bytes)
        })
        .collect();
    (t.elapsed().as_secs_f64(), own)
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
        let setting = std::env::var("QUADGAIN_TAIL_SETTING")
            .ok()
            .and_then(|v| Setting::parse(&v))
            .unwrap_or(Setting::RealMix);
        let envs = std::env::var("QUADGAIN_TAIL_ENVS")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1);
        child(
            id.parse().expect("the parent sets a numeric id"),
            rotate,
            setting,
            envs,
        );
        return;
    }
    let o = options();
    let exe = std::env::current_exe().expect("the bench knows its own path");
    let mut children: Vec<Child> = (0..o.actors)
        .map(|id| {
            Command::new(&exe)
                .env("QUADGAIN_TAIL_CHILD", id.to_string())
                .env("QUADGAIN_TAIL_ROTATE", o.rotate.to_string())
                .env("QUADGAIN_TAIL_SETTING", o.setting.name())
                .env("QUADGAIN_TAIL_ENVS", o.envs.to_string())
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .spawn()
                .expect("the bench can start itself")
        })
        .collect();
    let all: Vec<usize> = (0..o.actors).collect();
    // Warm-up, then alternate: one rollout alone (each child in turn), all at once.
    round(&mut children, &all, ONE_ROLLOUT);
    let (mut alone, mut together) = (Vec::new(), Vec::new());
    for r in 0..o.rounds {
        alone.push(round(&mut children, &[r % o.actors], ONE_ROLLOUT).0);
        std::thread::sleep(Duration::from_millis(5));
        together.push(round(&mut children, &all, ONE_ROLLOUT).0);
        std::thread::sleep(Duration::from_millis(5));
    }
    // Collecting without pause: each round's decisions per second of all at once (their sum)
    // against one alone's.
    let rates: Vec<f64> = (0..RATE_ROUNDS)
        .map(|r| {
            let one = round(&mut children, &[r % o.actors], FOR_A_WINDOW).1[0];
            let all = round(&mut children, &all, FOR_A_WINDOW).1;
            all.iter().sum::<f64>() / one
        })
        .collect();
    // EOF on its stdin ends each child.
    for c in &mut children {
        drop(c.stdin.take());
        let _ = c.wait();
    }
    let cores = allowed_cpus().len().max(1);
    let (one, makespan) = (median(alone), median(together));
    let spread = one * o.actors as f64 / cores.min(o.actors) as f64;
    let packed = one * o.actors.div_ceil(cores) as f64;
    let rollouts = format!(
        "{} {} rollouts of {N} decisions{}",
        o.actors,
        o.setting.name(),
        if o.envs > 1 {
            format!(" × {} envs", o.envs)
        } else {
            String::new()
        }
    );
    let pinned = if o.rotate > 1 {
        format!(", pinned in {} rotating chunks", o.rotate)
    } else {
        String::new()
    };
    println!(
        "floors: collection tail: {rollouts} at once on {cores} core(s){pinned}: \
         median {:.2} ms against {:.2} ms alone; spread evenly they would take {:.2} ms, left \
         where they start {:.2} ms: {:.2}× the even spread ({} rounds)",
        makespan * 1e3,
        one * 1e3,
        spread * 1e3,
        packed * 1e3,
        makespan / spread,
        o.rounds
    );
    println!(
        "floors: collection without pause: {rollouts}, back to back on {cores} core(s){pinned}, \
         all at once, collect at {:.2}× the rate of one alone (median of {RATE_ROUNDS} \
         alternated rounds of {} ms each, from {:.2}× to {:.2}×; {} if they did not slow each \
         other down)",
        median(rates.clone()),
        WINDOW.as_millis(),
        rates.iter().copied().fold(f64::INFINITY, f64::min),
        rates.iter().copied().fold(0.0, f64::max),
        o.actors.min(cores)
    );
}
