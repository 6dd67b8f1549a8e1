//! The learner process: owns a run's iceoryx2 services, gathers and validates fragments from
//! the actors alive, runs PPO on them, broadcasts new weights, writes checkpoints and metrics.

use core::time::Duration;
use std::collections::BTreeMap;
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use quadgain_protocol::checkpoint::{Checkpoint, CheckpointError};
use quadgain_protocol::contract::ContractWire;
use quadgain_protocol::layout::{LAYOUT_ID, N_PARAMS};
use quadgain_protocol::message::{
    ControlMsg, FragmentExpectation, FragmentHeader, LEARNER_SENDER, MAGIC_CONTROL, MAGIC_WEIGHTS,
    MsgHeader, RejectCounters, RejectReason, StepRecord, member_kind, monotonic_ns, run_state,
    validate_fragment, validate_member, weights_crc32,
};
use quadgain_protocol::mlp::ForwardScratch;
use quadgain_protocol::run_dir::RunDir;
use quadgain_protocol::transport::{
    LearnerPorts, RunDomain, TransportError, actor_id_of_node, create_session_token, wait_events,
};
use serde::Serialize;

use crate::assemble::{FragmentRef, OutcomeCounts, assemble};
use crate::breakdown::{Breakdown, BreakdownSummary};
use crate::ckpt_writer::{CheckpointWriter, Job};
use crate::ppo::{Ppo, PpoError, UpdateStats};
use crate::rollout_buffer::RolloutBuffer;
use crate::run_config::{Mode, RunConfig};
use crate::stats::EpisodeStats;

/// Everything the learner process needs to run.
#[derive(Debug, Clone)]
pub struct LearnerOptions {
    /// Run id (names the iceoryx2 domain).
    pub run_id: String,
    /// Run directory: config, checkpoints, metrics.
    pub run_dir: PathBuf,
    /// The resolved configuration.
    pub config: RunConfig,
    /// Continue from `run_dir/checkpoints/latest.ckpt`.
    pub resume: bool,
    /// The live progress line to draw on stderr (the caller's, so its logger can print above
    /// it), or `None` for none.
    pub progress: Option<indicatif::ProgressBar>,
    /// When the process started (for the start-up share of the time breakdown).
    pub started: Instant,
}

/// Why the learner stopped early.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// iceoryx2 failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A checkpoint could not be written or read.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The PPO state could not be built.
    #[error(transparent)]
    Ppo(#[from] PpoError),
    /// A file of the run directory could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A port operation failed.
    #[error("iceoryx2: {0}")]
    Port(String),
    /// Nothing to resume from.
    #[error("--resume: no checkpoint at {0}")]
    NothingToResume(String),
    /// Stopped by SIGINT/SIGTERM; the latest checkpoint is resumable.
    #[error("interrupted after {updates} updates ({env_steps} env steps); resume with --resume")]
    Interrupted {
        /// Updates done.
        updates: u64,
        /// Environment steps consumed.
        env_steps: u64,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> LearnerError + '_ {
    move |source| LearnerError::Io {
        path: path.display().to_string(),
        source,
    }
}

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
}

/// A fragment copied out of shared memory (validated on the copy, so a writer cannot change it
/// after the check).
#[derive(Debug, Clone)]
struct Fragment {
    header: FragmentHeader,
    records: Vec<StepRecord>,
    received_ns: u64,
}

/// Why a member leaves the roster.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Departure {
    /// It sent `LEAVE`.
    Left,
    /// Alive but owed its fragment longer than `run.stall_timeout_s`.
    Stalled,
    /// Its node is dead or absent, or a new process joined under its id.
    Died,
}

#[derive(Debug)]
struct Member {
    n_envs: u32,
    pid: u32,
    last_seq: Option<u64>,
    pending: Vec<Fragment>,
    /// Since when the learner has been waiting for this member's next fragment.
    waiting_since: Instant,
}

/// One line of `metrics.jsonl`.
#[derive(Debug, Serialize)]
struct MetricsLine {
    update: u64,
    policy_version: u64,
    env_steps: u64,
    wall_s: f64,
    env_steps_per_s: f64,
    samples: usize,
    successes: u32,
    deviations: u32,
    timeouts: u32,
    window_successes: Option<u32>,
    window_deviations: Option<u32>,
    window_timeouts: Option<u32>,
    mean_episode_reward: Option<f64>,
    mean_episode_length: Option<f64>,
    entropy_loss: f64,
    explained_variance: f64,
    value_loss: f64,
    policy_loss: f64,
    approx_kl: f64,
    clip_fraction: f64,
    learning_rate: f64,
    std: f64,
    grad_norm: f64,
    actors_alive: usize,
    fragments_rejected: u64,
    fragments_stale: u64,
    sequence_gaps: u64,
    actors_stalled: u64,
    policy_lag_mean: f64,
    ipc_latency_us_max: f64,
    wait_s: f64,
    rollout_s: f64,
    assemble_s: f64,
    update_s: f64,
    io_s: f64,
}

struct Learner {
    opts: LearnerOptions,
    domain: RunDomain,
    ports: LearnerPorts,
    ppo: Ppo,
    env_steps: u64,
    stats: EpisodeStats,
    roster: BTreeMap<u32, Member>,
    /// Sync mode: the fragment an actor delivered for the current version before it died, by
    /// actor id; trained on in its round like a member's (see [`Learner::forget`]).
    orphans: BTreeMap<u32, Fragment>,
    rejected: RejectCounters,
    fragments_accepted: u64,
    fragments_rejected: u64,
    fragments_trained: u64,
    fragments_dropped: u64,
    fragments_after_end: u64,
    checkpoints_failed: u64,
    fragments_stale: u64,
    sequence_gaps: u64,
    /// The run's session token (this incarnation's), stamped into and expected in every header.
    session: u64,
    /// The run's contract as every control message carries it; its fingerprint is expected in
    /// every fragment.
    contract: ContractWire,
    weights_seq: u64,
    control_seq: u64,
    scratch: ForwardScratch<f32>,
    buffer: Option<RolloutBuffer>,
    metrics: File,
    start: Instant,
    pool: Vec<Vec<StepRecord>>,
    /// Environments an update waits for: `ppo.n_envs` at the start, lowered when an actor
    /// dies, raised when more join; see [`Learner::ready`].
    expected_envs: usize,
    /// When the roster last changed.
    roster_changed: Instant,
    /// Whether the control message carries the current roster.
    roster_published: bool,
    /// Members dropped for stalling.
    actors_stalled: u64,
    /// Where the time goes.
    times: Breakdown,
    /// Writes checkpoints off the training thread (taken at the end to flush it).
    ckpt_writer: Option<CheckpointWriter>,
    /// TensorBoard events of the same scalars as `metrics.jsonl` (never fails the run).
    tb: crate::tensorboard::TbWriter,
}

impl Learner {
    fn reject(&mut self, reason: RejectReason, what: &str, sender: u32) {
        if self.rejected.record(reason) {
            tracing::warn!(
                reason = reason.name(),
                sender,
                "rejected a {what} message (further ones of this kind are counted, not logged)"
            );
        }
    }

    fn publish_control(&mut self, state: u32) -> Result<(), LearnerError> {
        let c = &self.opts.config;
        let msg = ControlMsg {
            msg: MsgHeader::new(
                MAGIC_CONTROL,
                self.domain.key(),
                self.session,
                LEARNER_SENDER,
                self.ppo.policy_version(),
                self.control_seq,
            ),
            state,
            mode: c.run.mode.code(),
            seed: c.ppo.seed,
            n_steps: c.ppo.n_steps as u32,
            n_params: N_PARAMS as u32,
            layout_id: LAYOUT_ID,
            total_steps: c.ppo.total_timesteps,
            roster: self
                .roster
                .keys()
                .fold(0u64, |bits, &id| bits | (1u64 << id)),
            contract: self.contract,
        };
        self.roster_published = true;
        self.control_seq += 1;
        self.ports
            .control
            .send_copy(msg)
            .map_err(|e| LearnerError::Port(format!("send control: {e:?}")))?;
        self.ports
            .wake_actors
            .notify()
            .map_err(|e| LearnerError::Port(format!("notify actors: {e:?}")))?;
        Ok(())
    }

    fn publish_weights(&mut self) -> Result<(), LearnerError> {
        let params = self.ppo.params();
        let mut sample = self
            .ports
            .weights
            .loan_slice(N_PARAMS)
            .map_err(|e| LearnerError::Port(format!("loan weights: {e:?}")))?;
        sample.payload_mut().copy_from_slice(params);
        let crc32 = weights_crc32(params);
        *sample.user_header_mut() = quadgain_protocol::message::WeightsHeader {
            msg: MsgHeader::new(
                MAGIC_WEIGHTS,
                self.domain.key(),
                self.session,
                LEARNER_SENDER,
                self.ppo.policy_version(),
                self.weights_seq,
            ),
            layout_id: LAYOUT_ID,
            n_params: N_PARAMS as u32,
            crc32,
        };
        self.weights_seq += 1;
        sample
            .send()
            .map_err(|e| LearnerError::Port(format!("send weights: {e:?}")))?;
        self.ports
            .wake_actors
            .notify()
            .map_err(|e| LearnerError::Port(format!("notify actors: {e:?}")))?;
        Ok(())
    }

    fn drain_members(&mut self) -> Result<(), LearnerError> {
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
                    let known = self.roster.get(&id).map(|x| x.pid);
                    if known.is_some_and(|pid| pid != m.pid) {
                        // A restarted process under the same id: the old one died (its node
                        // may not be listed as dead yet).
                        if let Some(old) = self.roster.remove(&id) {
                            tracing::warn!(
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
                        tracing::info!(
                            actor_id = id,
                            "join deferred until the dead predecessor's fragment is trained on"
                        );
                        continue;
                    }
                    if known != Some(m.pid) {
                        tracing::info!(
                            actor_id = id,
                            n_envs = m.n_envs,
                            pid = m.pid,
                            "actor joined"
                        );
                        self.roster_published = false;
                        self.roster.insert(
                            id,
                            Member {
                                n_envs: m.n_envs,
                                pid: m.pid,
                                last_seq: None,
                                pending: Vec::new(),
                                waiting_since: Instant::now(),
                            },
                        );
                    }
                    joined = true;
                }
                _ => {
                    if let Some(m) = self.roster.remove(&id) {
                        tracing::info!(actor_id = id, "actor left");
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

    fn drain_fragments(&mut self) -> Result<(), LearnerError> {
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
                continue;
            }
            let mut records = self.pool.pop().unwrap_or_default();
            records.clear();
            records.extend_from_slice(payload);
            drop(sample);
            let received_ns = monotonic_ns();
            let sender = header.msg.sender;
            if let Err(r) = self.accept_fragment(&header, &records, &expect) {
                self.pool.push(records);
                if r == RejectReason::StalePolicy {
                    self.fragments_stale += 1;
                }
                self.fragments_rejected += 1;
                self.reject(r, "fragment", sender);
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
            });
        }
    }

    /// After the last update: read what actors made meanwhile (they had not yet seen the
    /// shutdown order) and count it as `fragments_after_end`, neither accepted nor rejected.
    fn drain_late_fragments(&mut self) -> Result<(), LearnerError> {
        while let Some(sample) = self
            .ports
            .fragments
            .receive()
            .map_err(|e| LearnerError::Port(format!("receive fragment: {e:?}")))?
        {
            drop(sample);
            self.fragments_after_end += 1;
        }
        Ok(())
    }

    fn accept_fragment(
        &mut self,
        header: &FragmentHeader,
        records: &[StepRecord],
        expect: &FragmentExpectation,
    ) -> Result<(), RejectReason> {
        validate_fragment(header, records, expect)?;
        let current = self.ppo.policy_version();
        let mode = self.opts.config.run.mode;
        let Some(m) = self.roster.get_mut(&header.msg.sender) else {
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
    fn check_stalls(&mut self) {
        let timeout = Duration::from_secs_f64(self.opts.config.run.stall_timeout_s);
        let stalled: Vec<u32> = self
            .roster
            .iter()
            .filter(|(_, m)| m.pending.is_empty() && m.waiting_since.elapsed() > timeout)
            .map(|(&id, _)| id)
            .collect();
        for id in stalled {
            if let Some(m) = self.roster.remove(&id) {
                tracing::warn!(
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

    fn check_liveness(&mut self) -> Result<(), LearnerError> {
        let alive: Vec<u32> = self
            .domain
            .alive_nodes()?
            .iter()
            .filter_map(|n| actor_id_of_node(n))
            .collect();
        let dead: Vec<u32> = self
            .roster
            .keys()
            .copied()
            .filter(|id| !alive.contains(id))
            .collect();
        for id in dead {
            if let Some(m) = self.roster.remove(&id) {
                tracing::warn!(
                    actor_id = id,
                    pid = m.pid,
                    "actor is gone (its node is dead or absent); carrying on without it"
                );
                self.forget(id, m, Departure::Died);
            }
        }
        Ok(())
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
                tracing::info!(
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
        let mut dropped = 0u64;
        let mut sift = |f: &mut Fragment| {
            let keep = f.header.msg.policy_version + max_lag >= current;
            if !keep {
                pool.push(std::mem::take(&mut f.records));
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
    fn ready(&mut self) -> bool {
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
            tracing::info!(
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
    fn take_round(&mut self) -> Vec<Fragment> {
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
        round
            .into_iter()
            .map(|(_, f)| {
                debug_assert!(f.header.msg.policy_version <= current);
                f
            })
            .collect()
    }

    fn train_on(&mut self, round: Vec<Fragment>) -> (UpdateStats, usize, f64, OutcomeCounts) {
        let t_assemble = Instant::now();
        let n_steps = self.opts.config.ppo.n_steps;
        let n_envs: usize = round.iter().map(|f| f.header.n_envs as usize).sum();
        let n_fragments = round.len().max(1);
        let mut buffer = match self.buffer.take() {
            Some(b) if b.n_envs() == n_envs && b.n_steps() == n_steps => b,
            _ => RolloutBuffer::new(n_envs, n_steps),
        };
        let current = self.ppo.policy_version();
        let lag_sum: f64 = round
            .iter()
            .map(|f| (current - f.header.msg.policy_version) as f64)
            .sum();
        if self.opts.config.run.bench_collect_only {
            // Benchmark only: the fragments were received and validated; nothing is trained.
            let samples = round.iter().map(|f| f.records.len()).sum();
            self.ppo.skip_update_for_bench();
            for f in round {
                self.pool.push(f.records);
            }
            self.times.assemble_s += t_assemble.elapsed().as_secs_f64();
            let lag = lag_sum / n_fragments as f64;
            return (
                UpdateStats::skipped(),
                samples,
                lag,
                OutcomeCounts::default(),
            );
        }
        let (params, two_core) = self.ppo.params_and_two_core();
        let fragments = round.iter().map(|f| FragmentRef {
            n_envs: f.header.n_envs as usize,
            records: &f.records,
            bootstrap: &f.header.bootstrap_obs,
        });
        let counts = assemble(
            &mut buffer,
            fragments,
            params,
            &mut self.scratch,
            &mut self.stats,
            two_core,
        );
        let c = &self.opts.config.ppo;
        buffer.compute_returns_and_advantages(c.gamma, c.gae_lambda);
        self.times.assemble_s += t_assemble.elapsed().as_secs_f64();
        let t_update = Instant::now();
        let stats = self.ppo.update(&buffer);
        self.times.update_s += t_update.elapsed().as_secs_f64();
        let samples = buffer.len();
        self.buffer = Some(buffer);
        for f in round {
            self.pool.push(f.records);
        }
        (stats, samples, lag_sum / n_fragments as f64, counts)
    }

    /// Hand this update's checkpoint to the writer thread (latest, and numbered every
    /// `run.checkpoint_every`). An earlier write that failed is logged and counted, and
    /// training goes on: the file that failed still holds its previous, complete checkpoint.
    fn write_checkpoints(&mut self) -> PathBuf {
        let checkpoint = self.ppo.checkpoint(self.env_steps);
        let latest = RunDir::new(&self.opts.run_dir).latest_checkpoint();
        let mut files = vec![latest.clone()];
        let u = self.ppo.policy_version();
        if u.is_multiple_of(self.opts.config.run.checkpoint_every) {
            files.push(RunDir::new(&self.opts.run_dir).numbered_checkpoint(u));
        }
        let failures = self
            .ckpt_writer
            .as_ref()
            .expect("the checkpoint writer lives until the run's last update")
            .submit(Job {
                checkpoint,
                paths: files,
            });
        for e in failures {
            self.checkpoint_failed(&e);
        }
        latest
    }

    fn checkpoint_failed(&mut self, e: &CheckpointError) {
        self.checkpoints_failed += 1;
        tracing::warn!(
            failed = self.checkpoints_failed,
            "checkpoint not written: {e}; training goes on and the previous checkpoint stays \
             the latest good one (free space or fix the directory to resume from a newer one)"
        );
    }
}

/// Keep the lines of `metrics.jsonl` up to update `keep` (a resume redoes the later ones; a
/// line torn by a crash goes too), rewritten atomically. Returns the last update the file
/// recorded before (0 if none).
fn truncate_metrics(path: &Path, keep: u64) -> Result<u64, LearnerError> {
    let Ok(text) = fs::read_to_string(path) else {
        return Ok(0);
    };
    let mut last = 0;
    let mut kept = String::new();
    for line in text.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        let Some(u) = v.get("update").and_then(|u| u.as_u64()) else {
            continue;
        };
        last = last.max(u);
        if u <= keep {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    quadgain_protocol::checkpoint::write_atomically(path, kept.as_bytes())?;
    Ok(last)
}

/// Run the learner until the run's total steps are consumed (Ok), `stop` is raised
/// (Err(Interrupted)) or something fails.
pub fn run_learner(
    opts: LearnerOptions,
    stop: Arc<AtomicBool>,
) -> Result<LearnerSummary, LearnerError> {
    let started = opts.started;
    let run_dir = opts.run_dir.clone();
    let dir = RunDir::new(&run_dir);
    fs::create_dir_all(dir.checkpoints()).map_err(io_err(&run_dir))?;
    let cfg_path = dir.config();
    fs::write(&cfg_path, opts.config.to_toml()).map_err(io_err(&cfg_path))?;

    let mut updates_lost = 0;
    let (ppo, env_steps) = if opts.resume {
        let latest = dir.latest_checkpoint();
        if !latest.exists() {
            return Err(LearnerError::NothingToResume(latest.display().to_string()));
        }
        let ckpt = Checkpoint::load(&latest)?;
        let ppo = Ppo::from_checkpoint(&ckpt)?;
        let u = ckpt.header.update_index;
        // metrics.jsonl says how far the previous incarnation got; the updates past the
        // checkpoint are redone, so their lines go (and a line torn by a crash).
        let last = truncate_metrics(&dir.metrics(), u)?;
        updates_lost = last.saturating_sub(u);
        tracing::info!(
            updates = u,
            env_steps = ckpt.header.env_steps,
            lost_updates = updates_lost,
            "resumed from update {u} at env step {} ({}); lost {updates_lost} update(s) done \
             after that checkpoint; the update in progress at the stop is collected anew",
            ckpt.header.env_steps,
            latest.display()
        );
        (ppo, ckpt.header.env_steps)
    } else {
        let ppo = Ppo::new(opts.config.ppo.clone()).map_err(PpoError::from)?;
        (ppo, 0)
    };

    let mut ppo = ppo;
    ppo.set_threads(opts.config.update_threads());
    let domain = RunDomain::new(&opts.run_id)?;
    // A crashed earlier run with this id may have left resources: clean dead nodes first.
    let _ = domain.alive_nodes();
    if !opts.resume {
        // A new run's actors start their sampler streams from the seed, whatever an earlier
        // run with this id left.
        domain.remove_sampler_files();
    }
    // A new token for every incarnation, before the services exist (actors read it once they
    // open them): processes of an earlier incarnation are rejected from now on.
    let session = create_session_token(&domain)?;
    tracing::info!(
        path = %domain.session_token_path().display(),
        "session token written (owner-only)"
    );
    let ports = LearnerPorts::create(&domain, N_PARAMS)?;
    let metrics_path = dir.metrics();
    let metrics = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&metrics_path)
        .map_err(io_err(&metrics_path))?;

    // What every actor flies and records with; it reaches them in every control message.
    let contract = opts.config.contract();
    tracing::info!(
        plant = contract.env.plant.name(),
        task = contract.env.task.name(),
        reward = contract.env.reward.name(),
        fingerprint = format!("{:016x}", contract.fingerprint()),
        "run contract"
    );
    let mut l = Learner {
        contract: contract.to_wire(),
        opts,
        domain,
        ports,
        ppo,
        env_steps,
        stats: EpisodeStats::new(),
        roster: BTreeMap::new(),
        orphans: BTreeMap::new(),
        rejected: RejectCounters::default(),
        fragments_accepted: 0,
        fragments_rejected: 0,
        fragments_trained: 0,
        fragments_dropped: 0,
        fragments_after_end: 0,
        checkpoints_failed: 0,
        fragments_stale: 0,
        sequence_gaps: 0,
        session,
        weights_seq: 0,
        control_seq: 0,
        scratch: ForwardScratch::new(),
        buffer: None,
        metrics,
        start: Instant::now(),
        pool: Vec::new(),
        expected_envs: 0,
        roster_changed: Instant::now(),
        roster_published: false,
        actors_stalled: 0,
        times: Breakdown::default(),
        ckpt_writer: Some(CheckpointWriter::start().map_err(io_err(&run_dir))?),
        tb: crate::tensorboard::TbWriter::create(&run_dir),
    };
    l.expected_envs = l.opts.config.ppo.n_envs;
    l.publish_control(run_state::RUNNING)?;
    l.publish_weights()?;
    l.times.startup_s = started.elapsed().as_secs_f64();
    tracing::info!(
        run_id = %l.opts.run_id,
        mode = ?l.opts.config.run.mode,
        total_steps = l.opts.config.ppo.total_timesteps,
        "learner ready; waiting for actors"
    );

    let total = l.opts.config.ppo.total_timesteps;
    let bar = match &l.opts.progress {
        Some(bar) => {
            // The planned steps: the total rounded up to whole updates of ppo.n_envs × n_steps.
            let c = &l.opts.config.ppo;
            bar.set_length(c.n_updates() * c.rollout_size() as u64);
            bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
            bar.clone()
        }
        None => indicatif::ProgressBar::hidden(),
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} steps ({per_sec}) {msg}",
        )
        .expect("the progress template is a valid constant"),
    );
    bar.set_position(l.env_steps);

    let mut last_liveness = Instant::now();
    let mut idle_since = Instant::now();
    let mut wait_start = Instant::now();
    let mut latest_ckpt = RunDir::new(&l.opts.run_dir).latest_checkpoint();
    let mut interrupted = false;
    while l.env_steps < total {
        if stop.load(Ordering::Relaxed) {
            // Wind down like a finished run (checkpoints flushed, actors told, the ledger and
            // summary written), then report the interruption.
            bar.abandon();
            interrupted = true;
            break;
        }
        wait_events(&l.ports.wake, Duration::from_millis(250))?;
        l.drain_members()?;
        l.drain_fragments()?;
        if last_liveness.elapsed() >= Duration::from_millis(500) {
            last_liveness = Instant::now();
            // A fragment an actor sent just before it died is taken in first, so that it
            // counts as delivered (see `forget`) however the death and the listing interleave.
            l.drain_fragments()?;
            l.check_liveness()?;
            l.check_stalls();
            if !l.roster.is_empty() {
                idle_since = Instant::now();
            } else if idle_since.elapsed() >= Duration::from_secs(l.opts.config.run.idle_log_s) {
                tracing::info!(
                    "no actor alive; waiting (start one with quadgain-actor --run-id {})",
                    l.opts.run_id
                );
                idle_since = Instant::now();
            }
        }
        if !l.roster_published {
            // Tell the actors who is a member (a dropped one joins again).
            l.publish_control(run_state::RUNNING)?;
        }
        if !l.ready() {
            continue;
        }
        let wait_s = wait_start.elapsed().as_secs_f64();
        l.times.wait_s += wait_s;
        let round = l.take_round();
        let mut ipc_latency_us_max: f64 = 0.0;
        let mut rollout_s: f64 = 0.0;
        for f in &round {
            let us = f.received_ns.saturating_sub(f.header.msg.sent_at_ns) as f64 / 1e3;
            ipc_latency_us_max = ipc_latency_us_max.max(us);
            l.times.fragment_latency_us.record(us);
            if f.header.weights_latency_ns > 0 {
                l.times
                    .weights_latency_us
                    .record(f.header.weights_latency_ns as f64 / 1e3);
            }
            rollout_s = rollout_s.max(f.header.collect_ns as f64 / 1e9);
        }
        l.times.rollout_s += rollout_s;
        let (assemble_before, update_before) = (l.times.assemble_s, l.times.update_s);
        let (train, samples, policy_lag_mean, counts) = l.train_on(round);
        let assemble_s = l.times.assemble_s - assemble_before;
        let update_s = l.times.update_s - update_before;
        l.env_steps += samples as u64;
        let t_publish = Instant::now();
        l.publish_weights()?;
        l.times.publish_s += t_publish.elapsed().as_secs_f64();
        wait_start = Instant::now();
        for m in l.roster.values_mut() {
            m.waiting_since = wait_start;
        }
        let t_io = Instant::now();
        if !l.opts.config.run.bench_collect_only {
            latest_ckpt = l.write_checkpoints();
        }
        let update = l.ppo.policy_version();
        let window = update
            .is_multiple_of(l.opts.config.ppo.monitor_window_updates as u64)
            .then(|| l.stats.take_window());
        let wall_s = l.start.elapsed().as_secs_f64();
        let line = MetricsLine {
            update,
            policy_version: update,
            env_steps: l.env_steps,
            wall_s,
            env_steps_per_s: l.env_steps as f64 / wall_s,
            samples,
            successes: counts.successes,
            deviations: counts.deviations,
            timeouts: counts.timeouts,
            window_successes: window.as_ref().map(|w| w.successes),
            window_deviations: window.as_ref().map(|w| w.deviations),
            window_timeouts: window.as_ref().map(|w| w.timeouts),
            mean_episode_reward: l.stats.ep_rew_mean(),
            mean_episode_length: l.stats.ep_len_mean(),
            entropy_loss: train.entropy_loss,
            explained_variance: train.explained_variance,
            value_loss: train.value_loss,
            policy_loss: train.policy_gradient_loss,
            approx_kl: train.approx_kl,
            clip_fraction: train.clip_fraction,
            learning_rate: train.learning_rate,
            std: train.std,
            grad_norm: train.grad_norm,
            actors_alive: l.roster.len(),
            fragments_rejected: l.rejected.total(),
            fragments_stale: l.fragments_stale,
            sequence_gaps: l.sequence_gaps,
            actors_stalled: l.actors_stalled,
            policy_lag_mean,
            ipc_latency_us_max,
            wait_s,
            rollout_s,
            assemble_s,
            update_s,
            io_s: t_io.elapsed().as_secs_f64(),
        };
        let json = serde_json::to_string(&line).expect("metrics are plain numbers");
        writeln!(l.metrics, "{json}").map_err(io_err(&metrics_path))?;
        l.tb.metrics(&serde_json::to_value(&line).expect("metrics are plain numbers"));
        l.times.io_s += t_io.elapsed().as_secs_f64();
        bar.set_position(l.env_steps);
        bar.set_message(format!(
            "update {update}, EV {:.2}",
            train.explained_variance
        ));
        // Under a live progress line the line says it all; without one, log every update.
        if l.opts.progress.is_none() {
            tracing::info!(
                update,
                env_steps = l.env_steps,
                actors = l.roster.len(),
                ev = format!("{:.3}", train.explained_variance),
                update_s = format!("{update_s:.2}"),
                "update done"
            );
        } else {
            tracing::debug!(update, env_steps = l.env_steps, "update done");
        }
    }
    bar.finish_and_clear();
    if let Some(w) = l.ckpt_writer.take() {
        // Every checkpoint on disk (fsynced) before the run reports success; the final one
        // must be there (it is the run's result), earlier failures were warnings.
        let done = w.finish();
        for e in &done.earlier_failures {
            l.checkpoint_failed(e);
        }
        match done.last {
            Ok(()) => {}
            Err(e) => {
                l.checkpoints_failed += 1;
                let _ = l.publish_control(run_state::SHUTDOWN);
                tracing::error!(
                    failed = l.checkpoints_failed,
                    "the final checkpoint was not written; resume from the previous one \
                     with --resume once the directory is writable"
                );
                return Err(e.into());
            }
        }
    }
    l.metrics.sync_all().map_err(io_err(&metrics_path))?;
    l.tb.finish();
    l.publish_control(run_state::SHUTDOWN)?;
    // Give actors a moment to read the order and leave before the services go away.
    let t0 = Instant::now();
    while !l.roster.is_empty() && t0.elapsed() < Duration::from_secs(3) {
        wait_events(&l.ports.wake, Duration::from_millis(200))?;
        l.drain_members()?;
        // Fragments made after the last update are read and counted too, so every delivered
        // fragment is in the ledger.
        l.drain_late_fragments()?;
        l.check_liveness()?;
    }
    l.drain_late_fragments()?;
    let fragments_unused: u64 = l
        .roster
        .values()
        .map(|m| m.pending.len() as u64)
        .sum::<u64>()
        + l.orphans.len() as u64;
    let summary = LearnerSummary {
        interrupted,
        updates: l.ppo.policy_version(),
        env_steps: l.env_steps,
        wall_s: l.start.elapsed().as_secs_f64(),
        fragments_accepted: l.fragments_accepted,
        fragments_rejected: l.fragments_rejected,
        fragments_trained: l.fragments_trained,
        fragments_dropped: l.fragments_dropped,
        fragments_unused,
        fragments_after_end: l.fragments_after_end,
        checkpoints_failed: l.checkpoints_failed,
        updates_lost_at_resume: updates_lost,
        messages_rejected: l.rejected.total(),
        rejected_by_reason: l
            .rejected
            .nonzero()
            .map(|(k, v)| (k.to_owned(), v))
            .collect(),
        sequence_gaps: l.sequence_gaps,
        actors_stalled: l.actors_stalled,
        fragments_stale: l.fragments_stale,
        final_checkpoint: latest_ckpt.display().to_string(),
        breakdown: Some(
            l.times
                .summary(started.elapsed().as_secs_f64(), l.ppo.policy_version()),
        ),
        peak_rss_kib: quadgain_protocol::message::peak_rss_kib(),
    };
    if let Some(b) = &summary.breakdown {
        eprint!("{}", b.table());
    }
    let summary_path = RunDir::new(&l.opts.run_dir).summary();
    let json = serde_json::to_string_pretty(&summary).expect("the summary is plain data");
    quadgain_protocol::checkpoint::write_atomically(&summary_path, json.as_bytes())?;
    tracing::info!(
        updates = summary.updates,
        env_steps = summary.env_steps,
        wall_s = format!("{:.1}", summary.wall_s),
        rejected = summary.messages_rejected,
        peak_rss_mib = format!("{:.1}", summary.peak_rss_kib as f64 / 1024.0),
        "training {}",
        if interrupted { "interrupted" } else { "done" }
    );
    for (name, n) in l.rejected.nonzero() {
        tracing::info!(reason = name, count = n, "rejected messages");
    }
    tracing::info!(
        accepted = summary.fragments_accepted,
        rejected = summary.fragments_rejected,
        trained = summary.fragments_trained,
        dropped = summary.fragments_dropped,
        unused = summary.fragments_unused,
        after_end = summary.fragments_after_end,
        "fragment ledger"
    );
    // The run is over: drop this process's ports and node, then remove what iceoryx2 leaves
    // behind (its node counter in /dev/shm, the empty root directories) and the session token
    // — unless an actor is still there; the last actor out does it then.
    let domain = l.domain.clone();
    let (updates, env_steps) = (l.ppo.policy_version(), l.env_steps);
    drop(l);
    // An interrupted run keeps its token and the actors' sampler positions for --resume.
    domain.remove_if_unused(!interrupted);
    if interrupted {
        return Err(LearnerError::Interrupted { updates, env_steps });
    }
    Ok(summary)
}
