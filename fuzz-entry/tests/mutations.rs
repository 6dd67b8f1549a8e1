//! Property tests: a mutated valid message, checkpoint or config is either rejected with a named
//! reason or accepted unchanged — never a panic.
//!
//! Messages are mutated as bytes (what a corrupted or foreign sender leaves in shared memory)
//! and decoded as the receiver sees them. Each message property checks the verdict against an
//! independent statement of SPEC's acceptance rules (`*_ok` below): accepted exactly when the
//! decoded message satisfies them, and then with the received values unchanged (the fragment
//! entry also asserts the rollout buffer holds the records bit for bit). Targeted mutations
//! check the exact reason. The fragment entry asserts that an accepted fragment's rollout
//! buffer is finite (values, advantages, returns), so a finite but absurd number that would
//! poison the update counts as a failure too.

use proptest::prelude::*;
use quadgain_fuzz_entry::seeds::{
    checkpoint_bytes, control_bytes, fragment_bytes, member_bytes, raw_checkpoint,
    valid_checkpoint, valid_control, valid_fragment, valid_member, valid_params, valid_weights,
    weights_bytes,
};
use quadgain_fuzz_entry::wire::{self, Reader};
use quadgain_fuzz_entry::{
    CHECKPOINT_ORIGIN, CONFIG_ORIGIN, ConfigRejection, FUZZ_SESSION, expected_n_steps,
    fuzz_contract, fuzz_key,
};
use quadgain_learner::run_config::{RunConfig, RunConfigError};
use quadgain_protocol::checkpoint::CheckpointError;
use quadgain_protocol::layout::{LAYOUT_ID, N_PARAMS};
use quadgain_protocol::message::{
    ControlMsg, FragmentHeader, LEARNER_SENDER, MAGIC_CONTROL, MAGIC_FRAGMENT, MAGIC_MEMBER,
    MAGIC_WEIGHTS, MAX_ACTOR_ID, MAX_ENVS_PER_ACTOR, MemberMsg, MsgHeader, PROTOCOL_VERSION,
    RejectCounters, RejectReason, StepRecord, WeightsHeader, member_kind, mode, run_state,
    weights_crc32,
};

// ---------------------------------------------------------------------------------------------
// SPEC's acceptance rules, written independently of `validate_*`.

fn header_ok(h: &MsgHeader, magic: u32) -> bool {
    h.magic == magic
        && h.protocol_version == PROTOCOL_VERSION
        && h.run_key == fuzz_key()
        && h.session == FUZZ_SESSION
}

/// A fragment number: finite and at most `MAX_FRAGMENT_ABS` (10⁶) in magnitude.
fn in_range(x: f32) -> bool {
    x.is_finite() && x.abs() <= 1e6
}

fn fragment_ok(h: &FragmentHeader, recs: &[StepRecord], n_steps: u32) -> bool {
    let n_envs = h.n_envs as usize;
    header_ok(&h.msg, MAGIC_FRAGMENT)
        && h.contract == fuzz_contract()
        && h.msg.sender < MAX_ACTOR_ID
        && (1..=MAX_ENVS_PER_ACTOR).contains(&n_envs)
        && h.n_steps == n_steps
        && recs.len() == n_envs * n_steps as usize
        && h.bootstrap_obs[..n_envs]
            .iter()
            .flatten()
            .all(|x| in_range(*x))
        && recs.iter().all(|r| {
            r.obs.iter().chain(&r.action).all(|x| in_range(*x))
                && [r.log_prob, r.reward, r.episode_return]
                    .iter()
                    .all(|x| in_range(*x))
                && match r.done {
                    // SPEC's wire codes: 0 goes on; 1 success, 2 deviation, 3 time-out.
                    0 => r.outcome == 0,
                    1 => [1, 2, 3].contains(&r.outcome),
                    _ => false,
                }
        })
}

fn weights_ok(h: &WeightsHeader, p: &[f32]) -> bool {
    header_ok(&h.msg, MAGIC_WEIGHTS)
        && h.msg.sender == LEARNER_SENDER
        && h.layout_id == LAYOUT_ID
        && h.n_params as usize == N_PARAMS
        && p.len() == N_PARAMS
        && p.iter().all(|x| x.is_finite())
        && h.crc32 == weights_crc32(p)
}

fn control_ok(m: &ControlMsg) -> bool {
    header_ok(&m.msg, MAGIC_CONTROL)
        && m.msg.sender == LEARNER_SENDER
        && [run_state::RUNNING, run_state::SHUTDOWN].contains(&m.state)
        && [mode::SYNC, mode::ASYNC].contains(&m.mode)
        && (1..=8192).contains(&m.n_steps)
        // The seeds carry the paper run's contract; a mutated one no longer matches its
        // fingerprint (FNV-1a over every other byte), so only the unmutated one is valid.
        && m.contract == quadgain_protocol::contract::RunContract::default().to_wire()
}

fn member_ok(m: &MemberMsg) -> bool {
    header_ok(&m.msg, MAGIC_MEMBER)
        && m.msg.sender < MAX_ACTOR_ID
        && [member_kind::JOIN, member_kind::LEAVE].contains(&m.kind)
        && (1..=MAX_ENVS_PER_ACTOR as u32).contains(&m.n_envs)
}

// ---------------------------------------------------------------------------------------------
// Byte mutations.

/// One change to a message's bytes.
#[derive(Debug, Clone)]
enum Mutation {
    /// Flip bit `at % (8·len)`.
    FlipBit(usize),
    /// Overwrite byte `at % len`.
    SetByte(usize, u8),
    /// Write a special float at the 4-aligned offset `at % len` (NaN, ±inf, huge, subnormal).
    SetFloat(usize, f32),
    /// Write a u32 at the 4-aligned offset `at % len` (lengths, ids, flags, magic, version).
    SetWord(usize, u32),
    /// Cut the input to `at % (len + 1)` bytes.
    Truncate(usize),
    /// Append bytes.
    Append(Vec<u8>),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let special = prop_oneof![
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(f32::NEG_INFINITY),
        Just(f32::MAX),
        Just(f32::MIN_POSITIVE / 2.0),
        Just(-0.0f32),
        any::<f32>(),
    ];
    let word = prop_oneof![
        Just(0u32),
        Just(1),
        Just(2),
        Just(3),
        Just(MAX_ACTOR_ID),
        Just(MAX_ENVS_PER_ACTOR as u32 + 1),
        Just(u32::MAX),
        any::<u32>(),
    ];
    prop_oneof![
        4 => any::<usize>().prop_map(Mutation::FlipBit),
        2 => (any::<usize>(), any::<u8>()).prop_map(|(a, b)| Mutation::SetByte(a, b)),
        2 => (any::<usize>(), special).prop_map(|(a, x)| Mutation::SetFloat(a, x)),
        2 => (any::<usize>(), word).prop_map(|(a, w)| Mutation::SetWord(a, w)),
        1 => any::<usize>().prop_map(Mutation::Truncate),
        1 => proptest::collection::vec(any::<u8>(), 1..80).prop_map(Mutation::Append),
    ]
}

/// Applies `m` to `bytes`, leaving the first `keep` bytes (an entry's selector) alone.
fn apply(bytes: &mut Vec<u8>, m: &Mutation, keep: usize) {
    let len = bytes.len() - keep;
    if len == 0 {
        return;
    }
    match m {
        Mutation::FlipBit(at) => {
            let bit = at % (8 * len);
            bytes[keep + bit / 8] ^= 1 << (bit % 8);
        }
        Mutation::SetByte(at, b) => bytes[keep + at % len] = *b,
        Mutation::SetFloat(..) | Mutation::SetWord(..) if len < 4 => {}
        Mutation::SetFloat(at, x) => {
            let o = keep + (at % (len - 3)) / 4 * 4;
            bytes[o..o + 4].copy_from_slice(&x.to_le_bytes());
        }
        Mutation::SetWord(at, w) => {
            let o = keep + (at % (len - 3)) / 4 * 4;
            bytes[o..o + 4].copy_from_slice(&w.to_le_bytes());
        }
        Mutation::Truncate(at) => bytes.truncate(keep + at % (len + 1)),
        Mutation::Append(extra) => bytes.extend_from_slice(extra),
    }
}

/// Counts a rejection as the receivers do and checks it was counted under its own name.
fn counted(r: RejectReason) {
    let mut c = RejectCounters::default();
    assert!(c.record(r));
    assert_eq!(c.get(r), 1);
    assert_eq!(c.nonzero().next(), Some((r.name(), 1)));
}

fn fragment_case() -> impl Strategy<Value = (u32, u32, u32)> {
    (0..MAX_ACTOR_ID, 1u32..=4, 1u32..=8)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 384, ..ProptestConfig::default() })]

    #[test]
    fn mutated_fragments_are_rejected_or_accepted_unchanged(
        (id, n_envs, n_steps) in fragment_case(),
        muts in proptest::collection::vec(mutation(), 1..4),
    ) {
        let (h, r) = valid_fragment(id, n_envs, n_steps);
        let mut bytes = fragment_bytes(&h, &r, n_steps);
        prop_assert_eq!(quadgain_fuzz_entry::fragment(&bytes), Ok(()));
        for m in &muts {
            apply(&mut bytes, m, 1);
        }
        // Decode as the receiver sees it, for the oracle.
        let mut rd = Reader::new(&bytes[1..]);
        let dh = wire::fragment_header(&mut rd);
        let drecs = wire::step_records(rd.rest());
        let verdict = quadgain_fuzz_entry::fragment(&bytes);
        prop_assert_eq!(verdict.is_ok(), fragment_ok(&dh, &drecs, expected_n_steps(bytes[0])),
            "verdict {:?}", verdict);
        match verdict {
            Ok(()) => {
                // Accepted unchanged: the message re-encodes to the bytes received (whole
                // records), so no field was altered on the way in.
                let mut again = vec![bytes[0]];
                wire::put_fragment_header(&dh, &mut again);
                for rec in &drecs {
                    wire::put_step_record(rec, &mut again);
                }
                prop_assert_eq!(&again[..], &bytes[..again.len()]);
            }
            Err(r) => counted(r),
        }
    }

    #[test]
    fn targeted_fragment_defects_get_their_reason(
        (id, n_envs, n_steps) in fragment_case(),
        which in 0usize..10,
        x in any::<u32>(),
        pos in any::<usize>(),
        bad in prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY)],
    ) {
        let (mut h, mut r) = valid_fragment(id, n_envs, n_steps);
        let k = pos % r.len();
        let expected = match which {
            0 => { h.msg.magic = if x == MAGIC_FRAGMENT { x ^ 1 } else { x }; RejectReason::BadMagic }
            1 => { h.msg.protocol_version = PROTOCOL_VERSION + 1 + x % 1000; RejectReason::BadVersion }
            2 => { h.msg.run_key ^= u64::from(x) | 1; RejectReason::ForeignRun }
            3 => { h.msg.sender = MAX_ACTOR_ID + x % (u32::MAX - MAX_ACTOR_ID); RejectReason::BadField }
            4 => { r.truncate(k); RejectReason::BadShape }
            5 => { h.n_envs = n_envs + 1 + x % 100; RejectReason::BadShape }
            6 => { r[k].obs[(x % 6) as usize] = bad; RejectReason::NonFinite }
            7 => { h.bootstrap_obs[k % n_envs as usize][(x % 6) as usize] = bad; RejectReason::NonFinite }
            8 => {
                // Finite but beyond 1e6: would overflow the GAE sums.
                r[k].reward = (1.0e6 + (x % 1000 + 1) as f32 * 1e3) * if x % 2 == 0 { 1.0 } else { -1.0 };
                RejectReason::NonFinite
            }
            _ => { r[k].done = 2 + (x % 254) as u8; RejectReason::BadField }
        };
        let verdict = quadgain_fuzz_entry::accept_fragment(&h, &r, n_steps);
        prop_assert_eq!(verdict, Err(expected));
        counted(expected);
    }

    #[test]
    fn mutated_control_and_member_messages_are_rejected_or_accepted_unchanged(
        control in any::<bool>(),
        id in 0..MAX_ACTOR_ID,
        muts in proptest::collection::vec(mutation(), 1..4),
    ) {
        let mut bytes = if control {
            control_bytes(&valid_control(run_state::RUNNING, mode::ASYNC))
        } else {
            member_bytes(&valid_member(id, member_kind::JOIN, 1 + id % 32))
        };
        prop_assert!(quadgain_fuzz_entry::control_member(&bytes).is_ok());
        for m in &muts {
            apply(&mut bytes, m, 1);
        }
        let mut rd = Reader::new(&bytes[1..]);
        let (ok, again) = if control {
            let m = wire::control_msg(&mut rd);
            let mut again = vec![0];
            wire::put_control_msg(&m, &mut again);
            (control_ok(&m), again)
        } else {
            let m = wire::member_msg(&mut rd);
            let mut again = vec![1];
            wire::put_member_msg(&m, &mut again);
            (member_ok(&m), again)
        };
        let verdict = quadgain_fuzz_entry::control_member(&bytes);
        prop_assert_eq!(verdict.is_ok(), ok, "verdict {:?}", verdict);
        match verdict {
            // Accepted unchanged (short inputs read as zero-padded, long ones as the prefix).
            Ok(_) => {
                let n = bytes.len().min(again.len());
                prop_assert_eq!(&again[..n], &bytes[..n]);
            }
            Err(r) => counted(r),
        }
    }
}

proptest! {
    // A weight message is 38.8 kB; fewer cases keep this to well under a second.
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn mutated_weights_are_rejected_or_accepted_unchanged(
        version in 0u64..1000,
        muts in proptest::collection::vec(mutation(), 1..4),
    ) {
        let p = valid_params();
        let mut bytes = weights_bytes(&valid_weights(&p, version), &p);
        prop_assert_eq!(quadgain_fuzz_entry::weights(&bytes), Ok(()));
        for m in &muts {
            apply(&mut bytes, m, 0);
        }
        let mut rd = Reader::new(&bytes);
        let h = wire::weights_header(&mut rd);
        let params = wire::f32s(rd.rest());
        let verdict = quadgain_fuzz_entry::weights(&bytes);
        prop_assert_eq!(verdict.is_ok(), weights_ok(&h, &params), "verdict {:?}", verdict);
        match verdict {
            Ok(()) => {
                let mut again = Vec::new();
                wire::put_weights_header(&h, &mut again);
                wire::put_f32_payload(&params, &mut again);
                prop_assert_eq!(&again[..], &bytes[..again.len()]);
                // Only fields outside the checks can have changed.
                prop_assert_eq!(&params[..], &p[..]);
            }
            Err(r) => counted(r),
        }
    }

    #[test]
    fn weights_with_a_fixed_up_checksum_are_judged_on_their_values(
        at in 0..N_PARAMS,
        x in prop_oneof![Just(f32::NAN), Just(f32::INFINITY), any::<f32>()],
    ) {
        // A sender that corrupts a value but recomputes the CRC: only finiteness is left.
        let mut p = valid_params();
        p[at] = x;
        let bytes = weights_bytes(&valid_weights(&p, 1), &p);
        let expected = if x.is_finite() { Ok(()) } else { Err(RejectReason::NonFinite) };
        prop_assert_eq!(quadgain_fuzz_entry::weights(&bytes), expected);
    }
}

// ---------------------------------------------------------------------------------------------
// Checkpoints.

fn assert_names_file(e: &CheckpointError) {
    let text = e.to_string();
    assert!(
        text.starts_with(&format!("checkpoint {CHECKPOINT_ORIGIN}: ")),
        "{text}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn a_truncated_checkpoint_is_reported_as_truncated(cut in 0usize..116_232) {
        let good = checkpoint_bytes(&valid_checkpoint());
        let cut = cut % good.len();
        let e = quadgain_fuzz_entry::checkpoint(&good[..cut]).unwrap_err();
        assert_names_file(&e);
        let expected_needed = if cut < 32 { 32 } else { good.len() as u64 };
        prop_assert!(
            matches!(e, CheckpointError::Truncated { needed, actual, .. }
                if needed == expected_needed && actual == cut as u64),
            "{}", e
        );
    }

    #[test]
    fn one_or_two_flipped_bits_are_caught_by_the_field_they_hit(
        a in any::<usize>(),
        b in proptest::option::of(any::<usize>()),
    ) {
        let good = checkpoint_bytes(&valid_checkpoint());
        let bits = good.len() * 8;
        let (a, b) = (a % bits, b.map(|b| b % bits).filter(|&b| b != a));
        let mut bytes = good.clone();
        for bit in [Some(a), b].into_iter().flatten() {
            bytes[bit / 8] ^= 1 << (bit % 8);
        }
        let e = quadgain_fuzz_entry::checkpoint(&bytes).unwrap_err();
        assert_names_file(&e);
        // The first field (in file order) a flip landed in decides the error.
        let first = a.min(b.unwrap_or(usize::MAX)) / 8;
        let ok = match first {
            0..8 => matches!(e, CheckpointError::BadMagic { .. }),
            8..12 => matches!(e, CheckpointError::UnsupportedVersion { .. }),
            12..20 => matches!(e, CheckpointError::LayoutMismatch { .. }),
            20..28 => matches!(
                e,
                CheckpointError::TooLarge { .. }
                    | CheckpointError::Truncated { .. }
                    | CheckpointError::TrailingBytes { .. }
            ),
            // CRC32 detects every 1- and 2-bit error at this length.
            _ => matches!(e, CheckpointError::Checksum { .. }),
        };
        prop_assert!(ok, "flip at byte {}: {}", first, e);
    }

    #[test]
    fn arbitrary_payloads_with_a_good_checksum_fail_to_decode_or_validate(
        payload in proptest::collection::vec(any::<u8>(), 0..400),
    ) {
        // The preamble and CRC are right, so bincode and the validation see arbitrary bytes.
        let mut bytes = raw_checkpoint(&valid_checkpoint())[..32].to_vec();
        bytes[20..28].copy_from_slice(&(payload.len() as u64).to_le_bytes());
        bytes[28..32].copy_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        bytes.extend_from_slice(&payload);
        let e = quadgain_fuzz_entry::checkpoint(&bytes).unwrap_err();
        assert_names_file(&e);
        prop_assert!(
            matches!(e, CheckpointError::Decode { .. } | CheckpointError::Shape { .. }),
            "{}", e
        );
    }

    #[test]
    fn checkpoints_with_bad_values_name_the_vector(
        field in 0usize..3,
        len in prop_oneof![Just(0usize), Just(N_PARAMS - 1), Just(N_PARAMS + 1), 1usize..50],
        nan_at in proptest::option::of(0..N_PARAMS),
    ) {
        let mut c = valid_checkpoint();
        let names = ["params", "adam.m", "adam.v"];
        let target = match field {
            0 => &mut c.params,
            1 => &mut c.adam.m,
            _ => &mut c.adam.v,
        };
        let expect_nan = nan_at.is_some();
        if let Some(i) = nan_at {
            target[i] = f32::NAN;
        } else {
            target.resize(len, 0.0);
        }
        let e = quadgain_fuzz_entry::checkpoint(&raw_checkpoint(&c)).unwrap_err();
        assert_names_file(&e);
        let ok = if expect_nan {
            matches!(e, CheckpointError::NonFinite { field: f, .. } if f == names[field])
        } else {
            matches!(e, CheckpointError::Shape { field: f, found, .. }
                if f == names[field] && found == len)
        };
        prop_assert!(ok, "{}", e);
    }
}

// ---------------------------------------------------------------------------------------------
// Run configs.

/// Every key of the config file, as `(table, key)`.
const KEYS: [(&str, &str); 27] = [
    ("run", "mode"),
    ("run", "actors"),
    ("run", "envs_per_actor"),
    ("run", "checkpoint_every"),
    ("run", "idle_log_s"),
    ("run", "join_grace_s"),
    ("run", "learner_threads"),
    ("run", "stall_timeout_s"),
    ("ppo", "total_timesteps"),
    ("ppo", "n_envs"),
    ("ppo", "n_steps"),
    ("ppo", "batch_size"),
    ("ppo", "n_epochs"),
    ("ppo", "gamma"),
    ("ppo", "gae_lambda"),
    ("ppo", "clip_range"),
    ("ppo", "ent_coef"),
    ("ppo", "vf_coef"),
    ("ppo", "max_grad_norm"),
    ("ppo", "learning_rate"),
    ("ppo", "adam_beta1"),
    ("ppo", "adam_beta2"),
    ("ppo", "adam_eps"),
    ("ppo", "normalize_advantage"),
    ("ppo", "log_std_init"),
    ("ppo", "seed"),
    ("ppo", "monitor_window_updates"),
];

/// A TOML value text: numbers in and out of range, specials, wrong types.
fn toml_value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<i64>().prop_map(|i| i.to_string()),
        (-3i64..5000).prop_map(|i| i.to_string()),
        (-2.0f64..2.0).prop_map(|x| format!("{x:?}")),
        any::<f64>().prop_map(|x| format!("{x:?}").replace("inf", "inf").replace("NaN", "nan")),
        Just("nan".to_owned()),
        Just("-inf".to_owned()),
        Just("true".to_owned()),
        Just("\"async\"".to_owned()),
        Just("\"sync\"".to_owned()),
        Just("\"fast\"".to_owned()),
        Just("[1, 2]".to_owned()),
        Just("{ a = 1 }".to_owned()),
        Just("1979-05-27".to_owned()),
    ]
}

#[derive(Debug, Clone)]
enum ConfigEdit {
    /// Set `KEYS[i]` to a value.
    Set(usize, String),
    /// Add an unknown key to a table.
    Unknown(bool, String),
}

fn config_edit() -> impl Strategy<Value = ConfigEdit> {
    prop_oneof![
        4 => (0..KEYS.len(), toml_value()).prop_map(|(i, v)| ConfigEdit::Set(i, v)),
        1 => (any::<bool>(), proptest::collection::vec(proptest::sample::select(b"abcdefghijklmnopqrstuvwxyz_".to_vec()), 1..12))
            .prop_map(|(t, k)| ConfigEdit::Unknown(t, String::from_utf8(k).unwrap())),
    ]
}

/// The config text with `edits` applied to the default's tables.
fn edited(edits: &[ConfigEdit]) -> String {
    let mut run: Vec<String> = Vec::new();
    let mut ppo: Vec<String> = Vec::new();
    for e in edits {
        match e {
            ConfigEdit::Set(i, v) => {
                let (table, key) = KEYS[*i];
                let t = if table == "run" { &mut run } else { &mut ppo };
                t.retain(|l| !l.starts_with(&format!("{key} =")));
                t.push(format!("{key} = {v}"));
            }
            ConfigEdit::Unknown(is_run, k) => {
                let known = KEYS.iter().any(|(_, key)| key == k);
                let k = if known { format!("{k}_x") } else { k.clone() };
                let t = if *is_run { &mut run } else { &mut ppo };
                t.retain(|l| !l.starts_with(&format!("{k} =")));
                t.push(format!("{k} = 1"));
            }
        }
    }
    format!("[run]\n{}\n[ppo]\n{}\n", run.join("\n"), ppo.join("\n"))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn mutated_configs_load_as_written_or_name_the_field(
        edits in proptest::collection::vec(config_edit(), 1..4),
    ) {
        let text = edited(&edits);
        match quadgain_fuzz_entry::run_config(text.as_bytes()) {
            Ok(cfg) => {
                // Accepted unchanged: every key written has the value written.
                let written: toml::Table = toml::from_str(&text).unwrap();
                let loaded: toml::Table = toml::from_str(&cfg.to_toml()).unwrap();
                for (table, keys) in &written {
                    for (k, v) in keys.as_table().unwrap() {
                        let got = &loaded[table.as_str()][k.as_str()];
                        let same = match (v, got) {
                            (toml::Value::Float(a), toml::Value::Float(b)) => a == b,
                            (toml::Value::Integer(a), toml::Value::Float(b)) => *a as f64 == *b,
                            _ => v == got,
                        };
                        prop_assert!(same, "{}.{}: wrote {}, loaded {}", table, k, v, got);
                    }
                }
            }
            Err(ConfigRejection::NotUtf8(e)) => prop_assert!(false, "the text is UTF-8: {}", e),
            Err(ConfigRejection::Invalid(e)) => {
                let msg = e.to_string();
                prop_assert!(msg.starts_with(&format!("config {CONFIG_ORIGIN}: ")), "{}", msg);
                match &e {
                    // A range error names the dotted key (maybe one the edit made inconsistent,
                    // e.g. batch_size after n_steps shrank) and its allowed range.
                    RunConfigError::Range { key, allowed, .. } => {
                        prop_assert!(
                            KEYS.iter().any(|(t, k)| *key == format!("{t}.{k}")) && !allowed.is_empty(),
                            "{}", msg
                        );
                    }
                    // A parse error (type, unknown key) names a key this text wrote.
                    _ => {
                        let named = edits.iter().any(|ed| {
                            let k = match ed {
                                ConfigEdit::Set(i, _) => KEYS[*i].1.to_owned(),
                                ConfigEdit::Unknown(_, k) => k.clone(),
                            };
                            msg.contains(&k)
                        });
                        prop_assert!(named, "{} does not name a field of\n{}", msg, text);
                    }
                }
            }
        }
    }
}

#[test]
fn a_config_with_every_key_at_its_default_loads_as_the_default() {
    let cfg = RunConfig::from_toml(&RunConfig::default().to_toml(), CONFIG_ORIGIN).unwrap();
    assert_eq!(cfg, RunConfig::default());
}
