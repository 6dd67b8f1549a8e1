//! The seed-study binary (`quadgain-train-inproc`): its `study.json` agrees with its own
//! per-seed figures and with the evaluation job run on the checkpoints it saved; bad flags name
//! the allowed range.

use std::process::Command;
use std::time::Duration;

use quadgain_tests::*;

/// The larger of a trajectory entry's ΔISE and ΔITSE, %.
fn worst_of(t: &serde_json::Value) -> f64 {
    let f = |k: &str| t[k].as_f64().expect("eval documents hold every change");
    f("ise_change_pct").max(f("itse_change_pct"))
}

#[test]
fn the_study_agrees_with_its_seeds_and_with_the_eval_job_on_its_checkpoints() {
    let dir = temp_dir("study");
    let out_dir = dir.join("study");
    // Two updates per seed, seeds out of order: the file keeps the order asked for.
    let (st, stdout, log) = run_with_timeout(
        "train-inproc",
        Command::new(bin("quadgain-train-inproc"))
            .args(["--quiet", "--seeds", "2,0,1", "--total-timesteps", "12288"])
            .arg("--out-dir")
            .arg(&out_dir),
        &dir,
        Duration::from_secs(120),
    );
    assert!(st.success(), "{stdout}\n{log}");
    assert!(stdout.contains("over all 1 sets of three"), "{stdout}");
    let study: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out_dir.join("study.json")).expect("the study is written"),
    )
    .expect("study.json is JSON");
    assert_eq!(study["config"]["total_timesteps"], 12288);
    let seeds = study["seeds"].as_array().expect("one entry per seed");
    let order: Vec<u64> = seeds.iter().map(|s| s["seed"].as_u64().unwrap()).collect();
    assert_eq!(order, vec![2, 0, 1]);

    // The summary, recomputed from the seeds' own figures.
    let summary = &study["summary"];
    assert_eq!(summary["seeds"], 3);
    assert_eq!(summary["sb3"]["triples"], 1);
    let (mut sum, mut n, mut passing) = (0.0, 0.0, Vec::new());
    for s in seeds {
        let t = s["report"]["trajectories"].as_array().unwrap();
        assert_eq!(t.len(), 3);
        for t in t {
            sum += t["ise_change_pct"].as_f64().unwrap();
            n += 1.0;
        }
        if t.iter().map(worst_of).fold(f64::NEG_INFINITY, f64::max) <= -40.0 {
            passing.push(s["seed"].clone());
        }
    }
    assert_eq!(summary["passing"], serde_json::Value::Array(passing));
    let mean = summary["mean_ise_change_pct"].as_f64().unwrap();
    assert!((mean - sum / n).abs() < 1e-9, "{mean} vs {}", sum / n);

    // The eval job on seed 0's checkpoint flies exactly what the study reports for seed 0.
    let json = dir.join("seed0-eval.json");
    let (st, stdout, log) = run_with_timeout(
        "eval",
        Command::new(bin("quadgain-eval"))
            .arg("--checkpoint")
            .arg(out_dir.join("seed0.ckpt"))
            .arg("--json")
            .arg(&json),
        &dir,
        Duration::from_secs(60),
    );
    assert!(st.success(), "{stdout}\n{log}");
    let eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let ours = &seeds[1]["report"]["trajectories"];
    for (k, t) in eval["trajectories"].as_array().unwrap().iter().enumerate() {
        for key in ["name", "ise", "itse", "ise_change_pct", "itse_change_pct"] {
            assert_eq!(t[key], ours[k][key], "trajectory {k}, {key}");
        }
    }
    for seed in [0, 1, 2] {
        let lines = std::fs::read_to_string(out_dir.join(format!("seed{seed}.log.jsonl")))
            .expect("each seed writes its training log");
        assert_eq!(lines.lines().count(), 2, "two updates of seed {seed}");
    }
}

#[test]
fn bad_study_flags_name_the_flag_and_the_allowed_range() {
    let dir = temp_dir("study-bad");
    let real = dir.join("real.toml");
    std::fs::write(&real, "[env]\nplant = \"real\"\n").expect("temp dir is writable");
    let cases: [(&[&str], &str, &str); 4] = [
        (&["--learning-rate=-1"], "learning_rate = -1", "(0, 1)"),
        (&["--jobs", "0"], "--jobs 0", "1..=64"),
        (&["--seeds", "4,1,4"], "seed 4 is given twice", "once"),
        (
            &["--config", real.to_str().unwrap()],
            "real.toml",
            "[env] must be the paper's",
        ),
    ];
    for (args, what, why) in cases {
        let (st, stdout, log) = run_with_timeout(
            "train-inproc",
            Command::new(bin("quadgain-train-inproc"))
                .args(args)
                .arg("--out-dir")
                .arg(dir.join("never")),
            &dir,
            Duration::from_secs(30),
        );
        assert!(!st.success(), "{args:?} was accepted: {stdout}");
        assert!(log.contains(what) && log.contains(why), "{args:?}: {log}");
        assert!(!dir.join("never").exists(), "{args:?}: nothing is written");
    }
}
