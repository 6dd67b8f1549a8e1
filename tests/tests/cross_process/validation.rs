//! A test publisher's malformed, foreign-run and other-contract messages reach the real learner
//! and are rejected and counted per reason; so are those of a forged actor process that has the right
//! run id but another session token. The run completes regardless.

use std::time::Duration;

use quadgain_protocol::message::*;
use quadgain_protocol::transport::{ActorPorts, RunDomain, read_session_token};
use quadgain_tests::*;

use crate::small_config;

#[test]
fn malformed_and_foreign_messages_are_rejected_and_counted() {
    let dir = temp_dir("malformed");
    let run = dir.join("run");
    let cfg = small_config(&dir, 256, 1, 3, "sync");
    let id = run_id("malformed");
    let mut learner = start_learner(&id, &run, &cfg, &dir);
    let domain = RunDomain::new(&id).unwrap();
    let mut ports = None;
    assert!(
        wait_until(Duration::from_secs(20), || {
            ports = ActorPorts::open(&domain, "actor-63").ok();
            ports.is_some()
        }),
        "the learner's services did not appear: {}",
        learner.log()
    );
    let ports = ports.unwrap();
    let publisher = ports.fragment_publisher(2 * 256).unwrap();
    let key = domain.key();
    let token = read_session_token(&domain).expect("the learner wrote its session token");
    // The run contract's fingerprint (a real actor takes it from the control message, which
    // reaches a subscriber once the learner has seen it join; this one never joins).
    let contract = quadgain_learner::run_config::RunConfig::load(&cfg)
        .expect("the test config loads")
        .contract()
        .fingerprint();
    // The learner's buffer holds 4 fragments per sender and a full buffer refuses (send
    // returns 0 rather than dropping silently): pace the sends until each is delivered.
    let send = |edit: &dyn Fn(&mut FragmentHeader, &mut [StepRecord]), n: usize| {
        let delivered = wait_until(Duration::from_secs(5), || {
            let mut s = publisher.loan_slice(n).unwrap();
            let mut h = FragmentHeader {
                msg: MsgHeader::new(MAGIC_FRAGMENT, key, token, 63, 0, 0),
                n_envs: 1,
                n_steps: 256,
                contract,
                ..FragmentHeader::default()
            };
            edit(&mut h, s.payload_mut());
            *s.user_header_mut() = h;
            let reached = s.send().unwrap();
            ports.wake_learner.notify().unwrap();
            reached == 1
        });
        assert!(delivered, "the learner's subscriber takes the fragment");
    };
    send(&|h, _| h.msg.run_key = key ^ 1, 256); // another run
    send(&|h, _| h.msg.magic = MAGIC_WEIGHTS, 256); // not a fragment
    send(&|h, _| h.msg.protocol_version = 99, 256); // another protocol
    send(&|h, _| h.n_steps = 128, 256); // wrong shape for this run
    send(&|_, _| {}, 2 * 256); // payload disagrees with the header
    send(&|_, r| r[10].reward = f32::NAN, 256); // non-finite
    send(&|_, r| r[3].done = 7, 256); // invalid flag
    send(&|_, _| {}, 256); // well-formed, but actor 63 never joined
    send(&|h, _| h.msg.session = token ^ 1, 256); // the right run id, another session
    send(&|h, _| h.contract ^= 1, 256); // made under another run contract (plant, γ, …)
    send(&|h, _| h.contract = 0, 256); // an actor that never read the contract
    // A foreign membership message.
    let m = MemberMsg {
        msg: MsgHeader::new(MAGIC_MEMBER, key ^ 2, token, 63, 0, 0),
        kind: member_kind::JOIN,
        n_envs: 1,
        pid: 1,
        reserved: 0,
    };
    ports.members.send_copy(m).unwrap();
    // A join with a guessed token.
    let mut guessed = m;
    guessed.msg = MsgHeader::new(MAGIC_MEMBER, key, token.wrapping_add(1), 62, 0, 0);
    ports.members.send_copy(guessed).unwrap();
    ports.wake_learner.notify().unwrap();

    // A forged actor process: the right run id, but the token file swapped while it starts.
    let token_path = domain.session_token_path();
    let real = std::fs::read_to_string(&token_path).unwrap();
    let forged_token = format!("{:016x}\n", token ^ 0x5a5a);
    swap_token(&token_path, &forged_token);
    let mut forged = Proc::spawn("forged", &mut actor_cmd(&id, &["--actor-id", "5"]), &dir);
    assert!(
        forged.wait_for_log("joining", Duration::from_secs(20)),
        "the forged actor starts: {}",
        forged.log()
    );
    // Its join (and a retry a second later) reach the learner with the forged token.
    std::thread::sleep(Duration::from_millis(1500));
    swap_token(&token_path, &real);

    // A real actor then completes the run.
    let mut actor = Proc::spawn("actor", &mut actor_cmd(&id, &["--actor-id", "0"]), &dir);
    let (st, out) = learner.expect_exit(Duration::from_secs(60));
    assert!(
        st.success(),
        "the learner survives every bad message: {}",
        learner.log()
    );
    let s: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let r = &s["rejected_by_reason"];
    assert_eq!(r["foreign_run"], 2, "{s}");
    assert_eq!(r["bad_magic"], 1, "{s}");
    assert_eq!(r["bad_version"], 1, "{s}");
    assert_eq!(r["bad_shape"], 2, "{s}");
    assert_eq!(r["non_finite"], 1, "{s}");
    assert_eq!(r["bad_field"], 1, "{s}");
    assert_eq!(r["env_mismatch"], 2, "{s}");
    let unknown = 1;
    assert_eq!(r["unknown_sender"], unknown, "{s}");
    // One fragment, one guessed join, and the forged actor's joins.
    let bad_session = r["bad_session"].as_u64().unwrap();
    assert!(bad_session >= 3, "{s}");
    assert_eq!(s["messages_rejected"], 10 + unknown + bad_session, "{s}");
    assert_eq!(s["fragments_rejected"], 10 + unknown, "{s}");
    // The real actor's row balances with nothing lost; the forgeries of the right session are
    // counted as rejected in rows of their own; the others are foreign, in no row.
    assert_ledger_balanced(&s, 0);
    assert!(
        s["fragments_foreign"].as_u64().unwrap() >= 2,
        "the two of another run: {s}"
    );
    assert_eq!(s["updates"], 3);
    assert_eq!(
        s["fragments_trained"], 3,
        "only the real actor's fragments: {s}"
    );
    // Every reason seen is logged exactly once (its first occurrence), then only counted.
    let log = learner.log();
    for (name, _) in r.as_object().unwrap() {
        assert_eq!(
            log.lines()
                .filter(|l| l.contains("rejected a") && l.contains(&format!("\"{name}\"")))
                .count(),
            1,
            "{name} is logged once: {log}"
        );
    }
    // The forged actor got the learner's messages with the real token and stopped.
    let (st, _) = forged.expect_exit(Duration::from_secs(15));
    assert!(!st.success(), "{}", forged.log());
    assert!(
        forged.log().contains("new session"),
        "the forged actor says why: {}",
        forged.log()
    );
    let (st, _) = actor.expect_exit(Duration::from_secs(15));
    assert!(st.success(), "{}", actor.log());
}

/// Replace the run's token file atomically (0600, as the learner writes it).
fn swap_token(path: &std::path::Path, text: &str) {
    use std::os::unix::fs::PermissionsExt;
    let tmp = path.with_extension("test-tmp");
    std::fs::write(&tmp, text).unwrap();
    std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(0o600)).unwrap();
    std::fs::rename(&tmp, path).unwrap();
}
