//! The paper reproduction through the product's main path: `deploy/run-local.sh`, seed 0, sync
//! mode, three actor processes, 240 000 steps; the policy must lower ISE and ITSE by at least
//! 40 % on every evaluation trajectory (SPEC 2, issue 3's learning result).

use std::process::Command;
use std::time::Duration;

use quadgain_tests::*;

/// `deploy/run-local.sh` for the seed-0 sync paper run with 3 actors as run `id` in `run`,
/// plus `extra` flags.
fn paper_run(id: &str, run: &std::path::Path, extra: &[&str]) -> Command {
    let mut cmd = deploy_script("run-local.sh");
    cmd.args(["--seed", "0", "--mode", "sync", "--actors", "3"])
        .args(extra)
        .args(["--run-id", id, "--run-dir"])
        .arg(run);
    cmd
}

#[test]
fn the_paper_run_lowers_ise_and_itse_by_40_percent_on_every_trajectory() {
    let dir = temp_dir("paper");
    let run = dir.join("run");
    let id = run_id("paper");
    let mut cmd = paper_run(&id, &run, &[]);
    let mut p = Proc::spawn("run-local", &mut cmd, &dir);
    // While it trains: every shared-memory file and every file of the run's iceoryx2 root
    // (node and service records, sockets, the session token) is owner-only.
    let domain = quadgain_protocol::transport::RunDomain::new(&id).unwrap();
    assert!(
        wait_until(Duration::from_secs(300), || !metrics(&run).is_empty()),
        "no update: {}",
        p.log()
    );
    let shm = domain.shm_files();
    assert!(shm.len() >= 5, "the run's segments: {shm:?}");
    for f in &shm {
        check_owner_only(f);
    }
    check_owner_only(&domain.root_dir());
    assert!(domain.session_token_path().exists());
    let (st, stdout) = p.expect_exit(Duration::from_secs(600));
    let log = p.log();
    assert!(st.success(), "run-local.sh failed: {log}");
    // A clean end leaves nothing of the run in /dev/shm or the runtime directory.
    assert_eq!(domain.shm_files(), Vec::<std::path::PathBuf>::new());
    assert!(
        !domain.root_dir().exists(),
        "{} is left",
        domain.root_dir().display()
    );
    assert!(
        stdout.contains("figure_eight"),
        "the table is printed: {stdout}"
    );
    let eval = assert_40_percent(&run, &stdout);
    assert_eq!(eval["controller"], "policy");
    assert_eq!(eval["trajectories"].as_array().unwrap().len(), 3);
    let m = metrics(&run);
    assert_eq!(m.len(), 40, "240 000 steps round up to 40 updates of 6144");
    assert_eq!(m.last().unwrap()["env_steps"], 245_760);
    for png in [
        "waypoints_path.png",
        "circle_gains.png",
        "figure_eight_path.png",
    ] {
        assert!(run.join("plots").join(png).exists(), "{png} is drawn");
    }
    // The report: the paper's figures, with the early (12) and late (28) policies flown,
    // the evaluation trajectories and the gains over time.
    for f in [
        "fig2_outcomes.png",
        "fig3_training.png",
        "fig4a_reward.png",
        "fig4bc_step_task.png",
        "fig5_trajectories.png",
        "fig6_gains_waypoints.png",
        "fig6_gains_circle.png",
        "fig6_gains_figure_eight.png",
    ] {
        let bytes = std::fs::read(run.join("report").join(f))
            .unwrap_or_else(|e| panic!("report/{f} is written: {e}"));
        assert!(
            bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
            "report/{f} is a PNG"
        );
    }
    // The honest table: baseline, tuned static gains (static.json, safe by construction) and
    // the policy, each with its safety envelope.
    assert_eq!(eval["safety"]["steps"], 80);
    let tuned: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("static.json")).unwrap()).unwrap();
    assert_eq!(tuned["safety"]["diverged"], 0, "{tuned}");
    let md = std::fs::read_to_string(run.join("report/report.md")).unwrap();
    for row in ["| baseline |", "| tuned static |", "| policy |"] {
        assert!(md.contains(row), "report.md lacks {row}:\n{md}");
    }
    // Every file and directory of the run is owner-only (the processes run with umask 077).
    check_owner_only(&run);
}

/// `p` and everything below it is owner-only (no group or other bits), symlinks not followed.
/// The run's `eval.json`, after asserting ΔISE and ΔITSE ≤ −40 % on every trajectory in it
/// (`log`: the run's output, shown on failure).
fn assert_40_percent(run: &std::path::Path, log: &str) -> serde_json::Value {
    let eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("eval.json")).unwrap()).unwrap();
    for t in eval["trajectories"].as_array().unwrap() {
        let (ise, itse) = (
            t["ise_change_pct"].as_f64().unwrap(),
            t["itse_change_pct"].as_f64().unwrap(),
        );
        assert!(
            ise <= -40.0 && itse <= -40.0,
            "{}: ΔISE {ise:.1} %, ΔITSE {itse:.1} %\n{log}",
            t["name"]
        );
    }
    eval
}

fn check_owner_only(p: &std::path::Path) {
    use std::os::unix::fs::PermissionsExt;
    let Ok(meta) = std::fs::symlink_metadata(p) else {
        return; // removed meanwhile (a node that left)
    };
    let mode = meta.permissions().mode();
    assert_eq!(
        mode & 0o077,
        0,
        "{} is mode {:o}",
        p.display(),
        mode & 0o777
    );
    if meta.is_dir() {
        for e in std::fs::read_dir(p).into_iter().flatten().flatten() {
            check_owner_only(&e.path());
        }
    }
}

/// Where the chaos runs below kill: `(actor id, its environment steps after the fragment it
/// has just delivered)`, in order. Each kill waits for the point, so the kills never overlap
/// (the next point needs updates that wait for the restarted actor) and no id dies more than
/// twice (the launcher's back-off stays ≤ 1 s, well inside the 5 s join grace).
fn kill_plan(n_steps: u64, after_fragments: &[(u32, u64)]) -> Vec<(u32, u64)> {
    after_fragments
        .iter()
        .map(|&(id, k)| (id, k * n_steps))
        .collect()
}

/// SIGKILL the actors of run `id` at the points of `plan`; returns the pids killed.
fn kill_at(id: &str, plan: &[(u32, u64)], p: &Proc) -> Vec<u32> {
    plan.iter()
        .map(|&(victim, steps)| {
            kill_actor_after(id, victim, steps, Duration::from_secs(300)).unwrap_or_else(|e| {
                panic!("kill of actor {victim} at {steps} steps: {e}\n{}", p.log())
            })
        })
        .collect()
}

/// The run's `summary.json` after asserting the fragment ledger of a run whose every update
/// trained on one fragment of each of 3 actors: nothing rejected, dropped or left unused.
fn assert_every_fragment_trained(run: &std::path::Path, updates: u64) -> serde_json::Value {
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["fragments_trained"], 3 * updates, "{s}");
    assert_eq!(s["fragments_rejected"], 0, "{s}");
    assert_eq!(s["fragments_dropped"], 0, "{s}");
    assert_eq!(s["fragments_unused"], 0, "{s}");
    s
}

/// The sync learner's handling of a dead actor: the fragment it delivered before the SIGKILL
/// is trained on, and the update waits for the restarted process (join grace) rather than
/// training on fewer samples, which the restarted process then makes with the newest weights.
/// So a run's samples depend on where the kills land in training, not on wall-clock timing:
/// the same kill points give bit-identical checkpoints and metrics. The second run also holds
/// the first round after a kill open (actor 0 stopped) until the learner has noticed the death,
/// kept the dead actor's fragment and deferred the restarted process's join — the same bits.
/// (Before: the updates after a death trained on 2 × 1024 samples, as many as the restart
/// took, and the runs differed.)
#[test]
fn kills_at_the_same_training_points_give_bit_identical_sync_runs() {
    let one = |tag: &str, hold_round_open: bool| -> (TestDir, std::path::PathBuf) {
        let dir = temp_dir(tag);
        let run = dir.join("run");
        let cfg = dir.join("chaos.toml");
        std::fs::write(
            &cfg,
            "[run]\ncheckpoint_every = 100000\nstall_timeout_s = 10.0\n\n\
             [ppo]\nn_steps = 1024\nn_envs = 3\ntotal_timesteps = 36864\n",
        )
        .unwrap();
        let id = run_id(tag);
        let mut cmd = deploy_script("run-local.sh");
        cmd.arg("--config")
            .arg(&cfg)
            .args([
                "--restart-actors",
                "--no-eval",
                "--run-id",
                &id,
                "--run-dir",
            ])
            .arg(&run);
        let mut p = Proc::spawn("run-local", &mut cmd, &dir);
        // Actor 1 after its 3rd and 9th fragment, actor 2 after its 6th (12 updates).
        let plan = kill_plan(1024, &[(1, 3), (2, 6), (1, 9)]);
        if hold_round_open {
            // Actor 0 stops after its 2nd fragment, so the round of the 3rd waits for it.
            let held = signal_actor_after(&id, 0, 2048, libc::SIGSTOP, Duration::from_secs(60))
                .unwrap_or_else(|e| panic!("stop actor 0: {e}\n{}", p.log()));
            kill_at(&id, &plan[..1], &p);
            let needles = ["keeping the fragment", "join deferred"];
            let seen: Vec<bool> = needles
                .iter()
                .map(|n| p.wait_for_log(n, Duration::from_secs(20)))
                .collect();
            // SAFETY: kill(2) on actor 0's pid, stopped above.
            unsafe {
                libc::kill(held as libc::pid_t, libc::SIGCONT);
            }
            assert_eq!(
                seen,
                [true, true],
                "the learner logs {needles:?}: {}",
                p.log()
            );
            kill_at(&id, &plan[1..], &p);
        } else {
            kill_at(&id, &plan, &p);
        }
        let (st, _) = p.expect_exit(Duration::from_secs(120));
        let log = p.log();
        assert!(st.success(), "the run completes: {log}");
        assert_eq!(log.matches("restarting it").count(), 3, "{log}");
        let m = metrics(&run);
        assert_eq!(m.len(), 12, "{log}");
        for l in &m {
            assert_eq!(
                l["samples"],
                3 * 1024,
                "every update trains on 3 × 1024: {l}"
            );
        }
        assert_every_fragment_trained(&run, 12);
        (dir, run)
    };
    let ((_da, a), (_db, b)) = (one("chaos-repro-a", false), one("chaos-repro-b", true));
    assert!(
        std::fs::read(a.join("checkpoints/latest.ckpt")).unwrap()
            == std::fs::read(b.join("checkpoints/latest.ckpt")).unwrap(),
        "the final checkpoints differ"
    );
    // Timings, and how many members were listed when each line was written (a death is
    // noticed within 0.5 s, whenever), aside.
    let strip = |m: Vec<serde_json::Value>| -> Vec<serde_json::Value> {
        m.into_iter()
            .map(|mut l| {
                let o = l.as_object_mut().unwrap();
                o.retain(|k, _| {
                    !k.ends_with("_s")
                        && !k.ends_with("_per_s")
                        && !k.starts_with("ipc_")
                        && k != "actors_alive"
                });
                l
            })
            .collect()
    };
    assert_eq!(strip(metrics(&a)), strip(metrics(&b)), "metrics differ");
}

/// The paper run with `--restart-actors` while the test SIGKILLs actors 4 times at fixed
/// training-progress points (right after a victim delivered its n-th fragment): the run
/// reaches its total, every killed actor is restarted, every one of the 40 updates trains on
/// 3 × 2048 samples of the newest policy, and the policy still lowers ISE and ITSE by ≥ 40 %
/// on every trajectory. The samples do not depend on wall-clock timing (see the test above),
/// so the learning result is the same every run.
#[test]
fn the_paper_run_with_actors_killed_at_training_points_still_reaches_the_40_percent_result() {
    let dir = temp_dir("paper-chaos");
    let run = dir.join("run");
    let id = run_id("paper-chaos");
    let mut cmd = paper_run(&id, &run, &["--restart-actors"]);
    let mut p = Proc::spawn("run-local", &mut cmd, &dir);
    // Actor 2 after its 6th fragment, 0 after its 13th, 1 after its 21st, 2 after its 29th.
    let plan = kill_plan(2048, &[(2, 6), (0, 13), (1, 21), (2, 29)]);
    let killed = kill_at(&id, &plan, &p);
    eprintln!("killed actors {plan:?} (pids {killed:?})");
    let (st, stdout) = p.expect_exit(Duration::from_secs(600));
    let log = p.log();
    assert!(st.success(), "the run survives: {log}");
    assert_eq!(
        log.matches("restarting it").count(),
        plan.len(),
        "every killed actor was restarted: {log}"
    );
    let m = metrics(&run);
    assert_eq!(m.len(), 40, "40 updates, as without faults: {log}");
    for l in &m {
        assert_eq!(l["samples"], 6144, "every update trains on 3 × 2048: {l}");
        assert_eq!(l["policy_lag_mean"], 0.0, "{l}");
    }
    assert_eq!(m.last().unwrap()["env_steps"], 245_760, "the total");
    assert_every_fragment_trained(&run, 40);
    let eval = assert_40_percent(&run, &stdout);
    for t in eval["trajectories"].as_array().unwrap() {
        eprintln!(
            "{}: ΔISE {:.2} %, ΔITSE {:.2} %",
            t["name"], t["ise_change_pct"], t["itse_change_pct"]
        );
    }
}
