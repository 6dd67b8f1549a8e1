//! The learner's check of a received fragment (`validate_fragment`) against the field-by-field
//! record loop it used alone until 2026-12-25, on the same valid fragment: ns per record.
//!
//! `cargo bench --workspace --bench validate`: plain timer; the two are alternated over 7
//! rounds of 2000 calls on a fragment of 4 environments × 512 steps (the collection table's
//! largest), and the best round of each is reported.

use std::hint::black_box;
use std::time::Instant;

use quadgain_protocol::message::{
    FragmentExpectation, FragmentHeader, MAGIC_FRAGMENT, MAX_FRAGMENT_ABS, MsgHeader, StepRecord,
    validate_fragment,
};
use quadgain_protocol::outcome::Outcome;

const ENVS: usize = 4;
const STEPS: usize = 512;
const CALLS: usize = 2000;
const ROUNDS: usize = 7;

/// The record loop as `validate_fragment` ran it on every fragment before its fast path.
fn loop_only(records: &[StepRecord]) -> bool {
    let in_range = |xs: &[f32]| xs.iter().all(|x| x.abs() <= MAX_FRAGMENT_ABS);
    for r in records {
        if !in_range(&r.obs)
            || !in_range(&r.action)
            || !in_range(&[r.log_prob, r.reward, r.episode_return])
        {
            return false;
        }
        let valid_outcome = match (r.done, Outcome::from_code(r.outcome)) {
            (0, Some(o)) => !o.ends_episode(),
            (1, Some(o)) => o.ends_episode(),
            _ => false,
        };
        if !valid_outcome {
            return false;
        }
    }
    true
}

fn main() {
    let (key, session, contract) = (0x5eed, 0x70c3, 0xc0de);
    let mut header = FragmentHeader {
        msg: MsgHeader::new(MAGIC_FRAGMENT, key, session, 0, 1, 0),
        n_envs: ENVS as u32,
        n_steps: STEPS as u32,
        actor_env_steps: 0,
        collect_ns: 0,
        weights_latency_ns: 0,
        contract,
        bootstrap_obs: Default::default(),
    };
    header.msg.policy_version = 0;
    let records: Vec<StepRecord> = (0..ENVS * STEPS)
        .map(|i| {
            let x = |k: usize| (((i * 31 + k * 17) % 97) as f32 - 48.0) * 0.03;
            let done = u8::from(i % 200 == 199);
            StepRecord {
                obs: std::array::from_fn(x),
                action: std::array::from_fn(|k| x(k + 6)),
                log_prob: -x(12).abs(),
                reward: -x(13).abs(),
                episode_return: if done == 1 { -50.0 } else { 0.0 },
                episode_len: if done == 1 { 200 } else { 0 },
                done,
                outcome: if done == 1 {
                    Outcome::Timeout.code()
                } else {
                    0
                },
                reserved: [0; 6],
            }
        })
        .collect();
    let expect = FragmentExpectation {
        run_key: key,
        session,
        n_steps: STEPS as u32,
        contract,
    };
    assert_eq!(validate_fragment(&header, &records, &expect), Ok(()));
    assert!(loop_only(&records));
    let time = |f: &dyn Fn() -> bool| {
        let t = Instant::now();
        for _ in 0..CALLS {
            assert!(black_box(f()));
        }
        t.elapsed().as_secs_f64() * 1e9 / (CALLS * records.len()) as f64
    };
    let (mut now, mut before) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..ROUNDS {
        now = now.min(time(&|| {
            validate_fragment(black_box(&header), black_box(&records), &expect).is_ok()
        }));
        before = before.min(time(&|| loop_only(black_box(&records))));
    }
    println!(
        "validate: {} records: validate_fragment {now:.3} ns/record, the record loop alone \
         {before:.3} ns/record; ratio {:.2}",
        records.len(),
        now / before
    );
}
