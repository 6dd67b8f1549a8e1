//! A run belongs to the user who starts it (issue 17, items 1 and 4): each user's runs live in
//! an owner-only runtime directory of their own; one another user planted is refused, naming
//! it; two users run the same run id at once; names pre-created in `/dev/shm` deny nothing;
//! another user's actor is told the run is not theirs and injects nothing.

use std::os::unix::fs::MetadataExt;
use std::path::Path;
use std::time::Duration;

use quadgain_protocol::message::run_key;
use quadgain_tests::*;

use crate::small_config;

/// The learner's summary line (its stdout) as JSON.
fn summary(out: &str) -> serde_json::Value {
    serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("summary {out:?}: {e}"))
}

#[test]
fn a_runtime_directory_planted_by_another_user_is_refused_and_nothing_is_written_through_it() {
    let Some(mallory) = OtherUser::create("plant") else {
        return;
    };
    let dir = temp_dir("planted");
    let victim = dir.join("victim");
    std::fs::write(&victim, "precious\n").unwrap();
    // Mallory makes root's runtime directory first, open to all, with links inside.
    let planted = format!("/tmp/qg-plant-{}", std::process::id());
    let _ = std::fs::remove_dir_all(&planted);
    let mut mk = std::process::Command::new("sh");
    mk.arg("-c").arg(format!(
        "mkdir -m 777 {planted} && ln -s {v} {planted}/domain.secret && chmod 777 {planted}",
        v = victim.display()
    ));
    mallory.command(&mut mk);
    assert!(mk.status().unwrap().success());
    assert_eq!(std::fs::metadata(&planted).unwrap().uid(), mallory.uid);

    let id = run_id("planted");
    let cfg = small_config(&dir, 256, 1, 2, "sync");
    let mut learner_c = learner_cmd(&id, &dir.join("run"), &["--config", cfg.to_str().unwrap()]);
    learner_c.env("QUADGAIN_RUNTIME_DIR", &planted);
    let mut learner = Proc::spawn("learner", &mut learner_c, &dir);
    let mut actor_c = actor_cmd(&id, &["--join-timeout-s", "2"]);
    actor_c.env("QUADGAIN_RUNTIME_DIR", &planted);
    let mut actor = Proc::spawn("actor", &mut actor_c, &dir);
    for p in [&mut learner, &mut actor] {
        let (st, _) = p.expect_exit(Duration::from_secs(20));
        assert!(
            !st.success(),
            "{} ran in a planted directory: {}",
            p.name,
            p.log()
        );
        let log = p.log();
        assert!(
            log.contains(&planted) && log.contains(&format!("owned by uid {}", mallory.uid)),
            "{} names the path and the problem: {log}",
            p.name
        );
    }
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious\n");
    let names: Vec<_> = std::fs::read_dir(&planted)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(names, vec!["domain.secret"], "nothing was added to it");
    std::fs::remove_dir_all(&planted).unwrap();
}

#[test]
fn two_users_run_one_run_id_at_once_and_another_users_actor_joins_neither() {
    let Some(bob) = OtherUser::create("own") else {
        return;
    };
    let dir = temp_dir("two-users");
    let cfg = small_config(&dir, 256, 1, 3, "sync");
    let cfg = cfg.to_str().unwrap();
    let id = run_id("two-users");
    // Bob pre-creates the shared-memory names the run id used to have (prefix = key bits) and
    // a guess of his own; under secret-derived names they deny nothing.
    let old_prefix = format!("qg{:012x}_", run_key(&id) >> 16);
    for suffix in ["node.0_10_0.global_mgmt", "x.dynamic_config"] {
        let mut touch = std::process::Command::new("touch");
        touch.arg(format!("/dev/shm/{old_prefix}{suffix}"));
        bob.command(&mut touch);
        assert!(touch.status().unwrap().success());
    }

    let root_run = dir.join("root-run");
    let mut root_learner = start_learner(&id, &root_run, Path::new(cfg), &dir);
    let bob_run = bob.own_dir(&dir, "bob-run");
    let mut bob_learner_c = learner_cmd(&id, &bob_run, &["--config", cfg]);
    bob.command(&mut bob_learner_c);
    let mut bob_learner = Proc::spawn("bob-learner", &mut bob_learner_c, &dir);
    assert!(
        bob_learner.wait_for_log("waiting for actors", Duration::from_secs(20)),
        "bob's learner of the same run id came up: {}",
        bob_learner.log()
    );
    // An id only root serves: bob's actor finds no run of his and is told why.
    let only_root = run_id("root-only");
    let mut root_only = start_learner(&only_root, &dir.join("root-only"), Path::new(cfg), &dir);
    let mut stray_c = actor_cmd(&only_root, &["--join-timeout-s", "2"]);
    bob.command(&mut stray_c);
    let mut stray = Proc::spawn("bob-stray-actor", &mut stray_c, &dir);
    let (st, _) = stray.expect_exit(Duration::from_secs(20));
    assert!(!st.success(), "{}", stray.log());
    assert!(
        stray
            .log()
            .contains(&format!("for this user (uid {}; runs are private", bob.uid)),
        "{}",
        stray.log()
    );

    let mut root_actor = Proc::spawn("root-actor", &mut actor_cmd(&id, &[]), &dir);
    let mut bob_actor_c = actor_cmd(&id, &[]);
    bob.command(&mut bob_actor_c);
    let mut bob_actor = Proc::spawn("bob-actor", &mut bob_actor_c, &dir);
    for (l, run) in [(&mut root_learner, &root_run), (&mut bob_learner, &bob_run)] {
        let (st, out) = l.expect_exit(Duration::from_secs(60));
        assert!(st.success(), "{}: {}", l.name, l.log());
        let s = summary(&out);
        assert_eq!(s["messages_rejected"], 0, "{}: {s}", l.name);
        assert_eq!(s["fragments_trained"], 3, "{}: {s}", l.name);
        assert_eq!(metrics(run).len(), 3, "{}", l.name);
    }
    for a in [&mut root_actor, &mut bob_actor] {
        let (st, _) = a.expect_exit(Duration::from_secs(15));
        assert!(st.success(), "{}: {}", a.name, a.log());
    }
    // Bob's run files and runtime directory are his, owner-only.
    let bob_rt = format!("/tmp/quadgain-{}", bob.uid);
    let meta = std::fs::symlink_metadata(&bob_rt).unwrap();
    assert_eq!((meta.uid(), meta.mode() & 0o777), (bob.uid, 0o700));
    // The root-only run saw nothing of bob: stop it.
    root_only.signal(libc::SIGINT);
    let (_, out) = root_only.expect_exit(Duration::from_secs(20));
    if !out.trim().is_empty() {
        assert_eq!(summary(&out)["messages_rejected"], 0);
    }
    for suffix in ["node.0_10_0.global_mgmt", "x.dynamic_config"] {
        let _ = std::fs::remove_file(format!("/dev/shm/{old_prefix}{suffix}"));
    }
}
