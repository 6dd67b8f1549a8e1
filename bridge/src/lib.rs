//! `quadgain-bridge`: one process per host, the only one that links zenoh, so that a run's
//! actors can run on other hosts than its learner (issue 18).
//!
//! On an actor host it will serve the run's iceoryx2 services locally as the learner does (so
//! `quadgain-actor --run-id ID` is unchanged); on the learner host it will join the learner's
//! services on behalf of the remote actors, one iceoryx2 node `actor-<id>` per remote actor.
//! Between them: [`link`] (one zenoh session, TLS with mutual authentication), [`wire`] (the
//! messages on it) and [`ledger`] (sequence numbers, cumulative acknowledgements and a
//! bounded resend window: every fragment trained on at most once, none lost silently).
//!
//! [`serve`] runs the glue of its role: [`actor_host`] (serve the run's services locally,
//! forward the actors' output) or [`learner_host`] (one `actor-<id>` node per remote actor).
//! See `docs/bridge.md`.

pub mod actor_host;
pub mod certs;
pub mod config;
pub mod ipc;
pub mod learner_host;
pub mod ledger;
pub mod link;
pub mod wire;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

pub use config::{BridgeConfig, FlagError, Flags};
pub use link::Traffic;

use quadgain_protocol::transport::{OpenError, TransportError};

use crate::link::{Link, LinkError};
use crate::wire::{HostRole, LinkMsg, WireError};

/// Why [`serve`] stopped.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The run's local iceoryx2 services failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The learner's services could not be opened (learner host).
    #[error(transparent)]
    Open(#[from] OpenError),
    /// A message's contents could not be decoded into the run's layouts.
    #[error(transparent)]
    Wire(#[from] WireError),
    /// A loan or send on a local port failed.
    #[error("iceoryx2: {0}")]
    Port(String),
    /// The learner's node went away without ordering the run's end (learner host).
    #[error("the learner of run {run_id:?} is gone (it ended without a shutdown order)")]
    LearnerGone {
        /// The run.
        run_id: String,
    },
    /// The status file could not be written.
    #[error("status file {path}: {source}")]
    Status {
        /// The file.
        path: String,
        /// Why.
        source: quadgain_protocol::private_fs::PrivateError,
    },
}

/// Why [`serve`] returned without a failure.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum End {
    /// `stop` was set (SIGINT/SIGTERM).
    #[default]
    Stopped,
    /// The learner ordered the run's end, and the bridge passed it on: the actor host's
    /// actors left (or the grace passed), or the learner host's learner exited.
    RunEnded,
}

/// What [`serve`] saw: the bridge's summary (printed as JSON when it ends) and the tests'.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ServeReport {
    /// Why it ended.
    pub end: End,
    /// Messages received and decoded.
    pub received: u64,
    /// Received bytes that were no message.
    pub malformed: u64,
    /// Times a peer appeared (a Hello was sent each time).
    pub peers_seen: u64,
    /// Fragments taken from local actors (actor host) or handed to the learner (learner host).
    pub fragments: u64,
    /// Actor states, likewise.
    pub states: u64,
    /// Items sent again after a reconnect (actor host).
    pub resent: u64,
    /// Second copies received and acknowledged again, not delivered (learner host).
    pub duplicates: u64,
    /// Items received ahead of a missing one, dropped until they come again (learner host).
    pub gaps: u64,
    /// Fragments still unacknowledged at the end (actor host): lost with this process.
    pub unacked_fragments: u64,
    /// States still unacknowledged at the end (actor host).
    pub unacked_states: u64,
    /// The most items the actor host's window held at once.
    pub window_peak: u64,
    /// What crossed the link.
    pub traffic: link::Traffic,
}

impl ServeReport {
    /// A message dropped as malformed (`why`: what did not decode): counted and logged, never
    /// the end of the bridge.
    fn malformed(&mut self, why: &dyn std::fmt::Display) {
        self.malformed += 1;
        tracing::warn!(error = %why, "malformed message dropped");
    }

    /// Add the link reader's counts.
    fn absorb(&mut self, o: &ServeReport) {
        self.received += o.received;
        self.malformed += o.malformed;
        self.peers_seen += o.peers_seen;
    }
}

/// How long [`serve`] waits for a message before it looks at `stop` again.
const STOP_CHECK: Duration = Duration::from_millis(500);

/// Run the bridge of `config`'s role until `stop` is set (or a failure).
pub fn serve(config: &BridgeConfig, stop: &AtomicBool) -> Result<ServeReport, BridgeError> {
    let link = Arc::new(Link::open(&config.link)?);
    tracing::info!(
        run_id = %config.run_id,
        role = ?config.link.role,
        host = format_args!("{:016x}", config.host),
        zenoh_id = %link.id(),
        listen = ?config.link.listen.iter().map(ToString::to_string).collect::<Vec<_>>(),
        connect = ?config.link.connect.iter().map(ToString::to_string).collect::<Vec<_>>(),
        tls = matches!(config.link.security, link::Security::Tls(_)),
        "bridge link open"
    );
    let report = match config.link.role {
        HostRole::ActorHost => actor_host::serve(config, Arc::clone(&link), stop),
        HostRole::LearnerHost => learner_host::serve(config, Arc::clone(&link), stop),
    }?;
    let report = ServeReport {
        traffic: link.traffic(),
        ..report
    };
    tracing::info!(
        end = ?report.end,
        received = report.received,
        malformed = report.malformed,
        fragments = report.fragments,
        unacked_fragments = report.unacked_fragments,
        "bridge stopping"
    );
    if let Ok(link) = Arc::try_unwrap(link) {
        link.close()?;
    }
    Ok(report)
}

/// The kind of a message, for logs.
pub fn kind(m: &LinkMsg) -> &'static str {
    match m {
        LinkMsg::Hello(_) => "hello",
        LinkMsg::Fragment { .. } => "fragment",
        LinkMsg::State { .. } => "state",
        LinkMsg::Ack { .. } => "ack",
        LinkMsg::Weights { .. } => "weights",
        LinkMsg::Control { .. } => "control",
        LinkMsg::Member { .. } => "member",
        LinkMsg::Alive { .. } => "alive",
    }
}
