//! The live evaluator (`quadgain-eval --follow RUN_ID`): one more subscriber of a training
//! run's weight broadcast, which scores each new policy version as it arrives and appends a
//! line per version to `RUN_DIR/eval_curve.jsonl`.
//!
//! It never sends anything, so the learner does not know it is there. It blocks on the
//! learner's wake-up event with a timeout (no polling); when it falls behind, the weight
//! subscriber's buffer of one keeps only the newest version and the versions in between are
//! counted as skipped. While training goes on it scores on a thread at `SCHED_IDLE` priority
//! (unless told otherwise), so on a busy machine it takes only CPU time that training leaves
//! idle, and flies the safety envelope (~87 % of a scoring's work) only every
//! `safety_every` versions; the final version is scored in full at normal priority. It ends after scoring the final
//! version, once the learner has ordered shutdown (or has been gone for 5 s: then the newest
//! checkpoint stands in for weights it may have missed), or on SIGINT/SIGTERM.

use core::time::Duration;
use std::collections::{BTreeMap, VecDeque};
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use quadgain_protocol::checkpoint::Checkpoint;
use quadgain_protocol::layout::{LAYOUT_ID, N_PARAMS};
use quadgain_protocol::message::{
    ControlMsg, RejectCounters, RejectReason, WeightsHeader, run_state, validate_control,
    validate_weights,
};
use quadgain_protocol::run_dir::RunDir;
use quadgain_protocol::transport::{
    FOLLOWER_NODE, FollowerPorts, LEARNER_NODE, OpenError, RunDomain, TransportError,
    open_patiently, read_session_token, wait_events,
};
use serde::{Deserialize, Serialize};

use crate::eval::{TrajectoryScore, evaluate, safety_divergences, safety_task_count};
use crate::policy::PolicyController;
use quadgain_mdp::params::QuadParams;

/// Settings of the live evaluator.
#[derive(Debug, Clone)]
pub struct FollowConfig {
    /// Run to follow.
    pub run_id: String,
    /// Its run directory: `eval_curve.jsonl` is written there; `metrics.jsonl` gives each
    /// version's environment steps, `checkpoints/latest.ckpt` the final version if missed.
    pub run_dir: PathBuf,
    /// How long to wait for the learner's services to appear (default 30 s).
    pub join_timeout: Duration,
    /// How long the learner may be gone before the follower ends (default 5 s).
    pub learner_timeout: Duration,
    /// Score at `SCHED_IDLE` while training goes on, so the follower only uses CPU that
    /// training leaves idle (default true).
    pub idle_priority: bool,
    /// While training goes on, fly the safety envelope for a version only when the last
    /// version it was flown for is at least this many versions older (default 10; 1 = every
    /// version). The first version scored and the final one always get it.
    pub safety_every: u64,
    /// While training goes on, score a version only while the scoring's time so far is at
    /// most this fraction of the time since the follower started (of one core; default
    /// 0.05); otherwise wait and then score the newest version. 1 = no budget.
    pub cpu_budget: f64,
}

/// Default of [`FollowConfig::safety_every`].
pub const SAFETY_EVERY: u64 = 10;

/// Default of [`FollowConfig::cpu_budget`].
pub const CPU_BUDGET: f64 = 0.05;

/// The values [`FollowConfig::cpu_budget`] may take (fractions of one core; 1 = no budget).
pub const CPU_BUDGET_RANGE: core::ops::RangeInclusive<f64> = 0.001..=1.0;

/// Whether a scoring may start now: `spent_s` of scoring so far is within `budget` of the
/// `elapsed_s` since the follower started. The budget accrues with time, so a follower that
/// is over it scores again (the newest version) once enough time has passed.
fn within_budget(spent_s: f64, elapsed_s: f64, budget: f64) -> bool {
    budget >= 1.0 || spent_s <= budget * elapsed_s
}

impl FollowConfig {
    /// Defaults for run `run_id` in `run_dir`.
    pub fn new(run_id: &str, run_dir: &Path) -> Self {
        Self {
            run_id: run_id.to_owned(),
            run_dir: run_dir.to_path_buf(),
            join_timeout: Duration::from_secs(30),
            learner_timeout: Duration::from_secs(5),
            idle_priority: true,
            safety_every: SAFETY_EVERY,
            cpu_budget: CPU_BUDGET,
        }
    }

    /// Check the settings: the run id names a run domain ([`FollowError::RunId`]),
    /// `safety_every` is at least 1 and `cpu_budget` inside [`CPU_BUDGET_RANGE`]
    /// ([`FollowError::Setting`]).
    pub fn validate(&self) -> Result<(), FollowError> {
        RunDomain::new(&self.run_id).map_err(FollowError::RunId)?;
        if self.safety_every == 0 {
            return Err(FollowError::Setting(
                "safety_every = 0: the envelope is flown every N ≥ 1 versions".into(),
            ));
        }
        if !CPU_BUDGET_RANGE.contains(&self.cpu_budget) {
            return Err(FollowError::Setting(format!(
                "cpu_budget = {} is outside {}..={}",
                self.cpu_budget,
                CPU_BUDGET_RANGE.start(),
                CPU_BUDGET_RANGE.end()
            )));
        }
        Ok(())
    }
}

/// Why the live evaluator failed.
#[derive(Debug, thiserror::Error)]
pub enum FollowError {
    /// iceoryx2 failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The run's services could not be opened: no learner, another build, another user's run.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// No learner appeared in time.
    #[error("no learner for run {run_id:?} appeared within {secs} s")]
    JoinTimeout {
        /// The run.
        run_id: String,
        /// Seconds waited.
        secs: u64,
    },
    /// A file of the run directory could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A receive on a port failed.
    #[error("iceoryx2: {0}")]
    Port(String),
    /// The run id of the settings names no run domain ([`RunDomain::new`]).
    #[error(transparent)]
    RunId(TransportError),
    /// A setting is out of its range ([`FollowConfig::validate`]).
    #[error("invalid follower setting: {0}")]
    Setting(String),
    /// The SIGINT/SIGTERM handler could not be installed.
    #[error("cannot install the signal handler: {0}")]
    Signal(#[source] std::io::Error),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> FollowError + '_ {
    move |source| FollowError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// How the follower ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FollowEnd {
    /// The learner ordered shutdown and the final version was scored.
    Shutdown,
    /// The learner vanished without a shutdown order.
    LearnerGone,
    /// SIGINT or SIGTERM.
    Interrupted,
}

/// What the follower did.
#[derive(Debug, Clone, Serialize)]
pub struct FollowSummary {
    /// Policy versions scored.
    pub evaluated: u64,
    /// Versions between two scored ones that were not scored (the follower was behind).
    pub skipped: u64,
    /// The newest version scored.
    pub last_version: Option<u64>,
    /// How it ended.
    pub end: FollowEnd,
    /// Received messages rejected, per reason.
    pub rejected: BTreeMap<String, u64>,
}

/// One line of `eval_curve.jsonl`: the scores of one policy version.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveLine {
    /// The policy version (= updates done).
    pub policy_version: u64,
    /// Environment steps the learner had consumed at this version (from `metrics.jsonl` or
    /// the checkpoint); `null` if neither told.
    pub env_steps: Option<u64>,
    /// `broadcast` (the weights as sent) or `checkpoint` (`latest.ckpt`, after the learner was
    /// gone without them arriving).
    pub source: String,
    /// Versions skipped since the previously scored one.
    pub skipped_before: u64,
    /// Time the scoring took, s.
    pub eval_s: f64,
    /// The three trajectories of SPEC 1.5, as in `eval.json`.
    pub trajectories: Vec<TrajectoryScore>,
    /// Safety-envelope steps (SPEC 5.1) this version diverges on (0 when not flown).
    pub safety_diverged: usize,
    /// Safety-envelope steps flown: 80, or 0 for a version scored during training whose
    /// envelope the cadence left out ([`FollowConfig::safety_every`]).
    pub safety_steps: usize,
}

/// [`score`], with `idle` on a thread of its own at `SCHED_IDLE` (the receiving thread keeps
/// its priority, so the final version, scored after training, runs at normal priority).
fn score_at(params: &[f32], safety: bool, idle: bool) -> Scores {
    if !idle {
        return score(params, safety);
    }
    std::thread::scope(|s| {
        s.spawn(|| {
            lower_priority();
            score(params, safety)
        })
        .join()
        .expect("scoring a checked parameter vector does not panic")
    })
}

/// The trajectories' scores, the safety envelope's divergences (if flown) and the wall time, s.
type Scores = (Vec<TrajectoryScore>, Option<usize>, f64);

/// Score a policy exactly as `quadgain-eval --checkpoint` does (deterministic); the safety
/// envelope only with `safety`.
fn score(params: &[f32], safety: bool) -> Scores {
    let t0 = Instant::now();
    let p = QuadParams::default();
    let mut ctrl = PolicyController::new(params.to_vec())
        .expect("weights were checked against the layout (N_PARAMS values)");
    let report = evaluate(&mut ctrl, &p, false);
    let diverged = safety.then(|| safety_divergences(&mut ctrl, &p));
    (report.trajectories, diverged, t0.elapsed().as_secs_f64())
}

/// The safety envelope alone: divergences and wall time, s.
fn score_safety(params: &[f32]) -> (usize, f64) {
    let t0 = Instant::now();
    let mut ctrl = PolicyController::new(params.to_vec())
        .expect("weights were checked against the layout (N_PARAMS values)");
    let diverged = safety_divergences(&mut ctrl, &QuadParams::default());
    (diverged, t0.elapsed().as_secs_f64())
}

/// `policy_version → env_steps` from the run's `metrics.jsonl`, read incrementally (only
/// complete lines; the learner appends one per update just after broadcasting it).
#[derive(Debug)]
struct StepsIndex {
    path: PathBuf,
    offset: u64,
    steps: BTreeMap<u64, u64>,
}

#[derive(Deserialize)]
struct StepsOf {
    policy_version: u64,
    env_steps: u64,
}

impl StepsIndex {
    fn new(run_dir: &Path) -> Self {
        Self {
            path: RunDir::new(run_dir).metrics(),
            offset: 0,
            steps: BTreeMap::new(),
        }
    }

    /// Read the lines appended since the last call (a missing file is no error yet).
    fn refresh(&mut self) -> Result<(), FollowError> {
        let mut f = match File::open(&self.path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(e) => return Err(io_err(&self.path)(e)),
        };
        let mut buf = Vec::new();
        f.seek(SeekFrom::Start(self.offset))
            .and_then(|_| f.read_to_end(&mut buf))
            .map_err(io_err(&self.path))?;
        let Some(end) = buf.iter().rposition(|&b| b == b'\n') else {
            return Ok(());
        };
        for line in buf[..end].split(|&b| b == b'\n') {
            // Other lines (foreign or damaged) give no steps; the report names such lines.
            if let Ok(s) = serde_json::from_slice::<StepsOf>(line) {
                self.steps.insert(s.policy_version, s.env_steps);
            }
        }
        self.offset += end as u64 + 1;
        Ok(())
    }

    fn get(&self, version: u64) -> Option<u64> {
        // Version 0 is the initial policy: no update, no steps.
        if version == 0 {
            return Some(0);
        }
        self.steps.get(&version).copied()
    }
}

/// Newest weights and control received, after validation: the one place where the follower
/// reads message headers.
struct Inbox {
    domain: RunDomain,
    key: u64,
    /// The learner's session token (re-read when a message carries another one: a learner
    /// resumed with `--resume` starts a new session, and the follower follows it there).
    session: u64,
    /// Copy of the newest valid weights (validated on the copy).
    params: Vec<f32>,
    scratch: Vec<f32>,
    newest: Option<u64>,
    /// Policy version the learner announced with its shutdown order.
    shutdown: Option<u64>,
    rejected: RejectCounters,
}

impl Inbox {
    fn new(domain: RunDomain, session: u64) -> Self {
        Self {
            key: domain.key(),
            domain,
            session,
            params: vec![0.0; N_PARAMS],
            scratch: Vec::with_capacity(N_PARAMS),
            newest: None,
            shutdown: None,
            rejected: RejectCounters::default(),
        }
    }

    /// A message carried another session token: adopt the token file's, if it changed.
    fn new_session(&mut self) -> bool {
        match read_session_token(&self.domain) {
            Ok(t) if t != self.session => {
                tracing::info!("the learner started a new session (resumed); following it");
                self.session = t;
                true
            }
            _ => false,
        }
    }

    fn reject(&mut self, r: RejectReason, what: &str) {
        if self.rejected.record(r) {
            tracing::warn!(reason = r.name(), "rejected a {what} message");
        }
    }

    fn control(&mut self, msg: &ControlMsg) {
        let mut checked = validate_control(msg, self.key, self.session);
        if checked == Err(RejectReason::BadSession) && self.new_session() {
            checked = validate_control(msg, self.key, self.session);
        }
        match checked {
            Ok(()) if msg.state == run_state::SHUTDOWN => {
                self.shutdown = Some(msg.msg.policy_version);
            }
            Ok(()) => {}
            Err(r) => self.reject(r, "control"),
        }
    }

    fn weights(&mut self, header: &WeightsHeader, payload: &[f32]) {
        if payload.len() != N_PARAMS {
            return self.reject(RejectReason::BadShape, "weights");
        }
        self.scratch.clear();
        self.scratch.extend_from_slice(payload);
        let (key, n) = (self.key, N_PARAMS);
        let mut checked = validate_weights(header, &self.scratch, key, self.session, LAYOUT_ID, n);
        if checked == Err(RejectReason::BadSession) && self.new_session() {
            checked = validate_weights(header, &self.scratch, key, self.session, LAYOUT_ID, n);
        }
        match checked {
            Ok(()) if Some(header.msg.policy_version) > self.newest => {
                std::mem::swap(&mut self.params, &mut self.scratch);
                self.newest = Some(header.msg.policy_version);
            }
            Ok(()) => {}
            Err(r) => self.reject(r, "weights"),
        }
    }

    /// Take in every pending control and weight message.
    fn drain(&mut self, ports: &FollowerPorts) -> Result<(), FollowError> {
        while let Some(sample) = ports
            .control
            .receive()
            .map_err(|e| FollowError::Port(format!("receive control: {e:?}")))?
        {
            let msg = *sample.payload();
            drop(sample);
            self.control(&msg);
        }
        while let Some(sample) = ports
            .weights
            .receive()
            .map_err(|e| FollowError::Port(format!("receive weights: {e:?}")))?
        {
            let header = *sample.user_header();
            self.weights(&header, sample.payload());
        }
        Ok(())
    }
}

/// Appends scored versions to `eval_curve.jsonl` once their environment steps are known.
struct Curve {
    path: PathBuf,
    file: File,
    index: StepsIndex,
    pending: VecDeque<CurveLine>,
    /// The newest pending line lacks its safety envelope and may be the final version's:
    /// it stays pending until a newer version is scored or the run ends.
    hold_last: bool,
    /// The newest version the file holds: a resumed run broadcasts its checkpoint's version
    /// again, and the curve keeps one line per version, in rising order.
    written_upto: Option<u64>,
}

impl Curve {
    fn open(run_dir: &Path) -> Result<Self, FollowError> {
        std::fs::create_dir_all(run_dir).map_err(io_err(run_dir))?;
        let path = RunDir::new(run_dir).eval_curve();
        // A line torn by a kill does not parse and is passed over.
        let written_upto = std::fs::read_to_string(&path)
            .unwrap_or_default()
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter_map(|v| v["policy_version"].as_u64())
            .max();
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io_err(&path))?;
        Ok(Self {
            path,
            file,
            index: StepsIndex::new(run_dir),
            pending: VecDeque::new(),
            hold_last: false,
            written_upto,
        })
    }

    /// Append `line`, unless the file has that version (or a newer one) already.
    fn write(&mut self, line: &CurveLine) -> Result<(), FollowError> {
        if self.written_upto >= Some(line.policy_version) {
            tracing::debug!(
                version = line.policy_version,
                "the curve has this version already"
            );
            return Ok(());
        }
        let mut json = serde_json::to_string(line).expect("a curve line is plain data");
        json.push('\n');
        self.file
            .write_all(json.as_bytes())
            .map_err(io_err(&self.path))?;
        self.written_upto = Some(line.policy_version);
        Ok(())
    }

    /// Write the pending lines, in version order, whose steps are known; with `all`, also the
    /// rest (steps `null`).
    fn flush(&mut self, all: bool) -> Result<(), FollowError> {
        if self.pending.is_empty() {
            return Ok(());
        }
        self.index.refresh()?;
        while !self.pending.is_empty() {
            if self.hold_last && self.pending.len() == 1 && !all {
                break;
            }
            let front = self
                .pending
                .front_mut()
                .expect("the loop runs only while pending is non-empty");
            if front.env_steps.is_none() {
                front.env_steps = self.index.get(front.policy_version);
            }
            if front.env_steps.is_none() && !all {
                break;
            }
            let line = self
                .pending
                .pop_front()
                .expect("front_mut found a front just above");
            if line.env_steps.is_none() {
                tracing::warn!(
                    version = line.policy_version,
                    "no metrics.jsonl line for this version; env_steps is null"
                );
            }
            self.write(&line)?;
        }
        Ok(())
    }
}

struct Follower {
    /// Score at `SCHED_IDLE` while training goes on.
    idle_priority: bool,
    /// [`FollowConfig::safety_every`].
    safety_every: u64,
    curve: Curve,
    last: Option<u64>,
    /// The newest version whose safety envelope was flown.
    last_safety: Option<u64>,
    /// The parameters of the held line's version (`curve.hold_last`), to fly its envelope if
    /// it turns out to be the final one.
    held_params: Vec<f32>,
    evaluated: u64,
    skipped: u64,
    /// Wall time spent scoring so far, s (an upper bound of its CPU time).
    spent_s: f64,
}

impl Follower {
    /// Score `version` and queue its curve line; `training` tells whether training still goes
    /// on (then at idle priority, if so configured).
    fn record(
        &mut self,
        params: &[f32],
        version: u64,
        env_steps: Option<u64>,
        source: &str,
        training: bool,
    ) {
        let skipped_before = self.last.map_or(0, |l| version.saturating_sub(l + 1));
        let safety = !training
            || self
                .last_safety
                .is_none_or(|l| version >= l.saturating_add(self.safety_every));
        // A newer version is scored: the held line was not the final one; it stays without
        // its envelope.
        self.curve.hold_last = false;
        let (trajectories, safety_diverged, eval_s) =
            score_at(params, safety, training && self.idle_priority);
        tracing::info!(
            version,
            skipped_before,
            ise = ?trajectories.iter().map(|t| (t.ise * 1e6).round() / 1e6).collect::<Vec<_>>(),
            safety_diverged,
            eval_ms = format!("{:.0}", eval_s * 1e3),
            "scored policy version"
        );
        self.skipped += skipped_before;
        self.evaluated += 1;
        self.spent_s += eval_s;
        self.last = Some(version);
        if safety {
            self.last_safety = Some(version);
        } else {
            self.curve.hold_last = true;
            self.held_params.clear();
            self.held_params.extend_from_slice(params);
        }
        self.curve.pending.push_back(CurveLine {
            policy_version: version,
            env_steps,
            source: source.to_owned(),
            skipped_before,
            eval_s,
            trajectories,
            safety_diverged: safety_diverged.unwrap_or(0),
            safety_steps: if safety { safety_task_count() } else { 0 },
        });
    }

    /// At the end of the run: the newest line was scored during training without its safety
    /// envelope, and no newer version came, so it is the final version's: fly the envelope
    /// now (at normal priority) and complete the line.
    fn complete_held(&mut self) {
        if !self.curve.hold_last {
            return;
        }
        self.curve.hold_last = false;
        let Some(line) = self.curve.pending.back_mut() else {
            return;
        };
        let (diverged, s) = score_safety(&self.held_params);
        tracing::info!(
            version = line.policy_version,
            safety_diverged = diverged,
            "flew the final version's safety envelope"
        );
        line.safety_diverged = diverged;
        line.safety_steps = safety_task_count();
        line.eval_s += s;
        self.last_safety = Some(line.policy_version);
    }

    /// Score `latest.ckpt` if it holds a version newer than the last one scored.
    fn catch_up_from_checkpoint(&mut self, run_dir: &Path) {
        let path = RunDir::new(run_dir).latest_checkpoint();
        if !path.exists() {
            return;
        }
        match Checkpoint::load(&path) {
            Ok(c) if Some(c.header.policy_version) > self.last && c.params.len() == N_PARAMS => {
                tracing::info!(
                    version = c.header.policy_version,
                    "the final weights did not arrive; scoring {}",
                    path.display()
                );
                self.record(
                    &c.params,
                    c.header.policy_version,
                    Some(c.header.env_steps),
                    "checkpoint",
                    false,
                );
            }
            Ok(_) => {}
            Err(e) => tracing::warn!("cannot read {}: {e}", path.display()),
        }
    }
}

fn open_with_retry(
    domain: &RunDomain,
    cfg: &FollowConfig,
    stop: &AtomicBool,
) -> Result<Option<FollowerPorts>, FollowError> {
    open_patiently(cfg.join_timeout, &|| stop.load(Ordering::Relaxed), || {
        FollowerPorts::open(domain, FOLLOWER_NODE)
    })
    .map_err(|e| match e {
        OpenError::NoLearner { .. } => FollowError::JoinTimeout {
            run_id: cfg.run_id.clone(),
            secs: cfg.join_timeout.as_secs(),
        },
        e => e.into(),
    })
}

/// Lower the calling thread to `SCHED_IDLE`: it runs only when a core would otherwise idle.
fn lower_priority() {
    static WARNED: AtomicBool = AtomicBool::new(false);
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: sched_setscheduler on the calling thread (pid 0) with a valid policy and
    // parameter.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) };
    if rc != 0 && !WARNED.swap(true, Ordering::Relaxed) {
        tracing::warn!(
            "cannot lower the priority to SCHED_IDLE ({}); running at normal priority",
            std::io::Error::last_os_error()
        );
    }
}

/// Follow run `cfg.run_id` until it ends (see the module docs); `stop` is raised by
/// SIGINT/SIGTERM.
pub fn follow(cfg: &FollowConfig, stop: &AtomicBool) -> Result<FollowSummary, FollowError> {
    let domain = RunDomain::new(&cfg.run_id)?;
    // No learner joined (stopped meanwhile, or gone past the join timeout): nothing is left
    // behind, neither the curve's file nor this node's records in the run's domain (a
    // resumable run's state stays: `remove_if_unused(false)`).
    let ports = match open_with_retry(&domain, cfg, stop) {
        Ok(Some(ports)) => ports,
        Ok(None) => {
            domain.remove_if_unused(false);
            return Ok(FollowSummary {
                evaluated: 0,
                skipped: 0,
                last_version: None,
                end: FollowEnd::Interrupted,
                rejected: BTreeMap::new(),
            });
        }
        Err(e) => {
            domain.remove_if_unused(false);
            return Err(e);
        }
    };
    let curve = Curve::open(&cfg.run_dir)?;
    tracing::info!(run_id = %cfg.run_id, curve = %curve.path.display(), "following");
    // The learner writes its session token before it creates its services, so it is there.
    let session = read_session_token(&domain)?;
    let mut inbox = Inbox::new(domain.clone(), session);
    let mut f = Follower {
        idle_priority: cfg.idle_priority,
        safety_every: cfg.safety_every.max(1),
        curve,
        last: None,
        last_safety: None,
        held_params: Vec::with_capacity(N_PARAMS),
        evaluated: 0,
        skipped: 0,
        spent_s: 0.0,
    };
    let started = Instant::now();
    let mut learner_seen = Instant::now();
    let mut last_check = Instant::now();
    let end = loop {
        if stop.load(Ordering::Relaxed) {
            break FollowEnd::Interrupted;
        }
        inbox.drain(&ports)?;
        if let Some(v) = inbox.newest.filter(|&v| Some(v) > f.last) {
            let training = inbox.shutdown.is_none();
            // Over the CPU budget while training goes on: wait (the next broadcast or the
            // timeout below), then score the newest version.
            if !training
                || within_budget(f.spent_s, started.elapsed().as_secs_f64(), cfg.cpu_budget)
            {
                let steps = f.curve.index.get(v);
                f.record(&inbox.params, v, steps, "broadcast", training);
                // Take in what arrived meanwhile before waiting again.
                continue;
            }
        }
        f.curve.flush(false)?;
        if inbox.shutdown.is_some() {
            break FollowEnd::Shutdown;
        }
        if last_check.elapsed() >= Duration::from_millis(500) {
            last_check = Instant::now();
            if domain.alive_nodes()?.iter().any(|n| n == LEARNER_NODE) {
                learner_seen = Instant::now();
            } else if learner_seen.elapsed() >= cfg.learner_timeout {
                tracing::warn!("the learner is gone without a shutdown order");
                break FollowEnd::LearnerGone;
            }
        }
        wait_events(&ports.wake, Duration::from_millis(500))?;
    };
    if end != FollowEnd::Interrupted {
        // The shutdown order names the final version; if its weights never arrived, the
        // learner's last checkpoint (written before the order) holds it.
        f.catch_up_from_checkpoint(&cfg.run_dir);
        f.complete_held();
    }
    f.curve.flush(true)?;
    f.curve.file.sync_all().map_err(io_err(&f.curve.path))?;
    let summary = FollowSummary {
        evaluated: f.evaluated,
        skipped: f.skipped,
        last_version: f.last,
        end,
        rejected: inbox
            .rejected
            .nonzero()
            .map(|(k, v)| (k.to_owned(), v))
            .collect(),
    };
    tracing::info!(
        evaluated = summary.evaluated,
        skipped = summary.skipped,
        last_version = ?summary.last_version,
        end = ?summary.end,
        "follower done"
    );
    Ok(summary)
}

/// Run the follower of `cfg` until the run ends or SIGINT/SIGTERM arrives (the signals set
/// the stop flag of [`follow`], so the curve is flushed before it returns): checks `cfg`
/// first ([`FollowError::RunId`], [`FollowError::Setting`]).
pub fn run(cfg: &FollowConfig) -> Result<FollowSummary, FollowError> {
    use std::sync::Arc;
    cfg.validate()?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop)).map_err(FollowError::Signal)?;
    }
    follow(cfg, &stop)
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadgain_protocol::message::{
        LEARNER_SENDER, MAGIC_CONTROL, MAGIC_WEIGHTS, MsgHeader, mode, weights_crc32,
    };
    use quadgain_protocol::transport::{LearnerPorts, create_session_token};

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("qg-follow-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn the_steps_index_reads_only_complete_lines_and_resumes_where_it_stopped() {
        let d = temp_dir("index");
        let mut idx = StepsIndex::new(&d);
        idx.refresh().unwrap(); // no file yet: no error
        assert_eq!(idx.get(0), Some(0));
        assert_eq!(idx.get(1), None);
        let m = d.join("metrics.jsonl");
        std::fs::write(
            &m,
            "{\"policy_version\":1,\"env_steps\":6144,\"x\":1}\nnot json\n{\"policy_version\":2,",
        )
        .unwrap();
        idx.refresh().unwrap();
        assert_eq!(idx.get(1), Some(6144));
        assert_eq!(idx.get(2), None, "a partial line is not read");
        let mut f = OpenOptions::new().append(true).open(&m).unwrap();
        f.write_all(b"\"env_steps\":12288}\n").unwrap();
        idx.refresh().unwrap();
        assert_eq!(idx.get(2), Some(12288));
        std::fs::remove_dir_all(&d).ok();
    }

    fn line(v: u64) -> CurveLine {
        CurveLine {
            policy_version: v,
            env_steps: None,
            source: "broadcast".into(),
            skipped_before: 0,
            eval_s: 0.0,
            trajectories: Vec::new(),
            safety_diverged: 0,
            safety_steps: 80,
        }
    }

    #[test]
    fn curve_lines_wait_for_their_steps_and_keep_version_order() {
        let d = temp_dir("curve");
        let mut c = Curve::open(&d).unwrap();
        c.pending.extend([line(0), line(1), line(2)]);
        std::fs::write(
            d.join("metrics.jsonl"),
            "{\"policy_version\":2,\"env_steps\":20}\n",
        )
        .unwrap();
        c.flush(false).unwrap();
        let read = || -> Vec<CurveLine> {
            std::fs::read_to_string(RunDir::new(&d).eval_curve())
                .unwrap()
                .lines()
                .map(|l| serde_json::from_str(l).unwrap())
                .collect()
        };
        // Version 0 has no update (0 steps); 1 is not in metrics yet, so 2 waits behind it.
        assert_eq!(read().len(), 1);
        assert_eq!(read()[0].env_steps, Some(0));
        c.flush(true).unwrap();
        let got = read();
        assert_eq!(
            got.iter()
                .map(|l| (l.policy_version, l.env_steps))
                .collect::<Vec<_>>(),
            [(0, Some(0)), (1, None), (2, Some(20))]
        );
        // A resumed run's follower opens the curve again and scores the checkpoint's version
        // (2) once more: the file keeps one line per version; a newer one is appended.
        drop(c);
        let mut again = Curve::open(&d).unwrap();
        again.pending.extend([line(2), line(3)]);
        again.flush(true).unwrap();
        let versions: Vec<u64> = read().iter().map(|l| l.policy_version).collect();
        assert_eq!(versions, [0, 1, 2, 3]);
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn the_cpu_budget_accrues_with_time_and_one_means_none() {
        // 5 % of one core: 50 ms of scoring is allowed after 1 s, not after 0.9 s.
        assert!(within_budget(0.05, 1.0, 0.05));
        assert!(!within_budget(0.05, 0.9, 0.05));
        // Over budget now, within it again once time has passed.
        assert!(!within_budget(0.2, 2.0, 0.05));
        assert!(within_budget(0.2, 4.0, 0.05));
        // The first scoring (nothing spent) is always allowed; 1 is no budget at all.
        assert!(within_budget(0.0, 0.0, 0.05));
        assert!(within_budget(100.0, 1.0, 1.0));
    }

    #[test]
    fn the_safety_envelope_is_flown_every_n_versions_and_for_the_final_one() {
        // Versions 0..=12 scored during training with safety_every = 5, then the run ends:
        // the envelope is flown for 0, 5, 10 and (after the end) 12, the final version.
        let d = temp_dir("cadence");
        let mut f = Follower {
            idle_priority: false,
            safety_every: 5,
            curve: Curve::open(&d).unwrap(),
            last: None,
            last_safety: None,
            held_params: Vec::new(),
            evaluated: 0,
            skipped: 0,
            spent_s: 0.0,
        };
        let params = |v: u64| vec![0.0005 * v as f32; N_PARAMS];
        for v in 0..=12 {
            f.record(&params(v), v, Some(100 * v), "broadcast", true);
            f.curve.flush(false).unwrap();
            // The newest line waits while it lacks its envelope (it may be the final one).
            assert_eq!(f.curve.pending.len(), usize::from(v % 5 != 0), "v{v}");
        }
        f.complete_held();
        f.curve.flush(true).unwrap();
        let lines: Vec<CurveLine> = std::fs::read_to_string(RunDir::new(&d).eval_curve())
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        let flown: Vec<u64> = lines
            .iter()
            .filter(|l| l.safety_steps == 80)
            .map(|l| l.policy_version)
            .collect();
        assert_eq!(flown, [0, 5, 10, 12]);
        assert_eq!(lines.len(), 13);
        assert!(
            lines
                .iter()
                .all(|l| l.safety_steps == 80 || (l.safety_steps == 0 && l.safety_diverged == 0))
        );
        // The completed final line is what a full scoring of its weights gives.
        let (want, diverged, _) = score(&params(12), true);
        let want: Vec<TrajectoryScore> =
            serde_json::from_str(&serde_json::to_string(&want).unwrap()).unwrap();
        assert_eq!(lines[12].trajectories, want);
        assert_eq!(Some(lines[12].safety_diverged), diverged);
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn follows_broadcasts_to_the_shutdown_and_rejects_foreign_weights() {
        // A learner's ports in this process: broadcast versions 0, 1, 2, one foreign message,
        // then shutdown at version 2.
        let id = format!("unit-follow-{}", std::process::id());
        let d = temp_dir("inproc");
        let domain = RunDomain::new(&id).unwrap();
        let session = create_session_token(&domain).unwrap();
        let learner = LearnerPorts::create(&domain, N_PARAMS).unwrap();
        std::fs::write(
            d.join("metrics.jsonl"),
            "{\"policy_version\":1,\"env_steps\":100}\n{\"policy_version\":2,\"env_steps\":200}\n",
        )
        .unwrap();
        let cfg = FollowConfig {
            idle_priority: false,
            ..FollowConfig::new(&id, &d)
        };
        let stop = AtomicBool::new(false);
        let publish = |version: u64, key: u64, session: u64, seq: u64| {
            learner.update_broadcast_connections().unwrap();
            let params = vec![0.001 * version as f32; N_PARAMS];
            let mut s = learner.weights.loan_slice(N_PARAMS).unwrap();
            s.payload_mut().copy_from_slice(&params);
            *s.user_header_mut() = WeightsHeader {
                msg: MsgHeader::new(MAGIC_WEIGHTS, key, session, LEARNER_SENDER, version, seq),
                layout_id: LAYOUT_ID,
                n_params: N_PARAMS as u32,
                crc32: weights_crc32(&params),
            };
            s.send().unwrap();
            learner.wake_actors.notify().unwrap();
        };
        let control = |state: u32, version: u64, seq: u64| {
            let msg = ControlMsg {
                msg: MsgHeader::new(
                    MAGIC_CONTROL,
                    domain.key(),
                    session,
                    LEARNER_SENDER,
                    version,
                    seq,
                ),
                state,
                mode: mode::SYNC,
                seed: 0,
                n_steps: 100,
                n_params: N_PARAMS as u32,
                layout_id: LAYOUT_ID,
                total_steps: 200,
                roster: Default::default(),
                contract: quadgain_protocol::contract::RunContract::default().to_wire(),
            };
            learner.control.send_copy(msg).unwrap();
            learner.wake_actors.notify().unwrap();
        };
        let summary = std::thread::scope(|s| {
            let h = s.spawn(|| follow(&cfg, &stop));
            // Let the follower attach before anything is sent (history reaches it anyway
            // through update_broadcast_connections).
            std::thread::sleep(Duration::from_millis(500));
            control(run_state::RUNNING, 0, 0);
            publish(0, domain.key(), session, 0);
            std::thread::sleep(Duration::from_millis(300));
            publish(1, domain.key() ^ 1, session, 1); // foreign run: rejected
            std::thread::sleep(Duration::from_millis(300));
            publish(1, domain.key(), session ^ 1, 2); // another session: rejected
            std::thread::sleep(Duration::from_millis(300));
            publish(2, domain.key(), session, 3);
            std::thread::sleep(Duration::from_millis(300));
            control(run_state::SHUTDOWN, 2, 1);
            h.join().unwrap()
        })
        .unwrap();
        assert_eq!(summary.end, FollowEnd::Shutdown);
        assert_eq!(summary.last_version, Some(2));
        assert_eq!(summary.rejected.get("foreign_run"), Some(&1));
        assert_eq!(summary.rejected.get("bad_session"), Some(&1));
        std::fs::remove_file(domain.session_token_path()).ok();
        let lines: Vec<CurveLine> = std::fs::read_to_string(RunDir::new(&d).eval_curve())
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        let got: Vec<_> = lines
            .iter()
            .map(|l| (l.policy_version, l.env_steps, l.skipped_before))
            .collect();
        assert_eq!(got, [(0, Some(0), 0), (2, Some(200), 1)]);
        assert_eq!(summary.skipped, 1);
        // Version 2's score is the one of a direct evaluation of its weights (compared through
        // the same JSON text: serde_json's parser may round the last bit).
        let (want, diverged, _) = score(&vec![0.002; N_PARAMS], true);
        let want: Vec<TrajectoryScore> =
            serde_json::from_str(&serde_json::to_string(&want).unwrap()).unwrap();
        assert_eq!(lines[1].trajectories, want);
        assert_eq!(Some(lines[1].safety_diverged), diverged);
        // Both lines have their envelope: version 0 is the first, 2 the final one.
        assert_eq!(lines[0].safety_steps, 80);
        assert_eq!(lines[1].safety_steps, 80);
        std::fs::remove_dir_all(&d).ok();
        // The follower's node is gone with it; the learner's goes now: nothing may stay.
        drop(learner);
        assert!(domain.remove_if_unused(true));
        assert!(!domain.root_dir().exists());
    }
}
