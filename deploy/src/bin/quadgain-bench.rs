//! `quadgain-bench`: the end-to-end figures behind `deploy/bench.sh` — the paper run (sync and
//! async) with its time breakdown and CPU use, a scaling table over actor and env counts (full
//! training, and collection alone), and a long run's memory — as Markdown.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use quadgain_deploy::launch::{ActorNice, LaunchConfig, launch};
use quadgain_evaluation::{EvalReport, PAPER_REDUCTION_PCT};
use quadgain_learner::run_config::{Mode, RunConfig};
use quadgain_protocol::run_dir::RunDir;

/// Run the end-to-end benchmarks and print a Markdown report.
#[derive(Debug, Parser)]
#[command(name = "quadgain-bench", version)]
struct Args {
    /// Also write the report to FILE.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Work directory for the runs, kept [default: a fresh temporary directory, removed after
    /// a successful benchmark].
    #[arg(long)]
    work_dir: Option<PathBuf>,
    /// Updates per configuration of the scaling table, 1..=100.
    #[arg(long, default_value_t = 4)]
    scaling_updates: u64,
    /// Skip the scaling tables.
    #[arg(long)]
    no_scaling: bool,
    /// Pairs of paper runs without and with the live evaluator, 0..=10 (0 skips the table).
    #[arg(long, default_value_t = 3)]
    live_eval_pairs: usize,
    /// Updates per configuration of the collection-only table (`run.bench_collect_only`),
    /// 2..=1000.
    #[arg(long, default_value_t = 100)]
    collect_updates: u64,
    /// The memory run trains this many times the paper's steps, 0..=100 (0 = no memory run).
    #[arg(long, default_value_t = 10)]
    memory_factor: u64,
    /// Also train and evaluate seeds 0..N of the paper run in sync and in async mode and
    /// tabulate their learning results, 0..=20 (0 = skip).
    #[arg(long, default_value_t = 0)]
    learning_seeds: u64,
    /// Niceness of the actors in the async runs (the async paper run and the collection
    /// table), 0..=19 [default: the launcher's, 19].
    #[arg(long)]
    async_actor_nice: Option<u8>,
    /// A line of `cargo bench --bench ppo -- --ratio-only` output to include (bench.sh).
    #[arg(long)]
    update_ratio_line: Option<String>,
    /// Also copy the date line, the targets table and the scaling tables into FILE (the
    /// README), replacing what stands between `<!-- bench:begin -->` and `<!-- bench:end -->`.
    #[arg(long)]
    readme: Option<PathBuf>,
}

const BEGIN: &str = "<!-- bench:begin -->";
const END: &str = "<!-- bench:end -->";

/// `text` with the part between the markers replaced by `block`.
fn splice(text: &str, block: &str) -> Result<String> {
    let (Some(a), Some(b)) = (text.find(BEGIN), text.find(END)) else {
        anyhow::bail!("the README has no {BEGIN} … {END} markers");
    };
    anyhow::ensure!(a < b, "{END} comes before {BEGIN}");
    Ok(format!("{}{BEGIN}\n{block}\n{}", &text[..a], &text[b..]))
}

/// The report, and the part of it that goes into the README.
struct Report {
    md: String,
    readme: String,
}

/// CPU time and peak RSS of this process's reaped children, from getrusage(RUSAGE_CHILDREN).
fn children_usage() -> (Duration, u64) {
    // SAFETY: getrusage fills the struct we own; RUSAGE_CHILDREN is always valid.
    let mut ru: libc::rusage = unsafe { core::mem::zeroed() };
    unsafe {
        libc::getrusage(libc::RUSAGE_CHILDREN, &mut ru);
    }
    let tv = |t: libc::timeval| Duration::new(t.tv_sec as u64, t.tv_usec as u32 * 1000);
    (tv(ru.ru_utime) + tv(ru.ru_stime), ru.ru_maxrss as u64)
}

/// One child process of the bench as sampled from `/proc`.
#[derive(Debug, Clone)]
struct Proc {
    /// `comm` of the process (`quadgain-learne`, `quadgain-actor`; 15 characters at most).
    name: String,
    /// utime + stime at the last sample, s.
    cpu_s: f64,
    /// (seconds since the sampler started, resident set KiB) per sample.
    rss: Vec<(f64, u64)>,
}

/// Samples every child of this process (the launcher's learner and actors, the evaluation)
/// every `interval`: CPU time and resident set from `/proc/PID/stat` and `/proc/PID/statm`.
struct Sampler {
    stop: Arc<AtomicBool>,
    handle: std::thread::JoinHandle<BTreeMap<i32, Proc>>,
}

impl Sampler {
    fn start(interval: Duration) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let handle = std::thread::spawn(move || {
            let t0 = Instant::now();
            let mut procs = BTreeMap::new();
            // SAFETY: sysconf only reads configuration values.
            let (tick, page_kib) = unsafe {
                (
                    libc::sysconf(libc::_SC_CLK_TCK).max(1) as f64,
                    (libc::sysconf(libc::_SC_PAGESIZE).max(1024) / 1024) as u64,
                )
            };
            while !flag.load(Ordering::Relaxed) {
                sample(&mut procs, t0.elapsed().as_secs_f64(), tick, page_kib);
                std::thread::sleep(interval);
            }
            procs
        });
        Self { stop, handle }
    }

    fn finish(self) -> BTreeMap<i32, Proc> {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().unwrap_or_default()
    }
}

fn sample(procs: &mut BTreeMap<i32, Proc>, t: f64, tick: f64, page_kib: u64) {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return;
    };
    for task in tasks.flatten() {
        let Ok(children) = std::fs::read_to_string(task.path().join("children")) else {
            continue;
        };
        for pid in children
            .split_whitespace()
            .filter_map(|p| p.parse::<i32>().ok())
        {
            let (Ok(stat), Ok(statm)) = (
                std::fs::read_to_string(format!("/proc/{pid}/stat")),
                std::fs::read_to_string(format!("/proc/{pid}/statm")),
            ) else {
                continue;
            };
            // comm is in parentheses and may hold spaces; fields after it start at `state`.
            let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
                continue;
            };
            let name = stat[open + 1..close].to_owned();
            let rest: Vec<&str> = stat[close + 1..].split_whitespace().collect();
            let ticks = |i: usize| rest.get(i).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
            // utime and stime are fields 14 and 15 of stat, i.e. 11 and 12 after `comm`.
            let cpu_s = (ticks(11) + ticks(12)) as f64 / tick;
            let rss_kib = statm
                .split_whitespace()
                .nth(1)
                .and_then(|v| v.parse::<u64>().ok())
                .unwrap_or(0)
                * page_kib;
            let p = procs.entry(pid).or_insert_with(|| Proc {
                name: String::new(),
                cpu_s: 0.0,
                rss: Vec::new(),
            });
            // The newest name: a first sample may see the forked launcher before its exec.
            p.name = name;
            p.cpu_s = p.cpu_s.max(cpu_s);
            if rss_kib > 0 {
                p.rss.push((t, rss_kib));
            }
        }
    }
}

struct Outcome {
    train_s: f64,
    /// Largest resident set sampled of any process of the run, KiB.
    max_rss_kib: u64,
    /// CPU time of every process of the training (learner and actors, exact, from
    /// getrusage(RUSAGE_CHILDREN) once they are reaped) over the training wall time, %.
    cpu_pct: f64,
    /// The learner's and the actors' share of that, from the /proc samples (%, approximate:
    /// each process's last sample is up to one interval before it exits).
    learner_cpu_pct: f64,
    actors_cpu_pct: f64,
    env_steps: u64,
    updates: u64,
    summary: serde_json::Value,
    /// metrics.jsonl, one value per update.
    metrics: Vec<serde_json::Value>,
    eval: Option<EvalReport>,
    procs: BTreeMap<i32, Proc>,
}

async fn run(
    name: &str,
    work: &Path,
    config: RunConfig,
    evaluate: bool,
    bin_dir: &Path,
    interval: Duration,
) -> Result<Outcome> {
    run_with(name, work, config, evaluate, false, bin_dir, interval).await
}

/// `--async-actor-nice`, when given (set once in `main`).
static ASYNC_ACTOR_NICE: OnceLock<ActorNice> = OnceLock::new();

/// [`run`], with or without the live evaluator beside the training.
async fn run_with(
    name: &str,
    work: &Path,
    config: RunConfig,
    evaluate: bool,
    live_eval: bool,
    bin_dir: &Path,
    interval: Duration,
) -> Result<Outcome> {
    let run_dir = work.join(name);
    let _ = std::fs::remove_dir_all(&run_dir);
    let (cpu0, _) = children_usage();
    let sampler = Sampler::start(interval);
    let mode = config.run.mode;
    // Training only: the evaluation runs below, after the CPU time is taken.
    let out = launch(LaunchConfig {
        run_id: quadgain_deploy::run_id::run_id_for_dir(&run_dir),
        run_dir: run_dir.clone(),
        config,
        resume: false,
        bin_dir: bin_dir.to_path_buf(),
        evaluate: false,
        restart_actors: false,
        live_eval,
        actor_nice: match (mode, ASYNC_ACTOR_NICE.get()) {
            (Mode::Async, Some(&n)) => n,
            _ => ActorNice::default_for(mode),
        },
    })
    .await
    .with_context(|| format!("run {name}"))?;
    let procs = sampler.finish();
    let (cpu1, _) = children_usage();
    // From the samples: getrusage's maximum would include whatever ran before the bench
    // (bash.sh's cargo, reaped by the same process before its exec).
    let max_rss_kib = procs
        .values()
        .flat_map(|p| p.rss.iter().map(|r| r.1))
        .max()
        .unwrap_or(0);
    let layout = RunDir::new(&run_dir);
    let read = |p: PathBuf| -> Result<serde_json::Value> {
        let text =
            std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
        Ok(serde_json::from_str(&text)?)
    };
    let eval = if evaluate {
        // What the launcher runs after training (without the plots).
        let status = std::process::Command::new(bin_dir.join("quadgain-eval"))
            .arg("--checkpoint")
            .arg(layout.latest_checkpoint())
            .arg("--json")
            .arg(layout.eval_json())
            .stdout(std::process::Stdio::null())
            .status()
            .context("running quadgain-eval")?;
        anyhow::ensure!(status.success(), "quadgain-eval failed: {status}");
        Some(
            serde_json::from_value::<EvalReport>(read(layout.eval_json())?)
                .context("parsing eval.json")?,
        )
    } else {
        None
    };
    let summary = read(layout.summary())?;
    let metrics_path = layout.metrics();
    let metrics = std::fs::read_to_string(&metrics_path)
        .with_context(|| format!("reading {}", metrics_path.display()))?
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let cpu_s = (cpu1 - cpu0).as_secs_f64();
    let share = |prefix: &str| {
        100.0
            * procs
                .values()
                .filter(|p| p.name.starts_with(prefix))
                .map(|p| p.cpu_s)
                .sum::<f64>()
            / out.train_s.max(1e-9)
    };
    Ok(Outcome {
        train_s: out.train_s,
        max_rss_kib,
        cpu_pct: 100.0 * cpu_s / out.train_s.max(1e-9),
        learner_cpu_pct: share("quadgain-learn"),
        actors_cpu_pct: share("quadgain-actor"),
        env_steps: summary["env_steps"].as_u64().unwrap_or(0),
        updates: summary["updates"].as_u64().unwrap_or(0),
        eval,
        summary,
        metrics,
        procs,
    })
}

/// Steady-state env steps/s from metrics.jsonl: steps between the first and the last update
/// over the wall time between them (start-up and joining excluded); the whole run's rate
/// if there is only one update.
fn steady_rate(o: &Outcome) -> f64 {
    let at = |m: &serde_json::Value| {
        (
            m["env_steps"].as_f64().unwrap_or(f64::NAN),
            m["wall_s"].as_f64().unwrap_or(f64::NAN),
        )
    };
    match (o.metrics.first(), o.metrics.last()) {
        (Some(a), Some(b)) if o.metrics.len() > 1 => {
            let ((s0, t0), (s1, t1)) = (at(a), at(b));
            (s1 - s0) / (t1 - t0)
        }
        _ => o.env_steps as f64 / o.train_s,
    }
}

/// A target's verdict cell.
fn met(ok: bool) -> &'static str {
    if ok { "met" } else { "**missed**" }
}

fn breakdown_rows(s: &serde_json::Value) -> String {
    let b = &s["breakdown"];
    let wall = b["wall_s"].as_f64().unwrap_or(f64::NAN);
    let mut t = String::from("| phase | s | share |\n|---|---|---|\n");
    for (name, key) in [
        ("process start-up", "startup_s"),
        ("waiting for fragments", "wait_s"),
        ("— of which rollout (slowest actor)", "rollout_s"),
        ("values + GAE", "assemble_s"),
        ("PPO update", "update_s"),
        ("weight broadcast", "publish_s"),
        ("checkpoints + metrics I/O", "io_s"),
        ("other", "other_s"),
    ] {
        let v = b[key].as_f64().unwrap_or(f64::NAN);
        t += &format!("| {name} | {v:.3} | {:.1} % |\n", 100.0 * v / wall);
    }
    t += &format!(
        "\nIPC: fragments p50 {:.0} µs, p99 {:.0} µs; weights p50 {:.0} µs, p99 {:.0} µs; {:.2} % of the run.\n",
        b["fragment_latency_p50_us"].as_f64().unwrap_or(f64::NAN),
        b["fragment_latency_p99_us"].as_f64().unwrap_or(f64::NAN),
        b["weights_latency_p50_us"].as_f64().unwrap_or(f64::NAN),
        b["weights_latency_p99_us"].as_f64().unwrap_or(f64::NAN),
        b["ipc_share_pct"].as_f64().unwrap_or(f64::NAN),
    );
    t
}

fn eval_cell(e: &Option<EvalReport>) -> String {
    let Some(e) = e else {
        return "—".into();
    };
    e.trajectories
        .iter()
        .map(|t| format!("{:.1}", t.ise_change_pct))
        .collect::<Vec<_>>()
        .join(" / ")
}

/// `ppo.n_envs = n·k` environments of `n` actors, `steps` steps per env in total.
fn scaled(n: usize, k: usize, updates: u64) -> RunConfig {
    let mut cfg = RunConfig::default();
    cfg.run.actors = n;
    cfg.run.envs_per_actor = k;
    cfg.ppo.n_envs = n * k;
    cfg.ppo.total_timesteps = updates * (n * k * cfg.ppo.n_steps) as u64;
    cfg
}

async fn report(args: &Args, work: &Path, bin_dir: &Path) -> Result<Report> {
    let mut head = format!(
        "Measured {} on {} ({} cores) by `deploy/bench.sh`.\n\n",
        humantime::format_rfc3339_seconds(std::time::SystemTime::now()),
        cpu_model(),
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    let mut targets = String::from("| target (issue 5) | measured | |\n|---|---|---|\n");
    let mut scaling = String::new();
    let mut md = String::from(
        "## Paper run\n\n`deploy/run-local.sh` with `deploy/paper.toml` (3 actors, 245 760 steps); CPU is the \
         learner's and actors' utime + stime over the training wall time (evaluation excluded).\n\n\
         | paper run | training s | vs SB3 109 s | CPU (all processes) | learner / actors CPU | peak RSS learner / largest process | ΔISE waypoints / circle / figure_eight % |\n\
         |---|---|---|---|---|---|---|\n",
    );
    let mut paper = Vec::new();
    let mut live_ratio = None;
    for mode in [Mode::Sync, Mode::Async] {
        let mut cfg = RunConfig::default();
        cfg.run.mode = mode;
        let name = format!("paper-{mode:?}").to_lowercase();
        let o = run(&name, work, cfg, true, bin_dir, Duration::from_millis(100)).await?;
        md += &format!(
            "| {mode:?} | {:.2} | {:.1}× | {:.0} % | {:.0} % / {:.0} % | {:.1} / {:.1} MiB | {} |\n",
            o.train_s,
            109.0 / o.train_s,
            o.cpu_pct,
            o.learner_cpu_pct,
            o.actors_cpu_pct,
            o.summary["peak_rss_kib"].as_f64().unwrap_or(f64::NAN) / 1024.0,
            o.max_rss_kib as f64 / 1024.0,
            eval_cell(&o.eval)
        );
        paper.push(o);
    }
    let (sync, asy) = (&paper[0], &paper[1]);
    md += "\nWhere the sync paper run's learner time goes:\n\n";
    md += &breakdown_rows(&sync.summary);
    md += "\nThe async run's:\n\n";
    md += &breakdown_rows(&asy.summary);
    if args.live_eval_pairs > 0 {
        let (text, ratio) = live_eval_overhead(args.live_eval_pairs, work, bin_dir).await?;
        md += &text;
        live_ratio = Some(ratio);
    }
    if args.learning_seeds > 0 {
        md += &learning_seeds(args.learning_seeds, work, bin_dir).await?;
    }
    targets += &format!(
        "| 1. paper run ≥ 20× SB3 (109 s), aim 40× | sync {:.2} s = {:.1}× | {} |\n",
        sync.train_s,
        109.0 / sync.train_s,
        met(109.0 / sync.train_s >= 20.0)
    );
    if let Some(line) = &args.update_ratio_line {
        md += &format!(
            "\n## PPO update\n\n`cargo bench -p quadgain-learner --bench ppo -- --ratio-only` (plain timer, one run):\n\n> {}\n",
            line.trim()
        );
        let ratio = line
            .split("efficiency ratio ")
            .nth(1)
            .and_then(|r| r.split(';').next())
            .and_then(|r| r.trim().parse::<f64>().ok())
            .unwrap_or(f64::NAN);
        targets += &format!(
            "| 2. update ≥ 0.5 × the 64³ gemm's GFLOP/s, one core | {ratio:.2} | {} |\n",
            met(ratio >= 0.5)
        );
    }
    let b_wait = |o: &Outcome| {
        o.summary["breakdown"]["wait_s"]
            .as_f64()
            .unwrap_or(f64::NAN)
    };
    targets += &format!(
        "| 4. async ≥ 180 % CPU | {:.0} % (sync {:.0} %) | {} |\n\
         | 4. async faster than sync | {:.2} s vs {:.2} s (learner waited {:.2} vs {:.2} s) | {} |\n\
         | 4. async learning result ≥ 40 % on every trajectory (ISE and ITSE) | worst {:.1} % (sync {:.1} %) | {} |\n",
        asy.cpu_pct,
        sync.cpu_pct,
        met(asy.cpu_pct >= 180.0),
        asy.train_s,
        sync.train_s,
        b_wait(asy),
        b_wait(sync),
        met(asy.train_s < sync.train_s),
        -worst_change(&asy.eval),
        -worst_change(&sync.eval),
        met(asy
            .eval
            .as_ref()
            .is_some_and(EvalReport::meets_paper_criterion))
    );
    let ipc = sync.summary["breakdown"]["ipc_share_pct"]
        .as_f64()
        .unwrap_or(f64::NAN);
    targets += &format!(
        "| 5. IPC < 1 % of a run | {ipc:.2} % | {} |\n",
        met(ipc < 1.0)
    );

    if !args.no_scaling {
        scaling += &format!(
            "\nTraining ({} updates of 2048 steps per env, sync, update on 2 threads): env steps/s \
             and updates/s over the training wall time (start-up included).\n\n\
             | actors | envs/actor | env steps/s | updates/s | CPU |\n|---|---|---|---|---|\n",
            args.scaling_updates
        );
        for k in [1usize, 4] {
            for n in [1usize, 2, 3, 4, 6, 8] {
                let cfg = scaled(n, k, args.scaling_updates);
                let name = format!("scale-{n}x{k}");
                let o = run(&name, work, cfg, false, bin_dir, Duration::from_millis(200)).await?;
                scaling += &format!(
                    "| {n} | {k} | {:.0} | {:.2} | {:.0} % |\n",
                    o.env_steps as f64 / o.train_s,
                    o.updates as f64 / o.train_s,
                    o.cpu_pct
                );
            }
        }
        scaling += &format!(
            "\nCollection alone ({} rounds per configuration, async, `run.bench_collect_only = true`: the \
             real actor processes collect and publish, the learner receives and validates every fragment \
             and answers with the next policy version at once, without values, update or checkpoints). \
             env steps/s between the first and the last round:\n\n\
             | actors | envs/actor | env steps/s | vs 1 actor | vs the best of its column | CPU | stale fragments |\n\
             |---|---|---|---|---|---|---|\n",
            args.collect_updates
        );
        for k in [1usize, 4] {
            let mut rows = Vec::new();
            for n in [1usize, 2, 3, 4, 6, 8] {
                let mut cfg = scaled(n, k, args.collect_updates);
                cfg.run.mode = Mode::Async;
                cfg.run.bench_collect_only = true;
                let name = format!("collect-{n}x{k}");
                let o = run(&name, work, cfg, false, bin_dir, Duration::from_millis(200)).await?;
                rows.push((
                    n,
                    steady_rate(&o),
                    o.cpu_pct,
                    o.summary["fragments_stale"].as_u64(),
                ));
            }
            let one = rows[0].1;
            let peak = rows.iter().map(|r| r.1).fold(0.0, f64::max);
            for (n, rate, cpu, stale) in &rows {
                scaling += &format!(
                    "| {n} | {k} | {rate:.0} | {:.2}× | {:.0} % | {cpu:.0} % | {} |\n",
                    rate / one,
                    100.0 * rate / peak,
                    stale.map_or("—".to_owned(), |s| s.to_string())
                );
            }
            let two = rows[1].1 / one;
            let eight = rows[5].1 / peak;
            targets += &format!(
                "| 3. collection 1 → 2 actors ≥ 1.8×, {k} env(s)/actor | {two:.2}× | {} |\n\
                 | 3. collection at 8 actors ≥ 90 % of the peak, {k} env(s)/actor | {:.0} % | {} |\n",
                met(two >= 1.8),
                100.0 * eight,
                met(eight >= 0.9)
            );
        }
    }

    if !scaling.is_empty() {
        md += "\n## Scaling\n";
        md += &scaling;
    }
    if args.memory_factor > 0 {
        let mut cfg = RunConfig::default();
        cfg.ppo.total_timesteps *= args.memory_factor;
        let o = run(
            "memory",
            work,
            cfg,
            false,
            bin_dir,
            Duration::from_millis(500),
        )
        .await?;
        md += &format!(
            "\n## Memory\n\nA sync paper run of {}× the steps ({} updates, {:.1} s): resident set of every process, \
             sampled every 0.5 s from `/proc/PID/statm`; \"after warm-up\" is the first sample after a tenth \
             of the process's life.\n\n\
             | process | after warm-up MiB | last MiB | peak MiB | growth (largest after warm-up vs at warm-up) |\n|---|---|---|---|---|\n",
            args.memory_factor, o.updates, o.train_s
        );
        let mut worst: f64 = 0.0;
        for (pid, p) in &o.procs {
            let (Some(&(t0, _)), Some(&(t1, last))) = (p.rss.first(), p.rss.last()) else {
                continue;
            };
            let warm = p
                .rss
                .iter()
                .find(|(t, _)| *t >= t0 + 0.1 * (t1 - t0))
                .map_or(last, |&(_, r)| r);
            let peak = p.rss.iter().map(|r| r.1).max().unwrap_or(0);
            // The largest sample after warm-up against the one at warm-up (the last sample can
            // fall into the shutdown, when memory is being returned).
            let peak_after = p
                .rss
                .iter()
                .filter(|(t, _)| *t >= t0 + 0.1 * (t1 - t0))
                .map(|r| r.1)
                .max()
                .unwrap_or(last);
            let growth = 100.0 * (peak_after as f64 - warm as f64) / warm.max(1) as f64;
            worst = worst.max(growth);
            md += &format!(
                "| {} ({pid}) | {:.1} | {:.1} | {:.1} | {growth:+.1} % |\n",
                p.name,
                warm as f64 / 1024.0,
                last as f64 / 1024.0,
                peak as f64 / 1024.0
            );
        }
        targets += &format!(
            "| 6. no memory growth over a {}× run (largest RSS after warm-up ≤ +2 % of the RSS at warm-up) | worst {worst:+.1} % | {} |\n",
            args.memory_factor,
            met(worst <= 2.0)
        );
    }
    if let Some(r) = live_ratio {
        targets += &format!(
            "| 7. (issue 7) the live evaluator does not slow training: sync paper run with / \
             without `--live-eval`, ratio of medians ≤ 1.03 | {r:.3} | {} |\n",
            met(r <= 1.03)
        );
    }
    head += "## Targets\n\n";
    // Rows in the order (they are measured in another); the header stays first.
    let mut rows: Vec<&str> = targets.lines().collect();
    let body = rows.split_off(2);
    let mut body: Vec<&str> = body;
    body.sort_by_key(|r| r.get(2..3).unwrap_or("").to_owned());
    let targets = rows.into_iter().chain(body).collect::<Vec<_>>().join("\n") + "\n";
    head += &targets;
    head += "\n";
    let readme = format!("{head}{scaling}");
    Ok(Report {
        md: head + &md,
        readme,
    })
}

/// Median of `xs` (not empty).
fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    if n % 2 == 1 {
        xs[n / 2]
    } else {
        (xs[n / 2 - 1] + xs[n / 2]) / 2.0
    }
}

/// The least improvement of a run's evaluation ([`EvalReport::worst_change_pct`]); NaN if it
/// was not evaluated.
fn worst_change(e: &Option<EvalReport>) -> f64 {
    e.as_ref().map_or(f64::NAN, EvalReport::worst_change_pct)
}

/// Seeds 0..n of the paper run, sync and async alternated, each evaluated.
async fn learning_seeds(n: u64, work: &Path, bin_dir: &Path) -> Result<String> {
    let mut md = format!(
        "\nLearning result of the paper run for seeds 0–{} (`quadgain-bench --learning-seeds {n}`): \
         ΔISE waypoints / circle / figure_eight %, and the worst ΔISE or ΔITSE of the three \
         (target ≤ −40 %):\n\n| seed | sync | worst | async | worst |\n|---|---|---|---|---|\n",
        n - 1
    );
    let (mut w_sync, mut w_async) = (Vec::new(), Vec::new());
    for seed in 0..n {
        let mut cells = Vec::new();
        for mode in [Mode::Sync, Mode::Async] {
            let mut cfg = RunConfig::default();
            cfg.run.mode = mode;
            cfg.ppo.seed = seed;
            let name = format!("seed-{seed}-{mode:?}").to_lowercase();
            let o = run(&name, work, cfg, true, bin_dir, Duration::from_millis(200)).await?;
            let w = worst_change(&o.eval);
            match mode {
                Mode::Sync => w_sync.push(w),
                Mode::Async => w_async.push(w),
            }
            cells.push(format!("{} | {w:.1}", eval_cell(&o.eval)));
        }
        md += &format!("| {seed} | {} |\n", cells.join(" | "));
    }
    let met = |v: &[f64]| v.iter().filter(|&&w| w <= -PAPER_REDUCTION_PCT).count();
    md += &format!(
        "\nSeeds meeting −40 % on every trajectory: sync {} of {n}, async {} of {n}; median worst: \
         sync {:.1} %, async {:.1} %.\n",
        met(&w_sync),
        met(&w_async),
        median(w_sync.clone()),
        median(w_async.clone()),
    );
    Ok(md)
}

/// The live evaluator's section of the report, and the ratio of the median training times
/// with / without it: the sync paper run without and with `--live-eval`, alternated `pairs`
/// times in this run, so both see the same machine (training wall times, their ratio, and
/// what the follower scored).
async fn live_eval_overhead(pairs: usize, work: &Path, bin_dir: &Path) -> Result<(String, f64)> {
    let (mut off, mut on) = (Vec::new(), Vec::new());
    let (mut scored, mut skipped, mut versions) = (Vec::new(), Vec::new(), 0u64);
    let mut with_safety = Vec::new();
    for i in 0..pairs {
        for live in [false, true] {
            let name = format!("live-{}-{i}", if live { "on" } else { "off" });
            let o = run_with(
                &name,
                work,
                RunConfig::default(),
                false,
                live,
                bin_dir,
                Duration::from_millis(200),
            )
            .await?;
            if !live {
                off.push(o.train_s);
                continue;
            }
            on.push(o.train_s);
            versions = o.updates + 1;
            let p = RunDir::new(work.join(&name)).eval_curve();
            let text =
                std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
            let lines: Vec<serde_json::Value> = text
                .lines()
                .map(serde_json::from_str)
                .collect::<Result<_, _>>()
                .with_context(|| format!("parsing {}", p.display()))?;
            scored.push(lines.len() as f64);
            with_safety.push(
                lines
                    .iter()
                    .filter(|l| l["safety_steps"].as_u64().is_some_and(|n| n > 0))
                    .count() as f64,
            );
            skipped.push(
                lines
                    .iter()
                    .filter_map(|l| l["skipped_before"].as_f64())
                    .sum::<f64>(),
            );
        }
    }
    let (m_off, m_on) = (median(off.clone()), median(on.clone()));
    let spread = |v: &[f64]| {
        let (lo, hi) = v.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        });
        hi / lo
    };
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.2}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let text = format!(
        "\nLive evaluator (`--live-eval`: scoring at SCHED_IDLE, the safety envelope every 10 \
         versions and for the final one) beside the sync paper run, {pairs} pair(s) alternated in \
         this run:\n\n\
         | | training s (each run) | median | slowest / fastest |\n|---|---|---|---|\n\
         | without | {} | {m_off:.2} | {:.3} |\n| with | {} | {m_on:.2} | {:.3} |\n\n\
         Ratio with / without (medians): **{:.3}** (issue 7 asks for no measurable slow-down: \
         within the run-to-run noise, ≤ ~1.03). The follower scored a median {:.0} of the \
         {versions} policy versions (0–{}), {:.0} of them with the safety envelope, and skipped \
         {:.0}; it always scores the final one in full.\n\n\
         Why it used to cost 1.34× (2026-12-12 16:46Z, rayon): the update forked and joined \
         twice per minibatch with `rayon::join`, whose idle workers spin with \
         `sched_yield` before they sleep; a yield hands the core to any runnable thread, the \
         follower's SCHED_IDLE scorer included, and the yielding thread, still runnable, gets \
         it back only at a tick, since wake-up preemption needs a wake-up. The update now forks \
         on `learner::two_core` (a persistent helper; both sides spin with `spin_loop` ≤ 50 µs, \
         then block on a futex, so a woken update thread preempts the scorer at once), and the \
         follower flies the safety envelope (~87 % of a scoring) every 10 versions. \
         `cargo bench -p quadgain-learner --bench fork_join` shows the mechanism alone: the \
         update's fork/join pattern beside two SCHED_IDLE spinners, rayon vs TwoCore.\n",
        list(&off),
        spread(&off),
        list(&on),
        spread(&on),
        m_on / m_off,
        median(scored),
        versions.saturating_sub(1),
        median(with_safety),
        median(skipped),
    );
    Ok((text, m_on / m_off))
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_owned())
        })
        .unwrap_or_else(|| "an unknown CPU".into())
}

fn main() -> Result<()> {
    let args = Args::parse();
    if let Some(n) = args.async_actor_nice {
        let nice = ActorNice::new(n).ok_or_else(|| {
            anyhow::anyhow!("--async-actor-nice {n} is out of range: allowed 0..=19")
        })?;
        ASYNC_ACTOR_NICE
            .set(nice)
            .expect("main sets it once, before any run");
    }
    if !(2..=1000).contains(&args.collect_updates) {
        anyhow::bail!(
            "--collect-updates {} is out of range: allowed 2..=1000",
            args.collect_updates
        );
    }
    if args.memory_factor > 100 {
        anyhow::bail!(
            "--memory-factor {} is out of range: allowed 0..=100",
            args.memory_factor
        );
    }
    if args.live_eval_pairs > 10 {
        anyhow::bail!(
            "--live-eval-pairs {} is out of range: allowed 0..=10",
            args.live_eval_pairs
        );
    }
    if args.learning_seeds > 20 {
        anyhow::bail!(
            "--learning-seeds {} is out of range: allowed 0..=20",
            args.learning_seeds
        );
    }
    if !(1..=100).contains(&args.scaling_updates) {
        anyhow::bail!(
            "--scaling-updates {} is out of range: allowed 1..=100",
            args.scaling_updates
        );
    }
    let work = match &args.work_dir {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("quadgain-bench-{}", std::process::id())),
    };
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    let bin_dir = std::env::current_exe()?
        .parent()
        .map(Path::to_path_buf)
        .context("cannot locate the quadgain binaries")?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let r = rt.block_on(report(&args, &work, &bin_dir));
    if args.work_dir.is_none() {
        // Its own scratch directory (the runs' checkpoints and logs): kept only on failure.
        match &r {
            Ok(_) => {
                let _ = std::fs::remove_dir_all(&work);
            }
            Err(_) => eprintln!("kept {} for inspection", work.display()),
        }
    }
    let r = r?;
    println!("{}", r.md);
    if let Some(out) = &args.out {
        std::fs::write(out, &r.md).with_context(|| format!("writing {}", out.display()))?;
    }
    if let Some(readme) = &args.readme {
        let text = std::fs::read_to_string(readme)
            .with_context(|| format!("reading {}", readme.display()))?;
        let block = r.readme.replace("## Targets\n\n", "");
        std::fs::write(readme, splice(&text, &block)?)
            .with_context(|| format!("writing {}", readme.display()))?;
    }
    Ok(())
}
