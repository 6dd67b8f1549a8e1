//! The fragment ledger: per actor incarnation, how many fragments it handed over (from its
//! sequence numbers) and what became of each — trained, stale, rejected, unused, after the end —
//! and so how many were lost: handed over, yet neither trained on nor counted. A second copy of
//! a fragment already counted (a resend across hosts) is dropped and counted apart.

use std::collections::BTreeMap;

use serde::Serialize;

/// What became of one fragment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Fate {
    /// An update trained on it.
    Trained,
    /// Too old to train on: rejected as a stale policy, or dropped when updates overtook it or
    /// its actor left.
    Stale,
    /// Rejected for another reason (shape, numbers, contract, sequence, membership).
    Rejected,
    /// Accepted, still waiting when the run ended.
    Unused,
    /// Received after the last update.
    AfterEnd,
}

/// One actor incarnation's row of the ledger (or the total of every row).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct LedgerRow {
    /// The actor id (`u32::MAX` in the total).
    pub actor_id: u32,
    /// The process id it joined with, on its own host (0: unknown — it never joined this
    /// learner, or the total).
    pub pid: u32,
    /// Its incarnation ([`quadgain_protocol::message::MsgHeader::incarnation`]; 0 in the
    /// total).
    pub incarnation: u32,
    /// Fragments it handed over: one more than the highest sequence number seen of it, or the
    /// fragments counted if more arrived (a sender repeating sequence numbers, e.g. a forger
    /// with the right session, whose messages are all rejected).
    pub produced: u64,
    /// Trained on.
    pub trained: u64,
    /// Too old to train on.
    pub stale: u64,
    /// Rejected for another reason.
    pub rejected: u64,
    /// Waiting, untrained, at the end.
    pub unused: u64,
    /// Received after the last update.
    pub after_end: u64,
    /// Handed over but neither trained on nor counted: `produced` minus every other column.
    pub lost: u64,
    /// Second copies of fragments already counted, dropped (outside the balance).
    pub duplicates: u64,
}

impl LedgerRow {
    fn add(&mut self, o: &LedgerRow) {
        self.produced += o.produced;
        self.trained += o.trained;
        self.stale += o.stale;
        self.rejected += o.rejected;
        self.unused += o.unused;
        self.after_end += o.after_end;
        self.lost += o.lost;
        self.duplicates += o.duplicates;
    }
}

/// The ledger of one learner incarnation.
#[derive(Debug, Default)]
pub(super) struct Ledger {
    /// By (actor id, incarnation): the highest sequence number seen, and the counts.
    rows: BTreeMap<(u32, u32), (Option<u64>, LedgerRow)>,
    /// The pid each (actor id, incarnation) joined with.
    pids: BTreeMap<(u32, u32), u32>,
    /// The highest sequence number of a well-formed fragment of each (actor id, incarnation):
    /// what a second copy is told by (a malformed message's number proves nothing).
    well_formed_max: BTreeMap<(u32, u32), u64>,
    /// Messages of no actor of this run (foreign run, wrong session, bad magic or version).
    foreign: u64,
}

impl Ledger {
    /// Actor `id`, incarnation `incarnation`, joined as process `pid` (of its host).
    pub(super) fn joined(&mut self, id: u32, incarnation: u32, pid: u32) {
        self.pids.insert((id, incarnation), pid);
        if let Some((_, r)) = self.rows.get_mut(&(id, incarnation)) {
            r.pid = pid;
        }
    }

    fn row(&mut self, id: u32, incarnation: u32) -> &mut (Option<u64>, LedgerRow) {
        let pid = self.pids.get(&(id, incarnation)).copied().unwrap_or(0);
        self.rows.entry((id, incarnation)).or_insert_with(|| {
            let row = LedgerRow {
                actor_id: id,
                pid,
                incarnation,
                ..LedgerRow::default()
            };
            (None, row)
        })
    }

    /// Whether a well-formed fragment (`id`, `incarnation`, `seq`) is a second copy: its
    /// sequence number is not above the highest of a well-formed fragment of that incarnation.
    /// Counted as a duplicate when it is; the caller drops it (each fragment is trained on at
    /// most once, whichever way it came).
    pub(super) fn duplicate(&mut self, id: u32, incarnation: u32, seq: u64) -> bool {
        let dup = self
            .well_formed_max
            .get(&(id, incarnation))
            .is_some_and(|&m| seq <= m);
        if !dup {
            self.well_formed_max.insert((id, incarnation), seq);
        }
        if dup {
            self.row(id, incarnation).1.duplicates += 1;
        }
        dup
    }

    /// A fragment of incarnation (`id`, `incarnation`) with sequence number `seq` arrived.
    pub(super) fn saw(&mut self, id: u32, incarnation: u32, seq: u64) {
        let (max, _) = self.row(id, incarnation);
        *max = Some(max.map_or(seq, |m| m.max(seq)));
    }

    /// One fragment of incarnation (`id`, `incarnation`) met `fate`.
    pub(super) fn fate(&mut self, id: u32, incarnation: u32, fate: Fate) {
        let (_, r) = self.row(id, incarnation);
        match fate {
            Fate::Trained => r.trained += 1,
            Fate::Stale => r.stale += 1,
            Fate::Rejected => r.rejected += 1,
            Fate::Unused => r.unused += 1,
            Fate::AfterEnd => r.after_end += 1,
        }
    }

    /// A message that belongs to no actor of this run.
    pub(super) fn foreign(&mut self) {
        self.foreign += 1;
    }

    /// Messages of no actor of this run.
    pub(super) fn foreign_count(&self) -> u64 {
        self.foreign
    }

    /// Every incarnation's row, `produced` and `lost` filled in, in (actor, incarnation)
    /// order.
    pub(super) fn rows(&self) -> Vec<LedgerRow> {
        self.rows
            .values()
            .map(|(max, r)| {
                let mut r = *r;
                let numbered = max.map_or(0, |m| m + 1);
                let counted = r.trained + r.stale + r.rejected + r.unused + r.after_end;
                r.produced = numbered.max(counted);
                r.lost = numbered.saturating_sub(counted);
                r
            })
            .collect()
    }

    /// The sum of [`Ledger::rows`].
    pub(super) fn total(rows: &[LedgerRow]) -> LedgerRow {
        let mut t = LedgerRow {
            actor_id: u32::MAX,
            ..LedgerRow::default()
        };
        for r in rows {
            t.add(r);
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_are_lost_and_every_fate_is_counted_per_incarnation() {
        let mut l = Ledger::default();
        l.joined(0, 0xaaaa, 100);
        for seq in [0, 1, 2, 4] {
            assert!(!l.duplicate(0, 0xaaaa, seq));
            l.saw(0, 0xaaaa, seq);
        }
        // A resend of 1 and of 4: dropped, counted apart, outside the balance.
        assert!(l.duplicate(0, 0xaaaa, 1) && l.duplicate(0, 0xaaaa, 4));
        l.fate(0, 0xaaaa, Fate::Trained);
        l.fate(0, 0xaaaa, Fate::Trained);
        l.fate(0, 0xaaaa, Fate::Stale);
        l.fate(0, 0xaaaa, Fate::AfterEnd);
        // A restart under the same id (another incarnation, maybe the same pid on another
        // host) numbers from 0 again: a row of its own.
        l.joined(0, 0xbbbb, 100);
        assert!(!l.duplicate(0, 0xbbbb, 0));
        l.saw(0, 0xbbbb, 0);
        l.fate(0, 0xbbbb, Fate::Unused);
        l.foreign();
        // A sender with the right session that never joined, repeating sequence number 0
        // with rejected messages: each counted, whatever the sequence numbers.
        for _ in 0..3 {
            l.saw(9, 7, 0);
            l.fate(9, 7, Fate::Rejected);
        }
        let rows = l.rows();
        assert_eq!(rows.len(), 3);
        assert_eq!(
            (
                rows[2].produced,
                rows[2].rejected,
                rows[2].lost,
                rows[2].pid
            ),
            (3, 3, 0, 0)
        );
        let first = rows[0];
        assert_eq!(
            (
                first.pid,
                first.incarnation,
                first.produced,
                first.lost,
                first.duplicates
            ),
            (100, 0xaaaa, 5, 1, 2),
            "{first:?}"
        );
        assert_eq!(
            first.produced,
            first.trained
                + first.stale
                + first.rejected
                + first.unused
                + first.after_end
                + first.lost
        );
        assert_eq!((rows[1].produced, rows[1].unused, rows[1].lost), (1, 1, 0));
        let t = Ledger::total(&rows);
        assert_eq!((t.produced, t.trained, t.lost, t.duplicates), (9, 2, 1, 2));
        assert_eq!(l.foreign_count(), 1);
    }
}
