//! The run configuration file (TOML): every hyperparameter and service setting, validated with
//! errors that name the key and its allowed range.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::config::PpoConfig;
use quadgain_protocol::contract::RunContract;
use quadgain_protocol::env_config::{EnvConfig, EnvConfigError};

/// How actors and learner take turns (SPEC 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Every sample of an update comes from the newest policy (the paper's semantics).
    Sync,
    /// Actors keep collecting during the update; samples one version old are used (as
    /// [`RunSection::lagged_samples`] says), older ones are dropped and counted.
    Async,
}

/// How the update treats samples one policy version old (async mode).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LaggedSamples {
    /// The decoupled PPO objective: the ratio starts from the current policy's log-prob and
    /// each sample's surrogate is weighted by `π_current/μ` (`crate::assemble`).
    #[default]
    Decoupled,
    /// As recorded: the ratio starts from the behaviour log-prob, weight 1 (before 2026-12-22).
    AsRecorded,
}

impl Mode {
    /// The wire code of `quadgain_protocol::message::mode`.
    pub fn code(self) -> u32 {
        match self {
            Mode::Sync => quadgain_protocol::message::mode::SYNC,
            Mode::Async => quadgain_protocol::message::mode::ASYNC,
        }
    }
}

impl std::str::FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "sync" => Ok(Mode::Sync),
            "async" => Ok(Mode::Async),
            other => Err(format!("mode {other:?} is invalid: allowed sync, async")),
        }
    }
}

/// Service settings of a run (`[run]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunSection {
    /// Collection mode. Default `sync`.
    pub mode: Mode,
    /// Actor processes `run-local.sh` starts. Default 3 (0: the learner waits for actors).
    pub actors: usize,
    /// Environments per actor. Default 1.
    pub envs_per_actor: usize,
    /// Write a numbered checkpoint every this many updates (the latest one is always written).
    /// Default 4.
    pub checkpoint_every: u64,
    /// Seconds without a live actor after which a waiting learner logs that it is idle.
    /// Default 10.
    pub idle_log_s: u64,
    /// Seconds an update waits, with the roster unchanged, for actors to make up `ppo.n_envs`
    /// environments before it goes on with fewer. Default 5.
    pub join_grace_s: f64,
    /// Cores the PPO update uses, 0..=2: 0 = automatic (2, or 1 on a one-core machine; in
    /// async mode too, since the actors' collection is a few percent of an update). Results do
    /// not depend on it. Default 0.
    pub learner_threads: usize,
    /// Seconds a member may owe its next fragment before the learner drops it as stalled
    /// (stopped or hung: alive, but not delivering); it joins again when it resumes. The
    /// learner checks every 0.5 s. Default 2.
    pub stall_timeout_s: f64,
    /// **Benchmark only.** The learner receives and validates every fragment as usual but
    /// skips values, GAE, the PPO update and checkpoints: it only advances the policy
    /// version and broadcasts the unchanged weights, so the run measures the actors'
    /// collection rate through the real processes and IPC (`deploy/bench.sh`). The run
    /// trains nothing. Default `false`.
    pub bench_collect_only: bool,
    /// How samples one policy version old enter the update (async mode): `"decoupled"` (the
    /// decoupled PPO objective) or `"as_recorded"`. Default `"decoupled"`.
    pub lagged_samples: LaggedSamples,
}

impl Default for RunSection {
    fn default() -> Self {
        Self {
            mode: Mode::Sync,
            actors: 3,
            envs_per_actor: 1,
            checkpoint_every: 4,
            idle_log_s: 10,
            join_grace_s: 5.0,
            learner_threads: 0,
            stall_timeout_s: 2.0,
            bench_collect_only: false,
            lagged_samples: LaggedSamples::Decoupled,
        }
    }
}

/// The whole run configuration: `[run]`, `[ppo]` and `[env]` tables.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// Service settings.
    pub run: RunSection,
    /// PPO hyperparameters.
    pub ppo: PpoConfig,
    /// The plant the actors fly (SPEC 5.2 presets and options). Default: `ideal` (SPEC 1.1).
    pub env: EnvConfig,
}

/// A configuration that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum RunConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {cause}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error (in the message, so not a `source`: a chain printed with `{:#}` would
        /// say it twice).
        cause: std::io::Error,
    },
    /// Not TOML, an unknown key or a value of the wrong type (the message names the key).
    #[error("config {path}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// What toml said, with the key and position.
        message: String,
    },
    /// A value outside its allowed range.
    #[error("config {path}: {key} = {value} is out of range; allowed: {allowed}")]
    Range {
        /// The file (or "command line").
        path: String,
        /// Dotted key, e.g. `ppo.n_steps`.
        key: String,
        /// The value given.
        value: String,
        /// The allowed range.
        allowed: String,
    },
}

impl RunConfig {
    /// Cores for the PPO update after resolving `run.learner_threads = 0` (automatic) and
    /// capping at the cores this machine has.
    pub fn update_threads(&self) -> usize {
        let wanted = match self.run.learner_threads {
            0 => 2,
            n => n,
        };
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        wanted.min(cores).max(1)
    }

    /// Parse TOML text; `origin` names the source in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, RunConfigError> {
        // serde_path_to_error names the key a type or value error is about ("run.mode"); toml's
        // own message gives only its position for those.
        let cfg: RunConfig = serde_path_to_error::deserialize(toml::Deserializer::new(text))
            .map_err(|e| {
                let key = e.path().to_string();
                let e = e.into_inner();
                let line = e
                    .span()
                    .map(|s| {
                        let line = text[..s.start].matches('\n').count() + 1;
                        format!(" (line {line})")
                    })
                    .unwrap_or_default();
                let key = if key == "." {
                    String::new()
                } else {
                    format!("{key}: ")
                };
                RunConfigError::Parse {
                    path: origin.to_owned(),
                    message: format!("{key}{}{line}", e.message()),
                }
            })?;
        cfg.validate(origin)?;
        Ok(cfg)
    }

    /// Read and validate a TOML file.
    pub fn load(path: &Path) -> Result<Self, RunConfigError> {
        let text = std::fs::read_to_string(path).map_err(|cause| RunConfigError::Read {
            path: path.display().to_string(),
            cause,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// The origin [`Self::validate`] names for a configuration merged from the file `file`
    /// (validated on its own when loaded) and a binary's flags: "FILE with the command line",
    /// or "command line" without a file.
    pub fn flags_origin(file: Option<&Path>) -> String {
        match file {
            Some(p) => format!("{} with the command line", p.display()),
            None => "command line".to_owned(),
        }
    }

    /// Check every value; the error names the first bad key and its allowed range.
    pub fn validate(&self, origin: &str) -> Result<(), RunConfigError> {
        let range = |key: &str, value: String, allowed: &str| RunConfigError::Range {
            path: origin.to_owned(),
            key: key.to_owned(),
            value,
            allowed: allowed.to_owned(),
        };
        let r = &self.run;
        // Across hosts: every actor of the run, local or remote (one host starts at most
        // transport::MAX_ACTORS of them).
        if r.actors > quadgain_protocol::message::MAX_ACTOR_ID as usize {
            return Err(range("run.actors", r.actors.to_string(), "0..=1024"));
        }
        if !(1..=quadgain_protocol::message::MAX_ENVS_PER_ACTOR).contains(&r.envs_per_actor) {
            return Err(range(
                "run.envs_per_actor",
                r.envs_per_actor.to_string(),
                "1..=32",
            ));
        }
        if !(1..=1_000_000).contains(&r.checkpoint_every) {
            return Err(range(
                "run.checkpoint_every",
                r.checkpoint_every.to_string(),
                "1..=1000000",
            ));
        }
        if !(1..=86_400).contains(&r.idle_log_s) {
            return Err(range(
                "run.idle_log_s",
                r.idle_log_s.to_string(),
                "1..=86400",
            ));
        }
        if !(r.join_grace_s.is_finite() && (0.0..=3600.0).contains(&r.join_grace_s)) {
            return Err(range(
                "run.join_grace_s",
                r.join_grace_s.to_string(),
                "0..=3600",
            ));
        }
        if !(r.stall_timeout_s.is_finite() && (0.1..=3600.0).contains(&r.stall_timeout_s)) {
            return Err(range(
                "run.stall_timeout_s",
                r.stall_timeout_s.to_string(),
                "0.1..=3600",
            ));
        }
        if r.learner_threads > 2 {
            return Err(range(
                "run.learner_threads",
                r.learner_threads.to_string(),
                "0..=2 (0 = automatic)",
            ));
        }
        if !(1..=quadgain_protocol::message::MAX_STEPS_PER_FRAGMENT).contains(&self.ppo.n_steps) {
            return Err(range(
                "ppo.n_steps",
                self.ppo.n_steps.to_string(),
                "1..=8192 (steps per env in one fragment)",
            ));
        }
        if self.ppo.seed > i64::MAX as u64 {
            return Err(range(
                "ppo.seed",
                self.ppo.seed.to_string(),
                "0..=9223372036854775807 (TOML's integer range: the run's config.toml must hold it)",
            ));
        }
        self.ppo.validate().map_err(|e| RunConfigError::Range {
            path: origin.to_owned(),
            key: format!("ppo.{}", e.field),
            value: e.value,
            allowed: e.allowed.to_owned(),
        })?;
        let env_err = |e| match e {
            EnvConfigError::Range {
                key,
                value,
                allowed,
            } => range(key, value.to_string(), allowed),
            EnvConfigError::Invalid {
                key,
                value,
                allowed,
            } => range(key, value, allowed),
            other => range("env.plant", other.to_string(), "ideal, real"),
        };
        self.env.validate().map_err(env_err)
    }

    /// The run's contract: the `[env]` table and the PPO settings every actor applies, as the
    /// control message carries them to the actors.
    pub fn contract(&self) -> RunContract {
        RunContract {
            env: self.env,
            gamma: self.ppo.gamma,
            action_repeat: self.ppo.action_repeat,
            reward_scale: self.ppo.reward_scale,
        }
    }

    /// The configuration as TOML, as written into the run directory.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self)
            .expect("a RunConfig of plain numbers and enums always serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadgain_protocol::env_config::PlantPreset;

    #[test]
    fn the_paper_config_is_the_default() {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/paper.toml"))
                .expect("deploy/paper.toml exists");
        let cfg = RunConfig::from_toml(&text, "paper.toml").unwrap();
        assert_eq!(cfg, RunConfig::default());
    }

    #[test]
    fn round_trips_through_toml() {
        let mut cfg = RunConfig::default();
        cfg.run.mode = Mode::Async;
        cfg.ppo.n_steps = 512;
        let back = RunConfig::from_toml(&cfg.to_toml(), "x").unwrap();
        assert_eq!(back, cfg);
    }

    #[test]
    fn unknown_keys_are_named() {
        let err = RunConfig::from_toml("[ppo]\nlearnin_rate = 0.1\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("learnin_rate") && err.contains("f.toml"),
            "{err}"
        );
        let err = RunConfig::from_toml("[rn]\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("rn"), "{err}");
    }

    #[test]
    fn out_of_range_values_name_key_and_range() {
        let err = RunConfig::from_toml("[run]\nenvs_per_actor = 0\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("run.envs_per_actor = 0") && err.contains("1..=32"),
            "{err}"
        );
        let err = RunConfig::from_toml("[ppo]\nn_steps = 100000\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("ppo.n_steps") && err.contains("8192"), "{err}");
        let err = RunConfig::from_toml("[ppo]\nn_steps = 0\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("ppo.n_steps = 0") && err.contains("1..=8192"),
            "{err}"
        );
        // A seed config.toml cannot hold is refused, not a panic when the run writes it.
        let mut c = RunConfig::default();
        c.ppo.seed = u64::MAX;
        let err = c.validate("command line").unwrap_err().to_string();
        assert!(
            err.contains("ppo.seed = 18446744073709551615")
                && err.contains("0..=9223372036854775807"),
            "{err}"
        );
        c.ppo.seed = i64::MAX as u64;
        assert!(c.validate("command line").is_ok());
        assert!(RunConfig::from_toml(&c.to_toml(), "f.toml").is_ok());
        let err = RunConfig::from_toml("[run]\nmode = \"fast\"\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("fast"), "{err}");
        assert!(err.contains("run.mode: "), "{err}");
        let err = RunConfig::from_toml("[ppo]\nn_steps = \"many\"\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("ppo.n_steps: ") && err.contains("(line 2)"),
            "{err}"
        );
        let err = RunConfig::from_toml("[ppo]\nlr_schedule = \"cosine\"\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("ppo.lr_schedule") && err.contains("linear"),
            "{err}"
        );
        let err = RunConfig::from_toml(
            "[ppo]\nwarm_start_gains = [1.25, -0.3, 7.5, 13.0, 1.75, 99.0]\n",
            "f.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("ppo.warm_start_gains") && err.contains("KpVy 5..=15"),
            "{err}"
        );
        let cfg = RunConfig::from_toml(
            "[ppo]\nlr_schedule = \"linear\"\nwarm_start_gains = [2.0, -0.5, 10.0, 10.0, 3.0, 15.0]\n",
            "f.toml",
        )
        .unwrap();
        assert_eq!(RunConfig::from_toml(&cfg.to_toml(), "x").unwrap(), cfg);
        let err = RunConfig::from_toml("[ppo]\nlearning_rate = -1.0\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("ppo.learning_rate"), "{err}");
    }

    #[test]
    fn the_contract_carries_the_env_table_and_the_actor_side_ppo_keys() {
        let cfg = RunConfig::from_toml(
            "[ppo]\ngamma = 0.95\naction_repeat = 5\nreward_scale = 0.5\n[env]\nplant = \"real\"\n",
            "f.toml",
        )
        .unwrap();
        let c = cfg.contract();
        assert_eq!(c.env, EnvConfig::preset(PlantPreset::Real));
        assert_eq!((c.gamma, c.action_repeat, c.reward_scale), (0.95, 5, 0.5));
        assert_eq!(c.validate(), Ok(()));
        assert_eq!(RunConfig::default().contract(), RunContract::default());
    }

    #[test]
    fn the_env_table_selects_the_plant() {
        let cfg = RunConfig::from_toml("[env]\nplant = \"real\"\n", "f.toml").unwrap();
        assert_eq!(cfg.env, EnvConfig::preset(PlantPreset::Real));
        assert_eq!(RunConfig::default().env, EnvConfig::default());
        let back = RunConfig::from_toml(&cfg.to_toml(), "x").unwrap();
        assert_eq!(back, cfg);
        let err = RunConfig::from_toml("[env]\nplant = \"moon\"\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("moon") && err.contains("real"), "{err}");
        let err = RunConfig::from_toml("[env]\nrotor_max = 0.3\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("env.rotor_max = 0.3") && err.contains("0.5 < rotor_max"),
            "{err}"
        );
        let err = RunConfig::from_toml("[env]\nreward = \"baseline_normalised\"\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("env.reward") && err.contains("mix"), "{err}");
        let cfg = RunConfig::from_toml(
            "[env]\ntask = \"mix\"\nreward = \"baseline_normalised\"\n",
            "f.toml",
        )
        .unwrap();
        assert_eq!(
            RunConfig::from_toml(&cfg.to_toml(), "x").unwrap(),
            cfg,
            "task and reward round-trip"
        );
        let err = RunConfig::from_toml("[env]\nrotor_lag = 0.04\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("rotor_lag"), "{err}");
    }
}
