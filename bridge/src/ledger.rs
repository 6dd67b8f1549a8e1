//! The delivery ledger: pure bookkeeping, no I/O, so that every fragment (and every actor
//! state, which travels the same way) is trained on at most once and none is lost silently.
//!
//! - [`SendWindow`] (actor host) numbers the items of each stream (one actor incarnation,
//!   [`StreamId`]) 0, 1, 2, …, holds at most `capacity` unacknowledged items over all streams,
//!   and releases them on cumulative acknowledgements. Everything it still holds is resent
//!   after a reconnect or a restart of the learner host's bridge ([`SendWindow::unacked`]).
//!   When it is full the bridge stops taking samples: back-pressure, never a drop.
//! - [`ReceiveLedger`] (learner host) keeps per stream the next sequence number it expects,
//!   delivers exactly that one, drops every older one as a duplicate, refuses a later one as a
//!   gap (it comes again with the resend) and says what to acknowledge.
//! - [`Newest`] keeps weights and control newest-wins: a value older than the one passed on
//!   is dropped.

use std::collections::{BTreeMap, VecDeque};
use std::num::NonZeroUsize;
use std::ops::Range;

use serde::{Deserialize, Serialize};

/// One stream of numbered items: one incarnation of one actor.
///
/// The incarnation tells a restarted actor process (same id, its own count from 0) from its
/// predecessor; the actor host picks it, unique within the run (e.g. from the actor's pid and
/// join time), so two incarnations never share a sequence space.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct StreamId {
    /// The actor id (`0..MAX_ACTOR_ID`).
    pub actor: u32,
    /// The actor host's number for this run of that actor.
    pub incarnation: u64,
}

/// A position in one stream: the first sequence number not yet acknowledged (in an actor
/// host's `Hello`: resend from here) or the next one expected (in the learner host's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct StreamPos {
    /// The stream.
    pub stream: StreamId,
    /// The sequence number.
    pub seq: u64,
}

/// [`SendWindow::push`] refused an item because the window holds `capacity` unacknowledged
/// items; the item is handed back.
#[derive(Debug, PartialEq, Eq)]
pub struct WindowFull<T>(pub T);

/// An acknowledgement that cannot be right: it acknowledges items never sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum AckError {
    /// The stream was never pushed to by this window.
    #[error("acknowledgement for unknown stream {0:?}")]
    UnknownStream(StreamId),
    /// `upto` is beyond the next sequence number this window would assign.
    #[error("acknowledgement up to {upto} in {stream:?} but only {sent} items were sent")]
    Ahead {
        /// The stream.
        stream: StreamId,
        /// The acknowledged count.
        upto: u64,
        /// Items assigned so far in the stream.
        sent: u64,
    },
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct OutStream<T> {
    /// The sequence number the next pushed item gets.
    next_seq: u64,
    /// Unacknowledged items, oldest first, with their sequence numbers (consecutive, ending
    /// at `next_seq - 1`).
    unacked: VecDeque<(u64, T)>,
}

impl<T> OutStream<T> {
    /// First unacknowledged sequence number (`next_seq` when everything is acknowledged).
    fn first_unacked(&self) -> u64 {
        self.unacked.front().map_or(self.next_seq, |(s, _)| *s)
    }
}

/// The actor host's window of unacknowledged items (see the module docs).
///
/// Serialisable so that a later version can keep it across a restart of the actor host's
/// bridge (not done yet: today that restart loses the window's contents).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SendWindow<T> {
    capacity: usize,
    len: usize,
    streams: BTreeMap<StreamId, OutStream<T>>,
}

impl<T> SendWindow<T> {
    /// An empty window holding at most `capacity` unacknowledged items over all streams.
    pub fn new(capacity: NonZeroUsize) -> Self {
        Self {
            capacity: capacity.get(),
            len: 0,
            streams: BTreeMap::new(),
        }
    }

    /// Most unacknowledged items held at once.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Unacknowledged items held now.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when nothing is waiting for an acknowledgement.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// True when [`push`](Self::push) would refuse: stop taking samples until an ack comes.
    pub fn is_full(&self) -> bool {
        self.len >= self.capacity
    }

    /// Number `item` as the next of `stream` and hold it until acknowledged; its sequence
    /// number is returned. A full window hands the item back.
    pub fn push(&mut self, stream: StreamId, item: T) -> Result<u64, WindowFull<T>> {
        if self.is_full() {
            return Err(WindowFull(item));
        }
        let s = self.streams.entry(stream).or_insert_with(|| OutStream {
            next_seq: 0,
            unacked: VecDeque::new(),
        });
        let seq = s.next_seq;
        s.next_seq += 1;
        s.unacked.push_back((seq, item));
        self.len += 1;
        Ok(seq)
    }

    /// Cumulative acknowledgement: every item of `stream` with a sequence number below
    /// `upto` has been delivered. Releases them and returns how many were released (0 for a
    /// stale or repeated acknowledgement).
    pub fn ack(&mut self, stream: StreamId, upto: u64) -> Result<usize, AckError> {
        let s = self
            .streams
            .get_mut(&stream)
            .ok_or(AckError::UnknownStream(stream))?;
        if upto > s.next_seq {
            return Err(AckError::Ahead {
                stream,
                upto,
                sent: s.next_seq,
            });
        }
        let mut released = 0;
        while s.unacked.front().is_some_and(|(seq, _)| *seq < upto) {
            s.unacked.pop_front();
            released += 1;
        }
        self.len -= released;
        Ok(released)
    }

    /// Every unacknowledged item, stream by stream, oldest first within a stream: what to
    /// resend after a reconnect or a restart of the learner host's bridge.
    pub fn unacked(&self) -> impl Iterator<Item = (StreamId, u64, &T)> + '_ {
        self.streams
            .iter()
            .flat_map(|(id, s)| s.unacked.iter().map(move |(seq, item)| (*id, *seq, item)))
    }

    /// Per stream, the first sequence number not yet acknowledged (for the `Hello`).
    pub fn resend_from(&self) -> Vec<StreamPos> {
        self.streams
            .iter()
            .map(|(id, s)| StreamPos {
                stream: *id,
                seq: s.first_unacked(),
            })
            .collect()
    }

    /// The streams this window numbers.
    pub fn streams(&self) -> impl Iterator<Item = StreamId> + '_ {
        self.streams.keys().copied()
    }

    /// Forget a stream whose items are all acknowledged (its actor has left). Returns false,
    /// and keeps it, if it still holds unacknowledged items.
    pub fn retire(&mut self, stream: StreamId) -> bool {
        match self.streams.get(&stream) {
            Some(s) if !s.unacked.is_empty() => false,
            _ => {
                self.streams.remove(&stream);
                true
            }
        }
    }
}

/// What [`ReceiveLedger::accept`] decided about one received item.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Accept {
    /// The next item of its stream: pass it on (once), then acknowledge.
    Deliver,
    /// Already delivered: drop it (acknowledge again, the sender may have missed the ack).
    Duplicate,
    /// Items before it are missing: drop it; it is sent again, after the missing ones, with
    /// the next resend.
    Gap {
        /// The sequence numbers not yet received.
        missing: Range<u64>,
    },
}

/// Per-actor tallies of the learner host's ledger.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ActorCounts {
    /// Items passed on.
    pub delivered: u64,
    /// Items dropped as already delivered.
    pub duplicates: u64,
    /// Items dropped because earlier ones were missing.
    pub gaps: u64,
}

/// The learner host's ledger (see the module docs).
///
/// Serialisable: the learner host keeps it on disk, written *before* it hands an item to the
/// learner, so that a restarted bridge never delivers an item twice (a crash between the
/// write and the hand-over loses that one item instead: at most once).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReceiveLedger {
    next: BTreeMap<StreamId, u64>,
    counts: BTreeMap<u32, ActorCounts>,
}

impl ReceiveLedger {
    /// An empty ledger: every stream is expected to start at 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// Decide about item `seq` of `stream`; a [`Accept::Deliver`] counts it delivered.
    pub fn accept(&mut self, stream: StreamId, seq: u64) -> Accept {
        let next = self.next.entry(stream).or_insert(0);
        let counts = self.counts.entry(stream.actor).or_default();
        if seq == *next {
            *next += 1;
            counts.delivered += 1;
            Accept::Deliver
        } else if seq < *next {
            counts.duplicates += 1;
            Accept::Duplicate
        } else {
            counts.gaps += 1;
            Accept::Gap {
                missing: *next..seq,
            }
        }
    }

    /// The cumulative acknowledgement for `stream`: every item below it was delivered (None
    /// for a stream never seen).
    pub fn ack_upto(&self, stream: StreamId) -> Option<u64> {
        self.next.get(&stream).copied()
    }

    /// Adopt a stream this ledger has no record of at the position an actor host says it
    /// resends from: what came before was acknowledged, so delivered, by an earlier ledger
    /// that is gone (its file lost). Items that ledger delivered without its ack arriving
    /// would be delivered again: the normal restart path reloads the saved ledger instead,
    /// where no stream is unknown. A known stream is left as it is. Returns true if adopted.
    pub fn adopt(&mut self, pos: StreamPos) -> bool {
        if self.next.contains_key(&pos.stream) {
            return false;
        }
        self.next.insert(pos.stream, pos.seq);
        true
    }

    /// Every stream's next expected sequence number (for the learner host's `Hello`).
    pub fn positions(&self) -> Vec<StreamPos> {
        self.next
            .iter()
            .map(|(stream, seq)| StreamPos {
                stream: *stream,
                seq: *seq,
            })
            .collect()
    }

    /// The tallies of `actor` (all incarnations).
    pub fn counts(&self, actor: u32) -> ActorCounts {
        self.counts.get(&actor).copied().unwrap_or_default()
    }
}

/// Newest-wins for weights and control: passes a value on only if it is newer than the last
/// one passed on. Within one learner session (token) newer means a higher version; a value of
/// another session than the current one is newer only after [`Newest::new_session`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Newest {
    session: u64,
    last: Option<u64>,
}

impl Newest {
    /// Tracks values of learner session `session`.
    pub fn new(session: u64) -> Self {
        Self {
            session,
            last: None,
        }
    }

    /// The learner restarted (new token): forget the old versions.
    pub fn new_session(&mut self, session: u64) {
        *self = Self::new(session);
    }

    /// True if a value of `session` at `version` is to be passed on (and then remembered).
    pub fn offer(&mut self, session: u64, version: u64) -> bool {
        if session != self.session || self.last.is_some_and(|v| version <= v) {
            return false;
        }
        self.last = Some(version);
        true
    }

    /// The version last passed on.
    pub fn last(&self) -> Option<u64> {
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn nz(n: usize) -> NonZeroUsize {
        NonZeroUsize::new(n).expect("test windows are not empty")
    }

    const A: StreamId = StreamId {
        actor: 1,
        incarnation: 10,
    };
    const B: StreamId = StreamId {
        actor: 2,
        incarnation: 20,
    };

    #[test]
    fn window_numbers_per_stream_fills_and_releases_cumulatively() {
        let mut w = SendWindow::new(nz(3));
        assert_eq!(w.push(A, "a0"), Ok(0));
        assert_eq!(w.push(B, "b0"), Ok(0));
        assert_eq!(w.push(A, "a1"), Ok(1));
        assert!(w.is_full());
        assert_eq!(w.push(A, "a2"), Err(WindowFull("a2")));
        let order: Vec<_> = w.unacked().map(|(s, q, i)| (s.actor, q, *i)).collect();
        assert_eq!(order, [(1, 0, "a0"), (1, 1, "a1"), (2, 0, "b0")]);
        assert_eq!(w.ack(A, 2), Ok(2));
        assert_eq!(w.len(), 1);
        assert!(!w.is_full());
        // Stale and repeated acks release nothing.
        assert_eq!(w.ack(A, 1), Ok(0));
        assert_eq!(w.ack(A, 2), Ok(0));
        assert_eq!(
            w.ack(A, 3),
            Err(AckError::Ahead {
                stream: A,
                upto: 3,
                sent: 2
            })
        );
        let c = StreamId {
            actor: 3,
            incarnation: 0,
        };
        assert_eq!(w.ack(c, 0), Err(AckError::UnknownStream(c)));
        assert_eq!(w.push(A, "a2"), Ok(2));
        assert_eq!(
            w.resend_from(),
            [
                StreamPos { stream: A, seq: 2 },
                StreamPos { stream: B, seq: 0 }
            ]
        );
        assert!(!w.retire(B));
        assert_eq!(w.ack(B, 1), Ok(1));
        assert!(w.retire(B));
        assert_eq!(w.len(), 1);
    }

    #[test]
    fn ledger_delivers_in_order_once_and_says_what_is_missing() {
        let mut l = ReceiveLedger::new();
        assert_eq!(l.ack_upto(A), None);
        assert_eq!(l.accept(A, 0), Accept::Deliver);
        assert_eq!(l.accept(A, 2), Accept::Gap { missing: 1..2 });
        assert_eq!(l.accept(A, 1), Accept::Deliver);
        assert_eq!(l.accept(A, 1), Accept::Duplicate);
        assert_eq!(l.accept(A, 2), Accept::Deliver);
        assert_eq!(l.ack_upto(A), Some(3));
        // Another incarnation of the same actor starts over at 0.
        let a2 = StreamId {
            incarnation: 11,
            ..A
        };
        assert_eq!(l.accept(a2, 0), Accept::Deliver);
        assert_eq!(
            l.counts(1),
            ActorCounts {
                delivered: 4,
                duplicates: 1,
                gaps: 1
            }
        );
        assert_eq!(l.counts(9), ActorCounts::default());
        // A restarted learner host adopts an unknown stream where the sender resends from.
        assert!(l.adopt(StreamPos { stream: B, seq: 5 }));
        assert!(!l.adopt(StreamPos { stream: A, seq: 0 }));
        assert_eq!(l.accept(B, 4), Accept::Duplicate);
        assert_eq!(l.accept(B, 5), Accept::Deliver);
        assert_eq!(l.positions().len(), 3);
    }

    #[test]
    fn newest_wins_within_a_session() {
        let mut n = Newest::new(7);
        assert!(n.offer(7, 3));
        assert!(!n.offer(7, 3));
        assert!(!n.offer(7, 2));
        assert!(n.offer(7, 4));
        assert!(!n.offer(8, 9), "another session's value before new_session");
        n.new_session(8);
        assert!(n.offer(8, 0));
        assert_eq!(n.last(), Some(0));
    }

    /// One step of the simulated link.
    #[derive(Debug, Clone)]
    enum Op {
        /// An actor of stream `i` offers its next item (taken only if the window has room).
        Push(usize),
        /// The oldest item in flight arrives.
        Arrive,
        /// The oldest item in flight is lost.
        Lose,
        /// The oldest item in flight arrives twice.
        Duplicate,
        /// The two oldest items in flight swap places.
        Swap,
        /// The oldest acknowledgement arrives / is lost.
        AckArrive,
        AckLose,
        /// The link drops and comes back: everything in flight is lost, and the actor host
        /// resends every unacknowledged item (with a Hello carrying the learner's positions).
        Reconnect,
        /// The learner host's bridge restarts: items and acks in flight are lost, its ledger
        /// is reloaded from what it saved, and everything unacked is resent.
        RestartLearnerHost,
    }

    fn op() -> impl Strategy<Value = Op> {
        prop_oneof![
            4 => (0..3usize).prop_map(Op::Push),
            6 => Just(Op::Arrive),
            1 => Just(Op::Lose),
            1 => Just(Op::Duplicate),
            1 => Just(Op::Swap),
            3 => Just(Op::AckArrive),
            1 => Just(Op::AckLose),
            1 => Just(Op::Reconnect),
            1 => Just(Op::RestartLearnerHost),
        ]
    }

    struct Sim {
        window: SendWindow<u64>,
        ledger: ReceiveLedger,
        in_flight: VecDeque<(StreamId, u64, u64)>,
        acks: VecDeque<(StreamId, u64)>,
        pushed: Vec<Vec<u64>>,
        delivered: Vec<Vec<u64>>,
        next_item: u64,
        streams: Vec<StreamId>,
    }

    impl Sim {
        fn arrive(&mut self, stream: StreamId, seq: u64, item: u64) {
            let i = self
                .streams
                .iter()
                .position(|s| *s == stream)
                .expect("only the simulation's streams are in flight");
            match self.ledger.accept(stream, seq) {
                Accept::Deliver => {
                    self.delivered[i].push(item);
                    self.acks.push_back((stream, seq + 1));
                }
                Accept::Duplicate => {
                    let upto = self
                        .ledger
                        .ack_upto(stream)
                        .expect("a duplicate's stream is known");
                    self.acks.push_back((stream, upto));
                }
                Accept::Gap { missing } => assert!(missing.start < missing.end),
            }
        }

        fn resend_all(&mut self) {
            self.in_flight.clear();
            self.in_flight
                .extend(self.window.unacked().map(|(s, q, i)| (s, q, *i)));
        }

        fn step(&mut self, op: Op) {
            match op {
                Op::Push(i) => {
                    let item = self.next_item;
                    if let Ok(seq) = self.window.push(self.streams[i], item) {
                        self.next_item += 1;
                        self.pushed[i].push(item);
                        self.in_flight.push_back((self.streams[i], seq, item));
                    }
                }
                Op::Arrive => {
                    if let Some((s, q, i)) = self.in_flight.pop_front() {
                        self.arrive(s, q, i);
                    }
                }
                Op::Lose => {
                    self.in_flight.pop_front();
                }
                Op::Duplicate => {
                    if let Some((s, q, i)) = self.in_flight.pop_front() {
                        self.arrive(s, q, i);
                        self.arrive(s, q, i);
                    }
                }
                Op::Swap => {
                    if self.in_flight.len() >= 2 {
                        self.in_flight.swap(0, 1);
                    }
                }
                Op::AckArrive => {
                    if let Some((s, upto)) = self.acks.pop_front() {
                        self.window
                            .ack(s, upto)
                            .expect("acks never run ahead of sends");
                    }
                }
                Op::AckLose => {
                    self.acks.pop_front();
                }
                Op::Reconnect => {
                    self.acks.clear();
                    // The learner host's Hello: its positions acknowledge what it has.
                    for p in self.ledger.positions() {
                        self.window
                            .ack(p.stream, p.seq)
                            .expect("positions are acks");
                    }
                    self.resend_all();
                }
                Op::RestartLearnerHost => {
                    // The bridge dies with items and acks in flight; the new one reloads
                    // the ledger it saved before each delivery, and the actor host resends
                    // everything unacknowledged after the new Hello.
                    let saved =
                        bincode::serde::encode_to_vec(&self.ledger, bincode::config::standard())
                            .expect("a ledger encodes");
                    let (ledger, _): (ReceiveLedger, usize) =
                        bincode::serde::decode_from_slice(&saved, bincode::config::standard())
                            .expect("a saved ledger decodes");
                    assert_eq!(ledger, self.ledger);
                    self.ledger = ledger;
                    self.acks.clear();
                    for p in self.ledger.positions() {
                        self.window
                            .ack(p.stream, p.seq)
                            .expect("positions are acks");
                    }
                    self.resend_all();
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        #[test]
        fn every_item_is_delivered_exactly_once_in_order(
            capacity in 1usize..8,
            ops in proptest::collection::vec(op(), 0..300),
        ) {
            let streams: Vec<StreamId> = (0..3)
                .map(|a| StreamId { actor: a, incarnation: 100 + u64::from(a) })
                .collect();
            let mut sim = Sim {
                window: SendWindow::new(nz(capacity)),
                ledger: ReceiveLedger::new(),
                in_flight: VecDeque::new(),
                acks: VecDeque::new(),
                pushed: vec![Vec::new(); 3],
                delivered: vec![Vec::new(); 3],
                next_item: 0,
                streams,
            };
            for op in ops {
                sim.step(op);
                prop_assert!(sim.window.len() <= capacity, "window {} > {}", sim.window.len(), capacity);
                for (d, p) in sim.delivered.iter().zip(&sim.pushed) {
                    prop_assert!(p.starts_with(d), "delivered {d:?} is no prefix of pushed {p:?}");
                }
            }
            // Heal the link: reconnect and let everything through until nothing is held.
            let mut rounds = 0;
            while !sim.window.is_empty() {
                rounds += 1;
                prop_assert!(rounds <= 1, "a clean resend did not empty the window");
                sim.step(Op::Reconnect);
                while !sim.in_flight.is_empty() {
                    sim.step(Op::Arrive);
                }
                while !sim.acks.is_empty() {
                    sim.step(Op::AckArrive);
                }
            }
            prop_assert_eq!(&sim.delivered, &sim.pushed);
            for (i, s) in sim.streams.iter().enumerate() {
                let upto = sim.ledger.ack_upto(*s).unwrap_or(0);
                prop_assert_eq!(upto, sim.pushed[i].len() as u64);
            }
        }
    }
}
