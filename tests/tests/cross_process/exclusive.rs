//! One learner per run id: a second learner started for a live run refuses at once and touches
//! nothing of it (it used to replace the live run's session token and remove its actors'
//! sampler positions, so the first learner then rejected its own actors).

use std::process::Command;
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

/// A launched run (1 actor, sync, 60 updates) held mid-way: its actor is SIGSTOPped, so nothing
/// in its directory moves while a test tries to start into it. Dropping it kills the run.
struct HeldRun {
    dir: TestDir,
    run: std::path::PathBuf,
    cfg: std::path::PathBuf,
    id: TestRunId,
    first: Proc,
}

impl HeldRun {
    fn start(tag: &str) -> HeldRun {
        let dir = temp_dir(tag);
        let run = dir.join("run");
        let cfg = small_config(&dir, 512, 1, 60, "sync");
        let id = run_id(tag);
        let first = Proc::spawn(
            "first",
            &mut launcher_cmd(&[
                "--config",
                cfg.to_str().unwrap(),
                "--run-dir",
                run.to_str().unwrap(),
                "--run-id",
                &id,
                "--actors",
                "1",
                "--no-eval",
            ]),
            &dir,
        );
        let actor = ["quadgain-actor", &format!("--run-id {} ", &*id)];
        assert!(
            wait_until(Duration::from_secs(30), || !find_pids(&actor).is_empty()),
            "no actor: {}",
            first.log()
        );
        assert_eq!(stop_or_continue(&actor, true), 1);
        HeldRun {
            dir,
            run,
            cfg,
            id,
            first,
        }
    }
}

/// Issue 17 (a): a second `quadgain-run` (new run or `--resume`) or a learner on its own, into a
/// run directory a live run uses, is refused naming the live launcher's pid and changes no
/// byte there (config.toml, the actor log, run.lock); the first run then completes.
#[test]
fn a_second_run_into_a_live_run_dir_is_refused_naming_the_pid_and_touches_nothing() {
    let held = HeldRun::start("rundir-live");
    let (dir, run, id, cfg) = (&held.dir, &held.run, &held.id, &held.cfg);
    let (run_s, cfg_s) = (run.to_str().unwrap(), cfg.to_str().unwrap());
    let mut first = held.first;
    let actor = ["quadgain-actor", &format!("--run-id {} ", &**id)];
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        first.wait_timeout(Duration::ZERO).is_none(),
        "{}",
        first.log()
    );
    let before = snapshot(run);
    assert!(
        before.contains_key(&run.join("logs/actor-0.log")),
        "{before:?}"
    );
    let pid = format!("(pid {})", first.pid());

    let other_id = run_id("rundir-other");
    let attempts: [(&str, Command); 3] = [
        (
            "second-start",
            launcher_cmd(&[
                "--config",
                cfg_s,
                "--run-dir",
                run_s,
                "--seed",
                "5",
                "--no-eval",
            ]),
        ),
        (
            "second-resume",
            launcher_cmd(&["--resume", run_s, "--run-id", id, "--no-eval"]),
        ),
        (
            "second-learner",
            learner_cmd(&other_id, run, &["--config", cfg_s]),
        ),
    ];
    for (name, mut cmd) in attempts {
        let (st, _, log) = run_with_timeout(name, &mut cmd, dir, Duration::from_secs(20));
        assert!(!st.success(), "{name}: {log}");
        if name != "second-learner" {
            assert_eq!(st.code(), Some(2), "{name}: {log}");
        }
        assert!(
            log.contains("is in use by a live run") && log.contains(&pid),
            "{name} names the live run's pid {pid}: {log}"
        );
        assert!(log.contains("touched"), "{name}: {log}");
        assert!(
            snapshot(run) == before,
            "{name} changed the live run's directory"
        );
    }
    // The live run's id in another directory: refused before that directory gets a config.toml
    // (it used to fail with exit 1 once its learner met the live one's lock, leaving a
    // directory that "already holds a run").
    let elsewhere = dir.join("elsewhere");
    let elsewhere_s = elsewhere.to_str().expect("test paths are UTF-8");
    let (st, _, log) = run_with_timeout(
        "same-id",
        &mut launcher_cmd(&["--config", cfg_s, "--run-dir", elsewhere_s, "--run-id", id]),
        dir,
        Duration::from_secs(20),
    );
    assert_eq!(st.code(), Some(2), "{log}");
    assert!(
        log.contains(&format!("run id {} is in use by a live run", &**id)),
        "{log}"
    );
    let layout = quadgain_protocol::run_dir::RunDir::new(&elsewhere);
    assert_eq!(
        layout.existing_run_file(),
        None,
        "nothing of a run was written"
    );
    assert!(
        snapshot(run) == before,
        "the live run's directory is as it was"
    );

    assert_eq!(stop_or_continue(&actor, false), 1);
    let (st, _) = first.expect_exit(Duration::from_secs(120));
    assert!(st.success(), "the first run completes: {}", first.log());
    let m = metrics(run);
    assert_eq!(m.len(), 60, "every update of the first run, once");
    assert_eq!(
        std::fs::read(run.join("config.toml")).unwrap(),
        before[&run.join("config.toml")].0,
        "config.toml is the first run's"
    );
}

/// Issue 17 (a): a run directory that holds a run without a checkpoint yet (here only its
/// config.toml) is "already a run": a new start is refused and writes nothing there.
#[test]
fn a_run_dir_with_a_config_but_no_checkpoint_already_holds_a_run() {
    let dir = temp_dir("rundir-nockpt");
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join("config.toml"), "[ppo]\nseed = 1\n").unwrap();
    let cfg = small_config(&dir, 256, 1, 2, "sync");
    let (st, _, log) = run_with_timeout(
        "start",
        &mut launcher_cmd(&[
            "--config",
            cfg.to_str().unwrap(),
            "--run-dir",
            run.to_str().unwrap(),
            "--no-eval",
        ]),
        &dir,
        Duration::from_secs(20),
    );
    assert_eq!(st.code(), Some(2), "{log}");
    assert!(
        log.contains("already holds a run") && log.contains("config.toml exists"),
        "{log}"
    );
    assert_eq!(
        std::fs::read_to_string(run.join("config.toml")).unwrap(),
        "[ppo]\nseed = 1\n"
    );
    assert!(!run.join("logs").exists() && !run.join("metrics.jsonl").exists());
    // A learner started on its own is refused the same way.
    let id = run_id("rundir-nockpt");
    let (st, _, log) = run_with_timeout(
        "learner",
        &mut learner_cmd(&id, &run, &["--config", cfg.to_str().unwrap()]),
        &dir,
        Duration::from_secs(20),
    );
    assert!(!st.success(), "{log}");
    assert!(log.contains("already holds a run"), "{log}");
    assert_eq!(
        std::fs::read_to_string(run.join("config.toml")).unwrap(),
        "[ppo]\nseed = 1\n"
    );
}

/// Issue 17 (a): the run directory's lock lives as long as either the launcher or its learner:
/// with the launcher SIGKILLed alone, the learner it handed the lock to still holds it, and a
/// second start is refused naming the learner's pid.
#[test]
fn the_run_dir_lock_outlives_a_launcher_killed_alone() {
    let held = HeldRun::start("rundir-orphan");
    let (dir, run, id, cfg) = (&held.dir, &held.run, &held.id, &held.cfg);
    let (run_s, cfg_s) = (run.to_str().unwrap(), cfg.to_str().unwrap());
    let mut first = held.first;
    let learner = find_pids(&["quadgain-learner", &format!("--run-id {} ", id)]);
    assert_eq!(learner.len(), 1, "{}", first.log());
    first.signal(libc::SIGKILL);
    assert!(first.wait_timeout(Duration::from_secs(10)).is_some());
    let (st, _, log) = run_with_timeout(
        "second",
        &mut launcher_cmd(&["--config", cfg_s, "--run-dir", run_s, "--no-eval"]),
        dir,
        Duration::from_secs(20),
    );
    assert_eq!(st.code(), Some(2), "{log}");
    assert!(
        log.contains(&format!("is in use by a live run (pid {})", learner[0])),
        "names the learner that still holds the lock: {log}"
    );
    // The rest of the run (same process group) goes with `first` when it drops.
}
