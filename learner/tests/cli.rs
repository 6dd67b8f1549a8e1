//! The `quadgain-learner` binary's exit codes for what is wrong before it starts: a bad flag,
//! run id, config file or config value exits 2 with a message naming it and its allowed
//! range, and starts nothing (no run directory, no shared memory).

use std::path::PathBuf;
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_quadgain-learner"))
        .args(args)
        .output()
        .expect("the quadgain-learner binary built by cargo for this test must be runnable")
}

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("learner-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("cargo's tmp dir is writable");
    dir
}

#[test]
fn bad_flags_run_ids_and_config_values_exit_2_naming_them() {
    let dir = tmp("bad");
    let run_dir = dir.join("run");
    let range = dir.join("range.toml");
    std::fs::write(&range, "[ppo]\nlearning_rate = -1.0\n").unwrap();
    let unknown = dir.join("unknown.toml");
    std::fs::write(&unknown, "[ppo]\nlearnin_rate = 0.1\n").unwrap();
    let malformed = dir.join("malformed.toml");
    std::fs::write(&malformed, "[ppo\n").unwrap();
    let missing = dir.join("missing.toml");
    let s = |p: &PathBuf| p.to_str().unwrap().to_owned();
    let rd = s(&run_dir);
    let cases: Vec<(Vec<String>, Vec<String>)> = vec![
        (
            vec!["--steps".into(), "0".into()],
            vec!["ppo.total_timesteps = 0".into(), "1..=".into()],
        ),
        (
            vec!["--steps".into(), "many".into()],
            vec!["--steps".into(), "invalid digit".into()],
        ),
        (
            vec!["--mode".into(), "fast".into()],
            vec!["fast".into(), "sync".into()],
        ),
        (
            vec!["--config".into(), s(&range)],
            vec![s(&range), "ppo.learning_rate = -1".into(), "(0, 1)".into()],
        ),
        (
            vec!["--config".into(), s(&unknown)],
            vec![s(&unknown), "learnin_rate".into()],
        ),
        (vec!["--config".into(), s(&malformed)], vec![s(&malformed)]),
        (vec!["--config".into(), s(&missing)], vec![s(&missing)]),
    ];
    for (extra, needles) in cases {
        let mut args = vec!["--run-id", "qg-learner-cli-test", "--run-dir", &rd];
        args.extend(extra.iter().map(String::as_str));
        let out = run(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {err}");
        for n in &needles {
            assert!(err.contains(n.as_str()), "{extra:?}: lacks {n:?}: {err}");
        }
        assert!(!err.contains("panicked"), "{extra:?}: {err}");
        assert!(out.stdout.is_empty(), "{extra:?}: no summary");
    }
    let out = run(&["--run-id", "bad id", "--run-dir", &rd]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--run-id") && err.contains("\"bad id\"") && err.contains("1 to 64"),
        "{err}"
    );
    assert!(!run_dir.exists(), "nothing of the run was made");
    // --resume of a directory without a checkpoint: a bad flag, not a failed run.
    let out = run(&[
        "--run-id",
        &format!("qg-learner-cli-{}", std::process::id()),
        "--run-dir",
        &rd,
        "--resume",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--resume: no checkpoint at"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
