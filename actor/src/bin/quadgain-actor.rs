//! `quadgain-actor`: steps environments with the newest policy of a running learner and
//! publishes trajectory fragments to it over iceoryx2.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use quadgain_actor::service::{ActorConfig, ActorError, run_actor};
use quadgain_cli::{Failure, finish};
use quadgain_protocol::env_config::{EnvConfig, PlantPreset};
use quadgain_protocol::message::{MAX_ACTOR_ID, MAX_ENVS_PER_ACTOR};
use quadgain_protocol::transport::{RunDomain, TransportError};

/// Join a quadgain run as an actor. With only `--run-id` it joins a running learner and takes
/// every other setting from it: seed, fragment size, mode, and the run's contract (plant, task,
/// reward, γ, action repeat, reward scale).
#[derive(Debug, Parser)]
#[command(name = "quadgain-actor", version, after_help = quadgain_cli::exit::EXIT_CODES)]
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
    /// Check that the run flies this plant preset (ideal or real) and exit non-zero if not.
    /// The actor always flies the run's contract, which the learner sends; this is a check.
    #[arg(long, value_name = "ideal|real", conflicts_with = "env_config")]
    plant: Option<String>,
    /// Check that the run's contract matches this TOML file (e.g. the run's config.toml): its
    /// whole [env] table and the [ppo] keys gamma, action_repeat and reward_scale it sets.
    #[arg(long, value_name = "FILE")]
    env_config: Option<std::path::PathBuf>,
}

fn config(args: Args) -> Result<ActorConfig, String> {
    RunDomain::new(&args.run_id).map_err(|e| format!("--run-id: {e}"))?;
    if !(1..=MAX_ENVS_PER_ACTOR).contains(&args.envs) {
        return Err(format!(
            "--envs {} is out of range: allowed 1..={MAX_ENVS_PER_ACTOR}",
            args.envs
        ));
    }
    if let Some(id) = args.actor_id.filter(|&id| id >= MAX_ACTOR_ID) {
        return Err(format!(
            "--actor-id {id} is out of range: allowed 0..={}",
            MAX_ACTOR_ID - 1
        ));
    }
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
    if let Some(name) = &args.plant {
        cfg.claims.plant = Some(
            name.parse::<PlantPreset>()
                .map_err(|e| format!("--plant: {e}"))?,
        );
    }
    if let Some(path) = &args.env_config {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("--env-config {}: {e}", path.display()))?;
        let keys = ppo_keys(&text).map_err(|e| format!("--env-config {}: {e}", path.display()))?;
        cfg.claims.gamma = keys.gamma;
        cfg.claims.action_repeat = keys.action_repeat;
        cfg.claims.reward_scale = keys.reward_scale;
        cfg.claims.env = Some(EnvConfig::from_toml_table(
            &text,
            &format!("--env-config {}", path.display()),
        )?);
    }
    cfg.actor_id = args.actor_id;
    cfg.n_envs = args.envs;
    cfg.join_timeout = Duration::from_secs(args.join_timeout_s);
    cfg.learner_timeout = Duration::from_secs(args.learner_timeout_s);
    Ok(cfg)
}

/// The `[ppo]` keys of a run configuration that reach an actor through the run's contract:
/// `gamma` (the discount of truncation bootstraps), `action_repeat` and `reward_scale` (the
/// records' shaping). Other keys are the learner's and ignored here.
#[derive(Debug, Default, serde::Deserialize)]
struct PpoKeys {
    gamma: Option<f64>,
    action_repeat: Option<u32>,
    reward_scale: Option<f64>,
}

fn ppo_keys(text: &str) -> Result<PpoKeys, String> {
    #[derive(serde::Deserialize)]
    struct Doc {
        ppo: Option<PpoKeys>,
    }
    toml::from_str::<Doc>(text)
        .map(|d| d.ppo.unwrap_or_default())
        .map_err(|e| e.message().to_owned())
}

fn main() -> ExitCode {
    finish("quadgain-actor", act())
}

/// The actor of the command line: a bad flag, run id or `--env-config` file is a usage error
/// (exit 2, nothing joined); any failure of the actor, a conflict with the run's contract
/// included, exit 1.
fn act() -> Result<(), Failure> {
    quadgain_protocol::transport::owner_only_files();
    quadgain_cli::init_logging(None);
    let cfg = config(Args::parse()).map_err(|msg| Failure::usage(anyhow::Error::msg(msg)))?;
    let summary = run_actor(&cfg).map_err(|e| {
        let usage = matches!(
            e,
            ActorError::BadEnvCount(_) | ActorError::Transport(TransportError::BadRunId(_))
        );
        let e = anyhow::Error::new(e).context("actor");
        if usage {
            Failure::usage(e)
        } else {
            Failure::Runtime(e)
        }
    })?;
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
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadgain_protocol::contract::RunContract;

    fn args(extra: &[&str]) -> Args {
        let mut v = vec!["quadgain-actor", "--run-id", "r"];
        v.extend_from_slice(extra);
        Args::parse_from(v)
    }

    #[test]
    fn the_flags_are_claims_checked_against_the_runs_contract() {
        let dir = std::env::temp_dir().join(format!("qg-actor-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("config.toml");
        std::fs::write(
            &file,
            "[ppo]\ngamma = 0.95\nn_steps = 64\n[env]\nplant = \"real\"\ntask = \"mix\"\n",
        )
        .unwrap();
        let cfg = config(args(&["--env-config", file.to_str().unwrap()])).unwrap();
        let env = EnvConfig::from_toml_table("[env]\nplant = \"real\"\ntask = \"mix\"\n", "inline")
            .unwrap();
        assert_eq!(cfg.claims.env, Some(env));
        assert_eq!(cfg.claims.gamma, Some(0.95));
        let run = RunContract {
            env,
            gamma: 0.95,
            ..RunContract::default()
        };
        assert_eq!(cfg.claims.check(&run), Ok(()));
        let other = RunContract { gamma: 0.99, ..run };
        assert_eq!(cfg.claims.check(&other).unwrap_err().setting, "ppo.gamma");
        std::fs::write(
            &file,
            "[ppo]\naction_repeat = 5\nreward_scale = 0.5\n[env]\nplant = \"real\"\n",
        )
        .unwrap();
        let cfg = config(args(&["--env-config", file.to_str().unwrap()])).unwrap();
        assert_eq!(
            (
                cfg.claims.gamma,
                cfg.claims.action_repeat,
                cfg.claims.reward_scale
            ),
            (None, Some(5), Some(0.5))
        );
        std::fs::write(&file, "[env]\nplant = \"real\"\nrotor_max = 20.0\n").unwrap();
        let err = config(args(&["--env-config", file.to_str().unwrap()])).unwrap_err();
        assert!(err.contains("env.rotor_max = 20"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();

        // --plant checks the preset alone.
        let cfg = config(args(&["--plant", "real"])).unwrap();
        let d = cfg.claims.check(&RunContract::default()).unwrap_err();
        assert_eq!(d.to_string(), "env.plant is real here but ideal in the run");
        let real = RunContract {
            env: EnvConfig {
                plant: PlantPreset::Real,
                rotor_tau_s: Some(0.05),
                ..EnvConfig::default()
            },
            ..RunContract::default()
        };
        assert_eq!(cfg.claims.check(&real), Ok(()));
        let err = config(args(&["--plant", "moon"])).unwrap_err();
        assert!(
            err.contains("--plant") && err.contains("ideal, real"),
            "{err}"
        );
        // No flags: no claims, any contract is flown.
        let cfg = config(args(&[])).unwrap();
        assert_eq!(cfg.claims.check(&real), Ok(()));
    }
}
