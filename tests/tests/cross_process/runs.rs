//! Whole runs: a short run's policy version rises and its checkpoint is selected; the same sync
//! run twice is bit-identical.

use std::time::Duration;

use quadgain_tests::*;

use crate::small_config;

/// A short run: its temporary directory (kept alive by the caller), run directory and summary.
fn short_run(tag: &str) -> (TestDir, std::path::PathBuf, serde_json::Value) {
    let dir = temp_dir(tag);
    let run = dir.join("run");
    let cfg = small_config(&dir, 512, 3, 5, "sync");
    // These runs assert that every update trains on all three actors: on a loaded machine an
    // actor can start more than small_config's 1 s join grace after the others (a CI run saw
    // a first update with two actors, then six updates), so give them 20 s to join.
    let text = std::fs::read_to_string(&cfg).expect("small_config wrote it");
    assert_eq!(text.matches("join_grace_s = 1.0").count(), 1, "{text}");
    std::fs::write(
        &cfg,
        text.replace("join_grace_s = 1.0", "join_grace_s = 20.0"),
    )
    .expect("temp dir is writable");
    let id = run_id(tag);
    let (mut learner, mut actors) =
        start_run(&id, &run, &dir, &["--config", cfg.to_str().unwrap()], 3);
    let (st, out) = learner.expect_exit(Duration::from_secs(90));
    assert!(st.success(), "learner failed: {}", learner.log());
    expect_actors_exit_cleanly(&mut actors, Duration::from_secs(15));
    let summary: serde_json::Value =
        serde_json::from_str(out.trim()).expect("the learner prints its summary as JSON");
    (dir, run, summary)
}

#[test]
fn a_short_run_with_three_actors_completes_and_its_policy_version_rises() {
    let (_dir, run, summary) = short_run("short");
    let ledger = assert_ledger_balanced(&summary, 0);
    assert_eq!(
        ledger["trained"],
        5 * 3,
        "every update trained on all three actors"
    );
    assert_eq!(summary["updates"], 5);
    assert_eq!(summary["env_steps"], 5 * 3 * 512);
    assert_eq!(summary["messages_rejected"], 0);
    assert_eq!(summary["fragments_accepted"], 15);
    let m = metrics(&run);
    let versions: Vec<u64> = m
        .iter()
        .map(|l| l["policy_version"].as_u64().unwrap())
        .collect();
    assert_eq!(versions, vec![1, 2, 3, 4, 5]);
    for l in &m {
        assert_eq!(
            l["samples"],
            3 * 512,
            "every update trains on all three actors"
        );
        assert_eq!(l["actors_alive"], 3);
        assert_eq!(
            l["policy_lag_mean"], 0.0,
            "sync mode trains on the newest policy only"
        );
    }
    assert!(run.join("checkpoints/latest.ckpt").exists());
    assert!(run.join("config.toml").exists());
}

/// `quadgain-select` on a real run's checkpoints: update-0004 and the final latest.ckpt (update
/// 5) are the candidates, the choice follows the rule over the scores it reports, the saved
/// `selected.ckpt` is the chosen file byte for byte, and one or two threads give the same
/// selection.
#[test]
fn a_runs_checkpoint_is_selected_by_the_rule_on_its_scores_whatever_the_threads() {
    let (_dir, run, _) = short_run("select");
    let select = |threads: &str| {
        let mut cmd = std::process::Command::new(bin("quadgain-select"));
        cmd.arg(&run).args([
            "--from-update",
            "0",
            "--episodes",
            "2",
            "--validation-seeds",
            "1",
            "--threads",
            threads,
        ]);
        let (st, out, log) =
            run_with_timeout("quadgain-select", &mut cmd, &run, Duration::from_secs(120));
        assert!(st.success(), "quadgain-select failed: {log}");
        assert!(out.contains("chosen: update"), "{out}");
        std::fs::read_to_string(run.join("selection.json")).expect("selection.json is written")
    };
    let one = select("1");
    assert_eq!(one, select("2"), "the selection depends on the threads");
    let sel: serde_json::Value = serde_json::from_str(&one).expect("selection.json is JSON");
    let cands = sel["candidates"].as_array().expect("candidates");
    let updates: Vec<u64> = cands
        .iter()
        .map(|c| c["update"].as_u64().unwrap())
        .collect();
    assert_eq!(
        updates,
        [4, 5],
        "update-0004.ckpt, then latest.ckpt (update 5)"
    );
    // The rule, recomputed from the reported scores: eligible = no divergence and a finite
    // objective; the lowest objective among them, ties to the later update.
    let eligible: Vec<(usize, f64)> = cands
        .iter()
        .enumerate()
        .filter(|(_, c)| c["diverged"] == 0 && c["objective"].is_number())
        .map(|(i, c)| (i, c["objective"].as_f64().unwrap()))
        .collect();
    assert!(!eligible.is_empty(), "an early paper policy is safe: {one}");
    let best = eligible
        .iter()
        .fold(eligible[0], |b, &(i, o)| if o <= b.1 { (i, o) } else { b });
    assert_eq!(sel["chosen"].as_u64().unwrap() as usize, best.0, "{one}");
    assert_eq!(sel["safe"], true);
    let chosen = cands[best.0]["path"].as_str().unwrap();
    assert_eq!(
        std::fs::read(run.join("checkpoints/selected.ckpt")).unwrap(),
        std::fs::read(chosen).unwrap(),
        "selected.ckpt is a copy of the chosen checkpoint"
    );
}

#[test]
fn the_same_sync_run_twice_is_bit_identical() {
    let (_da, a, _) = short_run("repro-a");
    let (_db, b, _) = short_run("repro-b");
    let ca = std::fs::read(a.join("checkpoints/latest.ckpt")).unwrap();
    let cb = std::fs::read(b.join("checkpoints/latest.ckpt")).unwrap();
    assert!(
        ca == cb,
        "checkpoints differ between two runs with the same seed"
    );
    assert_eq!(
        metrics_without_timings(&a),
        metrics_without_timings(&b),
        "metrics differ (timings aside)"
    );
}

#[test]
fn a_sync_service_run_equals_the_in_process_reference_bit_for_bit() {
    // Three actor processes × 1 env over iceoryx2 against the single-process loop of the
    // learner crate with 3 envs: same seeds, same rollouts, same assembly, same updates.
    let dir = temp_dir("equiv");
    let run = dir.join("run");
    let cfg_path = small_config(&dir, 512, 3, 4, "sync");
    let id = run_id("equiv");
    let (mut learner, _actors) = start_run(
        &id,
        &run,
        &dir,
        &["--config", cfg_path.to_str().unwrap(), "--seed", "3"],
        3,
    );
    let (st, _) = learner.expect_exit(Duration::from_secs(90));
    assert!(st.success(), "learner: {}", learner.log());
    let service =
        quadgain_protocol::checkpoint::Checkpoint::load(&run.join("checkpoints/latest.ckpt"))
            .expect("the run's final checkpoint loads");

    let mut cfg = quadgain_learner::run_config::RunConfig::load(&cfg_path)
        .unwrap()
        .ppo;
    cfg.seed = 3;
    let mut reference = quadgain_study::InprocTrainer::new(cfg).unwrap();
    reference.run(|_| {});
    assert_eq!(
        reference.ppo().policy_version(),
        service.header.policy_version
    );
    assert_eq!(reference.env_steps(), service.header.env_steps);
    let differing = service
        .params
        .iter()
        .zip(reference.ppo().params())
        .filter(|(a, b)| a.to_bits() != b.to_bits())
        .count();
    assert_eq!(
        differing,
        0,
        "{differing} of {} parameters differ",
        service.params.len()
    );
}

#[test]
fn an_async_run_trains_on_samples_at_most_one_version_old() {
    let dir = temp_dir("async");
    let run = dir.join("run");
    let cfg = small_config(&dir, 512, 2, 8, "async");
    let id = run_id("async");
    let (mut learner, mut actors) =
        start_run(&id, &run, &dir, &["--config", cfg.to_str().unwrap()], 2);
    let (st, out) = learner.expect_exit(Duration::from_secs(90));
    assert!(st.success(), "learner: {}", learner.log());
    let summary: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(summary["updates"], 8);
    let lags: Vec<f64> = metrics(&run)
        .iter()
        .map(|l| l["policy_lag_mean"].as_f64().unwrap())
        .collect();
    assert_eq!(
        lags[0], 0.0,
        "the first update trains on the initial policy's samples"
    );
    assert!(
        lags.iter().all(|&l| l <= 1.0),
        "never more than one version old: {lags:?}"
    );
    assert!(
        lags.iter().any(|&l| l > 0.0),
        "actors collect during updates, so some samples are one version old: {lags:?}"
    );
    expect_actors_exit_cleanly(&mut actors, Duration::from_secs(15));
}

#[test]
fn ctrl_c_leaves_a_resumable_checkpoint_and_resume_reaches_the_same_total() {
    let dir = temp_dir("resume");
    let run = dir.join("run");
    let cfg = small_config(&dir, 512, 3, 400, "sync");
    let mut first = Proc::spawn(
        "run-local",
        deploy_script("run-local.sh")
            .arg("--config")
            .arg(&cfg)
            .arg("--run-dir")
            .arg(&run)
            .arg("--no-eval"),
        &dir,
    );
    assert!(
        wait_until(Duration::from_secs(120), || metrics(&run).len() >= 3),
        "no updates: {}",
        first.log()
    );
    first.signal(libc::SIGINT);
    let (st, _) = first.expect_exit(Duration::from_secs(30));
    assert_eq!(st.code(), Some(130), "interrupted: {}", first.log());
    assert!(
        first.log().contains("--resume"),
        "says how to resume: {}",
        first.log()
    );
    let ckpt =
        quadgain_protocol::checkpoint::Checkpoint::load(&run.join("checkpoints/latest.ckpt"))
            .expect("the checkpoint left by Ctrl-C loads");
    let done = ckpt.header.update_index;
    assert!(
        (3..400).contains(&done),
        "stopped mid-run after {done} updates"
    );
    let lines_before = metrics(&run).len() as u64;
    assert!(
        lines_before <= done + 1 && lines_before >= done,
        "at most the update in progress is lost: {lines_before} lines, {done} checkpointed"
    );

    let mut second = Proc::spawn(
        "run-local-resume",
        deploy_script("run-local.sh")
            .arg("--resume")
            .arg(&run)
            .arg("--no-eval"),
        &dir,
    );
    let (st, _) = second.expect_exit(Duration::from_secs(300));
    assert!(st.success(), "resume: {}", second.log());
    let m = metrics(&run);
    let last = m.last().unwrap();
    assert_eq!(last["update"], 400);
    assert_eq!(
        last["env_steps"],
        400 * 3 * 512,
        "the same total as planned"
    );
    let resumed_first = m
        .iter()
        .map(|l| l["update"].as_u64().unwrap())
        .find(|&u| u == done + 1);
    assert!(
        resumed_first.is_some(),
        "resume continues at update {}",
        done + 1
    );
}

#[test]
fn bad_flags_and_config_values_name_the_key_and_the_allowed_range() {
    let dir = temp_dir("badcfg");
    let cases: [(&[&str], &str, &str); 6] = [
        (
            &["--envs-per-actor", "0"],
            "run.envs_per_actor = 0",
            "1..=32",
        ),
        (&["--actors", "65"], "run.actors = 65", "0..=64"),
        (&["--mode", "fast"], "fast", "sync, async"),
        (&["--all"], "--all is an option", "--clean"),
        // config.toml must hold the seed: TOML's integers end at i64::MAX (it used to panic).
        (
            &["--seed", "18446744073709551615"],
            "ppo.seed = 18446744073709551615",
            "0..=9223372036854775807",
        ),
        // --clean starts no run: a run's flag beside it is refused, not ignored.
        (
            &["--clean", "--steps", "5"],
            "--clean",
            "cannot be used with",
        ),
    ];
    for (args, key, range) in cases {
        let out = deploy_script("run-local.sh")
            .args(args)
            .arg("--run-dir")
            .arg(dir.join("never"))
            .output()
            .expect("run-local.sh runs");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(key) && err.contains(range), "{args:?}: {err}");
    }
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[ppo]\nlearnin_rate = 0.1\n").unwrap();
    let out = deploy_script("run-local.sh")
        .arg("--config")
        .arg(&bad)
        .output()
        .expect("run-local.sh runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("learnin_rate") && err.contains("bad.toml"),
        "{err}"
    );
    assert!(
        !dir.join("never").exists(),
        "nothing is started on a bad config"
    );
}

/// Issue 17 (a, b): a run killed with SIGKILL (launcher, learner and actor at once) leaves no
/// lock behind, so `--resume` continues it; flags that would change the resumed run are refused
/// by name (exit 2) and change no file; `--actors 0` (same batch shape, actors by hand) is
/// applied and recorded in config.toml and launches.jsonl; and `--resume` of the finished run
/// says so, exits 0 and changes no file (bytes and mtimes).
#[test]
fn a_killed_run_resumes_conflicting_flags_are_refused_and_a_finished_run_is_left_alone() {
    let dir = temp_dir("resume-flags");
    let run = dir.join("run");
    let run_s = run.to_str().unwrap();
    let cfg = small_config(&dir, 512, 1, 150, "sync");
    let id = run_id("resume-flags");
    let mut first = Proc::spawn(
        "first",
        &mut launcher_cmd(&[
            "--config",
            cfg.to_str().unwrap(),
            "--run-dir",
            run_s,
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
        wait_until(Duration::from_secs(60), || metrics(&run).len() >= 2),
        "no updates: {}",
        first.log()
    );
    stop_or_continue(&actor, true);
    first.kill();
    assert!(
        wait_until(Duration::from_secs(10), || find_pids(&[&*id]).is_empty()),
        "every process of the run is gone"
    );
    let done =
        quadgain_protocol::checkpoint::Checkpoint::load(&run.join("checkpoints/latest.ckpt"))
            .expect("a checkpoint before the kill")
            .header
            .update_index;
    assert!(done < 150, "killed mid-run, after {done} updates");

    let refused: [(&[&str], &str); 3] = [
        (
            &["--seed", "5"],
            "--seed 5 conflicts with the resumed run's ppo.seed = 0",
        ),
        (
            &["--actors", "1", "--mode", "async"],
            "--mode async conflicts with the resumed run's run.mode = sync",
        ),
        (
            &["--actors", "2"],
            "--actors 2 conflicts with the resumed run's ppo.n_envs = 1",
        ),
    ];
    for (flags, says) in refused {
        let before = snapshot(&run);
        let mut args = vec!["--resume", run_s, "--run-id", &id, "--no-eval"];
        args.extend_from_slice(flags);
        let (st, _, log) = run_with_timeout(
            "refused",
            &mut launcher_cmd(&args),
            &dir,
            Duration::from_secs(20),
        );
        assert_eq!(st.code(), Some(2), "{flags:?}: {log}");
        assert!(log.contains(says), "{flags:?}: {log}");
        assert!(snapshot(&run) == before, "{flags:?} changed the run dir");
    }

    // Resumed with its actor started by hand (--actors 0 keeps ppo.n_envs = 1).
    let mut second = Proc::spawn(
        "second",
        &mut launcher_cmd(&[
            "--resume",
            run_s,
            "--run-id",
            &id,
            "--actors",
            "0",
            "--seed",
            "0",
            "--no-eval",
        ]),
        &dir,
    );
    assert!(
        second.wait_for_log("waiting for actors", Duration::from_secs(20)),
        "{}",
        second.log()
    );
    let mut hand = Proc::spawn(
        "hand-actor",
        &mut actor_cmd(&id, &["--actor-id", "0"]),
        &dir,
    );
    let (st, _) = second.expect_exit(Duration::from_secs(120));
    assert!(st.success(), "the killed run resumes: {}", second.log());
    let (st, _) = hand.expect_exit(Duration::from_secs(15));
    assert!(st.success(), "{}", hand.log());
    let m = metrics(&run);
    assert_eq!(m.last().unwrap()["update"], 150, "{}", second.log());
    let saved = quadgain_learner::run_config::RunConfig::load(&run.join("config.toml")).unwrap();
    assert_eq!((saved.run.actors, saved.ppo.n_envs), (0, 1), "applied");
    let launches: Vec<serde_json::Value> = std::fs::read_to_string(run.join("launches.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(launches.len(), 2, "{launches:?}");
    assert_eq!(launches[0]["launch"], "start");
    assert_eq!(launches[1]["launch"], "resume");
    assert_eq!(launches[1]["from_update"], done);
    assert_eq!(
        launches[1]["changed"]["run.actors"],
        serde_json::json!({"from": "1", "to": "0"})
    );
    assert!(
        !std::fs::read_to_string(run.join("logs/actor-0.log"))
            .unwrap()
            .is_empty(),
        "the first incarnation's actor log is kept"
    );

    // Finished: --resume says so and changes nothing (an equal --seed is no conflict).
    let before = snapshot(&run);
    std::thread::sleep(Duration::from_millis(20));
    for extra in [&[][..], &["--seed", "0"][..]] {
        let mut args = vec!["--resume", run_s, "--run-id", &id];
        args.extend_from_slice(extra);
        let (st, _, log) = run_with_timeout(
            "finished",
            &mut launcher_cmd(&args),
            &dir,
            Duration::from_secs(20),
        );
        assert_eq!(st.code(), Some(0), "{log}");
        assert!(
            log.contains("is already complete") && log.contains("nothing changed"),
            "{log}"
        );
        assert!(
            snapshot(&run) == before,
            "--resume of a finished run changed files"
        );
    }
    // The learner alone, resumed without --config, continues the run's saved configuration:
    // finished, it changes nothing (it used to train on to the defaults' total and rewrite
    // config.toml).
    let (st, _, log) = run_with_timeout(
        "finished-learner",
        &mut learner_cmd(&id, &run, &["--resume"]),
        &dir,
        Duration::from_secs(20),
    );
    assert_eq!(st.code(), Some(0), "{log}");
    assert!(log.contains("already complete"), "{log}");
    // Every file but run.lock, where each holder of the directory writes its pid.
    let data = |d: &std::path::Path| {
        let mut s = snapshot(d);
        s.remove(&d.join(quadgain_protocol::run_dir::RUN_LOCK));
        s
    };
    let mut before = before;
    before.remove(&run.join(quadgain_protocol::run_dir::RUN_LOCK));
    assert!(data(&run) == before, "the learner's --resume changed files");
    // Its latest.ckpt lost, a run whose files record updates is refused, exit 2, with nothing
    // changed: started again from update 0, its updates would be overwritten.
    let lost = dir.join("lost");
    let cp = std::process::Command::new("cp")
        .arg("-a")
        .arg(&run)
        .arg(&lost)
        .status()
        .expect("cp runs");
    assert!(cp.success());
    std::fs::remove_file(lost.join("checkpoints/latest.ckpt")).expect("the copy has one");
    let lost_before = data(&lost);
    let lost_s = lost.to_str().expect("test paths are UTF-8");
    let lost_id = run_id("lost-ckpt");
    for (what, mut cmd) in [
        (
            "launcher",
            launcher_cmd(&["--resume", lost_s, "--run-id", &lost_id]),
        ),
        ("learner", learner_cmd(&lost_id, &lost, &["--resume"])),
    ] {
        let (st, _, log) = run_with_timeout(what, &mut cmd, &dir, Duration::from_secs(20));
        assert_eq!(st.code(), Some(2), "{what}: {log}");
        assert!(
            log.contains("latest.ckpt is missing, but the run records 150 update(s)"),
            "{what}: {log}"
        );
        assert!(data(&lost) == lost_before, "{what} changed the run");
    }
    // A stop after the last update leaves the run's domain with its session token (no sweep
    // without --all takes it): the resume that finds the run complete removes the domain. It
    // never touches another run's, named by --run-id: that one may be unfinished.
    use quadgain_protocol::transport::{RunDomain, create_session_token};
    let own = RunDomain::new(&id).expect("a test id is valid");
    create_session_token(&own).expect("the test owns the run's domain");
    let other_id = run_id("finished-other");
    let other = RunDomain::new(&other_id).expect("a test id is valid");
    create_session_token(&other).expect("the test owns that domain");
    for (ids, gone) in [(&other_id, false), (&id, true)] {
        let (st, _, log) = run_with_timeout(
            "finished-again",
            &mut launcher_cmd(&["--resume", run_s, "--run-id", ids]),
            &dir,
            Duration::from_secs(20),
        );
        assert_eq!(st.code(), Some(0), "{log}");
        assert_eq!(
            !own.session_token_path().exists(),
            gone,
            "--run-id {ids}: {log}"
        );
        assert!(
            other.session_token_path().exists(),
            "--run-id {ids} removed another run's domain: {log}"
        );
    }
}

/// Issue 17 (b): `--actors 1 --mode async` runs what it prints: one actor, async, one env per
/// update — in the launcher's line, in config.toml and in the learner.
#[test]
fn one_async_actor_runs_what_is_printed_and_recorded() {
    let dir = temp_dir("async-one");
    let run = dir.join("run");
    let cfg = small_config(&dir, 256, 3, 4, "sync");
    let id = run_id("async-one");
    let (st, _, log) = run_with_timeout(
        "launch",
        &mut launcher_cmd(&[
            "--config",
            cfg.to_str().unwrap(),
            "--run-dir",
            run.to_str().unwrap(),
            "--run-id",
            &id,
            "--actors",
            "1",
            "--mode",
            "async",
            "--no-eval",
        ]),
        &dir,
        Duration::from_secs(120),
    );
    assert!(st.success(), "{log}");
    assert!(log.contains("1 actor(s) × 1 env(s), Async mode"), "{log}");
    assert!(log.contains("mode=Async"), "the learner runs async: {log}");
    let saved = quadgain_learner::run_config::RunConfig::load(&run.join("config.toml")).unwrap();
    assert_eq!(saved.run.mode, quadgain_learner::run_config::Mode::Async);
    assert_eq!((saved.run.actors, saved.ppo.n_envs), (1, 1));
    let m = metrics(&run);
    assert!(!m.is_empty());
    assert!(
        m.iter().all(|l| l["samples"] == 256),
        "one env per update: {m:?}"
    );
}

/// A run whose stderr reader goes away (`quadgain-run … 2>&1 | head -1`) trains to its end: a
/// closed stderr loses the log lines, not the run (the learner's time breakdown and the
/// launcher's lines used to panic on EPIPE, the learner before it wrote summary.json).
#[test]
fn a_run_whose_stderr_is_closed_still_trains_to_its_end() {
    use std::io::BufRead;
    use std::os::unix::process::CommandExt;
    let dir = temp_dir("closed-stderr");
    let cfg = small_config(&dir, 256, 3, 3, "sync");
    let run = dir.join("run");
    let id = run_id("closed-stderr");
    let mut child = launcher_cmd(&[
        "--run-id",
        &id,
        "--config",
        cfg.to_str().expect("test paths are UTF-8"),
        "--run-dir",
        run.to_str().expect("test paths are UTF-8"),
        "--no-eval",
    ])
    .stdout(std::process::Stdio::null())
    .stderr(std::process::Stdio::piped())
    .process_group(0)
    .spawn()
    .expect("the launcher starts");
    let mut first = String::new();
    std::io::BufReader::new(child.stderr.take().expect("stderr is piped"))
        .read_line(&mut first)
        .expect("the launcher writes a line");
    // The reader (and with it the pipe's only read end) is dropped here.
    assert!(first.starts_with("quadgain: run "), "{first}");
    let exited = wait_until(Duration::from_secs(60), || {
        matches!(child.try_wait(), Ok(Some(_)))
    });
    if !exited {
        // SAFETY: kill(2) of the launcher's own process group, which this test made.
        unsafe {
            libc::kill(-(child.id() as libc::pid_t), libc::SIGKILL);
        }
        let _ = child.wait();
        panic!("the launcher did not end within 60 s");
    }
    let st = child.wait().expect("the launcher was reaped");
    assert!(st.success(), "exit {st:?}");
    assert_eq!(metrics(&run).len(), 3, "every update");
    let layout = quadgain_protocol::run_dir::RunDir::new(&run);
    assert!(layout.summary().is_file(), "the learner wrote its summary");
}
