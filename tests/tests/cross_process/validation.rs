//! A test publisher's malformed and foreign-run messages reach the real learner and are
//! rejected and counted per reason; the run completes regardless.

use std::time::Duration;

use quadgain_protocol::message::*;
use quadgain_protocol::transport::{ActorPorts, RunDomain};
use quadgain_tests::*;

use crate::small_config;

#[test]
fn malformed_and_foreign_messages_are_rejected_and_counted() {
    let dir = temp_dir("malformed");
    let run = dir.join("run");
    let cfg = small_config(&dir, 256, 1, 3, "sync");
    let id = run_id("malformed");
    let mut learner = Proc::spawn(
        "learner",
        &mut learner_cmd(&id, &run, &["--config", cfg.to_str().unwrap()]),
        &dir,
    );
    // The learner's subscribers exist once it logs that it is ready (its services appear a
    // moment earlier; a real actor only sends after the learner's control message).
    assert!(
        learner.wait_for_log("waiting for actors", Duration::from_secs(20)),
        "learner did not come up: {}",
        learner.log()
    );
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
    // The learner's buffer holds 4 fragments per sender and a full buffer refuses (send
    // returns 0 rather than dropping silently): pace the sends until each is delivered.
    let send = |edit: &dyn Fn(&mut FragmentHeader, &mut [StepRecord]), n: usize| {
        let delivered = wait_until(Duration::from_secs(5), || {
            let mut s = publisher.loan_slice(n).unwrap();
            let mut h = FragmentHeader {
                msg: MsgHeader::new(MAGIC_FRAGMENT, key, 63, 0, 0),
                n_envs: 1,
                n_steps: 256,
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
    // A foreign membership message.
    let m = MemberMsg {
        msg: MsgHeader::new(MAGIC_MEMBER, key ^ 2, 63, 0, 0),
        kind: member_kind::JOIN,
        n_envs: 1,
        pid: 1,
        reserved: 0,
    };
    ports.members.send_copy(m).unwrap();
    ports.wake_learner.notify().unwrap();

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
    assert_eq!(r["unknown_sender"], 1, "{s}");
    assert_eq!(s["messages_rejected"], 9);
    assert_eq!(s["updates"], 3);
    assert!(
        learner.log().matches("rejected a fragment").count() == 7,
        "each kind is logged once: {}",
        learner.log()
    );
    let (st, _) = actor.expect_exit(Duration::from_secs(15));
    assert!(st.success(), "{}", actor.log());
}
