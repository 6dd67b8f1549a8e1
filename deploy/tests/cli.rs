//! `quadgain-run` and `quadgain-bench` as a user runs them with something wrong: a bad flag,
//! config file or config value, a bad run id or conflicting flags exits 2 at once, naming the
//! key or flag and its allowed range, and nothing is started or written (no run directory,
//! no work directory). None of these starts a training run.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn run(exe: &str, args: &[&str]) -> (Output, Duration) {
    let t = Instant::now();
    let out = Command::new(exe)
        .args(args)
        .output()
        .expect("a binary built by cargo for this test must be runnable");
    (out, t.elapsed())
}

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("deploy-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("cargo's tmp dir is writable");
    dir
}

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_owned()
}

/// Runs each case, asserting exit 2, every needle in stderr, and a quick end.
fn expect_usage_errors(exe: &str, cases: &[(Vec<String>, Vec<String>)]) {
    for (args, needles) in cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (out, took) = run(exe, &args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        for n in needles {
            assert!(err.contains(n.as_str()), "{args:?}: lacks {n:?}: {err}");
        }
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}: nothing reported");
        assert!(took < Duration::from_secs(10), "{args:?}: took {took:?}");
    }
}

fn v(items: &[&str]) -> Vec<String> {
    items.iter().map(|s| (*s).to_owned()).collect()
}

#[test]
fn quadgain_run_refuses_bad_flags_and_config_values_with_exit_2() {
    let dir = tmp("run");
    let never = dir.join("never");
    let range = dir.join("range.toml");
    std::fs::write(&range, "[ppo]\nlearning_rate = 2.0\n").unwrap();
    let malformed = dir.join("malformed.toml");
    std::fs::write(&malformed, "[ppo\n").unwrap();
    let missing = dir.join("missing.toml");
    let rd = s(&never);
    let with_dir = |extra: &[&str]| {
        let mut a = v(extra);
        a.extend(v(&["--run-dir", &rd]));
        a
    };
    let cases = [
        (
            with_dir(&["--actors", "65"]),
            v(&["run.actors = 65", "0..=64"]),
        ),
        (
            with_dir(&["--envs-per-actor", "0"]),
            v(&["run.envs_per_actor = 0", "1..=32"]),
        ),
        (with_dir(&["--steps", "0"]), v(&["ppo.total_timesteps = 0"])),
        (
            with_dir(&["--actor-nice", "20"]),
            v(&["--actor-nice", "0..=19"]),
        ),
        (with_dir(&["--mode", "fast"]), v(&["fast", "sync, async"])),
        (
            with_dir(&["--config", &s(&range)]),
            v(&[&s(&range), "ppo.learning_rate = 2", "(0, 1)"]),
        ),
        (
            with_dir(&["--config", &s(&malformed)]),
            v(&[&s(&malformed)]),
        ),
        (with_dir(&["--config", &s(&missing)]), v(&[&s(&missing)])),
        (
            with_dir(&["--run-id", "bad id"]),
            v(&["\"bad id\"", "1 to 64"]),
        ),
        (with_dir(&["--all"]), v(&["--all is an option of --clean"])),
        (
            with_dir(&["--resume", &s(&dir.join("nothing"))]),
            v(&["--resume", "no run to resume there"]),
        ),
        (
            v(&["--resume", &s(&dir.join("nothing"))]),
            v(&[&s(&dir.join("nothing/config.toml"))]),
        ),
    ];
    expect_usage_errors(env!("CARGO_BIN_EXE_quadgain-run"), &cases);
    assert!(!never.exists(), "no run was started");
    assert!(!dir.join("nothing").exists(), "no run was started");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn quadgain_bench_refuses_bad_flags_and_unwritable_outputs_before_any_run() {
    let dir = tmp("bench");
    let work = dir.join("work");
    let file = dir.join("a-file");
    std::fs::write(&file, "not a directory").unwrap();
    let no_markers = dir.join("README.md");
    std::fs::write(&no_markers, "# no bench block here\n").unwrap();
    let wd = s(&work);
    let with_work = |extra: &[&str]| {
        let mut a = v(extra);
        a.extend(v(&["--work-dir", &wd]));
        a
    };
    let under = s(&file.join("bench.md"));
    let cases = [
        (
            with_work(&["--memory-factor", "101"]),
            v(&["--memory-factor 101 is out of range: allowed 0..=100"]),
        ),
        (
            with_work(&["--collect-updates", "1"]),
            v(&["--collect-updates 1 is out of range: allowed 2..=1000"]),
        ),
        (
            with_work(&["--out", "/proc/nonexistent/bench.md"]),
            v(&["quadgain-bench: error: --out /proc/nonexistent/bench.md: cannot be written"]),
        ),
        (
            with_work(&["--out", &under]),
            v(&[&format!("--out {under}: cannot be written")]),
        ),
        (
            with_work(&["--readme", &s(&no_markers)]),
            v(&[&format!("--readme {}", s(&no_markers)), "markers"]),
        ),
        (
            with_work(&["--readme", &s(&dir.join("missing.md"))]),
            v(&["--readme", "No such file"]),
        ),
        (
            v(&["--work-dir", &s(&file.join("work"))]),
            v(&["--work-dir", "cannot be written"]),
        ),
    ];
    expect_usage_errors(env!("CARGO_BIN_EXE_quadgain-bench"), &cases);
    assert!(!work.exists(), "no work directory was made: no run started");
    std::fs::remove_dir_all(&dir).ok();
}
