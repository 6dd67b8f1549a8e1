//! The learner process: owns a run's iceoryx2 services, gathers and validates fragments from
//! the actors alive, runs PPO on them, broadcasts new weights, writes checkpoints and metrics.
//!
//! [`run_learner`] is the pipeline: prepare the run directory, start or resume the PPO state,
//! open the transport, announce the run, train, finish.

mod broadcast;
mod error;
mod finish;
mod ledger;
mod members;
mod metrics;
mod roster;
mod states;
mod summary;
mod training;

use std::collections::BTreeMap;
use std::fs::{self, File, OpenOptions};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use quadgain_protocol::checkpoint::Checkpoint;
use quadgain_protocol::contract::ContractWire;
use quadgain_protocol::layout::N_PARAMS;
use quadgain_protocol::lock::{ExclusiveLock, LockError};
use quadgain_protocol::message::{RejectCounters, StepRecord, run_state};
use quadgain_protocol::mlp::ForwardScratch;
use quadgain_protocol::run_dir::RunDir;
use quadgain_protocol::transport::{LearnerPorts, RunDomain, create_session_token};

pub use self::error::LearnerError;
use self::error::io_err;
pub use self::ledger::LedgerRow;
use self::metrics::truncate_metrics;
use self::roster::{Fragment, Member};
use self::states::decode_stats;
pub use self::summary::LearnerSummary;
use crate::breakdown::Breakdown;
use crate::ckpt_writer::CheckpointWriter;
use crate::ppo::{Ppo, PpoError};
use crate::rollout_buffer::RolloutBuffer;
use crate::run_config::RunConfig;
use crate::stats::EpisodeStats;

/// The target of every log line of the learner's service, whichever submodule writes it (the
/// module path it had as one file, so log lines and `RUST_LOG` filters stay as they were).
const LOG_TARGET: &str = module_path!();

/// Everything the learner process needs to run.
#[derive(Debug, Clone)]
pub struct LearnerOptions {
    /// Run id (names the iceoryx2 domain).
    pub run_id: String,
    /// Run directory: config, checkpoints, metrics.
    pub run_dir: PathBuf,
    /// The resolved configuration.
    pub config: RunConfig,
    /// Continue from `run_dir/checkpoints/latest.ckpt`.
    pub resume: bool,
    /// The run directory's lock as the launcher took it and handed it down (an inherited
    /// descriptor of `run_dir/run.lock`); `None`: the learner takes the lock itself.
    pub run_dir_lock_fd: Option<i32>,
    /// The live progress line to draw on stderr (the caller's, so its logger can print above
    /// it), or `None` for none.
    pub progress: Option<indicatif::ProgressBar>,
    /// When the process started (for the start-up share of the time breakdown).
    pub started: Instant,
}

struct Learner {
    opts: LearnerOptions,
    domain: RunDomain,
    ports: LearnerPorts,
    ppo: Ppo,
    env_steps: u64,
    stats: EpisodeStats,
    roster: BTreeMap<u32, Member>,
    /// Sync mode: the fragment an actor delivered for the current version before it died, by
    /// actor id; trained on in its round like a member's (see [`Learner::forget`]).
    orphans: BTreeMap<u32, Fragment>,
    rejected: RejectCounters,
    fragments_accepted: u64,
    fragments_rejected: u64,
    fragments_trained: u64,
    fragments_dropped: u64,
    fragments_after_end: u64,
    fragments_duplicate: u64,
    checkpoints_failed: u64,
    fragments_stale: u64,
    sequence_gaps: u64,
    /// The run's session token (this incarnation's), stamped into and expected in every header.
    session: u64,
    /// The run's contract as every control message carries it; its fingerprint is expected in
    /// every fragment.
    contract: ContractWire,
    weights_seq: u64,
    control_seq: u64,
    scratch: ForwardScratch<f32>,
    buffer: Option<RolloutBuffer>,
    metrics: File,
    start: Instant,
    pool: Vec<Vec<StepRecord>>,
    /// Environments an update waits for: `ppo.n_envs` at the start, lowered when an actor
    /// dies, raised when more join; see [`Learner::ready`].
    expected_envs: usize,
    /// When the roster last changed.
    roster_changed: Instant,
    /// Whether the control message carries the current roster.
    roster_published: bool,
    /// Members dropped for stalling.
    actors_stalled: u64,
    /// Where the time goes.
    times: Breakdown,
    /// Writes checkpoints off the training thread (taken at the end to flush it).
    ckpt_writer: Option<CheckpointWriter>,
    /// TensorBoard events of the same scalars as `metrics.jsonl` (never fails the run).
    tb: crate::tensorboard::TbWriter,
    /// With `--resume`: updates the previous incarnation had done past its last checkpoint.
    updates_lost_at_resume: u64,
    /// The actors' newest states (each sent before its fragment).
    actor_states: states::ActorStates,
    /// What became of every fragment, per actor incarnation.
    ledger: ledger::Ledger,
    /// `(actor id, seq)` of the fragments the last update trained on: their states go into
    /// its checkpoint.
    last_round: Vec<(u32, u64)>,
}

/// Run the learner until the run's total steps are consumed (Ok), `stop` is raised
/// (Err(Interrupted)) or something fails.
pub fn run_learner(
    opts: LearnerOptions,
    stop: Arc<AtomicBool>,
) -> Result<LearnerSummary, LearnerError> {
    // Held until this function returns: no second learner of this run id starts meanwhile.
    let domain = RunDomain::new(&opts.run_id)?;
    let lock = lock_run(&opts, &domain)?;
    // Held until this function returns too (and, handed down by the launcher, by it as well):
    // no other run writes into this run directory meanwhile.
    let _run_dir_lock = match lock_run_dir(&opts) {
        Ok(l) => l,
        Err(e) => {
            release_unused_lock(&domain, lock);
            return Err(e);
        }
    };
    let (start, transport) = match prepare_run_dir(&opts)
        .and_then(|()| start_or_resume(&opts))
        .and_then(|start| {
            let transport = open_transport(domain.clone(), &start)?;
            Ok((start, transport))
        }) {
        Ok(started) => started,
        Err(e) => {
            release_unused_lock(&domain, lock);
            return Err(e);
        }
    };
    let mut l = Learner::new(opts, start, transport)?;
    l.announce()?;
    let bar = l.progress_bar();
    let end = l.train(&stop, &bar)?;
    bar.finish_and_clear();
    l.finish(end)
}

/// Step 0: the run id's learner lock, before anything of the run is touched (a second start
/// of a live run used to replace its session token and remove its sampler positions).
fn lock_run(opts: &LearnerOptions, domain: &RunDomain) -> Result<ExclusiveLock, LearnerError> {
    domain.lock_learner().map_err(|e| match e {
        LockError::Held { holder, .. } => LearnerError::AlreadyServed {
            run_id: opts.run_id.clone(),
            holder,
        },
        e => LearnerError::Lock(e),
    })
}

/// A learner that fails before its services exist leaves no trace of its lock: the lock file
/// goes (while still held, so no other learner can be holding it), and the run's root with it
/// if nothing else is there (a resumable run's token and sampler positions stay).
fn release_unused_lock(domain: &RunDomain, lock: ExclusiveLock) {
    let _ = fs::remove_file(lock.path());
    drop(lock);
    let _ = fs::remove_dir(domain.root_dir());
}

/// Step 0b: the run directory's lock (`run.lock`), before anything in the directory is
/// written: the one the launcher handed down, checked to be that file and held, or taken here
/// (a learner started on its own). A directory another live run uses is refused, naming its
/// pid; `--resume` of a directory that does not exist creates nothing.
fn lock_run_dir(opts: &LearnerOptions) -> Result<ExclusiveLock, LearnerError> {
    let dir = RunDir::new(&opts.run_dir);
    let path = dir.run_lock();
    let in_use = |e| match e {
        LockError::Held { holder, .. } => LearnerError::RunDirInUse {
            run_dir: opts.run_dir.display().to_string(),
            holder,
        },
        e => LearnerError::Lock(e),
    };
    if let Some(fd) = opts.run_dir_lock_fd {
        return ExclusiveLock::inherit(fd, &path).map_err(in_use);
    }
    if opts.resume && !opts.run_dir.is_dir() {
        return Err(LearnerError::NothingToResume(
            dir.latest_checkpoint().display().to_string(),
        ));
    }
    fs::create_dir_all(&opts.run_dir).map_err(io_err(&opts.run_dir))?;
    let mut lock = ExclusiveLock::try_lock(&path).map_err(in_use)?;
    lock.record_holder().map_err(LearnerError::Lock)?;
    Ok(lock)
}

/// Step 1: the run directory with its checkpoint directory, and the resolved configuration in
/// it (left untouched when it already says the same: the launcher wrote it). A new run into a
/// directory that holds one, and `--resume` of a run that is complete, are refused before
/// anything is written.
fn prepare_run_dir(opts: &LearnerOptions) -> Result<(), LearnerError> {
    let run_dir = &opts.run_dir;
    let dir = RunDir::new(run_dir);
    // A new run started on its own must not overwrite another (the launcher checked this
    // under the lock it handed down, and has written config.toml itself).
    if !opts.resume
        && opts.run_dir_lock_fd.is_none()
        && let Some(found) = dir.existing_run_file()
    {
        return Err(LearnerError::RunExists {
            run_dir: run_dir.display().to_string(),
            found: found.display().to_string(),
        });
    }
    if opts.resume && dir.latest_checkpoint().exists() {
        let header = Checkpoint::load(&dir.latest_checkpoint())?.header;
        if header.env_steps >= opts.config.ppo.total_timesteps {
            return Err(LearnerError::RunComplete {
                run_dir: run_dir.display().to_string(),
                updates: header.update_index,
                env_steps: header.env_steps,
            });
        }
    }
    fs::create_dir_all(dir.checkpoints()).map_err(io_err(run_dir))?;
    // Under the run directory's lock no other writer is there: what a killed one left goes.
    let stale = quadgain_protocol::checkpoint::remove_temp_files(&dir.checkpoints())
        + quadgain_protocol::checkpoint::remove_temp_files(run_dir);
    if stale > 0 {
        tracing::info!(files = stale, "removed temporary files a killed run left");
    }
    let cfg_path = dir.config();
    let text = opts.config.to_toml();
    if fs::read(&cfg_path).ok().as_deref() != Some(text.as_bytes()) {
        fs::write(&cfg_path, text).map_err(io_err(&cfg_path))?;
    }
    Ok(())
}

/// Where training starts: a new PPO state or the latest checkpoint's.
struct Start {
    ppo: Ppo,
    env_steps: u64,
    /// The episode statistics as they stood at the checkpoint (new ones for a new run).
    stats: EpisodeStats,
    /// The actors' states at the checkpoint, for them to continue from.
    actors: Vec<quadgain_protocol::checkpoint::ActorSnapshot>,
    /// Training starts at update 0 (a new run, or one stopped before its first checkpoint).
    fresh: bool,
    /// Updates the previous incarnation had done past its last checkpoint (redone).
    updates_lost: u64,
}

/// Step 2: a new PPO state, or with `--resume` the latest checkpoint's (and `metrics.jsonl`
/// trimmed to it).
fn start_or_resume(opts: &LearnerOptions) -> Result<Start, LearnerError> {
    let dir = RunDir::new(&opts.run_dir);
    let mut updates_lost = 0;
    let mut stats = EpisodeStats::new();
    let mut actors = Vec::new();
    let latest = dir.latest_checkpoint();
    // A run stopped before its first checkpoint (its config.toml written, no update saved)
    // resumes from update 0: exactly a new run with its saved configuration. One whose files
    // record later updates lost its checkpoint instead, and is refused.
    if let Some(updates) = dir.lost_checkpoint().filter(|_| opts.resume) {
        return Err(LearnerError::CheckpointLost {
            latest: latest.display().to_string(),
            updates,
        });
    }
    let fresh = opts.resume && !latest.exists() && dir.config().exists();
    if fresh {
        truncate_metrics(&dir.metrics(), 0)?;
        tracing::info!(
            "no checkpoint yet ({}): the run starts again from update 0 with its configuration",
            latest.display()
        );
    }
    let (ppo, env_steps) = if opts.resume && !fresh {
        if !latest.exists() {
            return Err(LearnerError::NothingToResume(latest.display().to_string()));
        }
        let ckpt = Checkpoint::load(&latest)?;
        let ppo = Ppo::from_checkpoint(&ckpt)?;
        let u = ckpt.header.update_index;
        // A run killed between its two writes (by an older build, which wrote `latest` first)
        // lacks the numbered copy of its latest update: made now, byte for byte.
        let numbered = dir.numbered_checkpoint(u);
        if u > 0 && u.is_multiple_of(opts.config.run.checkpoint_every) && !numbered.exists() {
            ckpt.save(&numbered)?;
        }
        if !ckpt.resume.learner.is_empty() {
            stats = decode_stats(&ckpt.resume.learner, &latest)?;
        }
        actors = ckpt.resume.actors;
        // metrics.jsonl says how far the previous incarnation got; the updates past the
        // checkpoint are redone, so their lines go (and a line torn by a crash).
        let last = truncate_metrics(&dir.metrics(), u)?;
        updates_lost = last.saturating_sub(u);
        tracing::info!(
            updates = u,
            env_steps = ckpt.header.env_steps,
            lost_updates = updates_lost,
            "resumed from update {u} at env step {} ({}); lost {updates_lost} update(s) done \
             after that checkpoint; the update in progress at the stop is collected anew",
            ckpt.header.env_steps,
            latest.display()
        );
        (ppo, ckpt.header.env_steps)
    } else {
        let ppo = Ppo::new(opts.config.ppo.clone()).map_err(PpoError::from)?;
        (ppo, 0)
    };
    let mut ppo = ppo;
    ppo.set_threads(opts.config.update_threads());
    if opts.resume && actors.is_empty() {
        tracing::warn!(
            "the checkpoint holds no actor states (written by an older build, or no actor's \
             state arrived): the actors start new episodes, so this resume is not bit-exact"
        );
    }
    Ok(Start {
        ppo,
        env_steps,
        stats,
        actors,
        updates_lost,
        fresh: !opts.resume || fresh,
    })
}

/// The run's iceoryx2 side as this incarnation owns it.
struct Transport {
    domain: RunDomain,
    session: u64,
    ports: LearnerPorts,
}

/// Step 3: the run's domain cleaned of a crashed run's leftovers, a new session token, and the
/// services.
fn open_transport(domain: RunDomain, start: &Start) -> Result<Transport, LearnerError> {
    let actors = &start.actors;
    // A crashed earlier run with this id may have left resources: dead nodes' ports, and
    // services its learner was killed while making (which would fail every open).
    match domain.remove_abandoned_services() {
        Ok(gone) => {
            for path in gone {
                tracing::warn!(
                    path = %path.display(),
                    "removed a service a killed learner had not finished making"
                );
            }
        }
        Err(e) => tracing::warn!("cannot clean a crashed run's leftovers: {e}"),
    }
    if start.fresh {
        // A run that starts at update 0 has its actors start their sampler streams from the
        // seed, whatever an earlier run (or incarnation) with this id left.
        domain.remove_sampler_files();
    }
    // A new token for every incarnation, before the services exist (actors read it once they
    // open them): processes of an earlier incarnation are rejected from now on.
    let session = create_session_token(&domain)?;
    tracing::info!(
        path = %domain.session_token_path().display(),
        "session token written (owner-only)"
    );
    // The checkpoint's actor states, for this incarnation's actors to continue from exactly.
    domain
        .write_resume_files(session, actors)
        .map_err(|e| LearnerError::Port(format!("resume files: {e}")))?;
    let ports = LearnerPorts::create(&domain, N_PARAMS)?;
    Ok(Transport {
        domain,
        session,
        ports,
    })
}

impl Learner {
    /// Step 4: the learner with its metrics file, contract, checkpoint writer and TensorBoard
    /// writer.
    fn new(opts: LearnerOptions, start: Start, transport: Transport) -> Result<Self, LearnerError> {
        let run_dir = opts.run_dir.clone();
        let metrics_path = RunDir::new(&run_dir).metrics();
        let metrics = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&metrics_path)
            .map_err(io_err(&metrics_path))?;

        // What every actor flies and records with; it reaches them in every control message.
        let contract = opts.config.contract();
        tracing::info!(
            plant = contract.env.plant.name(),
            task = contract.env.task.name(),
            reward = contract.env.reward.name(),
            fingerprint = format!("{:016x}", contract.fingerprint()),
            "run contract"
        );
        let Transport {
            domain,
            session,
            ports,
        } = transport;
        Ok(Self {
            contract: contract.to_wire(),
            opts,
            domain,
            ports,
            ppo: start.ppo,
            env_steps: start.env_steps,
            stats: start.stats,
            roster: BTreeMap::new(),
            orphans: BTreeMap::new(),
            rejected: RejectCounters::default(),
            fragments_accepted: 0,
            fragments_rejected: 0,
            fragments_trained: 0,
            fragments_dropped: 0,
            fragments_after_end: 0,
            fragments_duplicate: 0,
            checkpoints_failed: 0,
            fragments_stale: 0,
            sequence_gaps: 0,
            session,
            weights_seq: 0,
            control_seq: 0,
            scratch: ForwardScratch::new(),
            buffer: None,
            metrics,
            start: Instant::now(),
            pool: Vec::new(),
            expected_envs: 0,
            roster_changed: Instant::now(),
            roster_published: false,
            actors_stalled: 0,
            times: Breakdown::default(),
            ckpt_writer: Some(CheckpointWriter::start().map_err(io_err(&run_dir))?),
            tb: crate::tensorboard::TbWriter::create(&run_dir),
            updates_lost_at_resume: start.updates_lost,
            actor_states: states::ActorStates::default(),
            ledger: ledger::Ledger::default(),
            last_round: Vec::new(),
        })
    }

    /// Step 5: the run's control message and initial weights to the actors.
    fn announce(&mut self) -> Result<(), LearnerError> {
        self.expected_envs = self.opts.config.ppo.n_envs;
        self.publish_control(run_state::RUNNING)?;
        self.publish_weights()?;
        self.times.startup_s = self.opts.started.elapsed().as_secs_f64();
        tracing::info!(
            run_id = %self.opts.run_id,
            mode = ?self.opts.config.run.mode,
            total_steps = self.opts.config.ppo.total_timesteps,
            "learner ready; waiting for actors"
        );
        Ok(())
    }

    /// The live progress line (the caller's, or a hidden one), at the steps done so far.
    fn progress_bar(&self) -> indicatif::ProgressBar {
        let bar = match &self.opts.progress {
            Some(bar) => {
                // The planned steps: the total rounded up to whole updates of ppo.n_envs ×
                // n_steps.
                let c = &self.opts.config.ppo;
                bar.set_length(c.n_updates() * c.rollout_size() as u64);
                bar.clone()
            }
            None => indicatif::ProgressBar::hidden(),
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} steps ({rate}) {msg}",
            )
            .expect("the progress template is a valid constant")
            // Whole steps per second, not indicatif's four decimals.
            .with_key(
                "rate",
                |s: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                    let _ = write!(w, "{}/s", indicatif::HumanCount(s.per_sec() as u64));
                },
            ),
        );
        bar.set_position(self.env_steps);
        // A resume's steps so far were not made now: the rate counts from here (and the
        // line is drawn only from here, so no frame shows the jump as a rate).
        bar.reset_eta();
        if self.opts.progress.is_some() {
            bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        }
        bar
    }
}
