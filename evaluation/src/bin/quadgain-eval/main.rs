//! `quadgain-eval`: score a gain controller on the three evaluation trajectories (SPEC 1.5)
//! and the safety envelope (SPEC 5.1) against the baseline; table, JSON and plots; the
//! searches of tuned static gains (`--tune-static`) and of the gain schedule (`--tune-schedule`);
//! the evaluation suite (`--suite`: trajectories × noise seeds, held-out steps, safety); and
//! the live evaluator of a training run (`--follow`).
//!
//! The flags are parsed and checked here (`cli`, `follow_cli`); the job is
//! `quadgain_evaluation::job::run`, the follower `quadgain_evaluation::follow::run`.

mod cli;
mod follow_cli;

use clap::Parser;
use quadgain_cli::{Failure, UsageContext, finish};
use quadgain_evaluation::job;
use std::process::ExitCode;

/// The name errors are printed with.
const PROG: &str = "quadgain-eval";

fn main() -> ExitCode {
    quadgain_protocol::transport::owner_only_files();
    let cli = cli::Cli::parse();
    if let Err(e) = cli::check_jobs(&cli) {
        e.exit();
    }
    match cli.follow.config() {
        Ok(Some(cfg)) => follow_cli::run(&cfg),
        Ok(None) => finish(PROG, evaluate(cli)),
        Err(e) => finish(PROG, Err(Failure::usage(anyhow::Error::msg(e)))),
    }
}

/// The job of `cli`: its flags, files and settings checked and its outputs probed (exit 2,
/// before any work), then run (exit 1 if it fails).
fn evaluate(cli: cli::Cli) -> Result<(), Failure> {
    let config = cli::eval_config(cli).usage()?;
    config.check_outputs().usage()?;
    job::run(&config, &mut std::io::stdout(), &mut std::io::stderr())?;
    Ok(())
}
