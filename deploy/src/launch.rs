//! Starting, supervising and stopping the processes of one run (tokio: child processes,
//! signals and timers; no numeric work happens here).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use quadgain_learner::run_config::RunConfig;

use crate::bridge::BridgeListen;
use quadgain_protocol::lock::{ExclusiveLock, LockError};
use quadgain_protocol::run_dir::RunDir;
use tokio::process::{Child, Command};
use tokio::signal::unix::{SignalKind, signal};

/// Everything one launch needs, validated.
#[derive(Debug, Clone)]
pub struct LaunchConfig {
    /// Run directory.
    pub run_dir: PathBuf,
    /// Run id shared by the learner and its actors.
    pub run_id: String,
    /// The resolved configuration (written to `run_dir/config.toml`).
    pub config: RunConfig,
    /// Continue the run in `run_dir` from its latest checkpoint.
    pub resume: bool,
    /// Directory of the quadgain binaries.
    pub bin_dir: PathBuf,
    /// Evaluate the final checkpoint after training.
    pub evaluate: bool,
    /// Restart an actor that exits with an error while training goes on (back-off 0.5 s,
    /// doubling up to 8 s), under the same actor id.
    pub restart_actors: bool,
    /// Start the live evaluator (`quadgain-eval --follow`) beside the run; it writes
    /// `eval_curve.jsonl` and is waited for (up to 60 s) after training.
    pub live_eval: bool,
    /// Niceness added to every actor process, 0..=19 ([`ActorNice::default_for`]: 19 in
    /// async mode, 0 in sync mode).
    pub actor_nice: ActorNice,
    /// The run directory's lock (`run.lock`), taken before anything in it was written; `None`:
    /// [`launch`] takes it. It is handed to the learner, so it is held while either lives.
    pub run_lock: Option<Arc<ExclusiveLock>>,
    /// With `resume`: where the run resumes and which settings the resume changed (recorded
    /// in `launches.jsonl`).
    pub resume_record: Option<ResumeRecord>,
    /// Actors started here, ids `0..local_actors` (at most `config.run.actors`, the learner's
    /// total; the others are remote and join through `bridge`).
    pub local_actors: usize,
    /// A learner-host bridge started beside the learner and supervised with it (its log:
    /// `logs/bridge.log`); it is stopped [`BRIDGE_GRACE`] after the learner exits.
    pub bridge: Option<BridgeListen>,
}

/// How long the learner-host bridge outlives the learner: time to carry the learner's
/// shutdown order to the actor hosts (their actors then exit on their own).
pub const BRIDGE_GRACE: Duration = Duration::from_secs(15);

/// A setting a resume changed (applied to `config.toml` and recorded in `launches.jsonl`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SettingChange {
    /// Dotted key, e.g. `run.actors`.
    pub key: String,
    /// The value the run had.
    pub from: String,
    /// The value from now on.
    pub to: String,
}

/// Where a resume continues, and what it changed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ResumeRecord {
    /// The latest checkpoint's update.
    pub update: u64,
    /// The latest checkpoint's environment steps.
    pub env_steps: u64,
    /// The settings changed by this resume's flags.
    pub changed: Vec<SettingChange>,
}

/// Niceness added to the actor processes (`nice(2)` in each child before it runs): 0..=19.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActorNice(u8);

impl ActorNice {
    /// `n` if it is in 0..=19.
    pub fn new(n: u8) -> Option<Self> {
        (n <= 19).then_some(Self(n))
    }

    /// The default for `mode`: 19 in async mode, where the actors collect while the learner
    /// updates on both cores, so that the update's two threads keep their cores and the
    /// rollouts fill the gaps (a nice-19 process weighs 15/1024 of a normal one; it still gets
    /// every idle moment); 0 in sync mode, where actors and update never run at once.
    /// Measured (docs/performance.md): paper async runs at nice 0 / 10 / 19 took 0.92 / 0.91 /
    /// 0.86× the sync run's time in one alternated batch.
    pub fn default_for(mode: quadgain_learner::run_config::Mode) -> Self {
        match mode {
            quadgain_learner::run_config::Mode::Async => Self(19),
            quadgain_learner::run_config::Mode::Sync => Self(0),
        }
    }

    /// The niceness increment.
    pub fn get(self) -> u8 {
        self.0
    }
}

/// Why a launch failed.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// A binary could not be started.
    #[error("cannot start {what} ({path}): {source}")]
    Spawn {
        /// Which process.
        what: String,
        /// The binary.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file of the run directory could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Another live run uses the run directory.
    #[error("{0} is in use by a live run{1}; nothing in it was touched")]
    InUse(String, String),
    /// The learner failed.
    #[error("the learner failed ({0}); see its log above")]
    Learner(String),
    /// Training was interrupted by a signal; the run can be resumed.
    #[error("interrupted; resume with: deploy/run-local.sh --resume {0}")]
    Interrupted(String),
    /// Some actors exited with an error while the run went on.
    #[error("{0} actor(s) failed (logs in {1}/logs/)")]
    Actors(usize, String),
    /// The evaluation job failed.
    #[error("the evaluation failed ({0})")]
    Eval(String),
    /// The learner-host bridge exited while training went on; the learner was stopped
    /// (resumable).
    #[error(
        "the bridge exited during training ({0}; log: {1}/logs/bridge.log); the learner was \
         stopped: resume with deploy/run-local.sh --resume {1} and the same bridge flags"
    )]
    Bridge(String, String),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> LaunchError + '_ {
    move |source| LaunchError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn spawn(what: &str, cmd: &mut Command) -> Result<Child, LaunchError> {
    cmd.kill_on_drop(true)
        .spawn()
        .map_err(|source| LaunchError::Spawn {
            what: what.to_owned(),
            path: format!("{:?}", cmd.as_std().get_program()),
            source,
        })
}

fn send_signal(child: &Child, sig: i32) {
    if let Some(pid) = child.id() {
        // SAFETY: kill(2) with a pid of our own live child and a valid signal number.
        unsafe {
            libc::kill(pid as libc::pid_t, sig);
        }
    }
}

fn describe(status: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "unknown status".to_owned(),
    }
}

/// Wait for the live evaluator to score the final version and exit (it ends on the learner's
/// shutdown order); killed after 60 s. Its failure is reported, not fatal: training is done.
async fn wait_follower(child: &mut Child, interrupted: bool, log: &Path) {
    if interrupted {
        send_signal(child, libc::SIGINT);
    }
    let status = match tokio::time::timeout(Duration::from_secs(60), child.wait()).await {
        Ok(st) => st.ok(),
        Err(_) => {
            tracing::warn!("the live evaluator did not finish within 60 s; stopping it");
            let _ = child.start_kill();
            child.wait().await.ok()
        }
    };
    let ok = status.is_some_and(|s| s.success() || (interrupted && s.code() == Some(130)));
    if !ok {
        tracing::warn!(
            "the live evaluator failed ({}); see {}",
            status
                .map(|s| describe(&s))
                .unwrap_or_else(|| "lost".into()),
            log.display()
        );
    }
}

/// Stop the learner-host bridge: [`BRIDGE_GRACE`] after `learner_exit` (it carries the
/// learner's shutdown order to the actor hosts meanwhile), SIGTERM, then SIGKILL after 5 s
/// more. It normally ends by itself first (exit 0, once the learner is gone after its shutdown
/// order); a bridge stopped here holds nothing to save, so its exit status is not judged.
async fn stop_bridge(child: &mut Child, learner_exit: Instant) {
    let at = tokio::time::Instant::from_std(learner_exit + BRIDGE_GRACE);
    tokio::select! {
        _ = child.wait() => return,
        _ = tokio::time::sleep_until(at) => {}
    }
    send_signal(child, libc::SIGTERM);
    if tokio::time::timeout(Duration::from_secs(5), child.wait())
        .await
        .is_err()
    {
        tracing::warn!("the bridge did not stop within 5 s of SIGTERM; killing it");
        let _ = child.start_kill();
        let _ = child.wait().await;
    }
}

/// What a finished launch did.
#[derive(Debug, Clone)]
pub struct LaunchOutcome {
    /// Wall time of training (learner start to exit), s.
    pub train_s: f64,
    /// Wall time of the evaluation, s.
    pub eval_s: f64,
}

/// The run directory's lock taken here (for a [`LaunchConfig`] built without one).
fn take_run_lock(run_dir: &Path) -> Result<Arc<ExclusiveLock>, LaunchError> {
    std::fs::create_dir_all(run_dir).map_err(io_err(run_dir))?;
    let path = RunDir::new(run_dir).run_lock();
    match ExclusiveLock::acquire(&path) {
        Ok(l) => Ok(Arc::new(l)),
        Err(LockError::Held { holder, .. }) => Err(LaunchError::InUse(
            run_dir.display().to_string(),
            holder.map_or_else(String::new, |p| format!(" (pid {p})")),
        )),
        Err(e) => Err(LaunchError::Io {
            path: path.display().to_string(),
            source: std::io::Error::other(e.to_string()),
        }),
    }
}

/// The run id of the newest launch `launches.jsonl` records for `run_dir` (`None` without one,
/// or with a last line that is not a launch record): a resume keeps its run's iceoryx2 domain,
/// whose crashed processes' leftovers it cleans up, whatever the run was started with.
pub fn recorded_run_id(run_dir: &Path) -> Option<String> {
    let text = std::fs::read_to_string(RunDir::new(run_dir).launches()).ok()?;
    let last: serde_json::Value = serde_json::from_str(text.lines().last()?).ok()?;
    last["run_id"].as_str().map(str::to_owned)
}

/// One line of `launches.jsonl`: this launch's settings, and for a resume where it continues
/// and what its flags changed.
fn launch_record(cfg: &LaunchConfig) -> String {
    let c = &cfg.config;
    let changed: serde_json::Map<String, serde_json::Value> = cfg
        .resume_record
        .iter()
        .flat_map(|r| &r.changed)
        .map(|ch| {
            (
                ch.key.clone(),
                serde_json::json!({"from": ch.from, "to": ch.to}),
            )
        })
        .collect();
    let line = serde_json::json!({
        "launch": if cfg.resume { "resume" } else { "start" },
        "time": humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
        "launcher_pid": std::process::id(),
        "run_id": cfg.run_id,
        "from_update": cfg.resume_record.as_ref().map(|r| r.update),
        "from_env_steps": cfg.resume_record.as_ref().map(|r| r.env_steps),
        "mode": c.run.mode,
        "actors": c.run.actors,
        "envs_per_actor": c.run.envs_per_actor,
        "n_envs": c.ppo.n_envs,
        "total_timesteps": c.ppo.total_timesteps,
        "seed": c.ppo.seed,
        "actor_nice": cfg.actor_nice.get(),
        "evaluate": cfg.evaluate,
        "live_eval": cfg.live_eval,
        "restart_actors": cfg.restart_actors,
        "local_actors": cfg.local_actors,
        "bridge_listen": cfg.bridge.as_ref().map(|b| b.endpoint.clone()),
        "changed": changed,
    });
    format!("{line}\n")
}

/// Open a log of the run: emptied for a new run, appended to by a resume (the earlier
/// incarnation's lines stay).
fn open_log(path: &Path, resume: bool) -> Result<std::fs::File, LaunchError> {
    std::fs::OpenOptions::new()
        .create(true)
        .write(true)
        .append(resume)
        .truncate(!resume)
        .open(path)
        .map_err(io_err(path))
}

/// Run the learner and `config.run.actors` actors until training ends, then the evaluation.
/// Nothing in the run directory is written before its lock is held; the learner inherits the
/// lock, so it stays held while the launcher or the learner lives.
pub async fn launch(cfg: LaunchConfig) -> Result<LaunchOutcome, LaunchError> {
    let run_dir = &cfg.run_dir;
    let run_lock = match &cfg.run_lock {
        Some(l) => Arc::clone(l),
        None => take_run_lock(run_dir)?,
    };
    let layout = RunDir::new(run_dir);
    let logs = layout.logs();
    std::fs::create_dir_all(&logs).map_err(io_err(&logs))?;
    let config_path = layout.config();
    // What the learner loads and what is printed below: the resolved configuration, with a
    // resume's changed settings applied (a resume that changes nothing leaves the file as is).
    let text = cfg.config.to_toml();
    if std::fs::read(&config_path).ok().as_deref() != Some(text.as_bytes()) {
        std::fs::write(&config_path, text).map_err(io_err(&config_path))?;
    }
    let launches = layout.launches();
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&launches)
        .and_then(|mut f| f.write_all(launch_record(&cfg).as_bytes()))
        .map_err(io_err(&launches))?;
    for ch in cfg.resume_record.iter().flat_map(|r| &r.changed) {
        tracing::info!(
            "resume changes {} from {} to {} (recorded in {})",
            ch.key,
            ch.from,
            ch.to,
            launches.display()
        );
    }
    let bin = |name: &str| cfg.bin_dir.join(name);

    let t_train = Instant::now();
    let mut learner_cmd = Command::new(bin("quadgain-learner"));
    learner_cmd
        .arg("--run-id")
        .arg(&cfg.run_id)
        .arg("--run-dir")
        .arg(run_dir)
        .arg("--config")
        .arg(&config_path)
        .stdout(Stdio::null());
    if cfg.resume {
        learner_cmd.arg("--resume");
    }
    // The learner shares the run directory's lock: the locked open file is inherited under
    // its own descriptor number (close-on-exec cleared in the child only, so no other child
    // gets it) and the learner checks it is run.lock and held.
    let lock_fd = run_lock.raw_fd();
    learner_cmd
        .arg("--run-dir-lock-fd")
        .arg(lock_fd.to_string());
    // SAFETY: fcntl(2) is async-signal-safe; it runs in the forked child before exec and only
    // changes that child's descriptor flags.
    unsafe {
        learner_cmd.pre_exec(move || {
            if libc::fcntl(lock_fd, libc::F_SETFD, 0) == -1 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let mut learner = spawn("learner", &mut learner_cmd)?;
    tracing::info!(
        "run {} in {} — learner pid {}, {} actor(s) × {} env(s), {:?} mode",
        cfg.run_id,
        run_dir.display(),
        learner.id().unwrap_or(0),
        cfg.config.run.actors,
        cfg.config.run.envs_per_actor,
        cfg.config.run.mode
    );
    let mut bridge = match &cfg.bridge {
        Some(b) => {
            let log_path = logs.join("bridge.log");
            let log = open_log(&log_path, cfg.resume)?;
            let mut cmd = Command::new(bin("quadgain-bridge"));
            cmd.args(b.args(&cfg.run_id))
                .stdout(Stdio::null())
                .stderr(log);
            let child = spawn("bridge", &mut cmd)?;
            let ids = |from: usize, to: usize| match to.checked_sub(1) {
                Some(last) if last >= from => format!("ids {from}..={last}"),
                _ => "none".to_owned(),
            };
            let (local, total) = (cfg.local_actors, cfg.config.run.actors);
            tracing::info!(
                "learner-host bridge pid {} listening on {} ({}); local actors: {}, \
                 remote actors expected: {} — log {}",
                child.id().unwrap_or(0),
                b.endpoint,
                match b.security {
                    crate::bridge::BridgeSecurity::Tls { .. } => "TLS, mutual authentication",
                    crate::bridge::BridgeSecurity::InsecurePlainTcp => "PLAIN TCP, unauthenticated",
                },
                ids(0, local),
                ids(local, total),
                log_path.display()
            );
            Some(child)
        }
        None => None,
    };

    // Each actor is awaited by its own task; `kill` tells the tasks to end their child,
    // `training_over` stops restarts once the learner has exited.
    let (kill_tx, kill_rx) = tokio::sync::watch::channel(false);
    let (over_tx, over_rx) = tokio::sync::watch::channel(false);
    let mut actors = tokio::task::JoinSet::new();
    let n_actors = cfg.local_actors.min(cfg.config.run.actors);
    for id in 0..n_actors as u32 {
        let log_path = layout.actor_log(id);
        // Opened once (emptied for a new run, kept by a resume); a restarted actor appends.
        open_log(&log_path, cfg.resume)?;
        let make_cmd = {
            let (exe, run_id) = (bin("quadgain-actor"), cfg.run_id.clone());
            // The actors fly the plant of the run's [env] table.
            let envs = cfg.config.run.envs_per_actor.to_string();
            let log_path = log_path.clone();
            let nice = libc::c_int::from(cfg.actor_nice.get());
            move || -> std::io::Result<Command> {
                let log = std::fs::OpenOptions::new().append(true).open(&log_path)?;
                let mut cmd = Command::new(&exe);
                cmd.arg("--run-id")
                    .arg(&run_id)
                    .arg("--actor-id")
                    .arg(id.to_string())
                    .arg("--envs")
                    .arg(&envs)
                    // Nothing else: the actor takes the run's contract (plant, task, reward,
                    // γ, action repeat, reward scale) from the learner's control message.
                    .stdout(Stdio::null())
                    .stderr(log);
                if nice > 0 {
                    // SAFETY: nice(2) is a single system call (async-signal-safe), run in the
                    // forked child before exec; raising one's own niceness needs no privilege.
                    unsafe {
                        cmd.pre_exec(move || {
                            libc::nice(nice);
                            Ok(())
                        });
                    }
                }
                Ok(cmd)
            }
        };
        let mut child = spawn(
            &format!("actor {id}"),
            &mut make_cmd().map_err(io_err(&log_path))?,
        )?;
        let (mut kill, over) = (kill_rx.clone(), over_rx.clone());
        let restart = cfg.restart_actors;
        actors.spawn(async move {
            let mut backoff = Duration::from_millis(500);
            loop {
                let (status, killed) = tokio::select! {
                    st = child.wait() => (st, false),
                    _ = async { drop(kill.wait_for(|k| *k).await) } => {
                        let _ = child.start_kill();
                        (child.wait().await, true)
                    }
                };
                let failed = !status.as_ref().is_ok_and(|s| s.success());
                if killed || !failed || !restart || *over.borrow() {
                    return (id, status.ok());
                }
                let how = status
                    .as_ref()
                    .map(describe)
                    .unwrap_or_else(|e| e.to_string());
                tracing::warn!(
                    "actor {id} exited ({how}); restarting it in {:.1} s",
                    backoff.as_secs_f64()
                );
                tokio::select! {
                    _ = tokio::time::sleep(backoff) => {}
                    _ = async { drop(kill.wait_for(|k| *k).await) } => return (id, status.ok()),
                }
                backoff = (backoff * 2).min(Duration::from_secs(8));
                match make_cmd().and_then(|mut c| c.kill_on_drop(true).spawn()) {
                    Ok(c) => child = c,
                    Err(e) => {
                        tracing::warn!("cannot restart actor {id}: {e}");
                        return (id, None);
                    }
                }
            }
        });
    }

    let mut follower = if cfg.live_eval {
        let log_path = layout.follower_log();
        let log = open_log(&log_path, cfg.resume)?;
        let mut cmd = Command::new(bin("quadgain-eval"));
        cmd.arg("--follow")
            .arg(&cfg.run_id)
            .arg("--run-dir")
            .arg(run_dir)
            .stdout(Stdio::null())
            .stderr(log);
        Some(spawn("live evaluator", &mut cmd)?)
    } else {
        None
    };

    let mut signals = Signals::new(run_dir)?;
    let mut interrupted = false;
    let mut failed = 0usize;
    let note_exit = |failed: &mut usize, id: u32, st: Option<ExitStatus>, during_training: bool| {
        let ok = st.is_some_and(|s| s.success());
        if !ok {
            *failed += 1;
            let how = st
                .map(|s| describe(&s))
                .unwrap_or_else(|| "lost".to_owned());
            if during_training {
                tracing::warn!("actor {id} exited ({how}); the run goes on without it");
            } else {
                tracing::warn!("actor {id} did not exit cleanly ({how})");
            }
        }
    };
    let mut bridge_failed: Option<String> = None;
    let learner_status = loop {
        tokio::select! {
            status = learner.wait() => break status.map_err(io_err(run_dir))?,
            st = async {
                match bridge.as_mut() {
                    Some(b) => b.wait().await,
                    None => std::future::pending().await,
                }
            }, if bridge.is_some() => {
                use std::os::unix::process::ExitStatusExt;
                bridge = None;
                // A Ctrl-C at the terminal reaches the bridge too: an interruption, not a
                // failure of the bridge.
                let by_sigint = |s: &std::process::ExitStatus| {
                    s.signal() == Some(libc::SIGINT)
                        || s.code() == Some(i32::from(quadgain_cli::exit::INTERRUPTED))
                };
                if st.as_ref().is_ok_and(by_sigint) {
                    interrupted = true;
                } else {
                    let how = st.map(|s| describe(&s)).unwrap_or_else(|e| e.to_string());
                    tracing::warn!("the bridge exited ({how}); stopping the learner");
                    bridge_failed = Some(how);
                }
                send_signal(&learner, libc::SIGINT);
            }
            _ = signals.int.recv() => {
                interrupted = true;
                send_signal(&learner, libc::SIGINT);
            }
            _ = signals.term.recv() => {
                interrupted = true;
                send_signal(&learner, libc::SIGINT);
            }
            Some(Ok((id, st))) = actors.join_next() => note_exit(&mut failed, id, st, true),
        }
    };
    let train_s = t_train.elapsed().as_secs_f64();
    let _ = over_tx.send(true);

    // The learner has ordered shutdown (or is gone): actors exit on their own within seconds;
    // any still running after 12 s are killed.
    let deadline = tokio::time::sleep(Duration::from_secs(12));
    tokio::pin!(deadline);
    loop {
        tokio::select! {
            next = actors.join_next() => match next {
                Some(Ok((id, st))) => note_exit(&mut failed, id, st, false),
                Some(Err(_)) => failed += 1,
                None => break,
            },
            _ = &mut deadline, if !*kill_tx.borrow() => {
                let _ = kill_tx.send(true);
            }
        }
    }
    if let Some(f) = follower.as_mut() {
        wait_follower(f, interrupted, &layout.follower_log()).await;
    }
    if let Some(b) = bridge.as_mut() {
        stop_bridge(b, t_train + Duration::from_secs_f64(train_s)).await;
    }
    // Every process of the run has exited now, so no node can be left alive: remove what
    // iceoryx2 leaves behind. The learner and actors try this too on their way out, but when
    // they exit together (or a follower outlives them) each still sees another's node.
    // An interrupted run keeps its session token and sampler positions for --resume.
    if let Ok(domain) = quadgain_protocol::transport::RunDomain::new(&cfg.run_id) {
        domain.remove_if_unused(!interrupted && learner_status.success());
    }
    if let Some(how) = bridge_failed {
        return Err(LaunchError::Bridge(how, run_dir.display().to_string()));
    }
    if interrupted || learner_status.code() == Some(130) {
        return Err(LaunchError::Interrupted(run_dir.display().to_string()));
    }
    if !learner_status.success() {
        return Err(LaunchError::Learner(describe(&learner_status)));
    }
    if failed > 0 && failed == n_actors {
        return Err(LaunchError::Actors(failed, run_dir.display().to_string()));
    }
    if failed > 0 {
        tracing::warn!(
            "{failed} actor(s) failed (logs in {}/logs/); training completed without them",
            run_dir.display()
        );
    }

    let t_eval = Instant::now();
    if cfg.evaluate {
        // A stop while the processes wound down stops the run before its evaluation, which
        // `--resume` then does.
        if signals.pending().await {
            return Err(LaunchError::Interrupted(run_dir.display().to_string()));
        }
        evaluate_with(&cfg.bin_dir, run_dir, &mut signals).await?;
    }
    Ok(LaunchOutcome {
        train_s,
        eval_s: t_eval.elapsed().as_secs_f64(),
    })
}

/// The evaluation of a trained run in `run_dir` with the binaries of `bin_dir`: the paper's
/// table and figures of its latest checkpoint (`eval.json`, `plots/`), the tuned static gains
/// it is compared with (`static.json`) and the report (`report/`). Run after training, and by
/// `--resume` of a run whose training finished but whose evaluation did not.
pub async fn evaluate_run(bin_dir: &Path, run_dir: &Path) -> Result<(), LaunchError> {
    evaluate_with(bin_dir, run_dir, &mut Signals::new(run_dir)?).await
}

/// [`evaluate_run`], stopped by the launcher's `signals`.
async fn evaluate_with(
    bin_dir: &Path,
    run_dir: &Path,
    signals: &mut Signals,
) -> Result<(), LaunchError> {
    let layout = RunDir::new(run_dir);
    let config_path = layout.config();
    let eval = bin_dir.join("quadgain-eval");
    let mut table = Command::new(&eval);
    table
        .arg("--checkpoint")
        .arg(layout.latest_checkpoint())
        .arg("--env-config")
        .arg(&config_path)
        .arg("--json")
        .arg(layout.eval_json())
        .arg("--plots")
        .arg(layout.plots());
    eval_step("evaluation", &mut table, run_dir, signals).await?;
    // The tuned static gains the report compares the policy with, into run_dir/static.json
    // (the search's default seed: the same comparator for every run on this plant).
    let mut tune = Command::new(&eval);
    tune.arg("--tune-static")
        .arg("--out")
        .arg(layout.static_gains())
        .arg("--env-config")
        .arg(&config_path);
    eval_step("static-gain search", &mut tune, run_dir, signals).await?;
    // The paper's figures and table of the run, into run_dir/report/ (report.md last).
    let mut report = Command::new(bin_dir.join("quadgain-report"));
    // Under this launch's run lock: the report need not wait for the run to end.
    report.arg(run_dir).arg("--in-run");
    eval_step("report", &mut report, run_dir, signals).await
}

/// The launcher's SIGINT and SIGTERM, from the start of its run to the end of its evaluation.
struct Signals {
    int: tokio::signal::unix::Signal,
    term: tokio::signal::unix::Signal,
}

impl Signals {
    fn new(run_dir: &Path) -> Result<Self, LaunchError> {
        Ok(Self {
            int: signal(SignalKind::interrupt()).map_err(io_err(run_dir))?,
            term: signal(SignalKind::terminate()).map_err(io_err(run_dir))?,
        })
    }

    /// Whether either came since they were last received (without waiting: a timeout polls
    /// its future once before it looks at the clock).
    async fn pending(&mut self) -> bool {
        let zero = Duration::ZERO;
        tokio::time::timeout(zero, self.int.recv()).await.is_ok()
            || tokio::time::timeout(zero, self.term.recv()).await.is_ok()
    }
}

/// One step of the evaluation, `what`, run to its end. A SIGINT or SIGTERM of the launcher
/// meanwhile, or the step's own death by one (Ctrl-C reaches the whole process group), stops
/// it: [`LaunchError::Interrupted`], and `--resume` evaluates the run again from its first
/// step, since [`RunDir::evaluation_complete`] is false until the report's index is written.
async fn eval_step(
    what: &str,
    cmd: &mut Command,
    run_dir: &Path,
    signals: &mut Signals,
) -> Result<(), LaunchError> {
    use std::os::unix::process::ExitStatusExt;
    let mut child = spawn(what, cmd)?;
    let status = tokio::select! {
        status = child.wait() => status.map_err(io_err(run_dir))?,
        _ = signals.int.recv() => return stopped(&mut child, run_dir).await,
        _ = signals.term.recv() => return stopped(&mut child, run_dir).await,
    };
    let by_signal = matches!(status.signal(), Some(libc::SIGINT | libc::SIGTERM))
        || status.code() == Some(i32::from(quadgain_cli::exit::INTERRUPTED));
    if by_signal {
        return Err(LaunchError::Interrupted(run_dir.display().to_string()));
    }
    if !status.success() {
        return Err(LaunchError::Eval(format!("{what}: {}", describe(&status))));
    }
    Ok(())
}

/// Stop an evaluation step the launcher was told to stop (it holds nothing to save: the run
/// evaluates again on `--resume`): the run was interrupted.
async fn stopped(child: &mut Child, run_dir: &Path) -> Result<(), LaunchError> {
    let _ = child.start_kill();
    let _ = child.wait().await;
    Err(LaunchError::Interrupted(run_dir.display().to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadgain_learner::run_config::Mode;

    #[test]
    fn actor_nice_is_0_to_19_and_defaults_by_mode() {
        assert_eq!(ActorNice::new(0).map(ActorNice::get), Some(0));
        assert_eq!(ActorNice::new(19).map(ActorNice::get), Some(19));
        assert_eq!(ActorNice::new(20), None);
        assert_eq!(ActorNice::default_for(Mode::Sync).get(), 0);
        assert_eq!(ActorNice::default_for(Mode::Async).get(), 19);
    }
}
