//! `quadgain-bench`: the end-to-end figures behind `deploy/bench.sh` — the paper run (sync and
//! async) with its time breakdown and CPU use, and a scaling table over actor and env counts —
//! as Markdown.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use quadgain_deploy::launch::{LaunchConfig, launch};
use quadgain_learner::run_config::{Mode, RunConfig};

/// Run the end-to-end benchmarks and print a Markdown report.
#[derive(Debug, Parser)]
#[command(name = "quadgain-bench", version)]
struct Args {
    /// Also write the report to FILE.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Work directory for the runs [default: a fresh temporary directory].
    #[arg(long)]
    work_dir: Option<PathBuf>,
    /// Updates per configuration of the scaling table, 1..=100.
    #[arg(long, default_value_t = 4)]
    scaling_updates: u64,
    /// Skip the scaling table.
    #[arg(long)]
    no_scaling: bool,
    /// Pairs of paper runs without and with the live evaluator, 0..=10 (0 skips the table).
    #[arg(long, default_value_t = 3)]
    live_eval_pairs: usize,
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

struct Outcome {
    train_s: f64,
    /// Largest peak RSS of any child so far (getrusage reports the maximum), KiB.
    max_rss_kib: u64,
    cpu_pct: f64,
    env_steps: u64,
    updates: u64,
    summary: serde_json::Value,
    eval: Option<serde_json::Value>,
}

async fn run(
    name: &str,
    work: &Path,
    config: RunConfig,
    evaluate: bool,
    live_eval: bool,
    bin_dir: &Path,
) -> Result<Outcome> {
    let run_dir = work.join(name);
    let _ = std::fs::remove_dir_all(&run_dir);
    let (cpu0, _) = children_usage();
    let out = launch(LaunchConfig {
        run_id: quadgain_deploy::run_id::run_id_for_dir(&run_dir),
        run_dir: run_dir.clone(),
        config,
        resume: false,
        bin_dir: bin_dir.to_path_buf(),
        evaluate,
        restart_actors: false,
        live_eval,
    })
    .await
    .with_context(|| format!("run {name}"))?;
    let (cpu1, max_rss_kib) = children_usage();
    let read = |f: &str| -> Result<serde_json::Value> {
        let p = run_dir.join(f);
        let text =
            std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
        Ok(serde_json::from_str(&text)?)
    };
    let summary = read("summary.json")?;
    // CPU over the training: every child's CPU time (learner, actors, and the evaluation when
    // it ran) over the training wall time.
    let cpu_s = (cpu1 - cpu0).as_secs_f64();
    Ok(Outcome {
        train_s: out.train_s,
        max_rss_kib,
        cpu_pct: 100.0 * cpu_s / (out.train_s + out.eval_s).max(1e-9),
        env_steps: summary["env_steps"].as_u64().unwrap_or(0),
        updates: summary["updates"].as_u64().unwrap_or(0),
        eval: if evaluate {
            read("eval.json").ok()
        } else {
            None
        },
        summary,
    })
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

fn eval_cell(e: &Option<serde_json::Value>) -> String {
    let Some(e) = e else {
        return "—".into();
    };
    e["trajectories"]
        .as_array()
        .map(|ts| {
            ts.iter()
                .map(|t| format!("{:.1}", t["ise_change_pct"].as_f64().unwrap_or(f64::NAN)))
                .collect::<Vec<_>>()
                .join(" / ")
        })
        .unwrap_or_default()
}

async fn report(args: &Args, work: &Path, bin_dir: &Path) -> Result<String> {
    let mut md = format!(
        "Measured {} on {} ({} cores) by `deploy/bench.sh`.\n\n",
        humantime::format_rfc3339_seconds(std::time::SystemTime::now()),
        cpu_model(),
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    md += "| paper run (245 760 steps, 3 actors) | training s | vs SB3 109 s | CPU | peak RSS learner / largest process | ΔISE waypoints / circle / figure_eight % |\n|---|---|---|---|---|---|\n";
    let mut sync_summary = None;
    for mode in [Mode::Sync, Mode::Async] {
        let mut cfg = RunConfig::default();
        cfg.run.mode = mode;
        let name = format!("paper-{mode:?}").to_lowercase();
        let o = run(&name, work, cfg, true, false, bin_dir).await?;
        md += &format!(
            "| {mode:?} | {:.2} | {:.1}× | {:.0} % | {:.1} / {:.1} MiB | {} |\n",
            o.train_s,
            109.0 / o.train_s,
            o.cpu_pct,
            o.summary["peak_rss_kib"].as_f64().unwrap_or(f64::NAN) / 1024.0,
            o.max_rss_kib as f64 / 1024.0,
            eval_cell(&o.eval)
        );
        if mode == Mode::Sync {
            sync_summary = Some(o.summary);
        }
    }
    if let Some(s) = &sync_summary {
        md += "\nWhere the sync paper run's learner time goes:\n\n";
        md += &breakdown_rows(s);
    }
    if args.live_eval_pairs > 0 {
        md += &live_eval_overhead(args.live_eval_pairs, work, bin_dir).await?;
    }
    if !args.no_scaling {
        md += &format!(
            "\nScaling ({} updates of 2048 steps per env, sync):\n\n| actors | envs/actor | env steps/s | updates/s | CPU |\n|---|---|---|---|---|\n",
            args.scaling_updates
        );
        for k in [1usize, 4] {
            for n in [1usize, 2, 3, 4, 6, 8] {
                let mut cfg = RunConfig::default();
                cfg.run.actors = n;
                cfg.run.envs_per_actor = k;
                cfg.ppo.n_envs = n * k;
                cfg.ppo.total_timesteps = args.scaling_updates * (n * k * 2048) as u64;
                let o = run(&format!("scale-{n}x{k}"), work, cfg, false, false, bin_dir).await?;
                md += &format!(
                    "| {n} | {k} | {:.0} | {:.2} | {:.0} % |\n",
                    o.env_steps as f64 / o.train_s,
                    o.updates as f64 / o.train_s,
                    o.cpu_pct
                );
            }
        }
    }
    Ok(md)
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

/// The sync paper run without and with `--live-eval`, alternated `pairs` times in this run, so
/// both see the same machine: training wall times, their ratio, and what the follower scored.
async fn live_eval_overhead(pairs: usize, work: &Path, bin_dir: &Path) -> Result<String> {
    let (mut off, mut on) = (Vec::new(), Vec::new());
    let (mut scored, mut skipped, mut versions) = (Vec::new(), Vec::new(), 0u64);
    for i in 0..pairs {
        for live in [false, true] {
            let name = format!("live-{}-{i}", if live { "on" } else { "off" });
            let o = run(&name, work, RunConfig::default(), false, live, bin_dir).await?;
            if !live {
                off.push(o.train_s);
                continue;
            }
            on.push(o.train_s);
            versions = o.updates + 1;
            let p = work.join(&name).join("eval_curve.jsonl");
            let text =
                std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
            let lines: Vec<serde_json::Value> = text
                .lines()
                .map(serde_json::from_str)
                .collect::<Result<_, _>>()
                .with_context(|| format!("parsing {}", p.display()))?;
            scored.push(lines.len() as f64);
            skipped.push(
                lines
                    .iter()
                    .filter_map(|l| l["skipped_before"].as_f64())
                    .sum::<f64>(),
            );
        }
    }
    let (m_off, m_on) = (median(off.clone()), median(on.clone()));
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.2}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    Ok(format!(
        "\nLive evaluator (`--live-eval`, SCHED_IDLE) beside the sync paper run, {pairs} pair(s) \
         alternated in this run:\n\n\
         | | training s (each run) | median |\n|---|---|---|\n\
         | without | {} | {m_off:.2} |\n| with | {} | {m_on:.2} |\n\n\
         Ratio with / without (medians): **{:.3}**. The follower scored a median {:.0} of the \
         {versions} policy versions (0–{}) and skipped {:.0}; it always scores the final one.\n",
        list(&off),
        list(&on),
        m_on / m_off,
        median(scored),
        versions.saturating_sub(1),
        median(skipped),
    ))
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
    if args.live_eval_pairs > 10 {
        anyhow::bail!(
            "--live-eval-pairs {} is out of range: allowed 0..=10",
            args.live_eval_pairs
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
    let md = rt.block_on(report(&args, &work, &bin_dir))?;
    println!("{md}");
    if let Some(out) = &args.out {
        std::fs::write(out, &md).with_context(|| format!("writing {}", out.display()))?;
    }
    Ok(())
}
