//! `quadgain-actor`: steps environments with the newest policy of a running learner and
//! publishes trajectory fragments to it over iceoryx2.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use quadgain_actor::service::{ActorConfig, run_actor};
use quadgain_mdp::{EnvConfig, PlantPreset, QuadParams};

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
            let keys = ppo_keys(&text);
            cfg.gamma = keys.gamma.map_or(cfg.gamma, |g| g as f32);
            if let Some(k) = keys.action_repeat {
                cfg.shaping.action_repeat = k;
            }
            if let Some(x) = keys.reward_scale {
                cfg.shaping.reward_scale = x as f32;
            }
            EnvConfig::from_toml_table(&text, &path.display().to_string())?
        }
        (None, None) => EnvConfig::default(),
    };
    cfg.params = QuadParams::from_env(&env).map_err(|e| e.to_string())?;
    cfg.setup = env.setup().map_err(|e| e.to_string())?;
    cfg.actor_id = args.actor_id;
    cfg.n_envs = args.envs;
    cfg.join_timeout = Duration::from_secs(args.join_timeout_s);
    cfg.learner_timeout = Duration::from_secs(args.learner_timeout_s);
    Ok(cfg)
}

/// The `[ppo]` keys an actor needs, where a run configuration sets them: `gamma` (the discount
/// of truncation bootstraps), `action_repeat` and `reward_scale` (the records' shaping). The
/// learner validates the file, so a bad value never gets this far; an action repeat of 0 is
/// still ignored here rather than trusted.
#[derive(Debug, Default, serde::Deserialize)]
struct PpoKeys {
    gamma: Option<f64>,
    action_repeat: Option<u32>,
    reward_scale: Option<f64>,
}

fn ppo_keys(text: &str) -> PpoKeys {
    #[derive(serde::Deserialize)]
    struct Doc {
        ppo: Option<PpoKeys>,
    }
    let mut keys = toml::from_str::<Doc>(text)
        .ok()
        .and_then(|d| d.ppo)
        .unwrap_or_default();
    keys.action_repeat = keys.action_repeat.filter(|&k| k >= 1);
    keys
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

#[cfg(test)]
mod tests {
    use super::*;

    fn args(extra: &[&str]) -> Args {
        let mut v = vec!["quadgain-actor", "--run-id", "r"];
        v.extend_from_slice(extra);
        Args::parse_from(v)
    }

    #[test]
    fn the_plant_and_gamma_come_from_the_run_config() {
        let dir = std::env::temp_dir().join(format!("qg-actor-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("config.toml");
        std::fs::write(
            &file,
            "[ppo]\ngamma = 0.95\nn_steps = 64\n[env]\nplant = \"real\"\ntask = \"mix\"\n",
        )
        .unwrap();
        let cfg = config(args(&["--env-config", file.to_str().unwrap()])).unwrap();
        assert_eq!(cfg.params, quadgain_mdp::QuadParams::REAL);
        assert_eq!(cfg.setup.family, quadgain_mdp::TaskFamily::Mix);
        assert_eq!(cfg.gamma, 0.95);
        assert_eq!(cfg.shaping, quadgain_actor::rollout::Shaping::default());
        std::fs::write(
            &file,
            "[ppo]\naction_repeat = 5\nreward_scale = 0.5\n[env]\nplant = \"real\"\n",
        )
        .unwrap();
        let cfg = config(args(&["--env-config", file.to_str().unwrap()])).unwrap();
        assert_eq!(
            (
                cfg.gamma,
                cfg.shaping.action_repeat,
                cfg.shaping.reward_scale
            ),
            (0.99, 5, 0.5)
        );
        std::fs::write(&file, "[env]\nplant = \"real\"\nrotor_max = 20.0\n").unwrap();
        let err = config(args(&["--env-config", file.to_str().unwrap()])).unwrap_err();
        assert!(err.contains("env.rotor_max = 20"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
        let cfg = config(args(&["--plant", "real"])).unwrap();
        assert_eq!(
            (cfg.params, cfg.gamma),
            (quadgain_mdp::QuadParams::REAL, 0.99)
        );
        let err = config(args(&["--plant", "moon"])).unwrap_err();
        assert!(
            err.contains("--plant") && err.contains("ideal, real"),
            "{err}"
        );
        let cfg = config(args(&[])).unwrap();
        assert_eq!(cfg.params, quadgain_mdp::QuadParams::default());
    }
}
