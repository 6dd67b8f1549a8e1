//! A launch as asked for on `quadgain-run`'s command line, resolved into a checked
//! [`LaunchConfig`]: the configuration file or the resumed run's, the overrides, the run id.

use std::path::PathBuf;

use quadgain_learner::run_config::{Mode, RunConfig, RunConfigError};
use quadgain_protocol::run_dir::RunDir;
use quadgain_protocol::transport::{RunDomain, TransportError};

use crate::launch::{ActorNice, LaunchConfig};
use crate::run_id::run_id_for_dir;

/// What `quadgain-run` was asked to launch; `None` takes the configuration's value or the
/// default.
#[derive(Debug, Clone, Default)]
pub struct RunRequest {
    /// Actor processes (0: the learner waits for actors started by hand).
    pub actors: Option<usize>,
    /// Environments per actor.
    pub envs_per_actor: Option<usize>,
    /// Sync or async.
    pub mode: Option<Mode>,
    /// Total environment steps.
    pub steps: Option<u64>,
    /// Seed of the run.
    pub seed: Option<u64>,
    /// Run directory [default: `runs/<UTC timestamp>`].
    pub run_dir: Option<PathBuf>,
    /// Run id [default: derived from the run directory].
    pub run_id: Option<String>,
    /// Continue the run in this directory with its saved configuration (excludes `run_dir`
    /// and `config`).
    pub resume: Option<PathBuf>,
    /// TOML configuration [default: the paper's]; the fields above override it.
    pub config: Option<PathBuf>,
    /// Evaluate after training.
    pub evaluate: bool,
    /// Restart crashed actors while training goes on.
    pub restart_actors: bool,
    /// Start the live evaluator beside the run.
    pub live_eval: bool,
    /// Niceness of the actors [default: [`ActorNice::default_for`] the mode].
    pub actor_nice: Option<ActorNice>,
    /// Directory of the quadgain binaries [default: the running binary's directory].
    pub bin_dir: Option<PathBuf>,
}

/// Why a request cannot be launched.
#[derive(Debug, thiserror::Error)]
pub enum RunRequestError {
    /// The configuration cannot be read or is out of range after the overrides.
    #[error(transparent)]
    Config(#[from] RunConfigError),
    /// A new run would overwrite an existing one.
    #[error(
        "{} already holds a run; use --resume {} to continue it or pick another --run-dir",
        .0.display(),
        .0.display()
    )]
    RunExists(PathBuf),
    /// The run id cannot name the run's shared-memory resources.
    #[error(transparent)]
    RunId(#[from] TransportError),
    /// The running binary's path is unknown.
    #[error(transparent)]
    CurrentExe(std::io::Error),
    /// The running binary has no directory.
    #[error("cannot locate the quadgain binaries")]
    NoBinDir,
}

/// UTC time as `YYYYmmddTHHMMSSZ`, for default run directory names.
fn timestamp() -> String {
    humantime::format_rfc3339_seconds(std::time::SystemTime::now())
        .to_string()
        .replace(['-', ':'], "")
}

impl RunRequest {
    /// The launch this asks for: the resumed run's or the given configuration with the
    /// overrides applied and `ppo.n_envs` set to what the actors step together, checked, in a
    /// run directory that holds no other run.
    pub fn resolve(self) -> Result<LaunchConfig, RunRequestError> {
        let (run_dir, mut config, resume) = match &self.resume {
            Some(dir) => {
                let cfg = RunConfig::load(&dir.join("config.toml"))?;
                (dir.clone(), cfg, true)
            }
            None => {
                let cfg = match &self.config {
                    Some(p) => RunConfig::load(p)?,
                    None => RunConfig::default(),
                };
                let dir = self
                    .run_dir
                    .clone()
                    .unwrap_or_else(|| PathBuf::from("runs").join(timestamp()));
                (dir, cfg, false)
            }
        };
        if let Some(a) = self.actors {
            config.run.actors = a;
        }
        if let Some(k) = self.envs_per_actor {
            config.run.envs_per_actor = k;
        }
        if let Some(m) = self.mode {
            config.run.mode = m;
        }
        if let Some(s) = self.steps {
            config.ppo.total_timesteps = s;
        }
        if let Some(s) = self.seed {
            config.ppo.seed = s;
        }
        if config.run.actors > 0 {
            // An update trains on what the launched actors step together (the paper: 3 × 1).
            config.ppo.n_envs = config.run.actors * config.run.envs_per_actor;
        }
        config.validate("command line")?;
        if !resume && RunDir::new(&run_dir).latest_checkpoint().exists() {
            return Err(RunRequestError::RunExists(run_dir));
        }
        let run_id = self.run_id.unwrap_or_else(|| run_id_for_dir(&run_dir));
        let mode = config.run.mode;
        RunDomain::new(&run_id)?;
        let bin_dir = match self.bin_dir {
            Some(d) => d,
            None => std::env::current_exe()
                .map_err(RunRequestError::CurrentExe)?
                .parent()
                .map(|p| p.to_path_buf())
                .ok_or(RunRequestError::NoBinDir)?,
        };
        Ok(LaunchConfig {
            run_dir,
            run_id,
            config,
            resume,
            bin_dir,
            evaluate: self.evaluate,
            restart_actors: self.restart_actors,
            live_eval: self.live_eval,
            actor_nice: self.actor_nice.unwrap_or(ActorNice::default_for(mode)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_apply_and_n_envs_follows_the_actors() {
        let dir = std::env::temp_dir().join(format!("quadgain-run-request-{}", std::process::id()));
        let cfg = RunRequest {
            actors: Some(2),
            envs_per_actor: Some(3),
            mode: Some(Mode::Async),
            seed: Some(7),
            run_dir: Some(dir.clone()),
            bin_dir: Some(PathBuf::from("/nowhere")),
            ..RunRequest::default()
        }
        .resolve()
        .unwrap();
        assert_eq!(cfg.config.ppo.n_envs, 6);
        assert_eq!(cfg.config.ppo.seed, 7);
        assert_eq!(cfg.actor_nice, ActorNice::default_for(Mode::Async));
        assert_eq!(cfg.run_id, run_id_for_dir(&dir));
        assert!(!cfg.resume && !cfg.evaluate);
    }

    #[test]
    fn a_bad_run_id_is_refused() {
        let e = RunRequest {
            run_dir: Some(PathBuf::from("/tmp/x")),
            run_id: Some("bad id".into()),
            ..RunRequest::default()
        }
        .resolve()
        .unwrap_err();
        assert!(matches!(e, RunRequestError::RunId(_)), "{e}");
    }
}
