//! The live evaluator following a real run to its end, and the run's TensorBoard files.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use quadgain_learner::tensorboard::{What, read_events};
use quadgain_tests::*;

use crate::small_config;

fn json_lines(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(|l| serde_json::from_str(l).expect("one JSON object per line"))
        .collect()
}

#[test]
fn the_live_evaluator_follows_a_run_to_its_final_version_and_tensorboard_files_parse() {
    let dir = temp_dir("live");
    let run = dir.join("run");
    let cfg = small_config(&dir, 512, 3, 5, "sync");
    let id = run_id("live");
    let (st, _, log) = run_with_timeout(
        "run-local",
        Command::new(bin("quadgain-run"))
            .args(["--config", cfg.to_str().unwrap(), "--run-dir"])
            .arg(&run)
            .args(["--run-id", &id, "--live-eval", "--no-eval"]),
        &dir,
        Duration::from_secs(120),
    );
    assert!(st.success(), "the run failed: {log}");
    // The follower outlives the learner and actors; the launcher cleans up after all of them.
    let domain = quadgain_protocol::transport::RunDomain::new(&id).unwrap();
    assert_eq!(domain.shm_files(), Vec::<std::path::PathBuf>::new());
    assert!(
        !domain.root_dir().exists(),
        "{} is left",
        domain.root_dir().display()
    );
    let follower_log = std::fs::read_to_string(run.join("logs/follower.log")).unwrap();
    assert!(
        follower_log.contains("end=Shutdown") && !follower_log.contains("rejected"),
        "{follower_log}"
    );

    // The curve: rising versions ending at the final one, each with its metrics' env steps.
    let metrics = metrics(&run);
    assert_eq!(metrics.len(), 5);
    let steps_of: BTreeMap<u64, u64> = metrics
        .iter()
        .map(|m| {
            (
                m["policy_version"].as_u64().unwrap(),
                m["env_steps"].as_u64().unwrap(),
            )
        })
        .collect();
    let curve = json_lines(&run.join("eval_curve.jsonl"));
    assert!(!curve.is_empty());
    let versions: Vec<u64> = curve
        .iter()
        .map(|l| l["policy_version"].as_u64().unwrap())
        .collect();
    assert!(
        versions.windows(2).all(|w| w[0] < w[1]),
        "versions rise: {versions:?}"
    );
    assert_eq!(*versions.last().unwrap(), 5, "ends at the final version");
    let mut expected_prev: Option<u64> = None;
    for l in &curve {
        let v = l["policy_version"].as_u64().unwrap();
        let want_steps = if v == 0 { 0 } else { steps_of[&v] };
        assert_eq!(l["env_steps"].as_u64(), Some(want_steps), "{l}");
        let skipped = expected_prev.map_or(0, |p| v - p - 1);
        assert_eq!(l["skipped_before"].as_u64(), Some(skipped), "{l}");
        expected_prev = Some(v);
        let t = l["trajectories"].as_array().unwrap();
        let names: Vec<&str> = t.iter().map(|x| x["name"].as_str().unwrap()).collect();
        assert_eq!(names, ["waypoints", "circle", "figure_eight"]);
        for x in t {
            for k in ["ise", "itse", "baseline_ise", "baseline_itse"] {
                let val = x[k].as_f64().unwrap();
                assert!(val.is_finite() && val > 0.0, "{k} = {val} in {l}");
            }
        }
        // The envelope: every --follow-safety-every (10) versions during training, 0 steps
        // on the versions in between.
        let safety = l["safety_steps"].as_u64().unwrap();
        assert!(
            safety == 80 || (safety == 0 && l["safety_diverged"] == 0),
            "{l}"
        );
    }
    // The first version scored and the final one always fly it.
    assert_eq!(curve[0]["safety_steps"], 80, "{:?}", curve[0]);
    assert_eq!(curve.last().unwrap()["safety_steps"], 80);

    // The final line scores exactly what the evaluation job reports for the final checkpoint.
    let (st, out, log) = run_with_timeout(
        "eval",
        Command::new(bin("quadgain-eval"))
            .arg("--checkpoint")
            .arg(run.join("checkpoints/latest.ckpt"))
            .args(["--json", "-"]),
        &dir,
        Duration::from_secs(60),
    );
    assert!(st.success(), "{log}");
    let eval: serde_json::Value = serde_json::from_str(&out).unwrap();
    let last = curve.last().unwrap();
    for (a, b) in last["trajectories"]
        .as_array()
        .unwrap()
        .iter()
        .zip(eval["trajectories"].as_array().unwrap())
    {
        assert_eq!(a["name"], b["name"]);
        // Same f64 → same shortest decimal text → same parsed value.
        assert_eq!(a["ise"], b["ise"], "ISE of {}", a["name"]);
        assert_eq!(a["itse"], b["itse"], "ITSE of {}", a["name"]);
    }

    // TensorBoard: one event file, every CRC right, one summary per update at its env steps,
    // SB3's tags, the values of metrics.jsonl.
    let files: Vec<_> = std::fs::read_dir(run.join("tb"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    assert!(
        files[0]
            .file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("events.out.tfevents.")
    );
    let events = read_events(&std::fs::read(&files[0]).unwrap()).expect("every record's CRC");
    assert_eq!(
        events[0].what,
        Some(What::FileVersion("brain.Event:2".into()))
    );
    assert_eq!(events.len(), 1 + metrics.len());
    for (e, m) in events[1..].iter().zip(&metrics) {
        assert_eq!(e.step as u64, m["env_steps"].as_u64().unwrap());
        let Some(What::Summary(s)) = &e.what else {
            panic!("an update's event is a summary")
        };
        let tags: BTreeMap<&str, f32> = s
            .value
            .iter()
            .map(|v| (v.tag.as_str(), v.simple_value.unwrap()))
            .collect();
        for (tag, key) in [
            ("train/entropy_loss", "entropy_loss"),
            ("train/value_loss", "value_loss"),
            ("train/explained_variance", "explained_variance"),
            ("train/approx_kl", "approx_kl"),
            ("train/clip_fraction", "clip_fraction"),
            ("train/policy_gradient_loss", "policy_loss"),
            ("time/fps", "env_steps_per_s"),
            ("quadgain/actors_alive", "actors_alive"),
        ] {
            assert_eq!(
                tags.get(tag).copied(),
                Some(m[key].as_f64().unwrap() as f32),
                "{tag}"
            );
        }
        assert_eq!(
            tags.get("rollout/ep_rew_mean").copied(),
            m["mean_episode_reward"].as_f64().map(|x| x as f32)
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_follower_without_a_learner_gives_up_and_sigint_stops_one_that_waits() {
    let dir = temp_dir("live-none");
    let id = run_id("live-none");
    let follow = |extra: &[&str]| {
        let mut c = Command::new(bin("quadgain-eval"));
        c.args(["--follow", &id, "--run-dir"]).arg(&dir).args(extra);
        c
    };
    let (st, _, log) = run_with_timeout(
        "follow-timeout",
        &mut follow(&["--follow-join-timeout-s", "1"]),
        &dir,
        Duration::from_secs(20),
    );
    assert_eq!(st.code(), Some(1), "{log}");
    assert!(
        log.contains("no learner") && log.contains("within 1 s"),
        "{log}"
    );
    // It leaves nothing: no curve file, and nothing of its node in the run's domain (it used
    // to leave an empty eval_curve.jsonl, the domain's directory and a shared-memory file).
    assert!(
        !dir.join("eval_curve.jsonl").exists(),
        "no curve without a learner"
    );
    let domain = quadgain_protocol::transport::RunDomain::new(&id).expect("a test id is valid");
    assert!(
        !domain.root_dir().exists(),
        "{} is left",
        domain.root_dir().display()
    );

    let mut p = Proc::spawn("follow-sigint", &mut follow(&[]), &dir);
    // It waits for the learner's services (none come); SIGINT ends the wait.
    std::thread::sleep(Duration::from_millis(500));
    p.signal(libc::SIGINT);
    let (st, out) = p.expect_exit(Duration::from_secs(10));
    assert_eq!(st.code(), Some(130), "{}", p.log());
    let summary: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(summary["end"], "interrupted");
    assert_eq!(summary["evaluated"], 0);
    std::fs::remove_dir_all(&dir).ok();
}
