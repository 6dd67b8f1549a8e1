//! The paper reproduction through the product's main path: `deploy/run-local.sh`, seed 0, sync
//! mode, three actor processes, 240 000 steps; the policy must lower ISE and ITSE by at least
//! 40 % on every evaluation trajectory (SPEC 2, issue 3's learning result).

use std::process::Command;
use std::time::Duration;

use quadgain_tests::*;

#[test]
fn the_paper_run_lowers_ise_and_itse_by_40_percent_on_every_trajectory() {
    let dir = temp_dir("paper");
    let run = dir.join("run");
    let mut cmd = Command::new(repo_root().join("deploy/run-local.sh"));
    cmd.args([
        "--seed",
        "0",
        "--mode",
        "sync",
        "--actors",
        "3",
        "--run-dir",
    ])
    .arg(&run);
    let (st, stdout, log) = run_with_timeout("run-local", &mut cmd, &dir, Duration::from_secs(600));
    assert!(st.success(), "run-local.sh failed: {log}");
    assert!(
        stdout.contains("figure_eight"),
        "the table is printed: {stdout}"
    );
    let eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("eval.json")).unwrap()).unwrap();
    assert_eq!(eval["controller"], "policy");
    let trajs = eval["trajectories"].as_array().unwrap();
    assert_eq!(trajs.len(), 3);
    for t in trajs {
        let (ise, itse) = (
            t["ise_change_pct"].as_f64().unwrap(),
            t["itse_change_pct"].as_f64().unwrap(),
        );
        assert!(
            ise <= -40.0 && itse <= -40.0,
            "{}: ΔISE {ise:.1} %, ΔITSE {itse:.1} %\n{stdout}",
            t["name"]
        );
    }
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
    fn check_owner_only(p: &std::path::Path) {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(p).unwrap().permissions().mode();
        assert_eq!(
            mode & 0o077,
            0,
            "{} is mode {:o}",
            p.display(),
            mode & 0o777
        );
        if p.is_dir() {
            for e in std::fs::read_dir(p).unwrap().flatten() {
                check_owner_only(&e.path());
            }
        }
    }
    check_owner_only(&run);
}
