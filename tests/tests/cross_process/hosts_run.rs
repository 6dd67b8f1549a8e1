//! A run across hosts (issue 18): the learner and a learner-host bridge on host 0, an
//! actor-host bridge and actors on hosts 1 and 2 (network and mount namespaces of
//! [`quadgain_tests::hosts`], each with its own `/dev/shm` and `/tmp`), plain TCP between the
//! bridges. The run completes with a balanced ledger, nothing lost, and its final checkpoint is
//! bit for bit the one of the same run on one host.

use std::time::Duration;

use quadgain_tests::across::{self, Auth};
use quadgain_tests::hosts::Hosts;
use quadgain_tests::*;

use crate::small_config;

const N_STEPS: usize = 256;
const N_ACTORS: usize = 3;
const UPDATES: usize = 6;

/// The test's config text: [`small_config`] with 20 s of join grace (every update trains on
/// all three actors even when one starts late: the bridges' discovery takes a moment).
fn config_text(dir: &std::path::Path) -> String {
    let cfg = small_config(dir, N_STEPS, N_ACTORS, UPDATES, "sync");
    let text = std::fs::read_to_string(&cfg).expect("small_config wrote it");
    assert_eq!(text.matches("join_grace_s = 1.0").count(), 1, "{text}");
    text.replace("join_grace_s = 1.0", "join_grace_s = 20.0")
}

/// The same run on one host: its final checkpoint's bytes.
fn one_host_checkpoint() -> Vec<u8> {
    let dir = temp_dir("br-ref");
    let run = dir.join("run");
    let cfg = dir.join("ref.toml");
    std::fs::write(&cfg, config_text(&dir)).expect("temp dir is writable");
    let id = run_id("br-ref");
    let (mut learner, mut actors) = start_run(
        &id,
        &run,
        &dir,
        &["--config", cfg.to_str().expect("UTF-8 test path")],
        N_ACTORS as u32,
    );
    let (st, _) = learner.expect_exit(Duration::from_secs(120));
    assert!(st.success(), "reference learner failed: {}", learner.log());
    expect_actors_exit_cleanly(&mut actors, Duration::from_secs(15));
    std::fs::read(run.join("checkpoints/latest.ckpt")).expect("the reference run checkpointed")
}

#[test]
fn a_run_across_three_hosts_equals_the_same_run_on_one_host() {
    if Hosts::skip() {
        return;
    }
    let reference = one_host_checkpoint();

    let log = temp_dir("hosts-run");
    let hosts = Hosts::create("br", 3);
    let id = run_id("br");
    let mut learner = across::start_learner(&hosts, &id, &config_text(&log), &log);
    let _bridges: Vec<Proc> = (0..3)
        .map(|i| {
            across::start_bridge(
                &hosts,
                i,
                &id,
                Auth::Plain,
                &[],
                &format!("bridge-{i}"),
                &log,
            )
        })
        .collect();
    // Actors 0 and 1 on host 1, actor 2 on host 2; each waits for its host's services.
    let mut actors: Vec<Proc> = [(1usize, 0u32), (1, 1), (2, 2)]
        .iter()
        .map(|&(h, a)| across::start_actor(&hosts, h, &id, a, &log))
        .collect();

    let (st, out) = learner.expect_exit(Duration::from_secs(180));
    assert!(st.success(), "learner failed: {}", learner.log());
    let summary: serde_json::Value =
        serde_json::from_str(out.trim()).expect("the learner prints its summary as JSON");
    let ledger = assert_ledger_balanced(&summary, 0);
    assert_eq!(
        ledger["trained"],
        (UPDATES * N_ACTORS) as u64,
        "every update trained on all three remote actors: {summary}"
    );
    assert_eq!(summary["updates"], UPDATES as u64);
    assert_eq!(summary["messages_rejected"], 0, "{summary}");
    expect_actors_exit_cleanly(&mut actors, Duration::from_secs(30));
    let across =
        std::fs::read(hosts.path_on(0, format!("{}/checkpoints/latest.ckpt", across::RUN_DIR)))
            .expect("the run across hosts checkpointed");
    assert!(
        across == reference,
        "the final checkpoint across hosts differs from the same run on one host"
    );
}
