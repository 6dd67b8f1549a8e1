//! The paper reproduction through the product's main path: `deploy/run-local.sh`, seed 0, sync
//! mode, three actor processes, 240 000 steps; the policy must lower ISE and ITSE by at least
//! 40 % on every evaluation trajectory (SPEC 2, issue 3's learning result).

use std::process::Command;
use std::time::Duration;

use quadgain_tests::*;

/// `deploy/run-local.sh` for the seed-0 sync paper run with 3 actors as run `id` in `run`,
/// plus `extra` flags.
fn paper_run(id: &str, run: &std::path::Path, extra: &[&str]) -> Command {
    let mut cmd = Command::new(repo_root().join("deploy/run-local.sh"));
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
    // A clean end leaves nothing of the run in /dev/shm or /tmp/quadgain.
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

/// The paper run with `--restart-actors` while actors are killed with SIGKILL at random
/// (seeded) moments: the run reaches its total and still lowers ISE and ITSE by ≥ 40 % on
/// every trajectory.
#[test]
fn the_paper_run_with_actors_killed_at_random_still_reaches_the_40_percent_result() {
    let dir = temp_dir("paper-chaos");
    let run = dir.join("run");
    let id = run_id("paper-chaos");
    let mut cmd = paper_run(&id, &run, &["--restart-actors"]);
    let mut p = Proc::spawn("run-local", &mut cmd, &dir);
    assert!(
        wait_until(Duration::from_secs(300), || !metrics(&run).is_empty()),
        "no update: {}",
        p.log()
    );
    // xorshift64*, seeded: which actor and when (0.3–1.5 s apart), the same every run.
    let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = move || {
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        state.wrapping_mul(0x2545_f491_4f6c_dd1d)
    };
    let mut kills = Vec::new();
    for _ in 0..4 {
        std::thread::sleep(Duration::from_millis(300 + next() % 1200));
        let victim = next() % 3;
        let pids = find_pids(&[
            "quadgain-actor ",
            &format!("--run-id {id} --actor-id {victim} "),
        ]);
        if let [pid] = pids[..] {
            // SAFETY: kill(2) on a pid we just found, an actor of the run we started.
            unsafe {
                libc::kill(pid as libc::pid_t, libc::SIGKILL);
            }
            kills.push(victim);
        }
    }
    eprintln!("killed actors {kills:?}");
    assert!(
        kills.len() >= 2,
        "the faults were injected: {kills:?}\n{}",
        p.log()
    );
    let (st, stdout) = p.expect_exit(Duration::from_secs(600));
    let log = p.log();
    assert!(st.success(), "the run survives: {log}");
    assert_eq!(
        log.matches("restarting it").count(),
        kills.len(),
        "every killed actor was restarted: {log}"
    );
    let m = metrics(&run);
    let steps = m.last().unwrap()["env_steps"].as_u64().unwrap();
    assert!(
        (240_000..240_000 + 3 * 2048).contains(&steps),
        "the total: {steps}"
    );
    assert_40_percent(&run, &stdout);
}
