//! One learner per run id: a second learner started for a live run refuses at once and touches
//! nothing of it (it used to replace the live run's session token and remove its actors'
//! sampler positions, so the first learner then rejected its own actors).

use std::time::Duration;

use quadgain_protocol::transport::{RunDomain, read_session_token};
use quadgain_tests::*;

use crate::small_config;

#[test]
fn a_second_learner_of_a_live_run_refuses_and_touches_nothing() {
    let dir = temp_dir("exclusive");
    let run = dir.join("run");
    let cfg = small_config(&dir, 256, 1, 3, "sync");
    let id = run_id("exclusive");
    let mut learner = start_learner(&id, &run, &cfg, &dir);
    let domain = RunDomain::new(&id).unwrap();
    let token = read_session_token(&domain).expect("the live learner's token");

    for extra in [&[][..], &["--resume"][..]] {
        let second_dir = dir.join("second");
        let mut args = vec!["--config", cfg.to_str().unwrap()];
        args.extend_from_slice(extra);
        let target = if extra.is_empty() { &second_dir } else { &run };
        let mut second = Proc::spawn("second", &mut learner_cmd(&id, target, &args), &dir);
        let (st, _) = second.expect_exit(Duration::from_secs(20));
        assert!(!st.success(), "{}", second.log());
        assert!(
            second
                .log()
                .contains("is already served by a live learner (pid ")
                && second.log().contains("touched nothing"),
            "says why: {}",
            second.log()
        );
        assert!(
            !second_dir.join("config.toml").exists(),
            "the refused learner wrote nothing"
        );
        assert_eq!(
            read_session_token(&domain).ok(),
            Some(token),
            "the live run's session token is untouched"
        );
    }

    let mut actor = Proc::spawn("actor", &mut actor_cmd(&id, &["--actor-id", "0"]), &dir);
    let (st, out) = learner.expect_exit(Duration::from_secs(60));
    assert!(st.success(), "learner: {}", learner.log());
    let s: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(s["updates"], 3, "{s}");
    assert_eq!(s["fragments_trained"], 3, "{s}");
    assert_eq!(
        s["messages_rejected"], 0,
        "its actor was never rejected: {s}"
    );
    assert_eq!(
        metrics(&run).len(),
        3,
        "metrics.jsonl holds every update once"
    );
    let (st, _) = actor.expect_exit(Duration::from_secs(15));
    assert!(st.success(), "{}", actor.log());
}

#[test]
fn a_learner_that_fails_before_its_services_leaves_no_lock_behind() {
    let dir = temp_dir("lockless");
    let id = run_id("lockless");
    let empty = dir.join("empty");
    let mut learner = Proc::spawn(
        "learner",
        &mut learner_cmd(&id, &empty, &["--resume"]),
        &dir,
    );
    let (st, _) = learner.expect_exit(Duration::from_secs(20));
    assert!(!st.success(), "nothing to resume: {}", learner.log());
    assert!(learner.log().contains("no checkpoint"), "{}", learner.log());
    let root = RunDomain::new(&id).unwrap().root_dir();
    assert!(
        !root.exists(),
        "{} stays behind: {:?}",
        root.display(),
        std::fs::read_dir(&root).map(|d| d.flatten().map(|e| e.file_name()).collect::<Vec<_>>())
    );
}
