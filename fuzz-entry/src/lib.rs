//! Entry points of the fuzz targets in `fuzz/`, shared with the corpus replay test so CI runs
//! every committed fuzz input through exactly the code the fuzzer ran.
//!
//! Each entry takes arbitrary bytes and drives one parser of untrusted input the way the
//! receiving process does: the learner's fragment and membership validation (and the assembly
//! of an accepted fragment into a rollout buffer), the actor's weight and control validation,
//! checkpoint loading and run-config loading. An entry returns the receiver's verdict; it panics
//! only when the code under test panics or when an accepted input was changed on the way in
//! (an oracle `assert!`), which is what the fuzzer reports as a crash.
//!
//! All calls of `quadgain_protocol::message::validate_*` in the fuzzing code are in this file.

pub mod seeds;
pub mod wire;

use std::fmt;
use std::path::Path;
use std::sync::OnceLock;

use quadgain_learner::assemble::{FragmentRef, assemble};
use quadgain_learner::rollout_buffer::RolloutBuffer;
use quadgain_learner::run_config::{RunConfig, RunConfigError};
use quadgain_learner::stats::EpisodeStats;
use quadgain_protocol::checkpoint::{Checkpoint, CheckpointError};
use quadgain_protocol::layout::{LAYOUT_ID, N_PARAMS};
use quadgain_protocol::message::{
    FragmentExpectation, FragmentHeader, RejectReason, StepRecord, run_key, validate_control,
    validate_fragment, validate_member, validate_weights,
};
use quadgain_protocol::mlp::{ForwardScratch, deterministic_action, value};
use quadgain_protocol::{ACT_DIM, OBS_DIM};

use wire::Reader;

/// Run id of the receiver in every message entry (its key is what a valid message carries).
pub const FUZZ_RUN_ID: &str = "fuzz-run";
/// Origin named in checkpoint errors.
pub const CHECKPOINT_ORIGIN: &str = "fuzz.ckpt";
/// Origin named in config errors.
pub const CONFIG_ORIGIN: &str = "fuzz.toml";
/// Discount and GAE λ used when an accepted fragment is assembled (the paper's values).
const GAMMA: f64 = 0.99;
const GAE_LAMBDA: f64 = 0.95;

/// The [`run_key`] of [`FUZZ_RUN_ID`].
pub fn fuzz_key() -> u64 {
    run_key(FUZZ_RUN_ID)
}

/// The run contract's fingerprint the fuzzed receiver expects: the paper run's.
pub fn fuzz_contract() -> u64 {
    quadgain_protocol::contract::RunContract::default().fingerprint()
}

/// The session token the fuzzed receiver expects (any non-zero value; the learner's is random).
pub const FUZZ_SESSION: u64 = 0x5eed_0ff0_22c0_ffee;

/// Steps per environment the fragment entry expects, from the first input byte: `1..=8`
/// (the learner takes it from `ppo.n_steps`; small values keep inputs small).
pub fn expected_n_steps(selector: u8) -> u32 {
    1 + u32::from(selector % 8)
}

/// A fixed, valid parameter vector (the learner's initialisation with seed 0) for the value
/// net that assembling a fragment runs.
fn learner_params() -> &'static [f32] {
    static P: OnceLock<Vec<f32>> = OnceLock::new();
    P.get_or_init(|| {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        quadgain_learner::init::init_params(&mut rng, 0.0)
    })
}

/// The fuzz targets, named as their directories under `fuzz/corpus/` and `fuzz/fuzz_targets/`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// [`fragment`].
    Fragment,
    /// [`weights`].
    Weights,
    /// [`control_member`].
    ControlMember,
    /// [`checkpoint`].
    Checkpoint,
    /// [`run_config`].
    RunConfig,
}

impl Target {
    /// Every target.
    pub const ALL: [Target; 5] = [
        Target::Fragment,
        Target::Weights,
        Target::ControlMember,
        Target::Checkpoint,
        Target::RunConfig,
    ];

    /// Directory and binary name.
    pub fn name(self) -> &'static str {
        match self {
            Target::Fragment => "fragment",
            Target::Weights => "weights",
            Target::ControlMember => "control_member",
            Target::Checkpoint => "checkpoint",
            Target::RunConfig => "run_config",
        }
    }

    /// Runs the target's entry on `data`: `Ok` with what was accepted, or the named rejection.
    pub fn run(self, data: &[u8]) -> Result<&'static str, Rejection> {
        match self {
            Target::Fragment => fragment(data)
                .map(|()| "fragment accepted")
                .map_err(Rejection::Message),
            Target::Weights => weights(data)
                .map(|()| "weights accepted")
                .map_err(Rejection::Message),
            Target::ControlMember => control_member(data).map_err(Rejection::Message),
            Target::Checkpoint => checkpoint(data)
                .map(|()| "checkpoint loaded")
                .map_err(Rejection::Checkpoint),
            Target::RunConfig => run_config(data)
                .map(|_| "config loaded")
                .map_err(Rejection::Config),
        }
    }
}

/// Why an entry refused its input; each kind names the problem.
#[derive(Debug)]
pub enum Rejection {
    /// A message rejected with a counted reason.
    Message(RejectReason),
    /// A checkpoint that does not load.
    Checkpoint(CheckpointError),
    /// A config that does not load.
    Config(ConfigRejection),
}

impl fmt::Display for Rejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Rejection::Message(r) => write!(f, "rejected: {}", r.name()),
            Rejection::Checkpoint(e) => write!(f, "{e}"),
            Rejection::Config(e) => write!(f, "{e}"),
        }
    }
}

/// The learner's handling of one received fragment.
///
/// Input: byte 0 selects the run's `n_steps` ([`expected_n_steps`]), then the
/// [`FragmentHeader`] bytes (zero-padded if short), then the `[StepRecord]` payload (whole
/// records). The header and payload go through `validate_fragment` as in
/// `learner/src/service.rs` (the roster, sequence and policy-version checks there need the
/// learner's state and compare plain integers; they are covered by its own tests). An accepted
/// fragment is assembled into a rollout buffer with GAE, as an update does; the buffer must
/// hold the records exactly as sent, and its values, advantages and returns must be finite.
pub fn fragment(data: &[u8]) -> Result<(), RejectReason> {
    let (selector, rest) = data.split_first().map_or((0, &[][..]), |(s, r)| (*s, r));
    let mut r = Reader::new(rest);
    let header = wire::fragment_header(&mut r);
    let records = wire::step_records(r.rest());
    accept_fragment(&header, &records, expected_n_steps(selector))
}

/// [`fragment`] on typed values: validation, then assembly of an accepted fragment.
pub fn accept_fragment(
    header: &FragmentHeader,
    records: &[StepRecord],
    n_steps: u32,
) -> Result<(), RejectReason> {
    let expect = FragmentExpectation {
        run_key: fuzz_key(),
        session: FUZZ_SESSION,
        n_steps,
        contract: fuzz_contract(),
    };
    validate_fragment(header, records, &expect)?;
    let n_envs = header.n_envs as usize;
    let n_steps = n_steps as usize;
    let mut buffer = RolloutBuffer::new(n_envs, n_steps);
    let mut scratch = ForwardScratch::new();
    let mut stats = EpisodeStats::new();
    let frag = FragmentRef {
        n_envs,
        records,
        bootstrap: &header.bootstrap_obs,
        lagged: false,
    };
    let counts = assemble(
        &mut buffer,
        [frag],
        learner_params(),
        &mut scratch,
        &mut stats,
        None,
    );
    buffer.compute_returns_and_advantages(GAMMA, GAE_LAMBDA);
    assert!(
        [&buffer.values, &buffer.advantages, &buffer.returns]
            .iter()
            .all(|v| v.iter().all(|x| x.is_finite())),
        "an accepted fragment gives finite values, advantages and returns"
    );
    let mut dones = 0;
    for e in 0..n_envs {
        for t in 0..n_steps {
            let rec = &records[e * n_steps + t];
            let i = buffer.index(e, t);
            assert_eq!(&buffer.obs[i * OBS_DIM..(i + 1) * OBS_DIM], &rec.obs[..]);
            assert_eq!(
                &buffer.actions[i * ACT_DIM..(i + 1) * ACT_DIM],
                &rec.action[..]
            );
            assert_eq!(buffer.log_probs[i].to_bits(), rec.log_prob.to_bits());
            assert_eq!(buffer.rewards[i].to_bits(), rec.reward.to_bits());
            assert_eq!(buffer.dones[i], rec.done == 1);
            dones += u32::from(rec.done == 1);
        }
    }
    assert_eq!(
        counts.successes + counts.deviations + counts.timeouts,
        dones,
        "every finished episode is counted once"
    );
    Ok(())
}

/// The actor's handling of one received weight broadcast.
///
/// Input: the [`WeightsHeader`] bytes (zero-padded if short), then the `[f32]` payload (whole
/// values), checked by `validate_weights` against this build's layout as in
/// `actor/src/service.rs`. Accepted weights are copied into the actor's parameter vector and
/// drive one policy and value forward pass.
pub fn weights(data: &[u8]) -> Result<(), RejectReason> {
    let mut r = Reader::new(data);
    let header = wire::weights_header(&mut r);
    let params = wire::f32s(r.rest());
    validate_weights(
        &header,
        &params,
        fuzz_key(),
        FUZZ_SESSION,
        LAYOUT_ID,
        N_PARAMS,
    )?;
    let mut actor_params = vec![0.0f32; N_PARAMS];
    actor_params.copy_from_slice(&params);
    let mut scratch = ForwardScratch::new();
    let mut action = [0.0f32; ACT_DIM];
    deterministic_action(&actor_params, &[0.1; OBS_DIM], &mut scratch, &mut action);
    let _ = value(&actor_params, &[0.1; OBS_DIM], &mut scratch);
    assert_eq!(actor_params, params, "accepted weights are taken unchanged");
    Ok(())
}

/// The actor's check of a control message (byte 0 even) or the learner's check of a membership
/// message (byte 0 odd); the rest of the input is the message (zero-padded if short).
pub fn control_member(data: &[u8]) -> Result<&'static str, RejectReason> {
    let (selector, rest) = data.split_first().map_or((0, &[][..]), |(s, r)| (*s, r));
    let mut r = Reader::new(rest);
    if selector % 2 == 0 {
        let msg = wire::control_msg(&mut r);
        validate_control(&msg, fuzz_key(), FUZZ_SESSION)?;
        Ok("control accepted")
    } else {
        let msg = wire::member_msg(&mut r);
        validate_member(&msg, fuzz_key(), FUZZ_SESSION)?;
        Ok("membership accepted")
    }
}

/// Checkpoint loading: `Checkpoint::from_bytes` on the input, as `Checkpoint::load` does after
/// reading a file. A loaded checkpoint must save and load again to an equal value.
pub fn checkpoint(data: &[u8]) -> Result<(), CheckpointError> {
    let origin = Path::new(CHECKPOINT_ORIGIN);
    let ckpt = Checkpoint::from_bytes(data, origin)?;
    let bytes = ckpt
        .to_bytes(origin)
        .expect("a checkpoint that loaded is valid, so it encodes");
    let again = Checkpoint::from_bytes(&bytes, origin).expect("a saved checkpoint loads");
    assert_eq!(again, ckpt, "a loaded checkpoint round-trips");
    Ok(())
}

/// Why a config input did not load.
#[derive(Debug)]
pub enum ConfigRejection {
    /// The bytes are not UTF-8 (`RunConfig::load` reports this as a read error).
    NotUtf8(std::str::Utf8Error),
    /// `RunConfig::from_toml` refused it.
    Invalid(RunConfigError),
}

impl fmt::Display for ConfigRejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigRejection::NotUtf8(e) => write!(f, "config {CONFIG_ORIGIN}: not UTF-8: {e}"),
            ConfigRejection::Invalid(e) => write!(f, "{e}"),
        }
    }
}

/// Config loading: `RunConfig::from_toml` on the input text. A loaded config must survive
/// the round trip through `to_toml` (as written into the run directory) unchanged.
pub fn run_config(data: &[u8]) -> Result<RunConfig, ConfigRejection> {
    let text = std::str::from_utf8(data).map_err(ConfigRejection::NotUtf8)?;
    let cfg = RunConfig::from_toml(text, CONFIG_ORIGIN).map_err(ConfigRejection::Invalid)?;
    let again = RunConfig::from_toml(&cfg.to_toml(), CONFIG_ORIGIN)
        .expect("a loaded config's own TOML loads again");
    assert_eq!(again, cfg, "a loaded config round-trips through its TOML");
    Ok(cfg)
}
