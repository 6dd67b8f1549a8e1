//! The actor process: joins a run over iceoryx2, collects fragments with the newest weights it
//! has, writes them straight into loaned shared memory and wakes the learner.
//!
//! Every header carries the run's session token (read from the run's root with
//! [`read_session_token`]); weights or control with another token are rejected, and when the
//! token file shows the learner started a new session (a restart with `--resume`) the actor
//! exits with [`ActorError::SessionChanged`] (a supervisor restarts it into the new session).
//! After every delivered fragment the actor stores its sampler position owner-only in the run's
//! root ([`crate::sampler_store`]), so a restarted actor continues its noise stream exactly.

use core::time::Duration;
use std::time::Instant;

use quadgain_protocol::OBS_DIM;
use quadgain_protocol::layout::{LAYOUT_ID, N_PARAMS};
use quadgain_protocol::message::{
    ControlMsg, MAGIC_FRAGMENT, MAGIC_MEMBER, MAGIC_STATE, MAX_ACTOR_ID, MAX_ENVS_PER_ACTOR,
    MAX_STATE_BYTES, MemberMsg, MsgHeader, RejectCounters, RejectReason, member_kind, mode,
    monotonic_ns, run_state, validate_control, validate_weights,
};
use quadgain_protocol::transport::{
    ActorPorts, FragmentPublisher, LEARNER_NODE, OpenError, RunDomain, StatePublisher,
    TransportError, actor_id_of_node, actor_node_name, open_patiently, read_session_token,
    wait_events,
};

use crate::rollout::{Rollout, Shaping};
use crate::sampler_store::{SamplerStore, load_sampler};
use quadgain_mdp::env::EpisodeSetup;
use quadgain_mdp::params::QuadParams;
use quadgain_mdp::task::Task;
use quadgain_protocol::contract::{ContractDifference, ContractError, RunContract};
use quadgain_protocol::env_config::{EnvConfig, PlantPreset};

/// Settings of one actor process.
#[derive(Debug, Clone)]
pub struct ActorConfig {
    /// Run to join.
    pub run_id: String,
    /// Actor id; `None` takes the lowest id no alive actor of the run uses.
    pub actor_id: Option<u32>,
    /// Environments stepped by this actor, 1..=32 (default 1).
    pub n_envs: usize,
    /// How long to wait for the learner's services to appear (default 30 s).
    pub join_timeout: Duration,
    /// How long the learner may be gone before the actor gives up (default 5 s).
    pub learner_timeout: Duration,
    /// Settings this actor was started with that the run's contract must match (default:
    /// none). The actor always flies the contract the learner sends; a claim only makes a
    /// conflicting start fail loudly instead of training on the wrong data.
    pub claims: ContractClaims,
}

/// What an actor's own flags say about the run (`--plant`, `--env-config`): a check against
/// the contract the learner sends, never a source of settings.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ContractClaims {
    /// The plant preset alone (`--plant`).
    pub plant: Option<PlantPreset>,
    /// The whole `[env]` table (`--env-config FILE`).
    pub env: Option<EnvConfig>,
    /// `ppo.gamma`, where the file sets it.
    pub gamma: Option<f64>,
    /// `ppo.action_repeat`, where the file sets it.
    pub action_repeat: Option<u32>,
    /// `ppo.reward_scale`, where the file sets it.
    pub reward_scale: Option<f64>,
}

impl ContractClaims {
    /// The first claimed setting the run's contract has another value of, if any.
    pub fn check(&self, run: &RunContract) -> Result<(), ContractDifference> {
        let mut ours = *run;
        if let Some(env) = self.env {
            ours.env = env;
        }
        if let Some(plant) = self.plant {
            ours.env.plant = plant;
        }
        ours.gamma = self.gamma.unwrap_or(ours.gamma);
        ours.action_repeat = self.action_repeat.unwrap_or(ours.action_repeat);
        ours.reward_scale = self.reward_scale.unwrap_or(ours.reward_scale);
        ours.first_difference(run).map_or(Ok(()), Err)
    }
}

/// The run's contract as this actor flies it: taken from the first valid control message.
#[derive(Debug, Clone, Copy)]
struct Adopted {
    plant: QuadParams,
    setup: EpisodeSetup,
    gamma: f32,
    shaping: Shaping,
    fingerprint: u64,
}

impl Adopted {
    fn of(contract: &RunContract) -> Result<Adopted, ContractError> {
        Ok(Adopted {
            plant: QuadParams::from_env(&contract.env)?,
            setup: contract.env.setup()?,
            gamma: contract.gamma as f32,
            shaping: Shaping {
                action_repeat: contract.action_repeat,
                reward_scale: contract.reward_scale as f32,
            },
            fingerprint: contract.fingerprint(),
        })
    }
}

impl ActorConfig {
    /// Defaults for run `run_id`.
    pub fn new(run_id: &str) -> Self {
        Self {
            run_id: run_id.to_owned(),
            actor_id: None,
            n_envs: 1,
            join_timeout: Duration::from_secs(30),
            learner_timeout: Duration::from_secs(5),
            claims: ContractClaims::default(),
        }
    }
}

/// Why an actor stopped other than by the learner's shutdown order.
#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    /// iceoryx2 failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The run's services could not be opened: no learner, another build, another user's run.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// `n_envs` out of range.
    #[error("--envs {0} is out of range: allowed 1..={MAX_ENVS_PER_ACTOR}")]
    BadEnvCount(usize),
    /// No learner appeared in time.
    #[error(
        "no learner for run {run_id:?} appeared within {secs} s for this user (uid {uid}; runs \
         are private to the user who starts them, in {runtime}); start the learner first, as \
         this user"
    )]
    JoinTimeout {
        /// The run.
        run_id: String,
        /// Seconds waited.
        secs: u64,
        /// The effective user that looked.
        uid: u32,
        /// The runtime directory searched.
        runtime: String,
    },
    /// The learner died or vanished.
    #[error("the learner of run {run_id:?} is gone (not alive for {secs:.1} s); stopping")]
    LearnerGone {
        /// The run.
        run_id: String,
        /// Seconds since it was last seen.
        secs: f64,
    },
    /// The actor id is outside `0..MAX_ACTOR_ID`.
    #[error("--actor-id {0} is out of range: allowed 0..={max}", max = MAX_ACTOR_ID - 1)]
    BadActorId(u32),
    /// Another alive actor already uses this id.
    #[error("actor id {0} is already taken by an alive actor of this run")]
    IdTaken(u32),
    /// A loan or send on a port failed.
    #[error("iceoryx2: {0}")]
    Port(String),
    /// This actor's flags conflict with the run's contract.
    #[error(
        "this actor's flags conflict with the contract of run {run_id:?}: {difference}; start it \
         with --run-id alone to fly the run's settings"
    )]
    ContractConflict {
        /// The run.
        run_id: String,
        /// The first conflicting setting.
        difference: ContractDifference,
    },
    /// The learner's control message carries another contract than the one this actor adopted
    /// (a learner of another configuration took over the run id).
    #[error(
        "the contract of run {0:?} changed under this actor (another learner configuration?); \
         stopping"
    )]
    ContractChanged(String),
    /// The learner's contract names a plant this actor cannot build.
    #[error("the contract of run {run_id:?} cannot be flown: {source}")]
    BadContract {
        /// The run.
        run_id: String,
        /// Why.
        source: ContractError,
    },
    /// The learner restarted with a new session token: this process belongs to the old one.
    #[error(
        "the learner of run {0:?} started a new session (restarted?); this actor belonged to the previous one and stops"
    )]
    SessionChanged(String),
}

/// What an actor did before it stopped.
#[derive(Debug, Clone, Default)]
pub struct ActorSummary {
    /// Actor id used.
    pub actor_id: u32,
    /// Fragments published and delivered.
    pub fragments_sent: u64,
    /// Fragments no learner took (a full buffer or a vanished subscriber).
    pub fragments_undelivered: u64,
    /// Environment steps taken.
    pub env_steps: u64,
    /// Received messages rejected.
    pub rejected: RejectCounters,
}

fn choose_actor_id(domain: &RunDomain, wanted: Option<u32>) -> Result<u32, ActorError> {
    let used: Vec<u32> = domain
        .alive_nodes()?
        .iter()
        .filter_map(|n| actor_id_of_node(n))
        .collect();
    match wanted {
        Some(id) if id >= MAX_ACTOR_ID => Err(ActorError::BadActorId(id)),
        Some(id) if used.contains(&id) => Err(ActorError::IdTaken(id)),
        Some(id) => Ok(id),
        None => (0..MAX_ACTOR_ID)
            .find(|i| !used.contains(i))
            .ok_or(ActorError::BadActorId(MAX_ACTOR_ID)),
    }
}

fn open_with_retry(
    domain: &RunDomain,
    cfg: &ActorConfig,
    id: u32,
) -> Result<ActorPorts, ActorError> {
    let opened = open_patiently(cfg.join_timeout, &|| false, || {
        ActorPorts::open(domain, &actor_node_name(id))
    });
    match opened {
        Ok(Some(ports)) => Ok(ports),
        Ok(None) => unreachable!("the stop condition is constant false"),
        Err(OpenError::NoLearner { uid, runtime, .. }) => Err(ActorError::JoinTimeout {
            run_id: cfg.run_id.clone(),
            secs: cfg.join_timeout.as_secs(),
            uid,
            runtime,
        }),
        Err(e) => Err(e.into()),
    }
}

struct Actor {
    ports: ActorPorts,
    /// Made once the run's fragment size is known (from the first control message).
    publisher: Option<FragmentPublisher>,
    domain: RunDomain,
    /// The run's session token, stamped into every header.
    session: u64,
    id: u32,
    n_envs: usize,
    /// Settings the actor's flags claim, checked against the run's contract when it arrives.
    claims: ContractClaims,
    /// The run's contract, from the first valid control message.
    contract: Option<Adopted>,
    params: Vec<f32>,
    weights_version: Option<u64>,
    /// Learner send → pickup latency of the current weights, ns.
    weights_latency_ns: u64,
    control: Option<ControlMsg>,
    rollout: Option<Rollout>,
    /// Sends this actor's whole state before every fragment (made at the first).
    state_publisher: Option<StatePublisher>,
    /// The encoded state, reused from fragment to fragment.
    state_buf: Vec<u8>,
    /// Where the sampler position goes after every delivered fragment.
    sampler: SamplerStore,
    /// Fragments sent and not yet known to be consumed: +1 per send, −k when the weights
    /// advance by k versions (each update consumes one fragment of every member).
    outstanding: u32,
    /// Whether this actor has been in the roster since its last join.
    was_member: bool,
    /// This process's incarnation ([`MsgHeader::incarnation`]), on every message it sends: the
    /// roster lists it once the learner has taken in this process's `JOIN` (a roster still
    /// listing a crashed predecessor under this id lists another).
    incarnation: u32,
    fragment_seq: u64,
    member_seq: u64,
    summary: ActorSummary,
}

impl Actor {
    /// The header of a message of kind `magic` this process sends.
    fn header(&self, magic: u32, policy_version: u64, seq: u64) -> MsgHeader {
        MsgHeader {
            incarnation: self.incarnation,
            ..MsgHeader::new(
                magic,
                self.domain.key(),
                self.session,
                self.id,
                policy_version,
                seq,
            )
        }
    }

    /// Sends a membership message; returns whether it reached the learner's subscriber (a
    /// learner still making its ports has none yet, and iceoryx2 keeps no copy for it).
    fn send_member(&mut self, kind: u32) -> Result<bool, ActorError> {
        let msg = MemberMsg {
            msg: self.header(
                MAGIC_MEMBER,
                self.weights_version.unwrap_or(0),
                self.member_seq,
            ),
            kind,
            n_envs: self.n_envs as u32,
            pid: std::process::id(),
            reserved: 0,
        };
        self.member_seq += 1;
        let reached = self
            .ports
            .members
            .send_copy(msg)
            .map_err(|e| ActorError::Port(format!("send membership: {e:?}")))?;
        self.ports
            .wake_learner
            .notify()
            .map_err(|e| ActorError::Port(format!("notify learner: {e:?}")))?;
        Ok(reached > 0)
    }

    /// Take the run's contract from a valid control message: the first one is checked against
    /// this actor's claims and adopted; a later one must carry the same contract.
    fn adopt_contract(&mut self, msg: &ControlMsg) -> Result<(), ActorError> {
        let run_id = || self.domain.run_id().to_owned();
        if let Some(adopted) = &self.contract {
            if adopted.fingerprint != msg.contract.fingerprint {
                return Err(ActorError::ContractChanged(run_id()));
            }
            return Ok(());
        }
        let contract =
            RunContract::from_wire(&msg.contract).map_err(|source| ActorError::BadContract {
                run_id: run_id(),
                source,
            })?;
        self.claims
            .check(&contract)
            .map_err(|difference| ActorError::ContractConflict {
                run_id: run_id(),
                difference,
            })?;
        let adopted = Adopted::of(&contract).map_err(|source| ActorError::BadContract {
            run_id: run_id(),
            source,
        })?;
        tracing::info!(
            plant = contract.env.plant.name(),
            plant_params = adopted.plant.plant_name(),
            task = contract.env.task.name(),
            reward = contract.env.reward.name(),
            gamma = contract.gamma,
            action_repeat = contract.action_repeat,
            reward_scale = contract.reward_scale,
            fingerprint = format!("{:016x}", adopted.fingerprint),
            "flying the run's contract"
        );
        self.contract = Some(adopted);
        Ok(())
    }

    /// A message from the learner carried another session token: if the token file says the
    /// learner started a new session, this process belongs to the old one and stops.
    fn check_session(&self) -> Result<(), ActorError> {
        match read_session_token(&self.domain) {
            Ok(t) if t != self.session => {
                Err(ActorError::SessionChanged(self.domain.run_id().to_owned()))
            }
            _ => Ok(()),
        }
    }

    /// Take in every pending control and weight message; returns true on shutdown.
    fn drain_inbox(&mut self) -> Result<bool, ActorError> {
        let key = self.domain.key();
        let session = self.session;
        let mut bad_session = false;
        let mut shutdown = false;
        while let Some(sample) = self
            .ports
            .control
            .receive()
            .map_err(|e| ActorError::Port(format!("receive control: {e:?}")))?
        {
            let msg = *sample.payload();
            match validate_control(&msg, key, session) {
                Ok(()) => {
                    self.adopt_contract(&msg)?;
                    shutdown |= msg.state == run_state::SHUTDOWN;
                    self.control = Some(msg);
                }
                Err(r) => {
                    bad_session |= r == RejectReason::BadSession;
                    if self.summary.rejected.record(r) {
                        tracing::warn!(reason = r.name(), "rejected a control message");
                    }
                }
            }
        }
        while let Some(sample) = self
            .ports
            .weights
            .receive()
            .map_err(|e| ActorError::Port(format!("receive weights: {e:?}")))?
        {
            let h = *sample.user_header();
            match validate_weights(&h, sample.payload(), key, session, LAYOUT_ID, N_PARAMS) {
                Ok(()) if Some(h.msg.policy_version) > self.weights_version => {
                    self.params.copy_from_slice(sample.payload());
                    if let Some(old) = self.weights_version {
                        let advanced = h.msg.policy_version - old;
                        self.outstanding = self
                            .outstanding
                            .saturating_sub(u32::try_from(advanced).unwrap_or(u32::MAX));
                    }
                    // The first weights an actor takes may be history published long before
                    // it joined: that is no transport latency, so it is not reported.
                    self.weights_latency_ns = if self.weights_version.is_some() {
                        monotonic_ns().saturating_sub(h.msg.sent_at_ns)
                    } else {
                        0
                    };
                    self.weights_version = Some(h.msg.policy_version);

                    tracing::debug!(version = h.msg.policy_version, "took up new weights");
                }
                Ok(()) => {}
                Err(r) => {
                    bad_session |= r == RejectReason::BadSession;
                    if self.summary.rejected.record(r) {
                        tracing::warn!(reason = r.name(), "rejected a weights message");
                    }
                }
            }
        }
        if bad_session {
            self.check_session()?;
        }
        Ok(shutdown)
    }

    /// Whether the latest control message lists this process (its incarnation) under its id
    /// in the learner's roster — so the learner has taken in this process's `JOIN`, and a
    /// restarted actor does not collect with the history weights while the learner is still
    /// training the update its predecessor delivered for (a fragment that would then be stale).
    /// No clock is compared: the learner may run on another host.
    fn is_member(&self) -> bool {
        self.control
            .is_some_and(|c| c.roster.incarnation_of(self.id) == Some(self.incarnation))
    }

    /// Whether the flow control lets this actor make one more fragment now: in sync mode one
    /// fragment at a time (the next waits for the weights it trained), in async mode one more
    /// while the learner trains on the previous one — never a growing backlog. Only members
    /// produce.
    fn may_produce(&self) -> bool {
        let (Some(ctrl), Some(_)) = (&self.control, self.weights_version) else {
            return false;
        };
        if !self.is_member() {
            return false;
        }
        let allowed = if ctrl.mode == mode::ASYNC { 2 } else { 1 };
        self.outstanding < allowed
    }

    fn produce(&mut self) -> Result<(), ActorError> {
        let ctrl = self
            .control
            .expect("may_produce checked that control arrived");
        let version = self
            .weights_version
            .expect("may_produce checked that weights arrived");
        let n_steps = ctrl.n_steps as usize;
        let contract = self
            .contract
            .expect("a valid control message arrived, and with it the contract");
        let (n_envs, id) = (self.n_envs, self.id);
        let Adopted {
            plant,
            setup,
            gamma,
            shaping,
            fingerprint,
        } = contract;
        let domain = &self.domain;
        let session = self.session;
        let rollout = self.rollout.get_or_insert_with(|| {
            let mut r =
                Rollout::with_setup(n_envs, plant, Task::training(), setup, gamma, ctrl.seed, id);
            r.set_shaping(shaping);
            // A resumed run: continue exactly from the state the checkpoint holds.
            if resume_exactly(&mut r, domain, id, session, version, ctrl.mode) {
                return r;
            }
            // A process of this actor id ran before in this run (crashed and restarted):
            // continue its sampler streams rather than replaying them from the start.
            if let Some(pos) = load_sampler(domain, id, ctrl.seed, n_envs) {
                r.continue_from(&pos);
                tracing::info!(
                    env_steps = pos.env_steps,
                    "continuing this actor id's sampler stream at env step {}",
                    pos.env_steps
                );
            }
            r
        });
        let steps_before = rollout.env_steps();
        let publisher = match &self.publisher {
            Some(p) => p,
            None => self
                .publisher
                .insert(self.ports.fragment_publisher(n_envs * n_steps)?),
        };
        let mut sample = publisher
            .loan_slice(n_envs * n_steps)
            .map_err(|e| ActorError::Port(format!("loan fragment: {e:?}")))?;
        let mut bootstrap = [[0.0f32; OBS_DIM]; MAX_ENVS_PER_ACTOR];
        let t0 = monotonic_ns();
        rollout.collect(&self.params, n_steps, sample.payload_mut(), &mut bootstrap);
        let collect_ns = monotonic_ns().saturating_sub(t0);
        // The state after this fragment goes first: the learner has it whenever it has the
        // fragment, and keeps it with the checkpoint of the update that trains on it.
        send_state(
            &self.ports,
            &mut self.state_publisher,
            &mut self.state_buf,
            rollout,
            MsgHeader {
                incarnation: self.incarnation,
                ..MsgHeader::new(
                    MAGIC_STATE,
                    self.domain.key(),
                    self.session,
                    self.id,
                    version,
                    self.fragment_seq,
                )
            },
        )?;
        let h = sample.user_header_mut();
        h.n_envs = n_envs as u32;
        h.n_steps = n_steps as u32;
        h.actor_env_steps = steps_before;
        h.collect_ns = collect_ns;
        h.weights_latency_ns = self.weights_latency_ns;
        h.contract = fingerprint;
        h.bootstrap_obs = bootstrap;
        h.msg = MsgHeader {
            incarnation: self.incarnation,
            ..MsgHeader::new(
                MAGIC_FRAGMENT,
                self.domain.key(),
                self.session,
                self.id,
                version,
                self.fragment_seq,
            )
        };
        let reached = sample
            .send()
            .map_err(|e| ActorError::Port(format!("send fragment: {e:?}")))?;
        self.fragment_seq += 1;
        self.summary.env_steps = rollout.env_steps();
        if reached == 0 {
            // The learner's buffer refused it (or its subscriber is gone): not delivered, so the
            // flow-control credit is not spent and a fresh fragment is made after a pause. The
            // learner sees the skipped sequence number as a counted gap.
            self.summary.fragments_undelivered += 1;
            tracing::warn!(
                seq = self.fragment_seq - 1,
                "fragment reached no learner; collecting again"
            );
            std::thread::sleep(Duration::from_millis(200));
            return Ok(());
        }
        self.ports
            .wake_learner
            .notify()
            .map_err(|e| ActorError::Port(format!("notify learner: {e:?}")))?;
        self.outstanding += 1;
        self.summary.fragments_sent += 1;
        self.sampler.store(ctrl.seed, &rollout.sampler_position());
        Ok(())
    }
}

/// Continue `rollout` from the state the resumed learner of `session` left for actor `id`, if
/// there is one that fits: in sync mode only the state after the fragment of the version just
/// before `version` (the checkpoint's update boundary), in async mode the latest one it holds.
/// Returns whether it did; a state that does not fit is logged and left.
fn resume_exactly(
    rollout: &mut Rollout,
    domain: &RunDomain,
    id: u32,
    session: u64,
    version: u64,
    run_mode: u32,
) -> bool {
    let snapshot = match domain.read_resume_file(id, session) {
        Ok(Some(s)) => s,
        Ok(None) => return false,
        Err(e) => {
            tracing::warn!("not resuming this actor's state: {e}");
            return false;
        }
    };
    if run_mode != mode::ASYNC && snapshot.policy_version + 1 != version {
        tracing::info!(
            stored = snapshot.policy_version,
            version,
            "the stored state is not of this update boundary; starting from the sampler position"
        );
        return false;
    }
    match rollout.restore_state(&snapshot.bytes) {
        Ok(()) => {
            tracing::info!(
                env_steps = rollout.env_steps(),
                "continuing exactly from the checkpoint's state of this actor (env step {})",
                rollout.env_steps()
            );
            true
        }
        Err(e) => {
            tracing::warn!("not resuming this actor's state: {e}");
            false
        }
    }
}

/// Encode `rollout`'s state into `buf` and send it with header `msg` (the following
/// fragment's version and sequence number). The publisher is made at the first state; a
/// state the learner's buffer refuses is only logged (the fragment still goes; that update's
/// checkpoint then lacks this actor's state).
fn send_state(
    ports: &ActorPorts,
    publisher: &mut Option<StatePublisher>,
    buf: &mut Vec<u8>,
    rollout: &Rollout,
    msg: MsgHeader,
) -> Result<(), ActorError> {
    if let Err(e) = rollout.save_state(buf) {
        tracing::warn!("cannot encode this actor's state: {e}");
        return Ok(());
    }
    if buf.len() > MAX_STATE_BYTES {
        tracing::warn!(bytes = buf.len(), "this actor's state is too large to send");
        return Ok(());
    }
    let publisher = match publisher {
        Some(p) => p,
        // Twice the first size: the encoding varies a little with the tasks in flight.
        None => publisher.insert(ports.state_publisher(2 * buf.len())?),
    };
    let mut sample = publisher
        .loan_slice_uninit(buf.len())
        .map_err(|e| ActorError::Port(format!("loan state: {e:?}")))?;
    *sample.user_header_mut() = quadgain_protocol::message::StateHeader {
        msg,
        n_envs: rollout.n_envs() as u32,
        format: crate::rollout::ROLLOUT_STATE_FORMAT,
        len: buf.len() as u64,
        crc32: crc32fast::hash(buf),
        reserved: 0,
    };
    let sample = sample.write_from_slice(buf);
    let reached = sample
        .send()
        .map_err(|e| ActorError::Port(format!("send state: {e:?}")))?;
    if reached == 0 {
        tracing::warn!(seq = msg.seq, "this actor's state reached no learner");
    }
    Ok(())
}

/// How soon a JOIN that reached no learner subscriber is sent again: the learner makes its
/// subscriber a few milliseconds after the services an actor opens.
const JOIN_RETRY: Duration = Duration::from_millis(10);

/// Join run `cfg.run_id` and collect until the learner orders shutdown (Ok) or disappears (Err).
pub fn run_actor(cfg: &ActorConfig) -> Result<ActorSummary, ActorError> {
    if cfg.n_envs == 0 || cfg.n_envs > MAX_ENVS_PER_ACTOR {
        return Err(ActorError::BadEnvCount(cfg.n_envs));
    }
    let domain = RunDomain::new(&cfg.run_id)?;
    let id = choose_actor_id(&domain, cfg.actor_id)?;
    let ports = open_with_retry(&domain, cfg, id).inspect_err(|_| {
        // No node of this actor is left: what iceoryx2 left of its tries (the node counter,
        // empty directories) goes, unless another process of the run is there.
        domain.remove_if_unused(false);
    })?;
    // The learner writes the token before it creates its services, so it is there now.
    let session = read_session_token(&domain)?;
    let sampler = SamplerStore::new(&domain, id);
    let mut actor = Actor {
        ports,
        publisher: None,
        domain,
        session,
        id,
        n_envs: cfg.n_envs,
        claims: cfg.claims,
        contract: None,
        params: vec![0.0; N_PARAMS],
        weights_version: None,
        weights_latency_ns: 0,
        control: None,
        rollout: None,
        state_publisher: None,
        state_buf: Vec::new(),
        sampler,
        outstanding: 0,
        was_member: false,
        incarnation: quadgain_protocol::message::new_incarnation(),
        fragment_seq: 0,
        member_seq: 0,
        summary: ActorSummary {
            actor_id: id,
            ..ActorSummary::default()
        },
    };
    tracing::info!(
        actor_id = id,
        n_envs = cfg.n_envs,
        run_id = %cfg.run_id,
        incarnation = actor.incarnation,
        "joining"
    );
    // A JOIN that reached no subscriber (the learner was still making its ports) is sent
    // again after JOIN_RETRY instead of the usual second.
    let mut join_reached = actor.send_member(member_kind::JOIN)?;
    let mut last_join = Instant::now();
    let mut learner_seen = Instant::now();
    let mut last_check = Instant::now();
    loop {
        let shutdown = match actor.drain_inbox() {
            Ok(shutdown) => shutdown,
            Err(
                e @ (ActorError::ContractConflict { .. }
                | ActorError::ContractChanged(_)
                | ActorError::BadContract { .. }),
            ) => {
                // Leave cleanly, so the learner does not wait for a fragment that never comes.
                let _ = actor.send_member(member_kind::LEAVE);
                return Err(e);
            }
            Err(e) => return Err(e),
        };
        if shutdown {
            tracing::info!(
                fragments = actor.summary.fragments_sent,
                undelivered = actor.summary.fragments_undelivered,
                env_steps = actor.summary.env_steps,
                "shutdown ordered by the learner"
            );
            let _ = actor.send_member(member_kind::LEAVE);
            let Actor {
                ports,
                publisher,
                state_publisher,
                domain,
                summary,
                ..
            } = actor;
            // Every port goes before the check below: a publisher left alive keeps this
            // process's node listed, and then the last process out would not clean up.
            drop(publisher);
            drop(state_publisher);
            drop(ports);
            // The last process out removes what iceoryx2 leaves behind (the learner removes
            // the token and sampler positions when the run is complete, not when interrupted).
            domain.remove_if_unused(false);
            return Ok(summary);
        }
        if last_check.elapsed() >= Duration::from_millis(500) {
            last_check = Instant::now();
            if actor
                .domain
                .alive_nodes()?
                .iter()
                .any(|n| n == LEARNER_NODE)
            {
                learner_seen = Instant::now();
            } else if learner_seen.elapsed() >= cfg.learner_timeout {
                return Err(ActorError::LearnerGone {
                    run_id: cfg.run_id.clone(),
                    secs: learner_seen.elapsed().as_secs_f64(),
                });
            }
        }
        let rejoin_after = if join_reached {
            Duration::from_secs(1)
        } else {
            JOIN_RETRY
        };
        if !actor.is_member() && last_join.elapsed() >= rejoin_after {
            // Not (or no longer) in the learner's roster: the learner has not processed the
            // join yet, or it dropped this actor as stalled (e.g. after a SIGSTOP). Join again;
            // fragments made before are stale and the learner drops them.
            if actor.was_member {
                tracing::warn!("the learner dropped this actor (stalled?); joining again");
                actor.outstanding = 0;
                actor.was_member = false;
            }
            join_reached = actor.send_member(member_kind::JOIN)?;
            last_join = Instant::now();
        }
        actor.was_member |= actor.is_member();
        if actor.may_produce() {
            actor.produce()?;
        } else {
            let timeout = if actor.is_member() || join_reached {
                Duration::from_millis(500)
            } else {
                JOIN_RETRY
            };
            wait_events(&actor.ports.wake, timeout)?;
        }
    }
}
