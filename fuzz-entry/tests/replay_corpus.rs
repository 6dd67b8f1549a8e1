//! Replays every committed fuzz input (`fuzz/corpus/<target>/*`) through the fuzz targets' entry
//! functions: each must give a verdict (accepted, or a named rejection), never a panic. Also
//! checks the committed `seed-*` files are the ones `quadgain_fuzz_entry::seeds` makes; set
//! `QUADGAIN_WRITE_SEEDS=1` to rewrite them after a message or format change.

use std::fs;
use std::path::PathBuf;

use quadgain_fuzz_entry::seeds::seeds;
use quadgain_fuzz_entry::{CHECKPOINT_ORIGIN, CONFIG_ORIGIN, Rejection, Target};
use quadgain_protocol::message::RejectReason;

fn corpus_dir(t: Target) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz/corpus")
        .join(t.name())
}

#[test]
fn committed_seeds_are_the_generated_ones() {
    let write = std::env::var_os("QUADGAIN_WRITE_SEEDS").is_some();
    for t in Target::ALL {
        let dir = corpus_dir(t);
        if write {
            fs::create_dir_all(&dir).unwrap();
        }
        for (name, bytes) in seeds(t) {
            let path = dir.join(&name);
            if write {
                fs::write(&path, &bytes).unwrap();
            }
            let committed = fs::read(&path).unwrap_or_else(|e| {
                panic!("{}: {e} (QUADGAIN_WRITE_SEEDS=1 makes it)", path.display())
            });
            assert!(
                committed == bytes,
                "{} differs from the generated seed; rerun with QUADGAIN_WRITE_SEEDS=1",
                path.display()
            );
        }
    }
}

/// Replays one target's corpus; returns (accepted, rejected) counts.
fn replay(t: Target) -> (usize, usize) {
    let mut entries: Vec<_> = fs::read_dir(corpus_dir(t))
        .unwrap_or_else(|e| panic!("corpus of {}: {e}", t.name()))
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    let (mut ok, mut rejected) = (0, 0);
    for path in entries {
        let data = fs::read(&path).unwrap();
        match t.run(&data) {
            Ok(what) => {
                assert!(!what.is_empty());
                ok += 1;
            }
            Err(rej) => {
                let text = rej.to_string();
                match &rej {
                    Rejection::Message(r) => {
                        assert!(RejectReason::ALL.contains(r), "{}: {text}", path.display())
                    }
                    Rejection::Checkpoint(_) => assert!(
                        text.starts_with(&format!("checkpoint {CHECKPOINT_ORIGIN}: ")),
                        "{}: {text}",
                        path.display()
                    ),
                    Rejection::Config(_) => assert!(
                        text.starts_with(&format!("config {CONFIG_ORIGIN}: ")),
                        "{}: {text}",
                        path.display()
                    ),
                }
                rejected += 1;
            }
        }
    }
    (ok, rejected)
}

/// The seeds' verdicts: name → expected verdict text, checked so a seed that stops meaning
/// what its name says is noticed.
fn seed_verdict(t: Target, name: &str) -> String {
    let path = corpus_dir(t).join(name);
    match t.run(&fs::read(&path).unwrap()) {
        Ok(what) => what.to_owned(),
        Err(r) => r.to_string(),
    }
}

#[test]
fn fragment_corpus_replays() {
    let (ok, rej) = replay(Target::Fragment);
    assert!(ok >= 3 && rej >= 8, "accepted {ok}, rejected {rej}");
    let t = Target::Fragment;
    assert_eq!(seed_verdict(t, "seed-valid-2x8"), "fragment accepted");
    assert_eq!(seed_verdict(t, "seed-bad-magic"), "rejected: bad_magic");
    assert_eq!(seed_verdict(t, "seed-foreign-run"), "rejected: foreign_run");
    assert_eq!(
        seed_verdict(t, "seed-env-mismatch"),
        "rejected: env_mismatch"
    );
    assert_eq!(
        seed_verdict(t, "seed-sender-out-of-range"),
        "rejected: bad_field"
    );
    assert_eq!(
        seed_verdict(t, "seed-truncated-payload"),
        "rejected: bad_shape"
    );
    assert_eq!(seed_verdict(t, "seed-wrong-n-steps"), "rejected: bad_shape");
    assert_eq!(seed_verdict(t, "seed-nan-obs"), "rejected: non_finite");
    assert_eq!(
        seed_verdict(t, "seed-inf-bootstrap"),
        "rejected: non_finite"
    );
    assert_eq!(
        seed_verdict(t, "seed-done-without-outcome"),
        "rejected: bad_field"
    );
}

#[test]
fn weights_corpus_replays() {
    let (ok, rej) = replay(Target::Weights);
    assert!(ok >= 1 && rej >= 6, "accepted {ok}, rejected {rej}");
    let t = Target::Weights;
    assert_eq!(seed_verdict(t, "seed-valid"), "weights accepted");
    assert_eq!(
        seed_verdict(t, "seed-bad-checksum"),
        "rejected: bad_checksum"
    );
    assert_eq!(seed_verdict(t, "seed-nan-weight"), "rejected: non_finite");
    assert_eq!(seed_verdict(t, "seed-truncated"), "rejected: bad_shape");
    assert_eq!(seed_verdict(t, "seed-wrong-layout"), "rejected: bad_shape");
    assert_eq!(
        seed_verdict(t, "seed-not-from-learner"),
        "rejected: unknown_sender"
    );
}

#[test]
fn control_member_corpus_replays() {
    let (ok, rej) = replay(Target::ControlMember);
    assert!(ok >= 4 && rej >= 5, "accepted {ok}, rejected {rej}");
    let t = Target::ControlMember;
    assert_eq!(seed_verdict(t, "seed-control-running"), "control accepted");
    assert_eq!(seed_verdict(t, "seed-member-leave"), "membership accepted");
    assert_eq!(
        seed_verdict(t, "seed-control-zero-steps"),
        "rejected: bad_shape"
    );
    assert_eq!(
        seed_verdict(t, "seed-control-bad-state"),
        "rejected: bad_field"
    );
    assert_eq!(
        seed_verdict(t, "seed-control-bad-version"),
        "rejected: bad_version"
    );
    assert_eq!(seed_verdict(t, "seed-member-bad-id"), "rejected: bad_field");
    assert_eq!(
        seed_verdict(t, "seed-member-zero-envs"),
        "rejected: bad_shape"
    );
}

#[test]
fn checkpoint_corpus_replays() {
    let (ok, rej) = replay(Target::Checkpoint);
    assert!(ok >= 1 && rej >= 5, "accepted {ok}, rejected {rej}");
    let t = Target::Checkpoint;
    assert_eq!(seed_verdict(t, "seed-valid"), "checkpoint loaded");
    let v = seed_verdict(t, "seed-short-vectors");
    assert!(v.contains("params has 3 values"), "{v}");
    let v = seed_verdict(t, "seed-nan-short-vectors");
    assert!(v.contains("params has 3 values"), "{v}");
    let v = seed_verdict(t, "seed-preamble-only");
    assert!(v.contains("truncated"), "{v}");
    let v = seed_verdict(t, "seed-bad-magic");
    assert!(v.contains("magic"), "{v}");
}

#[test]
fn run_config_corpus_replays() {
    let (ok, rej) = replay(Target::RunConfig);
    assert!(ok >= 4 && rej >= 5, "accepted {ok}, rejected {rej}");
    let t = Target::RunConfig;
    assert_eq!(seed_verdict(t, "seed-paper"), "config loaded");
    assert_eq!(seed_verdict(t, "seed-empty"), "config loaded");
    let v = seed_verdict(t, "seed-envs-zero");
    assert!(
        v.contains("run.envs_per_actor = 0") && v.contains("1..=32"),
        "{v}"
    );
    let v = seed_verdict(t, "seed-unknown-key");
    assert!(v.contains("learnin_rate"), "{v}");
    let v = seed_verdict(t, "seed-nan-gamma");
    assert!(v.contains("ppo.gamma"), "{v}");
    let v = seed_verdict(t, "seed-bad-mode");
    assert!(v.contains("run.mode: ") && v.contains("fast"), "{v}");
    let v = seed_verdict(t, "seed-wrong-type");
    assert!(v.contains("ppo.n_steps: "), "{v}");
}
