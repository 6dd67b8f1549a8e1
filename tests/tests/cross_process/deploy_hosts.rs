//! `deploy/run-hosts.sh --hosts 3` end to end (issue 18, the deploy part): a small run with the
//! learner and its bridge on host 0 and three actors on hosts 1 and 2 (namespaces the script
//! makes), TLS between the bridges with credentials the script makes. The printed ledger
//! balances with nothing lost, every update trained on every actor, and no namespace is left.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use quadgain_tests::hosts::Hosts;
use quadgain_tests::*;

use crate::small_config;

const N_STEPS: usize = 256;
const N_ACTORS: usize = 3;
const UPDATES: usize = 6;

/// Names in `ip netns list` that run-hosts.sh with pid `pid` makes (`qgdep<pid>-<i>`).
fn namespaces_of(pid: u32) -> Vec<String> {
    let out = Command::new("ip")
        .args(["netns", "list"])
        .output()
        .expect("ip runs");
    let prefix = format!("qgdep{pid}-");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|n| n.starts_with(&prefix))
        .map(str::to_owned)
        .collect()
}

/// Removes what a killed script (the watchdog's SIGKILL skips its trap) left: its namespaces
/// and everything running in them. Made before the script's [`Proc`], so dropped after it.
struct Leftovers {
    pid: Option<u32>,
    dir: PathBuf,
}

impl Drop for Leftovers {
    fn drop(&mut self) {
        if let Some(pid) = self.pid {
            for ns in namespaces_of(pid) {
                let pids = Command::new("ip").args(["netns", "pids", &ns]).output();
                for p in pids
                    .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
                    .unwrap_or_default()
                    .split_whitespace()
                    .filter_map(|p| p.parse::<i32>().ok())
                {
                    // SAFETY: kill(2) on a process of a namespace this test's script made.
                    unsafe {
                        libc::kill(p, libc::SIGKILL);
                    }
                }
                let _ = Command::new("ip").args(["netns", "del", &ns]).status();
            }
        }
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// The `ledger:` rows of the script's output: (actor or "total", the counted columns in the
/// printed order: trained stale rejected unused after_end lost produced).
fn ledger_rows(log: &str) -> Vec<(String, Vec<u64>)> {
    log.lines()
        .filter_map(|l| l.strip_prefix("ledger:"))
        .filter_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            let nums: Option<Vec<u64>> = f.get(2..)?.iter().map(|x| x.parse().ok()).collect();
            Some((f.first()?.to_string(), nums.filter(|n| n.len() == 7)?))
        })
        .collect()
}

#[test]
fn run_hosts_sh_runs_three_hosts_with_a_balanced_ledger_and_leaves_no_namespace() {
    if Hosts::skip() {
        return;
    }
    // Outside /tmp: every host has its own /tmp, but sees the rest of the file system.
    let target = bin_dir()
        .parent()
        .map(Path::to_path_buf)
        .expect("target/release has a parent");
    let dir = target.join(format!("deploy-hosts-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("the target dir is writable");
    let mut leftovers = Leftovers {
        pid: None,
        dir: dir.clone(),
    };
    // 20 s of join grace: every update trains on all three actors even when one host's bridge
    // finds the learner's a moment later.
    let cfg = small_config(&dir, N_STEPS, N_ACTORS, UPDATES, "sync");
    let text = std::fs::read_to_string(&cfg).expect("small_config wrote it");
    std::fs::write(
        &cfg,
        text.replace("join_grace_s = 1.0", "join_grace_s = 20.0"),
    )
    .expect("the test dir is writable");
    let run = dir.join("run");
    let logs = temp_dir("deploy-hosts");

    let mut cmd = deploy_script("run-hosts.sh");
    cmd.args(["--hosts", "3", "--no-eval", "--config"])
        .arg(&cfg)
        .arg("--run-dir")
        .arg(&run)
        .env("CARGO_TARGET_DIR", &target);
    let mut script = Proc::spawn("run-hosts", &mut cmd, &logs);
    leftovers.pid = Some(script.pid());
    let (st, _) = script.expect_exit(Duration::from_secs(240));
    let log = script.log();
    assert!(st.success(), "run-hosts.sh failed ({st}): {log}");
    assert!(
        log.contains("bridges: TLS with mutual authentication"),
        "the bridges use TLS: {log}"
    );

    let rows = ledger_rows(&log);
    let (total, actors): (Vec<_>, Vec<_>) = rows.iter().partition(|(a, _)| a == "total");
    assert_eq!(total.len(), 1, "one total row: {log}");
    assert_eq!(actors.len(), N_ACTORS, "a row per remote actor: {log}");
    for (a, c) in &rows {
        assert_eq!(
            c[..6].iter().sum::<u64>(),
            c[6],
            "row {a} unbalanced: {log}"
        );
    }
    for k in 0..7 {
        let sum: u64 = actors.iter().map(|(_, c)| c[k]).sum();
        assert_eq!(total[0].1[k], sum, "the total is the rows' sum: {log}");
    }
    let t = &total[0].1;
    assert_eq!(t[5], 0, "lost fragments: {log}");
    assert!(log.contains("ledger: balanced"), "{log}");
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(run.join("summary.json")).expect("the learner wrote summary.json"),
    )
    .expect("summary.json is JSON");
    let updates = summary["updates"].as_u64().expect("updates in the summary");
    assert_eq!(updates, UPDATES as u64, "{summary}");
    assert_eq!(
        t[0],
        updates * N_ACTORS as u64,
        "trained = updates × actors: {log}"
    );
    assert_eq!(assert_ledger_balanced(&summary, 0)["trained"], t[0]);

    assert!(
        namespaces_of(script.pid()).is_empty(),
        "namespaces left: {:?}",
        namespaces_of(script.pid())
    );
    assert!(log.contains("removed"), "{log}");
}
