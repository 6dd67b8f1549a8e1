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
//! **Not done yet:** the iceoryx2 glue. [`serve`] only opens the link, greets peers and logs
//! what arrives. See `docs/bridge.md`.

pub mod config;
pub mod ledger;
pub mod link;
pub mod wire;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

pub use config::{BridgeConfig, FlagError, Flags};

use crate::link::{Link, LinkError, Received};
use crate::wire::{Hello, LinkMsg, WIRE_VERSION};

/// Why [`serve`] stopped.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
}

/// What [`serve`] saw, for its last log line and for tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServeReport {
    /// Messages received and decoded.
    pub received: u64,
    /// Received bytes that were no message.
    pub malformed: u64,
    /// Times a peer appeared (a Hello was sent each time).
    pub peers_seen: u64,
}

/// How long [`serve`] waits for a message before it looks at `stop` again.
const STOP_CHECK: Duration = Duration::from_millis(500);

/// Run the bridge until `stop` is set. **For now** it only opens the link, sends a
/// [`Hello`] whenever a peer appears, and logs each message received (its kind) and each
/// malformed one; the iceoryx2 side (serving or joining the run's services, the ledger's
/// acknowledgements and resends) is the next step.
pub fn serve(config: &BridgeConfig, stop: &AtomicBool) -> Result<ServeReport, BridgeError> {
    let link = Link::open(&config.link)?;
    tracing::info!(
        run_id = %config.run_id,
        role = ?config.link.role,
        host = format_args!("{:016x}", config.host),
        zenoh_id = %link.id(),
        listen = ?config.link.listen.iter().map(ToString::to_string).collect::<Vec<_>>(),
        connect = ?config.link.connect.iter().map(ToString::to_string).collect::<Vec<_>>(),
        tls = matches!(config.link.security, link::Security::Tls(_)),
        "bridge link open (iceoryx2 side not implemented yet: logging only)"
    );
    let hello = LinkMsg::Hello(Hello {
        wire_version: WIRE_VERSION,
        host: config.host,
        role: config.link.role,
        run_key: config.link.run_key,
        session: 0,
        streams: Vec::new(),
    });
    let mut report = ServeReport::default();
    // A peer that subscribed before the matching listener existed sends no change.
    let mut had_peer = link.has_peer()?;
    if had_peer {
        report.peers_seen += 1;
        link.send(&hello)?;
    }
    while !stop.load(Ordering::Relaxed) {
        // Peer changes are queued by zenoh; take those already there without waiting.
        while let Some(now) = link.peer_change(Duration::ZERO)? {
            if now && !had_peer {
                report.peers_seen += 1;
                tracing::info!("peer subscribed: sending hello");
                link.send(&hello)?;
            } else if !now && had_peer {
                tracing::warn!("no peer subscribes any more");
            }
            had_peer = now;
        }
        match link.recv_timeout(STOP_CHECK)? {
            Received::Msg(m) => {
                report.received += 1;
                tracing::info!(kind = kind(&m), "received");
            }
            Received::Malformed(e) => {
                report.malformed += 1;
                tracing::warn!(error = %e, "malformed message dropped");
            }
            Received::Timeout => {}
        }
    }
    tracing::info!(
        received = report.received,
        malformed = report.malformed,
        "bridge stopping"
    );
    link.close()?;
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
