//! 128 actors over 4 actor hosts (issue 18, item 6): the learner and its bridge on host 0, an
//! actor-host bridge and 32 actors on each of hosts 1–4 (namespaces with their own `/dev/shm`).
//! Oversubscribed on 2 cores, but correct: every actor joins and trains in every update, the
//! ledger balances with nothing lost, and the learner host's memory stays bounded (the bridge
//! sends for each remote actor through sender ports only, so the weights' subscribers — which
//! size the weights' shared memory — stay the local ones).

use std::time::Duration;

use quadgain_tests::across::{self, Auth};
use quadgain_tests::hosts::Hosts;
use quadgain_tests::*;

const HOSTS: usize = 4;
const PER_HOST: u32 = 32;
const ACTORS: usize = HOSTS * PER_HOST as usize;
const N_STEPS: usize = 16;
const UPDATES: usize = 2;

/// Kilobytes a host's `/dev/shm` holds (tmpfs: its allocated blocks).
fn shm_kib(hosts: &Hosts, i: usize) -> u64 {
    let out = std::process::Command::new("du")
        .arg("-sk")
        .arg(hosts.path_on(i, "/dev/shm"))
        .output()
        .expect("du runs");
    String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .next()
        .and_then(|n| n.parse().ok())
        .expect("du prints a size")
}

#[test]
fn a_run_of_128_actors_over_4_hosts_trains_every_actor_and_loses_nothing() {
    if Hosts::skip() {
        return;
    }
    let log = temp_dir("scale");
    let hosts = Hosts::create("scale", HOSTS + 1);
    let id = run_id("scale");
    // One environment per actor; generous grace and stall timeout: 128 processes start and
    // step on 2 cores.
    let config = format!(
        "[run]\nmode = \"sync\"\njoin_grace_s = 300.0\nstall_timeout_s = 300.0\n\n[ppo]\n\
         n_steps = {N_STEPS}\nn_envs = {ACTORS}\ntotal_timesteps = {}\nn_epochs = 1\n",
        N_STEPS * ACTORS * UPDATES
    );
    let mut learner = across::start_learner(&hosts, &id, &config, &log);
    let mut bridges: Vec<Proc> = (0..=HOSTS)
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
    let mut actors: Vec<Proc> = Vec::new();
    for h in 1..=HOSTS {
        for k in 0..PER_HOST {
            let a = (h as u32 - 1) * PER_HOST + k;
            actors.push(across::start_actor(&hosts, h, &id, a, &log));
        }
    }
    // Memory while the run is on (after its first update).
    assert!(
        wait_until(Duration::from_secs(400), || across::updates_done(&hosts)
            >= 1),
        "no update: {}",
        learner.log()
    );
    let shm_learner_host = shm_kib(&hosts, 0);
    let shm_actor_host = shm_kib(&hosts, 1);
    let (st, out) = learner.expect_exit(Duration::from_secs(400));
    assert!(st.success(), "learner failed: {}", learner.log());
    let s: serde_json::Value = serde_json::from_str(out.trim()).expect("JSON summary");
    assert_eq!(s["updates"], UPDATES as u64, "{s}");
    let total = assert_ledger_balanced(&s, 0);
    assert_eq!(
        total["trained"],
        (ACTORS * UPDATES) as u64,
        "every actor trained in every update: {s}"
    );
    let rows = s["ledger"].as_array().expect("a ledger");
    let ids: std::collections::BTreeSet<u64> =
        rows.iter().filter_map(|r| r["actor_id"].as_u64()).collect();
    assert_eq!(ids.len(), ACTORS, "one row per actor: {s}");
    assert_eq!(s["messages_rejected"], 0, "{s}");
    let rss_mib = s["peak_rss_kib"].as_u64().expect("peak RSS") / 1024;
    eprintln!(
        "128 actors over 4 hosts: learner peak RSS {rss_mib} MiB; /dev/shm during the run: \
         learner host {shm_learner_host} KiB, actor host 1 {shm_actor_host} KiB"
    );
    // Bounds with room (measured: see docs/bridge.md "Scale"): the weights' memory grows with
    // the local subscribers only, the fragments' with the senders that exist.
    assert!(rss_mib < 512, "learner peak RSS {rss_mib} MiB");
    assert!(
        shm_learner_host < 1024 * 1024,
        "learner host /dev/shm {shm_learner_host} KiB"
    );
    expect_actors_exit_cleanly(&mut actors, Duration::from_secs(120));
    for (i, b) in bridges.iter_mut().enumerate() {
        let (st, _) = b.expect_exit(Duration::from_secs(60));
        assert!(st.success(), "bridge {i} ends by itself: {}", b.log());
    }
}
