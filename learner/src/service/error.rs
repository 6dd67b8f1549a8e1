//! Why the learner stopped early.

use std::path::Path;

use quadgain_protocol::checkpoint::CheckpointError;
use quadgain_protocol::lock::LockError;
use quadgain_protocol::transport::TransportError;

use crate::ppo::PpoError;

/// Why the learner stopped early.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// iceoryx2 failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A checkpoint could not be written or read.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The PPO state could not be built.
    #[error(transparent)]
    Ppo(#[from] PpoError),
    /// A file of the run directory could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A port operation failed.
    #[error("iceoryx2: {0}")]
    Port(String),
    /// Another live learner serves this run id: nothing of the live run was touched.
    #[error(
        "run {run_id:?} is already served by a live learner{}; this one touched nothing of it \
         (pick another --run-id, or stop that learner first)",
        .holder.map_or_else(String::new, |p| format!(" (pid {p})"))
    )]
    AlreadyServed {
        /// The run.
        run_id: String,
        /// The live learner's pid, as its lock file says.
        holder: Option<u32>,
    },
    /// Another live run (its launcher or learner) uses this run directory: nothing in it was
    /// touched.
    #[error(
        "run directory {run_dir} is in use by a live run{}; this learner touched nothing in it \
         (wait for that run or stop it, or pick another --run-dir)",
        .holder.map_or_else(String::new, |p| format!(" (pid {p})"))
    )]
    RunDirInUse {
        /// The run directory.
        run_dir: String,
        /// A live holder's pid, as the lock file names it.
        holder: Option<u32>,
    },
    /// A new run into a directory that already holds one (started, checkpoint or not).
    #[error(
        "{run_dir} already holds a run ({found} exists); resume it with --resume or pick \
         another --run-dir"
    )]
    RunExists {
        /// The run directory.
        run_dir: String,
        /// The file that shows it.
        found: String,
    },
    /// `--resume` of a run that already reached its total: nothing to do, nothing changed.
    #[error(
        "{run_dir}: the run is already complete ({updates} updates, {env_steps} env steps); \
         nothing to resume, nothing changed"
    )]
    RunComplete {
        /// The run directory.
        run_dir: String,
        /// Updates its latest checkpoint holds.
        updates: u64,
        /// Environment steps its latest checkpoint holds.
        env_steps: u64,
    },
    /// The run's learner lock could not be taken.
    #[error(transparent)]
    Lock(LockError),
    /// The checkpoint's learner resume state does not decode.
    #[error("--resume: {path}: the learner's resume state does not decode: {reason}")]
    BadResumeState {
        /// The checkpoint.
        path: String,
        /// The decoder's complaint.
        reason: String,
    },
    /// Nothing to resume from.
    #[error("--resume: no checkpoint at {0}")]
    NothingToResume(String),
    /// `--resume` of a run whose `latest.ckpt` is gone although its other files record
    /// updates ([`RunDir::updates_on_record`](quadgain_protocol::run_dir::RunDir::updates_on_record)):
    /// started again, those updates would be lost. Nothing was changed.
    #[error(
        "--resume: {latest} is missing, but the run records {updates} update(s) \
         (metrics.jsonl, numbered checkpoints); nothing was changed. Put it back (a numbered \
         checkpoint copied to latest.ckpt resumes from its update) or start a new run elsewhere"
    )]
    CheckpointLost {
        /// The missing checkpoint.
        latest: String,
        /// Updates the run's other files record.
        updates: u64,
    },
    /// Stopped by SIGINT/SIGTERM; the latest checkpoint is resumable.
    #[error("interrupted after {updates} updates ({env_steps} env steps); resume with --resume")]
    Interrupted {
        /// Updates done.
        updates: u64,
        /// Environment steps consumed.
        env_steps: u64,
    },
}

pub(super) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> LearnerError + '_ {
    move |source| LearnerError::Io {
        path: path.display().to_string(),
        source,
    }
}
