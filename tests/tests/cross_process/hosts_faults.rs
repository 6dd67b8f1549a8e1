//! Faults of a run across hosts (issue 18): a 30 s cut of an actor host's link, kill -9 and
//! restart of either bridge, random loss with a rate limit, a rogue peer without the
//! credentials. Every run completes and its ledger balances; nothing is lost except, when an
//! actor host's bridge is killed, exactly the fragments it held unacknowledged.
//!
//! Three hosts: the learner and its bridge on host 0, actors 0 and 1 on host 1, actor 2 on
//! host 2. Where a run must outlast a fault, host 1's link is limited to a rate that paces the
//! updates at about a second each (the learner waits for its fragments), so the run's length is
//! set by the link, not by how fast this machine happens to be.

use std::time::{Duration, Instant};

use quadgain_tests::across::{self, Auth};
use quadgain_tests::hosts::Hosts;
use quadgain_tests::*;

use crate::small_config;

const N_STEPS: usize = 256;
const N_ACTORS: usize = 3;

/// The test's config: [`small_config`] with a long join grace (a bridge's discovery and
/// restart take seconds) and `mode`.
fn config_text(dir: &std::path::Path, updates: usize, mode: &str) -> String {
    let cfg = small_config(dir, N_STEPS, N_ACTORS, updates, mode);
    let text = std::fs::read_to_string(&cfg).expect("small_config wrote it");
    assert_eq!(text.matches("join_grace_s = 1.0").count(), 1, "{text}");
    text.replace("join_grace_s = 1.0", "join_grace_s = 20.0")
}

/// A run of the layout above, its processes, and the log directory.
struct Run {
    // Dropped first (killed), then the hosts.
    learner: Proc,
    bridges: Vec<Option<Proc>>,
    actors: Vec<Proc>,
    id: TestRunId,
    auth: Auth,
    log: TestDir,
    hosts: Hosts,
}

impl Run {
    fn start(tag: &str, updates: usize, mode: &str, auth: Auth, pace_host_1: bool) -> Run {
        let log = temp_dir(tag);
        let hosts = Hosts::create(tag, 3);
        if auth == Auth::Tls {
            across::make_credentials(&hosts, &log, None);
        }
        if pace_host_1 {
            // Two 18 kB fragments (and states) a round one way, 39 kB of weights the other.
            hosts.rate_limit(1, "512kbit").expect("tc works");
        }
        let id = run_id(tag);
        let learner = across::start_learner(&hosts, &id, &config_text(&log, updates, mode), &log);
        let mut run = Run {
            learner,
            bridges: Vec::new(),
            actors: Vec::new(),
            id,
            auth,
            log,
            hosts,
        };
        for i in 0..3 {
            let b = run.bridge(i, &format!("bridge-{i}"));
            run.bridges.push(Some(b));
        }
        for (h, a) in [(1usize, 0u32), (1, 1), (2, 2)] {
            let p = across::start_actor(&run.hosts, h, &run.id, a, &run.log);
            run.actors.push(p);
        }
        run
    }

    /// Start host `i`'s bridge (actor hosts keep a status file).
    fn bridge(&self, i: usize, name: &str) -> Proc {
        let extra: Vec<String> = if i == 0 {
            Vec::new()
        } else {
            vec!["--status-file".into(), "/tmp/bridge-status.json".into()]
        };
        across::start_bridge(&self.hosts, i, &self.id, self.auth, &extra, name, &self.log)
    }

    fn wait_updates(&self, n: usize, timeout: Duration) {
        assert!(
            wait_until(timeout, || across::updates_done(&self.hosts) >= n),
            "fewer than {n} updates within {timeout:?}: {}",
            self.learner.log()
        );
    }

    /// Host `i`'s bridge status file, if written.
    fn status(&self, i: usize) -> Option<serde_json::Value> {
        let text = std::fs::read_to_string(across::host_file(&self.hosts, i, "bridge-status.json"))
            .ok()?;
        serde_json::from_str(&text).ok()
    }

    /// The learner's summary once it completed the run; every actor and bridge exits cleanly.
    fn finish(&mut self, updates: usize, timeout: Duration) -> serde_json::Value {
        let (st, out) = self.learner.expect_exit(timeout);
        assert!(st.success(), "learner failed: {}", self.learner.log());
        let summary: serde_json::Value =
            serde_json::from_str(out.trim()).expect("the learner prints its summary as JSON");
        // Rounds with an actor missing hold fewer steps: the run takes more updates to reach
        // its total.
        let total = (N_STEPS * N_ACTORS * updates) as u64;
        assert!(summary["env_steps"].as_u64() >= Some(total), "{summary}");
        assert!(
            summary["updates"].as_u64() >= Some(updates as u64),
            "{summary}"
        );
        expect_actors_exit_cleanly(&mut self.actors, Duration::from_secs(30));
        for (i, b) in self.bridges.iter_mut().enumerate() {
            let Some(b) = b else { continue };
            let (st, out) = b.expect_exit(Duration::from_secs(30));
            assert!(st.success(), "bridge {i} ends by itself: {}", b.log());
            let r: serde_json::Value =
                serde_json::from_str(out.trim()).expect("a bridge prints its summary as JSON");
            assert_eq!(r["end"], "run_ended", "bridge {i}: {r}");
        }
        summary
    }
}

/// The rows of `actor` in the ledger.
fn rows_of(summary: &serde_json::Value, actor: u32) -> Vec<serde_json::Value> {
    summary["ledger"]
        .as_array()
        .expect("the summary has a ledger")
        .iter()
        .filter(|r| r["actor_id"] == actor)
        .cloned()
        .collect()
}

fn sum(rows: &[serde_json::Value], k: &str) -> u64 {
    rows.iter().map(|r| r[k].as_u64().unwrap_or(0)).sum()
}

#[test]
fn a_30_s_cut_of_an_actor_hosts_link_mid_run_completes_with_nothing_lost() {
    if Hosts::skip() {
        return;
    }
    const UPDATES: usize = 45;
    let mut run = Run::start("cut", UPDATES, "sync", Auth::Plain, true);
    run.wait_updates(3, Duration::from_secs(90));
    run.hosts.cut(2).expect("ip works");
    let t_cut = Instant::now();
    // The learner does not wait past its stall timeout: host 1's actors go on training.
    let at_cut = across::updates_done(&run.hosts);
    run.wait_updates(at_cut + 3, Duration::from_secs(25));
    std::thread::sleep(Duration::from_secs(30).saturating_sub(t_cut.elapsed()));
    run.hosts.heal(2).expect("ip works");
    let at_heal = across::updates_done(&run.hosts);
    assert!(
        at_heal < UPDATES,
        "the run must outlast the cut (paced by host 1's link): {at_heal} updates done"
    );
    let s = run.finish(UPDATES, Duration::from_secs(180));
    assert_ledger_balanced(&s, 0);
    assert!(
        s["actors_stalled"].as_u64() >= Some(1),
        "actor 2 stalled: {s}"
    );
    let joins = run
        .learner
        .log()
        .matches("actor joined actor_id=2 ")
        .count();
    assert!(joins >= 2, "actor 2 joined again after the heal: {joins}");
    let a2 = rows_of(&s, 2);
    assert!(sum(&a2, "trained") > 0, "{s}");
}

#[test]
fn kill_9_and_restart_of_the_learner_hosts_bridge_lose_nothing() {
    if Hosts::skip() {
        return;
    }
    const UPDATES: usize = 16;
    let mut run = Run::start("killlh", UPDATES, "sync", Auth::Plain, true);
    run.wait_updates(3, Duration::from_secs(90));
    let mut old = run.bridges[0].take().expect("bridge 0 runs");
    old.kill();
    std::thread::sleep(Duration::from_millis(500));
    let b = run.bridge(0, "bridge-0-again");
    run.bridges[0] = Some(b);
    let at_restart = across::updates_done(&run.hosts);
    assert!(at_restart < UPDATES, "the run outlasts the restart");
    let s = run.finish(UPDATES, Duration::from_secs(180));
    assert_ledger_balanced(&s, 0);
    // What the killed bridge handed over without acknowledging came again: dropped by the
    // learner as second copies, never trained twice (the balance above counts each once).
    assert!(s["fragments_duplicate"].as_u64().is_some(), "{s}");
}

#[test]
fn kill_9_of_an_actor_hosts_bridge_loses_exactly_what_it_held_unacknowledged() {
    if Hosts::skip() {
        return;
    }
    const UPDATES: usize = 40;
    let mut run = Run::start("killah", UPDATES, "sync", Auth::Plain, true);
    // Host 2 sends slowly (its fragment and state take about a second to cross; the weights
    // come back at full speed), so actor 2's fragment is mostly on its way.
    run.hosts.rate_limit_out(2, "128kbit").expect("tc works");
    run.wait_updates(3, Duration::from_secs(90));
    // Cut host 2's link (the queue on it goes with it) while its bridge holds a fragment that
    // has not crossed; once that stays so for a second, kill the bridge. The cut comes just
    // after the bridge took a new fragment (it needs over a second to cross at 128 kbit/s),
    // never just after a delivery: that fragment's acknowledgement may still be on its way
    // back, so the bridge would count it as held although the learner has it.
    let fragments_taken = |run: &Run| run.status(2).and_then(|s| s["fragments"].as_u64());
    let mut held = 0;
    for attempt in 0..8 {
        let before = fragments_taken(&run).unwrap_or(0);
        assert!(
            wait_until(Duration::from_secs(10), || fragments_taken(&run)
                > Some(before)),
            "host 2's bridge takes a new fragment within 10 s (it had taken {before})"
        );
        run.hosts.cut(2).expect("ip works");
        let mut last = None;
        let mut since = Instant::now();
        wait_until(Duration::from_secs(5), || {
            let now = run.status(2).and_then(|s| s["unacked_fragments"].as_u64());
            if now != last {
                last = now;
                since = Instant::now();
            }
            since.elapsed() >= Duration::from_secs(1)
        });
        held = last.unwrap_or(0);
        if held >= 1 {
            break;
        }
        // It had just delivered: try again a moment later.
        run.hosts.heal(2).expect("ip works");
        assert!(
            attempt < 7,
            "host 2's bridge never held a fragment at a cut"
        );
        std::thread::sleep(Duration::from_millis(700));
    }
    let mut old = run.bridges[2].take().expect("bridge 2 runs");
    old.kill();
    // Past zenoh's lease, host 0 has closed the dead bridge's session: nothing of it crosses
    // after the heal.
    std::thread::sleep(Duration::from_secs(12));
    assert!(
        across::updates_done(&run.hosts) < UPDATES,
        "the run outlasts the bridge's restart (paced by host 1's link)"
    );
    run.hosts.heal(2).expect("ip works");
    let b = run.bridge(2, "bridge-2-again");
    run.bridges[2] = Some(b);
    let s = run.finish(UPDATES, Duration::from_secs(180));
    assert_ledger_balanced(&s, held);
    let a2 = rows_of(&s, 2);
    assert_eq!(sum(&a2, "lost"), held, "the lost are actor 2's: {s}");
    assert!(
        run.learner
            .log()
            .matches("actor joined actor_id=2 ")
            .count()
            >= 2,
        "actor 2 came back through the new bridge"
    );
}

#[test]
fn one_percent_loss_and_a_100_mbit_limit_in_async_mode_lose_nothing() {
    if Hosts::skip() {
        return;
    }
    const UPDATES: usize = 30;
    let mut run = Run::start("loss", UPDATES, "async", Auth::Plain, false);
    run.hosts.drop_random(2, 1).expect("nft works");
    run.hosts.rate_limit(2, "100mbit").expect("tc works");
    let s = run.finish(UPDATES, Duration::from_secs(180));
    let total = assert_ledger_balanced(&s, 0);
    assert!(total["trained"].as_u64() >= Some(UPDATES as u64), "{s}");
    assert!(sum(&rows_of(&s, 2), "trained") > 0, "host 2 took part: {s}");
}

#[test]
fn with_tls_a_rogue_peer_without_the_credentials_gets_nothing_and_injects_nothing() {
    if Hosts::skip() {
        return;
    }
    const UPDATES: usize = 8;
    // Hosts 0 and 1 share the deployment's CA; host 2 has a CA of its own: a rogue.
    let log = temp_dir("rogue");
    let hosts = Hosts::create("rogue", 3);
    across::make_credentials(&hosts, &log, Some(2));
    let id = run_id("rogue");
    let mut learner = across::start_learner(&hosts, &id, &config_text(&log, UPDATES, "sync"), &log);
    let _b0 = across::start_bridge(&hosts, 0, &id, Auth::Tls, &[], "bridge-0", &log);
    let mut b1 = across::start_bridge(&hosts, 1, &id, Auth::Tls, &[], "bridge-1", &log);
    let mut rogue = across::start_bridge(&hosts, 2, &id, Auth::Tls, &[], "rogue", &log);
    let mut rogue_actor = across::start_actor(&hosts, 2, &id, 7, &log);
    let mut actors: Vec<Proc> = (0..N_ACTORS as u32)
        .map(|a| across::start_actor(&hosts, 1, &id, a, &log))
        .collect();
    let (st, out) = learner.expect_exit(Duration::from_secs(120));
    assert!(st.success(), "learner failed: {}", learner.log());
    let s: serde_json::Value = serde_json::from_str(out.trim()).expect("JSON summary");
    assert_eq!(s["updates"], UPDATES as u64, "{s}");
    let total = assert_ledger_balanced(&s, 0);
    assert_eq!(total["trained"], (UPDATES * N_ACTORS) as u64, "{s}");
    // Nothing of the rogue reached the learner: no row of actor 7, nothing rejected or foreign.
    assert!(rows_of(&s, 7).is_empty(), "{s}");
    assert_eq!(s["messages_rejected"], 0, "{s}");
    assert_eq!(s["fragments_foreign"], 0, "{s}");
    expect_actors_exit_cleanly(&mut actors, Duration::from_secs(30));
    let (st, _) = b1.expect_exit(Duration::from_secs(30));
    assert!(
        st.success(),
        "host 1's bridge ends with the run: {}",
        b1.log()
    );
    // And nothing reached the rogue: its bridge never got a peer nor a message, its actor no
    // weights.
    rogue.signal(libc::SIGTERM);
    let (_, out) = rogue.expect_exit(Duration::from_secs(30));
    let r: serde_json::Value = serde_json::from_str(out.trim()).expect("JSON summary");
    assert_eq!(
        (r["received"].as_u64(), r["peers_seen"].as_u64()),
        (Some(0), Some(0)),
        "{r}"
    );
    // The rogue's bridge never had the learner's Hello, so it never served the run's services
    // on host 2: its actor is still waiting for them.
    assert!(
        rogue_actor.wait_timeout(Duration::ZERO).is_none()
            && !rogue_actor.log().contains("joining"),
        "the rogue's actor found services: {}",
        rogue_actor.log()
    );
    rogue_actor.kill();
}
