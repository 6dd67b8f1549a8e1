//! Message structs ↔ the bytes a receiver finds in shared memory (little-endian, `repr(C)`).
//!
//! iceoryx2 hands a receiver its header and payload as typed references to bytes any other
//! process could have written, so every bit pattern must be handled. The fuzz targets build the
//! typed values from arbitrary bytes here, field by field (safe code, no layout assumptions
//! beyond the field order, which `protocol/src/message.rs` fixes with `repr(C)` and no padding).
//! A header shorter than its type is padded with zero bytes; a payload is read in whole
//! elements, as iceoryx2 delivers it. Struct literals and destructuring patterns make a field
//! added to a message type a compile error here.

use quadgain_protocol::contract::ContractWire;
use quadgain_protocol::message::{
    ControlMsg, FragmentHeader, MAX_ENVS_PER_ACTOR, MemberMsg, MsgHeader, StepRecord, WeightsHeader,
};

/// Reads little-endian fields from a byte slice; past its end every byte reads as zero.
pub struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    /// A reader at the start of `bytes`.
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, pos: 0 }
    }

    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut a = [0u8; N];
        for (i, b) in a.iter_mut().enumerate() {
            if let Some(&x) = self.bytes.get(self.pos + i) {
                *b = x;
            }
        }
        self.pos += N;
        a
    }

    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }

    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }

    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }

    fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.take())
    }

    fn f32s<const N: usize>(&mut self) -> [f32; N] {
        core::array::from_fn(|_| self.f32())
    }

    /// The bytes not read yet (empty past the end).
    pub fn rest(&self) -> &'a [u8] {
        self.bytes.get(self.pos..).unwrap_or(&[])
    }
}

/// Wire size of [`MsgHeader`].
pub const MSG_HEADER_LEN: usize = core::mem::size_of::<MsgHeader>();
/// Wire size of [`FragmentHeader`].
pub const FRAGMENT_HEADER_LEN: usize = core::mem::size_of::<FragmentHeader>();
/// Wire size of [`StepRecord`].
pub const STEP_RECORD_LEN: usize = core::mem::size_of::<StepRecord>();
/// Wire size of [`WeightsHeader`].
pub const WEIGHTS_HEADER_LEN: usize = core::mem::size_of::<WeightsHeader>();
/// Wire size of [`ControlMsg`].
pub const CONTROL_LEN: usize = core::mem::size_of::<ControlMsg>();
/// Wire size of [`MemberMsg`].
pub const MEMBER_LEN: usize = core::mem::size_of::<MemberMsg>();

/// Decodes a [`MsgHeader`].
pub fn msg_header(r: &mut Reader<'_>) -> MsgHeader {
    MsgHeader {
        magic: r.u32(),
        protocol_version: r.u32(),
        run_key: r.u64(),
        session: r.u64(),
        sender: r.u32(),
        incarnation: r.u32(),
        policy_version: r.u64(),
        seq: r.u64(),
        sent_at_ns: r.u64(),
    }
}

/// Encodes a [`MsgHeader`].
pub fn put_msg_header(h: &MsgHeader, out: &mut Vec<u8>) {
    let MsgHeader {
        magic,
        protocol_version,
        run_key,
        session,
        sender,
        incarnation,
        policy_version,
        seq,
        sent_at_ns,
    } = *h;
    out.extend_from_slice(&magic.to_le_bytes());
    out.extend_from_slice(&protocol_version.to_le_bytes());
    out.extend_from_slice(&run_key.to_le_bytes());
    out.extend_from_slice(&session.to_le_bytes());
    out.extend_from_slice(&sender.to_le_bytes());
    out.extend_from_slice(&incarnation.to_le_bytes());
    out.extend_from_slice(&policy_version.to_le_bytes());
    out.extend_from_slice(&seq.to_le_bytes());
    out.extend_from_slice(&sent_at_ns.to_le_bytes());
}

fn put_f32s(xs: &[f32], out: &mut Vec<u8>) {
    for x in xs {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

/// Decodes a [`FragmentHeader`].
pub fn fragment_header(r: &mut Reader<'_>) -> FragmentHeader {
    FragmentHeader {
        msg: msg_header(r),
        n_envs: r.u32(),
        n_steps: r.u32(),
        actor_env_steps: r.u64(),
        collect_ns: r.u64(),
        weights_latency_ns: r.u64(),
        contract: r.u64(),
        bootstrap_obs: core::array::from_fn::<_, MAX_ENVS_PER_ACTOR, _>(|_| r.f32s()),
    }
}

/// Encodes a [`FragmentHeader`].
pub fn put_fragment_header(h: &FragmentHeader, out: &mut Vec<u8>) {
    let FragmentHeader {
        msg,
        n_envs,
        n_steps,
        actor_env_steps,
        collect_ns,
        weights_latency_ns,
        contract,
        bootstrap_obs,
    } = h;
    put_msg_header(msg, out);
    out.extend_from_slice(&n_envs.to_le_bytes());
    out.extend_from_slice(&n_steps.to_le_bytes());
    out.extend_from_slice(&actor_env_steps.to_le_bytes());
    out.extend_from_slice(&collect_ns.to_le_bytes());
    out.extend_from_slice(&weights_latency_ns.to_le_bytes());
    out.extend_from_slice(&contract.to_le_bytes());
    for o in bootstrap_obs {
        put_f32s(o, out);
    }
}

/// Decodes one [`StepRecord`].
pub fn step_record(r: &mut Reader<'_>) -> StepRecord {
    StepRecord {
        obs: r.f32s(),
        action: r.f32s(),
        log_prob: r.f32(),
        reward: r.f32(),
        episode_return: r.f32(),
        episode_len: r.u32(),
        done: r.u8(),
        outcome: r.u8(),
        reserved: core::array::from_fn(|_| r.u8()),
    }
}

/// Encodes one [`StepRecord`].
pub fn put_step_record(s: &StepRecord, out: &mut Vec<u8>) {
    let StepRecord {
        obs,
        action,
        log_prob,
        reward,
        episode_return,
        episode_len,
        done,
        outcome,
        reserved,
    } = s;
    put_f32s(obs, out);
    put_f32s(action, out);
    put_f32s(&[*log_prob, *reward, *episode_return], out);
    out.extend_from_slice(&episode_len.to_le_bytes());
    out.push(*done);
    out.push(*outcome);
    out.extend_from_slice(reserved);
}

/// Decodes a `[StepRecord]` payload: every whole record in `bytes`.
pub fn step_records(bytes: &[u8]) -> Vec<StepRecord> {
    bytes
        .chunks_exact(STEP_RECORD_LEN)
        .map(|c| step_record(&mut Reader::new(c)))
        .collect()
}

/// Decodes a [`WeightsHeader`].
pub fn weights_header(r: &mut Reader<'_>) -> WeightsHeader {
    WeightsHeader {
        msg: msg_header(r),
        layout_id: r.u64(),
        n_params: r.u32(),
        crc32: r.u32(),
    }
}

/// Encodes a [`WeightsHeader`].
pub fn put_weights_header(h: &WeightsHeader, out: &mut Vec<u8>) {
    let WeightsHeader {
        msg,
        layout_id,
        n_params,
        crc32,
    } = h;
    put_msg_header(msg, out);
    out.extend_from_slice(&layout_id.to_le_bytes());
    out.extend_from_slice(&n_params.to_le_bytes());
    out.extend_from_slice(&crc32.to_le_bytes());
}

/// Decodes an `[f32]` payload: every whole value in `bytes`.
pub fn f32s(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// Encodes an `[f32]` payload.
pub fn put_f32_payload(xs: &[f32], out: &mut Vec<u8>) {
    put_f32s(xs, out);
}

/// Decodes a [`ControlMsg`].
pub fn control_msg(r: &mut Reader<'_>) -> ControlMsg {
    ControlMsg {
        msg: msg_header(r),
        state: r.u32(),
        mode: r.u32(),
        seed: r.u64(),
        n_steps: r.u32(),
        n_params: r.u32(),
        layout_id: r.u64(),
        total_steps: r.u64(),
        roster: quadgain_protocol::message::Roster {
            incarnations: core::array::from_fn(|_| r.u32()),
        },
        contract: contract_wire(r),
    }
}

/// Decodes a [`ContractWire`].
pub fn contract_wire(r: &mut Reader<'_>) -> ContractWire {
    ContractWire {
        plant: r.u8(),
        task: r.u8(),
        reward: r.u8(),
        reserved0: r.u8(),
        override_mask: r.u32(),
        overrides: core::array::from_fn(|_| r.u64()),
        gamma_bits: r.u64(),
        reward_scale_bits: r.u64(),
        action_repeat: r.u32(),
        reserved1: r.u32(),
        fingerprint: r.u64(),
    }
}

/// Encodes a [`ContractWire`].
pub fn put_contract_wire(c: &ContractWire, out: &mut Vec<u8>) {
    let ContractWire {
        plant,
        task,
        reward,
        reserved0,
        override_mask,
        overrides,
        gamma_bits,
        reward_scale_bits,
        action_repeat,
        reserved1,
        fingerprint,
    } = c;
    out.extend_from_slice(&[*plant, *task, *reward, *reserved0]);
    out.extend_from_slice(&override_mask.to_le_bytes());
    for o in overrides {
        out.extend_from_slice(&o.to_le_bytes());
    }
    out.extend_from_slice(&gamma_bits.to_le_bytes());
    out.extend_from_slice(&reward_scale_bits.to_le_bytes());
    out.extend_from_slice(&action_repeat.to_le_bytes());
    out.extend_from_slice(&reserved1.to_le_bytes());
    out.extend_from_slice(&fingerprint.to_le_bytes());
}

/// Encodes a [`ControlMsg`].
pub fn put_control_msg(m: &ControlMsg, out: &mut Vec<u8>) {
    let ControlMsg {
        msg,
        state,
        mode,
        seed,
        n_steps,
        n_params,
        layout_id,
        total_steps,
        roster,
        contract,
    } = m;
    put_msg_header(msg, out);
    out.extend_from_slice(&state.to_le_bytes());
    out.extend_from_slice(&mode.to_le_bytes());
    out.extend_from_slice(&seed.to_le_bytes());
    out.extend_from_slice(&n_steps.to_le_bytes());
    out.extend_from_slice(&n_params.to_le_bytes());
    out.extend_from_slice(&layout_id.to_le_bytes());
    out.extend_from_slice(&total_steps.to_le_bytes());
    for i in &roster.incarnations {
        out.extend_from_slice(&i.to_le_bytes());
    }
    put_contract_wire(contract, out);
}

/// Decodes a [`MemberMsg`].
pub fn member_msg(r: &mut Reader<'_>) -> MemberMsg {
    MemberMsg {
        msg: msg_header(r),
        kind: r.u32(),
        n_envs: r.u32(),
        pid: r.u32(),
        reserved: r.u32(),
    }
}

/// Encodes a [`MemberMsg`].
pub fn put_member_msg(m: &MemberMsg, out: &mut Vec<u8>) {
    let MemberMsg {
        msg,
        kind,
        n_envs,
        pid,
        reserved,
    } = m;
    put_msg_header(msg, out);
    out.extend_from_slice(&kind.to_le_bytes());
    out.extend_from_slice(&n_envs.to_le_bytes());
    out.extend_from_slice(&pid.to_le_bytes());
    out.extend_from_slice(&reserved.to_le_bytes());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoded_sizes_match_the_repr_c_sizes() {
        // The field-wise encoding must cover every byte of each type (no padding, no field
        // missed), or the fuzz targets would not see the bytes the receiver sees.
        let mut v = Vec::new();
        put_fragment_header(&FragmentHeader::default(), &mut v);
        assert_eq!(v.len(), FRAGMENT_HEADER_LEN);
        v.clear();
        put_step_record(&StepRecord::default(), &mut v);
        assert_eq!(v.len(), STEP_RECORD_LEN);
        v.clear();
        put_weights_header(&WeightsHeader::default(), &mut v);
        assert_eq!(v.len(), WEIGHTS_HEADER_LEN);
        v.clear();
        put_control_msg(&ControlMsg::default(), &mut v);
        assert_eq!(v.len(), CONTROL_LEN);
        v.clear();
        put_member_msg(&MemberMsg::default(), &mut v);
        assert_eq!(v.len(), MEMBER_LEN);
        v.clear();
        put_msg_header(&MsgHeader::default(), &mut v);
        assert_eq!(v.len(), MSG_HEADER_LEN);
    }

    #[test]
    fn short_input_reads_as_zero_padded() {
        let h = msg_header(&mut Reader::new(&[1, 0, 0, 0, 2]));
        assert_eq!(h.magic, 1);
        assert_eq!(h.protocol_version, 2);
        assert_eq!(h.run_key, 0);
    }
}
