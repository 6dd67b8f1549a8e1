//! The run's contract reaches every actor through the protocol: an actor started with only
//! `--run-id` flies the run's plant (here `real`, checked bit for bit against the in-process
//! loop on that plant), and an actor whose own flags conflict with the run's contract exits
//! non-zero naming the setting, before it makes a single fragment.

use std::time::Duration;

use quadgain_mdp::{QuadParams, Task};
use quadgain_study::InprocTrainer;
use quadgain_tests::*;

use crate::small_config;

#[test]
fn an_actor_whose_flags_conflict_with_the_runs_contract_exits_naming_the_setting() {
    // The reproduction of the defect: a learner training the ideal plant, an actor told
    // `--plant real`. Before the contract it was accepted and trained on, silently.
    let dir = temp_dir("conflict");
    let run = dir.join("run");
    let cfg = small_config(&dir, 256, 1, 2, "sync");
    let id = run_id("conflict");
    let mut learner = start_learner(&id, &run, &cfg, &dir);
    let mut real = Proc::spawn(
        "actor-real",
        &mut actor_cmd(&id, &["--actor-id", "1", "--plant", "real"]),
        &dir,
    );
    let (st, _) = real.expect_exit(Duration::from_secs(20));
    assert!(
        !st.success(),
        "a conflicting actor must fail: {}",
        real.log()
    );
    assert!(
        real.log()
            .contains("env.plant is real here but ideal in the run"),
        "the error names the setting and both values: {}",
        real.log()
    );
    // A run file that disagrees on an actor-side PPO key is refused the same way.
    let other = dir.join("other.toml");
    std::fs::write(&other, "[ppo]\ngamma = 0.95\n").expect("temp dir is writable");
    let mut gamma = Proc::spawn(
        "actor-gamma",
        &mut actor_cmd(
            &id,
            &["--actor-id", "2", "--env-config", other.to_str().unwrap()],
        ),
        &dir,
    );
    let (st, _) = gamma.expect_exit(Duration::from_secs(20));
    assert!(!st.success(), "{}", gamma.log());
    assert!(
        gamma
            .log()
            .contains("ppo.gamma is 0.95 here but 0.99 in the run"),
        "{}",
        gamma.log()
    );
    // The run's own config as a check passes, and that actor completes the run.
    let mut good = Proc::spawn(
        "actor",
        &mut actor_cmd(
            &id,
            &["--actor-id", "0", "--env-config", cfg.to_str().unwrap()],
        ),
        &dir,
    );
    let (st, out) = learner.expect_exit(Duration::from_secs(60));
    assert!(st.success(), "learner: {}", learner.log());
    let s: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(s["updates"], 2, "{s}");
    assert_eq!(s["fragments_trained"], 2, "{s}");
    assert_eq!(
        s["messages_rejected"], 0,
        "the conflicting actors sent nothing: {s}"
    );
    let (st, _) = good.expect_exit(Duration::from_secs(15));
    assert!(st.success(), "{}", good.log());
}

#[test]
fn an_actor_started_by_hand_without_flags_flies_the_runs_real_plant() {
    let dir = temp_dir("adopt");
    let run = dir.join("run");
    let cfg = small_config(&dir, 256, 1, 3, "sync");
    let text = std::fs::read_to_string(&cfg).unwrap() + "\n[env]\nplant = \"real\"\n";
    std::fs::write(&cfg, text).unwrap();
    let id = run_id("adopt");
    // The launcher with --actors 0 (what `deploy/run-local.sh --actors 0` runs once built): its
    // learner waits for actors started by hand.
    let mut launcher = Proc::spawn(
        "launcher",
        std::process::Command::new(bin("quadgain-run"))
            .args(["--actors", "0", "--seed", "5", "--no-eval", "--run-id", &id])
            .arg("--config")
            .arg(&cfg)
            .arg("--run-dir")
            .arg(&run),
        &dir,
    );
    let mut actor = Proc::spawn("actor", &mut actor_cmd(&id, &["--actor-id", "0"]), &dir);
    let (st, _) = launcher.expect_exit(Duration::from_secs(90));
    assert!(st.success(), "launcher: {}", launcher.log());
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(run.join("summary.json")).expect("the learner's summary"),
    )
    .unwrap();
    assert_eq!(s["fragments_trained"], 3, "{s}");
    assert_eq!(s["messages_rejected"], 0, "{s}");
    let (st, _) = actor.expect_exit(Duration::from_secs(15));
    assert!(st.success(), "{}", actor.log());
    assert!(
        actor.log().contains("flying the run's contract") && actor.log().contains("\"real\""),
        "the actor says what it flies: {}",
        actor.log()
    );

    // Bit for bit the in-process loop on the real plant, and not the one on the ideal plant.
    let service =
        quadgain_protocol::checkpoint::Checkpoint::load(&run.join("checkpoints/latest.ckpt"))
            .expect("the run's final checkpoint loads");
    let mut ppo = quadgain_learner::run_config::RunConfig::load(&cfg)
        .unwrap()
        .ppo;
    ppo.seed = 5;
    let differing = |plant: QuadParams| {
        let mut reference = InprocTrainer::with_env(ppo.clone(), plant, Task::training()).unwrap();
        reference.run(|_| {});
        assert_eq!(reference.env_steps(), service.header.env_steps);
        service
            .params
            .iter()
            .zip(reference.ppo().params())
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count()
    };
    assert_eq!(
        differing(QuadParams::REAL),
        0,
        "the actor flew the real plant"
    );
    assert!(
        differing(QuadParams::SPEC) > 0,
        "the plant matters to the result (else this test could not fail)"
    );
}
