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
    // Whatever the killed actor had handed over is accounted for: nothing lost.
    assert_ledger_balanced(&summary, 0);
}

#[test]
fn an_idle_learner_uses_no_cpu_and_a_late_actor_completes_the_run() {
    let dir = temp_dir("late");
    let run = dir.join("run");
    let cfg = small_config(&dir, 512, 1, 3, "sync");
    let id = run_id("late");
    let mut learner = start_learner(&id, &run, &cfg, &dir);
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
    let id = run_id("sigstop");
    let (mut learner, mut actors) =
        start_run(&id, &run, &dir, &["--config", cfg.to_str().unwrap()], 3);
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
        deploy_script("run-local.sh")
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
    // The new process continued the killed one's noise stream from the position it stored
    // after its last delivered fragment (a whole number of them, 512 steps each), rather
    // than replaying it from the start.
    let log = std::fs::read_to_string(run.join("logs").join("actor-1.log")).unwrap_or_default();
    let continued: Vec<u64> = log
        .lines()
        .filter_map(|l| l.split("sampler stream at env step ").nth(1))
        .filter_map(|rest| rest.split_whitespace().next()?.parse().ok())
        .collect();
    assert!(
        matches!(continued[..], [n] if n > 0 && n % 512 == 0),
        "the restarted actor continued its stream once, from a delivered fragment: \
         {continued:?} in {log}"
    );
}

/// Configuration of the fault tests below: 3 envs × 512 steps per update, `updates` updates.
fn fault_config(dir: &std::path::Path, updates: u64, extra_run: &str) -> std::path::PathBuf {
    let cfg = dir.join("fault.toml");
    std::fs::write(
        &cfg,
        format!(
            "[run]\ncheckpoint_every = 100000\njoin_grace_s = 1.0\n{extra_run}\n\
             [ppo]\nn_steps = 512\nn_envs = 3\nn_epochs = 2\ntotal_timesteps = {}\n",
            updates * 3 * 512
        ),
    )
    .unwrap();
    cfg
}

#[test]
fn kill_9_of_the_whole_run_then_resume_reaches_the_total_losing_at_most_one_update() {
    let dir = temp_dir("kill9-resume");
    let run = dir.join("run");
    let cfg = fault_config(&dir, 40, "");
    let launch = |args: &[&str]| {
        let mut c = deploy_script("run-local.sh");
        c.args(args).arg("--no-eval");
        c
    };
    let mut first = Proc::spawn(
        "first",
        &mut launch(&[
            "--config",
            cfg.to_str().unwrap(),
            "--run-dir",
            run.to_str().unwrap(),
        ]),
        &dir,
    );
    assert!(
        wait_until(Duration::from_secs(120), || metrics(&run).len() >= 5),
        "no updates: {}",
        first.log()
    );
    // SIGKILL to the launcher's whole process group: learner and actors die at once, mid-run.
    first.kill();
    let done_before = metrics(&run).len() as u64;
    assert!(done_before < 40, "killed mid-run");
    let mut second = Proc::spawn(
        "resume",
        &mut launch(&["--resume", run.to_str().unwrap()]),
        &dir,
    );
    let (st, _) = second.expect_exit(Duration::from_secs(180));
    let log = second.log();
    assert!(st.success(), "the resumed run completes: {log}");
    // The log says where it resumed and how much was lost.
    let line = log
        .lines()
        .find(|l| l.contains("resumed from update"))
        .unwrap_or_else(|| panic!("the resume is logged: {log}"));
    let plain: String = strip_ansi(line);
    let lost: u64 = plain
        .split("lost ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("the loss is stated: {plain}"));
    assert!(lost <= 1, "at most one update lost: {plain}");
    let resumed_at: u64 = plain
        .split("resumed from update ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap();
    assert_eq!(resumed_at + lost, done_before, "{plain}");
    // The same total, every update once: the redone update's old line was dropped.
    let m = metrics(&run);
    let updates: Vec<u64> = m.iter().map(|l| l["update"].as_u64().unwrap()).collect();
    assert_eq!(updates, (1..=40).collect::<Vec<_>>());
    assert_eq!(m.last().unwrap()["env_steps"], 40 * 3 * 512);
    // The restarted actors continued exactly from the checkpoint's states of them.
    let a0 = std::fs::read_to_string(run.join("logs/actor-0.log")).unwrap();
    assert!(
        a0.contains("continuing exactly from the checkpoint's state"),
        "{a0}"
    );
}

/// `s` without ANSI colour escapes (the processes log with colours).
fn strip_ansi(s: &str) -> String {
    let mut out = String::new();
    let mut esc = false;
    for c in s.chars() {
        match (esc, c) {
            (false, '\u{1b}') => esc = true,
            (true, 'm') => esc = false,
            (true, _) => {}
            (false, c) => out.push(c),
        }
    }
    out
}

#[test]
fn leftovers_of_a_crashed_run_with_the_same_run_id_do_not_hinder_a_new_run() {
    let dir = temp_dir("leftover");
    let cfg = fault_config(&dir, 400, "");
    let id = run_id("leftover");
    let domain = quadgain_protocol::transport::RunDomain::new(&id).unwrap();
    let (mut learner, mut actors) = start_run(
        &id,
        &dir.join("crashed"),
        &dir,
        &["--config", cfg.to_str().unwrap()],
        3,
    );
    assert!(
        wait_until(Duration::from_secs(60), || metrics(&dir.join("crashed"))
            .len()
            >= 2),
        "no updates: {}",
        learner.log()
    );
    // Everything dies at once: nobody cleans up.
    for a in &mut actors {
        a.kill();
    }
    learner.kill();
    assert!(
        !domain.shm_files().is_empty(),
        "the crash left shared memory"
    );
    assert!(domain.session_token_path().exists(), "and the old token");
    assert!(domain.dead_node_count().unwrap() >= 1, "and dead nodes");

    let cfg = fault_config(&dir, 4, "");
    let run = dir.join("new");
    let (mut learner, mut actors) =
        start_run(&id, &run, &dir, &["--config", cfg.to_str().unwrap()], 3);
    let (st, out) = learner.expect_exit(Duration::from_secs(60));
    assert!(
        st.success(),
        "the new run starts cleanly: {}",
        learner.log()
    );
    let s: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(s["updates"], 4, "{s}");
    assert_eq!(s["messages_rejected"], 0, "{s}");
    assert_eq!(s["fragments_trained"], 12, "{s}");
    expect_actors_exit_cleanly(&mut actors, Duration::from_secs(15));
    // Its clean end removed everything of this run id, the crashed run's leftovers included.
    assert!(
        wait_until(Duration::from_secs(5), || domain.shm_files().is_empty()
            && !domain.root_dir().exists()),
        "left behind: {:?}, root exists: {}, holding {:?}",
        domain.shm_files(),
        domain.root_dir().exists(),
        walk(&domain.root_dir())
    );
}

/// Every path under `dir` (for failure messages).
fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        }
        out.push(p);
    }
    out
}

#[test]
fn a_full_or_read_only_checkpoint_disk_warns_keeps_the_last_good_checkpoint_and_training_goes_on() {
    use quadgain_protocol::checkpoint::Checkpoint;
    let dir = temp_dir("disk-full");
    let run = dir.join("run");
    let ckpts = run.join("checkpoints");
    std::fs::create_dir_all(&ckpts).unwrap();
    // A real filesystem for the checkpoints that holds one checkpoint (~120 kB) but not a
    // second one's temporary file beside it. Needs root; fails loudly where it cannot mount.
    let mount = |opts: &str| {
        std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", opts, "tmpfs"])
            .arg(&ckpts)
            .status()
    };
    // A read-only remount fails (EBUSY) while a file on it is open for writing, and the
    // learner opens a checkpoint's temporary file there at every update for the moment its
    // write takes to fail: so try again for up to 2 s.
    let remount = |opts: &str| {
        let mut last = None;
        let done = wait_until(Duration::from_secs(2), || {
            let st = std::process::Command::new("mount")
                .args(["-o", &format!("remount,{opts}")])
                .arg(&ckpts)
                .status();
            let ok = st.as_ref().is_ok_and(|s| s.success());
            last = Some(st);
            ok
        });
        assert!(done, "remount {opts} for 2 s: the last {last:?}");
    };
    let st = mount("size=200k,mode=0700");
    assert!(
        st.as_ref().is_ok_and(|s| s.success()),
        "this test fills a real filesystem: it needs `mount -t tmpfs` (root): {st:?}"
    );
    struct Unmount(std::path::PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = std::process::Command::new("umount").arg(&self.0).status();
        }
    }
    let _guard = Unmount(ckpts.clone());
    // One actor with one env: 180 updates of 512 steps.
    let cfg = fault_config(&dir, 60, "");
    let id = run_id("disk-full");
    let (mut learner, mut actors) =
        start_run(&id, &run, &dir, &["--config", cfg.to_str().unwrap()], 1);
    let failures = |learner: &Proc| {
        learner
            .log()
            .lines()
            .filter(|l| l.contains("checkpoint not written"))
            .map(strip_ansi)
            .collect::<Vec<_>>()
    };
    assert!(
        wait_until(Duration::from_secs(60), || failures(&learner).len() >= 2),
        "the full disk is reported: {}",
        learner.log()
    );
    let f = failures(&learner);
    assert!(
        f[0].contains("latest.ckpt") && f[0].contains("No space left on device"),
        "a clear error: {}",
        f[0]
    );
    // The previous checkpoint still loads; nothing partial is there to be taken for one.
    let kept = Checkpoint::load(&ckpts.join("latest.ckpt")).expect("the last good checkpoint");
    assert_eq!(
        kept.header.update_index, 1,
        "update 1 was the last that fitted"
    );
    let names = || -> Vec<String> {
        std::fs::read_dir(&ckpts)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect()
    };
    // (A temporary file may exist for a moment while a write is tried; it never has the
    // checkpoint's name and is removed when the write fails.)
    assert!(
        names()
            .iter()
            .all(|n| n == "latest.ckpt" || n.starts_with(".latest.ckpt.tmp"))
    );
    let trained_while_full = metrics(&run).len();
    assert!(trained_while_full >= 3, "training went on");

    // The directory turns read-only (after space was freed): the same, with that cause.
    remount("size=4m,ro");
    let before = failures(&learner).len();
    assert!(
        wait_until(Duration::from_secs(30), || failures(&learner)
            .iter()
            .skip(before)
            .any(|l| l.contains("Read-only file system"))),
        "the unwritable directory is reported: {}",
        learner.log()
    );
    assert_eq!(
        Checkpoint::load(&ckpts.join("latest.ckpt"))
            .unwrap()
            .header
            .update_index,
        1
    );
    // Writable again: checkpoints resume and the run completes with its final checkpoint.
    remount("rw");
    let (st, out) = learner.expect_exit(Duration::from_secs(120));
    assert!(st.success(), "the run completes: {}", learner.log());
    let s: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert!(s["checkpoints_failed"].as_u64().unwrap() >= 3, "{s}");
    let last = Checkpoint::load(&ckpts.join("latest.ckpt")).unwrap();
    assert_eq!(
        last.header.update_index, s["updates"],
        "the final checkpoint is on disk"
    );
    assert_eq!(names(), vec!["latest.ckpt"], "no partial file is left");
    expect_actors_exit_cleanly(&mut actors, Duration::from_secs(15));
}
