//! `quadgain-train-inproc` with something wrong on its command line: a bad flag, config file
//! or value, or an unwritable `--out-dir` exits 2 at once, naming it, and trains nothing.

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn bad_flags_config_values_and_outputs_exit_2_before_any_training() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("study-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let range = dir.join("range.toml");
    std::fs::write(&range, "[ppo]\nlearning_rate = 2.0\n").unwrap();
    let file = dir.join("a-file");
    std::fs::write(&file, "not a directory").unwrap();
    let out_dir = dir.join("out");
    let od = out_dir.to_str().unwrap().to_owned();
    let (r, under) = (
        range.to_str().unwrap().to_owned(),
        file.join("out").to_str().unwrap().to_owned(),
    );
    for (args, needles) in [
        (
            vec!["--jobs", "0", "--out-dir", &od],
            vec!["--jobs 0 is out of range: allowed 1..=64"],
        ),
        (
            vec!["--seeds", "1,1", "--out-dir", &od],
            vec!["--seeds: seed 1 is given twice"],
        ),
        (
            vec!["--learning-rate", "5", "--out-dir", &od],
            vec!["learning_rate = 5", "(0, 1)"],
        ),
        (
            vec!["--config", &r, "--out-dir", &od],
            vec![&r, "learning_rate = 2"],
        ),
        (
            vec!["--out-dir", &under],
            vec![
                "quadgain-train-inproc: error: --out-dir",
                "cannot be written",
            ],
        ),
    ] {
        let t = Instant::now();
        let out = Command::new(env!("CARGO_BIN_EXE_quadgain-train-inproc"))
            .args(&args)
            .output()
            .expect("the binary built by cargo for this test must be runnable");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        for n in needles {
            assert!(err.contains(n), "{args:?}: lacks {n:?}: {err}");
        }
        assert!(out.stdout.is_empty(), "{args:?}: nothing trained");
        assert!(t.elapsed() < Duration::from_secs(10), "{args:?}");
    }
    assert!(!out_dir.exists(), "nothing written");
    std::fs::remove_dir_all(&dir).ok();
}
