//! The learner's account of a run: what `summary.json` holds.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::breakdown::BreakdownSummary;

/// What a finished (or interrupted) run did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LearnerSummary {
    /// Stopped by SIGINT/SIGTERM before the total (resumable).
    pub interrupted: bool,
    /// PPO updates done in all (including before a resume).
    pub updates: u64,
    /// Environment steps consumed.
    pub env_steps: u64,
    /// Wall time of this process, s.
    pub wall_s: f64,
    /// Fragments accepted.
    pub fragments_accepted: u64,
    /// Fragments rejected (every reason, stale policy included); with `fragments_accepted`
    /// this is every fragment the actors delivered: the fragment ledger.
    pub fragments_rejected: u64,
    /// Accepted fragments that an update trained on.
    pub fragments_trained: u64,
    /// Accepted fragments dropped before training (too old by then, or their actor left).
    pub fragments_dropped: u64,
    /// Accepted fragments still waiting when the run ended.
    pub fragments_unused: u64,
    /// Fragments that arrived after the last update (made before the actor saw the shutdown
    /// order); neither accepted nor rejected. Ledger: every fragment an actor delivered is
    /// accepted + rejected + after_end.
    pub fragments_after_end: u64,
    /// Second copies of fragments already counted (resent by a bridge across hosts), dropped
    /// before any check; outside the ledger's balance.
    pub fragments_duplicate: u64,
    /// Checkpoint writes that failed (disk full, unwritable); training went on.
    pub checkpoints_failed: u64,
    /// With `--resume`: updates the previous incarnation had done past its last checkpoint,
    /// redone by this one.
    pub updates_lost_at_resume: u64,
    /// Fragments and other messages rejected.
    pub messages_rejected: u64,
    /// Rejections per reason (only reasons seen).
    pub rejected_by_reason: BTreeMap<String, u64>,
    /// Sequence numbers skipped by senders (fragments lost before receipt).
    pub sequence_gaps: u64,
    /// Members dropped because they stalled.
    pub actors_stalled: u64,
    /// Fragments dropped because their policy was too old (rejected on receipt or dropped
    /// while waiting) or because their actor left before they were trained on.
    pub fragments_stale: u64,
    /// Path of the final checkpoint.
    pub final_checkpoint: String,
    /// Where the time went.
    pub breakdown: Option<BreakdownSummary>,
    /// Peak resident set size of the learner process, KiB.
    pub peak_rss_kib: u64,
    /// The fragment ledger, one row per actor incarnation: `produced = trained + stale +
    /// rejected + unused + after_end + lost`.
    pub ledger: Vec<super::LedgerRow>,
    /// The sum of the ledger's rows.
    pub ledger_total: super::LedgerRow,
    /// Fragments of no actor of this run (foreign run, wrong session): in no row.
    pub fragments_foreign: u64,
}
