//! The roster of actors: joins and departures, receiving and validating fragments, liveness
//! and stall checks, and when a round of fragments is ready to train on.

use core::time::Duration;
use std::time::Instant;

use quadgain_protocol::message::{
    FragmentExpectation, FragmentHeader, MsgHeader, RejectReason, member_kind, monotonic_ns,
    validate_fragment, validate_member,
};
use quadgain_protocol::transport::actor_id_of_node;

use super::error::LearnerError;
use super::ledger::Fate;
use super::roster::{Departure, Fragment, Member};
use super::{LOG_TARGET, Learner};
use crate::run_config::Mode;

impl Learner {
    pub(super) fn reject(&mut self, reason: RejectReason, what: &str, sender: u32) {
        if self.rejected.record(reason) {
            tracing::warn!(target: LOG_TARGET,
                reason = reason.name(),
                sender,
                "rejected a {what} message (further ones of this kind are counted, not logged)"
            );
        }
    }

    pub(super) fn drain_members(&mut self) -> Result<(), LearnerError> {
        let mut joined = false;
        while let Some(sample) = self
            .ports
            .members
            .receive()
            .map_err(|e| LearnerError::Port(format!("receive membership: {e:?}")))?
        {
            let m = *sample.payload();
            drop(sample);
            if let Err(r) = validate_member(&m, self.domain.key(), self.session) {
                self.reject(r, "membership", m.msg.sender);
                continue;
            }
            let id = m.msg.sender;
            match m.kind {
                member_kind::JOIN => {
                    let incarnation = m.msg.incarnation;
                    let known = self.roster.get(&id).map(|x| x.incarnation);
                    if known.is_some_and(|i| i != incarnation) {
                        // A restarted process under the same id: the old one died (its node
                        // may not be listed as dead yet).
                        if let Some(old) = self.roster.remove(&id) {
                            tracing::warn!(target: LOG_TARGET,
                                actor_id = id,
                                pid = old.pid,
                                "actor was replaced by a new process (the old one died)"
                            );
                            self.forget(id, old, Departure::Died);
                        }
                    }
                    if self.orphans.contains_key(&id) {
                        // Its dead predecessor's fragment still stands for this id in the
                        // coming update: admitting the new process now would let it make a
                        // second fragment for the same version. It sends JOIN again every
                        // second until it is listed; by then that update is done.
                        tracing::info!(target: LOG_TARGET,
                            actor_id = id,
                            "join deferred until the dead predecessor's fragment is trained on"
                        );
                        continue;
                    }
                    if known != Some(incarnation) {
                        tracing::info!(target: LOG_TARGET,
                            actor_id = id,
                            n_envs = m.n_envs,
                            pid = m.pid,
                            incarnation,
                            "actor joined"
                        );
                        self.roster_published = false;
                        self.ledger.joined(id, incarnation, m.pid);
                        self.roster.insert(
                            id,
                            Member {
                                n_envs: m.n_envs,
                                pid: m.pid,
                                incarnation,
                                last_seq: None,
                                pending: Vec::new(),
                                waiting_since: Instant::now(),
                            },
                        );
                    }
                    joined = true;
                }
                _ => {
                    // Only the member itself leaves: a predecessor's late LEAVE is no news.
                    let own = self
                        .roster
                        .get(&id)
                        .is_some_and(|x| x.incarnation == m.msg.incarnation);
                    if let Some(m) = own.then(|| self.roster.remove(&id)).flatten() {
                        tracing::info!(target: LOG_TARGET, actor_id = id, "actor left");
                        self.forget(id, m, Departure::Left);
                    }
                }
            }
        }
        self.expected_envs = self.expected_envs.max(self.round_envs());
        if joined {
            // Hand the newest weights and control to the new subscribers, then wake them.
            self.ports.update_broadcast_connections()?;
            self.ports
                .wake_actors
                .notify()
                .map_err(|e| LearnerError::Port(format!("notify actors: {e:?}")))?;
        }
        Ok(())
    }

    pub(super) fn drain_fragments(&mut self) -> Result<(), LearnerError> {
        let expect = FragmentExpectation {
            run_key: self.domain.key(),
            session: self.session,
            n_steps: self.opts.config.ppo.n_steps as u32,
            contract: self.contract.fingerprint,
        };
        loop {
            let Some(sample) = self
                .ports
                .fragments
                .receive()
                .map_err(|e| LearnerError::Port(format!("receive fragment: {e:?}")))?
            else {
                return Ok(());
            };
            let header = *sample.user_header();
            let payload = sample.payload();
            if payload.len()
                > quadgain_protocol::message::MAX_ENVS_PER_ACTOR
                    * quadgain_protocol::message::MAX_STEPS_PER_FRAGMENT
            {
                drop(sample);
                self.fragments_rejected += 1;
                self.reject(RejectReason::BadShape, "fragment", header.msg.sender);
                self.book(&header.msg, Fate::Rejected);
                continue;
            }
            let mut records = self.pool.pop().unwrap_or_default();
            records.clear();
            records.extend_from_slice(payload);
            drop(sample);
            let received_ns = monotonic_ns();
            let sender = header.msg.sender;
            // Checked once. A well-formed second copy of a fragment already counted is dropped
            // (a bridge resent it); a malformed message is rejected with its reason whatever
            // its number.
            let valid = validate_fragment(&header, &records, &expect);
            if valid.is_ok() && self.second_copy(&header.msg) {
                self.pool.push(records);
                continue;
            }
            if let Err(r) = valid.and_then(|()| self.accept_fragment(&header)) {
                self.pool.push(records);
                let fate = if r == RejectReason::StalePolicy {
                    self.fragments_stale += 1;
                    Fate::Stale
                } else {
                    Fate::Rejected
                };
                self.fragments_rejected += 1;
                self.reject(r, "fragment", sender);
                self.book(&header.msg, fate);
                continue;
            }
            self.fragments_accepted += 1;
            let m = self
                .roster
                .get_mut(&sender)
                .expect("accept_fragment checked that the sender is a member");
            m.pending.push(Fragment {
                header,
                records,
                received_ns,
                incarnation: header.msg.incarnation,
            });
            self.ledger
                .saw(sender, header.msg.incarnation, header.msg.seq);
        }
    }

    /// After the last update: read what actors made meanwhile (they had not yet seen the
    /// shutdown order) and count it as `fragments_after_end`, neither accepted nor rejected.
    pub(super) fn drain_late_fragments(&mut self) -> Result<(), LearnerError> {
        while let Some(sample) = self
            .ports
            .fragments
            .receive()
            .map_err(|e| LearnerError::Port(format!("receive fragment: {e:?}")))?
        {
            let msg = sample.user_header().msg;
            drop(sample);
            if self.second_copy(&msg) {
                continue;
            }
            self.fragments_after_end += 1;
            self.book(&msg, Fate::AfterEnd);
        }
        Ok(())
    }

    /// Whether a fragment is a second copy of one already counted (by run, session, sender,
    /// incarnation and sequence number: a bridge resent it after a restart whose
    /// acknowledgement was lost); then it is counted as a duplicate and must be dropped.
    fn second_copy(&mut self, msg: &MsgHeader) -> bool {
        if self.is_ours(msg) && self.ledger.duplicate(msg.sender, msg.incarnation, msg.seq) {
            tracing::debug!(target: LOG_TARGET,
                sender = msg.sender,
                incarnation = msg.incarnation,
                seq = msg.seq,
                "dropped a second copy of a fragment"
            );
            self.fragments_duplicate += 1;
            return true;
        }
        false
    }

    /// Book a fragment that was not accepted into the ledger row of the incarnation its
    /// header names — when it is of this run and session; otherwise it belongs to no actor of
    /// the run and is counted as foreign.
    fn book(&mut self, msg: &MsgHeader, fate: Fate) {
        if !self.is_ours(msg) {
            self.ledger.foreign();
            return;
        }
        self.ledger.saw(msg.sender, msg.incarnation, msg.seq);
        self.ledger.fate(msg.sender, msg.incarnation, fate);
    }

    /// Whether a message names an actor of this run and session (its ledger row), rather than
    /// no actor of the run (foreign).
    fn is_ours(&self, msg: &MsgHeader) -> bool {
        msg.run_key == self.domain.key()
            && msg.session == self.session
            && msg.sender < quadgain_protocol::message::MAX_ACTOR_ID
    }

    /// Take in a validated fragment from a member: its shape, sequence and policy version.
    fn accept_fragment(&mut self, header: &FragmentHeader) -> Result<(), RejectReason> {
        let current = self.ppo.policy_version();
        let mode = self.opts.config.run.mode;
        let Some(m) = self
            .roster
            .get_mut(&header.msg.sender)
            .filter(|m| m.incarnation == header.msg.incarnation)
        else {
            // No member, or a predecessor's fragment arriving after its successor joined.
            return Err(RejectReason::UnknownSender);
        };
        if header.n_envs != m.n_envs {
            return Err(RejectReason::BadShape);
        }
        let seq = header.msg.seq;
        if let Some(last) = m.last_seq {
            if seq <= last {
                return Err(RejectReason::StaleSequence);
            }
            if seq > last + 1 {
                self.sequence_gaps += seq - last - 1;
            }
        }
        m.last_seq = Some(seq);
        let v = header.msg.policy_version;
        let ok = match mode {
            Mode::Sync => v == current,
            Mode::Async => v <= current && v + 1 >= current,
        };
        if !ok {
            return Err(RejectReason::StalePolicy);
        }
        Ok(())
    }

    /// Drop members that have owed a fragment for longer than `run.stall_timeout_s` (a stopped
    /// or hung process: its node is alive, it just does not deliver).
    pub(super) fn check_stalls(&mut self) {
        let timeout = Duration::from_secs_f64(self.opts.config.run.stall_timeout_s);
        let stalled: Vec<u32> = self
            .roster
            .iter()
            .filter(|(_, m)| m.pending.is_empty() && m.waiting_since.elapsed() > timeout)
            .map(|(&id, _)| id)
            .collect();
        for id in stalled {
            if let Some(m) = self.roster.remove(&id) {
                tracing::warn!(target: LOG_TARGET,
                    actor_id = id,
                    pid = m.pid,
                    "actor stalled (no fragment for {:.1} s); carrying on without it",
                    m.waiting_since.elapsed().as_secs_f64()
                );
                self.actors_stalled += 1;
                self.forget(id, m, Departure::Stalled);
            }
        }
    }

    /// The ids of the actors whose nodes are alive now. List them *before* draining the
    /// queues, then pass them to [`Self::forget_dead`]: a process the listing shows dead had
    /// finished publishing before it died, so what it sent is in the queues by then, and a
    /// drain between the two takes it in as a member's (see `forget`). Drained before the
    /// listing instead, a fragment sent in between would come from an unknown sender.
    pub(super) fn alive_actor_ids(&self) -> Result<Vec<u32>, LearnerError> {
        Ok(self
            .domain
            .alive_nodes()?
            .iter()
            .filter_map(|n| actor_id_of_node(n))
            .collect())
    }

    /// Take the members that `alive` (from [`Self::alive_actor_ids`]) does not list out of
    /// the roster; after the shutdown order (`shutting_down`) that is how an actor ends whose
    /// leave message did not come first, and it is no warning.
    pub(super) fn forget_dead(&mut self, alive: &[u32], shutting_down: bool) {
        let dead: Vec<u32> = self
            .roster
            .keys()
            .copied()
            .filter(|id| !alive.contains(id))
            .collect();
        for id in dead {
            if let Some(m) = self.roster.remove(&id) {
                if shutting_down {
                    tracing::info!(target: LOG_TARGET,
                        actor_id = id,
                        pid = m.pid,
                        "actor ended after the shutdown order"
                    );
                } else {
                    tracing::warn!(target: LOG_TARGET,
                        actor_id = id,
                        pid = m.pid,
                        "actor is gone (its node is dead or absent); carrying on without it"
                    );
                }
                self.forget(id, m, Departure::Died);
            }
        }
    }

    /// Take member `id` out of the roster because it left, stalled or died.
    ///
    /// Sync mode, death: the fragment it delivered for the current version stays in the
    /// coming update (an orphan: made by the newest policy, so still valid) and its share of
    /// environments is still expected, so the update waits up to `run.join_grace_s` for a
    /// replacement (`--restart-actors` brings one within a second) instead of training on
    /// fewer samples; the restarted process joins once the orphan is trained on. Every other
    /// case: its share is no longer waited for, and what it delivered but was not trained on
    /// is dropped and counted.
    fn forget(&mut self, id: u32, mut m: Member, why: Departure) {
        self.roster_changed = Instant::now();
        // A later process under this id numbers its fragments from 0 again.
        self.actor_states.forget(id);
        self.roster_published = false;
        let keep = self.opts.config.run.mode == Mode::Sync && why == Departure::Died;
        if keep {
            let current = self.ppo.policy_version();
            if let Some(i) = m
                .pending
                .iter()
                .position(|f| f.header.msg.policy_version == current)
            {
                let f = m.pending.remove(i);
                tracing::info!(target: LOG_TARGET,
                    actor_id = id,
                    policy_version = current,
                    "keeping the fragment it delivered before it died for the coming update"
                );
                self.orphans.insert(id, f);
            }
        } else {
            self.expected_envs = self.expected_envs.saturating_sub(m.n_envs as usize);
        }
        for f in m.pending {
            self.fragments_stale += 1;
            self.fragments_dropped += 1;
            self.ledger.fate(id, f.incarnation, Fate::Stale);
            self.pool.push(f.records);
        }
    }

    /// Drop pending fragments that updates since their receipt made too old (async: more than
    /// one version behind; sync: any older version), the members' and the orphans', and count them.
    fn drop_stale(&mut self) {
        let current = self.ppo.policy_version();
        let max_lag = match self.opts.config.run.mode {
            Mode::Sync => 0,
            Mode::Async => 1,
        };
        // Keeps a fragment that is fresh enough; hands a stale one's records back to the pool.
        let pool = &mut self.pool;
        let ledger = &mut self.ledger;
        let mut dropped = 0u64;
        let mut sift = |f: &mut Fragment| {
            let keep = f.header.msg.policy_version + max_lag >= current;
            if !keep {
                pool.push(std::mem::take(&mut f.records));
                ledger.fate(f.header.msg.sender, f.incarnation, Fate::Stale);
                dropped += 1;
            }
            keep
        };
        for m in self.roster.values_mut() {
            m.pending.retain_mut(&mut sift);
        }
        self.orphans.retain(|_, f| sift(f));
        self.fragments_stale += dropped;
        self.fragments_dropped += dropped;
    }

    fn roster_envs(&self) -> usize {
        self.roster.values().map(|m| m.n_envs as usize).sum()
    }

    /// Environments the next round would hold: the members' and the orphans'.
    fn round_envs(&self) -> usize {
        self.roster_envs()
            + self
                .orphans
                .values()
                .map(|f| f.header.n_envs as usize)
                .sum::<usize>()
    }

    /// Whether the next update can start: every member alive has delivered a fragment and the
    /// members together step the environments the run expects (`ppo.n_envs`, so the paper's
    /// 3 actors × 1 env always train on 3 × 2048 samples even if one joins a moment later).
    /// With fewer, the learner waits until the roster has been unchanged for
    /// `run.join_grace_s` and then goes on with the actors it has (a late or lone actor).
    pub(super) fn ready(&mut self) -> bool {
        self.drop_stale();
        if (self.roster.is_empty() && self.orphans.is_empty())
            || self.roster.values().any(|m| m.pending.is_empty())
        {
            return false;
        }
        let envs = self.round_envs();
        if envs >= self.expected_envs {
            return true;
        }
        let grace = Duration::from_secs_f64(self.opts.config.run.join_grace_s);
        if self.roster_changed.elapsed() >= grace {
            tracing::info!(target: LOG_TARGET,
                envs,
                expected = self.expected_envs,
                "going on with the actors alive (no change for {grace:?})"
            );
            self.expected_envs = envs;
            return true;
        }
        false
    }

    /// One fragment of every member (the oldest) and every orphan, in actor-id order (the
    /// order of an undisturbed run, so a run with deaths at the same points is reproducible).
    pub(super) fn take_round(&mut self) -> Vec<Fragment> {
        let current = self.ppo.policy_version();
        let mut round: Vec<(u32, Fragment)> =
            Vec::with_capacity(self.roster.len() + self.orphans.len());
        for (&id, m) in self.roster.iter_mut() {
            // In async mode a member may hold two fragments; use the oldest first.
            round.push((id, m.pending.remove(0)));
        }
        round.extend(std::mem::take(&mut self.orphans));
        round.sort_by_key(|(id, _)| *id);
        self.fragments_trained += round.len() as u64;
        for (id, f) in &round {
            self.ledger.fate(*id, f.incarnation, Fate::Trained);
        }
        round
            .into_iter()
            .map(|(_, f)| {
                debug_assert!(f.header.msg.policy_version <= current);
                f
            })
            .collect()
    }
}
