//! The iceoryx2 services of one run, isolated per run id, and the ports each process opens.
//!
//! A run lives in its own iceoryx2 domain: a [`Config`] whose `global.prefix` and short
//! `global.root_path` are derived from the run id, so two runs on one host share no shared-memory
//! segment, node record or event socket. Inside that domain:
//!
//! | service | pattern | direction | what |
//! |---|---|---|---|
//! | `fragments` | pub/sub `[StepRecord]` + [`FragmentHeader`] | actors → learner | trajectory fragments |
//! | `members` | pub/sub [`MemberMsg`] | actors → learner | join / leave |
//! | `states` | pub/sub `[u8]` + [`StateHeader`] | actors → learner | an actor's whole state before each fragment (kept with the checkpoint) |
//! | `weights` | pub/sub `[f32]` + [`WeightsHeader`], history 1 | learner → actors | newest policy |
//! | `control` | pub/sub [`ControlMsg`], history 1 | learner → actors | run settings, shutdown |
//! | `wake_learner` | event | actors → learner | "a fragment or member message is waiting" |
//! | `wake_actors` | event | learner → actors | "new weights or control are waiting" |
//!
//! Every receiver blocks on its event listener with a timeout (no polling). Fragments use
//! no safe-overflow and `DiscardData`, so a full buffer is an error the sender sees, never a
//! silent loss; the application's flow control keeps at most two fragments per actor in flight.
//!
//! The run's root directory (`<runtime dir>/<key>/`, mode 0700, in the user's own runtime
//! directory: [`crate::runtime_dir`]) also holds the **session token** the learner makes at
//! start ([`create_session_token`]); every subscriber of the run (actors, a live evaluator) reads
//! it with [`read_session_token`] and stamps it into every header. The domain's shared-memory
//! prefix is derived from the run key under the runtime directory's secret, so another user
//! can neither predict nor pre-create a run's names in `/dev/shm`.

use core::time::Duration;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::PathBuf;

use iceoryx2::node::NodeView;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use crate::lock::{ExclusiveLock, LockError};
use crate::message::{
    ControlMsg, FragmentHeader, MemberMsg, StateHeader, StepRecord, WeightsHeader, run_key,
};
use crate::private_fs::{self, PrivateError};
use crate::runtime_dir::{self, RuntimeDirError};

/// File name of the run's learner lock in its root ([`RunDomain::lock_learner`]).
pub const LEARNER_LOCK: &str = "learner.lock";

/// Largest number of actor processes on one host (each subscribes to the weights, whose
/// publisher sizes its memory by its subscribers). A run across hosts has up to
/// [`crate::message::MAX_ACTOR_ID`] actors: [`SENDERS`].
pub const MAX_ACTORS: usize = 64;
/// Extra ports for tools beside the actors (a live evaluator, a test publisher).
const EXTRA_PORTS: usize = 4;
/// Senders of fragments, states and membership a run's services take: every actor of the run,
/// on any host (the learner host's bridge sends for each remote actor through a node of its
/// own, [`SenderPorts`]), plus tools. A sender costs the learner nothing until it exists.
pub const SENDERS: usize = crate::message::MAX_ACTOR_ID as usize + EXTRA_PORTS;
/// Fragments that may wait per actor connection (flow control keeps it at 2).
const FRAGMENT_BUFFER: usize = 4;

/// The ipc service flavour used everywhere (ports stay in their thread).
pub type Ipc = ipc::Service;
/// Publisher of trajectory fragments.
pub type FragmentPublisher = Publisher<Ipc, [StepRecord], FragmentHeader>;
/// Subscriber of trajectory fragments.
pub type FragmentSubscriber = Subscriber<Ipc, [StepRecord], FragmentHeader>;
/// Publisher of actor states.
pub type StatePublisher = Publisher<Ipc, [u8], StateHeader>;
/// Subscriber of actor states.
pub type StateSubscriber = Subscriber<Ipc, [u8], StateHeader>;
/// Publisher of weights.
pub type WeightsPublisher = Publisher<Ipc, [f32], WeightsHeader>;
/// Subscriber of weights.
pub type WeightsSubscriber = Subscriber<Ipc, [f32], WeightsHeader>;
/// Publisher of control messages.
pub type ControlPublisher = Publisher<Ipc, ControlMsg, ()>;
/// Subscriber of control messages.
pub type ControlSubscriber = Subscriber<Ipc, ControlMsg, ()>;
/// Publisher of membership messages.
pub type MemberPublisher = Publisher<Ipc, MemberMsg, ()>;
/// Subscriber of membership messages.
pub type MemberSubscriber = Subscriber<Ipc, MemberMsg, ()>;

/// Errors of opening a run's transport.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The run id has characters or a length iceoryx2 names cannot hold.
    #[error(
        "run id {0:?} is invalid: use 1 to 64 characters from A-Z a-z 0-9 . _ - (it names the run's shared-memory resources)"
    )]
    BadRunId(String),
    /// iceoryx2 refused an operation.
    #[error("iceoryx2: {what}: {detail}")]
    Ipc {
        /// What was being done.
        what: &'static str,
        /// iceoryx2's error, formatted.
        detail: String,
    },
    /// The user's runtime directory (that holds the run roots) is missing, unsafe or unusable.
    #[error(transparent)]
    RuntimeDir(#[from] RuntimeDirError),
    /// The run's root directory is not trustworthy or cannot be made.
    #[error("run root: {0}")]
    Root(#[from] PrivateError),
    /// The session token file could not be made or read, or is not trustworthy.
    #[error("session token {path}: {detail}")]
    Session {
        /// The token file.
        path: String,
        /// What is wrong.
        detail: String,
    },
}

/// Why the learner's services of a run could not be opened (by an actor or a follower).
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// Making the node or a port failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The run's services do not exist: no learner of this user serves this run id (yet).
    #[error(
        "no learner serves run {run_id:?} for this user (uid {uid}; runs are private to the \
         user who starts them, in {runtime}); start the learner first, as this user"
    )]
    NoLearner {
        /// The run.
        run_id: String,
        /// The effective user looking for it.
        uid: u32,
        /// The runtime directory searched.
        runtime: String,
    },
    /// A service exists with another message type, layout or pattern: the learner was built
    /// from another version of the protocol than this process.
    #[error(
        "run {run_id:?} is served, but its {service:?} service has another message layout or \
         type than this build (protocol version {version}; iceoryx2: {detail}): the learner and \
         this process come from different builds — rebuild both from one checkout",
        version = crate::message::PROTOCOL_VERSION
    )]
    Incompatible {
        /// The run.
        run_id: String,
        /// The service's short name, e.g. `fragments`.
        service: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
    /// The service's shared memory is not accessible to this user.
    #[error(
        "run {run_id:?} belongs to another user: its {service:?} service is not accessible to \
         this one (iceoryx2: {detail}); run as the user who started its learner"
    )]
    PermissionDenied {
        /// The run.
        run_id: String,
        /// The service's short name.
        service: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
    /// The service is being created or removed, or its resources are damaged.
    #[error(
        "run {run_id:?}'s {service:?} service is not usable right now (iceoryx2: {detail}); it \
         may be starting or shutting down — retry, or remove a crashed run's leftovers with \
         deploy/run-local.sh --clean"
    )]
    Unavailable {
        /// The run.
        run_id: String,
        /// The service's short name.
        service: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
}

impl OpenError {
    /// Whether waiting may help: no learner yet, or a service still being made.
    pub fn is_transient(&self) -> bool {
        matches!(
            self,
            OpenError::NoLearner { .. } | OpenError::Unavailable { .. }
        )
    }
}

/// [`open_patiently`]'s first pause between two tries.
const OPEN_FIRST_PAUSE: Duration = Duration::from_millis(5);

/// [`open_patiently`]'s longest pause between two tries.
const OPEN_LAST_PAUSE: Duration = Duration::from_millis(200);

/// Call `open` (e.g. [`ActorPorts::open`]) until it succeeds or fails for good; while the
/// failure is transient ([`OpenError::is_transient`]: the learner has not made its services
/// yet) try again after pauses doubling from 5 ms to 200 ms for up to `timeout`, then return
/// the last error. `Ok(None)`
/// when `stop` says so first.
pub fn open_patiently<T>(
    timeout: Duration,
    stop: &dyn Fn() -> bool,
    mut open: impl FnMut() -> Result<T, OpenError>,
) -> Result<Option<T>, OpenError> {
    let t0 = std::time::Instant::now();
    let mut pause = OPEN_FIRST_PAUSE;
    loop {
        if stop() {
            return Ok(None);
        }
        match open() {
            Ok(p) => return Ok(Some(p)),
            Err(e) if e.is_transient() && t0.elapsed() < timeout => {
                // polling-ok: iceoryx2 has no event for a service's creation. Start-up only, in
                // pauses that double from 5 ms to 200 ms: a process started beside its learner
                // (which makes its services in ~20 ms) opens them ~5–20 ms late instead of
                // 200 ms, and a long wait costs five opens a second.
                std::thread::sleep(pause);
                pause = (pause * 2).min(OPEN_LAST_PAUSE);
            }
            Err(e) => return Err(e),
        }
    }
}

/// What an iceoryx2 open failure means to a caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum OpenKind {
    Missing,
    Incompatible,
    Permission,
    Unavailable,
    Other,
}

/// The [`OpenKind`] of an iceoryx2 service-open error.
trait OpenFailure: core::fmt::Debug {
    fn kind(&self) -> OpenKind;
}

impl OpenFailure for iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError {
    fn kind(&self) -> OpenKind {
        use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError as E;
        match self {
            E::DoesNotExist => OpenKind::Missing,
            E::IncompatibleTypes
            | E::IncompatibleMessagingPattern
            | E::IncompatibleAttributes
            | E::IncompatibleOverflowBehavior
            | E::VersionMismatch
            | E::DoesNotSupportRequestedMinBufferSize
            | E::DoesNotSupportRequestedMinHistorySize
            | E::DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | E::DoesNotSupportRequestedAmountOfPublishers
            | E::DoesNotSupportRequestedAmountOfSubscribers
            | E::DoesNotSupportRequestedAmountOfNodes => OpenKind::Incompatible,
            E::InsufficientPermissions => OpenKind::Permission,
            E::HangsInCreation | E::IsMarkedForDestruction | E::ServiceInCorruptedState => {
                OpenKind::Unavailable
            }
            _ => OpenKind::Other,
        }
    }
}

impl OpenFailure for iceoryx2::service::builder::event::EventOpenError {
    fn kind(&self) -> OpenKind {
        use iceoryx2::service::builder::event::EventOpenError as E;
        match self {
            E::DoesNotExist => OpenKind::Missing,
            E::IncompatibleMessagingPattern
            | E::IncompatibleAttributes
            | E::IncompatibleDeadline
            | E::IncompatibleNotifierCreatedEvent
            | E::IncompatibleNotifierDroppedEvent
            | E::IncompatibleNotifierDeadEvent
            | E::DoesNotSupportRequestedAmountOfNotifiers
            | E::DoesNotSupportRequestedAmountOfListeners
            | E::DoesNotSupportRequestedMaxEventId
            | E::DoesNotSupportRequestedAmountOfNodes => OpenKind::Incompatible,
            E::InsufficientPermissions => OpenKind::Permission,
            E::HangsInCreation | E::IsMarkedForDestruction | E::ServiceInCorruptedState => {
                OpenKind::Unavailable
            }
            _ => OpenKind::Other,
        }
    }
}

/// Maps an iceoryx2 open failure of the run's service `service` to an [`OpenError`].
fn open_err<E: OpenFailure>(
    domain: &RunDomain,
    service: &'static str,
) -> impl FnOnce(E) -> OpenError {
    let run_id = domain.run_id().to_owned();
    move |e| {
        let detail = format!("{e:?}");
        match e.kind() {
            OpenKind::Missing => OpenError::NoLearner {
                run_id,
                uid: private_fs::effective_uid(),
                runtime: domain.runtime.display().to_string(),
            },
            OpenKind::Incompatible => OpenError::Incompatible {
                run_id,
                service,
                detail,
            },
            OpenKind::Permission => OpenError::PermissionDenied {
                run_id,
                service,
                detail,
            },
            OpenKind::Unavailable => OpenError::Unavailable {
                run_id,
                service,
                detail,
            },
            OpenKind::Other => OpenError::Transport(TransportError::Ipc {
                what: service,
                detail,
            }),
        }
    }
}

fn ipc_err<E: core::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> TransportError {
    move |e| TransportError::Ipc {
        what,
        detail: format!("{e:?}"),
    }
}

/// One run's iceoryx2 domain: the run id, its key and the per-run config.
#[derive(Debug, Clone)]
pub struct RunDomain {
    run_id: String,
    key: u64,
    /// The user's runtime directory that holds the run's root.
    runtime: PathBuf,
    /// The 48 bits of the shared-memory prefix (secret-derived).
    name_bits: u64,
    config: Config,
}

impl RunDomain {
    /// The domain of run `run_id` (1–64 characters from `A-Za-z0-9._-`) in this user's
    /// runtime directory (made owner-only, or refused, if it is not: [`crate::runtime_dir`]).
    pub fn new(run_id: &str) -> Result<Self, TransportError> {
        let ok = !run_id.is_empty()
            && run_id.len() <= 64
            && run_id
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'));
        if !ok {
            return Err(TransportError::BadRunId(run_id.to_owned()));
        }
        let runtime = runtime_dir::runtime_dir()?;
        let secret = runtime_dir::domain_secret(&runtime)?;
        let mut domain = Self::of_key(&runtime, secret, run_key(run_id))?;
        domain.run_id = run_id.to_owned();
        Ok(domain)
    }

    /// The domain of run key `key` in `runtime`, its run id unknown (the sweep of stale domains
    /// finds keys in the runtime directory, not ids).
    fn of_key(
        runtime: &std::path::Path,
        secret: [u64; 2],
        key: u64,
    ) -> Result<Self, TransportError> {
        let mut config = Config::default();
        // iceoryx2 cleans up dead nodes when a node is dropped, without the guard against empty
        // segments (`RunDomain::remove_empty_segments`) that a dead node's cleanup must come
        // after: a process's exit could hang there. Dead nodes are cleaned through
        // `alive_nodes` instead, which runs the guard first: by the learner every 500 ms, and
        // in `remove_if_unused`, which the learner, the actors and the launcher call on their
        // way out.
        config.global.node.cleanup_dead_nodes_on_destruction = false;
        let name_bits = runtime_dir::shm_name_bits(secret, key);
        let prefix = shm_prefix_of(name_bits);
        config.global.prefix = FileName::new(prefix.as_bytes()).map_err(ipc_err("prefix"))?;
        // Short root: Unix socket paths are limited to 108 bytes.
        let root = format!("{}/{key:016x}/", runtime.display());
        config
            .global
            .set_root_path(&Path::new(root.as_bytes()).map_err(ipc_err("root path"))?);
        Ok(Self {
            run_id: String::new(),
            key,
            runtime: runtime.to_path_buf(),
            name_bits,
            config,
        })
    }

    /// The run id.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// The run key carried in every header.
    pub fn key(&self) -> u64 {
        self.key
    }

    /// The per-run iceoryx2 config.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The run's root directory, `<runtime dir>/<16 hex of the key>/` (iceoryx2's node and
    /// service records, the session token, the actors' sampler positions).
    pub fn root_dir(&self) -> PathBuf {
        self.runtime.join(format!("{:016x}", self.key))
    }

    /// The user's runtime directory that holds this run's root.
    pub fn runtime_dir(&self) -> &std::path::Path {
        &self.runtime
    }

    /// Path of the run's session token file.
    pub fn session_token_path(&self) -> PathBuf {
        self.root_dir().join("session.token")
    }

    /// Take the run's learner lock (`learner.lock` in the root, made owner-only with the root):
    /// while one learner holds it no other learner of this run id starts, so a second start
    /// cannot replace the live run's session token or remove its actors' sampler positions.
    pub fn lock_learner(&self) -> Result<ExclusiveLock, LockError> {
        let root = self.owner_only_root()?;
        ExclusiveLock::acquire(&root.join(LEARNER_LOCK))
    }

    /// Whether a live learner of this run id holds its lock: `Some`, with the pid the lock
    /// file names if it names one. Asks without taking anything or creating anything (a
    /// launch asks before it writes a run of this id into another directory).
    pub fn live_learner(&self) -> Option<Option<u32>> {
        ExclusiveLock::holder(&self.root_dir().join(LEARNER_LOCK))
    }

    /// The run's root directory, made 0700 if missing and verified (owner, not a link, mode).
    /// Only this user's processes can make anything in the verified owner-only runtime
    /// directory, so a root of this user that iceoryx2 made 0750 (an actor that started before
    /// its learner) is narrowed to 0700; any other failure is refused, never repaired.
    pub fn owner_only_root(&self) -> Result<PathBuf, PrivateError> {
        let root = self.root_dir();
        match private_fs::ensure_private_dir(&root) {
            Err(PrivateError::TooOpen { .. }) if private_fs::private_dir_exists(&self.runtime)? => {
                std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o700)).map_err(
                    |source| PrivateError::Io {
                        path: root.clone(),
                        source,
                    },
                )?;
                private_fs::ensure_private_dir(&root)?;
            }
            other => other?,
        }
        Ok(root)
    }

    /// Remove the actors' stored sampler positions (`actor-<id>.sampler` in the root): a new run
    /// with this id starts its streams from the seed.
    pub fn remove_sampler_files(&self) {
        if let Ok(dir) = std::fs::read_dir(self.root_dir()) {
            for e in dir.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                // A writer killed before its rename left `.actor-<id>.sampler.tmp-…`.
                if is_sampler_file(private_fs::temp_file_target(&name).unwrap_or(&name)) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }

    /// The prefix of the run's files in `/dev/shm` (derived from the key under the user's
    /// secret).
    pub fn shm_prefix(&self) -> String {
        shm_prefix_of(self.name_bits)
    }

    /// The run's files in `/dev/shm` (shared-memory segments, the node counter).
    pub fn shm_files(&self) -> Vec<PathBuf> {
        let prefix = self.shm_prefix();
        let Ok(dir) = std::fs::read_dir("/dev/shm") else {
            return Vec::new();
        };
        dir.flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
            .map(|e| e.path())
            .collect()
    }

    /// iceoryx2 creates each domain's node counter (`<prefix>…_node.<version>.global_mgmt`, 16
    /// bytes) world-readable and -writable (mode 0666, hard-coded as "global access" in 0.10).
    /// Narrow it to the owner: every process of a run is the same user.
    fn narrow_node_counter(&self) {
        for f in self.shm_files() {
            if f.to_string_lossy().ends_with(".global_mgmt") {
                let _ = std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o600));
            }
        }
    }

    /// iceoryx2 makes its directories under the root (`nodes/`, `nodes/<id>/`, `services/`)
    /// mode 0750 whatever the umask. The root itself is 0700, so nobody else can enter them;
    /// narrow them to 0700 as well, so the run holds no file or directory others could use.
    pub fn narrow_root_dirs(&self) {
        let root = self.root_dir();
        let _ = std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o700));
        let narrow = |d: &std::path::Path| {
            if let Ok(m) = std::fs::symlink_metadata(d)
                && m.is_dir()
                && m.mode() & 0o077 != 0
            {
                let _ = std::fs::set_permissions(d, std::fs::Permissions::from_mode(0o700));
            }
        };
        for sub in ["nodes", "services"] {
            let d = root.join(sub);
            narrow(&d);
            if let Ok(entries) = std::fs::read_dir(&d) {
                for e in entries.flatten() {
                    narrow(&e.path());
                }
            }
        }
    }

    /// Remove what iceoryx2 leaves behind once a run's processes are gone — its node counter in
    /// `/dev/shm` and the empty `nodes/`, `services/` directories under the root stay for ever
    /// otherwise — but only when no node of the run exists any more (alive or dead), so a
    /// process still running loses nothing. With `run_finished` (the learner, after the last
    /// update) the session token and the actors' sampler positions (`actor-<id>.sampler`) go
    /// first, whether or not nodes remain; without it they stay for a `--resume`, and so does
    /// the root directory. With no node left, the segments and event sockets no node owns go
    /// too (what a killed learner's half-made services left once
    /// [`Self::remove_abandoned_services`] removed their records), if made before the listing
    /// that found no node: a process starting meanwhile keeps its own. Returns whether the
    /// domain had no node left.
    pub fn remove_if_unused(&self, run_finished: bool) -> bool {
        if run_finished {
            let _ = std::fs::remove_file(self.session_token_path());
            self.remove_sampler_files();
            // The finishing learner still holds it; a learner that starts now makes a new one.
            let _ = std::fs::remove_file(self.root_dir().join(LEARNER_LOCK));
        }
        // Processes that end together each see the others' nodes while those are being
        // removed (listed, but no longer alive): wait a moment for them to go, so the last one
        // out still cleans up. A live node ends the wait at once.
        // Dead nodes first, as iceoryx2 would on a node's drop (turned off: see `of_key`), but
        // behind the guard against empty segments.
        let _ = self.alive_nodes();
        let mut tries = 0;
        let listed_at = loop {
            let listed_at = std::time::SystemTime::now();
            let (mut nodes, mut alive) = (0usize, 0usize);
            if Node::<Ipc>::list(&self.config, |state| {
                nodes += 1;
                alive += usize::from(matches!(state, NodeState::Alive(_)));
                CallbackProgression::Continue
            })
            .is_err()
                || alive > 0
            {
                return false;
            }
            if nodes == 0 {
                break listed_at;
            }
            tries += 1;
            if tries >= 10 {
                return false;
            }
            std::thread::sleep(Duration::from_millis(20)); // polling-ok: at most 10 × 20 ms at exit, for nodes being removed by their own processes
        };
        let older = |f: &std::path::Path| {
            std::fs::symlink_metadata(f)
                .and_then(|m| m.modified())
                .is_ok_and(|t| t < listed_at)
        };
        for f in self.shm_files() {
            if f.to_string_lossy().ends_with(".global_mgmt") || older(&f) {
                let _ = std::fs::remove_file(&f);
            }
        }
        let root = self.root_dir();
        let prefix = self.shm_prefix();
        for e in std::fs::read_dir(&root).into_iter().flatten().flatten() {
            use std::os::unix::fs::FileTypeExt;
            let socket = e.file_type().is_ok_and(|t| t.is_socket());
            if socket && e.file_name().to_string_lossy().starts_with(&prefix) && older(&e.path()) {
                let _ = std::fs::remove_file(e.path());
            }
        }
        // rmdir removes only empty directories: anything a live process made stays.
        for sub in ["nodes", "services"] {
            let _ = std::fs::remove_dir(root.join(sub));
        }
        let _ = std::fs::remove_dir(&root);
        true
    }

    /// Remove every trace of the domain — crashed nodes' resources, every `/dev/shm` file of
    /// its prefix, and the root directory with the session token and the actors' sampler
    /// positions — if none of its nodes is alive; returns whether it did. A purged run can still
    /// be resumed from its checkpoints, but its actors' sampler streams start again from the seed.
    pub fn purge(&self) -> Result<bool, TransportError> {
        if !self.alive_nodes()?.is_empty() {
            return Ok(false);
        }
        for f in self.shm_files() {
            let _ = std::fs::remove_file(&f);
        }
        match std::fs::remove_dir_all(self.root_dir()) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => {
                return Err(TransportError::Ipc {
                    what: "remove the run's root directory",
                    detail: format!("{}: {e}", self.root_dir().display()),
                });
            }
        }
        Ok(true)
    }

    /// Whether the root directory holds state a `--resume` continues from: the session token
    /// (left by a run that did not finish) or an actor's sampler position.
    fn has_resume_state(&self) -> bool {
        self.session_token_path().exists()
            || std::fs::read_dir(self.root_dir()).is_ok_and(|dir| {
                dir.flatten()
                    .any(|e| is_sampler_file(&e.file_name().to_string_lossy()))
            })
    }

    /// Time since the root directory or its `nodes/` changed (a node came or went), if known.
    fn idle_for(&self) -> Option<Duration> {
        let root = self.root_dir();
        let newest = [root.clone(), root.join("nodes")]
            .iter()
            .filter_map(|d| std::fs::metadata(d).and_then(|m| m.modified()).ok())
            .max()?;
        Some(newest.elapsed().unwrap_or(Duration::ZERO))
    }

    /// A node named `name` in this domain. iceoryx2's own signal handling is off: the
    /// processes handle SIGINT/SIGTERM themselves.
    pub fn node(&self, name: &str) -> Result<Node<Ipc>, TransportError> {
        let node_name = NodeName::new(name).map_err(ipc_err("node name"))?;
        // The root first, owner-only and verified: iceoryx2 would make it 0750.
        self.owner_only_root()?;
        // A new node cleans up the domain's dead nodes: not through an empty segment.
        self.log_removed_empty_segments();
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(ipc_err("create node"))?;
        self.narrow_node_counter();
        self.narrow_root_dirs();
        Ok(node)
    }

    /// Names of the alive nodes of this domain; dead nodes' resources are removed on the way
    /// (after the empty segments a killed process left: [`Self::remove_empty_segments`]).
    pub fn alive_nodes(&self) -> Result<Vec<String>, TransportError> {
        let mut alive = Vec::new();
        let mut dead = Vec::new();
        Node::<Ipc>::list(&self.config, |state| {
            match state {
                NodeState::Alive(view) => {
                    if let Some(d) = view.details() {
                        alive.push(d.name().to_string());
                    }
                }
                NodeState::Dead(view) => dead.push(view),
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
            }
            CallbackProgression::Continue
        })
        .map_err(ipc_err("list nodes"))?;
        if !dead.is_empty() {
            self.log_removed_empty_segments();
        }
        for view in dead {
            // A crashed process: free its ports and shared memory now.
            let _ = view.try_remove_stale_resources();
        }
        Ok(alive)
    }

    /// Remove the domain's shared-memory files that a process killed between creating and
    /// sizing them left empty, and return their paths. iceoryx2 0.10, run as root, retries
    /// opening an empty segment for ever, so a dead node's cleanup that reaches one never ends
    /// (`transport/empty_segments.rs`). A file counts as abandoned once it has been empty for
    /// iceoryx2's creation timeout (`global.creation_timeout`, 1 s); a younger one is waited
    /// for, at most that long. [`Self::node`] calls this first, and [`Self::alive_nodes`]
    /// before it cleans up dead nodes.
    pub fn remove_empty_segments(&self) -> Vec<PathBuf> {
        empty_segments::remove_empty_files(|| self.shm_files(), self.config.global.creation_timeout)
    }

    /// [`Self::remove_empty_segments`], each removed file logged as a warning.
    fn log_removed_empty_segments(&self) {
        for path in self.remove_empty_segments() {
            tracing::warn!(path = %path.display(), "{EMPTY_SEGMENT_REMOVED}");
        }
    }

    /// Remove the static configs of services whose creator died before it finished them, and
    /// return their paths. iceoryx2 0.10 writes a service's static config as a file of mode
    /// 0600 and makes it read-only once written; a creator killed in between leaves the 0600
    /// file for ever (its dead-node cleanup skips a config it cannot open), and every later
    /// open or create of that service fails with `HangsInCreation`: a run killed while its
    /// learner made its services could never be resumed. Only a node named [`LEARNER_NODE`]
    /// creates services ([`LearnerPorts::create`]), so with none of them alive no service is
    /// being created and such a file is abandoned. Dead nodes' resources are removed first
    /// ([`Self::alive_nodes`]).
    pub fn remove_abandoned_services(&self) -> Result<Vec<PathBuf>, TransportError> {
        if self.alive_nodes()?.iter().any(|n| n == LEARNER_NODE) {
            return Ok(Vec::new());
        }
        let dir = PathBuf::from(self.config.global.service_dir().to_string());
        let prefix = self.shm_prefix();
        let suffix = self
            .config
            .global
            .service
            .static_config_storage_suffix
            .to_string();
        let Ok(entries) = std::fs::read_dir(&dir) else {
            return Ok(Vec::new());
        };
        let mut removed = Vec::new();
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let unfinished = std::fs::symlink_metadata(e.path())
                .is_ok_and(|m| m.is_file() && m.mode() & 0o7777 == 0o600);
            if name.starts_with(&prefix)
                && name.ends_with(&suffix)
                && unfinished
                && std::fs::remove_file(e.path()).is_ok()
            {
                removed.push(e.path());
            }
        }
        Ok(removed)
    }
}

impl RunDomain {
    /// How many nodes of this domain are dead (crashed, resources not yet removed). Removes
    /// nothing: for checks that cleanup happened.
    pub fn dead_node_count(&self) -> Result<usize, TransportError> {
        let mut dead = 0;
        Node::<Ipc>::list(&self.config, |state| {
            if matches!(state, NodeState::Dead(_)) {
                dead += 1;
            }
            CallbackProgression::Continue
        })
        .map_err(ipc_err("list nodes"))?;
        Ok(dead)
    }
}

/// What [`sweep_stale_domains`] found on the host.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct SweepReport {
    /// Domains removed entirely (no node alive, idle long enough, nothing to resume).
    pub removed: usize,
    /// Domains with a live process, left alone (their crashed nodes' resources removed).
    pub alive: usize,
    /// Domains of unfinished runs kept for `--resume` (crashed nodes' resources removed).
    pub resumable: usize,
    /// Domains that changed within the idle time (perhaps a run starting), left alone.
    pub recent: usize,
    /// `/dev/shm` files of a quadgain prefix whose run has no root directory any more (the
    /// node counter of a run cleaned up by hand), idle long enough, removed.
    pub orphan_files: usize,
    /// Empty segments a killed process left in a domain ([`RunDomain::remove_empty_segments`]),
    /// removed before its dead nodes' cleanup could hang on them.
    pub empty_segments: Vec<PathBuf>,
}

/// Clean up after this user's quadgain runs on this host that no process serves any more: for
/// every run domain in the user's runtime directory, free crashed nodes' shared memory, and [`RunDomain::purge`]
/// the domain when no node is alive, nothing changed in it for `min_idle`, and — unless
/// `include_resumable` — it holds no resume state. Never touches a domain with a live process.
pub fn sweep_stale_domains(min_idle: Duration, include_resumable: bool) -> SweepReport {
    sweep_domains_where(min_idle, include_resumable, |_| true)
}

/// [`sweep_stale_domains`] over the domains whose 48 prefix bits `pick` accepts (tests sweep
/// only their own). A runtime directory that is missing or fails its check is not swept.
fn sweep_domains_where(
    min_idle: Duration,
    include_resumable: bool,
    pick: impl Fn(u64) -> bool,
) -> SweepReport {
    let mut report = SweepReport::default();
    let Ok(runtime) = runtime_dir::runtime_dir_path() else {
        return report;
    };
    if !private_fs::private_dir_exists(&runtime).unwrap_or(false) {
        return report;
    }
    let Ok(secret) = runtime_dir::domain_secret(&runtime) else {
        return report;
    };
    let Ok(dir) = std::fs::read_dir(&runtime) else {
        return report;
    };
    let mut claimed = std::collections::HashSet::new();
    for e in dir.flatten() {
        let Some(key) = root_key(&e.file_name().to_string_lossy()) else {
            continue;
        };
        let Ok(domain) = RunDomain::of_key(&runtime, secret, key) else {
            continue;
        };
        claimed.insert(domain.shm_prefix());
        if !pick(domain.name_bits) {
            continue;
        }
        report.empty_segments.extend(domain.remove_empty_segments());
        match domain.alive_nodes() {
            Ok(alive) if alive.is_empty() => {}
            _ => {
                report.alive += 1;
                continue;
            }
        }
        if !include_resumable && domain.has_resume_state() {
            report.resumable += 1;
        } else if domain.idle_for().is_some_and(|t| t < min_idle) {
            report.recent += 1;
        } else if domain.purge().unwrap_or(false) {
            report.removed += 1;
        }
    }
    report.orphan_files = remove_orphan_shm_files(min_idle, &claimed, &pick);
    report
}

/// Whether `name` is an actor's file in a run root: its stored sampler position
/// (`actor-<id>.sampler`) or the state a resumed learner left for it (`actor-<id>.resume`).
fn is_sampler_file(name: &str) -> bool {
    name.starts_with("actor-") && (name.ends_with(".sampler") || name.ends_with(RESUME_SUFFIX))
}

/// Suffix of the file a resumed learner leaves for actor `<id>` in the run root
/// (`actor-<id>.resume`): the actor's state from the checkpoint.
pub const RESUME_SUFFIX: &str = ".resume";

mod empty_segments;

/// What a process logs, and the launcher prints, for each empty shared-memory file it removed
/// ([`RunDomain::remove_empty_segments`]).
pub const EMPTY_SEGMENT_REMOVED: &str =
    "removed an empty shared-memory file a killed process had not finished making";

/// Why a resume file was not used.
#[derive(Debug, thiserror::Error)]
pub enum ResumeFileError {
    /// It could not be read safely (a link, another owner, too open) or written.
    #[error(transparent)]
    Private(#[from] PrivateError),
    /// Its bytes are not a resume file of this build.
    #[error("{}: not a resume file of this build: {reason}", .path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// A resume file's content: the learner session that wrote it, then the actor's snapshot.
#[derive(serde::Serialize, serde::Deserialize)]
struct StoredResume {
    session: u64,
    snapshot: crate::checkpoint::ActorSnapshot,
}

impl RunDomain {
    /// Path of the resume file of actor `id` in the run root.
    pub fn resume_file(&self, id: u32) -> PathBuf {
        self.root_dir().join(format!("actor-{id}{RESUME_SUFFIX}"))
    }

    /// Leave each actor's state from the checkpoint in the run root for the actors of this
    /// learner incarnation (`session`): owner-only, atomic, after any earlier resume file.
    pub fn write_resume_files(
        &self,
        session: u64,
        actors: &[crate::checkpoint::ActorSnapshot],
    ) -> Result<(), ResumeFileError> {
        for a in actors {
            let path = self.resume_file(a.actor_id);
            let stored = StoredResume {
                session,
                snapshot: a.clone(),
            };
            let mut bytes = bincode::serde::encode_to_vec(&stored, bincode::config::standard())
                .map_err(|e| ResumeFileError::Malformed {
                    path: path.clone(),
                    reason: e.to_string(),
                })?;
            let crc = crc32fast::hash(&bytes);
            bytes.extend_from_slice(&crc.to_le_bytes());
            private_fs::write_private(&path, &bytes, false)?;
        }
        Ok(())
    }

    /// The state the learner of session `session` left for actor `id`, if there is one for
    /// this session (a file of an earlier incarnation is ignored: `Ok(None)`).
    pub fn read_resume_file(
        &self,
        id: u32,
        session: u64,
    ) -> Result<Option<crate::checkpoint::ActorSnapshot>, ResumeFileError> {
        let path = self.resume_file(id);
        let bytes = match private_fs::read_private(&path) {
            Ok(b) => b,
            Err(PrivateError::Io { source, .. })
                if source.kind() == std::io::ErrorKind::NotFound =>
            {
                return Ok(None);
            }
            Err(e) => return Err(e.into()),
        };
        let malformed = |reason: String| ResumeFileError::Malformed {
            path: path.clone(),
            reason,
        };
        let Some((body, crc)) = bytes.split_last_chunk::<4>() else {
            return Err(malformed("shorter than its checksum".into()));
        };
        if crc32fast::hash(body) != u32::from_le_bytes(*crc) {
            return Err(malformed("checksum mismatch".into()));
        }
        let config =
            bincode::config::standard().with_limit::<{ 2 * crate::message::MAX_STATE_BYTES }>();
        let (stored, used): (StoredResume, usize) = bincode::serde::decode_from_slice(body, config)
            .map_err(|e| malformed(e.to_string()))?;
        if used != body.len() {
            return Err(malformed(format!("{} trailing bytes", body.len() - used)));
        }
        if stored.snapshot.actor_id != id {
            return Err(malformed(format!(
                "holds actor {}'s state",
                stored.snapshot.actor_id
            )));
        }
        Ok((stored.session == session).then_some(stored.snapshot))
    }
}

/// The `/dev/shm` prefix of a domain's 48 name bits: `qg`, 12 hex digits, `_`.
fn shm_prefix_of(name_bits: u64) -> String {
    format!("qg{name_bits:012x}_")
}

/// The run key a root directory's name (16 hex digits) stands for.
fn root_key(name: &str) -> Option<u64> {
    (name.len() == 16)
        .then(|| u64::from_str_radix(name, 16).ok())
        .flatten()
}

/// Remove this user's `/dev/shm/qg<12 hex>_…` files that no run root of the runtime directory
/// claims (`claimed`: their prefixes) and unchanged for `min_idle`; returns how many went.
/// Without a root no node of that domain can exist, so nothing live uses them. Files of other
/// users are never touched, even by root.
fn remove_orphan_shm_files(
    min_idle: Duration,
    claimed: &std::collections::HashSet<String>,
    pick: &impl Fn(u64) -> bool,
) -> usize {
    let me = private_fs::effective_uid();
    let Ok(dir) = std::fs::read_dir("/dev/shm") else {
        return 0;
    };
    let mut removed = 0;
    for e in dir.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(prefix) = name.get(..15) else {
            continue;
        };
        let ours = prefix.starts_with("qg")
            && prefix.ends_with('_')
            && u64::from_str_radix(&prefix[2..14], 16).is_ok_and(pick);
        let Ok(meta) = std::fs::symlink_metadata(e.path()) else {
            continue;
        };
        let idle = meta
            .modified()
            .ok()
            .and_then(|t| t.elapsed().ok())
            .is_some_and(|t| t >= min_idle);
        let mine = meta.uid() == me && meta.file_type().is_file();
        if ours
            && mine
            && idle
            && !claimed.contains(prefix)
            && std::fs::remove_file(e.path()).is_ok()
        {
            removed += 1;
        }
    }
    removed
}

fn session_err(path: &std::path::Path, detail: impl core::fmt::Display) -> TransportError {
    TransportError::Session {
        path: path.display().to_string(),
        detail: detail.to_string(),
    }
}

/// Make a new random session token for the run (from the OS generator; never 0) and store it
/// owner-only (0600, in the verified 0700 root directory) at [`RunDomain::session_token_path`],
/// atomically and durably ([`private_fs::write_private`]), replacing any token of an earlier
/// incarnation — and any link planted in its place, never followed. Called by the learner at
/// every start, before it creates the run's services.
pub fn create_session_token(domain: &RunDomain) -> Result<u64, TransportError> {
    let path = domain.session_token_path();
    domain.owner_only_root()?;
    let token = loop {
        let t = getrandom::u64().map_err(|e| session_err(&path, format!("getrandom: {e}")))?;
        if t != 0 {
            break t;
        }
    };
    private_fs::write_private(&path, format!("{token:016x}\n").as_bytes(), true)
        .map_err(|e| session_err(&path, e))?;
    Ok(token)
}

/// Store `token`, a session token learned from elsewhere (an actor host's bridge learns the
/// learner's from the learner host), as the run's token: owner-only (0600, in the verified 0700
/// root directory), atomically and durably, exactly as [`create_session_token`] stores a new
/// one, so the local actors read it with [`read_session_token`]. A token of 0 is refused.
pub fn install_session_token(domain: &RunDomain, token: u64) -> Result<(), TransportError> {
    let path = domain.session_token_path();
    if token == 0 {
        return Err(session_err(&path, "a session token is never 0"));
    }
    domain.owner_only_root()?;
    private_fs::write_private(&path, format!("{token:016x}\n").as_bytes(), true)
        .map_err(|e| session_err(&path, e))
}

/// Read the run's session token (the one function every subscriber of a run uses). Refuses a
/// token file that is missing, a link, not owned by this user, readable or writable by others,
/// or malformed — with the reason.
pub fn read_session_token(domain: &RunDomain) -> Result<u64, TransportError> {
    let path = domain.session_token_path();
    let bytes = private_fs::read_private(&path).map_err(|e| session_err(&path, e))?;
    let text = String::from_utf8_lossy(&bytes);
    let t = text.trim();
    match u64::from_str_radix(t, 16) {
        Ok(v) if v != 0 && t.len() == 16 => Ok(v),
        _ => Err(session_err(&path, "not 16 hex digits of a non-zero token")),
    }
}

fn service_name(name: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(name).map_err(ipc_err("service name"))
}

/// Make every file this process creates from now on owner-only (umask 077): the run's
/// shared-memory segments, sockets and run-directory files. Call first thing in `main` of every
/// quadgain process (all processes of a run run as the same user).
pub fn owner_only_files() {
    // SAFETY: umask(2) only swaps the process's file-creation mask; it cannot fail.
    unsafe {
        libc::umask(0o077);
    }
}

/// Node name of actor `id`.
pub fn actor_node_name(id: u32) -> String {
    format!("actor-{id}")
}

/// Node name of the learner.
pub const LEARNER_NODE: &str = "learner";

/// Parse an actor id out of a node name made by [`actor_node_name`].
pub fn actor_id_of_node(name: &str) -> Option<u32> {
    name.strip_prefix("actor-")?.parse().ok()
}

/// Wait on `listener` up to `timeout` and drain every pending activation. Returns whether any
/// event arrived. Blocking, never a poll.
pub fn wait_events(listener: &Listener<Ipc>, timeout: Duration) -> Result<bool, TransportError> {
    let mut any = false;
    match listener.timed_wait(|_| any = true, timeout) {
        // A signal interrupted the wait (SIGCONT after SIGSTOP, a handled SIGINT): the caller
        // looks at its state and waits again; nothing is lost.
        Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
        Err(e) => return Err(ipc_err("wait for events")(e)),
    }
    // Events coalesce: drain what else is pending so the next wait blocks again.
    listener
        .try_wait(|_| any = true)
        .map_err(ipc_err("drain events"))?;
    Ok(any)
}

/// The ports of the learner.
pub struct LearnerPorts {
    /// The learner's node.
    pub node: Node<Ipc>,
    /// Receives fragments.
    pub fragments: FragmentSubscriber,
    /// Receives join/leave.
    pub members: MemberSubscriber,
    /// Receives the actors' states.
    pub states: StateSubscriber,
    /// Broadcasts weights (history 1).
    pub weights: WeightsPublisher,
    /// Broadcasts run settings and shutdown (history 1).
    pub control: ControlPublisher,
    /// Woken by actors.
    pub wake: Listener<Ipc>,
    /// Wakes actors.
    pub wake_actors: Notifier<Ipc>,
}

impl LearnerPorts {
    /// Create the run's services (the learner owns them) and its ports; `n_params` sizes the
    /// weight samples (fragment samples are sized by each actor's publisher).
    pub fn create(domain: &RunDomain, n_params: usize) -> Result<Self, TransportError> {
        let node = domain.node(LEARNER_NODE)?;
        // Every sender's node, the local actors' (among them) and the learner's.
        let max_nodes = SENDERS + MAX_ACTORS + 1;
        let fragments = node
            .service_builder(&service_name("fragments")?)
            .publish_subscribe::<[StepRecord]>()
            .user_header::<FragmentHeader>()
            .max_publishers(SENDERS)
            .max_subscribers(2)
            .max_nodes(max_nodes)
            .subscriber_max_buffer_size(FRAGMENT_BUFFER)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .enable_safe_overflow(false)
            .open_or_create()
            .map_err(ipc_err("fragments service"))?;
        let members = node
            .service_builder(&service_name("members")?)
            .publish_subscribe::<MemberMsg>()
            .max_publishers(SENDERS)
            .max_subscribers(2)
            .max_nodes(max_nodes)
            .subscriber_max_buffer_size(16)
            .history_size(0)
            .enable_safe_overflow(false)
            .open_or_create()
            .map_err(ipc_err("members service"))?;
        let states = node
            .service_builder(&service_name("states")?)
            .publish_subscribe::<[u8]>()
            .user_header::<StateHeader>()
            .max_publishers(SENDERS)
            .max_subscribers(2)
            .max_nodes(max_nodes)
            .subscriber_max_buffer_size(FRAGMENT_BUFFER)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .enable_safe_overflow(false)
            .open_or_create()
            .map_err(ipc_err("states service"))?;
        let weights = node
            .service_builder(&service_name("weights")?)
            .publish_subscribe::<[f32]>()
            .user_header::<WeightsHeader>()
            .max_publishers(1)
            .max_subscribers(MAX_ACTORS + EXTRA_PORTS)
            .max_nodes(max_nodes)
            .subscriber_max_buffer_size(1)
            .history_size(1)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(ipc_err("weights service"))?;
        let control = node
            .service_builder(&service_name("control")?)
            .publish_subscribe::<ControlMsg>()
            .max_publishers(1)
            .max_subscribers(MAX_ACTORS + EXTRA_PORTS)
            .max_nodes(max_nodes)
            .subscriber_max_buffer_size(1)
            .history_size(1)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(ipc_err("control service"))?;
        let wake_learner = node
            .service_builder(&service_name("wake_learner")?)
            .event()
            .max_notifiers(SENDERS)
            .max_listeners(2)
            .max_nodes(max_nodes)
            .open_or_create()
            .map_err(ipc_err("wake_learner service"))?;
        let wake_actors = node
            .service_builder(&service_name("wake_actors")?)
            .event()
            .max_notifiers(2)
            .max_listeners(MAX_ACTORS + EXTRA_PORTS)
            .max_nodes(max_nodes)
            .open_or_create()
            .map_err(ipc_err("wake_actors service"))?;
        Ok(Self {
            fragments: fragments
                .subscriber_builder()
                .buffer_size(FRAGMENT_BUFFER)
                .create()
                .map_err(ipc_err("fragment subscriber"))?,
            members: members
                .subscriber_builder()
                .create()
                .map_err(ipc_err("member subscriber"))?,
            states: states
                .subscriber_builder()
                .buffer_size(FRAGMENT_BUFFER)
                .create()
                .map_err(ipc_err("state subscriber"))?,
            weights: weights
                .publisher_builder()
                .initial_max_slice_len(n_params)
                .allocation_strategy(AllocationStrategy::Static)
                .create()
                .map_err(ipc_err("weights publisher"))?,
            control: control
                .publisher_builder()
                .create()
                .map_err(ipc_err("control publisher"))?,
            wake: wake_learner
                .listener_builder()
                .create()
                .map_err(ipc_err("learner listener"))?,
            wake_actors: wake_actors
                .notifier_builder()
                .create()
                .map_err(ipc_err("actor notifier"))?,
            node,
        })
    }

    /// Connect newly joined subscribers so they receive the latest weights and control
    /// (iceoryx2 delivers history only when the publisher updates its connections).
    pub fn update_broadcast_connections(&self) -> Result<(), TransportError> {
        self.weights
            .update_connections()
            .map_err(ipc_err("weights connections"))?;
        self.control
            .update_connections()
            .map_err(ipc_err("control connections"))?;
        Ok(())
    }
}

/// A notifier of the run's `wake_learner` event from a node of its own named `node_name` (not
/// an actor name): for a process that wakes whoever serves the run's services — an actor
/// host's bridge wakes its own main thread with it when a message arrives from the link.
pub fn wake_learner_notifier(
    domain: &RunDomain,
    node_name: &str,
) -> Result<(Node<Ipc>, Notifier<Ipc>), OpenError> {
    let node = domain.node(node_name)?;
    let notifier = node
        .service_builder(&service_name("wake_learner")?)
        .event()
        .open()
        .map_err(open_err(domain, "wake_learner"))?
        .notifier_builder()
        .create()
        .map_err(ipc_err("learner notifier"))?;
    Ok((node, notifier))
}

/// The fragment service as an actor opened it.
pub type FragmentService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    Ipc,
    [StepRecord],
    FragmentHeader,
>;

/// The state service as an actor opened it.
pub type StateService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [u8], StateHeader>;

/// What a sender of fragments, states and membership holds on the learner's services: the
/// half of an actor's ports that sends. The learner host's bridge opens one per remote actor
/// (node `actor-<id>`, so the learner's liveness check sees it), without the actor's
/// subscriptions to the weights and control: those stay bounded by the local actors.
pub struct SenderPorts {
    /// The fragment service, to make the fragment publisher from.
    pub fragment_service: FragmentService,
    /// The state service, to make the state publisher from.
    pub state_service: StateService,
    /// Sends join/leave.
    pub members: MemberPublisher,
    /// Wakes the learner.
    pub wake_learner: Notifier<Ipc>,
    /// The sender's node (dropped last).
    pub node: Node<Ipc>,
}

impl SenderPorts {
    /// Open the learner's services as node `node_name`, for sending. Errors as
    /// [`ActorPorts::open`].
    pub fn open(domain: &RunDomain, node_name: &str) -> Result<Self, OpenError> {
        let node = domain.node(node_name)?;
        let fragments = node
            .service_builder(&service_name("fragments")?)
            .publish_subscribe::<[StepRecord]>()
            .user_header::<FragmentHeader>()
            .open()
            .map_err(open_err(domain, "fragments"))?;
        let members = node
            .service_builder(&service_name("members")?)
            .publish_subscribe::<MemberMsg>()
            .open()
            .map_err(open_err(domain, "members"))?;
        let states = node
            .service_builder(&service_name("states")?)
            .publish_subscribe::<[u8]>()
            .user_header::<StateHeader>()
            .open()
            .map_err(open_err(domain, "states"))?;
        let wake_learner = node
            .service_builder(&service_name("wake_learner")?)
            .event()
            .open()
            .map_err(open_err(domain, "wake_learner"))?;
        Ok(Self {
            fragment_service: fragments,
            state_service: states,
            members: members
                .publisher_builder()
                .backpressure_strategy(BackpressureStrategy::DiscardData)
                .create()
                .map_err(ipc_err("member publisher"))?,
            wake_learner: wake_learner
                .notifier_builder()
                .create()
                .map_err(ipc_err("learner notifier"))?,
            node,
        })
    }

    /// A fragment publisher whose samples hold up to `max_records` step records.
    pub fn fragment_publisher(
        &self,
        max_records: usize,
    ) -> Result<FragmentPublisher, TransportError> {
        self.fragment_service
            .publisher_builder()
            .initial_max_slice_len(max_records.max(1))
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(ipc_err("fragment publisher"))
    }

    /// A state publisher whose first samples hold `bytes` bytes; a larger state gets a larger
    /// segment (the encoded size varies a little with the tasks in flight).
    pub fn state_publisher(&self, bytes: usize) -> Result<StatePublisher, TransportError> {
        self.state_service
            .publisher_builder()
            .initial_max_slice_len(bytes.max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(ipc_err("state publisher"))
    }
}

/// An actor's ports: its [`SenderPorts`] (reached through `Deref`: `ports.members`,
/// `ports.fragment_publisher(..)`) and its subscriptions to the learner's broadcasts.
pub struct ActorPorts {
    /// Receives the newest weights.
    pub weights: WeightsSubscriber,
    /// Receives run settings and shutdown.
    pub control: ControlSubscriber,
    /// Woken by the learner.
    pub wake: Listener<Ipc>,
    /// What it sends with (its node among them, dropped last).
    pub sender: SenderPorts,
}

impl core::ops::Deref for ActorPorts {
    type Target = SenderPorts;

    fn deref(&self) -> &SenderPorts {
        &self.sender
    }
}

impl ActorPorts {
    /// Open the learner's services as node `node_name`. The error tells a missing learner
    /// ([`OpenError::NoLearner`]) from one of another build ([`OpenError::Incompatible`]) and
    /// from another user's run ([`OpenError::PermissionDenied`]).
    pub fn open(domain: &RunDomain, node_name: &str) -> Result<Self, OpenError> {
        let sender = SenderPorts::open(domain, node_name)?;
        let b = Broadcasts::open(&sender.node, domain, "actor listener")?;
        Ok(Self {
            weights: b.weights,
            control: b.control,
            wake: b.wake,
            sender,
        })
    }
}

/// Node name of a live evaluator (`quadgain-eval --follow`); not an actor name, so the learner
/// never counts it as a member.
pub const FOLLOWER_NODE: &str = "follower";

/// The ports of a live evaluator: one more subscriber of the learner's weight and control
/// broadcasts, woken with the actors. It sends nothing, so the learner does not know it is
/// there.
pub struct FollowerPorts {
    /// The follower's node.
    pub node: Node<Ipc>,
    /// Receives the newest weights.
    pub weights: WeightsSubscriber,
    /// Receives run settings and shutdown.
    pub control: ControlSubscriber,
    /// Woken by the learner after every broadcast.
    pub wake: Listener<Ipc>,
}

impl FollowerPorts {
    /// Open the learner's broadcasts as node `node_name`; the error says why as
    /// [`ActorPorts::open`]'s does.
    pub fn open(domain: &RunDomain, node_name: &str) -> Result<Self, OpenError> {
        let node = domain.node(node_name)?;
        let b = Broadcasts::open(&node, domain, "follower listener")?;
        Ok(Self {
            weights: b.weights,
            control: b.control,
            wake: b.wake,
            node,
        })
    }
}

/// What every subscriber of the learner's broadcasts holds: weights, control, and the listener
/// of the learner's wake-up event (shared by [`ActorPorts`] and [`FollowerPorts`]).
struct Broadcasts {
    weights: WeightsSubscriber,
    control: ControlSubscriber,
    wake: Listener<Ipc>,
}

impl Broadcasts {
    /// Open the run's weights, control and `wake_actors` services from `node`; `listener` names
    /// the listener in errors.
    fn open(
        node: &Node<Ipc>,
        domain: &RunDomain,
        listener: &'static str,
    ) -> Result<Self, OpenError> {
        let weights = node
            .service_builder(&service_name("weights")?)
            .publish_subscribe::<[f32]>()
            .user_header::<WeightsHeader>()
            .open()
            .map_err(open_err(domain, "weights"))?;
        let control = node
            .service_builder(&service_name("control")?)
            .publish_subscribe::<ControlMsg>()
            .open()
            .map_err(open_err(domain, "control"))?;
        let wake_actors = node
            .service_builder(&service_name("wake_actors")?)
            .event()
            .open()
            .map_err(open_err(domain, "wake_actors"))?;
        Ok(Self {
            weights: weights
                .subscriber_builder()
                .create()
                .map_err(ipc_err("weights subscriber"))?,
            control: control
                .subscriber_builder()
                .create()
                .map_err(ipc_err("control subscriber"))?,
            wake: wake_actors
                .listener_builder()
                .create()
                .map_err(ipc_err(listener))?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opening_tells_no_learner_from_another_build_and_from_another_user() {
        let domain = RunDomain::new(&format!("unit-open-{}", std::process::id())).unwrap();
        {
            let e = ActorPorts::open(&domain, &actor_node_name(1))
                .err()
                .expect("no learner");
            assert!(
                matches!(e, OpenError::NoLearner { .. }) && e.is_transient(),
                "{e}"
            );
            assert!(e.to_string().contains("start the learner first"), "{e}");
            // A "learner" of another build: its fragment service carries another type.
            let other = domain.node("other-build").unwrap();
            let _service = other
                .service_builder(&service_name("fragments").unwrap())
                .publish_subscribe::<u64>()
                .create()
                .unwrap();
            let e = ActorPorts::open(&domain, &actor_node_name(1))
                .err()
                .expect("incompatible");
            let text = e.to_string();
            assert!(
                matches!(
                    &e,
                    OpenError::Incompatible {
                        service: "fragments",
                        ..
                    }
                ) && !e.is_transient()
                    && text.contains("different builds")
                    && text.contains("IncompatibleTypes"),
                "{text}"
            );
        }
        // Root passes every permission check, so the mapping is shown on the error itself.
        use iceoryx2::service::builder::event::EventOpenError;
        use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
        let e = open_err(&domain, "control")(PublishSubscribeOpenError::InsufficientPermissions);
        assert!(
            matches!(
                &e,
                OpenError::PermissionDenied {
                    service: "control",
                    ..
                }
            ) && e.to_string().contains("belongs to another user"),
            "{e}"
        );
        let e = open_err(&domain, "wake_actors")(EventOpenError::InsufficientPermissions);
        assert!(matches!(e, OpenError::PermissionDenied { .. }), "{e}");
        let e = open_err(&domain, "weights")(PublishSubscribeOpenError::IsMarkedForDestruction);
        assert!(
            matches!(e, OpenError::Unavailable { .. }) && e.is_transient(),
            "{e}"
        );
        let e = open_err(&domain, "weights")(PublishSubscribeOpenError::VersionMismatch);
        assert!(matches!(e, OpenError::Incompatible { .. }), "{e}");
        let _ = domain.purge();
    }

    #[test]
    fn run_ids_are_checked() {
        assert!(RunDomain::new("run-1.a_b").is_ok());
        for bad in ["", "a/b", "a b", &"x".repeat(65)] {
            let err = RunDomain::new(bad).unwrap_err().to_string();
            assert!(err.contains("run id"), "{err}");
        }
    }

    #[test]
    fn domains_of_different_runs_differ() {
        let a = RunDomain::new("alpha").unwrap();
        let b = RunDomain::new("beta").unwrap();
        assert_ne!(a.config().global.prefix, b.config().global.prefix);
        assert_ne!(a.config().global.root_path(), b.config().global.root_path());
        assert!(a.config().global.root_path().len() < 40);
    }

    #[test]
    fn fragment_weights_and_control_travel_between_ports() {
        use crate::message::*;
        let domain = RunDomain::new(&format!("unit-{}", std::process::id())).unwrap();
        {
            let learner = LearnerPorts::create(&domain, 10).unwrap();
            let actor = ActorPorts::open(&domain, &actor_node_name(3)).unwrap();
            let publisher = actor.fragment_publisher(8).unwrap();

            // Actor -> learner: one fragment written in place into the loaned sample.
            let mut sample = publisher.loan_slice(8).unwrap();
            let h = sample.user_header_mut();
            h.msg = MsgHeader::new(MAGIC_FRAGMENT, domain.key(), 9, 3, 0, 0);
            h.n_envs = 2;
            h.n_steps = 4;
            for (i, r) in sample.payload_mut().iter_mut().enumerate() {
                r.reward = i as f32;
            }
            assert_eq!(
                sample.send().unwrap(),
                1,
                "the learner's subscriber is connected"
            );
            actor.wake_learner.notify().unwrap();
            assert!(wait_events(&learner.wake, Duration::from_secs(2)).unwrap());
            let got = learner
                .fragments
                .receive()
                .unwrap()
                .expect("fragment arrives");
            assert_eq!(got.payload().len(), 8);
            assert_eq!(got.payload()[7].reward, 7.0);
            let expect = FragmentExpectation {
                run_key: domain.key(),
                session: 9,
                n_steps: 4,
                contract: 0,
            };
            assert_eq!(
                validate_fragment(got.user_header(), got.payload(), &expect),
                Ok(())
            );

            // Learner -> actor: the newest weights reach a subscriber that joined earlier.
            learner.update_broadcast_connections().unwrap();
            let mut w = learner.weights.loan_slice(10).unwrap();
            w.payload_mut().copy_from_slice(&[0.25; 10]);
            w.user_header_mut().msg =
                MsgHeader::new(MAGIC_WEIGHTS, domain.key(), 9, LEARNER_SENDER, 5, 0);
            w.send().unwrap();
            learner.wake_actors.notify().unwrap();
            assert!(wait_events(&actor.wake, Duration::from_secs(2)).unwrap());
            let got = actor.weights.receive().unwrap().expect("weights arrive");
            assert_eq!(got.user_header().msg.policy_version, 5);
            assert_eq!(got.payload(), &[0.25; 10]);
        }
        // Every port and node is gone: nothing of the test's run may stay behind.
        assert!(domain.remove_if_unused(true));
        assert!(!domain.root_dir().exists());
    }

    #[test]
    fn with_no_node_left_the_segments_and_sockets_no_node_owns_go_and_newer_files_stay() {
        let domain = RunDomain::new(&format!("orphans-{}", std::process::id())).unwrap();
        drop(domain.node("learner").unwrap());
        create_session_token(&domain).unwrap();
        let prefix = domain.shm_prefix();
        // A killed learner's half-made service: its dynamic config and a listener's socket.
        let segment = PathBuf::from(format!("/dev/shm/{prefix}x.dynamic"));
        std::fs::write(&segment, [0u8; 64]).unwrap();
        backdate(&segment, Duration::from_secs(5));
        let socket = domain.root_dir().join(format!("{prefix}x.event"));
        drop(std::os::unix::net::UnixListener::bind(&socket).unwrap());
        // A file made after the listing (a process starting meanwhile): kept.
        let newer = PathBuf::from(format!("/dev/shm/{prefix}y.dynamic"));
        std::fs::write(&newer, [0u8; 64]).unwrap();
        std::fs::File::open(&newer)
            .unwrap()
            .set_modified(std::time::SystemTime::now() + Duration::from_secs(60))
            .unwrap();
        assert!(domain.remove_if_unused(false));
        assert!(!segment.exists() && !socket.exists());
        assert!(newer.exists());
        assert!(
            domain.session_token_path().exists(),
            "an interrupted run keeps its root for --resume"
        );
        std::fs::remove_file(&newer).unwrap();
        assert!(domain.purge().unwrap());
    }

    #[test]
    fn a_waiting_listener_times_out_without_events() {
        let domain = RunDomain::new(&format!("idle-{}", std::process::id())).unwrap();
        {
            let learner = LearnerPorts::create(&domain, 4).unwrap();
            let t0 = std::time::Instant::now();
            assert!(!wait_events(&learner.wake, Duration::from_millis(100)).unwrap());
            assert!(t0.elapsed() >= Duration::from_millis(90));
        }
        // Every port and node is gone: nothing of the test's run may stay behind.
        assert!(domain.remove_if_unused(true));
        assert!(!domain.root_dir().exists());
    }

    #[test]
    fn actors_without_a_learner_get_a_clear_error() {
        let domain = RunDomain::new(&format!("none-{}", std::process::id())).unwrap();
        {
            let err = ActorPorts::open(&domain, "actor-0")
                .err()
                .unwrap()
                .to_string();
            assert!(err.contains("no learner"), "{err}");
        }
        // Every port and node is gone: nothing of the test's run may stay behind.
        assert!(domain.remove_if_unused(true));
        assert!(!domain.root_dir().exists());
    }

    #[test]
    fn the_session_token_is_random_owner_only_and_checked() {
        let domain = RunDomain::new(&format!("token-{}", std::process::id())).unwrap();
        let a = create_session_token(&domain).unwrap();
        assert_ne!(a, 0);
        assert_eq!(read_session_token(&domain).unwrap(), a);
        let path = domain.session_token_path();
        let mode = std::fs::metadata(&path).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o600, "the token file is owner-only");
        let root_mode = std::fs::metadata(domain.root_dir())
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(
            root_mode & 0o077,
            0,
            "the root is owner-only: {root_mode:o}"
        );
        // A new incarnation gets a new token (2^-64 chance of a false failure).
        let b = create_session_token(&domain).unwrap();
        assert_ne!(a, b);
        assert_eq!(read_session_token(&domain).unwrap(), b);
        // A token others could have written is refused, naming why.
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o666)).unwrap();
        let err = read_session_token(&domain).unwrap_err().to_string();
        assert!(err.contains("mode 666"), "{err}");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        std::fs::write(&path, "zz\n").unwrap();
        let err = read_session_token(&domain).unwrap_err().to_string();
        assert!(err.contains("hex"), "{err}");
        // A token learned from elsewhere (an actor host's bridge) is stored the same way.
        install_session_token(&domain, 0x1234_5678_9abc_def0).unwrap();
        assert_eq!(read_session_token(&domain).unwrap(), 0x1234_5678_9abc_def0);
        let mode = std::fs::metadata(&path).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o600, "an installed token is owner-only");
        assert!(install_session_token(&domain, 0).is_err(), "0 is no token");
        std::fs::remove_file(&path).unwrap();
        assert!(
            read_session_token(&domain).is_err(),
            "a missing token is an error"
        );
        assert!(domain.remove_if_unused(true));
        assert!(!domain.root_dir().exists());
    }

    #[test]
    fn resume_files_round_trip_for_their_session_only() {
        use crate::checkpoint::ActorSnapshot;
        let domain = RunDomain::new(&format!("resume-{}", std::process::id())).unwrap();
        domain.owner_only_root().unwrap();
        let snap = ActorSnapshot {
            actor_id: 2,
            policy_version: 7,
            n_envs: 1,
            format: 1,
            bytes: vec![5; 33],
        };
        domain
            .write_resume_files(41, std::slice::from_ref(&snap))
            .unwrap();
        assert_eq!(domain.read_resume_file(2, 41).unwrap(), Some(snap));
        assert_eq!(
            domain.read_resume_file(2, 42).unwrap(),
            None,
            "another session's"
        );
        assert_eq!(domain.read_resume_file(3, 41).unwrap(), None, "no file");
        let path = domain.resume_file(2);
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[3] ^= 1;
        std::fs::write(&path, &bytes).unwrap();
        let e = domain.read_resume_file(2, 41).unwrap_err();
        assert!(e.to_string().contains("checksum"), "{e}");
        std::fs::remove_file(&path).unwrap();
        std::os::unix::fs::symlink("/etc/hostname", &path).unwrap();
        let e = domain.read_resume_file(2, 41).unwrap_err();
        assert!(e.to_string().contains("symbolic link"), "{e}");
        domain.remove_sampler_files();
        assert!(
            std::fs::symlink_metadata(&path).is_err(),
            "run-end cleanup takes it"
        );
        assert!(domain.purge().unwrap());
    }

    #[test]
    fn a_finished_domain_leaves_nothing_behind() {
        let domain = RunDomain::new(&format!("leftover-{}", std::process::id())).unwrap();
        {
            let _learner = LearnerPorts::create(&domain, 4).unwrap();
            let counters: Vec<_> = domain
                .shm_files()
                .into_iter()
                .filter(|f| f.to_string_lossy().ends_with(".global_mgmt"))
                .collect();
            assert_eq!(counters.len(), 1, "{:?}", domain.shm_files());
            let mode = std::fs::metadata(&counters[0])
                .unwrap()
                .permissions()
                .mode();
            assert_eq!(mode & 0o077, 0, "the node counter is owner-only: {mode:o}");
            assert!(
                !domain.remove_if_unused(true),
                "a live node keeps the domain"
            );
        }
        assert!(domain.remove_if_unused(true));
        assert_eq!(domain.shm_files(), Vec::<PathBuf>::new());
        assert!(!domain.root_dir().exists());
    }

    /// Set the modification time of `p` (a file or a directory) `by` into the past.
    fn backdate(p: &std::path::Path, by: Duration) {
        let f = std::fs::File::open(p).unwrap();
        f.set_modified(std::time::SystemTime::now() - by).unwrap();
    }

    /// A domain whose one node has come and gone, as a finished process leaves it, with its
    /// root directories backdated two hours.
    fn idle_domain(tag: &str) -> RunDomain {
        let domain = RunDomain::new(&format!("{tag}-{}", std::process::id())).unwrap();
        drop(domain.node("learner").unwrap());
        assert!(domain.root_dir().exists() && !domain.shm_files().is_empty());
        for d in [domain.root_dir(), domain.root_dir().join("nodes")] {
            backdate(&d, Duration::from_secs(7200));
        }
        domain
    }

    #[test]
    fn purge_removes_every_trace_but_never_under_a_live_node() {
        let domain = RunDomain::new(&format!("purge-{}", std::process::id())).unwrap();
        let node = domain.node("learner").unwrap();
        create_session_token(&domain).unwrap();
        std::fs::write(domain.root_dir().join("actor-0.sampler"), "x").unwrap();
        assert!(!domain.purge().unwrap(), "a live node keeps the domain");
        assert!(domain.session_token_path().exists() && !domain.shm_files().is_empty());
        drop(node);
        assert!(domain.purge().unwrap());
        assert_eq!(domain.shm_files(), Vec::<PathBuf>::new());
        assert!(!domain.root_dir().exists());
        assert!(
            domain.purge().unwrap(),
            "purging a purged domain is a no-op"
        );
    }

    #[test]
    fn the_sweep_removes_idle_domains_and_keeps_live_recent_and_resumable_ones() {
        let hour = Duration::from_secs(3600);
        let idle = idle_domain("sweep-idle");
        let resumable = idle_domain("sweep-resumable");
        std::fs::write(resumable.root_dir().join("actor-3.sampler"), "x").unwrap();
        // A segment its creator was killed before sizing: removed even where the domain stays.
        let empty = PathBuf::from(format!("/dev/shm/{}x.connection", resumable.shm_prefix()));
        std::fs::write(&empty, b"").unwrap();
        backdate(&empty, Duration::from_secs(5));
        backdate(&resumable.root_dir(), Duration::from_secs(7200));
        let live = idle_domain("sweep-live");
        let _node = live.node("actor-0").unwrap();
        backdate(&live.root_dir(), Duration::from_secs(7200));
        backdate(&live.root_dir().join("nodes"), Duration::from_secs(7200));
        let recent = RunDomain::new(&format!("sweep-recent-{}", std::process::id())).unwrap();
        drop(recent.node("learner").unwrap());
        // A node counter whose run root is gone, and one that is fresh.
        let pid = u64::from(std::process::id());
        let orphan = PathBuf::from(format!(
            "/dev/shm/qg{:012x}_x.global_mgmt",
            0xabc0_0000 + pid
        ));
        let fresh = PathBuf::from(format!(
            "/dev/shm/qg{:012x}_x.global_mgmt",
            0xabd0_0000 + pid
        ));
        std::fs::write(&orphan, [0u8; 16]).unwrap();
        std::fs::write(&fresh, [0u8; 16]).unwrap();
        backdate(&orphan, Duration::from_secs(7200));

        let mine: Vec<u64> = [&idle, &resumable, &live, &recent]
            .iter()
            .map(|d| d.name_bits)
            .chain([0xabc0_0000 + pid, 0xabd0_0000 + pid])
            .collect();
        let pick = |k: u64| mine.contains(&k);
        let report = sweep_domains_where(hour, false, pick);
        assert!(
            !idle.root_dir().exists() && idle.shm_files().is_empty(),
            "{report:?}"
        );
        assert!(
            resumable.root_dir().join("actor-3.sampler").exists(),
            "{report:?}"
        );
        assert!(
            live.root_dir().exists() && !live.shm_files().is_empty(),
            "{report:?}"
        );
        assert!(recent.root_dir().exists(), "{report:?}");
        assert!(!orphan.exists() && fresh.exists(), "{report:?}");
        let expected = SweepReport {
            removed: 1,
            alive: 1,
            resumable: 1,
            recent: 1,
            orphan_files: 1,
            empty_segments: vec![empty.clone()],
        };
        assert_eq!(report, expected);
        assert!(!empty.exists());

        sweep_domains_where(hour, true, pick);
        assert!(
            !resumable.root_dir().exists(),
            "--all takes resumable domains too"
        );
        assert!(live.root_dir().exists() && recent.root_dir().exists());
        drop(_node);
        for d in [live, recent] {
            assert!(d.purge().unwrap());
        }
        std::fs::remove_file(&fresh).unwrap();
    }

    #[test]
    fn actor_ids_round_trip_through_node_names() {
        assert_eq!(actor_id_of_node(&actor_node_name(17)), Some(17));
        assert_eq!(actor_id_of_node("learner"), None);
        assert_eq!(actor_id_of_node("actor-x"), None);
    }
}
