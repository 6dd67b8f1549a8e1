//! Trains PPO in-process (SPEC 2 settings) for one or more seeds, evaluates each trained policy
//! deterministically (SPEC 1.5), prints the table and the seed study's summary
//! ([`quadgain_study::seed_study`]) and writes one checkpoint and training log per seed
//! ([`quadgain_study::study_job`]).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use quadgain_cli::{Failure, UsageContext, finish};
use quadgain_study::inproc::UpdateLog;
use quadgain_study::seed_study::SeedResult;
use quadgain_study::study_job::{SeedDone, StudyEvent, StudyRequest, results_table, run_study};

#[derive(Debug, Parser)]
#[command(
    about = "In-process PPO training on the SPEC task, evaluation table and checkpoints",
    after_help = quadgain_cli::exit::EXIT_CODES
)]
struct Args {
    /// Seeds to train, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
    seeds: Vec<u64>,
    /// Directory for `seed<N>.ckpt`, `seed<N>.log.jsonl` and `study.json` (the configuration,
    /// every seed's evaluation and the summary).
    #[arg(long, default_value = "runs/inproc")]
    out_dir: PathBuf,
    /// Override SPEC's 240 000 environment steps.
    #[arg(long)]
    total_timesteps: Option<u64>,
    /// Override the learning rate (SPEC: 3e-4), after `--config`.
    #[arg(long)]
    learning_rate: Option<f64>,
    /// A run config (`.toml`, as deploy/run-local.sh takes: its `[ppo]` table; its `[env]`
    /// must be the paper's) or a JSON `PpoConfig`; missing keys take SPEC defaults, and
    /// `--seeds` overrides the seed.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print only the final table.
    #[arg(long)]
    quiet: bool,
    /// Seeds trained at once, one per thread, 1..=64 [default: the cores available].
    #[arg(long)]
    jobs: Option<usize>,
}

impl Args {
    /// The study these flags ask for.
    fn request(&self) -> StudyRequest {
        StudyRequest {
            seeds: self.seeds.clone(),
            out_dir: self.out_dir.clone(),
            total_timesteps: self.total_timesteps,
            learning_rate: self.learning_rate,
            config: self.config.clone(),
            jobs: self.jobs,
        }
    }
}

fn main() -> ExitCode {
    finish("quadgain-train-inproc", study(&Args::parse()))
}

/// The study of `args`: a bad flag, config file or value, or an unwritable `--out-dir` is a
/// usage error (exit 2, nothing trained), a failure while training exit 1.
fn study(args: &Args) -> Result<(), Failure> {
    // Every flag is checked before anything is written or trained.
    let config = args.request().resolve().usage()?;
    config.check_outputs().usage()?;
    let quiet = args.quiet;
    let outcome = run_study(&config, &|event| match event {
        StudyEvent::Update { seed, log } if !quiet => println!("{}", update_line(seed, log)),
        StudyEvent::Update { .. } => {}
        StudyEvent::SeedDone(done) => println!("{}", done_line(done)),
    })?;
    print!("{}", results_table(&outcome.rows));
    for SeedResult { seed, wall_s, .. } in &outcome.rows {
        println!("seed {seed}: wall time {wall_s:.1} s");
    }
    if !outcome.rows.is_empty() {
        print!("\n{}", outcome.summary);
    }
    println!("study: {}", outcome.study_json.display());
    Ok(())
}

/// One update's progress line.
fn update_line(seed: u64, log: &UpdateLog) -> String {
    let t = &log.train;
    let mut line = format!(
        "seed {seed} upd {:>3} steps {:>6} ep_rew {:>8.3} ep_len {:>5.0} ev {:>6.3} \
             vloss {:>8.4} pg {:>7.4} kl {:.4} clip {:.3} std {:.3} fps {:>6.0}",
        log.update,
        log.env_steps,
        log.ep_rew_mean.unwrap_or(f64::NAN),
        log.ep_len_mean.unwrap_or(f64::NAN),
        t.explained_variance,
        t.value_loss,
        t.policy_gradient_loss,
        t.approx_kl,
        t.clip_fraction,
        t.std,
        log.fps
    );
    if let Some(w) = log.window {
        line += &format!(
            " | window: {} success, {} deviation, {} timeout, mean return {:.3}",
            w.successes,
            w.deviations,
            w.timeouts,
            w.mean_return().unwrap_or(f64::NAN)
        );
    }
    line
}

/// A trained seed's line.
fn done_line(d: &SeedDone) -> String {
    let SeedDone {
        seed,
        rollout_s,
        update_s,
        ..
    } = d;
    format!(
        "seed {seed}: {} updates, {} steps, {:.1} s (rollouts {rollout_s:.1} s, updates \
             {update_s:.1} s); episodes {} ({} success, {} deviation, {} timeout); checkpoint {}",
        d.updates,
        d.env_steps,
        d.wall_s,
        d.episodes.episodes(),
        d.episodes.successes,
        d.episodes.deviations,
        d.episodes.timeouts,
        d.checkpoint.display()
    )
}
