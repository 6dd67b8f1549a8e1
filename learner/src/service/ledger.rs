//! The fragment ledger: per actor incarnation, how many fragments it handed over (from its
//! sequence numbers) and what became of each — trained, stale, rejected, unused, after the end —
//! and so how many were lost: handed over, yet neither trained on nor counted.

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
    /// The process id it joined with (0: unknown — it never joined this learner, or the total).
    pub pid: u32,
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
    }
}

/// The ledger of one learner incarnation.
#[derive(Debug, Default)]
pub(super) struct Ledger {
    /// By (actor id, pid): the highest sequence number seen, and the counts.
    rows: BTreeMap<(u32, u32), (Option<u64>, LedgerRow)>,
    /// The pid each actor id last joined with.
    current: BTreeMap<u32, u32>,
    /// Messages of no actor of this run (foreign run, wrong session, bad magic or version).
    foreign: u64,
}

impl Ledger {
    /// Actor `id` joined as process `pid`: its later messages count towards that incarnation.
    pub(super) fn joined(&mut self, id: u32, pid: u32) {
        self.current.insert(id, pid);
    }

    /// The pid actor `id` last joined with (0 if it never did).
    pub(super) fn pid_of(&self, id: u32) -> u32 {
        self.current.get(&id).copied().unwrap_or(0)
    }

    fn row(&mut self, id: u32, pid: u32) -> &mut (Option<u64>, LedgerRow) {
        self.rows.entry((id, pid)).or_insert_with(|| {
            let row = LedgerRow {
                actor_id: id,
                pid,
                ..LedgerRow::default()
            };
            (None, row)
        })
    }

    /// A fragment of incarnation (`id`, `pid`) with sequence number `seq` arrived.
    pub(super) fn saw(&mut self, id: u32, pid: u32, seq: u64) {
        let (max, _) = self.row(id, pid);
        *max = Some(max.map_or(seq, |m| m.max(seq)));
    }

    /// One fragment of incarnation (`id`, `pid`) met `fate`.
    pub(super) fn fate(&mut self, id: u32, pid: u32, fate: Fate) {
        let (_, r) = self.row(id, pid);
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

    /// Every incarnation's row, `produced` and `lost` filled in, in (actor, pid) order.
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
        l.joined(0, 100);
        for seq in [0, 1, 2, 4] {
            l.saw(0, 100, seq);
        }
        l.fate(0, 100, Fate::Trained);
        l.fate(0, 100, Fate::Trained);
        l.fate(0, 100, Fate::Stale);
        l.fate(0, 100, Fate::AfterEnd);
        // A restart under the same id numbers from 0 again: a row of its own.
        l.joined(0, 200);
        assert_eq!(l.pid_of(0), 200);
        l.saw(0, 200, 0);
        l.fate(0, 200, Fate::Unused);
        l.foreign();
        // A forger with the right session repeating sequence number 0: every message counted.
        for _ in 0..3 {
            l.saw(9, 0, 0);
            l.fate(9, 0, Fate::Rejected);
        }
        let rows = l.rows();
        assert_eq!(rows.len(), 3);
        assert_eq!(
            (rows[2].produced, rows[2].rejected, rows[2].lost),
            (3, 3, 0)
        );
        let first = rows[0];
        assert_eq!(
            (first.pid, first.produced, first.lost),
            (100, 5, 1),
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
        assert_eq!((t.produced, t.trained, t.lost), (9, 2, 1));
        assert_eq!(l.foreign_count(), 1);
    }
}
