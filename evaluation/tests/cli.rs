//! The `quadgain-eval` binary as a user runs it: JSON against the golden baseline, every kind
//! of bad `--gains`, the PNG plots, and `--tune-static` / `--static`.

mod common;

use common::{close, golden_dir};
use std::path::Path;
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_quadgain-eval"))
        .args(args)
        .output()
        .expect("the quadgain-eval binary built by cargo for this test must be runnable")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Golden rows `(trajectory, steps, ise, itse)` of `eval_baseline.csv`.
fn golden_baseline() -> Vec<(String, f64, f64, f64)> {
    let path = golden_dir().join("eval_baseline.csv");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read golden file {}: {e}", path.display()));
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("trajectory,steps,ise,itse"),
        "{}: header",
        path.display()
    );
    lines
        .filter(|l| !l.is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let num = |s: &str| -> f64 {
                s.parse()
                    .unwrap_or_else(|_| panic!("{}: {s:?} is not a number", path.display()))
            };
            (f[0].to_string(), num(f[1]), num(f[2]), num(f[3]))
        })
        .collect()
}

#[test]
fn baseline_json_matches_golden() {
    let out = run(&["--baseline", "--json", "-"]);
    assert!(
        out.status.success(),
        "exit {:?}: {}",
        out.status,
        stderr(&out)
    );
    let doc: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("stdout of --json - must be only the JSON");
    assert_eq!(doc["controller"], "baseline");
    assert_eq!(
        doc["safety"],
        serde_json::json!({"diverged": 0, "steps": 80})
    );
    let trajs = doc["trajectories"]
        .as_array()
        .expect("trajectories is an array");
    let golden = golden_baseline();
    assert_eq!(trajs.len(), golden.len());
    for (t, (name, steps, ise, itse)) in trajs.iter().zip(&golden) {
        assert_eq!(t["name"], name.as_str());
        assert_eq!(t["steps"].as_f64(), Some(*steps), "{name} steps");
        for (key, want) in [
            ("ise", ise),
            ("baseline_ise", ise),
            ("itse", itse),
            ("baseline_itse", itse),
        ] {
            let got = t[key]
                .as_f64()
                .unwrap_or_else(|| panic!("{name}.{key} missing"));
            assert!(
                close(*want, got),
                "{name}.{key}: expected {want:e}, got {got:e}"
            );
        }
        assert_eq!(t["ise_change_pct"].as_f64(), Some(0.0));
        assert_eq!(t["itse_change_pct"].as_f64(), Some(0.0));
    }
    // The table went to stderr, so stdout stayed parseable.
    assert!(
        stderr(&out).contains("safety envelope: diverges on 0 of 80"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn gains_equal_to_baseline_score_as_baseline() {
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("cli_static_baseline.json");
    let out = run(&[
        "--gains",
        "1.25,-0.3,7.5,13,1.75,10",
        "--json",
        path.to_str().expect("utf-8 tmp path"),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = std::fs::read_to_string(&path).expect("--json FILE writes the file");
    let doc: serde_json::Value = serde_json::from_str(&text).expect("valid JSON");
    assert_eq!(doc["controller"], "static");
    for t in doc["trajectories"].as_array().expect("array") {
        assert_eq!(t["ise"], t["baseline_ise"]);
        assert_eq!(t["itse"], t["baseline_itse"]);
        assert_eq!(t["ise_change_pct"].as_f64(), Some(0.0));
    }
    // Table on stdout when JSON goes to a file.
    let table = String::from_utf8_lossy(&out.stdout);
    for name in ["waypoints", "circle", "figure_eight", "ΔISE %", "ΔITSE %"] {
        assert!(table.contains(name), "table lacks {name}:\n{table}");
    }
}

#[test]
fn static_corner_is_better_on_tracks_but_unsafe() {
    let out = run(&["--gains", "2.0,-0.5,10,10,3.0,15", "--json", "-"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(doc["safety"]["diverged"], 12, "SPEC 5.1");
    assert_eq!(doc["safety"]["steps"], 80);
    for t in doc["trajectories"].as_array().expect("array") {
        assert!(t["ise_change_pct"].as_f64().expect("number") < -50.0, "{t}");
    }
}

/// Each bad `--gains` must exit non-zero, without a panic, naming gain, value and range.
#[test]
fn bad_gains_are_rejected_with_name_value_and_range() {
    let cases: &[(&str, &[&str])] = &[
        ("1.25,-0.3,7.5", &["6", "got 3", "kpx [0.5, 2]"]),
        ("1.25,-0.3,7.5,13,1.75,10,1", &["got 7"]),
        (
            "1.25,-0.3,fast,13,1.75,10",
            &["kpth", "\"fast\"", "not a number", "[5, 10]"],
        ),
        (
            "1.25,-0.3,7.5,NaN,1.75,10",
            &["kpw", "NaN", "not finite", "[10, 16]"],
        ),
        (
            "1.25,-0.3,7.5,13,1.75,-inf",
            &["kpvy", "-inf", "not finite", "[5, 15]"],
        ),
        (
            "1.25,0.2,7.5,13,1.75,10",
            &["kpvx", "0.2", "outside", "[-0.5, -0.1]"],
        ),
        (
            "-1,-0.3,7.5,13,1.75,10",
            &["kpx", "-1", "outside", "[0.5, 2]"],
        ),
        (
            "1.25,-0.3,7.5,13,3.5,10",
            &["kpy", "3.5", "outside", "[0.5, 3]"],
        ),
    ];
    for (gains, needles) in cases {
        let out = run(&["--gains", gains]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "--gains {gains}: {err}");
        assert!(!err.contains("panicked"), "--gains {gains} panicked: {err}");
        for n in *needles {
            assert!(
                err.contains(n),
                "--gains {gains}: message lacks {n:?}: {err}"
            );
        }
        assert!(
            out.stdout.is_empty(),
            "--gains {gains}: nothing evaluated on bad input"
        );
    }
}

#[test]
fn controller_choice_is_required_and_exclusive() {
    for args in [
        &[][..],
        &["--baseline", "--gains", "1.25,-0.3,7.5,13,1.75,10"][..],
        &["--json", "-"][..],
    ] {
        let out = run(args);
        assert!(!out.status.success(), "{args:?} should fail");
        assert!(
            !stderr(&out).contains("panicked"),
            "{args:?}: {}",
            stderr(&out)
        );
    }
}

/// An output that cannot be written fails at once, exit 2, naming the flag and the path, with
/// nothing evaluated or searched: no table on stdout, no progress line, no file written.
#[test]
fn unwritable_outputs_fail_before_any_work() {
    let dir = tmp("unwritable");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("a-file");
    std::fs::write(&file, "not a directory").unwrap();
    let under = |name: &str| file.join(name).to_str().unwrap().to_owned();
    let plots = dir.join("plots");
    let cases: Vec<(Vec<String>, &str, String)> = vec![
        (
            vec![
                "--baseline".into(),
                "--json".into(),
                "/proc/nonexistent/x.json".into(),
            ],
            "--json",
            "/proc/nonexistent/x.json".into(),
        ),
        (
            vec!["--baseline".into(), "--json".into(), under("x.json")],
            "--json",
            under("x.json"),
        ),
        (
            vec![
                "--baseline".into(),
                "--json".into(),
                dir.to_str().unwrap().into(),
            ],
            "--json",
            dir.to_str().unwrap().into(),
        ),
        (
            vec![
                "--baseline".into(),
                "--json".into(),
                dir.join("ok.json").to_str().unwrap().into(),
                "--plots".into(),
                under("plots"),
            ],
            "--plots",
            under("plots"),
        ),
        (
            vec!["--tune-static".into(), "--out".into(), under("static.json")],
            "--out",
            under("static.json"),
        ),
        (
            vec![
                "--suite".into(),
                "--plant".into(),
                "real".into(),
                "--plots".into(),
                plots.to_str().unwrap().into(),
                "--json".into(),
                "/proc/nonexistent/suite.json".into(),
            ],
            "--json",
            "/proc/nonexistent/suite.json".into(),
        ),
    ];
    for (args, flag, path) in &cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let t = std::time::Instant::now();
        let out = run(&args);
        let secs = t.elapsed().as_secs_f64();
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.starts_with(&format!(
                "quadgain-eval: error: {flag} {path}: cannot be written"
            )),
            "{args:?}: names the flag and the path: {err}"
        );
        assert_eq!(err.lines().count(), 1, "{args:?}: no progress line: {err}");
        assert!(
            out.stdout.is_empty(),
            "{args:?}: no table: {:?}",
            out.stdout
        );
        assert!(secs < 2.0, "{args:?}: took {secs:.2} s");
    }
    // Nothing was written: the good --json of the --plots case, the --suite's --plots.
    assert!(!dir.join("ok.json").exists());
    assert!(!file.join("static.json").exists());
    assert!(
        std::fs::read_dir(&plots).map_or(true, |mut d| d.next().is_none()),
        "no plot drawn"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A `--json FILE` whose directory does not exist yet gets it made (checked and created
/// before the evaluation, which then writes the file).
#[test]
fn a_json_file_in_a_new_directory_is_written() {
    let dir = tmp("json-new-dir");
    let file = dir.join("a/b/eval.json");
    let out = run(&["--baseline", "--json", file.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&file).unwrap()).unwrap();
    assert_eq!(doc["controller"], "baseline");
    let names: Vec<_> = std::fs::read_dir(file.parent().unwrap())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["eval.json"], "no probe file left behind");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn plots_are_png_files() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("cli_plots");
    let _ = std::fs::remove_dir_all(&dir);
    let out = run(&[
        "--baseline",
        "--plots",
        dir.to_str().expect("utf-8 tmp path"),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    for name in ["waypoints", "circle", "figure_eight"] {
        for kind in ["path", "gains"] {
            let file = dir.join(format!("{name}_{kind}.png"));
            let bytes = std::fs::read(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
            assert_eq!(
                &bytes[..8],
                b"\x89PNG\r\n\x1a\n",
                "{} is not a PNG",
                file.display()
            );
            // 900 × 800 px with axes, text and lines: tens of kB; a blank image is ~3 kB.
            assert!(
                bytes.len() > 20_000,
                "{}: only {} bytes",
                file.display(),
                bytes.len()
            );
            // IHDR: width and height, big-endian, at bytes 16..24.
            let w = u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]);
            let h = u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]);
            assert_eq!((w, h), (900, 800), "{}", file.display());
        }
    }
}

fn checkpoint_with(params: Vec<f32>) -> quadgain_protocol::checkpoint::Checkpoint {
    use quadgain_protocol::checkpoint::{AdamState, Checkpoint, CheckpointHeader, RngState};
    let n = params.len();
    Checkpoint {
        header: CheckpointHeader {
            run_config: "{}".into(),
            policy_version: 1,
            env_steps: 0,
            update_index: 1,
        },
        params,
        adam: AdamState::zeros(n),
        rng: RngState {
            seed: [0; 32],
            stream: 0,
            word_pos: 0,
        },
        resume: Default::default(),
    }
}

#[test]
fn checkpoint_policy_is_evaluated_with_its_gains() {
    use quadgain_protocol::layout::{LAYOUT, N_PARAMS};
    let dir = std::env::temp_dir().join(format!("qg-eval-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // All-zero weights: mean action 0 → exactly the baseline gains, so 0 % change.
    let zero = dir.join("zero.ckpt");
    checkpoint_with(vec![0.0; N_PARAMS]).save(&zero).unwrap();
    let out = run(&["--checkpoint", zero.to_str().unwrap(), "--json", "-"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["controller"], "policy");
    for (t, (name, _, ise, itse)) in doc["trajectories"]
        .as_array()
        .unwrap()
        .iter()
        .zip(golden_baseline())
    {
        assert_eq!(t["name"], name.as_str());
        assert!(close(t["ise"].as_f64().unwrap(), ise), "{name} ISE");
        assert!(close(t["itse"].as_f64().unwrap(), itse), "{name} ITSE");
        assert_eq!(t["ise_change_pct"].as_f64().unwrap(), 0.0);
    }
    // Head bias +5: every gain pinned at its upper end, the static corner of SPEC 5.1's
    // neighbourhood; the plots show those gains.
    let mut p = vec![0.0; N_PARAMS];
    for b in &mut p[LAYOUT.policy.b3.range()] {
        *b = 5.0;
    }
    let hi = dir.join("hi.ckpt");
    checkpoint_with(p).save(&hi).unwrap();
    let gains_of_hi = run(&["--gains", "2.0,-0.1,10,16,3.0,15", "--json", "-"]);
    let policy_hi = run(&["--checkpoint", hi.to_str().unwrap(), "--json", "-"]);
    assert!(policy_hi.status.success(), "{}", stderr(&policy_hi));
    let a: serde_json::Value = serde_json::from_slice(&gains_of_hi.stdout).unwrap();
    let b: serde_json::Value = serde_json::from_slice(&policy_hi.stdout).unwrap();
    for (x, y) in a["trajectories"]
        .as_array()
        .unwrap()
        .iter()
        .zip(b["trajectories"].as_array().unwrap())
    {
        let (x, y) = (x["ise"].as_f64().unwrap(), y["ise"].as_f64().unwrap());
        // Same gains up to the rounding of lo + (a+1)/2·(hi−lo) at a = 1.
        assert!((x - y).abs() <= 1e-9 * x.abs(), "{x} vs {y}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_checkpoints_are_named_errors() {
    let dir = std::env::temp_dir().join(format!("qg-eval-badckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let missing = dir.join("missing.ckpt");
    let garbage = dir.join("garbage.ckpt");
    std::fs::write(
        &garbage,
        b"this is not a checkpoint at all, just some bytes",
    )
    .unwrap();
    let short = dir.join("short.ckpt");
    checkpoint_with(vec![0.0; quadgain_protocol::layout::N_PARAMS])
        .save(&short)
        .unwrap();
    let bytes = std::fs::read(&short).unwrap();
    std::fs::write(&short, &bytes[..bytes.len() / 2]).unwrap();
    for (path, what) in [
        (&missing, "missing"),
        (&garbage, "garbage"),
        (&short, "truncated"),
    ] {
        let out = run(&["--checkpoint", path.to_str().unwrap()]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{what}: {err}");
        assert!(
            err.contains(path.to_str().unwrap()),
            "{what}: names the file: {err}"
        );
        assert!(!err.contains("panicked"), "{what}: {err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("cargo's tmp dir is writable");
    dir.join(name)
}

/// A small search (the 64 corners, 4 random points, 2 generations of 16).
fn small_tune(out: &Path, threads: &str) -> Output {
    run(&[
        "--tune-static",
        "--random",
        "4",
        "--generations",
        "2",
        "--threads",
        threads,
        "--out",
        out.to_str().expect("utf-8 tmp path"),
        "--json",
        "-",
    ])
}

#[test]
fn tune_static_saves_safe_gains_that_static_evaluates_the_same() {
    let file = tmp("static.json");
    let out = small_tune(&file, "2");
    assert!(out.status.success(), "{}", stderr(&out));
    let tuned: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    assert_eq!(tuned["controller"], "tuned_static");
    assert_eq!(
        tuned["safety"],
        serde_json::json!({"diverged": 0, "steps": 80})
    );
    assert!(
        stderr(&out).contains("diverges on 0 of 80"),
        "{}",
        stderr(&out)
    );

    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&file).expect("--out is written"))
            .expect("static.json is JSON");
    assert_eq!(saved["safety"]["diverged"], 0);
    assert_eq!(saved["search"]["seed"], 0);
    assert_eq!(saved["search"]["random"], 4);
    assert_eq!(saved["search"]["candidates"], 1 + 64 + 4 + 2 * 16);
    let (ise, base) = (
        saved["training_task"]["ise"].as_f64().expect("number"),
        saved["training_task"]["baseline_ise"]
            .as_f64()
            .expect("number"),
    );
    assert!(
        ise < base,
        "tuned {ise} vs baseline {base} on the training step"
    );
    for name in ["kpx", "kpvx", "kpth", "kpw", "kpy", "kpvy"] {
        assert!(saved["gains"][name].is_number(), "gains.{name}");
    }

    // --static FILE evaluates the saved gains: the same scores.
    let again = run(&["--static", file.to_str().unwrap(), "--json", "-"]);
    assert!(again.status.success(), "{}", stderr(&again));
    let again: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
    assert_eq!(again["controller"], "tuned_static");
    assert_eq!(again["safety"], tuned["safety"]);
    for (a, b) in tuned["trajectories"]
        .as_array()
        .unwrap()
        .iter()
        .zip(again["trajectories"].as_array().unwrap())
    {
        for key in ["ise", "itse"] {
            let (x, y) = (a[key].as_f64().unwrap(), b[key].as_f64().unwrap());
            assert!(close(x, y), "{}.{key}: {x} vs {y}", a["name"]);
        }
    }

    // The same seed on one thread writes the same file.
    let one = tmp("static-1thread.json");
    let out1 = small_tune(&one, "1");
    assert!(out1.status.success(), "{}", stderr(&out1));
    assert_eq!(
        std::fs::read(&file).unwrap(),
        std::fs::read(&one).unwrap(),
        "1 and 2 threads give the same static.json"
    );
}

#[test]
fn bad_static_files_are_named_errors() {
    let cases: &[(&str, &str, &[&str])] = &[
        ("missing", "", &["cannot read"]),
        ("garbage", "this is not JSON", &["not valid JSON"]),
        ("nogains", "{\"safety\": {}}", &["gains: missing"]),
        (
            "range",
            r#"{"gains": {"kpx": 1, "kpvx": -0.3, "kpth": 7, "kpw": 20, "kpy": 1, "kpvy": 9}}"#,
            &["kpw", "20", "outside", "[10, 16]"],
        ),
        (
            "type",
            r#"{"gains": {"kpx": 1, "kpvx": -0.3, "kpth": null, "kpw": 13, "kpy": 1, "kpvy": 9}}"#,
            &["gains.kpth", "not a number", "[5, 10]"],
        ),
    ];
    for (name, text, needles) in cases {
        let path = tmp(&format!("bad-{name}.json"));
        if !text.is_empty() {
            std::fs::write(&path, text).unwrap();
        }
        let out = run(&["--static", path.to_str().unwrap()]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(!err.contains("panicked"), "{name}: {err}");
        assert!(
            err.contains(path.to_str().unwrap()),
            "{name}: names the file: {err}"
        );
        for n in *needles {
            assert!(err.contains(n), "{name}: lacks {n:?}: {err}");
        }
        assert!(out.stdout.is_empty(), "{name}: nothing evaluated");
    }
}

#[test]
fn tuning_options_need_tune_static_and_their_ranges() {
    let out = run(&["--baseline", "--random", "5"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("--random is an option of --tune-static"),
        "{}",
        stderr(&out)
    );
    for (args, needles) in [
        (
            &["--tune-static", "--random", "100001"][..],
            &["--random", "100000"][..],
        ),
        (
            &["--tune-static", "--threads", "0"][..],
            &["--threads", "1..=256"][..],
        ),
        (
            &["--tune-static", "--static", "x.json"][..],
            &["--static"][..],
        ),
    ] {
        let out = run(args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        for n in needles {
            assert!(err.contains(n), "{args:?}: lacks {n:?}: {err}");
        }
    }
}

/// The committed tuned files of the `real` plant (`deploy/real/make.sh` writes them).
fn real_file(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/real")
        .join(name)
        .display()
        .to_string()
}

#[test]
fn suite_scores_every_controller_on_the_same_draws_and_draws_the_gains_figure() {
    let dir = std::env::temp_dir().join(format!("qg-eval-suite-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let zero = dir.join("zero.ckpt");
    checkpoint_with(vec![0.0; quadgain_protocol::layout::N_PARAMS])
        .save(&zero)
        .unwrap();
    let (st, sc) = (real_file("static.json"), real_file("schedule.json"));
    let plots = dir.join("plots");
    let suite = |threads: &str| {
        let out = run(&[
            "--suite",
            "--plant",
            "real",
            "--static",
            &st,
            "--schedule",
            &sc,
            "--checkpoint",
            zero.to_str().unwrap(),
            "--noise-seeds",
            "1",
            "--heldout",
            "3",
            "--threads",
            threads,
            "--json",
            "-",
            "--plots",
            plots.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        out
    };
    let out = suite("1");
    assert_eq!(
        out.stdout,
        suite("2").stdout,
        "the same bytes on 1 and 2 threads"
    );
    assert!(
        stderr(&out).contains("| tuned_schedule |"),
        "{}",
        stderr(&out)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let c = doc["controllers"].as_array().unwrap();
    let labels: Vec<&str> = c
        .iter()
        .map(|r| r["controller"].as_str().unwrap())
        .collect();
    assert_eq!(
        labels,
        ["baseline", "tuned_static", "tuned_schedule", "policy"]
    );
    // The zero policy flies the baseline gains: the same numbers.
    assert_eq!(c[0]["trajectories"], c[3]["trajectories"]);
    assert_eq!(c[0]["heldout"], c[3]["heldout"]);
    // K = 1: noise seed 0, the draws of the plain evaluation: `--schedule` scores the same.
    let plain = run(&["--schedule", &sc, "--plant", "real", "--json", "-"]);
    assert!(plain.status.success(), "{}", stderr(&plain));
    let plain: serde_json::Value = serde_json::from_slice(&plain.stdout).unwrap();
    assert_eq!(plain["controller"], "tuned_schedule");
    for i in 0..3 {
        assert_eq!(
            plain["trajectories"][i]["ise"],
            c[2]["trajectories"][i]["ise_per_seed"][0]
        );
    }
    assert_eq!(plain["safety"]["diverged"], c[2]["safety"]["diverged"]);
    let png = std::fs::read(plots.join("fig_gains_vs_error.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 10_000);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn tune_schedule_saves_a_schedule_that_schedule_evaluates() {
    let dir = std::env::temp_dir().join(format!("qg-eval-tsched-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out_file = |t: &str| dir.join(format!("schedule-{t}.json"));
    for t in ["1", "2"] {
        let out = run(&[
            "--tune-schedule",
            "--plant",
            "real",
            "--objective",
            "mix",
            "--episodes",
            "2",
            "--random",
            "2",
            "--generations",
            "1",
            "--from",
            &real_file("static.json"),
            "--threads",
            t,
            "--out",
            out_file(t).to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        assert!(
            stderr(&out).contains("tuned schedule near ["),
            "{}",
            stderr(&out)
        );
    }
    let one = std::fs::read(out_file("1")).unwrap();
    assert_eq!(one, std::fs::read(out_file("2")).unwrap());
    let doc: serde_json::Value = serde_json::from_slice(&one).unwrap();
    assert_eq!(doc["mix"]["episodes"], 2);
    assert_eq!(
        doc["safety"],
        serde_json::json!({"diverged": 0, "steps": 80})
    );
    let eval = run(&[
        "--schedule",
        out_file("1").to_str().unwrap(),
        "--plant",
        "real",
    ]);
    assert!(eval.status.success(), "{}", stderr(&eval));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn suite_and_schedule_options_are_checked() {
    for (args, code, needle) in [
        (
            &["--baseline", "--noise-seeds", "3"][..],
            2,
            "--noise-seeds is an option of --suite",
        ),
        (
            &["--baseline", "--from", "x.json"][..],
            2,
            "--from is an option of --tune-schedule",
        ),
        (&["--suite", "--baseline"][..], 2, "cannot be used together"),
        (
            &["--suite", "--tune-static"][..],
            2,
            "cannot be used together",
        ),
        (
            &["--schedule", "a.json", "--static", "b.json"][..],
            2,
            "cannot be used together",
        ),
        (&["--suite", "--noise-seeds", "0"][..], 2, "--noise-seeds"),
        (
            &["--schedule", "/nonexistent/s.json"][..],
            2,
            "/nonexistent/s.json",
        ),
        (
            &["--tune-static", "--objective", "step", "--episodes", "3"][..],
            2,
            "--episodes and --margin are options of --objective mix",
        ),
        (
            &["--tune-static", "--objective", "mix", "--margin", "11"][..],
            2,
            "divergence_m = 11 is outside the allowed range [1, 10] m",
        ),
    ] {
        let out = run(args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(code), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: lacks {needle:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

/// A bad config file or value of `--env-config` (missing, malformed, out of range) and a
/// bad number are usage errors: exit 2, naming the file or flag and the allowed range.
#[test]
fn bad_config_values_and_numbers_exit_2() {
    let dir = tmp("bad-config");
    std::fs::create_dir_all(&dir).unwrap();
    let range = dir.join("range.toml");
    std::fs::write(&range, "[env]\nplant = \"real\"\nrotor_max = 20.0\n").unwrap();
    let malformed = dir.join("malformed.toml");
    std::fs::write(&malformed, "[env\nplant = ").unwrap();
    let missing = dir.join("missing.toml");
    let path = |p: &Path| p.to_str().unwrap().to_owned();
    for (args, needles) in [
        (
            vec!["--baseline".into(), "--env-config".into(), path(&range)],
            vec![path(&range), "env.rotor_max = 20".into()],
        ),
        (
            vec!["--baseline".into(), "--env-config".into(), path(&malformed)],
            vec![path(&malformed)],
        ),
        (
            vec!["--baseline".into(), "--env-config".into(), path(&missing)],
            vec!["--env-config".into(), path(&missing)],
        ),
        (
            vec!["--baseline".into(), "--plant".into(), "moon".into()],
            vec!["--plant".into(), "ideal, real".into()],
        ),
        (
            vec![
                "--tune-static".into(),
                "--objective".into(),
                "mix".into(),
                "--margin".into(),
                "0.5".into(),
            ],
            vec!["divergence_m = 0.5".into(), "[1, 10]".into()],
        ),
        (
            vec!["--suite".into(), "--heldout".into(), "1001".into()],
            vec!["--heldout".into(), "1..=1000".into()],
        ),
    ] {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = run(&args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        for n in &needles {
            assert!(err.contains(n.as_str()), "{args:?}: lacks {n:?}: {err}");
        }
        assert!(out.stdout.is_empty(), "{args:?}: nothing evaluated");
    }
    std::fs::remove_dir_all(&dir).ok();
}

fn run_bin(exe: &str, args: &[&str]) -> Output {
    Command::new(exe)
        .args(args)
        .output()
        .expect("a binary built by cargo for this test must be runnable")
}

/// `quadgain-report` and `quadgain-select`: a bad flag, a missing run directory or one whose
/// outputs cannot be written exits 2, naming it, before anything is drawn or scored.
#[test]
fn report_and_select_refuse_bad_flags_and_unwritable_run_dirs_with_exit_2() {
    let report = env!("CARGO_BIN_EXE_quadgain-report");
    let select = env!("CARGO_BIN_EXE_quadgain-select");
    let dir = tmp("report-select");
    std::fs::create_dir_all(&dir).unwrap();
    let missing = dir.join("missing");
    // A run directory whose report/ is a regular file.
    let blocked = dir.join("blocked");
    std::fs::create_dir_all(&blocked).unwrap();
    std::fs::write(blocked.join("report"), "in the way").unwrap();
    std::fs::write(blocked.join("metrics.jsonl"), "").unwrap();
    // A directory without a run, and a run a live process holds (this test, by run.lock).
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let live = dir.join("live");
    std::fs::create_dir_all(&live).unwrap();
    std::fs::write(live.join("metrics.jsonl"), "").unwrap();
    let mut held = quadgain_protocol::lock::ExclusiveLock::try_lock(&live.join("run.lock"))
        .expect("the test takes the run's lock");
    held.record_holder().expect("the test writes its pid");
    let (m, b) = (missing.to_str().unwrap(), blocked.to_str().unwrap());
    let (e, l) = (empty.to_str().unwrap(), live.to_str().unwrap());
    for (exe, args, needles) in [
        (
            report,
            vec![e],
            vec![format!("RUN_DIR {e}: not a training run")],
        ),
        (
            report,
            vec![l],
            vec![format!(
                "RUN_DIR {l}: a live run is training in it (pid {})",
                std::process::id()
            )],
        ),
        (
            report,
            vec![m],
            vec![format!(
                "quadgain-report: error: RUN_DIR {m}: no such directory"
            )],
        ),
        (
            report,
            vec![b],
            vec![format!(
                "RUN_DIR {b}/report: cannot be written: creating directory"
            )],
        ),
        (report, vec![b, "--early", "x"], vec!["--early".to_owned()]),
        (
            select,
            vec![m],
            vec![format!(
                "quadgain-select: error: RUN_DIR {m}: no such directory"
            )],
        ),
        (
            select,
            vec![b, "--episodes", "0"],
            vec!["--episodes 0 is out of range: allowed [1, 10000]".to_owned()],
        ),
        (
            select,
            vec![b, "--margin", "11"],
            vec!["--margin 11 is out of range".to_owned()],
        ),
        (
            select,
            vec![b],
            vec![format!("reading the run's {b}/config.toml")],
        ),
    ] {
        let out = run_bin(exe, &args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{exe} {args:?}: {err}");
        for n in &needles {
            assert!(
                err.contains(n.as_str()),
                "{exe} {args:?}: lacks {n:?}: {err}"
            );
        }
        assert!(out.stdout.is_empty(), "{exe} {args:?}: nothing made");
    }
    assert!(!missing.exists(), "a missing run directory is not created");
    let mut left: Vec<_> = std::fs::read_dir(&blocked)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    left.sort();
    assert_eq!(left, ["metrics.jsonl", "report"], "nothing written");
    assert_eq!(
        std::fs::read_dir(&empty).unwrap().count(),
        0,
        "nothing made in a non-run"
    );
    assert!(!live.join("report").exists(), "nothing made in a live run");
    drop(held);
    std::fs::remove_dir_all(&dir).ok();
}
