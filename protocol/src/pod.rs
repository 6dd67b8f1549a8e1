//! The message layouts as plain old data (`bytemuck::Pod`), so a header or a payload can be
//! copied to and from bytes exactly (the bridge carries them between hosts unchanged).
//!
//! `Pod` needs a type without padding whose every bit pattern is valid. Every field of these
//! `#[repr(C)]` types is an integer, an `f32`, an array of them or another type of this list
//! (no `bool`, no enum, no pointer), so any bits are a value; the receiver validates the
//! values as it does for shared memory. For each type [`plain_old_data!`] checks at compile
//! time that the fields named are all of its fields, with the types given, and that its size
//! is the sum of theirs: no padding byte exists to leak or to read uninitialised.

use crate::contract::ContractWire;
use crate::env_config::N_OVERRIDES;
use crate::message::{
    ControlMsg, FragmentHeader, MAX_ACTOR_ID, MAX_ENVS_PER_ACTOR, MemberMsg, MsgHeader, Roster,
    StateHeader, StepRecord, WeightsHeader,
};

/// `unsafe impl Pod` for `$t`, after compile-time proof that `$t` has exactly the fields
/// listed (an exhaustive destructuring), of the types listed, and no padding.
macro_rules! plain_old_data {
    ($t:ident { $($f:ident : $ft:ty),* $(,)? }) => {
        const _: () = {
            // Exhaustive: a field added to the type and not listed here fails to compile.
            #[allow(dead_code)]
            fn fields_are_exactly(v: $t) {
                let $t { $($f),* } = v;
                $(let _: $ft = $f;)*
            }
            assert!(
                core::mem::size_of::<$t>() == 0 $(+ core::mem::size_of::<$ft>())*,
                concat!(stringify!($t), " has padding: it cannot be Pod")
            );
        };
        // SAFETY: `$t` is `#[repr(C)]` and `Copy`, every field is itself Pod (checked by the
        // type list above, which the destructuring ties to the real fields), and the size
        // assertion above shows there is no padding.
        unsafe impl bytemuck::Zeroable for $t {}
        // SAFETY: as above.
        unsafe impl bytemuck::Pod for $t {}
    };
}

plain_old_data!(MsgHeader {
    magic: u32,
    protocol_version: u32,
    run_key: u64,
    session: u64,
    sender: u32,
    incarnation: u32,
    policy_version: u64,
    seq: u64,
    sent_at_ns: u64,
});

plain_old_data!(StepRecord {
    obs: [f32; 6],
    action: [f32; 6],
    log_prob: f32,
    reward: f32,
    episode_return: f32,
    episode_len: u32,
    done: u8,
    outcome: u8,
    reserved: [u8; 6],
});

plain_old_data!(FragmentHeader {
    msg: MsgHeader,
    n_envs: u32,
    n_steps: u32,
    actor_env_steps: u64,
    collect_ns: u64,
    weights_latency_ns: u64,
    contract: u64,
    bootstrap_obs: [[f32; 6]; MAX_ENVS_PER_ACTOR],
});

plain_old_data!(StateHeader {
    msg: MsgHeader,
    n_envs: u32,
    format: u32,
    len: u64,
    crc32: u32,
    reserved: u32,
});

plain_old_data!(WeightsHeader {
    msg: MsgHeader,
    layout_id: u64,
    n_params: u32,
    crc32: u32,
});

plain_old_data!(ContractWire {
    plant: u8,
    task: u8,
    reward: u8,
    reserved0: u8,
    override_mask: u32,
    overrides: [u64; N_OVERRIDES],
    gamma_bits: u64,
    reward_scale_bits: u64,
    action_repeat: u32,
    reserved1: u32,
    fingerprint: u64,
});

plain_old_data!(ControlMsg {
    msg: MsgHeader,
    state: u32,
    mode: u32,
    seed: u64,
    n_steps: u32,
    n_params: u32,
    layout_id: u64,
    total_steps: u64,
    roster: Roster,
    contract: ContractWire,
});

plain_old_data!(Roster {
    incarnations: [u32; MAX_ACTOR_ID as usize],
});

plain_old_data!(MemberMsg {
    msg: MsgHeader,
    kind: u32,
    n_envs: u32,
    pid: u32,
    reserved: u32,
});

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_header_survives_bytes_exactly() {
        let h = MsgHeader::new(crate::message::MAGIC_MEMBER, 1, 2, 3, 4, 5);
        let m = MemberMsg {
            msg: h,
            kind: 1,
            n_envs: 2,
            pid: 77,
            reserved: 0,
        };
        let bytes = bytemuck::bytes_of(&m).to_vec();
        assert_eq!(bytes.len(), 72);
        assert_eq!(&bytes[..4], b"QGMB");
        let back: MemberMsg = bytemuck::pod_read_unaligned(&bytes);
        assert_eq!(back, m);
    }
}
