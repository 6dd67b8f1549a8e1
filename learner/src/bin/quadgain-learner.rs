//! `quadgain-learner`: the PPO learner process of a run; actors join it over iceoryx2.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use clap::Parser;
use quadgain_cli::{Failure, UsageContext, finish};
use quadgain_learner::breakdown::BreakdownSummary;
use quadgain_learner::run_config::{Mode, RunConfig};
use quadgain_learner::service::{LearnerError, LearnerOptions, run_learner};
use quadgain_protocol::run_dir::RunDir;
use quadgain_protocol::transport::{RunDomain, TransportError};

/// Run the learner of a quadgain training run. Settings come from `--config` (a TOML file,
/// `deploy/paper.toml` by default in run-local.sh); the flags below override it.
#[derive(Debug, Parser)]
#[command(name = "quadgain-learner", version, after_help = quadgain_cli::exit::EXIT_CODES)]
struct Args {
    /// Run id: actors join with the same id (1–64 of A-Z a-z 0-9 . _ -).
    #[arg(long)]
    run_id: String,
    /// Run directory (created): config.toml, metrics.jsonl, checkpoints/.
    #[arg(long)]
    run_dir: PathBuf,
    /// TOML configuration (every key optional; defaults are the paper's).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Total environment steps (overrides ppo.total_timesteps).
    #[arg(long)]
    steps: Option<u64>,
    /// Seed (overrides ppo.seed).
    #[arg(long)]
    seed: Option<u64>,
    /// sync or async (overrides run.mode).
    #[arg(long)]
    mode: Option<Mode>,
    /// Continue from RUN_DIR/checkpoints/latest.ckpt to the same total.
    #[arg(long)]
    resume: bool,
    /// Never draw the progress bar.
    #[arg(long)]
    no_progress: bool,
    /// Descriptor of RUN_DIR/run.lock, locked by the launcher that starts this learner and
    /// inherited from it (checked to be that file and held); without it the learner takes the
    /// run directory's lock itself.
    #[arg(long, value_name = "FD", hide = true)]
    run_dir_lock_fd: Option<i32>,
}

fn options(
    args: Args,
    started: std::time::Instant,
    bar: indicatif::ProgressBar,
) -> anyhow::Result<LearnerOptions> {
    RunDomain::new(&args.run_id).context("--run-id")?;
    // A resume without --config continues the run's saved configuration.
    let saved = RunDir::new(&args.run_dir).config();
    let mut config = match &args.config {
        Some(p) => RunConfig::load(p)?,
        None if args.resume && saved.exists() => RunConfig::load(&saved)?,
        None => RunConfig::default(),
    };
    if let Some(s) = args.steps {
        config.ppo.total_timesteps = s;
    }
    if let Some(s) = args.seed {
        config.ppo.seed = s;
    }
    if let Some(m) = args.mode {
        config.run.mode = m;
    }
    config.validate(&RunConfig::flags_origin(args.config.as_deref()))?;
    Ok(LearnerOptions {
        run_id: args.run_id,
        run_dir: args.run_dir,
        config,
        resume: args.resume,
        run_dir_lock_fd: args.run_dir_lock_fd,
        progress: (!args.no_progress && std::io::stderr().is_terminal()).then_some(bar),
        started,
    })
}

fn main() -> ExitCode {
    finish("quadgain-learner", learn())
}

/// The learner of the command line: a bad flag, run id or config value (nothing started) is
/// a usage error (exit 2), a stop by SIGINT/SIGTERM exit 130, any other failure exit 1.
fn learn() -> Result<(), Failure> {
    let started = std::time::Instant::now();
    quadgain_protocol::transport::owner_only_files();
    // One progress line, drawn by the learner when asked; log lines print above it.
    let bar = indicatif::ProgressBar::hidden();
    quadgain_cli::init_logging(Some(bar.clone()));
    let opts = options(Args::parse(), started, bar).usage()?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("cannot install the signal handler")?;
    }
    let run_dir = opts.run_dir.clone();
    let result = run_learner(opts, stop);
    if matches!(result, Ok(_) | Err(LearnerError::Interrupted { .. })) {
        print_breakdown(&run_dir);
    }
    let summary = match result {
        Ok(summary) => summary,
        Err(e @ LearnerError::RunComplete { .. }) => {
            // Asked to continue a run that is done: it is in the state asked for.
            let _ = writeln!(
                std::io::stderr(),
                "quadgain-learner: learner of {}: {e}",
                run_dir.display()
            );
            return Ok(());
        }
        Err(e) => {
            let class = match &e {
                LearnerError::Interrupted { .. } => Failure::interrupted,
                LearnerError::Transport(TransportError::BadRunId(_))
                | LearnerError::NothingToResume(_)
                | LearnerError::CheckpointLost { .. } => Failure::usage,
                _ => Failure::Runtime,
            };
            return Err(class(
                anyhow::Error::new(e).context(format!("learner of {}", run_dir.display())),
            ));
        }
    };
    // A closed stdout loses the line, not the run: summary.json holds it.
    let _ = writeln!(
        std::io::stdout(),
        "{}",
        serde_json::to_string(&summary).expect("the summary is plain data")
    );
    Ok(())
}

/// The time breakdown of the run's `summary.json` (written at a finished or interrupted run's
/// end; absent when the learner did not get that far) on stderr. A closed stderr loses the
/// table, not the run.
fn print_breakdown(run_dir: &std::path::Path) {
    let breakdown = std::fs::read_to_string(RunDir::new(run_dir).summary())
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| serde_json::from_value::<BreakdownSummary>(v["breakdown"].clone()).ok());
    if let Some(b) = breakdown {
        let _ = write!(std::io::stderr(), "{}", b.table());
    }
}
