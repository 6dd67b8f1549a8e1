//! The `quadgain-actor` binary's exit codes for what is wrong before it joins a run: a bad
//! flag, run id, plant preset or `--env-config` file or value exits 2 at once (no learner is
//! waited for), with a message naming it and its allowed range.

use std::path::PathBuf;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_quadgain-actor"))
        .args(args)
        .output()
        .expect("the quadgain-actor binary built by cargo for this test must be runnable")
}

#[test]
fn bad_flags_and_config_values_exit_2_at_once_naming_them() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("actor-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let range = dir.join("range.toml");
    std::fs::write(&range, "[env]\nplant = \"real\"\nrotor_max = 20.0\n").unwrap();
    let malformed = dir.join("malformed.toml");
    std::fs::write(&malformed, "[env\n").unwrap();
    let missing = dir.join("missing.toml");
    let s = |p: &PathBuf| p.to_str().unwrap().to_owned();
    let run_id = format!("qg-actor-cli-{}", std::process::id());
    let cases: Vec<(Vec<String>, Vec<String>)> = vec![
        (
            vec!["--envs".into(), "0".into()],
            vec!["--envs 0 is out of range: allowed 1..=32".into()],
        ),
        (vec!["--envs".into(), "many".into()], vec!["--envs".into()]),
        (
            vec!["--actor-id".into(), "1024".into()],
            vec!["--actor-id 1024 is out of range: allowed 0..=1023".into()],
        ),
        (
            vec!["--join-timeout-s".into(), "0".into()],
            vec!["--join-timeout-s 0 is out of range: allowed 1..=3600".into()],
        ),
        (
            vec!["--learner-timeout-s".into(), "61".into()],
            vec!["--learner-timeout-s 61 is out of range: allowed 1..=60".into()],
        ),
        (
            vec!["--plant".into(), "moon".into()],
            vec!["--plant".into(), "ideal, real".into()],
        ),
        (
            vec!["--env-config".into(), s(&range)],
            vec![s(&range), "env.rotor_max = 20".into()],
        ),
        (
            vec!["--env-config".into(), s(&malformed)],
            vec![s(&malformed)],
        ),
        (
            vec!["--env-config".into(), s(&missing)],
            vec!["--env-config".into(), s(&missing)],
        ),
    ];
    for (extra, needles) in cases {
        let mut args = vec!["--run-id", run_id.as_str()];
        args.extend(extra.iter().map(String::as_str));
        let t = Instant::now();
        let out = run(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {err}");
        for n in &needles {
            assert!(err.contains(n.as_str()), "{extra:?}: lacks {n:?}: {err}");
        }
        assert!(!err.contains("panicked"), "{extra:?}: {err}");
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "{extra:?}: no learner waited for"
        );
    }
    let out = run(&["--run-id", "bad id"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--run-id") && err.contains("\"bad id\"") && err.contains("1 to 64"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A failure once the flags are good keeps exit 1: no learner within the join timeout is the
/// run's state, not a bad flag.
#[test]
fn no_learner_within_the_join_timeout_is_a_runtime_failure_exit_1() {
    let run_id = format!("qg-actor-cli-none-{}", std::process::id());
    let out = run(&["--run-id", &run_id, "--join-timeout-s", "1"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("quadgain-actor: error: actor: no learner for run")
            && err.contains("within 1 s"),
        "{err}"
    );
    // It leaves nothing of the run on the machine (it used to leave the run's root directory
    // and iceoryx2's node counter).
    let domain =
        quadgain_protocol::transport::RunDomain::new(&run_id).expect("the test's run id is valid");
    assert!(
        !domain.root_dir().exists(),
        "{} is left",
        domain.root_dir().display()
    );
    assert_eq!(domain.shm_files(), Vec::<PathBuf>::new());
}
