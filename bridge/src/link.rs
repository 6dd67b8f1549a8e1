//! A thin wrapper around one zenoh session: the link between this host's bridge and the
//! others.
//!
//! - Peers are reached only through the endpoints given (`--listen` / `--connect`);
//!   multicast scouting is off and only the link protocol chosen is accepted.
//! - With [`TlsFiles`] the link is TLS with mutual authentication: each side shows a
//!   certificate signed by the deployment's CA and accepts only a peer that does the same. A
//!   peer without such a certificate never gets a session: it receives nothing and injects
//!   nothing. Without TLS the link is plain TCP, unauthenticated, only on explicit request
//!   ([`Security::InsecurePlainTcp`]).
//! - [`Link::send`] puts with `CongestionControl::Block` and zenoh's default (and only
//!   stable) reliability, `Reliable`: a slow peer slows the sender, nothing is dropped on a
//!   full queue. zenoh can still lose messages when a link closes; the ledger
//!   (`crate::ledger`) closes that gap.
//! - [`Link::recv_timeout`] blocks on a FIFO channel (no polling) and decodes the message.
//!
//! Each role publishes on one key of the run and subscribes to the other's:
//! `quadgain/<run key>/to-learner` (actor hosts → learner host) and
//! `quadgain/<run key>/to-actors` (learner host → actor hosts).

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::matching::{MatchingListener, MatchingStatus};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;

use crate::wire::{HostRole, LinkMsg, WireError};

/// The transport of an endpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Proto {
    /// Plain TCP.
    Tcp,
    /// TLS over TCP.
    Tls,
}

/// One `tcp/HOST:PORT` or `tls/HOST:PORT` endpoint.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    /// The transport written.
    pub proto: Proto,
    /// `HOST:PORT` (a name, an IPv4 address or a bracketed IPv6 address).
    pub addr: String,
}

/// Why a link setting is not usable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConfigError {
    /// An endpoint is not `tcp/HOST:PORT` or `tls/HOST:PORT`.
    #[error("{0:?} is no endpoint: write tcp/HOST:PORT (or tls/HOST:PORT)")]
    Endpoint(String),
    /// Neither a listen nor a connect endpoint.
    #[error("no endpoint: give --listen tcp/ADDR:PORT or --connect tcp/HOST:PORT")]
    NoEndpoint,
    /// A `tls/` endpoint without the TLS files.
    #[error("{0} asks for TLS but no --tls-cert/--tls-key/--tls-ca were given")]
    TlsWithoutFiles(String),
    /// A path that zenoh's configuration cannot carry.
    #[error("{flag} {path:?}: the path must be UTF-8 without control characters")]
    Path {
        /// The flag naming the file.
        flag: &'static str,
        /// The path.
        path: PathBuf,
    },
}

impl FromStr for Endpoint {
    type Err = ConfigError;

    fn from_str(s: &str) -> Result<Self, ConfigError> {
        let bad = || ConfigError::Endpoint(s.to_string());
        let (proto, addr) = if let Some(a) = s.strip_prefix("tcp/") {
            (Proto::Tcp, a)
        } else if let Some(a) = s.strip_prefix("tls/") {
            (Proto::Tls, a)
        } else {
            return Err(bad());
        };
        let (host, port) = addr.rsplit_once(':').ok_or_else(bad)?;
        let host_ok = !host.is_empty()
            && host
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || ".-_[]:".contains(c));
        if !host_ok || port.parse::<u16>().is_err() {
            return Err(bad());
        }
        Ok(Self {
            proto,
            addr: addr.to_string(),
        })
    }
}

impl fmt::Display for Endpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let p = match self.proto {
            Proto::Tcp => "tcp",
            Proto::Tls => "tls",
        };
        write!(f, "{p}/{}", self.addr)
    }
}

/// The deployment's TLS material, PEM files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsFiles {
    /// This host's certificate, signed by the CA (`--tls-cert`).
    pub cert: PathBuf,
    /// Its private key (`--tls-key`).
    pub key: PathBuf,
    /// The deployment's CA certificate (`--tls-ca`): peers must show a certificate it signed.
    pub ca: PathBuf,
}

/// How the link is protected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Security {
    /// Mutually authenticated TLS with the deployment's certificates.
    Tls(TlsFiles),
    /// Plain TCP: anyone who reaches the port is a peer. For a closed test network only.
    InsecurePlainTcp,
}

/// What [`Link::open`] needs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkConfig {
    /// This bridge's side.
    pub role: HostRole,
    /// `quadgain_protocol::message::run_key` of the run: names the keys.
    pub run_key: u64,
    /// Endpoints to listen on.
    pub listen: Vec<Endpoint>,
    /// Endpoints to connect to (retried until they answer).
    pub connect: Vec<Endpoint>,
    /// TLS or plain TCP.
    pub security: Security,
    /// Messages the receive channel holds before zenoh's receive thread waits (and, with
    /// it, the sender): at least the sum of the actor hosts' windows plus room for control.
    pub inbox: usize,
}

impl LinkConfig {
    /// Check the endpoints against the security chosen. With TLS every endpoint is TLS
    /// (`tcp/` is taken as TCP carrying TLS); without it a `tls/` endpoint is an error.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.listen.is_empty() && self.connect.is_empty() {
            return Err(ConfigError::NoEndpoint);
        }
        if let Security::Tls(files) = &self.security {
            for (flag, path) in [
                ("--tls-cert", &files.cert),
                ("--tls-key", &files.key),
                ("--tls-ca", &files.ca),
            ] {
                json_string(flag, path)?;
            }
        } else if let Some(e) = self
            .listen
            .iter()
            .chain(&self.connect)
            .find(|e| e.proto == Proto::Tls)
        {
            return Err(ConfigError::TlsWithoutFiles(e.to_string()));
        }
        Ok(())
    }

    fn locators(&self, endpoints: &[Endpoint]) -> String {
        // With credentials the link is QUIC (UDP, TLS 1.3 with mutual authentication), not
        // zenoh's TLS-over-TCP link: that one reads and writes one rustls stream from two
        // threads at once (zenoh-link-tls 1.10.2 `LinkUnicastTls`, an `UnsafeCell`; upstream
        // eclipse-zenoh/zenoh#2557, open), which here aborted a bridge in 2 of 5 paper runs
        // with "memory allocation of 140… bytes failed".
        let proto = match self.security {
            Security::Tls(_) => "quic",
            Security::InsecurePlainTcp => "tcp",
        };
        let list: Vec<String> = endpoints
            .iter()
            .map(|e| format!("\"{proto}/{}\"", e.addr))
            .collect();
        format!("[{}]", list.join(","))
    }

    /// The zenoh configuration of this link.
    fn zenoh_config(&self) -> Result<zenoh::Config, LinkError> {
        self.validate()?;
        let mut c = zenoh::Config::default();
        let mut set = |key: &str, value: &str| {
            c.insert_json5(key, value)
                .map_err(|e| LinkError::ConfigValue {
                    key: key.to_string(),
                    reason: e.to_string(),
                })
        };
        set("mode", "\"peer\"")?;
        set("scouting/multicast/enabled", "false")?;
        set("listen/endpoints", &self.locators(&self.listen))?;
        set("connect/endpoints", &self.locators(&self.connect))?;
        // zenoh reassembles and queues a message up to this size before our decoder sees it
        // (its default is 1 GiB): no larger than the largest message the decoder takes, with
        // room for zenoh's own framing.
        set(
            "transport/link/rx/max_message_size",
            &(crate::wire::MAX_LINK_MSG_BYTES + (1 << 20)).to_string(),
        )?;
        // Reconnect within 2 s of a peer coming back (zenoh doubles the wait up to this).
        set(
            "connect/retry",
            "{period_init_ms: 500, period_max_ms: 2000, period_increase_factor: 2}",
        )?;
        match &self.security {
            Security::Tls(f) => {
                set("transport/link/protocols", "[\"quic\"]")?;
                let ca = json_string("--tls-ca", &f.ca)?;
                let cert = json_string("--tls-cert", &f.cert)?;
                let key = json_string("--tls-key", &f.key)?;
                set("transport/link/tls/root_ca_certificate", &ca)?;
                set("transport/link/tls/listen_certificate", &cert)?;
                set("transport/link/tls/listen_private_key", &key)?;
                set("transport/link/tls/connect_certificate", &cert)?;
                set("transport/link/tls/connect_private_key", &key)?;
                set("transport/link/tls/enable_mtls", "true")?;
                set("transport/link/tls/verify_name_on_connect", "true")?;
            }
            Security::InsecurePlainTcp => set("transport/link/protocols", "[\"tcp\"]")?,
        }
        Ok(c)
    }
}

/// `path` as a JSON5 string literal.
fn json_string(flag: &'static str, path: &Path) -> Result<String, ConfigError> {
    let bad = || ConfigError::Path {
        flag,
        path: path.to_path_buf(),
    };
    let s = path.to_str().ok_or_else(bad)?;
    if s.chars().any(char::is_control) {
        return Err(bad());
    }
    Ok(format!(
        "\"{}\"",
        s.replace('\\', "\\\\").replace('"', "\\\"")
    ))
}

/// Why the link failed.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The settings are unusable.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// zenoh refused a configuration value.
    #[error("zenoh configuration {key}: {reason}")]
    ConfigValue {
        /// The key.
        key: String,
        /// zenoh's message.
        reason: String,
    },
    /// zenoh failed to open the session or declare an entity.
    #[error("zenoh could not {what}: {reason}")]
    Zenoh {
        /// What was being done.
        what: &'static str,
        /// zenoh's message.
        reason: String,
    },
    /// A message could not be encoded.
    #[error(transparent)]
    Wire(#[from] WireError),
    /// The session is closed: no more messages.
    #[error("the link is closed")]
    Closed,
}

fn zenoh_err(what: &'static str) -> impl FnOnce(zenoh::Error) -> LinkError {
    move |e| LinkError::Zenoh {
        what,
        reason: e.to_string(),
    }
}

/// What [`Link::recv_timeout`] got.
#[derive(Debug)]
pub enum Received {
    /// A message.
    Msg(LinkMsg),
    /// Bytes that are no message (counted and logged by the caller; the link goes on).
    Malformed(WireError),
    /// Nothing within the timeout.
    Timeout,
}

/// An open link: one zenoh session, a publisher on this role's key, a subscriber on the
/// other's.
pub struct Link {
    session: zenoh::Session,
    publisher: Publisher<'static>,
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    matching: MatchingListener<FifoChannelHandler<MatchingStatus>>,
    traffic: Counters,
}

/// What crossed a link, in messages and payload bytes (zenoh's, TCP's and TLS's framing not
/// included).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Traffic {
    /// Messages put.
    pub sent: u64,
    /// Their encoded bytes.
    pub sent_bytes: u64,
    /// Samples received (messages and malformed ones).
    pub received: u64,
    /// Their bytes.
    pub received_bytes: u64,
}

#[derive(Default)]
struct Counters {
    sent: AtomicU64,
    sent_bytes: AtomicU64,
    received: AtomicU64,
    received_bytes: AtomicU64,
}

/// The key a role publishes on.
pub fn key(run_key: u64, to: HostRole) -> String {
    let dir = match to {
        HostRole::LearnerHost => "to-learner",
        HostRole::ActorHost => "to-actors",
    };
    format!("quadgain/{run_key:016x}/{dir}")
}

impl Link {
    /// Open the session with `config` and declare this role's publisher and subscriber.
    /// Returns once listening; connections to `connect` endpoints are made (and remade)
    /// in the background.
    pub fn open(config: &LinkConfig) -> Result<Self, LinkError> {
        let zc = config.zenoh_config()?;
        let session = zenoh::open(zc)
            .wait()
            .map_err(zenoh_err("open a session"))?;
        let (out_to, in_to) = match config.role {
            HostRole::ActorHost => (HostRole::LearnerHost, HostRole::ActorHost),
            HostRole::LearnerHost => (HostRole::ActorHost, HostRole::LearnerHost),
        };
        let publisher = session
            .declare_publisher(key(config.run_key, out_to))
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(zenoh_err("declare the publisher"))?;
        let subscriber = session
            .declare_subscriber(key(config.run_key, in_to))
            .with(zenoh::handlers::FifoChannel::new(config.inbox.max(1)))
            .wait()
            .map_err(zenoh_err("declare the subscriber"))?;
        let matching = publisher
            .matching_listener()
            .wait()
            .map_err(zenoh_err("declare the matching listener"))?;
        Ok(Self {
            session,
            publisher,
            subscriber,
            matching,
            traffic: Counters::default(),
        })
    }

    /// What crossed this link so far.
    pub fn traffic(&self) -> Traffic {
        let t = &self.traffic;
        Traffic {
            sent: t.sent.load(Ordering::Relaxed),
            sent_bytes: t.sent_bytes.load(Ordering::Relaxed),
            received: t.received.load(Ordering::Relaxed),
            received_bytes: t.received_bytes.load(Ordering::Relaxed),
        }
    }

    /// Send `msg` to the other side. Blocks while zenoh's queue is full. A message sent
    /// while no peer subscribes is lost (the ledger resends what matters).
    pub fn send(&self, msg: &LinkMsg) -> Result<(), LinkError> {
        let bytes = msg.encode()?;
        let n = bytes.len() as u64;
        self.publisher
            .put(bytes)
            .wait()
            .map_err(zenoh_err("put a message"))?;
        self.traffic.sent.fetch_add(1, Ordering::Relaxed);
        self.traffic.sent_bytes.fetch_add(n, Ordering::Relaxed);
        Ok(())
    }

    /// The next message from the other side, waiting at most `timeout`.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<Received, LinkError> {
        match self.subscriber.recv_timeout(timeout) {
            Ok(Some(sample)) => {
                let bytes = sample.payload().to_bytes();
                self.traffic.received.fetch_add(1, Ordering::Relaxed);
                self.traffic
                    .received_bytes
                    .fetch_add(bytes.len() as u64, Ordering::Relaxed);
                Ok(match LinkMsg::decode(&bytes) {
                    Ok(m) => Received::Msg(m),
                    Err(e) => Received::Malformed(e),
                })
            }
            Ok(None) => Ok(Received::Timeout),
            Err(_) => Err(LinkError::Closed),
        }
    }

    /// True if some peer subscribes to what this side sends now.
    pub fn has_peer(&self) -> Result<bool, LinkError> {
        Ok(self
            .publisher
            .matching_status()
            .wait()
            .map_err(zenoh_err("read the matching status"))?
            .matching())
    }

    /// Wait until a peer subscribes to what this side sends, at most `timeout`; true if one
    /// does. Blocks on zenoh's matching notifications (no polling).
    pub fn wait_for_peer(&self, timeout: Duration) -> Result<bool, LinkError> {
        if self.has_peer()? {
            return Ok(true);
        }
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(false);
            }
            match self.matching.recv_timeout(left) {
                Ok(Some(s)) if s.matching() => return Ok(true),
                Ok(Some(_)) => {}
                Ok(None) => return self.has_peer(),
                Err(_) => return Err(LinkError::Closed),
            }
        }
    }

    /// The next change of "a peer subscribes" (true: a peer came, false: the last one went),
    /// waiting at most `timeout` (None if nothing changed).
    pub fn peer_change(&self, timeout: Duration) -> Result<Option<bool>, LinkError> {
        match self.matching.recv_timeout(timeout) {
            Ok(s) => Ok(s.map(|s| s.matching())),
            Err(_) => Err(LinkError::Closed),
        }
    }

    /// This session's zenoh id (for logs).
    pub fn id(&self) -> String {
        self.session.zid().to_string()
    }

    /// Close the session.
    pub fn close(self) -> Result<(), LinkError> {
        self.session
            .close()
            .wait()
            .map_err(zenoh_err("close the session"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenoh_reassembles_no_message_larger_than_the_decoder_takes() {
        let config = LinkConfig {
            role: HostRole::LearnerHost,
            run_key: 1,
            listen: vec!["tcp/127.0.0.1:7447".parse().expect("an endpoint")],
            connect: Vec::new(),
            security: Security::InsecurePlainTcp,
            inbox: 16,
        };
        let z = config.zenoh_config().expect("a valid link config");
        let max: usize = z
            .get_json("transport/link/rx/max_message_size")
            .expect("the key is set")
            .parse()
            .expect("a number");
        assert_eq!(max, crate::wire::MAX_LINK_MSG_BYTES + (1 << 20));
        assert!(max < 1 << 30, "below zenoh's default of 1 GiB");
    }
}
