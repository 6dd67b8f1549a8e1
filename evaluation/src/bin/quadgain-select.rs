//! `quadgain-select RUN_DIR`: choose a run's checkpoint on training-side data only (the
//! tuning's mix objective and the safety envelope with validation noise seeds;
//! `quadgain_evaluation::select`), and save it as `RUN_DIR/checkpoints/selected.ckpt`. The
//! flags are checked here; the selection is `quadgain_evaluation::select::run_selection`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::Parser;
use quadgain_cli::{Failure, UsageContext, finish};
use quadgain_evaluation::select::{self, SelectError, SelectJob, SelectSettings, run_selection};

/// Score a run's numbered checkpoints on the mix objective the tuned controllers were
/// searched with (64 seeded mix episodes, ISE/ISE_baseline) and on the 80-step safety
/// envelope flown with validation noise seeds (never the evaluation suite's); choose the
/// best one that diverges on none (docs/sweep.md, "Checkpoint selection"). Writes
/// RUN_DIR/selection.md, RUN_DIR/selection.json and RUN_DIR/checkpoints/selected.ckpt.
#[derive(Debug, Parser)]
#[command(name = "quadgain-select", version, after_help = quadgain_cli::exit::EXIT_CODES)]
struct Cli {
    /// The run directory (holds config.toml and checkpoints/update-NNNN.ckpt).
    run_dir: PathBuf,
    /// First update considered [default: half of the last numbered update].
    #[arg(long, value_name = "N")]
    from_update: Option<u64>,
    /// Mix episodes of the objective, 1..=10000 [default: 64].
    #[arg(long, value_name = "E")]
    episodes: Option<usize>,
    /// Validation noise seeds of the envelope, 1..=100 [default: 10].
    #[arg(long, value_name = "K")]
    validation_seeds: Option<usize>,
    /// First validation noise seed, ≥ 1000 [default: 1000000].
    #[arg(long, value_name = "B")]
    seed_base: Option<u64>,
    /// Disqualifying distance on a mix episode, m, 1..=10 [default: 5].
    #[arg(long, value_name = "M")]
    margin: Option<f64>,
    /// Threads [default: every core]; the result does not depend on it.
    #[arg(long, value_name = "N",
          value_parser = clap::value_parser!(u16).range(1..=256))]
    threads: Option<u16>,
}

/// The selection asked for by `cli`, its settings checked.
fn config(cli: &Cli) -> Result<SelectJob> {
    let d = SelectSettings::default();
    let settings = SelectSettings {
        episodes: cli.episodes.unwrap_or(d.episodes),
        safety_seeds: cli.validation_seeds.unwrap_or(d.safety_seeds),
        seed_base: cli.seed_base.unwrap_or(d.seed_base),
        margin_m: cli.margin.unwrap_or(d.margin_m),
    };
    // The library names its fields; the user gave flags.
    settings.validate().map_err(|e| match e {
        SelectError::Setting {
            field,
            value,
            range,
        } => {
            let flag = match field {
                "episodes" => "--episodes",
                "safety_seeds" => "--validation-seeds",
                "seed_base" => "--seed-base",
                "margin_m" => "--margin",
                other => other,
            };
            anyhow::anyhow!("{flag} {value} is out of range: allowed {range}")
        }
        other => anyhow::Error::new(other).context("invalid option"),
    })?;
    Ok(SelectJob {
        run_dir: cli.run_dir.clone(),
        from_update: cli.from_update,
        settings,
        threads: cli.threads.map(usize::from),
    })
}

fn main() -> ExitCode {
    quadgain_protocol::transport::owner_only_files();
    finish("quadgain-select", choose(&Cli::parse()))
}

/// The selection of `cli`: a bad setting, a missing or unwritable run directory, an unusable
/// `config.toml` or no checkpoint to choose from is a usage error (exit 2), a failure while
/// scoring a runtime one.
fn choose(cli: &Cli) -> Result<(), Failure> {
    let job = config(cli).usage()?;
    select::check_outputs(&job.run_dir).usage()?;
    let outcome = run_selection(&job).map_err(|e| {
        if e.is_usage() {
            Failure::usage(e)
        } else {
            Failure::from(e)
        }
    })?;
    print!("{}", outcome.table);
    eprintln!("wrote {}", outcome.selected.display());
    Ok(())
}
