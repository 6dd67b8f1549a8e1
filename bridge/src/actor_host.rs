//! The actor host's glue: serve the run's iceoryx2 services locally as the learner does, and
//! carry them over the link.
//!
//! Two threads. The **link reader** blocks on the link (`recv_timeout`) and on peer changes,
//! passes what arrives to the main thread through a channel and wakes it through the run's
//! `wake_learner` event (the one the local actors notify, so the main thread waits on a single
//! listener). The **main thread** owns every iceoryx2 port: on the learner host's first
//! `Hello` it installs the learner's session token in the local run root and creates the run's
//! services (`LearnerPorts::create`); it republishes the newest weights and control, forwards
//! the local actors' membership, states and fragments (these through the [`SendWindow`]:
//! while the window is full it takes no fragment, and the local actors wait as they do for a
//! slow learner), resends every unacknowledged item after each learner `Hello`, and reports
//! the local actors' liveness every [`ALIVE_EVERY`]. A stream is one actor incarnation (the
//! `incarnation` its messages carry); a stream of a gone incarnation is retired once all its
//! items are acknowledged. After the learner's shutdown order it ends once the local actors
//! have left and the window is empty (at most [`END_GRACE`] later).

use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use quadgain_protocol::layout::N_PARAMS;
use quadgain_protocol::message::{ControlMsg, MsgHeader, WeightsHeader, member_kind, run_state};
use quadgain_protocol::transport::{
    LearnerPorts, RunDomain, actor_id_of_node, install_session_token, wait_events,
};

use crate::ledger::{Newest, SendWindow, StreamId, WindowFull};
use crate::link::{Link, Received};
use crate::wire::{
    Bytes, Hello, HostRole, LinkMsg, WIRE_VERSION, WireError, header_bytes, header_from_bytes,
    params_from_bytes, slice_bytes,
};
use crate::{BridgeConfig, BridgeError, End, STOP_CHECK, ServeReport, ipc, kind};

/// How often the local actors' liveness is reported (and the broadcasts' connections updated).
pub const ALIVE_EVERY: Duration = Duration::from_secs(1);
/// After the learner's shutdown order: how long the bridge waits at most for the local actors
/// to leave and its window to empty.
pub const END_GRACE: Duration = Duration::from_secs(20);
/// Once the local actors have left after the shutdown order: how long the bridge waits at most
/// for its window to empty.
const DRAIN_GRACE: Duration = Duration::from_secs(3);
/// Shortest time between two writes of the status file.
const STATUS_EVERY: Duration = Duration::from_millis(100);
/// How often a `Hello` is repeated while no learner `Hello` has come back.
const HELLO_RETRY: Duration = Duration::from_secs(2);

/// How long unacknowledged items may wait without any acknowledgement before they are sent
/// again; doubled after each resend that brings none, up to [`RESEND_MAX`].
const RESEND_AFTER: Duration = Duration::from_secs(5);

/// The longest wait between two resends without progress.
const RESEND_MAX: Duration = Duration::from_secs(60);

/// What the link reader hands to the main thread.
enum Inbound {
    Msg(LinkMsg),
    /// A peer appeared (true) or none is left (false).
    Peer(bool),
}

/// An item of the send window: a state or a fragment, without its sequence number.
enum Item {
    State { header: Bytes, bytes: Bytes },
    Fragment { header: Bytes, records: Bytes },
}

impl Item {
    fn is_fragment(&self) -> bool {
        matches!(self, Item::Fragment { .. })
    }

    fn to_msg(&self, host: u64, stream: StreamId, seq: u64) -> LinkMsg {
        match self {
            Item::State { header, bytes } => LinkMsg::State {
                host,
                stream,
                seq,
                header: header.clone(),
                bytes: bytes.clone(),
            },
            Item::Fragment { header, records } => LinkMsg::Fragment {
                host,
                stream,
                seq,
                header: header.clone(),
                records: records.clone(),
            },
        }
    }
}

/// The link reader: blocks on the link, forwards to `tx`, wakes the main thread once the run's
/// services exist (`ready`).
fn read_link(
    link: &Link,
    domain: &RunDomain,
    tx: &mpsc::Sender<Inbound>,
    ready: &AtomicBool,
    stop: &AtomicBool,
    report: &mut ServeReport,
) -> Result<(), BridgeError> {
    // Its own node: iceoryx2 ports stay in the thread that made them.
    let mut waker = None;
    let mut had_peer = link.has_peer()?;
    if had_peer {
        report.peers_seen += 1;
        let _ = tx.send(Inbound::Peer(true));
    }
    while !stop.load(Ordering::Relaxed) {
        let mut got = false;
        while let Some(now) = link.peer_change(Duration::ZERO)? {
            if now != had_peer {
                report.peers_seen += u64::from(now);
                got |= tx.send(Inbound::Peer(now)).is_ok();
            }
            had_peer = now;
        }
        match link.recv_timeout(STOP_CHECK)? {
            Received::Msg(m) => {
                report.received += 1;
                if tx.send(Inbound::Msg(m)).is_err() {
                    return Ok(());
                }
                got = true;
            }
            Received::Malformed(e) => report.malformed(&e),
            Received::Timeout => {}
        }
        if got && ready.load(Ordering::Acquire) {
            if waker.is_none() {
                match ipc::wake_learner_notifier(domain) {
                    Ok(w) => waker = Some(w),
                    Err(e) => tracing::warn!("cannot open the local wake-up event yet: {e}"),
                }
            }
            if let Some((_node, n)) = &waker {
                let _ = n.notify();
            }
        }
    }
    Ok(())
}

/// The main thread's state.
struct ActorHost<'a> {
    config: &'a BridgeConfig,
    link: &'a Link,
    domain: RunDomain,
    ports: Option<LearnerPorts>,
    session: Option<u64>,
    weights: Newest,
    control: Newest,
    window: SendWindow<Item>,
    /// Items taken from the local services that the full window has not taken yet (at most
    /// one round: the states drained with one fragment, and that fragment).
    held: VecDeque<(StreamId, Item)>,
    /// The newest incarnation seen of each local actor id.
    incarnation: BTreeMap<u32, u64>,
    /// When the learner's shutdown order was passed on.
    shutdown_at: Option<Instant>,
    /// Since when no local actor is alive (after the shutdown order).
    actors_gone_at: Option<Instant>,
    /// The status last written, and when.
    status: Option<(Status, Instant)>,
    /// When an acknowledgement last released an item (or the window was last resent), and the
    /// wait before the next resend: an item the learner host lost with no change of peer
    /// (a learner-host bridge restarted between its puts, a lost Hello) is sent again, so
    /// its stream, and the window all streams share, cannot stall for good.
    progress: (Instant, Duration),
    report: ServeReport,
}

/// The actor host's window as its status file shows it (`--status-file`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Status {
    /// Fragments taken from the local actors and not yet acknowledged by the learner host:
    /// what a kill of this bridge loses.
    pub unacked_fragments: u64,
    /// States, likewise.
    pub unacked_states: u64,
    /// Fragments taken so far.
    pub fragments: u64,
    /// Whether a learner host's `Hello` came (the run's services are served here).
    pub serving: bool,
}

/// The stream of a message from a local actor: its id and incarnation.
fn stream_of(msg: &MsgHeader) -> StreamId {
    StreamId {
        actor: msg.sender,
        incarnation: u64::from(msg.incarnation),
    }
}

impl ActorHost<'_> {
    /// The stream of the newest incarnation seen of `actor` (incarnation 0 if none yet).
    fn current_stream(&self, actor: u32) -> StreamId {
        StreamId {
            actor,
            incarnation: self.incarnation.get(&actor).copied().unwrap_or(0),
        }
    }

    /// Note the incarnation of a message from a local actor; its stream.
    fn saw(&mut self, msg: &MsgHeader) -> StreamId {
        let s = stream_of(msg);
        self.incarnation.insert(s.actor, s.incarnation);
        s
    }

    fn status_now(&self) -> Status {
        let (mut f, mut s) = (0, 0);
        for (_, _, item) in self.window.unacked() {
            if item.is_fragment() {
                f += 1;
            } else {
                s += 1;
            }
        }
        Status {
            unacked_fragments: f,
            unacked_states: s,
            fragments: self.report.fragments,
            serving: self.ports.is_some(),
        }
    }

    /// Rewrite the status file if the status changed, at most every [`STATUS_EVERY`].
    fn write_status(&mut self) -> Result<(), BridgeError> {
        let Some(path) = &self.config.status_file else {
            return Ok(());
        };
        let st = self.status_now();
        if let Some((last, at)) = &self.status
            && (*last == st || at.elapsed() < STATUS_EVERY)
        {
            return Ok(());
        }
        let text = serde_json::to_string(&st).expect("the status is plain numbers");
        quadgain_protocol::private_fs::write_private(path, text.as_bytes(), false).map_err(
            |source| BridgeError::Status {
                path: path.display().to_string(),
                source,
            },
        )?;
        self.status = Some((st, Instant::now()));
        Ok(())
    }

    fn hello(&self) -> LinkMsg {
        LinkMsg::Hello(Hello {
            wire_version: WIRE_VERSION,
            host: self.config.host,
            role: HostRole::ActorHost,
            run_key: self.config.link.run_key,
            session: 0,
            streams: self.window.resend_from(),
        })
    }

    fn handle(&mut self, msg: LinkMsg) -> Result<(), BridgeError> {
        match msg {
            LinkMsg::Hello(h) if h.role == HostRole::LearnerHost => {
                if h.run_key != self.config.link.run_key {
                    tracing::warn!("hello of another run ignored");
                    return Ok(());
                }
                if self.session != Some(h.session) {
                    if let Some(old) = self.session {
                        tracing::warn!(
                            old = format_args!("{old:016x}"),
                            new = format_args!("{:016x}", h.session),
                            "the learner started a new session"
                        );
                    }
                    install_session_token(&self.domain, h.session)?;
                    self.session = Some(h.session);
                    self.weights.new_session(h.session);
                    self.control.new_session(h.session);
                    tracing::info!(
                        session = format_args!("{:016x}", h.session),
                        "learner's session token installed"
                    );
                }
                if self.ports.is_none() {
                    // A bridge killed while it made them left them unusable.
                    for path in self.domain.remove_abandoned_services()? {
                        tracing::warn!(
                            path = %path.display(),
                            "removed a service a killed bridge had not finished making"
                        );
                    }
                    self.ports = Some(LearnerPorts::create(&self.domain, N_PARAMS)?);
                    tracing::info!("the run's services are served on this host");
                }
                for p in &h.streams {
                    // Another host's streams are unknown here: nothing to release.
                    let _ = self.window.ack(p.stream, p.seq);
                }
                let resent = self.resend()?;
                if resent > 0 {
                    tracing::info!(resent, "resent the unacknowledged items");
                }
            }
            LinkMsg::Hello(_) => {}
            LinkMsg::Ack { host, stream, upto } if host == self.config.host => {
                match self.window.ack(stream, upto) {
                    Ok(0) => {}
                    Ok(_) => self.progress = (Instant::now(), RESEND_AFTER),
                    Err(e) => tracing::warn!(error = %e, "bad acknowledgement ignored"),
                }
            }
            LinkMsg::Weights {
                version,
                header,
                params,
            } => {
                let (Some(ports), Some(session)) = (&self.ports, self.session) else {
                    return Ok(());
                };
                // Decoded before its version counts: a malformed broadcast is dropped and
                // counted, and a good copy of the same version still goes out.
                let decoded = header_from_bytes::<WeightsHeader>("weights header", &header.0)
                    .and_then(|h| Ok((h, params_from_bytes(&params.0)?)))
                    .and_then(|(h, p)| {
                        if p.len() == N_PARAMS {
                            Ok((h, p))
                        } else {
                            Err(WireError::Length {
                                kind: "weights parameters",
                                got: p.len(),
                                expected: N_PARAMS,
                            })
                        }
                    });
                let (h, params) = match decoded {
                    Ok(d) => d,
                    Err(e) => {
                        self.report.malformed(&e);
                        return Ok(());
                    }
                };
                if !self.weights.offer(session, version) {
                    return Ok(());
                }
                ipc::publish_weights(ports, &h, &params)?;
            }
            LinkMsg::Control { version, msg } => {
                let (Some(ports), Some(session)) = (&self.ports, self.session) else {
                    return Ok(());
                };
                let c: ControlMsg = match header_from_bytes("control message", &msg.0) {
                    Ok(c) => c,
                    Err(e) => {
                        self.report.malformed(&e);
                        return Ok(());
                    }
                };
                if !self.control.offer(session, version) {
                    return Ok(());
                }
                ipc::publish_control(ports, &c)?;
                if c.state == run_state::SHUTDOWN && self.shutdown_at.is_none() {
                    tracing::info!("the learner ordered the run's end: passed on");
                    self.shutdown_at = Some(Instant::now());
                }
            }
            other => tracing::debug!(kind = kind(&other), "not for an actor host: ignored"),
        }
        Ok(())
    }

    /// Push held items into the window and send them; false if the window is full.
    fn flush_held(&mut self) -> Result<bool, BridgeError> {
        while let Some((stream, item)) = self.held.pop_front() {
            let fragment = item.is_fragment();
            match self.window.push(stream, item) {
                Ok(seq) => {
                    if fragment {
                        self.report.fragments += 1;
                    } else {
                        self.report.states += 1;
                    }
                    let len = self.window.len() as u64;
                    self.report.window_peak = self.report.window_peak.max(len);
                    let (_, _, item) = self
                        .window
                        .unacked()
                        .find(|(s, q, _)| *s == stream && *q == seq)
                        .expect("an item just pushed is unacknowledged");
                    self.link
                        .send(&item.to_msg(self.config.host, stream, seq))?;
                }
                Err(WindowFull(item)) => {
                    self.held.push_front((stream, item));
                    return Ok(false);
                }
            }
        }
        Ok(true)
    }

    /// Take what the local actors sent: membership at once, states and fragments while the
    /// window has room.
    fn take_local(&mut self) -> Result<(), BridgeError> {
        let Some(ports) = &self.ports else {
            return Ok(());
        };
        let mut joined = false;
        let mut members = Vec::new();
        while let Some(s) = ports
            .members
            .receive()
            .map_err(ipc::port("receive member"))?
        {
            members.push(*s.payload());
        }
        for m in members {
            joined |= m.kind == member_kind::JOIN;
            let stream = self.saw(&m.msg);
            self.link.send(&LinkMsg::Member {
                host: self.config.host,
                stream,
                msg: header_bytes(&m),
            })?;
        }
        if joined {
            // A new local subscriber gets the history (newest weights and control) only when
            // the publisher updates its connections, as the learner does at every join.
            let ports = self
                .ports
                .as_ref()
                .expect("ports were opened above and are never set back to None");
            ports.update_broadcast_connections()?;
            let _ = ports.wake_actors.notify();
        }
        loop {
            if !self.flush_held()? || self.window.is_full() {
                return Ok(());
            }
            let ports = self
                .ports
                .as_ref()
                .expect("ports were opened above and are never set back to None");
            // The fragment first, then every state waiting: a fragment's state was sent before
            // it, so it is among them and goes first in the stream.
            let fragment = ports
                .fragments
                .receive()
                .map_err(ipc::port("receive fragment"))?
                .map(|s| {
                    let h = *s.user_header();
                    (
                        h.msg,
                        Item::Fragment {
                            header: header_bytes(&h),
                            records: slice_bytes(s.payload()),
                        },
                    )
                });
            let mut states = Vec::new();
            while let Some(s) = ports.states.receive().map_err(ipc::port("receive state"))? {
                let h = *s.user_header();
                states.push((
                    h.msg,
                    Item::State {
                        header: header_bytes(&h),
                        bytes: Bytes(s.payload().to_vec()),
                    },
                ));
            }
            if fragment.is_none() && states.is_empty() {
                return Ok(());
            }
            for (msg, item) in states.into_iter().chain(fragment) {
                let stream = self.saw(&msg);
                self.held.push_back((stream, item));
            }
        }
    }

    /// Report the local actors alive now; update the broadcasts' connections; retire the
    /// acknowledged streams of gone incarnations. Returns whether the run is over here: the
    /// shutdown order was passed on, the local actors have left and the window is empty (or
    /// the graces passed).
    /// Send every unacknowledged item again, in order; the count sent.
    fn resend(&mut self) -> Result<u64, BridgeError> {
        let mut resent = 0u64;
        for (stream, seq, item) in self.window.unacked() {
            self.link
                .send(&item.to_msg(self.config.host, stream, seq))?;
            resent += 1;
        }
        self.report.resent += resent;
        self.progress.0 = Instant::now();
        Ok(resent)
    }

    fn tick(&mut self) -> Result<bool, BridgeError> {
        if self.window.is_empty() {
            self.progress = (Instant::now(), RESEND_AFTER);
        } else if self.session.is_some() && self.progress.0.elapsed() >= self.progress.1 {
            let waited = self.progress.0.elapsed();
            let resent = self.resend()?;
            self.progress.1 = (self.progress.1 * 2).min(RESEND_MAX);
            tracing::info!(
                resent,
                waited_s = format_args!("{:.1}", waited.as_secs_f64()),
                "no acknowledgement came: resent the unacknowledged items"
            );
        }
        let Some(ports) = &self.ports else {
            return Ok(false);
        };
        ports.update_broadcast_connections()?;
        let actors: Vec<StreamId> = self
            .domain
            .alive_nodes()?
            .iter()
            .filter_map(|n| actor_id_of_node(n))
            .map(|id| self.current_stream(id))
            .collect();
        // A stream goes once a newer incarnation of its actor appeared (the old process never
        // sends again) and nothing of it is unacknowledged. A live actor's stream stays, even
        // while its node is briefly unlisted: a stream made anew would number from 0 again.
        let replaced: Vec<StreamId> = self
            .window
            .streams()
            .filter(|s| *s != self.current_stream(s.actor))
            .collect();
        for s in replaced {
            self.window.retire(s);
        }
        let alive = !actors.is_empty();
        self.link.send(&LinkMsg::Alive {
            host: self.config.host,
            actors,
        })?;
        let Some(t) = self.shutdown_at else {
            return Ok(false);
        };
        if alive {
            self.actors_gone_at = None;
        } else if self.actors_gone_at.is_none() {
            self.actors_gone_at = Some(Instant::now());
        }
        let drained = self.window.is_empty() && self.held.is_empty();
        let settled = self
            .actors_gone_at
            .is_some_and(|g| drained || g.elapsed() >= DRAIN_GRACE);
        Ok(settled || t.elapsed() >= END_GRACE)
    }
}

/// Run the actor host until the run ends here or `stop`.
pub(crate) fn serve(
    config: &BridgeConfig,
    link: Arc<Link>,
    stop: &AtomicBool,
) -> Result<ServeReport, BridgeError> {
    let domain = RunDomain::new(&config.run_id)?;
    let (tx, rx) = mpsc::channel();
    let ready = Arc::new(AtomicBool::new(false));
    // The reader stops when the main thread does, whatever ended it.
    let reader_stop = AtomicBool::new(false);
    std::thread::scope(|scope| {
        let reader = {
            let (link, domain, ready, reader_stop) = (&link, domain.clone(), &ready, &reader_stop);
            scope.spawn(move || {
                let mut report = ServeReport::default();
                let r = read_link(link, &domain, &tx, ready, reader_stop, &mut report);
                (r, report)
            })
        };
        let mut host = ActorHost {
            config,
            link: &link,
            domain,
            ports: None,
            session: None,
            weights: Newest::new(0),
            control: Newest::new(0),
            window: SendWindow::new(config.window),
            held: VecDeque::new(),
            incarnation: BTreeMap::new(),
            shutdown_at: None,
            actors_gone_at: None,
            status: None,
            progress: (Instant::now(), RESEND_AFTER),
            report: ServeReport::default(),
        };
        let result = main_loop(&mut host, &rx, &ready, stop);
        reader_stop.store(true, Ordering::Relaxed);
        drop(rx);
        let (r, reader_report) = reader.join().expect("the link reader does not panic");
        let status = host.status_now();
        if let Err(e) = host.write_status() {
            tracing::warn!("{e}");
        }
        let mut report = host.report;
        report.absorb(&reader_report);
        report.unacked_fragments = status.unacked_fragments;
        report.unacked_states = status.unacked_states;
        if report.unacked_fragments > 0 {
            tracing::warn!(
                fragments = status.unacked_fragments,
                states = status.unacked_states,
                "ending with unacknowledged items: they are lost with this process"
            );
        }
        let end = result?;
        r.map(|()| ServeReport { end, ..report })
    })
}

fn main_loop(
    host: &mut ActorHost<'_>,
    rx: &mpsc::Receiver<Inbound>,
    ready: &AtomicBool,
    stop: &AtomicBool,
) -> Result<End, BridgeError> {
    let mut last_tick = Instant::now();
    let mut last_hello: Option<Instant> = None;
    while !stop.load(Ordering::Relaxed) {
        // Block: on the channel until the services exist, then on the local wake-up event
        // (local actors and the link reader both notify it).
        let first = match &host.ports {
            None => rx.recv_timeout(STOP_CHECK).ok(),
            Some(p) => {
                let wait = ALIVE_EVERY.saturating_sub(last_tick.elapsed());
                let wait = if host.status.is_some_and(|(st, _)| st != host.status_now()) {
                    // A status change waits for its write.
                    STATUS_EVERY
                } else {
                    wait.min(STOP_CHECK)
                };
                wait_events(&p.wake, wait)?;
                None
            }
        };
        for inbound in first.into_iter().chain(rx.try_iter()) {
            match inbound {
                Inbound::Msg(m) => {
                    let had_ports = host.ports.is_some();
                    host.handle(m)?;
                    if !had_ports && host.ports.is_some() {
                        ready.store(true, Ordering::Release);
                    }
                }
                Inbound::Peer(true) => {
                    tracing::info!("learner host subscribed: sending hello");
                    host.link.send(&host.hello())?;
                    last_hello = Some(Instant::now());
                }
                Inbound::Peer(false) => tracing::warn!("the learner host is gone"),
            }
        }
        // No learner hello yet: say hello again (puts before discovery can vanish).
        if host.session.is_none()
            && last_hello.is_some_and(|t| t.elapsed() >= HELLO_RETRY)
            && host.link.has_peer()?
        {
            host.link.send(&host.hello())?;
            last_hello = Some(Instant::now());
        }
        host.take_local()?;
        host.write_status()?;
        if last_tick.elapsed() >= ALIVE_EVERY {
            last_tick = Instant::now();
            if host.tick()? {
                tracing::info!("the run ended and the local actors left: stopping");
                return Ok(End::RunEnded);
            }
        }
    }
    Ok(End::Stopped)
}
