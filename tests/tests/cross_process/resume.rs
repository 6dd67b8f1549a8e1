//! Resume is exact (issue 17, item 3): a sync run interrupted at an arbitrary update — by
//! Ctrl-C of the launcher or kill -9 of every process — and resumed ends with the
//! uninterrupted run's bytes: every checkpoint, the metrics (timings aside) and `eval.json`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use quadgain_tests::*;

use crate::small_config;

/// Updates of each run; fragments of 256 steps × 3 actors.
const UPDATES: usize = 16;

/// The run's learner log so far (empty if there is none), for failure messages.
fn learner_log(run: &Path) -> String {
    std::fs::read_to_string(quadgain_protocol::run_dir::RunDir::new(run).learner_log())
        .unwrap_or_default()
}

/// Every file of `dir/checkpoints` by name, with its bytes.
fn checkpoints(run: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(run.join("checkpoints"))
        .expect("the run has a checkpoint directory")
        .flatten()
        .map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            (
                name,
                std::fs::read(e.path()).expect("a checkpoint is readable"),
            )
        })
        .collect()
}

/// The launcher for a run `id` of `cfg` in `run` with three actors (evaluating at the end). A
/// resume (`--resume`, no `--run-id`) keeps the id, so the test's [`TestRunId`] removes what
/// both launches left, whatever the kill left behind.
fn launch(run: &Path, id: &TestRunId, cfg: &Path, seed: u64) -> std::process::Command {
    launcher_cmd(&[
        "--run-id",
        id,
        "--config",
        cfg.to_str().expect("test paths are UTF-8"),
        "--run-dir",
        run.to_str().expect("test paths are UTF-8"),
        "--actors",
        "3",
        "--seed",
        &seed.to_string(),
    ])
}

/// Run to the end and return the run directory.
fn uninterrupted(dir: &Path, cfg: &Path, seed: u64) -> PathBuf {
    let run = dir.join(format!("straight-{seed}"));
    let id = run_id(&format!("straight-{seed}"));
    let mut p = Proc::spawn(
        &format!("straight-{seed}"),
        &mut launch(&run, &id, cfg, seed),
        dir,
    );
    let (st, _) = p.expect_exit(Duration::from_secs(120));
    assert!(st.success(), "{}", p.log());
    run
}

/// How a run is interrupted.
#[derive(Debug, Clone, Copy)]
enum Interrupt {
    /// SIGINT to the launcher (Ctrl-C): the run winds down and says how to resume.
    CtrlC,
    /// SIGKILL to the launcher's whole process group: nothing winds down.
    Kill9,
}

/// Start the run, interrupt it once `after` updates are in its metrics, resume it to the end.
/// Returns the run directory and whether the stop landed before the run's end (a stop can
/// come after its last update: the resume then finds it complete).
fn interrupted(dir: &Path, cfg: &Path, seed: u64, after: usize, how: Interrupt) -> (PathBuf, bool) {
    let run = dir.join(format!("interrupted-{seed}"));
    let name = format!("interrupted-{seed}");
    let id = run_id(&name);
    let mut p = Proc::spawn(&name, &mut launch(&run, &id, cfg, seed), dir);
    // The run's config.toml is there once the launcher holds the directory: from then on it is
    // a run to resume, whether or not an update was checkpointed.
    assert!(
        wait_until(Duration::from_secs(60), || run.join("config.toml").exists()
            && metrics(&run).len() >= after),
        "no {after} updates: {}",
        p.log()
    );
    match how {
        Interrupt::CtrlC => {
            p.signal(libc::SIGINT);
            let (st, _) = p.expect_exit(Duration::from_secs(30));
            // A stop that lands after the last update is a finished run (exit 0).
            assert!(
                st.code() == Some(130) || st.success(),
                "{how:?}: {}",
                p.log()
            );
        }
        Interrupt::Kill9 => {
            p.kill();
            // The launcher is reaped; its learner and actors (same process group, killed too)
            // finish dying a moment later, and their exits release the run's lock. Resume once
            // they have, as a user would after a crash (a loaded machine takes a while).
            let lock = run.join(quadgain_protocol::run_dir::RUN_LOCK);
            assert!(
                wait_until(Duration::from_secs(20), || !lock.exists()
                    || quadgain_protocol::lock::ExclusiveLock::try_lock(&lock).is_ok()),
                "the killed run's processes still hold {}",
                lock.display()
            );
        }
    }
    let run_s = run.to_str().expect("test paths are UTF-8");
    let mut resumed = Proc::spawn(
        &format!("{name}-resumed"),
        &mut launcher_cmd(&["--resume", run_s]),
        dir,
    );
    let (st, _) = resumed.expect_exit(Duration::from_secs(120));
    assert!(st.success(), "resume after {how:?}: {}", resumed.log());
    // A stop after the last update finds the run complete (or, stopped during its
    // evaluation, only evaluates it).
    let log = resumed.log();
    let stopped_mid_run = !(log.contains("already complete")
        || log.contains("finished training; its evaluation did not finish"));
    (run, stopped_mid_run)
}

#[test]
fn a_sync_run_interrupted_at_a_random_update_and_resumed_ends_bit_identical() {
    let dir = temp_dir("exact-resume");
    let cfg = small_config(&dir, 256, 3, UPDATES, "sync");
    // The interrupt points come from a fixed generator, not from looking at results.
    let mut draw = 0x9e37_79b9_7f4a_7c15u64;
    // Seed 4 is stopped as soon as its directory holds the run: mostly before any checkpoint.
    let cases = [
        (1u64, Interrupt::Kill9),
        (2, Interrupt::CtrlC),
        (3, Interrupt::Kill9),
        (4, Interrupt::Kill9),
    ];
    for (seed, how) in cases {
        draw = quadgain_protocol::seed::mix64(draw ^ seed);
        let after = if seed == 4 {
            0
        } else {
            1 + (draw % (UPDATES as u64 - 3)) as usize
        };
        let a = uninterrupted(&dir, &cfg, seed);
        let (b, stopped_mid_run) = interrupted(&dir, &cfg, seed, after, how);
        let (ca, cb) = (checkpoints(&a), checkpoints(&b));
        assert_eq!(
            ca.keys().collect::<Vec<_>>(),
            cb.keys().collect::<Vec<_>>(),
            "seed {seed}, {how:?} after {after}: the same checkpoint files"
        );
        for (name, bytes) in &ca {
            assert!(
                *bytes == cb[name],
                "seed {seed}, {how:?} after update {after}: {name} differs; the learner's logs \
                 of the straight run:\n{}\nand of the interrupted one:\n{}",
                learner_log(&a),
                learner_log(&b),
            );
        }
        assert_eq!(
            metrics_without_timings(&a),
            metrics_without_timings(&b),
            "seed {seed}, {how:?} after update {after}: metrics differ (timings aside)"
        );
        assert_eq!(metrics(&b).len(), UPDATES, "every update once");
        let eval = |r: &Path| std::fs::read(r.join("eval.json")).expect("the run evaluated");
        assert!(
            eval(&a) == eval(&b),
            "seed {seed}, {how:?} after update {after}: eval.json differs"
        );
        if after == 0 || !stopped_mid_run {
            continue;
        }
        // The actors did continue from the checkpoint's states (the log says so).
        let logs: String = (0..3)
            .map(|i| {
                std::fs::read_to_string(b.join(format!("logs/actor-{i}.log"))).unwrap_or_default()
            })
            .collect();
        assert_eq!(
            logs.matches("continuing exactly from the checkpoint's state")
                .count(),
            3,
            "seed {seed}: {logs}"
        );
    }
}

/// Kill the launcher `p` of the run in `run` (its whole process group) before the run's
/// `updates` are done, and wait until its processes' exits release the run's lock.
fn kill_before_its_end(p: &mut Proc, run: &Path, updates: usize) {
    p.kill();
    assert!(
        metrics(run).len() < updates,
        "the run ended before the kill; the test needs a longer run: {}",
        p.log()
    );
    let lock = run.join(quadgain_protocol::run_dir::RUN_LOCK);
    assert!(
        wait_until(Duration::from_secs(20), || {
            quadgain_protocol::lock::ExclusiveLock::try_lock(&lock).is_ok()
        }),
        "the killed run's processes still hold {}",
        lock.display()
    );
}

/// A learner killed while it makes its services leaves a service's static config unfinished
/// (a file of mode 0600 that iceoryx2 never finishes or removes), which made every later open
/// fail with `HangsInCreation`: the run could never be resumed (seen in the test above, seed 4,
/// killed just after its directory held the run). Here every service of a killed run is put
/// in that state, and the resume removes them, says so, and runs to the end.
#[test]
fn a_run_whose_learner_was_killed_making_its_services_resumes() {
    let dir = temp_dir("abandoned-services");
    // Long enough (~1 s) that the kill, within 50 ms of the learner getting ready, comes
    // before its end: a finished run removes its services itself.
    const LONG: usize = 200;
    let cfg = small_config(&dir, 256, 3, LONG, "sync");
    let run = dir.join("run");
    let id = run_id("abandoned-services");
    let mut p = Proc::spawn("killed", &mut launch(&run, &id, &cfg, 7), &dir);
    // Killed once its services exist: all seven are there, and the run is not complete.
    assert!(
        p.wait_for_log("learner ready", Duration::from_secs(60)),
        "the learner did not get ready: {}",
        p.log()
    );
    kill_before_its_end(&mut p, &run, LONG);
    // The run's iceoryx2 root, from the learner's "session token written" line.
    let log = p.log();
    let token = log
        .lines()
        .find(|l| l.contains("session token written"))
        .and_then(|l| l.split("path=").nth(1))
        .map(|p| PathBuf::from(p.trim()))
        .unwrap_or_else(|| panic!("no session token line in the learner's log:\n{log}"));
    let services = token
        .parent()
        .expect("the token lies in the run's root")
        .join("services");
    use std::os::unix::fs::PermissionsExt;
    let mut unfinished = 0;
    for e in std::fs::read_dir(&services)
        .unwrap_or_else(|e| panic!("{}: {e}", services.display()))
        .flatten()
    {
        if e.file_name().to_string_lossy().ends_with(".service") {
            std::fs::set_permissions(e.path(), std::fs::Permissions::from_mode(0o600))
                .expect("the test owns the run's files");
            unfinished += 1;
        }
    }
    // fragments, members, states, weights, control, wake_learner, wake_actors.
    assert_eq!(
        unfinished,
        7,
        "the run's services in {}",
        services.display()
    );
    let run_s = run.to_str().expect("test paths are UTF-8");
    let mut resumed = Proc::spawn("resumed", &mut launcher_cmd(&["--resume", run_s]), &dir);
    let (st, _) = resumed.expect_exit(Duration::from_secs(120));
    let log = resumed.log();
    assert!(st.success(), "resume: {log}");
    assert_eq!(
        log.matches("removed a service a killed learner had not finished making")
            .count(),
        7,
        "{log}"
    );
    assert_eq!(metrics(&run).len(), LONG, "every update once");
}

/// A process killed between creating a shared-memory segment and sizing it leaves an empty
/// file of mode 0200. iceoryx2 0.10 run as root opens such a file, maps zero bytes and tries
/// again, for ever (that retry has no timeout), so the dead-node cleanup of every later
/// process of the run hung: the resume, a new start with the run's id, `--clean`. Here one
/// connection of a killed run is put in that state; the resume, started without `--run-id`,
/// runs in the run's own domain (its launch record's id), removes the file, says so, and runs
/// to the end.
#[test]
fn a_run_killed_while_making_a_connection_resumes_in_its_own_domain() {
    use std::os::unix::fs::PermissionsExt;
    let dir = temp_dir("empty-connection");
    let id = run_id("empty-connection");
    const LONG: usize = 200;
    let cfg = small_config(&dir, 256, 3, LONG, "sync");
    let run = dir.join("run");
    let mut p = Proc::spawn("killed", &mut launch(&run, &id, &cfg, 7), &dir);
    // Killed once fragments flowed: every actor's connections to the learner exist.
    assert!(
        wait_until(Duration::from_secs(60), || !metrics(&run).is_empty()),
        "no update: {}",
        p.log()
    );
    kill_before_its_end(&mut p, &run, LONG);
    let domain = quadgain_protocol::transport::RunDomain::new(&id).expect("a test id is valid");
    let victim = domain
        .shm_files()
        .into_iter()
        .find(|f| f.to_string_lossy().ends_with(".connection"))
        .unwrap_or_else(|| panic!("no connection of run {id} in /dev/shm"));
    std::fs::OpenOptions::new()
        .write(true)
        .truncate(true)
        .open(&victim)
        .and_then(|_| std::fs::set_permissions(&victim, std::fs::Permissions::from_mode(0o200)))
        .unwrap_or_else(|e| panic!("{}: {e}", victim.display()));
    let run_s = run.to_str().expect("test paths are UTF-8");
    let mut resumed = Proc::spawn("resumed", &mut launcher_cmd(&["--resume", run_s]), &dir);
    let (st, _) = resumed.expect_exit(Duration::from_secs(120));
    let log = resumed.log();
    assert!(st.success(), "resume: {log}");
    let name = victim
        .file_name()
        .expect("a /dev/shm file has a name")
        .to_string_lossy()
        .into_owned();
    assert!(
        log.lines().any(
            |l| l.contains(quadgain_protocol::transport::EMPTY_SEGMENT_REMOVED)
                && l.contains(&name)
        ),
        "{log}"
    );
    assert!(!victim.exists(), "{} is still there", victim.display());
    assert_eq!(metrics(&run).len(), LONG, "every update once");
}

/// A stop once training is over (Ctrl-C to the launcher while its processes wind down or
/// while it evaluates) is an interruption, exit 130, with the evaluation unfinished; the
/// resume evaluates the run, all three steps, and leaves every file of the evaluation.
#[test]
fn a_run_stopped_after_training_exits_130_and_its_resume_evaluates_it() {
    let dir = temp_dir("stop-in-eval");
    let cfg = small_config(&dir, 256, 3, 2, "sync");
    let run = dir.join("run");
    let id = run_id("stop-in-eval");
    let mut p = Proc::spawn("stop-in-eval", &mut launch(&run, &id, &cfg, 5), &dir);
    let layout = quadgain_protocol::run_dir::RunDir::new(&run);
    // The learner writes summary.json as it ends; the evaluation takes seconds after that.
    assert!(
        wait_until(Duration::from_secs(60), || layout.summary().exists()),
        "training did not end: {}",
        p.log()
    );
    p.signal(libc::SIGINT);
    let (st, _) = p.expect_exit(Duration::from_secs(30));
    assert_eq!(st.code(), Some(130), "{}", p.log());
    assert!(p.log().contains("resume with"), "{}", p.log());
    assert!(
        !layout.evaluation_complete(),
        "the stop came before the report"
    );
    let run_s = run.to_str().expect("test paths are UTF-8");
    let mut resumed = Proc::spawn(
        "stop-in-eval-resumed",
        &mut launcher_cmd(&["--resume", run_s]),
        &dir,
    );
    let (st, _) = resumed.expect_exit(Duration::from_secs(120));
    assert!(st.success(), "{}", resumed.log());
    assert!(
        resumed
            .log()
            .contains("finished training; its evaluation did not finish"),
        "{}",
        resumed.log()
    );
    assert!(layout.evaluation_complete(), "{}", resumed.log());
    assert_eq!(metrics(&run).len(), 2, "the resume trained nothing more");
    // Resumed again, the run is complete and stays as it is.
    let mut again = Proc::spawn(
        "stop-in-eval-again",
        &mut launcher_cmd(&["--resume", run_s]),
        &dir,
    );
    let (st, _) = again.expect_exit(Duration::from_secs(60));
    assert!(
        st.success() && again.log().contains("already complete"),
        "{}",
        again.log()
    );
}
