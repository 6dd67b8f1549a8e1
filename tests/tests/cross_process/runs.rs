//! Whole runs: a short run's policy version rises; the same sync run twice is bit-identical.

use std::time::Duration;

use quadgain_tests::*;

use crate::small_config;

fn short_run(tag: &str) -> (std::path::PathBuf, serde_json::Value) {
    let dir = temp_dir(tag);
    let run = dir.join("run");
    let cfg = small_config(&dir, 512, 3, 5, "sync");
    let id = run_id(tag);
    let mut learner = Proc::spawn(
        "learner",
        &mut learner_cmd(&id, &run, &["--config", cfg.to_str().unwrap()]),
        &dir,
    );
    let mut actors: Vec<Proc> = (0..3)
        .map(|i| {
            Proc::spawn(
                &format!("actor-{i}"),
                &mut actor_cmd(&id, &["--actor-id", &i.to_string()]),
                &dir,
            )
        })
        .collect();
    let (st, out) = learner.expect_exit(Duration::from_secs(90));
    assert!(st.success(), "learner failed: {}", learner.log());
    for a in &mut actors {
        let (st, _) = a.expect_exit(Duration::from_secs(15));
        assert!(
            st.success(),
            "{} should exit 0 on shutdown: {}",
            a.name,
            a.log()
        );
    }
    let summary: serde_json::Value =
        serde_json::from_str(out.trim()).expect("the learner prints its summary as JSON");
    (run, summary)
}

#[test]
fn a_short_run_with_three_actors_completes_and_its_policy_version_rises() {
    let (run, summary) = short_run("short");
    assert_eq!(summary["updates"], 5);
    assert_eq!(summary["env_steps"], 5 * 3 * 512);
    assert_eq!(summary["messages_rejected"], 0);
    assert_eq!(summary["fragments_accepted"], 15);
    let m = metrics(&run);
    let versions: Vec<u64> = m
        .iter()
        .map(|l| l["policy_version"].as_u64().unwrap())
        .collect();
    assert_eq!(versions, vec![1, 2, 3, 4, 5]);
    for l in &m {
        assert_eq!(
            l["samples"],
            3 * 512,
            "every update trains on all three actors"
        );
        assert_eq!(l["actors_alive"], 3);
        assert_eq!(
            l["policy_lag_mean"], 0.0,
            "sync mode trains on the newest policy only"
        );
    }
    assert!(run.join("checkpoints/latest.ckpt").exists());
    assert!(run.join("config.toml").exists());
}

#[test]
fn the_same_sync_run_twice_is_bit_identical() {
    let (a, _) = short_run("repro-a");
    let (b, _) = short_run("repro-b");
    let ca = std::fs::read(a.join("checkpoints/latest.ckpt")).unwrap();
    let cb = std::fs::read(b.join("checkpoints/latest.ckpt")).unwrap();
    assert!(
        ca == cb,
        "checkpoints differ between two runs with the same seed"
    );
    let timing = [
        "wall_s",
        "env_steps_per_s",
        "ipc_latency_us_max",
        "wait_s",
        "update_s",
    ];
    let strip = |m: Vec<serde_json::Value>| -> Vec<serde_json::Value> {
        m.into_iter()
            .map(|mut l| {
                for k in timing {
                    l.as_object_mut().unwrap().remove(k);
                }
                l
            })
            .collect()
    };
    assert_eq!(
        strip(metrics(&a)),
        strip(metrics(&b)),
        "metrics differ (timings aside)"
    );
}

#[test]
fn a_sync_service_run_equals_the_in_process_reference_bit_for_bit() {
    // Three actor processes × 1 env over iceoryx2 against the single-process loop of the
    // learner crate with 3 envs: same seeds, same rollouts, same assembly, same updates.
    let dir = temp_dir("equiv");
    let run = dir.join("run");
    let cfg_path = small_config(&dir, 512, 3, 4, "sync");
    let id = run_id("equiv");
    let mut learner = Proc::spawn(
        "learner",
        &mut learner_cmd(
            &id,
            &run,
            &["--config", cfg_path.to_str().unwrap(), "--seed", "3"],
        ),
        &dir,
    );
    let _actors: Vec<Proc> = (0..3)
        .map(|i| {
            Proc::spawn(
                &format!("actor-{i}"),
                &mut actor_cmd(&id, &["--actor-id", &i.to_string()]),
                &dir,
            )
        })
        .collect();
    let (st, _) = learner.expect_exit(Duration::from_secs(90));
    assert!(st.success(), "learner: {}", learner.log());
    let service =
        quadgain_protocol::checkpoint::Checkpoint::load(&run.join("checkpoints/latest.ckpt"))
            .expect("the run's final checkpoint loads");

    let mut cfg = quadgain_learner::run_config::RunConfig::load(&cfg_path)
        .unwrap()
        .ppo;
    cfg.seed = 3;
    let mut reference = quadgain_learner::InprocTrainer::new(cfg).unwrap();
    reference.run(|_| {});
    assert_eq!(
        reference.ppo().policy_version(),
        service.header.policy_version
    );
    assert_eq!(reference.env_steps(), service.header.env_steps);
    let differing = service
        .params
        .iter()
        .zip(reference.ppo().params())
        .filter(|(a, b)| a.to_bits() != b.to_bits())
        .count();
    assert_eq!(
        differing,
        0,
        "{differing} of {} parameters differ",
        service.params.len()
    );
}
