//! The learner host's glue: join the learner's services on behalf of the remote actors.
//!
//! Two threads. The **broadcast thread** opens the learner's weights and control like a live
//! evaluator ([`FollowerPorts`], node [`BROADCAST_NODE`]), reads the session token, blocks on
//! the learner's `wake_actors` event and sends the newest weights and control over the link
//! (and keeps them, for the `Hello`s to come). The **main thread** blocks on the link: per
//! remote actor id it opens [`SenderPorts`] as node `actor-<id>` and publishes the actor's
//! membership, states and fragments on them unchanged (the learner validates them); after each
//! hand-over a subscriber took it acknowledges cumulatively; an item the learner's buffer
//! refused waits and is offered again ([`RETRY`]). An actor's node goes when its host's `Alive`
//! no longer lists it, or when nothing came from its host for the lease (`--host-lease-s`).
//!
//! A fresh bridge (a restart) knows no stream: it takes each actor host's `Hello` positions
//! (first unacknowledged) as where its streams go on; what the killed bridge handed over but
//! could not acknowledge comes again and the learner drops it as a second copy (by actor,
//! incarnation and sequence number). The bridge ends when the learner's node is gone: after the
//! learner's shutdown order that is the run's end; before it, a failure
//! ([`BridgeError::LearnerGone`]).

use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use quadgain_protocol::message::{FragmentHeader, MemberMsg, StateHeader, run_state};
use quadgain_protocol::transport::{
    FollowerPorts, LEARNER_NODE, RunDomain, SenderPorts, actor_node_name, open_patiently,
    read_session_token, wait_events,
};

use crate::ipc::Remote;
use crate::ledger::{Accept, Newest, ReceiveLedger, StreamId};
use crate::link::{Link, Received};
use crate::wire::{
    Hello, HostId, HostRole, LinkMsg, WIRE_VERSION, header_bytes, header_from_bytes,
    records_from_bytes, slice_bytes,
};
use crate::{BridgeConfig, BridgeError, End, STOP_CHECK, ServeReport, kind};

/// Node name of the learner host's subscriber of the broadcasts.
pub const BROADCAST_NODE: &str = "bridge-broadcasts";
/// How soon an item the learner's buffer refused is offered again.
const RETRY: Duration = Duration::from_millis(20);
/// How long the bridge waits for the learner's services at start.
const OPEN_TIMEOUT: Duration = Duration::from_secs(120);
/// How long the learner's node may be unlisted before the learner counts as gone.
const LEARNER_GONE_AFTER: Duration = Duration::from_secs(2);
/// After the learner ended the run and exited: how long the bridge stays at most, so that the
/// shutdown order (queued behind weights on a slow link) reaches the actor hosts and their
/// actors leave; it goes as soon as no remote actor is left.
pub const END_LINGER: Duration = Duration::from_secs(10);

/// The newest weights and control sent, for the next `Hello`.
#[derive(Default)]
struct Latest {
    weights: Option<LinkMsg>,
    control: Option<LinkMsg>,
}

/// The broadcast thread: forwards the learner's newest weights and control.
fn broadcasts(
    domain: &RunDomain,
    link: &Link,
    latest: &Mutex<Latest>,
    token: mpsc::Sender<u64>,
    shutdown: &AtomicBool,
    stop: &AtomicBool,
) -> Result<(), BridgeError> {
    let Some(ports) = open_patiently(OPEN_TIMEOUT, &|| stop.load(Ordering::Relaxed), || {
        FollowerPorts::open(domain, BROADCAST_NODE)
    })?
    else {
        return Ok(());
    };
    let session = read_session_token(domain)?;
    tracing::info!(
        session = format_args!("{session:016x}"),
        "joined the learner's services"
    );
    let _ = token.send(session);
    let mut weights = Newest::new(session);
    let mut control = Newest::new(session);
    while !stop.load(Ordering::Relaxed) {
        wait_events(&ports.wake, STOP_CHECK)?;
        let mut newest_c = None;
        while let Some(s) = ports
            .control
            .receive()
            .map_err(crate::ipc::port("receive control"))?
        {
            newest_c = Some(*s.payload());
        }
        if let Some(c) = newest_c
            && c.msg.session == session
            && control.offer(session, c.msg.seq)
        {
            if c.state == run_state::SHUTDOWN {
                shutdown.store(true, Ordering::Release);
            }
            let m = LinkMsg::Control {
                version: c.msg.seq,
                msg: header_bytes(&c),
            };
            link.send(&m)?;
            latest
                .lock()
                .expect("never poisoned: no panics under it")
                .control = Some(m);
        }
        let mut newest_w = None;
        while let Some(s) = ports
            .weights
            .receive()
            .map_err(crate::ipc::port("receive weights"))?
        {
            let h = *s.user_header();
            newest_w = Some(LinkMsg::Weights {
                version: h.msg.policy_version,
                header: header_bytes(&h),
                params: slice_bytes(s.payload()),
            });
        }
        if let Some(m @ LinkMsg::Weights { version, .. }) = newest_w
            && weights.offer(session, version)
        {
            link.send(&m)?;
            latest
                .lock()
                .expect("never poisoned: no panics under it")
                .weights = Some(m);
        }
    }
    Ok(())
}

/// A waiting item decoded for the learner.
enum Item {
    State(StateHeader, Vec<u8>),
    /// The header boxed: 864 bytes beside a state's few.
    Fragment(
        Box<FragmentHeader>,
        Vec<quadgain_protocol::message::StepRecord>,
    ),
}

/// An item waiting to be handed to the learner.
struct Pending {
    seq: u64,
    msg: LinkMsg,
}

/// The main thread's state.
struct LearnerHost<'a> {
    config: &'a BridgeConfig,
    link: &'a Link,
    domain: RunDomain,
    session: u64,
    latest: &'a Mutex<Latest>,
    /// One ledger per actor-host bridge (by its host id, fresh at each start of that bridge:
    /// a restarted bridge numbers its streams from 0 again).
    ledgers: BTreeMap<HostId, ReceiveLedger>,
    /// Per stream, items in order not yet taken by the learner.
    pending: BTreeMap<(HostId, StreamId), VecDeque<Pending>>,
    /// The remote actors, by id.
    remotes: BTreeMap<u32, Remote>,
    /// When each actor host was last heard from.
    hosts: BTreeMap<HostId, Instant>,
    /// Whether the learner ordered the run's end (the broadcast thread saw it).
    shutdown: &'a AtomicBool,
    /// When the learner's node was last listed alive.
    learner_seen: Instant,
    report: ServeReport,
}

impl LearnerHost<'_> {
    fn hello(&self) -> LinkMsg {
        LinkMsg::Hello(Hello {
            wire_version: WIRE_VERSION,
            host: self.config.host,
            role: HostRole::LearnerHost,
            run_key: self.config.link.run_key,
            session: self.session,
            // Positions go as host-addressed `Ack`s before it (see `greet`): one key reaches
            // every actor host, and two bridges of one host may number one stream differently.
            streams: Vec::new(),
        })
    }

    /// Every position as an `Ack` to its host, then Hello, then the newest weights and control.
    fn greet(&self) -> Result<(), BridgeError> {
        for (&host, ledger) in &self.ledgers {
            for p in ledger.positions() {
                self.link.send(&LinkMsg::Ack {
                    host,
                    stream: p.stream,
                    upto: p.seq,
                })?;
            }
        }
        self.link.send(&self.hello())?;
        let (w, c) = {
            let l = self
                .latest
                .lock()
                .expect("never poisoned: no panics under it");
            (l.weights.clone(), l.control.clone())
        };
        for m in [c, w].into_iter().flatten() {
            self.link.send(&m)?;
        }
        Ok(())
    }

    fn remote(&mut self, host: HostId, actor: u32) -> Result<&mut Remote, BridgeError> {
        if self.remotes.get(&actor).is_some_and(|r| r.host != host) {
            tracing::warn!(actor, "actor id moved to another host");
            self.remotes.remove(&actor);
        }
        if !self.remotes.contains_key(&actor) {
            let ports = SenderPorts::open(&self.domain, &actor_node_name(actor))?;
            tracing::info!(
                actor,
                host = format_args!("{host:016x}"),
                "remote actor node open"
            );
            self.remotes.insert(actor, Remote::new(host, ports));
        }
        Ok(self.remotes.get_mut(&actor).expect("inserted above"))
    }

    fn drop_actor(&mut self, actor: u32, why: &str) {
        if self.remotes.remove(&actor).is_some() {
            tracing::info!(actor, why, "remote actor node closed");
        }
        self.pending.retain(|(_, s), _| s.actor != actor);
    }

    fn handle(&mut self, msg: LinkMsg) -> Result<(), BridgeError> {
        match msg {
            LinkMsg::Hello(h) if h.role == HostRole::ActorHost => {
                if h.run_key != self.config.link.run_key {
                    return Ok(());
                }
                self.hosts.insert(h.host, Instant::now());
                // Streams this bridge has not seen (it restarted, or they are new) go on from
                // where the actor host still holds items; the others are known here, and a
                // resend of what was delivered is acknowledged again.
                let ledger = self.ledgers.entry(h.host).or_default();
                let adopted = h.streams.iter().filter(|p| ledger.adopt(**p)).count();
                tracing::info!(
                    host = format_args!("{:016x}", h.host),
                    adopted,
                    "actor host says hello"
                );
                self.greet()?;
            }
            LinkMsg::Member { host, stream, msg } => {
                self.hosts.insert(host, Instant::now());
                if !self.plausible(stream) {
                    return Ok(());
                }
                match header_from_bytes::<MemberMsg>("member", &msg.0) {
                    Ok(m) => {
                        self.remote(host, stream.actor)?.member(&m)?;
                    }
                    Err(e) => self.report.malformed(&e),
                }
            }
            LinkMsg::State {
                host, stream, seq, ..
            }
            | LinkMsg::Fragment {
                host, stream, seq, ..
            } => {
                self.hosts.insert(host, Instant::now());
                if !self.plausible(stream) {
                    return Ok(());
                }
                let ledger = self.ledgers.entry(host).or_default();
                let next = ledger.ack_upto(stream).unwrap_or(0);
                let key = (host, stream);
                let queued = self.pending.get(&key).map_or(0, |q| q.len() as u64);
                if seq < next {
                    // Delivered before: acknowledge again (the ack may have been lost).
                    let _ = ledger.accept(stream, seq);
                    self.report.duplicates += 1;
                    self.link.send(&LinkMsg::Ack {
                        host,
                        stream,
                        upto: next,
                    })?;
                } else if seq < next + queued {
                    // Already waiting here.
                } else if seq == next + queued {
                    self.pending
                        .entry(key)
                        .or_default()
                        .push_back(Pending { seq, msg });
                    self.deliver(key)?;
                } else {
                    self.report.gaps += 1;
                    tracing::debug!(
                        seq,
                        expected = next + queued,
                        "gap: dropped, it comes again"
                    );
                }
            }
            LinkMsg::Alive { host, actors } => {
                self.hosts.insert(host, Instant::now());
                let gone: Vec<u32> = self
                    .remotes
                    .iter()
                    .filter(|(id, r)| r.host == host && !actors.iter().any(|s| s.actor == **id))
                    .map(|(id, _)| *id)
                    .collect();
                for id in gone {
                    self.drop_actor(id, "its host no longer lists it alive");
                }
            }
            other => tracing::debug!(kind = kind(&other), "not for the learner host: ignored"),
        }
        Ok(())
    }

    /// Whether `stream` names an actor id a run can have (`0..MAX_ACTOR_ID`); another is a
    /// malformed message, refused before it opens a node for that id.
    fn plausible(&mut self, stream: StreamId) -> bool {
        if stream.actor < quadgain_protocol::message::MAX_ACTOR_ID {
            return true;
        }
        self.report.malformed += 1;
        tracing::warn!(
            actor = stream.actor,
            "message for an actor id no run has: dropped"
        );
        false
    }

    /// Hand the waiting items of `(host, stream)` to the learner in order until one is refused.
    /// An item that does not decode is dropped as malformed and acknowledged like a delivered
    /// one, so the stream goes on (its sender holds nothing the learner could take).
    fn deliver(&mut self, key: (HostId, StreamId)) -> Result<(), BridgeError> {
        let (host, stream) = key;
        loop {
            let Some(front) = self.pending.get(&key).and_then(|q| q.front()) else {
                return Ok(());
            };
            let seq = front.seq;
            let fragment = matches!(front.msg, LinkMsg::Fragment { .. });
            let decoded = match &front.msg {
                LinkMsg::State { header, bytes, .. } => {
                    header_from_bytes::<StateHeader>("state header", &header.0)
                        .map(|h| Item::State(h, bytes.0.clone()))
                }
                LinkMsg::Fragment {
                    header, records, ..
                } => header_from_bytes::<FragmentHeader>("fragment header", &header.0)
                    .and_then(|h| Ok(Item::Fragment(Box::new(h), records_from_bytes(&records.0)?))),
                _ => unreachable!("only states and fragments wait"),
            };
            let delivered = decoded.is_ok();
            let taken = match decoded {
                Ok(Item::State(h, bytes)) => self.remote(host, stream.actor)?.state(&h, &bytes)?,
                Ok(Item::Fragment(h, records)) => {
                    self.remote(host, stream.actor)?.fragment(&h, &records)?
                }
                // The learner judges what it receives; what cannot even be handed to it is
                // the link's to refuse.
                Err(e) => {
                    self.report.malformed(&e);
                    true
                }
            };
            if !taken {
                return Ok(());
            }
            let accepted = self.ledgers.entry(host).or_default().accept(stream, seq);
            debug_assert_eq!(accepted, Accept::Deliver);
            match (delivered, fragment) {
                (false, _) => {}
                (true, true) => self.report.fragments += 1,
                (true, false) => self.report.states += 1,
            }
            self.pending
                .get_mut(&key)
                .expect("the key's queue was found with a front just above")
                .pop_front();
            self.link.send(&LinkMsg::Ack {
                host,
                stream,
                upto: seq + 1,
            })?;
        }
    }

    fn any_pending(&self) -> bool {
        self.pending.values().any(|q| !q.is_empty())
    }

    /// Whether the learner has ended the run and exited; gone without its shutdown order is a
    /// failure.
    fn learner_ended_run(&mut self) -> Result<bool, BridgeError> {
        if self.domain.alive_nodes()?.iter().any(|n| n == LEARNER_NODE) {
            self.learner_seen = Instant::now();
            return Ok(false);
        }
        if self.shutdown.load(Ordering::Acquire) {
            return Ok(true);
        }
        if self.learner_seen.elapsed() >= LEARNER_GONE_AFTER {
            return Err(BridgeError::LearnerGone {
                run_id: self.config.run_id.clone(),
            });
        }
        Ok(false)
    }

    /// Retry refused items; close the actors of hosts silent past the lease.
    fn tick(&mut self) -> Result<(), BridgeError> {
        let streams: Vec<(HostId, StreamId)> = self.pending.keys().copied().collect();
        for s in streams {
            self.deliver(s)?;
        }
        let lease = self.config.host_lease;
        let lost: Vec<HostId> = self
            .hosts
            .iter()
            .filter(|(_, t)| t.elapsed() > lease)
            .map(|(h, _)| *h)
            .collect();
        for h in lost {
            self.hosts.remove(&h);
            let ids: Vec<u32> = self
                .remotes
                .iter()
                .filter(|(_, r)| r.host == h)
                .map(|(id, _)| *id)
                .collect();
            for id in ids {
                self.drop_actor(id, "its host was silent past the lease");
            }
        }
        Ok(())
    }
}

/// Run the learner host until the learner is gone or `stop`.
pub(crate) fn serve(
    config: &BridgeConfig,
    link: Arc<Link>,
    stop: &AtomicBool,
) -> Result<ServeReport, BridgeError> {
    let domain = RunDomain::new(&config.run_id)?;
    let latest = Mutex::new(Latest::default());
    let shutdown = AtomicBool::new(false);
    // The broadcast thread stops when the main thread does, whatever ended it.
    let thread_stop = AtomicBool::new(false);
    let (tx, rx) = mpsc::channel();
    std::thread::scope(|scope| {
        let b = {
            let (domain, link, latest) = (domain.clone(), &link, &latest);
            let (shutdown, thread_stop) = (&shutdown, &thread_stop);
            scope.spawn(move || {
                let r = broadcasts(&domain, link, latest, tx, shutdown, thread_stop);
                if r.is_err() {
                    thread_stop.store(true, Ordering::Relaxed);
                }
                r
            })
        };
        let result = (|| -> Result<ServeReport, BridgeError> {
            let session = loop {
                if stop.load(Ordering::Relaxed) || thread_stop.load(Ordering::Relaxed) {
                    return Ok(ServeReport::default());
                }
                match rx.recv_timeout(STOP_CHECK) {
                    Ok(s) => break s,
                    Err(mpsc::RecvTimeoutError::Timeout) => {}
                    // The broadcast thread ended: its error is reported by join.
                    Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(ServeReport::default()),
                }
            };
            let mut host = LearnerHost {
                config,
                link: &link,
                domain,
                session,
                latest: &latest,
                ledgers: BTreeMap::new(),
                pending: BTreeMap::new(),
                remotes: BTreeMap::new(),
                hosts: BTreeMap::new(),
                shutdown: &shutdown,
                learner_seen: Instant::now(),
                report: ServeReport::default(),
            };
            let end = main_loop(&mut host, stop, &thread_stop)?;
            Ok(ServeReport { end, ..host.report })
        })();
        thread_stop.store(true, Ordering::Relaxed);
        let b = b.join().expect("the broadcast thread does not panic");
        let report = result?;
        b.map(|()| report)
    })
}

fn main_loop(
    host: &mut LearnerHost<'_>,
    stop: &AtomicBool,
    thread_stop: &AtomicBool,
) -> Result<End, BridgeError> {
    let mut had_peer = host.link.has_peer()?;
    if had_peer {
        host.report.peers_seen += 1;
        host.greet()?;
    }
    let mut last_tick = Instant::now();
    let mut ended: Option<Instant> = None;
    while !stop.load(Ordering::Relaxed) && !thread_stop.load(Ordering::Relaxed) {
        if let Some(t) = ended
            && (host.remotes.is_empty() || t.elapsed() >= END_LINGER)
        {
            tracing::info!(
                remote_actors = host.remotes.len(),
                "the learner ended the run and exited: stopping"
            );
            return Ok(End::RunEnded);
        }
        while let Some(now) = host.link.peer_change(Duration::ZERO)? {
            if now && !had_peer {
                host.report.peers_seen += 1;
                tracing::info!("an actor host subscribed: sending hello");
                host.greet()?;
            }
            had_peer = now;
        }
        let wait = if host.any_pending() {
            RETRY
        } else {
            STOP_CHECK
        };
        match host.link.recv_timeout(wait)? {
            Received::Msg(m) => {
                host.report.received += 1;
                host.handle(m)?;
            }
            Received::Malformed(e) => host.report.malformed(&e),
            Received::Timeout => {}
        }
        if host.any_pending() || last_tick.elapsed() >= STOP_CHECK {
            let check = last_tick.elapsed() >= STOP_CHECK;
            last_tick = Instant::now();
            host.tick()?;
            if check && ended.is_none() && host.learner_ended_run()? {
                // The remote actors have the shutdown order, or it is on its way.
                ended = Some(Instant::now());
            }
        }
    }
    Ok(End::Stopped)
}
