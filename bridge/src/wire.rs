//! The messages on the link between hosts: one serde enum, [`LinkMsg`], encoded with bincode
//! (standard configuration, at most [`MAX_LINK_MSG_BYTES`]).
//!
//! The run's own messages cross unchanged: a header is its exact `#[repr(C)]` bytes
//! ([`header_bytes`] / [`header_from_bytes`], through the protocol's `bytemuck::Pod`
//! layouts, which have no padding), a payload the exact bytes of its records or parameters.
//! The learner host's bridge hands them to the learner's services as an actor would, so the
//! learner's own checks (magic, version, run, session token, contract fingerprint, shape,
//! checksums) apply to them unchanged.
//!
//! Decoding never panics: bytes that are truncated, too long, garbled or of another layout
//! give a [`WireError`].

use bytemuck::Pod;
use quadgain_protocol::message::StepRecord;
use serde::de::{Error as _, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::ledger::{StreamId, StreamPos};

// Headers and payloads cross as their in-memory bytes; every quadgain host is little-endian.
const _: () = assert!(cfg!(target_endian = "little"));

/// Largest encoded [`LinkMsg`]: a largest fragment (32 environments × 8192 steps × 72 bytes,
/// 18.9 MB) with room to spare. Larger input is refused before it is allocated.
pub const MAX_LINK_MSG_BYTES: usize = 32 << 20;

/// Version of this wire; a [`Hello`] of another is refused ([`WireError::Version`]).
pub const WIRE_VERSION: u32 = 1;

/// A bridge's id for itself, unique in the run (the learner host's acks name the actor host
/// they are for).
pub type HostId = u64;

/// Bytes carried as one length-prefixed block (not element by element).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Bytes(pub Vec<u8>);

impl Serialize for Bytes {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(&self.0)
    }
}

impl<'de> Deserialize<'de> for Bytes {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Bytes;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a byte block")
            }
            fn visit_bytes<E: serde::de::Error>(self, v: &[u8]) -> Result<Bytes, E> {
                Ok(Bytes(v.to_vec()))
            }
            fn visit_byte_buf<E: serde::de::Error>(self, v: Vec<u8>) -> Result<Bytes, E> {
                Ok(Bytes(v))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut a: A) -> Result<Bytes, A::Error> {
                let mut v = Vec::new();
                while let Some(b) = a.next_element::<u8>()? {
                    if v.len() >= MAX_LINK_MSG_BYTES {
                        return Err(A::Error::custom("byte block over the message limit"));
                    }
                    v.push(b);
                }
                Ok(Bytes(v))
            }
        }
        d.deserialize_byte_buf(V)
    }
}

/// Which side of the link a bridge serves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum HostRole {
    /// Serves the run's services to local actors and forwards their output.
    ActorHost,
    /// Joins the learner's services on behalf of remote actors.
    LearnerHost,
}

/// First message of a bridge on every (re)connect, and what the other side needs to resume.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Hello {
    /// [`WIRE_VERSION`] of the sender.
    pub wire_version: u32,
    /// The sender's id.
    pub host: HostId,
    /// The sender's role.
    pub role: HostRole,
    /// `quadgain_protocol::message::run_key` of the run the sender serves.
    pub run_key: u64,
    /// The learner's session token (learner host; 0 from an actor host, which learns it
    /// from this message).
    pub session: u64,
    /// From an actor host: per stream, the first unacknowledged sequence number (it resends
    /// from there). From the learner host: per stream, the next sequence number expected
    /// (an acknowledgement of everything below).
    pub streams: Vec<StreamPos>,
}

/// One message on the link.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum LinkMsg {
    /// See [`Hello`].
    Hello(Hello),
    /// A trajectory fragment (actor host → learner host), item `seq` of `stream`.
    Fragment {
        /// The actor host it comes from (the ack goes to it).
        host: HostId,
        /// The actor incarnation.
        stream: StreamId,
        /// Ledger sequence number in the stream (shared with [`LinkMsg::State`]).
        seq: u64,
        /// The `FragmentHeader`'s exact bytes.
        header: Bytes,
        /// The `[StepRecord]` payload's exact bytes.
        records: Bytes,
    },
    /// An actor's state (actor host → learner host); precedes its fragment in the stream.
    State {
        /// The actor host it comes from.
        host: HostId,
        /// The actor incarnation.
        stream: StreamId,
        /// Ledger sequence number in the stream.
        seq: u64,
        /// The `StateHeader`'s exact bytes.
        header: Bytes,
        /// The state payload.
        bytes: Bytes,
    },
    /// Cumulative acknowledgement (learner host → actor host `host`): every item of `stream`
    /// with a sequence number below `upto` was handed to the learner.
    Ack {
        /// The actor host it is for.
        host: HostId,
        /// The stream.
        stream: StreamId,
        /// Count of items delivered (exclusive upper bound).
        upto: u64,
    },
    /// A weight broadcast (learner host → every actor host); newest wins.
    Weights {
        /// The policy version carried (also in the header).
        version: u64,
        /// The `WeightsHeader`'s exact bytes.
        header: Bytes,
        /// The `[f32]` parameters' exact bytes.
        params: Bytes,
    },
    /// The control message (learner host → every actor host); newest wins.
    Control {
        /// Order of control messages in the session (the header's `seq`).
        version: u64,
        /// The `ControlMsg`'s exact bytes.
        msg: Bytes,
    },
    /// A membership message (actor host → learner host).
    Member {
        /// The actor host it comes from.
        host: HostId,
        /// The actor incarnation joining or leaving.
        stream: StreamId,
        /// The `MemberMsg`'s exact bytes.
        msg: Bytes,
    },
    /// Liveness (actor host → learner host, periodically): the actors alive on `host` now.
    /// An actor missing from it, or every actor of a host whose link is gone past the lease,
    /// is gone for the learner host.
    Alive {
        /// The actor host.
        host: HostId,
        /// Its live actor incarnations.
        actors: Vec<StreamId>,
    },
}

/// Why bytes are not a message.
#[derive(Debug, thiserror::Error)]
pub enum WireError {
    /// bincode could not decode the bytes (truncated, garbled, an unknown variant, over the
    /// size limit).
    #[error("undecodable link message: {0}")]
    Decode(#[from] bincode::error::DecodeError),
    /// The message could not be encoded (over the size limit).
    #[error("unencodable link message: {0}")]
    Encode(#[from] bincode::error::EncodeError),
    /// Bytes left after a complete message.
    #[error("{0} bytes after the end of a link message")]
    Trailing(usize),
    /// The input is larger than [`MAX_LINK_MSG_BYTES`].
    #[error("link message of {0} bytes, over the limit of {MAX_LINK_MSG_BYTES}")]
    TooLarge(usize),
    /// A header of the wrong length.
    #[error("{kind} of {got} bytes, expected {expected}")]
    Length {
        /// What was decoded.
        kind: &'static str,
        /// Bytes received.
        got: usize,
        /// Bytes its layout has (or a multiple of, for a payload).
        expected: usize,
    },
    /// A [`Hello`] of another wire version.
    #[error("peer speaks wire version {0}, this bridge {WIRE_VERSION}")]
    Version(u32),
}

type Limit = bincode::config::Configuration<
    bincode::config::LittleEndian,
    bincode::config::Varint,
    bincode::config::Limit<MAX_LINK_MSG_BYTES>,
>;

fn config() -> Limit {
    bincode::config::standard().with_limit::<MAX_LINK_MSG_BYTES>()
}

impl LinkMsg {
    /// The message's bytes on the link.
    pub fn encode(&self) -> Result<Vec<u8>, WireError> {
        let bytes = bincode::serde::encode_to_vec(self, config())?;
        if bytes.len() > MAX_LINK_MSG_BYTES {
            return Err(WireError::TooLarge(bytes.len()));
        }
        Ok(bytes)
    }

    /// The message in `bytes`, which must hold exactly one. A [`Hello`] of another
    /// [`WIRE_VERSION`] is an error.
    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        if bytes.len() > MAX_LINK_MSG_BYTES {
            return Err(WireError::TooLarge(bytes.len()));
        }
        let (msg, used): (Self, usize) = bincode::serde::decode_from_slice(bytes, config())?;
        if used != bytes.len() {
            return Err(WireError::Trailing(bytes.len() - used));
        }
        if let LinkMsg::Hello(h) = &msg
            && h.wire_version != WIRE_VERSION
        {
            return Err(WireError::Version(h.wire_version));
        }
        Ok(msg)
    }
}

/// A header's exact bytes (its `#[repr(C)]` layout).
pub fn header_bytes<T: Pod>(header: &T) -> Bytes {
    Bytes(bytemuck::bytes_of(header).to_vec())
}

/// The header in `bytes`, which must be exactly its size.
pub fn header_from_bytes<T: Pod>(kind: &'static str, bytes: &[u8]) -> Result<T, WireError> {
    let expected = size_of::<T>();
    if bytes.len() != expected {
        return Err(WireError::Length {
            kind,
            got: bytes.len(),
            expected,
        });
    }
    Ok(bytemuck::pod_read_unaligned(bytes))
}

/// A payload of `T`s as bytes.
pub fn slice_bytes<T: Pod>(items: &[T]) -> Bytes {
    Bytes(bytemuck::cast_slice(items).to_vec())
}

/// The `T`s in `bytes`, whose length must be a multiple of `T`'s size (any alignment).
pub fn vec_from_bytes<T: Pod>(kind: &'static str, bytes: &[u8]) -> Result<Vec<T>, WireError> {
    let size = size_of::<T>();
    if size == 0 || !bytes.len().is_multiple_of(size) {
        return Err(WireError::Length {
            kind,
            got: bytes.len(),
            expected: size,
        });
    }
    // A Vec<T> is aligned for T; fill it through its bytes (the input may be unaligned).
    let mut out = vec![T::zeroed(); bytes.len() / size];
    bytemuck::cast_slice_mut::<T, u8>(&mut out).copy_from_slice(bytes);
    Ok(out)
}

/// The step records of a fragment's payload.
pub fn records_from_bytes(bytes: &[u8]) -> Result<Vec<StepRecord>, WireError> {
    vec_from_bytes("fragment records", bytes)
}

/// The parameters of a weight broadcast's payload.
pub fn params_from_bytes(bytes: &[u8]) -> Result<Vec<f32>, WireError> {
    vec_from_bytes("weights parameters", bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadgain_protocol::message::{
        ControlMsg, FragmentHeader, MAGIC_CONTROL, MAGIC_FRAGMENT, MAGIC_MEMBER, MAGIC_STATE,
        MAGIC_WEIGHTS, MemberMsg, MsgHeader, StateHeader, WeightsHeader, member_kind,
    };

    const S: StreamId = StreamId {
        actor: 3,
        incarnation: 0xdead_beef_0001,
    };

    fn fragment() -> (FragmentHeader, Vec<StepRecord>) {
        let mut h = FragmentHeader {
            msg: MsgHeader::new(MAGIC_FRAGMENT, 0x11, 0x22, 3, 5, 9),
            n_envs: 2,
            n_steps: 3,
            actor_env_steps: 1234,
            collect_ns: 55,
            weights_latency_ns: 66,
            contract: 0xabcdef,
            ..FragmentHeader::default()
        };
        h.bootstrap_obs[1] = [0.25, -1.5, 3.0, f32::MIN_POSITIVE, -0.0, 7.0];
        let recs: Vec<StepRecord> = (0..6)
            .map(|i| StepRecord {
                obs: [i as f32; 6],
                action: [-(i as f32); 6],
                log_prob: -0.5 * i as f32,
                reward: 1e-3 * i as f32,
                episode_return: 0.0,
                episode_len: i,
                done: u8::from(i == 4),
                outcome: 2,
                reserved: [0; 6],
            })
            .collect();
        (h, recs)
    }

    fn samples() -> Vec<LinkMsg> {
        let (fh, recs) = fragment();
        let state = [9u8, 8, 7, 6, 5];
        let sh = StateHeader {
            msg: MsgHeader::new(MAGIC_STATE, 0x11, 0x22, 3, 5, 9),
            n_envs: 2,
            format: 1,
            len: state.len() as u64,
            crc32: 77,
            reserved: 0,
        };
        let params = [0.5f32, -2.0, 1e-7, 3.25];
        let wh = WeightsHeader {
            msg: MsgHeader::new(MAGIC_WEIGHTS, 0x11, 0x22, u32::MAX, 6, 6),
            layout_id: 42,
            n_params: 4,
            crc32: 99,
        };
        let ch = ControlMsg {
            msg: MsgHeader::new(MAGIC_CONTROL, 0x11, 0x22, u32::MAX, 6, 2),
            state: 1,
            roster: quadgain_protocol::message::Roster::of([(0, 7), (1, 8), (3, 9)]),
            seed: 17,
            ..ControlMsg::default()
        };
        let mh = MemberMsg {
            msg: MsgHeader::new(MAGIC_MEMBER, 0x11, 0x22, 3, 0, 0),
            kind: member_kind::JOIN,
            n_envs: 2,
            pid: 4242,
            reserved: 0,
        };
        vec![
            LinkMsg::Hello(Hello {
                wire_version: WIRE_VERSION,
                host: 7,
                role: HostRole::ActorHost,
                run_key: 0x11,
                session: 0,
                streams: vec![StreamPos { stream: S, seq: 12 }],
            }),
            LinkMsg::State {
                host: 7,
                stream: S,
                seq: 12,
                header: header_bytes(&sh),
                bytes: Bytes(state.to_vec()),
            },
            LinkMsg::Fragment {
                host: 7,
                stream: S,
                seq: 13,
                header: header_bytes(&fh),
                records: slice_bytes(&recs),
            },
            LinkMsg::Ack {
                host: 7,
                stream: S,
                upto: 14,
            },
            LinkMsg::Weights {
                version: 6,
                header: header_bytes(&wh),
                params: slice_bytes(&params),
            },
            LinkMsg::Control {
                version: 2,
                msg: header_bytes(&ch),
            },
            LinkMsg::Member {
                host: 7,
                stream: S,
                msg: header_bytes(&mh),
            },
            LinkMsg::Alive {
                host: 7,
                actors: vec![S],
            },
        ]
    }

    #[test]
    fn every_message_round_trips() {
        for m in samples() {
            let bytes = m.encode().expect("a sample message encodes");
            assert_eq!(LinkMsg::decode(&bytes).expect("own bytes decode"), m);
        }
    }

    #[test]
    fn headers_and_payloads_come_back_bit_for_bit() {
        let (fh, recs) = fragment();
        let msg = LinkMsg::Fragment {
            host: 1,
            stream: S,
            seq: 0,
            header: header_bytes(&fh),
            records: slice_bytes(&recs),
        };
        let LinkMsg::Fragment {
            header, records, ..
        } = LinkMsg::decode(&msg.encode().expect("encodes")).expect("decodes")
        else {
            panic!("a fragment decoded as another kind");
        };
        // Compare as bytes: exact, -0.0 and all.
        let back: FragmentHeader =
            header_from_bytes("fragment header", &header.0).expect("right length");
        assert_eq!(bytemuck::bytes_of(&back), bytemuck::bytes_of(&fh));
        assert_eq!(back.msg, fh.msg);
        assert_eq!(records.0.len(), recs.len() * 72);
        let back_recs = records_from_bytes(&records.0).expect("whole records");
        assert_eq!(back_recs, recs);
        // A byte block is one length prefix plus the bytes, not one entry per byte.
        let enc = msg.encode().expect("encodes");
        assert!(
            enc.len() < header.0.len() + records.0.len() + 32,
            "{}",
            enc.len()
        );
    }

    #[test]
    fn wrong_lengths_are_errors() {
        let (fh, recs) = fragment();
        let h = header_bytes(&fh);
        assert!(matches!(
            header_from_bytes::<FragmentHeader>("fragment header", &h.0[..h.0.len() - 1]),
            Err(WireError::Length {
                got: 863,
                expected: 864,
                ..
            })
        ));
        assert!(header_from_bytes::<MemberMsg>("member", &h.0).is_err());
        let r = slice_bytes(&recs);
        assert!(records_from_bytes(&r.0[..71]).is_err());
        assert!(params_from_bytes(&[0u8; 7]).is_err());
        assert_eq!(
            params_from_bytes(&[0u8; 8]).expect("two floats"),
            [0.0, 0.0]
        );
    }

    #[test]
    fn truncated_garbled_or_foreign_bytes_are_errors_not_panics() {
        for m in samples() {
            let bytes = m.encode().expect("encodes");
            // Every truncation fails (a message never ends early).
            for cut in 0..bytes.len() {
                assert!(
                    LinkMsg::decode(&bytes[..cut]).is_err(),
                    "{m:?} cut to {cut} bytes decoded"
                );
            }
            let mut longer = bytes.clone();
            longer.push(0);
            assert!(matches!(
                LinkMsg::decode(&longer),
                Err(WireError::Trailing(1))
            ));
            // Flipped bytes either fail or decode to some message: never a panic.
            for i in 0..bytes.len().min(64) {
                let mut g = bytes.clone();
                g[i] ^= 0xff;
                let _ = LinkMsg::decode(&g);
            }
        }
        // An unknown variant, a huge length prefix, and the empty input.
        assert!(LinkMsg::decode(&[200]).is_err());
        assert!(
            LinkMsg::decode(&[
                2, 7, 0, 0, 0, 0, 0xfd, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x7f
            ])
            .is_err()
        );
        assert!(LinkMsg::decode(&[]).is_err());
        assert!(matches!(
            LinkMsg::decode(&vec![0u8; MAX_LINK_MSG_BYTES + 1]),
            Err(WireError::TooLarge(_))
        ));
    }

    #[test]
    fn a_hello_of_another_wire_version_is_refused() {
        let m = LinkMsg::Hello(Hello {
            wire_version: WIRE_VERSION + 1,
            host: 1,
            role: HostRole::LearnerHost,
            run_key: 0,
            session: 5,
            streams: Vec::new(),
        });
        let bytes = m.encode().expect("encodes");
        assert!(matches!(
            LinkMsg::decode(&bytes),
            Err(WireError::Version(v)) if v == WIRE_VERSION + 1
        ));
    }
}
