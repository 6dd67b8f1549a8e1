//! `quadgain-select RUN_DIR`: choose a run's checkpoint on training-side data only (the
//! tuning's mix objective and the safety envelope with validation noise seeds;
//! `quadgain_evaluation::select`), and save it as `RUN_DIR/checkpoints/selected.ckpt`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use quadgain_evaluation::select::{
    Policy, SelectError, SelectSettings, numbered_checkpoints, select, table,
};
use quadgain_mdp::EnvConfig;
use quadgain_protocol::checkpoint::{Checkpoint, write_atomically};
use quadgain_protocol::layout::N_PARAMS;

/// Score a run's numbered checkpoints on the mix objective the tuned controllers were
/// searched with (64 seeded mix episodes, ISE/ISE_baseline) and on the 80-step safety
/// envelope flown with validation noise seeds (never the evaluation suite's); choose the
/// best one that diverges on none (docs/sweep.md, "Checkpoint selection"). Writes
/// RUN_DIR/selection.md, RUN_DIR/selection.json and RUN_DIR/checkpoints/selected.ckpt.
#[derive(Debug, Parser)]
#[command(name = "quadgain-select", version)]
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

fn run(cli: &Cli) -> Result<()> {
    let d = SelectSettings::default();
    let settings = SelectSettings {
        episodes: cli.episodes.unwrap_or(d.episodes),
        safety_seeds: cli.validation_seeds.unwrap_or(d.safety_seeds),
        seed_base: cli.seed_base.unwrap_or(d.seed_base),
        margin_m: cli.margin.unwrap_or(d.margin_m),
    };
    settings.validate().context("invalid option")?;
    let config = cli.run_dir.join("config.toml");
    let text = std::fs::read_to_string(&config)
        .with_context(|| format!("reading the run's {}", config.display()))?;
    let env = EnvConfig::from_toml_table(&text, &config.display().to_string())
        .map_err(anyhow::Error::msg)?;
    let plant = quadgain_mdp::QuadParams::from_env(&env).context("invalid plant")?;
    let dir = cli.run_dir.join("checkpoints");
    let all = numbered_checkpoints(&dir, 0)?;
    let last = all.last().map_or(0, |(u, _)| *u);
    let from = cli.from_update.unwrap_or(last / 2);
    let files: Vec<(u64, PathBuf)> = all.into_iter().filter(|(u, _)| *u >= from).collect();
    if files.is_empty() {
        return Err(SelectError::NoCheckpoint { dir, from }.into());
    }
    let policy = |update: u64, path: PathBuf, ckpt: Checkpoint| -> Result<Policy> {
        if ckpt.params.len() != N_PARAMS {
            anyhow::bail!(
                "{}: holds {} parameters, this build's layout has {N_PARAMS}",
                path.display(),
                ckpt.params.len()
            );
        }
        Ok(Policy {
            update,
            path,
            params: ckpt.params,
        })
    };
    let mut policies = files
        .into_iter()
        .map(|(update, path)| policy(update, path.clone(), Checkpoint::load(&path)?))
        .collect::<Result<Vec<_>>>()?;
    // The final policy is in latest.ckpt only when the run's last update is not a multiple of
    // `checkpoint_every`: a candidate too, under its own update number.
    let latest = dir.join("latest.ckpt");
    if latest.exists() {
        let ckpt = Checkpoint::load(&latest)?;
        let update = ckpt.header.update_index;
        if update > last {
            policies.push(policy(update, latest, ckpt)?);
        }
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cli.threads.map_or(0, usize::from))
        .build()
        .context("building the thread pool")?;
    let sel = pool.install(|| select(&plant, &settings, &policies))?;
    let md = table(&sel);
    let chosen = sel.chosen();
    let bytes = std::fs::read(&chosen.path)
        .with_context(|| format!("reading {}", chosen.path.display()))?;
    let out = dir.join("selected.ckpt");
    write_atomically(&out, &bytes)?;
    // Read back through the verifying loader: the copy is a valid checkpoint.
    Checkpoint::load(&out)?;
    let json = serde_json::to_string_pretty(&sel).context("serialising the selection")?;
    for (name, body) in [("selection.md", &md), ("selection.json", &json)] {
        write_atomically(&cli.run_dir.join(name), body.as_bytes())?;
    }
    print!("{md}");
    eprintln!("wrote {}", out.display());
    Ok(())
}

fn main() -> ExitCode {
    quadgain_protocol::transport::owner_only_files();
    match run(&Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("quadgain-select: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
