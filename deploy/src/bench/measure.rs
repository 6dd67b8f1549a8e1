//! One measured run of the bench: trains through the launcher, samples its processes and
//! reads back what the run wrote (summary, metrics, evaluation).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use quadgain_evaluation::EvalReport;
use quadgain_learner::run_config::{Mode, RunConfig};
use quadgain_protocol::run_dir::RunDir;

use super::BenchError;
use super::sampler::{Proc, Sampler, children_usage};
use crate::launch::{ActorNice, LaunchConfig, launch};

/// Where and how the bench's runs are made.
pub(crate) struct Ctx {
    /// The work directory; run `name` goes to `work/name`.
    pub(crate) work: PathBuf,
    /// Directory of the quadgain binaries.
    pub(crate) bin_dir: PathBuf,
    /// Niceness of the actors in async runs, when not the launcher's default.
    pub(crate) async_actor_nice: Option<ActorNice>,
}

/// What one run measured.
pub(crate) struct Outcome {
    /// Training wall time, s.
    pub(crate) train_s: f64,
    /// Largest resident set sampled of any process of the run, KiB.
    pub(crate) max_rss_kib: u64,
    /// CPU time of every process of the training (learner and actors, exact, from
    /// getrusage(RUSAGE_CHILDREN) once they are reaped) over the training wall time, %.
    pub(crate) cpu_pct: f64,
    /// The learner's and the actors' share of that, from the /proc samples (%, approximate:
    /// each process's last sample is up to one interval before it exits); `None` when no
    /// sample caught a process of that kind (a run shorter than the sampling interval).
    pub(crate) learner_cpu_pct: Option<f64>,
    pub(crate) actors_cpu_pct: Option<f64>,
    /// Env steps and updates trained, from summary.json.
    pub(crate) env_steps: u64,
    pub(crate) updates: u64,
    /// summary.json.
    pub(crate) summary: serde_json::Value,
    /// metrics.jsonl, one value per update.
    pub(crate) metrics: Vec<serde_json::Value>,
    /// The evaluation, when asked for.
    pub(crate) eval: Option<EvalReport>,
    /// Every process sampled, by pid.
    pub(crate) procs: BTreeMap<i32, Proc>,
}

/// Trains `config` as run `name` in the work directory, with or without the live evaluator
/// beside the training, sampling its processes every `interval`; then evaluates it if asked.
pub(crate) async fn run_with(
    ctx: &Ctx,
    name: &str,
    config: RunConfig,
    evaluate: bool,
    live_eval: bool,
    interval: Duration,
) -> Result<Outcome, BenchError> {
    let bin_dir = ctx.bin_dir.as_path();
    let run_dir = ctx.work.join(name);
    let _ = std::fs::remove_dir_all(&run_dir);
    let (cpu0, _) = children_usage();
    let sampler = Sampler::start(interval);
    let mode = config.run.mode;
    // Training only: the evaluation runs below, after the CPU time is taken.
    let local_actors = config.run.actors;
    let out = launch(LaunchConfig {
        run_id: crate::run_id::run_id_for_dir(&run_dir),
        run_dir: run_dir.clone(),
        config,
        resume: false,
        bin_dir: bin_dir.to_path_buf(),
        evaluate: false,
        restart_actors: false,
        live_eval,
        actor_nice: match (mode, ctx.async_actor_nice) {
            (Mode::Async, Some(n)) => n,
            _ => ActorNice::default_for(mode),
        },
        run_lock: None,
        resume_record: None,
        local_actors,
        bridge: None,
    })
    .await
    .map_err(|source| BenchError::Launch {
        name: name.to_owned(),
        source,
    })?;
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
    let read = |p: PathBuf| -> Result<serde_json::Value, BenchError> {
        let text = std::fs::read_to_string(&p).map_err(BenchError::io("reading", &p))?;
        serde_json::from_str(&text).map_err(BenchError::json(&p))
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
            .map_err(BenchError::Eval)?;
        if !status.success() {
            return Err(BenchError::EvalFailed(status));
        }
        Some(
            serde_json::from_value::<EvalReport>(read(layout.eval_json())?)
                .map_err(BenchError::json(&layout.eval_json()))?,
        )
    } else {
        None
    };
    let summary = read(layout.summary())?;
    let metrics_path = layout.metrics();
    let metrics = std::fs::read_to_string(&metrics_path)
        .map_err(BenchError::io("reading", &metrics_path))?
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let cpu_s = (cpu1 - cpu0).as_secs_f64();
    let share = |prefix: &str| {
        let mut sampled = procs
            .values()
            .filter(|p| p.name.starts_with(prefix))
            .peekable();
        sampled.peek()?;
        let cpu_s: f64 = sampled.map(|p| p.cpu_s).sum();
        Some(100.0 * cpu_s / out.train_s.max(1e-9))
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

/// [`run_with`] without the live evaluator.
pub(crate) async fn run(
    ctx: &Ctx,
    name: &str,
    config: RunConfig,
    evaluate: bool,
    interval: Duration,
) -> Result<Outcome, BenchError> {
    run_with(ctx, name, config, evaluate, false, interval).await
}

/// Steady-state env steps/s from metrics.jsonl: steps between the first and the last update
/// over the wall time between them (start-up and joining excluded); the whole run's rate
/// if there is only one update.
pub(crate) fn steady_rate(o: &Outcome) -> f64 {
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

/// `ppo.n_envs = n·k` environments of `n` actors, `steps` steps per env in total.
pub(crate) fn scaled(n: usize, k: usize, updates: u64) -> RunConfig {
    let mut cfg = RunConfig::default();
    cfg.run.actors = n;
    cfg.run.envs_per_actor = k;
    cfg.ppo.n_envs = n * k;
    cfg.ppo.total_timesteps = updates * (n * k * cfg.ppo.n_steps) as u64;
    cfg
}
