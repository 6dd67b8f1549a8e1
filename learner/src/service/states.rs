//! The actors' states: received and checked before each fragment, kept a few per actor, and
//! the ones of the round an update trained on handed to that update's checkpoint.

use std::collections::{BTreeMap, VecDeque};

use quadgain_protocol::checkpoint::ActorSnapshot;
use quadgain_protocol::message::{RejectReason, validate_state};

use std::path::Path;

use super::Learner;
use super::error::LearnerError;
use crate::stats::EpisodeStats;

/// States kept per actor: its flow control keeps at most two fragments in flight, so the one
/// of the fragment an update trained on is among the newest four.
const KEPT_PER_ACTOR: usize = 4;

/// The newest states of each actor, by actor id.
#[derive(Debug, Default)]
pub(super) struct ActorStates {
    /// Per actor: `(seq of the fragment it preceded, state)`, oldest first.
    by_actor: BTreeMap<u32, VecDeque<(u64, ActorSnapshot)>>,
}

impl ActorStates {
    /// Keep `bytes` as actor `id`'s state before its fragment `seq` of `policy_version`,
    /// reusing the buffer of its oldest kept state once it has [`KEPT_PER_ACTOR`].
    fn keep(
        &mut self,
        id: u32,
        policy_version: u64,
        seq: u64,
        n_envs: u32,
        format: u32,
        bytes: &[u8],
    ) {
        let kept = self.by_actor.entry(id).or_default();
        if kept.back().is_some_and(|&(newest, _)| seq <= newest) {
            // A second copy (a resend across hosts) or out of order: the kept one stands.
            return;
        }
        let (_, mut slot) = if kept.len() >= KEPT_PER_ACTOR {
            kept.pop_front()
                .expect("the queue holds KEPT_PER_ACTOR > 0 states")
        } else {
            let empty = ActorSnapshot {
                actor_id: id,
                policy_version: 0,
                n_envs: 0,
                format: 0,
                bytes: Vec::new(),
            };
            (0, empty)
        };
        slot.policy_version = policy_version;
        slot.n_envs = n_envs;
        slot.format = format;
        slot.bytes.clear();
        slot.bytes.extend_from_slice(bytes);
        kept.push_back((seq, slot));
    }

    /// The state actor `id` sent with its fragment `seq`, if it is still kept.
    fn of_fragment(&self, id: u32, seq: u64) -> Option<&ActorSnapshot> {
        self.by_actor
            .get(&id)?
            .iter()
            .find(|(s, _)| *s == seq)
            .map(|(_, state)| state)
    }

    /// The states of the fragments `(actor id, seq)` of a round, in actor order; a fragment
    /// whose state did not arrive has none.
    pub(super) fn of_round(&self, round: &[(u32, u64)]) -> Vec<ActorSnapshot> {
        let mut out: Vec<ActorSnapshot> = round
            .iter()
            .filter_map(|&(id, seq)| self.of_fragment(id, seq).cloned())
            .collect();
        out.sort_by_key(|s| s.actor_id);
        out
    }

    /// Forget actor `id`'s states (a new process joined under its id).
    pub(super) fn forget(&mut self, id: u32) {
        self.by_actor.remove(&id);
    }
}

/// The learner's own part of a checkpoint's resume state: the episode statistics (bincode).
pub(super) fn encode_stats(stats: &EpisodeStats) -> Vec<u8> {
    bincode::serde::encode_to_vec(stats, bincode::config::standard())
        .expect("episode statistics are plain numbers and always encode")
}

/// The episode statistics a checkpoint (`path`) holds.
pub(super) fn decode_stats(bytes: &[u8], path: &Path) -> Result<EpisodeStats, LearnerError> {
    let err = |reason: String| LearnerError::BadResumeState {
        path: path.display().to_string(),
        reason,
    };
    let config = bincode::config::standard().with_limit::<{ 1 << 20 }>();
    let (stats, used): (EpisodeStats, usize) =
        bincode::serde::decode_from_slice(bytes, config).map_err(|e| err(e.to_string()))?;
    if used != bytes.len() {
        return Err(err(format!("{} trailing bytes", bytes.len() - used)));
    }
    Ok(stats)
}

impl Learner {
    /// Take in every state waiting: checked (run, session, sender, length, checksum) on a
    /// copy, kept for the checkpoint, or rejected and counted.
    pub(super) fn drain_states(&mut self) -> Result<(), LearnerError> {
        loop {
            let Some(sample) = self
                .ports
                .states
                .receive()
                .map_err(|e| LearnerError::Port(format!("receive state: {e:?}")))?
            else {
                return Ok(());
            };
            let header = *sample.user_header();
            let sender = header.msg.sender;
            match validate_state(&header, sample.payload(), self.domain.key(), self.session) {
                Ok(())
                    if self
                        .roster
                        .get(&sender)
                        .is_some_and(|m| m.incarnation == header.msg.incarnation) =>
                {
                    self.actor_states.keep(
                        sender,
                        header.msg.policy_version,
                        header.msg.seq,
                        header.n_envs,
                        header.format,
                        sample.payload(),
                    );
                }
                Ok(()) => self.reject(RejectReason::UnknownSender, "state", sender),
                Err(r) => self.reject(r, "state", sender),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episode_statistics_round_trip_and_garbage_is_refused() {
        let mut stats = EpisodeStats::new();
        stats.record(quadgain_protocol::outcome::Outcome::Success, -12.5, 40);
        let bytes = encode_stats(&stats);
        assert_eq!(decode_stats(&bytes, Path::new("c")).unwrap(), stats);
        let e = decode_stats(&[0xff; 3], Path::new("c.ckpt")).unwrap_err();
        assert!(e.to_string().contains("c.ckpt"), "{e}");
    }

    #[test]
    fn the_state_of_each_trained_fragment_is_found_among_the_newest_four() {
        let mut s = ActorStates::default();
        for seq in 0..6u64 {
            s.keep(1, seq, seq, 2, 1, &[seq as u8; 3]);
        }
        s.keep(0, 4, 4, 2, 1, &[9; 2]);
        let round = s.of_round(&[(1, 4), (0, 4), (2, 4)]);
        assert_eq!(round.len(), 2, "actor 2 sent no state");
        assert_eq!((round[0].actor_id, round[0].bytes.clone()), (0, vec![9, 9]));
        assert_eq!((round[1].actor_id, round[1].policy_version), (1, 4));
        assert_eq!(round[1].bytes, vec![4; 3]);
        assert!(s.of_fragment(1, 1).is_none(), "older than the newest four");
        s.forget(1);
        assert!(s.of_fragment(1, 5).is_none());
    }
}
