//! What the roster holds: members, their fragments, and why a member leaves.

use std::time::Instant;

use quadgain_protocol::message::{FragmentHeader, StepRecord};

/// A fragment copied out of shared memory (validated on the copy, so a writer cannot change it
/// after the check).
#[derive(Debug, Clone)]
pub(super) struct Fragment {
    pub(super) header: FragmentHeader,
    pub(super) records: Vec<StepRecord>,
    pub(super) received_ns: u64,
    /// The incarnation that sent it (with the sender, its row of the ledger).
    pub(super) incarnation: u32,
}

/// Why a member leaves the roster.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Departure {
    /// It sent `LEAVE`.
    Left,
    /// Alive but owed its fragment longer than `run.stall_timeout_s`.
    Stalled,
    /// Its node is dead or absent, or a new process joined under its id.
    Died,
}

#[derive(Debug)]
pub(super) struct Member {
    pub(super) n_envs: u32,
    /// The OS process id it joined with (on its own host; for logs and the ledger).
    pub(super) pid: u32,
    /// The incarnation it joined with: its messages carry it, the roster lists it.
    pub(super) incarnation: u32,
    pub(super) last_seq: Option<u64>,
    pub(super) pending: Vec<Fragment>,
    /// Since when the learner has been waiting for this member's next fragment.
    pub(super) waiting_since: Instant,
}
