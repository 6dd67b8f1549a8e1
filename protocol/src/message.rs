//! Zero-copy message layouts exchanged over iceoryx2, and their validation on receipt.
//!
//! Every message starts with the same [`MsgHeader`]; payloads are `#[repr(C)]` plain data so an
//! actor writes straight into a loaned shared-memory sample and the learner reads it in place.
//! Nothing here trusts the bytes it is handed: [`validate_fragment`], [`validate_weights`] and
//! [`validate_control`] turn every malformed, foreign or inconsistent message into a
//! [`RejectReason`] (counted by the receiver), never a panic.
//!
//! Every header carries the run's **session token**, a random non-zero `u64` the learner makes at
//! start and stores owner-only in the run's root (`transport::read_session_token`): a message
//! with the right run key but another token (a leftover actor of an earlier incarnation, a
//! process that guessed the run id) is rejected as [`RejectReason::BadSession`].

use iceoryx2::prelude::ZeroCopySend;

use crate::contract::ContractWire;
use crate::hash::Fnv1a;
use crate::outcome::Outcome;

/// Protocol version carried by every message; a receiver rejects any other.
pub const PROTOCOL_VERSION: u32 = 5;
/// Largest number of environments one actor may step (bounds the fragment header).
pub const MAX_ENVS_PER_ACTOR: usize = 32;
/// Largest number of steps per environment in one fragment.
pub const MAX_STEPS_PER_FRAGMENT: usize = 8192;
/// Largest magnitude of any number in a fragment (observations, actions, log-probabilities,
/// rewards, returns). SPEC rewards are at most 10⁴ in size; a larger finite value is as
/// corrupt as a NaN, and would overflow the f32 GAE sums into NaN advantages.
pub const MAX_FRAGMENT_ABS: f32 = 1e6;

/// Magic of a trajectory fragment (`QGFR`).
pub const MAGIC_FRAGMENT: u32 = u32::from_le_bytes(*b"QGFR");
/// Magic of a weight broadcast (`QGWT`).
pub const MAGIC_WEIGHTS: u32 = u32::from_le_bytes(*b"QGWT");
/// Magic of a control message (`QGCT`).
pub const MAGIC_CONTROL: u32 = u32::from_le_bytes(*b"QGCT");
/// Magic of an actor's state message (`QGST`).
pub const MAGIC_STATE: u32 = u32::from_le_bytes(*b"QGST");
/// Largest encoded actor state (an actor of [`MAX_ENVS_PER_ACTOR`] environments is ~50 kB).
pub const MAX_STATE_BYTES: usize = 1 << 20;
/// Magic of a membership message (`QGMB`).
pub const MAGIC_MEMBER: u32 = u32::from_le_bytes(*b"QGMB");

/// Sender id used by the learner in message headers.
pub const LEARNER_SENDER: u32 = u32::MAX;

/// 64-bit key of a run id string (FNV-1a), carried in every header.
pub fn run_key(run_id: &str) -> u64 {
    let mut h = Fnv1a::new();
    h.write(run_id.as_bytes());
    h.finish()
}

/// Common header of every message.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("quadgain::MsgHeader")]
#[repr(C)]
pub struct MsgHeader {
    /// One of the `MAGIC_*` constants; tells the kind of message.
    pub magic: u32,
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// [`run_key`] of the sender's run id.
    pub run_key: u64,
    /// Session token of the run's current learner incarnation (never 0 in a valid message).
    pub session: u64,
    /// Actor id of the sender, or [`LEARNER_SENDER`].
    pub sender: u32,
    /// The sending process's incarnation: a random nonzero number an actor draws when it
    /// starts ([`new_incarnation`]), so a restarted actor under the same id — on any host — is
    /// told from its predecessor without comparing clocks or pids; 0 from the learner.
    pub incarnation: u32,
    /// Policy version the message was made with (fragments) or carries (weights).
    pub policy_version: u64,
    /// Per-sender sequence number, starting at 0 and rising by one per message of a kind.
    pub seq: u64,
    /// Sender's `CLOCK_MONOTONIC` time at send, ns (for latency figures).
    pub sent_at_ns: u64,
}

impl MsgHeader {
    /// A header for a message of kind `magic` in run `run_key`, session `session`.
    pub fn new(
        magic: u32,
        run_key: u64,
        session: u64,
        sender: u32,
        policy_version: u64,
        seq: u64,
    ) -> Self {
        Self {
            magic,
            protocol_version: PROTOCOL_VERSION,
            run_key,
            session,
            sender,
            incarnation: 0,
            policy_version,
            seq,
            sent_at_ns: monotonic_ns(),
        }
    }
}

/// A fresh actor incarnation (see [`MsgHeader::incarnation`]): from the OS generator, never 0
/// (two processes of one actor id draw the same one with probability 2^-32). Should the
/// generator fail, the pid and the clock make it (distinct for processes of one host).
pub fn new_incarnation() -> u32 {
    let v = getrandom::u32().unwrap_or_else(|_| {
        let t = monotonic_ns();
        std::process::id() ^ (t as u32) ^ ((t >> 32) as u32)
    });
    if v == 0 { 1 } else { v }
}

/// Peak resident set size of this process in KiB (getrusage; 0 if unavailable), for the
/// memory figures every quadgain process reports when it ends.
pub fn peak_rss_kib() -> u64 {
    // SAFETY: getrusage fills a struct we own; RUSAGE_SELF is always valid.
    let mut ru: libc::rusage = unsafe { core::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) } != 0 {
        return 0;
    }
    // Linux reports ru_maxrss in KiB.
    ru.ru_maxrss.max(0) as u64
}

/// `CLOCK_MONOTONIC` in nanoseconds: comparable across processes of one host.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec and CLOCK_MONOTONIC exists on every Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return 0;
    }
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

/// One environment step as an actor records it (72 bytes).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("quadgain::StepRecord")]
#[repr(C)]
pub struct StepRecord {
    /// Observation the action was chosen from.
    pub obs: [f32; 6],
    /// The sampled action, unclipped (the environment saw it clipped to [-1, 1]).
    pub action: [f32; 6],
    /// Log-probability of `action` under the behaviour policy.
    pub log_prob: f32,
    /// Reward of the step.
    pub reward: f32,
    /// Return of the episode that ended on this step (0 unless `done`).
    pub episode_return: f32,
    /// Length in steps of the episode that ended on this step (0 unless `done`).
    pub episode_len: u32,
    /// 1 when the episode ended on this step (a termination), else 0.
    pub done: u8,
    /// One of the [`crate::outcome`] codes; not `NONE` exactly when `done`.
    pub outcome: u8,
    /// Reserved, zero.
    pub reserved: [u8; 6],
}

/// User header of a trajectory fragment: one actor's rollout of `n_envs × n_steps` steps.
///
/// The payload is a `[StepRecord]` slice, environment-major: record `e * n_steps + t` is step
/// `t` of environment `e`.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("quadgain::FragmentHeader")]
#[repr(C)]
pub struct FragmentHeader {
    /// Common header (magic [`MAGIC_FRAGMENT`]).
    pub msg: MsgHeader,
    /// Environments in this fragment, 1..=[`MAX_ENVS_PER_ACTOR`].
    pub n_envs: u32,
    /// Steps per environment, 1..=[`MAX_STEPS_PER_FRAGMENT`].
    pub n_steps: u32,
    /// Environment steps this actor had taken before this fragment, all envs together.
    pub actor_env_steps: u64,
    /// Time the actor spent collecting this fragment (env steps, inference, sampling), ns.
    pub collect_ns: u64,
    /// Latency of the weights this fragment was made with: learner send → actor pickup, ns.
    pub weights_latency_ns: u64,
    /// [`crate::contract::RunContract::fingerprint`] of the contract the actor flew (from the
    /// learner's control message); another than the run's is rejected as
    /// [`RejectReason::EnvMismatch`].
    pub contract: u64,
    /// Observation after the last step of each environment, for the GAE bootstrap.
    pub bootstrap_obs: [[f32; 6]; MAX_ENVS_PER_ACTOR],
}

impl Default for FragmentHeader {
    fn default() -> Self {
        Self {
            msg: MsgHeader::default(),
            contract: 0,
            n_envs: 0,
            n_steps: 0,
            actor_env_steps: 0,
            collect_ns: 0,
            weights_latency_ns: 0,
            bootstrap_obs: [[0.0; 6]; MAX_ENVS_PER_ACTOR],
        }
    }
}

/// User header of an actor's state: the bytes of its whole rollout state (environments
/// mid-episode, noise and wind processes, samplers; the actor's own encoding, opaque to the
/// learner) as it stood right after it collected the fragment it precedes. Sent just before
/// that fragment, with the fragment's `policy_version` and `seq`; the learner keeps it with its
/// checkpoint so a resumed run continues each actor exactly.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("quadgain::StateHeader")]
#[repr(C)]
pub struct StateHeader {
    /// Common header (magic [`MAGIC_STATE`]); `policy_version` and `seq` are the following
    /// fragment's.
    pub msg: MsgHeader,
    /// Environments of the actor.
    pub n_envs: u32,
    /// The actor's state encoding version.
    pub format: u32,
    /// Length of the payload, bytes (at most [`MAX_STATE_BYTES`]).
    pub len: u64,
    /// CRC32 (IEEE) of the payload.
    pub crc32: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// Check a received actor state: magic, version, run, session, sender, length and checksum.
pub fn validate_state(
    header: &StateHeader,
    bytes: &[u8],
    run_key: u64,
    session: u64,
) -> Result<(), RejectReason> {
    check_common(&header.msg, MAGIC_STATE, run_key, session)?;
    if header.msg.sender == LEARNER_SENDER || header.msg.sender >= MAX_ACTOR_ID {
        return Err(RejectReason::BadField);
    }
    let n_envs = header.n_envs as usize;
    if header.len != bytes.len() as u64
        || bytes.is_empty()
        || bytes.len() > MAX_STATE_BYTES
        || n_envs == 0
        || n_envs > MAX_ENVS_PER_ACTOR
    {
        return Err(RejectReason::BadShape);
    }
    if crc32fast::hash(bytes) != header.crc32 {
        return Err(RejectReason::BadChecksum);
    }
    Ok(())
}

/// User header of a weight broadcast; the payload is the flat `[f32]` parameter vector.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("quadgain::WeightsHeader")]
#[repr(C)]
pub struct WeightsHeader {
    /// Common header (magic [`MAGIC_WEIGHTS`]); `policy_version` is the version carried.
    pub msg: MsgHeader,
    /// Parameter layout id the vector follows.
    pub layout_id: u64,
    /// Number of parameters in the payload.
    pub n_params: u32,
    /// CRC32 of the payload bytes.
    pub crc32: u32,
}

/// Run state announced on the control service.
pub mod run_state {
    /// Training goes on.
    pub const RUNNING: u32 = 1;
    /// Training is over: actors exit 0.
    pub const SHUTDOWN: u32 = 2;
}

/// Collection modes.
pub mod mode {
    /// Every sample of an update comes from the newest policy.
    pub const SYNC: u32 = 0;
    /// Actors keep collecting during the update; samples at most one version old.
    pub const ASYNC: u32 = 1;
}

/// Control message (learner → every actor, latest value kept for late joiners): what an actor
/// needs to join a run with only `--run-id`, and the shutdown order.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("quadgain::ControlMsg")]
#[repr(C)]
pub struct ControlMsg {
    /// Common header (magic [`MAGIC_CONTROL`]).
    pub msg: MsgHeader,
    /// One of [`run_state`].
    pub state: u32,
    /// One of [`mode`].
    pub mode: u32,
    /// Run seed; actors seed their samplers from (seed, actor id, env id).
    pub seed: u64,
    /// Steps per environment in one fragment.
    pub n_steps: u32,
    /// Parameter count of the weights.
    pub n_params: u32,
    /// Parameter layout id of the weights.
    pub layout_id: u64,
    /// Total environment steps of the run.
    pub total_steps: u64,
    /// The members the learner currently trains with (ids below [`MAX_ACTOR_ID`]). An actor
    /// that is not in it has been dropped (e.g. it stalled) and joins again.
    pub roster: Roster,
    /// The run's contract: what every actor flies and records with.
    pub contract: ContractWire,
}

/// Actor ids are `0..MAX_ACTOR_ID` across every host of a run (they index
/// [`ControlMsg::roster`]); one host runs at most [`crate::transport::MAX_ACTORS`] of them.
pub const MAX_ACTOR_ID: u32 = 1024;

/// The members a learner trains with: for each actor id `0..MAX_ACTOR_ID`, the
/// [`MsgHeader::incarnation`] of the process it took in, or 0 (not a member). An actor is a
/// member when its own incarnation is listed under its id: then the learner has processed this
/// process's `JOIN`, whatever the clocks of the two hosts say.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("quadgain::Roster")]
#[repr(C)]
pub struct Roster {
    /// Incarnation per actor id; 0: no member.
    pub incarnations: [u32; MAX_ACTOR_ID as usize],
}

impl Default for Roster {
    fn default() -> Self {
        Roster {
            incarnations: [0; MAX_ACTOR_ID as usize],
        }
    }
}

impl Roster {
    /// The roster of `(id, incarnation)` members; ids at or above [`MAX_ACTOR_ID`] and
    /// incarnation 0 are left out.
    pub fn of(members: impl IntoIterator<Item = (u32, u32)>) -> Roster {
        let mut r = Roster::default();
        for (id, incarnation) in members {
            r.insert(id, incarnation);
        }
        r
    }

    /// Make `incarnation` the member under `id` (no effect at or above [`MAX_ACTOR_ID`]; 0
    /// removes the member).
    pub fn insert(&mut self, id: u32, incarnation: u32) {
        if id < MAX_ACTOR_ID {
            self.incarnations[id as usize] = incarnation;
        }
    }

    /// The incarnation of the member under `id`, if any.
    pub fn incarnation_of(&self, id: u32) -> Option<u32> {
        (id < MAX_ACTOR_ID)
            .then(|| self.incarnations[id as usize])
            .filter(|&i| i != 0)
    }

    /// Whether some process is the member under `id`.
    pub fn contains(&self, id: u32) -> bool {
        self.incarnation_of(id).is_some()
    }

    /// How many members.
    pub fn len(&self) -> usize {
        self.incarnations.iter().filter(|&&i| i != 0).count()
    }

    /// Whether there is no member.
    pub fn is_empty(&self) -> bool {
        self.incarnations.iter().all(|&i| i == 0)
    }
}

/// Membership kinds.
pub mod member_kind {
    /// An actor has attached its subscribers and wants weights.
    pub const JOIN: u32 = 1;
    /// An actor is leaving cleanly.
    pub const LEAVE: u32 = 2;
}

/// Membership message (actor → learner).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("quadgain::MemberMsg")]
#[repr(C)]
pub struct MemberMsg {
    /// Common header (magic [`MAGIC_MEMBER`]).
    pub msg: MsgHeader,
    /// One of [`member_kind`].
    pub kind: u32,
    /// Environments this actor steps.
    pub n_envs: u32,
    /// OS process id of the actor.
    pub pid: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// Why a received message was rejected; each reason is counted separately.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, thiserror::Error)]
pub enum RejectReason {
    /// The magic is not the one of this service.
    #[error("wrong magic")]
    BadMagic,
    /// Another protocol version.
    #[error("wrong protocol version")]
    BadVersion,
    /// A message of another run.
    #[error("foreign run")]
    ForeignRun,
    /// The right run id but another session token: a leftover process of an earlier
    /// incarnation of the run, or one that guessed the run id.
    #[error("wrong session token")]
    BadSession,
    /// Sizes in the header disagree with the payload or the run's settings.
    #[error("wrong shape")]
    BadShape,
    /// NaN or infinity in the payload or header, or a fragment number beyond
    /// [`MAX_FRAGMENT_ABS`].
    #[error("non-finite or out-of-range number")]
    NonFinite,
    /// A flag or code outside its allowed values.
    #[error("invalid field")]
    BadField,
    /// Sequence number not above the last one seen from that sender (replay or duplicate).
    #[error("stale or duplicate sequence number")]
    StaleSequence,
    /// Made with a policy older than the learner accepts.
    #[error("stale policy version")]
    StalePolicy,
    /// Sender is not a known member of the run.
    #[error("unknown sender")]
    UnknownSender,
    /// Weights whose checksum does not match.
    #[error("checksum mismatch")]
    BadChecksum,
    /// A fragment made under another run contract (another plant, task, reward, γ, action
    /// repeat or reward scale than the run's): its samples come from another MDP.
    #[error("made under another run contract (environment or actor-side PPO settings)")]
    EnvMismatch,
}

impl RejectReason {
    /// Every reason, in counter order.
    pub const ALL: [RejectReason; 12] = [
        RejectReason::BadMagic,
        RejectReason::BadVersion,
        RejectReason::ForeignRun,
        RejectReason::BadSession,
        RejectReason::BadShape,
        RejectReason::NonFinite,
        RejectReason::BadField,
        RejectReason::StaleSequence,
        RejectReason::StalePolicy,
        RejectReason::UnknownSender,
        RejectReason::BadChecksum,
        RejectReason::EnvMismatch,
    ];

    /// Index into a counter array.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Short snake_case name for logs and metrics.
    pub fn name(self) -> &'static str {
        match self {
            RejectReason::BadMagic => "bad_magic",
            RejectReason::BadVersion => "bad_version",
            RejectReason::ForeignRun => "foreign_run",
            RejectReason::BadSession => "bad_session",
            RejectReason::BadShape => "bad_shape",
            RejectReason::NonFinite => "non_finite",
            RejectReason::BadField => "bad_field",
            RejectReason::StaleSequence => "stale_sequence",
            RejectReason::StalePolicy => "stale_policy",
            RejectReason::UnknownSender => "unknown_sender",
            RejectReason::BadChecksum => "bad_checksum",
            RejectReason::EnvMismatch => "env_mismatch",
        }
    }
}

/// Counts of rejected messages per [`RejectReason`]; the first of each kind is to be logged.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RejectCounters {
    counts: [u64; RejectReason::ALL.len()],
}

impl RejectCounters {
    /// Count one rejection; returns true when it is the first of its kind (log it then).
    pub fn record(&mut self, reason: RejectReason) -> bool {
        let c = &mut self.counts[reason.index()];
        *c += 1;
        *c == 1
    }

    /// Rejections of one kind.
    pub fn get(&self, reason: RejectReason) -> u64 {
        self.counts[reason.index()]
    }

    /// All rejections.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// `(name, count)` of every reason seen at least once.
    pub fn nonzero(&self) -> impl Iterator<Item = (&'static str, u64)> + '_ {
        RejectReason::ALL
            .iter()
            .filter(|r| self.counts[r.index()] > 0)
            .map(|r| (r.name(), self.counts[r.index()]))
    }
}

fn check_common(h: &MsgHeader, magic: u32, run_key: u64, session: u64) -> Result<(), RejectReason> {
    if h.magic != magic {
        return Err(RejectReason::BadMagic);
    }
    if h.protocol_version != PROTOCOL_VERSION {
        return Err(RejectReason::BadVersion);
    }
    if h.run_key != run_key {
        return Err(RejectReason::ForeignRun);
    }
    // Token 0 is never made, so a zeroed header cannot match an unset receiver either.
    if h.session != session || session == 0 {
        return Err(RejectReason::BadSession);
    }
    Ok(())
}

fn all_finite(xs: &[f32]) -> bool {
    xs.iter().all(|x| x.is_finite())
}

/// Finite and at most [`MAX_FRAGMENT_ABS`] in magnitude (false for NaN).
fn all_in_range(xs: &[f32]) -> bool {
    xs.iter().all(|x| x.abs() <= MAX_FRAGMENT_ABS)
}

/// Whether a record's `done` flag and `outcome` code agree: not done with no outcome, or done
/// with one that ends an episode.
fn flags_consistent(done: u8, outcome: u8) -> bool {
    Outcome::from_code(outcome).is_some_and(|o| o.ends_episode() == (done == 1)) & (done <= 1)
}

/// The bits of [`MAX_FRAGMENT_ABS`]: an `f32`'s magnitude bits (sign cleared) are at most these
/// exactly when `|x| ≤ MAX_FRAGMENT_ABS` (IEEE 754 orders magnitudes as their bits; ±∞ and
/// every NaN lie above).
const MAX_ABS_BITS: u32 = MAX_FRAGMENT_ABS.to_bits();

/// Whether every record passes the checks of [`validate_fragment`]'s record loop, computed in
/// one pass without early exits, so it vectorises: the first 15 words of a record are its 15
/// `f32`s (`obs`, `action`, `log_prob`, `reward`, `episode_return`), checked on their bits.
/// The fast path for the fragments that are fine; the loop names the reason of those that are
/// not. 2048 records: 0.44 of the loop's time (`cargo bench --workspace --bench validate`).
fn records_pass(records: &[StepRecord]) -> bool {
    const { assert!(core::mem::size_of::<StepRecord>() == 72) };
    const { assert!(MAX_ABS_BITS < 0x7fff_ffff) };
    /// Four records' words (72, a whole number of 8-lane vectors): the magnitude mask on the
    /// 15 `f32` words of each record, 0 on its other 3.
    const MASK: [u32; 72] = {
        let mut m = [0u32; 72];
        let mut i = 0;
        while i < 72 {
            if i % 18 < 15 {
                m[i] = 0x7fff_ffff;
            }
            i += 1;
        }
        m
    };
    // Masked, a word is a non-negative i32 (a compare every SIMD level has); one flag per
    // word position, so the four records' words are checked independently, in lanes.
    let out_of_range = |w: u32, mask: u32| u32::from((w & mask) as i32 > MAX_ABS_BITS as i32);
    // Word 16 of a record holds `done` (its low byte) and `outcome` (the next).
    let flags_wrong = |w: u32| u32::from(!flags_consistent(w as u8, (w >> 8) as u8));
    let words: &[u32] = bytemuck::cast_slice(records);
    let chunks = words.chunks_exact(72);
    let rest = chunks.remainder();
    let mut bad = [0u32; 72];
    let mut any_bad = 0;
    for c in chunks {
        for ((b, &w), &m) in bad.iter_mut().zip(c).zip(&MASK) {
            *b |= out_of_range(w, m);
        }
        for k in [16, 34, 52, 70] {
            any_bad |= flags_wrong(c[k]);
        }
    }
    any_bad |= bad.iter().fold(0, |a, &b| a | b);
    for (i, (&w, &m)) in rest.iter().zip(&MASK).enumerate() {
        any_bad |= out_of_range(w, m);
        if i % 18 == 16 {
            any_bad |= flags_wrong(w);
        }
    }
    any_bad == 0
}

/// What a fragment must look like to be accepted.
#[derive(Debug, Clone, Copy)]
pub struct FragmentExpectation {
    /// [`run_key`] of the receiver's run.
    pub run_key: u64,
    /// Session token of the run (see [`MsgHeader::session`]).
    pub session: u64,
    /// Steps per environment the run uses.
    pub n_steps: u32,
    /// The run contract's fingerprint ([`FragmentHeader::contract`]).
    pub contract: u64,
}

/// Check a received fragment's header and payload: magic, version, run, shape, finiteness and
/// flag consistency. Sequence and policy-version checks need the receiver's state and are done by
/// the caller.
pub fn validate_fragment(
    header: &FragmentHeader,
    records: &[StepRecord],
    expect: &FragmentExpectation,
) -> Result<(), RejectReason> {
    check_common(&header.msg, MAGIC_FRAGMENT, expect.run_key, expect.session)?;
    if header.contract != expect.contract {
        return Err(RejectReason::EnvMismatch);
    }
    let n_envs = header.n_envs as usize;
    if n_envs == 0
        || n_envs > MAX_ENVS_PER_ACTOR
        || header.n_steps != expect.n_steps
        || header.n_steps == 0
        || header.n_steps as usize > MAX_STEPS_PER_FRAGMENT
        || records.len() != n_envs * header.n_steps as usize
    {
        return Err(RejectReason::BadShape);
    }
    if header.msg.sender == LEARNER_SENDER || header.msg.sender >= MAX_ACTOR_ID {
        return Err(RejectReason::BadField);
    }
    for obs in &header.bootstrap_obs[..n_envs] {
        if !all_in_range(obs) {
            return Err(RejectReason::NonFinite);
        }
    }
    if records_pass(records) {
        return Ok(());
    }
    // The first record that fails says why.
    for r in records {
        if !all_in_range(&r.obs)
            || !all_in_range(&r.action)
            || !all_in_range(&[r.log_prob, r.reward, r.episode_return])
        {
            return Err(RejectReason::NonFinite);
        }
        if !flags_consistent(r.done, r.outcome) {
            return Err(RejectReason::BadField);
        }
    }
    Ok(())
}

/// CRC32 (IEEE) of a parameter vector's little-endian bytes, as in [`WeightsHeader::crc32`].
pub fn weights_crc32(params: &[f32]) -> u32 {
    // One pass over the bytes (per-value updates cost ~1 ms for 9677 values). The wire format
    // is little-endian, as every target this runs on.
    const { assert!(cfg!(target_endian = "little")) };
    crc32fast::hash(bytemuck::cast_slice(params))
}

/// Check a received weight broadcast against the run (key and session token) and the expected
/// layout.
pub fn validate_weights(
    header: &WeightsHeader,
    params: &[f32],
    run_key: u64,
    session: u64,
    layout_id: u64,
    n_params: usize,
) -> Result<(), RejectReason> {
    check_common(&header.msg, MAGIC_WEIGHTS, run_key, session)?;
    if header.msg.sender != LEARNER_SENDER {
        return Err(RejectReason::UnknownSender);
    }
    if header.layout_id != layout_id
        || header.n_params as usize != n_params
        || params.len() != n_params
    {
        return Err(RejectReason::BadShape);
    }
    if !all_finite(params) {
        return Err(RejectReason::NonFinite);
    }
    if weights_crc32(params) != header.crc32 {
        return Err(RejectReason::BadChecksum);
    }
    Ok(())
}

/// Check a received control message against the run (key and session token).
pub fn validate_control(msg: &ControlMsg, run_key: u64, session: u64) -> Result<(), RejectReason> {
    check_common(&msg.msg, MAGIC_CONTROL, run_key, session)?;
    if msg.msg.sender != LEARNER_SENDER {
        return Err(RejectReason::UnknownSender);
    }
    if !matches!(msg.state, run_state::RUNNING | run_state::SHUTDOWN)
        || !matches!(msg.mode, mode::SYNC | mode::ASYNC)
    {
        return Err(RejectReason::BadField);
    }
    if msg.n_steps == 0 || msg.n_steps as usize > MAX_STEPS_PER_FRAGMENT {
        return Err(RejectReason::BadShape);
    }
    if crate::contract::RunContract::from_wire(&msg.contract).is_err() {
        return Err(RejectReason::BadField);
    }
    Ok(())
}

/// Check a received membership message against the run (key and session token).
pub fn validate_member(msg: &MemberMsg, run_key: u64, session: u64) -> Result<(), RejectReason> {
    check_common(&msg.msg, MAGIC_MEMBER, run_key, session)?;
    if msg.msg.sender == LEARNER_SENDER || msg.msg.sender >= MAX_ACTOR_ID {
        return Err(RejectReason::BadField);
    }
    if !matches!(msg.kind, member_kind::JOIN | member_kind::LEAVE) {
        return Err(RejectReason::BadField);
    }
    if msg.n_envs == 0 || msg.n_envs as usize > MAX_ENVS_PER_ACTOR {
        return Err(RejectReason::BadShape);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contract::RunContract;

    const KEY: u64 = 0x1234;
    const TOKEN: u64 = 0xfeed_beef;

    fn fragment(n_envs: u32, n_steps: u32) -> (FragmentHeader, Vec<StepRecord>) {
        let mut h = FragmentHeader {
            msg: MsgHeader::new(MAGIC_FRAGMENT, KEY, TOKEN, 0, 3, 0),
            n_envs,
            n_steps,
            contract: RunContract::default().fingerprint(),
            ..FragmentHeader::default()
        };
        h.bootstrap_obs[0] = [0.5; 6];
        let mut recs = vec![StepRecord::default(); (n_envs * n_steps) as usize];
        recs[2].done = 1;
        recs[2].outcome = Outcome::Success.code();
        (h, recs)
    }

    #[test]
    fn a_roster_holds_every_id_below_the_limit_and_nothing_above() {
        let ids = [0, 63, 64, 700, MAX_ACTOR_ID - 1, MAX_ACTOR_ID, u32::MAX];
        let mut r = Roster::of(ids.iter().map(|&id| (id, id ^ 0x5a5a)).chain([(5, 0)]));
        assert_eq!(r.len(), 5);
        for id in [0, 63, 64, 700, MAX_ACTOR_ID - 1] {
            assert!(r.contains(id), "{id}");
            assert_eq!(r.incarnation_of(id), Some(id ^ 0x5a5a));
        }
        for id in [1, 5, 65, 699, MAX_ACTOR_ID, u32::MAX] {
            assert!(!r.contains(id), "{id}");
            assert_eq!(r.incarnation_of(id), None);
        }
        assert!(Roster::default().is_empty() && !r.is_empty());
        r.insert(63, 0);
        assert!(!r.contains(63) && r.len() == 4);
    }

    #[test]
    fn actor_states_are_checked_for_run_sender_shape_and_checksum() {
        let bytes = vec![7u8; 100];
        let good = StateHeader {
            msg: MsgHeader::new(MAGIC_STATE, KEY, TOKEN, 2, 5, 9),
            n_envs: 3,
            format: 1,
            len: 100,
            crc32: crc32fast::hash(&bytes),
            reserved: 0,
        };
        assert_eq!(validate_state(&good, &bytes, KEY, TOKEN), Ok(()));
        let bad = |f: &dyn Fn(&mut StateHeader), b: &[u8]| {
            let mut h = good;
            f(&mut h);
            validate_state(&h, b, KEY, TOKEN)
        };
        use RejectReason as R;
        assert_eq!(
            bad(&|h| h.msg.magic = MAGIC_FRAGMENT, &bytes),
            Err(R::BadMagic)
        );
        assert_eq!(bad(&|h| h.msg.session = 1, &bytes), Err(R::BadSession));
        assert_eq!(
            bad(&|h| h.msg.sender = LEARNER_SENDER, &bytes),
            Err(R::BadField)
        );
        assert_eq!(bad(&|h| h.len = 99, &bytes), Err(R::BadShape));
        assert_eq!(bad(&|h| h.n_envs = 0, &bytes), Err(R::BadShape));
        assert_eq!(bad(&|_| {}, &bytes[..99]), Err(R::BadShape));
        let mut flipped = bytes.clone();
        flipped[50] ^= 1;
        assert_eq!(bad(&|_| {}, &flipped), Err(R::BadChecksum));
    }

    fn expect() -> FragmentExpectation {
        FragmentExpectation {
            run_key: KEY,
            session: TOKEN,
            n_steps: 4,
            contract: RunContract::default().fingerprint(),
        }
    }

    #[test]
    fn an_incarnation_is_never_zero_and_differs_between_draws() {
        let a: Vec<u32> = (0..64).map(|_| new_incarnation()).collect();
        assert!(a.iter().all(|&i| i != 0));
        let distinct: std::collections::BTreeSet<u32> = a.iter().copied().collect();
        // 64 draws of 32 random bits: a repeat has probability < 1e-6.
        assert!(distinct.len() >= 63, "{a:?}");
    }

    #[test]
    fn sizes_are_stable() {
        // These sizes are part of the wire format: a change must bump PROTOCOL_VERSION.
        assert_eq!(core::mem::size_of::<StepRecord>(), 72);
        assert_eq!(core::mem::size_of::<MsgHeader>(), 56);
        assert_eq!(core::mem::size_of::<FragmentHeader>(), 56 + 40 + 32 * 24);
        assert_eq!(core::mem::size_of::<ContractWire>(), 8 + 15 * 8 + 16 + 16);
        assert_eq!(
            core::mem::size_of::<ControlMsg>(),
            56 + 40 + MAX_ACTOR_ID as usize * 4 + 160
        );
        assert_eq!(core::mem::size_of::<StateHeader>(), 56 + 24);
    }

    #[test]
    fn valid_fragment_passes() {
        let (h, r) = fragment(2, 4);
        assert_eq!(validate_fragment(&h, &r, &expect()), Ok(()));
    }

    #[test]
    fn each_defect_has_its_reason() {
        let (h, r) = fragment(2, 4);
        let e = expect();
        let mut b = h;
        b.contract ^= 1;
        assert_eq!(
            validate_fragment(&b, &r, &e),
            Err(RejectReason::EnvMismatch)
        );
        let mut b = h;
        b.msg.magic = MAGIC_WEIGHTS;
        assert_eq!(validate_fragment(&b, &r, &e), Err(RejectReason::BadMagic));
        let mut b = h;
        b.msg.protocol_version = 99;
        assert_eq!(validate_fragment(&b, &r, &e), Err(RejectReason::BadVersion));
        let mut b = h;
        b.msg.run_key = 7;
        assert_eq!(validate_fragment(&b, &r, &e), Err(RejectReason::ForeignRun));
        let mut b = h;
        b.msg.session = TOKEN ^ 1;
        assert_eq!(validate_fragment(&b, &r, &e), Err(RejectReason::BadSession));
        // A receiver without a token accepts nothing, not even a zeroed header.
        let mut b = h;
        b.msg.session = 0;
        let e0 = FragmentExpectation { session: 0, ..e };
        assert_eq!(
            validate_fragment(&b, &r, &e0),
            Err(RejectReason::BadSession)
        );
        let mut b = h;
        b.n_envs = 3;
        assert_eq!(validate_fragment(&b, &r, &e), Err(RejectReason::BadShape));
        let mut b = h;
        b.n_envs = 1000;
        assert_eq!(validate_fragment(&b, &r, &e), Err(RejectReason::BadShape));
        assert_eq!(
            validate_fragment(&h, &r[..7], &e),
            Err(RejectReason::BadShape)
        );
        let mut b = h;
        b.bootstrap_obs[1][3] = f32::NAN;
        assert_eq!(validate_fragment(&b, &r, &e), Err(RejectReason::NonFinite));
        let mut rr = r.clone();
        rr[5].reward = f32::INFINITY;
        assert_eq!(validate_fragment(&h, &rr, &e), Err(RejectReason::NonFinite));
        let mut rr = r.clone();
        rr[6].reward = 1.5e6;
        assert_eq!(validate_fragment(&h, &rr, &e), Err(RejectReason::NonFinite));
        let mut rr = r.clone();
        rr[6].reward = -MAX_FRAGMENT_ABS;
        rr[6].obs[1] = MAX_FRAGMENT_ABS;
        assert_eq!(validate_fragment(&h, &rr, &e), Ok(()));
        let mut b = h;
        b.bootstrap_obs[0][5] = f32::MAX;
        assert_eq!(validate_fragment(&b, &r, &e), Err(RejectReason::NonFinite));
        let mut rr = r.clone();
        rr[5].done = 2;
        assert_eq!(validate_fragment(&h, &rr, &e), Err(RejectReason::BadField));
        let mut rr = r.clone();
        rr[2].outcome = Outcome::None.code();
        assert_eq!(validate_fragment(&h, &rr, &e), Err(RejectReason::BadField));
        let mut rr = r;
        rr[1].outcome = Outcome::Timeout.code();
        assert_eq!(validate_fragment(&h, &rr, &e), Err(RejectReason::BadField));
    }

    #[test]
    fn the_branch_free_record_check_agrees_with_the_field_by_field_one_on_every_edge() {
        // The record loop's per-record predicate, as written before the fast path.
        let reference = |r: &StepRecord| {
            all_in_range(&r.obs)
                && all_in_range(&r.action)
                && all_in_range(&[r.log_prob, r.reward, r.episode_return])
                && match (r.done, Outcome::from_code(r.outcome)) {
                    (0, Some(o)) => !o.ends_episode(),
                    (1, Some(o)) => o.ends_episode(),
                    _ => false,
                }
        };
        let edges = [
            0.0,
            -0.0,
            f32::MIN_POSITIVE / 2.0,
            1.0,
            MAX_FRAGMENT_ABS,
            -MAX_FRAGMENT_ABS,
            f32::from_bits(MAX_ABS_BITS + 1),
            -f32::from_bits(MAX_ABS_BITS + 1),
            f32::MAX,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
            f32::from_bits(0x7fc0_0001),
        ];
        let (mut passed, mut failed) = (0, 0);
        for slot in 0..15 {
            for &x in &edges {
                for done in 0..3u8 {
                    for outcome in 0..6u8 {
                        let mut r = StepRecord {
                            done,
                            outcome,
                            ..StepRecord::default()
                        };
                        let words: &mut [f32; 18] = bytemuck::cast_mut(&mut r);
                        words[slot] = x;
                        let want = reference(&r);
                        assert_eq!(records_pass(&[r]), want, "slot {slot}, x {x:e}, {r:?}");
                        // One bad record among good ones fails the fragment, wherever it is:
                        // among the last records that fill no four-record block, and inside
                        // the first and the second block.
                        let good = StepRecord::default();
                        assert_eq!(records_pass(&[good, r, good]), want);
                        for at in [0, 5, 8] {
                            let mut nine = [good; 9];
                            nine[at] = r;
                            assert_eq!(records_pass(&nine), want, "record {at} of 9");
                        }
                        if want { passed += 1 } else { failed += 1 }
                    }
                }
            }
        }
        // 15 slots × 14 values × 18 flag pairs, of which 4 pairs are valid (not done with no
        // outcome; done with one of 3) and 6 values in range: 15 × 6 × 4 pass.
        assert_eq!((passed, failed), (360, 15 * 14 * 18 - 360));
        assert!(records_pass(&[]));
    }

    #[test]
    fn weights_checksum_and_shape() {
        let params: Vec<f32> = (0..10).map(|i| i as f32 * 0.5).collect();
        let h = WeightsHeader {
            msg: MsgHeader::new(MAGIC_WEIGHTS, KEY, TOKEN, LEARNER_SENDER, 1, 0),
            layout_id: 9,
            n_params: 10,
            crc32: weights_crc32(&params),
        };
        assert_eq!(validate_weights(&h, &params, KEY, TOKEN, 9, 10), Ok(()));
        let mut bad = params.clone();
        bad[3] = 7.0;
        assert_eq!(
            validate_weights(&h, &bad, KEY, TOKEN, 9, 10),
            Err(RejectReason::BadChecksum)
        );
        assert_eq!(
            validate_weights(&h, &params, KEY, TOKEN, 8, 10),
            Err(RejectReason::BadShape)
        );
        assert_eq!(
            validate_weights(&h, &params, KEY + 1, TOKEN, 9, 10),
            Err(RejectReason::ForeignRun)
        );
        assert_eq!(
            validate_weights(&h, &params, KEY, TOKEN + 1, 9, 10),
            Err(RejectReason::BadSession)
        );
    }

    #[test]
    fn crc32_matches_the_standard_check_value() {
        // CRC32/IEEE of "123456789" is 0xCBF43926; pack those bytes as two f32 words plus one.
        let bytes = *b"12345678";
        let words = [
            f32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]),
            f32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]),
        ];
        // Reference value of CRC32/IEEE("12345678") = 0x9AE0DAAF.
        assert_eq!(weights_crc32(&words), 0x9AE0_DAAF);
    }

    #[test]
    fn control_and_member_messages_check_the_session() {
        let c = ControlMsg {
            msg: MsgHeader::new(MAGIC_CONTROL, KEY, TOKEN, LEARNER_SENDER, 0, 0),
            state: run_state::RUNNING,
            mode: mode::SYNC,
            n_steps: 4,
            contract: RunContract::default().to_wire(),
            ..ControlMsg::default()
        };
        assert_eq!(validate_control(&c, KEY, TOKEN), Ok(()));
        let mut bad = c;
        bad.contract.fingerprint ^= 1;
        assert_eq!(
            validate_control(&bad, KEY, TOKEN),
            Err(RejectReason::BadField)
        );
        assert_eq!(
            validate_control(&c, KEY, TOKEN ^ 4),
            Err(RejectReason::BadSession)
        );
        let m = MemberMsg {
            msg: MsgHeader::new(MAGIC_MEMBER, KEY, TOKEN, 2, 0, 0),
            kind: member_kind::JOIN,
            n_envs: 1,
            pid: 7,
            reserved: 0,
        };
        assert_eq!(validate_member(&m, KEY, TOKEN), Ok(()));
        assert_eq!(
            validate_member(&m, KEY, TOKEN ^ 4),
            Err(RejectReason::BadSession)
        );
        assert_eq!(RejectReason::BadSession.name(), "bad_session");
    }

    #[test]
    fn run_keys_differ() {
        assert_ne!(run_key("a"), run_key("b"));
        assert_eq!(run_key(""), 0xcbf2_9ce4_8422_2325);
    }

    #[test]
    fn counters_report_first_of_each_kind() {
        let mut c = RejectCounters::default();
        assert!(c.record(RejectReason::ForeignRun));
        assert!(!c.record(RejectReason::ForeignRun));
        assert!(c.record(RejectReason::NonFinite));
        assert_eq!(c.total(), 3);
        assert_eq!(c.get(RejectReason::ForeignRun), 2);
        let v: Vec<_> = c.nonzero().collect();
        assert_eq!(v, vec![("foreign_run", 2), ("non_finite", 1)]);
    }
}
