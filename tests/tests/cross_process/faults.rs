//! Membership and faults: a killed actor does not stop the run; an idle learner costs no CPU
//! and a late actor completes the run; a dead learner ends its actors.

use std::time::Duration;

use quadgain_tests::*;

use crate::small_config;

#[test]
fn an_actor_killed_mid_run_does_not_stop_the_run() {
    let dir = temp_dir("kill-actor");
    let run = dir.join("run");
    let cfg = small_config(&dir, 1024, 3, 12, "sync");
    let id = run_id("kill-actor");
    let (mut learner, mut actors) =
        start_run(&id, &run, &dir, &["--config", cfg.to_str().unwrap()], 3);
    assert!(
        wait_until(Duration::from_secs(60), || metrics(&run).len() >= 2),
        "no update within 60 s: {}",
        learner.log()
    );
    actors[1].signal(libc::SIGKILL);
    let killed = std::time::Instant::now();
    assert!(
        learner.wait_for_log("actor is gone", Duration::from_secs(2)),
        "the learner notices the death within 2 s: {}",
        learner.log()
    );
    eprintln!("death noticed after {:?}", killed.elapsed());
    let (st, out) = learner.expect_exit(Duration::from_secs(120));
    assert!(st.success(), "learner failed: {}", learner.log());
    let summary: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let total = summary["env_steps"].as_u64().unwrap();
    assert!(total >= 12 * 3 * 1024, "the run reaches its total: {total}");
    let m = metrics(&run);
    assert_eq!(
        m.last().unwrap()["actors_alive"],
        2,
        "the dead actor was dropped"
    );
    for i in [0, 2] {
        let (st, _) = actors[i].expect_exit(Duration::from_secs(15));
        assert!(st.success(), "actor {i}: {}", actors[i].log());
    }
    // The learner removed the killed actor's node and ports; the others left cleanly.
    let domain = quadgain_protocol::transport::RunDomain::new(&id).unwrap();
    assert_eq!(
        domain.dead_node_count().unwrap(),
        0,
        "dead nodes were cleaned up"
    );
    assert!(domain.alive_nodes().unwrap().is_empty());
}

#[test]
fn an_idle_learner_uses_no_cpu_and_a_late_actor_completes_the_run() {
    let dir = temp_dir("late");
    let run = dir.join("run");
    let cfg = small_config(&dir, 512, 1, 3, "sync");
    let id = run_id("late");
    let mut learner = Proc::spawn(
        "learner",
        &mut learner_cmd(&id, &run, &["--config", cfg.to_str().unwrap()]),
        &dir,
    );
    assert!(
        learner.wait_for_log("waiting for actors", Duration::from_secs(20)),
        "learner did not come up: {}",
        learner.log()
    );
    let before = learner.cpu_time();
    std::thread::sleep(Duration::from_secs(3));
    let used = learner.cpu_time() - before;
    assert!(
        used <= Duration::from_millis(150),
        "an idle learner must block, not poll: {used:?} of CPU in 3 s"
    );
    let mut actor = Proc::spawn("actor", &mut actor_cmd(&id, &[]), &dir);
    let (st, out) = learner.expect_exit(Duration::from_secs(60));
    assert!(st.success(), "learner: {}", learner.log());
    let summary: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(summary["updates"], 3);
    let (st, _) = actor.expect_exit(Duration::from_secs(15));
    assert!(st.success(), "late actor: {}", actor.log());
}

#[test]
fn an_actor_waiting_for_weights_uses_no_cpu() {
    let dir = temp_dir("wait-weights");
    let run = dir.join("run");
    let cfg = small_config(&dir, 512, 1, 50, "sync");
    let id = run_id("wait-weights");
    let learner = Proc::spawn(
        "learner",
        &mut learner_cmd(&id, &run, &["--config", cfg.to_str().unwrap()]),
        &dir,
    );
    let actor = Proc::spawn("actor", &mut actor_cmd(&id, &[]), &dir);
    assert!(
        wait_until(Duration::from_secs(30), || !metrics(&run).is_empty()),
        "no update: {}",
        learner.log()
    );
    // Freeze the learner: the actor has sent its fragment and now waits for new weights.
    learner.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(300));
    let before = actor.cpu_time();
    std::thread::sleep(Duration::from_secs(3));
    let used = actor.cpu_time() - before;
    learner.signal(libc::SIGCONT);
    assert!(
        used <= Duration::from_millis(150),
        "a waiting actor must block, not poll: {used:?} of CPU in 3 s"
    );
}

#[test]
fn killing_the_learner_ends_every_actor_with_an_error() {
    let dir = temp_dir("kill-learner");
    let run = dir.join("run");
    let cfg = small_config(&dir, 512, 2, 1000, "sync");
    let id = run_id("kill-learner");
    let (mut learner, mut actors) =
        start_run(&id, &run, &dir, &["--config", cfg.to_str().unwrap()], 2);
    assert!(
        wait_until(Duration::from_secs(30), || !metrics(&run).is_empty()),
        "no update: {}",
        learner.log()
    );
    learner.kill();
    let t0 = std::time::Instant::now();
    for a in &mut actors {
        let (st, _) = a.expect_exit(Duration::from_secs(10));
        assert!(
            !st.success(),
            "{} must exit non-zero when the learner dies",
            a.name
        );
        assert!(
            a.log().contains("learner"),
            "{} says why: {}",
            a.name,
            a.log()
        );
    }
    assert!(t0.elapsed() <= Duration::from_secs(10));
    // The actors cleaned the dead learner's node on their way out (or the next run will).
    let domain = quadgain_protocol::transport::RunDomain::new(&id).unwrap();
    let _ = domain.alive_nodes();
    assert_eq!(domain.dead_node_count().unwrap(), 0);
}

#[test]
fn a_stopped_actor_is_dropped_within_3_s_and_rejoins_when_continued() {
    let dir = temp_dir("sigstop");
    let run = dir.join("run");
    let cfg = dir.join("stop.toml");
    std::fs::write(
        &cfg,
        "[run]\nstall_timeout_s = 2.0\ncheckpoint_every = 100000\njoin_grace_s = 1.0\n\n\
         [ppo]\nn_steps = 512\nn_envs = 3\nn_epochs = 2\ntotal_timesteps = 2304000\n",
    )
    .unwrap();
    let (mut learner, mut actors) = start_run(
        &run_id("sigstop"),
        &run,
        &dir,
        &["--config", cfg.to_str().unwrap()],
        3,
    );
    assert!(
        wait_until(Duration::from_secs(60), || metrics(&run).len() >= 3),
        "no updates: {}",
        learner.log()
    );
    actors[1].signal(libc::SIGSTOP);
    let stopped = std::time::Instant::now();
    assert!(
        learner.wait_for_log("actor stalled", Duration::from_secs(3)),
        "the learner notices the stall within 3 s: {}",
        learner.log()
    );
    eprintln!("stall noticed after {:?}", stopped.elapsed());
    let before = metrics(&run).len();
    assert!(
        wait_until(Duration::from_secs(20), || metrics(&run).len()
            >= before + 3),
        "training goes on without the stopped actor"
    );
    assert_eq!(metrics(&run).last().unwrap()["actors_alive"], 2);
    actors[1].signal(libc::SIGCONT);
    assert!(
        wait_until(Duration::from_secs(10), || {
            metrics(&run).last().is_some_and(|l| l["actors_alive"] == 3)
        }),
        "the continued actor rejoins: {}",
        actors[1].log()
    );
    assert!(
        actors[1].log().contains("joining again"),
        "{}",
        actors[1].log()
    );
    let (st, out) = learner.expect_exit(Duration::from_secs(120));
    assert!(st.success(), "learner: {}", learner.log());
    let s: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(s["actors_stalled"], 1, "{s}");
    expect_actors_exit_cleanly(&mut actors, Duration::from_secs(15));
}

#[test]
fn with_restart_actors_a_killed_actor_comes_back_and_the_run_completes() {
    use std::process::Command;
    let dir = temp_dir("restart");
    let run = dir.join("run");
    let cfg = dir.join("restart.toml");
    std::fs::write(
        &cfg,
        "[run]\ncheckpoint_every = 100000\njoin_grace_s = 1.0\n\n\
         [ppo]\nn_steps = 512\nn_envs = 3\nn_epochs = 2\ntotal_timesteps = 2304000\n",
    )
    .unwrap();
    let id = run_id("restart");
    let mut launcher = Proc::spawn(
        "run-local",
        Command::new(repo_root().join("deploy/run-local.sh"))
            .arg("--config")
            .arg(&cfg)
            .arg("--run-dir")
            .arg(&run)
            .arg("--run-id")
            .arg(&id)
            .arg("--restart-actors")
            .arg("--no-eval"),
        &dir,
    );
    assert!(
        wait_until(Duration::from_secs(120), || metrics(&run).len() >= 3),
        "no updates: {}",
        launcher.log()
    );
    let pids = find_pids(&["quadgain-actor ", &format!("--run-id {id} --actor-id 1 ")]);
    assert_eq!(pids.len(), 1, "one actor 1 of this run: {pids:?}");
    // SAFETY: kill(2) on a pid we just found, a child of the launcher we started.
    unsafe {
        libc::kill(pids[0] as libc::pid_t, libc::SIGKILL);
    }
    assert!(
        launcher.wait_for_log("restarting it", Duration::from_secs(10)),
        "the launcher restarts the actor: {}",
        launcher.log()
    );
    let mut new = Vec::new();
    assert!(
        wait_until(Duration::from_secs(10), || {
            new = find_pids(&["quadgain-actor ", &format!("--run-id {id} --actor-id 1 ")]);
            new.len() == 1 && new[0] != pids[0]
        }),
        "a new actor-1 process: {new:?}"
    );
    // Three joins at the start, one more when the restarted actor comes back.
    assert!(
        wait_until(Duration::from_secs(20), || {
            launcher.log().matches("actor joined").count() >= 4
        }),
        "the restarted actor rejoins: {}",
        launcher.log()
    );
    let (st, _) = launcher.expect_exit(Duration::from_secs(120));
    assert!(st.success(), "the run completes: {}", launcher.log());
    // The total is reached; updates made while the actor was away were smaller (2 × 512), so
    // the last one may end past it by less than one full update.
    let steps = metrics(&run).last().unwrap()["env_steps"].as_u64().unwrap();
    assert!(
        (2_304_000..2_304_000 + 3 * 512).contains(&steps),
        "the planned total: {steps}"
    );
}
