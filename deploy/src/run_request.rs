//! A launch as asked for on `quadgain-run`'s command line, resolved into a checked
//! [`LaunchConfig`]: the configuration file or the resumed run's, the overrides, the run id,
//! and the run directory's lock.
//!
//! With `--resume`, the resumed run's `config.toml` is the configuration: a flag that would
//! change what the run is (`--seed`, `--steps`, `--mode`, `--envs-per-actor`, `--config`,
//! `--run-dir`, or `--actors` with another batch shape) is refused by name unless it gives the
//! saved value ([`resume_config`]); `--actors` that keeps `ppo.n_envs` is applied and recorded.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use quadgain_learner::run_config::{Mode, RunConfig, RunConfigError};
use quadgain_protocol::checkpoint::{Checkpoint, CheckpointError};
use quadgain_protocol::lock::{ExclusiveLock, LockError};
use quadgain_protocol::run_dir::RunDir;
use quadgain_protocol::transport::{RunDomain, TransportError};

use crate::bridge::{BridgeFlagError, BridgeFlags, BridgeListen, check_remote_actors};
use crate::launch::{ActorNice, LaunchConfig, ResumeRecord, SettingChange, recorded_run_id};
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
    /// Run id [default: derived from the run directory; a resume's, the id of the run's last
    /// launch in `launches.jsonl` (its domain holds what the run's killed processes left)].
    pub run_id: Option<String>,
    /// Continue the run in this directory with its saved configuration (`run_dir` and
    /// `config`, if given, must name the same directory and configuration).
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
    /// A learner-host bridge to start with the run (`--bridge-listen` and its TLS flags).
    pub bridge: BridgeFlags,
    /// Actors on other hosts that join through the bridge: the learner expects `actors +
    /// remote_actors` (`run.actors` of the run's configuration is that total); the remote ones
    /// take the ids after the local ones.
    pub remote_actors: Option<usize>,
}

/// Why a request cannot be launched.
#[derive(Debug, thiserror::Error)]
pub enum RunRequestError {
    /// `--resume` of a directory that holds no run.
    #[error("--resume {}: no run to resume there ({} does not exist)", .0.display(), .1.display())]
    NoRun(PathBuf, PathBuf),
    /// The configuration cannot be read or is out of range after the overrides.
    #[error(transparent)]
    Config(#[from] RunConfigError),
    /// A new run would overwrite an existing one (one that has started, checkpoint or not).
    #[error(
        "{} already holds a run ({} exists); use --resume {} to continue it or pick another \
         --run-dir",
        .0.display(),
        .1.display(),
        .0.display()
    )]
    RunExists(PathBuf, PathBuf),
    /// Another live run uses the directory; nothing in it was touched.
    #[error(
        "{} is in use by a live run{}; nothing in it was touched (wait for that run or stop \
         it, or pick another --run-dir)",
        .dir.display(),
        .holder.map_or_else(String::new, |p| format!(" (pid {p})"))
    )]
    InUse {
        /// The run directory.
        dir: PathBuf,
        /// A live holder's pid, as `run.lock` names it.
        holder: Option<u32>,
    },
    /// Another live run (in another directory) has the run id: a learner holds its lock.
    /// Nothing was written.
    #[error(
        "run id {run_id} is in use by a live run{}; nothing was written (give another --run-id)",
        .holder.map_or_else(String::new, |p| format!(" (learner pid {p})"))
    )]
    RunIdInUse {
        /// The run id.
        run_id: String,
        /// The live learner's pid, as its lock file names it.
        holder: Option<u32>,
    },
    /// The run directory's lock could not be taken.
    #[error(transparent)]
    Lock(LockError),
    /// The run directory could not be created.
    #[error("the run directory {} cannot be made: {source}", .path.display())]
    Io {
        /// The directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A flag given with `--resume` contradicts the resumed run.
    #[error(transparent)]
    Conflict(#[from] ResumeConflict),
    /// `--resume` of a run without a checkpoint.
    #[error("--resume {}: no checkpoint at {}", .0.display(), RunDir::new(.0).latest_checkpoint().display())]
    NothingToResume(PathBuf),
    /// `--resume` of a run whose `latest.ckpt` is gone although its other files record
    /// updates (`RunDir::updates_on_record`): started again, those would be lost.
    #[error(
        "--resume: {} is missing, but the run records {updates} update(s) (metrics.jsonl, \
         numbered checkpoints); nothing was changed. Put it back (a numbered checkpoint copied \
         to latest.ckpt resumes from its update) or start a new run elsewhere",
        .latest.display()
    )]
    CheckpointLost {
        /// The missing checkpoint.
        latest: PathBuf,
        /// Updates the run's other files record.
        updates: u64,
    },
    /// The resumed run's checkpoint cannot be read.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// `--resume` of a run that reached its total: not an error of the caller's, but nothing
    /// is launched and nothing changed (`quadgain-run` exits 0).
    #[error(
        "{} is already complete ({updates} updates, {env_steps} of {total} env steps); nothing \
         to resume, nothing changed",
        .dir.display()
    )]
    Complete {
        /// The run directory.
        dir: PathBuf,
        /// The run's own id (its last launch's, or the directory's), whose iceoryx2 domain holds
        /// only what the run's stopped processes left; `None` when `--run-id` named another.
        run_id: Option<String>,
        /// Updates of its latest checkpoint.
        updates: u64,
        /// Environment steps of its latest checkpoint.
        env_steps: u64,
        /// The run's `ppo.total_timesteps`.
        total: u64,
    },
    /// The run id cannot name the run's shared-memory resources.
    #[error(transparent)]
    RunId(#[from] TransportError),
    /// The running binary's path is unknown.
    #[error(transparent)]
    CurrentExe(std::io::Error),
    /// The running binary has no directory.
    #[error("cannot locate the quadgain binaries")]
    NoBinDir,
    /// A bridge flag (`--bridge-listen`, its TLS flags, `--remote-actors`) cannot be used.
    #[error(transparent)]
    Bridge(#[from] BridgeFlagError),
}

/// UTC time as `YYYYmmddTHHMMSSZ`, for default run directory names.
fn timestamp() -> String {
    humantime::format_rfc3339_seconds(std::time::SystemTime::now())
        .to_string()
        .replace(['-', ':'], "")
}

/// A flag given with `--resume` that would change what the resumed run is.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{flag} {value} conflicts with the resumed run's {key} = {saved}{why}")]
pub struct ResumeConflict {
    /// The flag, e.g. `--seed`.
    pub flag: &'static str,
    /// The value given.
    pub value: String,
    /// What it contradicts, e.g. `ppo.seed`.
    pub key: String,
    /// The resumed run's value.
    pub saved: String,
    /// Why, when it is not plain inequality.
    pub why: String,
}

fn conflict(
    flag: &'static str,
    value: impl ToString,
    key: &str,
    saved: impl ToString,
) -> ResumeConflict {
    ResumeConflict {
        flag,
        value: value.to_string(),
        key: key.to_owned(),
        saved: saved.to_string(),
        why: String::new(),
    }
}

fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Sync => "sync",
        Mode::Async => "async",
    }
}

/// Every leaf of a TOML table as `dotted.key → value`.
fn flatten(v: &toml::Value, prefix: &str, out: &mut BTreeMap<String, String>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(v, &key, out);
            }
        }
        leaf => {
            out.insert(prefix.to_owned(), leaf.to_string());
        }
    }
}

/// The first key (in dotted order) whose value differs between two configurations, with the
/// values in `a` and `b`.
fn first_difference(a: &RunConfig, b: &RunConfig) -> Option<(String, String, String)> {
    let flat = |c: &RunConfig| {
        let mut out = BTreeMap::new();
        if let Ok(v) = toml::Value::try_from(c) {
            flatten(&v, "", &mut out);
        }
        out
    };
    let (fa, fb) = (flat(a), flat(b));
    let none = || "(none)".to_owned();
    fa.keys()
        .chain(fb.keys())
        .find(|k| fa.get(*k) != fb.get(*k))
        .map(|k| {
            (
                k.clone(),
                fa.get(k).cloned().unwrap_or_else(none),
                fb.get(k).cloned().unwrap_or_else(none),
            )
        })
}

/// The configuration a resume runs with: the saved one, with the flags that may change on a
/// resume applied (`--actors`, when `actors × run.envs_per_actor` is still `ppo.n_envs`, or 0:
/// actors started by hand) and the changes listed; a flag that would change the run itself
/// (seed, total, mode, batch shape, another configuration file or directory) is refused by
/// name unless it gives the saved value. `given` is the `--config` file's configuration, if
/// one was given.
pub fn resume_config(
    req: &RunRequest,
    resume_dir: &Path,
    saved: &RunConfig,
    given: Option<&RunConfig>,
) -> Result<(RunConfig, Vec<SettingChange>), ResumeConflict> {
    if let Some(d) = &req.run_dir {
        let same = match (d.canonicalize(), resume_dir.canonicalize()) {
            (Ok(a), Ok(b)) => a == b,
            _ => d == resume_dir,
        };
        if !same {
            return Err(conflict(
                "--run-dir",
                d.display(),
                "directory",
                resume_dir.display(),
            ));
        }
    }
    if let (Some(given), Some(path)) = (given, &req.config)
        && let Some((key, there, here)) = first_difference(saved, given)
    {
        return Err(ResumeConflict {
            why: format!(" ({} says {key} = {here})", path.display()),
            ..conflict("--config", path.display(), &key, there)
        });
    }
    let c = saved;
    if let Some(s) = req.seed.filter(|&s| s != c.ppo.seed) {
        return Err(conflict("--seed", s, "ppo.seed", c.ppo.seed));
    }
    if let Some(s) = req.steps.filter(|&s| s != c.ppo.total_timesteps) {
        return Err(conflict(
            "--steps",
            s,
            "ppo.total_timesteps",
            c.ppo.total_timesteps,
        ));
    }
    if let Some(m) = req.mode.filter(|&m| m != c.run.mode) {
        return Err(conflict(
            "--mode",
            mode_name(m),
            "run.mode",
            mode_name(c.run.mode),
        ));
    }
    if let Some(k) = req.envs_per_actor.filter(|&k| k != c.run.envs_per_actor) {
        return Err(conflict(
            "--envs-per-actor",
            k,
            "run.envs_per_actor",
            c.run.envs_per_actor,
        ));
    }
    let mut config = c.clone();
    let mut changes = Vec::new();
    if let Some(a) = req.actors.filter(|&a| a != c.run.actors) {
        let envs = a.saturating_mul(c.run.envs_per_actor);
        if a != 0 && envs != c.ppo.n_envs {
            return Err(ResumeConflict {
                why: format!(
                    " ({a} actor(s) × {} env(s) would step {envs} environments; an update of \
                     the resumed run trains on {})",
                    c.run.envs_per_actor, c.ppo.n_envs
                ),
                ..conflict("--actors", a, "ppo.n_envs", c.ppo.n_envs)
            });
        }
        changes.push(SettingChange {
            key: "run.actors".to_owned(),
            from: c.run.actors.to_string(),
            to: a.to_string(),
        });
        config.run.actors = a;
    }
    Ok((config, changes))
}

impl RunRequest {
    /// The launch this asks for: the resumed run's configuration (conflicting flags refused,
    /// [`resume_config`]) or the given one with the overrides applied and `ppo.n_envs` set to
    /// what the actors step together, checked; then the run directory locked (`run.lock`,
    /// before anything in it is written) and found to hold no other run — or, resumed, a run
    /// that is not complete. Nothing is written before the lock is held, and nothing but the
    /// lock's pid after, so a refused request leaves the directory as it was.
    ///
    /// With `remote_actors` M (and a bridge), `run.actors` becomes local + M and `ppo.n_envs`
    /// follows it; on a resume the local count must be given (`--actors`): the saved
    /// `run.actors` is the total.
    pub fn resolve(mut self) -> Result<LaunchConfig, RunRequestError> {
        let bridge = BridgeListen::from_flags(&self.bridge)?;
        if self.remote_actors.is_some() && self.resume.is_some() && self.actors.is_none() {
            return Err(BridgeFlagError {
                flag: "--remote-actors",
                why: "with --resume, give --actors too (the actors started on this host): the \
                      resumed run's run.actors counts local and remote ones together"
                    .to_owned(),
            }
            .into());
        }
        // Checked against the local count before it is known for a new run without --actors
        // (the configuration's), again below.
        check_remote_actors(
            self.remote_actors,
            self.actors.unwrap_or(0),
            bridge.as_ref(),
        )?;
        let remote = self.remote_actors.unwrap_or(0);
        let local_given = self.actors;
        if self.resume.is_some() {
            // resume_config sees the learner's total.
            self.actors = local_given.map(|a| a + remote);
        }
        let (run_dir, config, changes) = match &self.resume {
            Some(dir) => {
                let saved_path = RunDir::new(dir).config();
                if !saved_path.exists() {
                    return Err(RunRequestError::NoRun(dir.clone(), saved_path));
                }
                let saved = RunConfig::load(&saved_path)?;
                let given = match &self.config {
                    Some(p) => Some(RunConfig::load(p)?),
                    None => None,
                };
                let (cfg, changes) = resume_config(&self, dir, &saved, given.as_ref())?;
                (dir.clone(), cfg, Some(changes))
            }
            None => {
                let mut config = match &self.config {
                    Some(p) => RunConfig::load(p)?,
                    None => RunConfig::default(),
                };
                let dir = self
                    .run_dir
                    .clone()
                    .unwrap_or_else(|| PathBuf::from("runs").join(timestamp()));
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
                check_remote_actors(self.remote_actors, config.run.actors, bridge.as_ref())?;
                config.run.actors += remote;
                if config.run.actors > 0 {
                    // An update trains on what the launched actors step together (the paper:
                    // 3 × 1).
                    config.ppo.n_envs = config.run.actors * config.run.envs_per_actor;
                }
                (dir, config, None)
            }
        };
        let local_actors = match (&self.resume, local_given) {
            (Some(_), Some(a)) => a,
            (Some(_), None) => config.run.actors,
            (None, _) => config.run.actors - remote,
        };
        // The merged configuration: the file's values (validated on load) with the flags'.
        let origin = RunConfig::flags_origin(self.config.as_deref());
        config.validate(&origin)?;
        // A run has up to 1024 actors across hosts; one host starts at most MAX_ACTORS.
        if local_actors > quadgain_protocol::transport::MAX_ACTORS {
            return Err(RunConfigError::Range {
                path: origin,
                key: "run.actors".to_owned(),
                value: local_actors.to_string(),
                allowed: format!(
                    "0..={} actors started on this host (more join from other hosts: \
                     --bridge-listen, --remote-actors)",
                    quadgain_protocol::transport::MAX_ACTORS
                ),
            }
            .into());
        }
        // A resume runs in its run's domain unless told otherwise, so it finds (and removes)
        // what the run's killed processes left there.
        let own_run_id = self
            .resume
            .as_deref()
            .and_then(recorded_run_id)
            .unwrap_or_else(|| run_id_for_dir(&run_dir));
        let run_id = self.run_id.unwrap_or_else(|| own_run_id.clone());
        let mode = config.run.mode;
        let domain = RunDomain::new(&run_id)?;
        let bin_dir = match self.bin_dir {
            Some(d) => d,
            None => std::env::current_exe()
                .map_err(RunRequestError::CurrentExe)?
                .parent()
                .map(|p| p.to_path_buf())
                .ok_or(RunRequestError::NoBinDir)?,
        };
        let own = (run_id == own_run_id).then_some(own_run_id.as_str());
        let (mut lock, resume_record) = lock_and_check(&run_dir, own, &config, changes)?;
        // A live learner of this id (another directory's run) would refuse ours only after
        // this directory got its config.toml; ask its lock now.
        if let Some(holder) = domain.live_learner() {
            return Err(RunRequestError::RunIdInUse { run_id, holder });
        }
        lock.record_holder().map_err(RunRequestError::Lock)?;
        Ok(LaunchConfig {
            run_dir,
            run_id,
            config,
            resume: resume_record.is_some(),
            bin_dir,
            evaluate: self.evaluate,
            restart_actors: self.restart_actors,
            live_eval: self.live_eval,
            actor_nice: self.actor_nice.unwrap_or(ActorNice::default_for(mode)),
            run_lock: Some(Arc::new(lock)),
            resume_record,
            local_actors,
            bridge,
        })
    }
}

/// The run directory's lock (created with the directory if missing; its content untouched),
/// and under it the check that the directory may take this launch: no run at all for a new
/// one (`changes` is `None`), an incomplete run with a checkpoint for a resume.
fn lock_and_check(
    run_dir: &Path,
    own_run_id: Option<&str>,
    config: &RunConfig,
    changes: Option<Vec<SettingChange>>,
) -> Result<(ExclusiveLock, Option<ResumeRecord>), RunRequestError> {
    let layout = RunDir::new(run_dir);
    std::fs::create_dir_all(run_dir).map_err(|source| RunRequestError::Io {
        path: run_dir.to_path_buf(),
        source,
    })?;
    let lock = ExclusiveLock::try_lock(&layout.run_lock()).map_err(|e| match e {
        LockError::Held { holder, .. } => RunRequestError::InUse {
            dir: run_dir.to_path_buf(),
            holder,
        },
        e => RunRequestError::Lock(e),
    })?;
    let Some(changed) = changes else {
        if let Some(found) = layout.existing_run_file() {
            return Err(RunRequestError::RunExists(run_dir.to_path_buf(), found));
        }
        return Ok((lock, None));
    };
    let latest = layout.latest_checkpoint();
    if let Some(updates) = layout.lost_checkpoint() {
        return Err(RunRequestError::CheckpointLost { latest, updates });
    }
    if !latest.exists() {
        // Stopped before its first checkpoint: the learner starts it again from update 0
        // with its saved configuration (config.toml was read above).
        return Ok((
            lock,
            Some(ResumeRecord {
                update: 0,
                env_steps: 0,
                changed,
            }),
        ));
    }
    let header = Checkpoint::load(&latest)?.header;
    if header.env_steps >= config.ppo.total_timesteps {
        return Err(RunRequestError::Complete {
            dir: run_dir.to_path_buf(),
            run_id: own_run_id.map(str::to_owned),
            updates: header.update_index,
            env_steps: header.env_steps,
            total: config.ppo.total_timesteps,
        });
    }
    Ok((
        lock,
        Some(ResumeRecord {
            update: header.update_index,
            env_steps: header.env_steps,
            changed,
        }),
    ))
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
        // The directory is locked for the launch: a second request for it is refused, naming
        // this process, and finds nothing written.
        let e = RunRequest {
            run_dir: Some(dir.clone()),
            bin_dir: Some(PathBuf::from("/nowhere")),
            ..RunRequest::default()
        }
        .resolve()
        .unwrap_err();
        assert!(
            matches!(e, RunRequestError::InUse { holder: Some(p), .. } if p == std::process::id()),
            "{e}"
        );
        drop(cfg);
        std::fs::write(RunDir::new(&dir).metrics(), "").unwrap();
        let e = RunRequest {
            run_dir: Some(dir.clone()),
            bin_dir: Some(PathBuf::from("/nowhere")),
            ..RunRequest::default()
        }
        .resolve()
        .unwrap_err();
        assert!(matches!(e, RunRequestError::RunExists(..)), "{e}");
        assert!(e.to_string().contains("already holds a run"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn saved() -> RunConfig {
        let mut c = RunConfig::default();
        c.run.actors = 3;
        c.run.envs_per_actor = 1;
        c.ppo.n_envs = 3;
        c.ppo.seed = 0;
        c
    }

    fn resumed(req: RunRequest) -> Result<(RunConfig, Vec<SettingChange>), ResumeConflict> {
        resume_config(&req, Path::new("/runs/a"), &saved(), None)
    }

    #[test]
    fn resume_flags_that_change_the_run_are_refused_by_name_equal_ones_pass() {
        let e = resumed(RunRequest {
            seed: Some(5),
            ..RunRequest::default()
        })
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "--seed 5 conflicts with the resumed run's ppo.seed = 0"
        );
        let e = resumed(RunRequest {
            mode: Some(Mode::Async),
            ..RunRequest::default()
        })
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "--mode async conflicts with the resumed run's run.mode = sync"
        );
        let e = resumed(RunRequest {
            steps: Some(1),
            ..RunRequest::default()
        })
        .unwrap_err();
        assert!(e.to_string().starts_with("--steps 1 conflicts"), "{e}");
        let e = resumed(RunRequest {
            envs_per_actor: Some(2),
            ..RunRequest::default()
        })
        .unwrap_err();
        assert!(e.to_string().contains("run.envs_per_actor = 1"), "{e}");
        let e = resumed(RunRequest {
            actors: Some(1),
            ..RunRequest::default()
        })
        .unwrap_err();
        assert!(
            e.to_string()
                .starts_with("--actors 1 conflicts with the resumed run's ppo.n_envs = 3"),
            "{e}"
        );
        let e = resumed(RunRequest {
            run_dir: Some(PathBuf::from("/runs/b")),
            ..RunRequest::default()
        })
        .unwrap_err();
        assert_eq!(e.flag, "--run-dir");
        let mut other = saved();
        other.ppo.learning_rate *= 2.0;
        let e = resume_config(
            &RunRequest {
                config: Some(PathBuf::from("o.toml")),
                ..RunRequest::default()
            },
            Path::new("/runs/a"),
            &saved(),
            Some(&other),
        )
        .unwrap_err();
        assert_eq!((e.flag, e.key.as_str()), ("--config", "ppo.learning_rate"));
        // Equal values are no conflict, and change nothing.
        let s = saved();
        let (cfg, changes) = resume_config(
            &RunRequest {
                seed: Some(0),
                steps: Some(s.ppo.total_timesteps),
                mode: Some(Mode::Sync),
                envs_per_actor: Some(1),
                actors: Some(3),
                run_dir: Some(PathBuf::from("/runs/a")),
                config: Some(PathBuf::from("same.toml")),
                ..RunRequest::default()
            },
            Path::new("/runs/a"),
            &s,
            Some(&s),
        )
        .unwrap();
        assert_eq!(cfg, s);
        assert!(changes.is_empty());
    }

    #[test]
    fn resume_applies_and_lists_an_actor_count_that_keeps_the_batch_shape() {
        let (cfg, changes) = resumed(RunRequest {
            actors: Some(0),
            ..RunRequest::default()
        })
        .unwrap();
        assert_eq!((cfg.run.actors, cfg.ppo.n_envs), (0, 3));
        assert_eq!(
            changes,
            vec![SettingChange {
                key: "run.actors".into(),
                from: "3".into(),
                to: "0".into()
            }]
        );
        let mut by_hand = saved();
        by_hand.run.actors = 0;
        let (cfg, changes) = resume_config(
            &RunRequest {
                actors: Some(3),
                ..RunRequest::default()
            },
            Path::new("/runs/a"),
            &by_hand,
            None,
        )
        .unwrap();
        assert_eq!((cfg.run.actors, cfg.ppo.n_envs, changes.len()), (3, 3, 1));
    }

    #[test]
    fn remote_actors_join_the_learners_total_and_need_a_bridge() {
        let dir = std::env::temp_dir().join(format!("quadgain-run-remote-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let plain = BridgeFlags {
            listen: Some("tcp/0.0.0.0:7447".into()),
            insecure_plain_tcp: true,
            ..BridgeFlags::default()
        };
        let cfg = RunRequest {
            actors: Some(1),
            remote_actors: Some(2),
            bridge: plain.clone(),
            run_dir: Some(dir.clone()),
            bin_dir: Some(PathBuf::from("/nowhere")),
            ..RunRequest::default()
        }
        .resolve()
        .expect("a valid bridged request");
        assert_eq!((cfg.local_actors, cfg.config.run.actors), (1, 3));
        assert_eq!(cfg.config.ppo.n_envs, 3);
        assert!(cfg.bridge.is_some());
        drop(cfg);
        let _ = std::fs::remove_dir_all(&dir);
        let e = RunRequest {
            remote_actors: Some(2),
            run_dir: Some(dir.clone()),
            bin_dir: Some(PathBuf::from("/nowhere")),
            ..RunRequest::default()
        }
        .resolve()
        .unwrap_err();
        assert!(e.to_string().starts_with("--remote-actors"), "{e}");
        let e = RunRequest {
            actors: Some(3),
            remote_actors: Some(1022),
            bridge: plain,
            run_dir: Some(dir.clone()),
            bin_dir: Some(PathBuf::from("/nowhere")),
            ..RunRequest::default()
        }
        .resolve()
        .unwrap_err();
        assert!(e.to_string().contains("0..=1021"), "{e}");
        assert!(!dir.exists(), "a refused request writes nothing");
    }

    #[test]
    fn a_resume_keeps_the_run_id_its_run_was_launched_with_unless_given_one() {
        let dir = std::env::temp_dir().join(format!("quadgain-run-id-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let layout = RunDir::new(&dir);
        std::fs::write(layout.config(), RunConfig::default().to_toml()).unwrap();
        let resume = |run_id: Option<&str>| {
            RunRequest {
                resume: Some(dir.clone()),
                run_id: run_id.map(str::to_owned),
                bin_dir: Some(PathBuf::from("/nowhere")),
                ..RunRequest::default()
            }
            .resolve()
            .map(|c| c.run_id)
            .unwrap()
        };
        // No launch recorded (a run copied without its launches.jsonl): the directory's id.
        assert_eq!(resume(None), run_id_for_dir(&dir));
        std::fs::write(
            layout.launches(),
            "{\"launch\":\"start\",\"run_id\":\"first-id\"}\n\
             {\"launch\":\"resume\",\"run_id\":\"last-id\"}\n",
        )
        .unwrap();
        assert_eq!(resume(None), "last-id");
        assert_eq!(resume(Some("given-id")), "given-id");
        // A last line that is no launch record (a torn write): the directory's id.
        std::fs::write(layout.launches(), "{\"launch\":\"st").unwrap();
        assert_eq!(resume(None), run_id_for_dir(&dir));
        std::fs::remove_dir_all(&dir).unwrap();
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
