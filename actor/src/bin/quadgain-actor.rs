//! `quadgain-actor`: steps environments with the newest policy of a running learner and
//! publishes trajectory fragments to it over iceoryx2.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use quadgain_actor::service::{ActorConfig, run_actor};
use quadgain_actor::{EnvConfig, PlantPreset};

/// Join a quadgain run as an actor. With only `--run-id` it joins a running learner and takes
/// every other setting (seed, fragment size, mode) from it.
#[derive(Debug, Parser)]
#[command(name = "quadgain-actor", version)]
struct Args {
    /// Run to join (the learner's --run-id).
    #[arg(long)]
    run_id: String,
    /// Actor id (seeds the samplers with the run seed and env id); default: the lowest free id.
    #[arg(long)]
    actor_id: Option<u32>,
    /// Environments this actor steps, 1..=32.
    #[arg(long, default_value_t = 1)]
    envs: usize,
    /// Seconds to wait for the learner to appear, 1..=3600.
    #[arg(long, default_value_t = 30)]
    join_timeout_s: u64,
    /// Seconds the learner may be gone before this actor exits non-zero, 1..=60.
    #[arg(long, default_value_t = 5)]
    learner_timeout_s: u64,
    /// Plant preset: ideal (SPEC 1.1) or real (SPEC 5.2). Default: ideal.
    #[arg(long, value_name = "ideal|real", conflicts_with = "env_config")]
    plant: Option<String>,
    /// Take the plant from the [env] table of this TOML file (e.g. the run's config.toml).
    #[arg(long, value_name = "FILE")]
    env_config: Option<std::path::PathBuf>,
}

fn config(args: Args) -> Result<ActorConfig, String> {
    if !(1..=3600).contains(&args.join_timeout_s) {
        return Err(format!(
            "--join-timeout-s {} is out of range: allowed 1..=3600",
            args.join_timeout_s
        ));
    }
    if !(1..=60).contains(&args.learner_timeout_s) {
        return Err(format!(
            "--learner-timeout-s {} is out of range: allowed 1..=60",
            args.learner_timeout_s
        ));
    }
    let mut cfg = ActorConfig::new(&args.run_id);
    let env = match (&args.plant, &args.env_config) {
        (Some(name), _) => EnvConfig::preset(
            name.parse::<PlantPreset>()
                .map_err(|e| format!("--plant: {e}"))?,
        ),
        (None, Some(path)) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| format!("--env-config {}: {e}", path.display()))?;
            cfg.gamma = ppo_gamma(&text).unwrap_or(cfg.gamma);
            EnvConfig::from_toml_table(&text, &path.display().to_string())?
        }
        (None, None) => EnvConfig::default(),
    };
    cfg.params = env.resolve().map_err(|e| e.to_string())?;
    cfg.setup = env.setup().map_err(|e| e.to_string())?;
    cfg.actor_id = args.actor_id;
    cfg.n_envs = args.envs;
    cfg.join_timeout = Duration::from_secs(args.join_timeout_s);
    cfg.learner_timeout = Duration::from_secs(args.learner_timeout_s);
    Ok(cfg)
}

/// `ppo.gamma` of a run configuration, if it sets one (the discount of truncation
/// bootstraps; the learner validates the file, so a bad value never gets this far).
fn ppo_gamma(text: &str) -> Option<f32> {
    #[derive(serde::Deserialize)]
    struct Ppo {
        gamma: Option<f64>,
    }
    #[derive(serde::Deserialize)]
    struct Doc {
        ppo: Option<Ppo>,
    }
    let doc: Doc = toml::from_str(text).ok()?;
    doc.ppo?.gamma.map(|g| g as f32)
}

fn main() -> ExitCode {
    quadgain_protocol::transport::owner_only_files();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cfg = match config(Args::parse()) {
        Ok(c) => c,
        Err(msg) => {
            eprintln!("error: {msg}");
            return ExitCode::from(2);
        }
    };
    match run_actor(&cfg) {
        Ok(summary) => {
            tracing::info!(
                actor_id = summary.actor_id,
                fragments = summary.fragments_sent,
                env_steps = summary.env_steps,
                rejected = summary.rejected.total(),
                peak_rss_mib = format!(
                    "{:.1}",
                    quadgain_protocol::message::peak_rss_kib() as f64 / 1024.0
                ),
                "actor done"
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: actor: {e}");
            ExitCode::FAILURE
        }
    }
}
