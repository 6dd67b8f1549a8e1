//! Valid messages, checkpoints and configs, and the seed corpus made from them: for each target
//! a few valid inputs and near-valid ones (one defect each), written to `fuzz/corpus/<target>/`
//! as `seed-*` files. The replay test checks the committed seeds equal these.

use quadgain_learner::run_config::{Mode, RunConfig};
use quadgain_protocol::checkpoint::{AdamState, Checkpoint, CheckpointHeader, RngState};
use quadgain_protocol::contract::RunContract;
use quadgain_protocol::layout::{LAYOUT_ID, N_PARAMS};
use quadgain_protocol::message::{
    ControlMsg, FragmentHeader, LEARNER_SENDER, MAGIC_CONTROL, MAGIC_FRAGMENT, MAGIC_MEMBER,
    MAGIC_WEIGHTS, MAX_ACTOR_ID, MemberMsg, MsgHeader, StepRecord, WeightsHeader, member_kind,
    mode, run_state, weights_crc32,
};
use quadgain_protocol::outcome::Outcome;

use crate::{CHECKPOINT_ORIGIN, FUZZ_SESSION, Target, fuzz_contract, fuzz_key, wire};

/// A header as a sender would fill it (fixed send time, so seeds are reproducible).
pub fn msg_header(magic: u32, sender: u32, policy_version: u64, seq: u64) -> MsgHeader {
    MsgHeader {
        magic,
        protocol_version: quadgain_protocol::message::PROTOCOL_VERSION,
        run_key: fuzz_key(),
        session: FUZZ_SESSION,
        sender,
        incarnation: 0x5eed_0001,
        policy_version,
        seq,
        sent_at_ns: 1_000_000_007,
    }
}

/// A valid fragment of actor `sender` with `n_envs × n_steps` records: varied finite values,
/// one finished episode of each outcome where there is room.
pub fn valid_fragment(sender: u32, n_envs: u32, n_steps: u32) -> (FragmentHeader, Vec<StepRecord>) {
    let mut h = FragmentHeader {
        msg: msg_header(MAGIC_FRAGMENT, sender, 3, 7),
        n_envs,
        n_steps,
        actor_env_steps: 4096,
        collect_ns: 12_345,
        weights_latency_ns: 678,
        contract: fuzz_contract(),
        ..FragmentHeader::default()
    };
    for (e, o) in h.bootstrap_obs.iter_mut().take(n_envs as usize).enumerate() {
        *o = core::array::from_fn(|k| 0.1 * (e as f32 + 1.0) - 0.05 * k as f32);
    }
    let n = (n_envs * n_steps) as usize;
    let outcomes = [
        Outcome::Success.code(),
        Outcome::Deviation.code(),
        Outcome::Timeout.code(),
    ];
    let recs = (0..n)
        .map(|i| {
            let x = i as f32;
            let done = i % 5 == 4;
            StepRecord {
                obs: core::array::from_fn(|k| (x * 0.37 + k as f32).sin()),
                action: core::array::from_fn(|k| (x * 0.11 - k as f32).cos() * 1.5),
                log_prob: -3.0 - 0.01 * x,
                reward: 1.0 - 0.1 * x,
                episode_return: if done { 12.5 + x } else { 0.0 },
                episode_len: if done { 5 } else { 0 },
                done: u8::from(done),
                outcome: if done {
                    outcomes[(i / 5) % 3]
                } else {
                    Outcome::None.code()
                },
                reserved: [0; 6],
            }
        })
        .collect();
    (h, recs)
}

/// A fragment's input bytes for [`crate::fragment`] (`n_steps` must be in `1..=8`).
pub fn fragment_bytes(h: &FragmentHeader, recs: &[StepRecord], n_steps: u32) -> Vec<u8> {
    let mut out = vec![(n_steps - 1) as u8];
    wire::put_fragment_header(h, &mut out);
    for r in recs {
        wire::put_step_record(r, &mut out);
    }
    out
}

/// A valid parameter vector of this build's layout (smooth, small values).
pub fn valid_params() -> Vec<f32> {
    (0..N_PARAMS)
        .map(|i| 0.05 * (i as f32 * 0.013).sin())
        .collect()
}

/// A valid weight broadcast of `params` at `policy_version`.
pub fn valid_weights(params: &[f32], policy_version: u64) -> WeightsHeader {
    WeightsHeader {
        msg: msg_header(
            MAGIC_WEIGHTS,
            LEARNER_SENDER,
            policy_version,
            policy_version,
        ),
        layout_id: LAYOUT_ID,
        n_params: params.len() as u32,
        crc32: weights_crc32(params),
    }
}

/// A weight broadcast's input bytes for [`crate::weights`].
pub fn weights_bytes(h: &WeightsHeader, params: &[f32]) -> Vec<u8> {
    let mut out = Vec::new();
    wire::put_weights_header(h, &mut out);
    wire::put_f32_payload(params, &mut out);
    out
}

/// A valid control message.
pub fn valid_control(state: u32, collection: u32) -> ControlMsg {
    ControlMsg {
        msg: msg_header(MAGIC_CONTROL, LEARNER_SENDER, 2, 5),
        state,
        mode: collection,
        seed: 42,
        n_steps: 2048,
        n_params: N_PARAMS as u32,
        layout_id: LAYOUT_ID,
        total_steps: 245_760,
        roster: quadgain_protocol::message::Roster::of([
            (0, 0x5eed_0001),
            (1, 0x5eed_0001),
            (2, 0x5eed_0001),
        ]),
        contract: RunContract::default().to_wire(),
    }
}

/// A control message's input bytes for [`crate::control_member`].
pub fn control_bytes(m: &ControlMsg) -> Vec<u8> {
    let mut out = vec![0];
    wire::put_control_msg(m, &mut out);
    out
}

/// A valid membership message.
pub fn valid_member(sender: u32, kind: u32, n_envs: u32) -> MemberMsg {
    MemberMsg {
        msg: msg_header(MAGIC_MEMBER, sender, 0, 0),
        kind,
        n_envs,
        pid: 4242,
        reserved: 0,
    }
}

/// A membership message's input bytes for [`crate::control_member`].
pub fn member_bytes(m: &MemberMsg) -> Vec<u8> {
    let mut out = vec![1];
    wire::put_member_msg(m, &mut out);
    out
}

/// A valid checkpoint of this build's layout.
pub fn valid_checkpoint() -> Checkpoint {
    let params = valid_params();
    Checkpoint {
        header: CheckpointHeader {
            run_config: "{\"seed\":0}".to_owned(),
            policy_version: 4,
            env_steps: 24_576,
            update_index: 4,
        },
        adam: AdamState {
            m: params.iter().map(|p| p * 0.1).collect(),
            v: params.iter().map(|p| p * p).collect(),
            step: 40,
        },
        params,
        rng: RngState {
            seed: core::array::from_fn(|i| i as u8),
            stream: 3,
            word_pos: 1 << 70,
        },
        resume: Default::default(),
    }
}

/// A checkpoint's file bytes.
pub fn checkpoint_bytes(c: &Checkpoint) -> Vec<u8> {
    c.to_bytes(std::path::Path::new(CHECKPOINT_ORIGIN))
        .expect("valid_checkpoint is valid")
}

/// The seed inputs of `target`: `(file name, bytes)`, valid ones first.
pub fn seeds(target: Target) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = Vec::new();
    let mut add = |name: &str, bytes: Vec<u8>| v.push((format!("seed-{name}"), bytes));
    match target {
        Target::Fragment => {
            for (id, e, s) in [(0, 1, 4), (5, 2, 8), (63, 3, 1)] {
                let (h, r) = valid_fragment(id, e, s);
                add(&format!("valid-{e}x{s}"), fragment_bytes(&h, &r, s));
            }
            let (h, r) = valid_fragment(1, 2, 4);
            let mut b = h;
            b.msg.magic = MAGIC_WEIGHTS;
            add("bad-magic", fragment_bytes(&b, &r, 4));
            let mut b = h;
            b.msg.run_key ^= 1;
            add("foreign-run", fragment_bytes(&b, &r, 4));
            let mut b = h;
            b.contract ^= 1;
            add("env-mismatch", fragment_bytes(&b, &r, 4));
            let mut b = h;
            b.msg.sender = MAX_ACTOR_ID;
            add("sender-out-of-range", fragment_bytes(&b, &r, 4));
            add("truncated-payload", fragment_bytes(&h, &r[..7], 4));
            add("wrong-n-steps", fragment_bytes(&h, &r, 2));
            let mut rr = r.clone();
            rr[3].obs[2] = f32::NAN;
            add("nan-obs", fragment_bytes(&h, &rr, 4));
            let mut b = h;
            b.bootstrap_obs[1][0] = f32::INFINITY;
            add("inf-bootstrap", fragment_bytes(&b, &r, 4));
            // Finite but huge: accepted before MAX_FRAGMENT_ABS, it made the GAE sums NaN.
            let mut rr = r.clone();
            rr[2].reward = 3e38;
            add("huge-reward", fragment_bytes(&h, &rr, 4));
            let mut rr = r;
            rr[0].done = 1;
            add("done-without-outcome", fragment_bytes(&h, &rr, 4));
        }
        Target::Weights => {
            let p = valid_params();
            let h = valid_weights(&p, 9);
            add("valid", weights_bytes(&h, &p));
            let mut bad = p.clone();
            bad[100] = 0.5;
            add("bad-checksum", weights_bytes(&h, &bad));
            let mut bad = p.clone();
            bad[7] = f32::NAN;
            add("nan-weight", weights_bytes(&valid_weights(&bad, 9), &bad));
            add("truncated", weights_bytes(&h, &p[..N_PARAMS - 1]));
            let mut b = h;
            b.layout_id ^= 1;
            add("wrong-layout", weights_bytes(&b, &p));
            let mut b = h;
            b.msg.sender = 0;
            add("not-from-learner", weights_bytes(&b, &p));
            add("header-only", weights_bytes(&h, &[]));
        }
        Target::ControlMember => {
            add(
                "control-running",
                control_bytes(&valid_control(run_state::RUNNING, mode::SYNC)),
            );
            add(
                "control-shutdown-async",
                control_bytes(&valid_control(run_state::SHUTDOWN, mode::ASYNC)),
            );
            let mut c = valid_control(run_state::RUNNING, mode::SYNC);
            c.n_steps = 0;
            add("control-zero-steps", control_bytes(&c));
            let mut c = valid_control(run_state::RUNNING, mode::SYNC);
            c.state = 9;
            add("control-bad-state", control_bytes(&c));
            let mut c = valid_control(run_state::RUNNING, mode::SYNC);
            c.msg.protocol_version = quadgain_protocol::message::PROTOCOL_VERSION + 1;
            add("control-bad-version", control_bytes(&c));
            add(
                "member-join",
                member_bytes(&valid_member(3, member_kind::JOIN, 4)),
            );
            add(
                "member-leave",
                member_bytes(&valid_member(MAX_ACTOR_ID - 1, member_kind::LEAVE, 32)),
            );
            add(
                "member-bad-id",
                member_bytes(&valid_member(MAX_ACTOR_ID, member_kind::JOIN, 1)),
            );
            add(
                "member-zero-envs",
                member_bytes(&valid_member(0, member_kind::JOIN, 0)),
            );
        }
        Target::Checkpoint => {
            let c = valid_checkpoint();
            let good = checkpoint_bytes(&c);
            add("valid", good.clone());
            add("preamble-only", good[..32].to_vec());
            add("short", good[..20].to_vec());
            let mut b = good.clone();
            b[0] ^= 0x20;
            add("bad-magic", b[..64].to_vec());
            // A payload of short vectors with a correct checksum: decodes, then fails the
            // shape check (small, unlike a full valid file).
            let mut small = c.clone();
            small.params.truncate(3);
            small.adam.m.truncate(3);
            small.adam.v.truncate(3);
            add("short-vectors", raw_checkpoint(&small));
            let mut nan = small;
            nan.params[1] = f32::NAN;
            add("nan-short-vectors", raw_checkpoint(&nan));
        }
        Target::RunConfig => {
            add("paper", include_bytes!("../../deploy/paper.toml").to_vec());
            add("default", RunConfig::default().to_toml().into_bytes());
            let mut c = RunConfig::default();
            c.run.mode = Mode::Async;
            c.run.actors = 16;
            c.run.envs_per_actor = 4;
            c.ppo.n_envs = 64;
            c.ppo.n_steps = 256;
            add("async", c.to_toml().into_bytes());
            add("empty", Vec::new());
            add("envs-zero", b"[run]\nenvs_per_actor = 0\n".to_vec());
            add("unknown-key", b"[ppo]\nlearnin_rate = 0.1\n".to_vec());
            add("wrong-type", b"[ppo]\nn_steps = \"many\"\n".to_vec());
            add("nan-gamma", b"[ppo]\ngamma = nan\n".to_vec());
            add("bad-mode", b"[run]\nmode = \"fast\"\n".to_vec());
            add("not-toml", b"[run\nactors = 3".to_vec());
        }
    }
    v
}

/// Checkpoint bytes with a correct preamble and checksum for any payload value, valid or not
/// (`Checkpoint::to_bytes` refuses invalid ones).
pub fn raw_checkpoint(c: &Checkpoint) -> Vec<u8> {
    use quadgain_protocol::checkpoint::{FORMAT_VERSION, MAGIC};
    let payload = bincode_payload(c);
    let mut out = Vec::new();
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&LAYOUT_ID.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&crc32(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    out
}

fn bincode_payload(c: &Checkpoint) -> Vec<u8> {
    // The checkpoint payload encoding (protocol/src/checkpoint.rs: bincode 2, standard config).
    bincode::serde::encode_to_vec(c, bincode::config::standard())
        .expect("a checkpoint of plain values encodes")
}

fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}
