//! Replays every file of `shared/golden/` against the environment, at 1e-9 relative or
//! 1e-12 absolute.
//!
//! Location: `$QUADGAIN_GOLDEN_DIR` if set, else `<CARGO_MANIFEST_DIR>/../../shared/golden`
//! (the checkout sits beside `shared/`).
//!
//! * `episode_*.csv` — columns `step,t,px,py,theta,vx,vy,omega,e_x,e_vx,e_theta,e_omega,e_y,
//!   e_vy,a0..a5,reward,terminated,outcome`. Row 0 is the reset (its actions are
//!   placeholders); row n ≥ 1 holds the action applied at step n and the state, observation
//!   and reward after it. The task is not stored, so it is inferred from row 0: every golden
//!   episode starts at rest at the origin with baseline gains and a step reference (zero
//!   reference velocity), so the row-0 observation is `e_x = x_goal`, `e_y = y_goal`, and
//!   the task is `Task::step_to(e_x, e_y)` (duration 0, expected time 5 s). For the files
//!   present that gives: `step_zero` and `step_wave` → (1, 1), the training task;
//!   `timeout` → (7, 0); `deviation` → (10.5, 0.5). The whole row-0 observation is then
//!   checked against the reset of that task, so a wrong inference fails.
//! * `eval_baseline.csv` — steps, ISE, ITSE of the baseline on each evaluation trajectory.
//! * `references.csv` — reference position and velocity at the listed times.
//! * `eval_baseline_lag40ms_tw16.csv` — the same on SPEC 5.2's plant with rotor lag 0.04 s
//!   and thrust limit 0.8·m·g per rotor ("tw16": thrust-to-weight 1.6), noise off: `real`
//!   without its noise.
//!
//! Any other file fails the test, so new golden data cannot be silently ignored.

mod common;

use common::{close, golden_dir};
use quadgain_evaluation::StaticGains;
use quadgain_evaluation::eval::fly;
use quadgain_mdp::{Outcome, QuadEnv, QuadParams, Task};
use std::fs;
use std::path::{Path, PathBuf};

/// Files of `golden/` that are deliberately not replayed here, with the reason.
const SKIPPED: &[(&str, &str)] = &[(
    "sb3_update_seed0.json",
    "Stable-Baselines3's first PPO update, not an MDP episode: replayed by the learner's \
     update guard, learner/tests/sb3_update.rs",
)];

/// The plant of `eval_baseline_lag40ms_tw16.csv`: rotor lag 40 ms, thrust limit 0.8, no noise.
fn lag40ms_tw16() -> QuadParams {
    let mut p = QuadParams::REAL;
    p.plant.noise = quadgain_mdp::noise::SensorNoise::OFF;
    assert_eq!((p.plant.rotor_tau_s, p.rotor_max_factor), (0.04, 0.8));
    p
}

/// A parsed CSV: header and rows of raw fields.
struct Csv {
    file: String,
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Csv {
    fn read(path: &Path) -> Csv {
        let text = fs::read_to_string(path)
            .unwrap_or_else(|e| panic!("cannot read golden file {}: {e}", path.display()));
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let header: Vec<String> = lines
            .next()
            .unwrap_or_else(|| panic!("{} is empty", path.display()))
            .split(',')
            .map(str::to_string)
            .collect();
        let rows: Vec<Vec<String>> = lines
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect();
        let file = path
            .file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_default();
        for (i, r) in rows.iter().enumerate() {
            assert_eq!(
                r.len(),
                header.len(),
                "{file} row {i}: {} fields, header has {}",
                r.len(),
                header.len()
            );
        }
        Csv { file, header, rows }
    }

    fn col(&self, name: &str) -> usize {
        self.header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("{}: no column {name:?} in {:?}", self.file, self.header))
    }

    fn num(&self, row: usize, name: &str) -> f64 {
        let text = &self.rows[row][self.col(name)];
        text.parse().unwrap_or_else(|_| {
            panic!(
                "{} row {row} column {name}: {text:?} is not a number",
                self.file
            )
        })
    }

    fn text(&self, row: usize, name: &str) -> &str {
        &self.rows[row][self.col(name)]
    }

    /// Collects mismatches rather than stopping at the first, so a failure shows its extent.
    fn check(&self, errors: &mut Vec<String>, row: usize, name: &str, got: f64) {
        let expected = self.num(row, name);
        if !close(expected, got) {
            errors.push(format!(
                "{} row {row} column {name}: expected {expected:e}, got {got:e} (diff {:e})",
                self.file,
                (expected - got).abs()
            ));
        }
    }
}

const STATE_COLS: [&str; 6] = ["px", "py", "theta", "vx", "vy", "omega"];
const OBS_COLS: [&str; 6] = ["e_x", "e_vx", "e_theta", "e_omega", "e_y", "e_vy"];
const ACT_COLS: [&str; 6] = ["a0", "a1", "a2", "a3", "a4", "a5"];

fn outcome_from_golden(text: &str) -> Option<Outcome> {
    match text {
        "" => Some(Outcome::None),
        "success" => Some(Outcome::Success),
        "deviation" => Some(Outcome::Deviation),
        "timeout" => Some(Outcome::Timeout),
        _ => None,
    }
}

/// Task of a golden episode, inferred from its row-0 observation (see the module docs).
fn infer_task(csv: &Csv) -> Task {
    Task::step_to(csv.num(0, "e_x"), csv.num(0, "e_y"))
}

/// The goals the module docs list for the files present today; a mismatch means the
/// inference or the data changed.
const KNOWN_GOALS: &[(&str, (f64, f64))] = &[
    ("episode_step_zero.csv", (1.0, 1.0)),
    ("episode_step_wave.csv", (1.0, 1.0)),
    ("episode_timeout.csv", (7.0, 0.0)),
    ("episode_deviation.csv", (10.5, 0.5)),
];

fn replay_episode(path: &Path) -> Vec<String> {
    let csv = Csv::read(path);
    let task = infer_task(&csv);
    if let Some((_, goal)) = KNOWN_GOALS.iter().find(|(f, _)| *f == csv.file) {
        assert_eq!(
            task.goal(),
            *goal,
            "{}: inferred goal differs from the documented one",
            csv.file
        );
        assert_eq!(
            task,
            if *goal == (1.0, 1.0) {
                Task::training()
            } else {
                task
            }
        );
    }
    let mut env = QuadEnv::new(QuadParams::default(), task);
    let mut errors = Vec::new();
    let obs0 = env.reset(0);
    assert_eq!(
        csv.num(0, "step"),
        0.0,
        "{} row 0 is not the reset",
        csv.file
    );
    for (k, name) in STATE_COLS.iter().enumerate() {
        csv.check(&mut errors, 0, name, env.state().to_array()[k]);
    }
    for (k, name) in OBS_COLS.iter().enumerate() {
        csv.check(&mut errors, 0, name, obs0[k]);
    }
    csv.check(&mut errors, 0, "t", env.time_s());
    for row in 1..csv.rows.len() {
        assert_eq!(
            csv.num(row, "step"),
            row as f64,
            "{} row {row}: step column out of order",
            csv.file
        );
        let mut action = [0.0; 6];
        for (k, name) in ACT_COLS.iter().enumerate() {
            action[k] = csv.num(row, name);
        }
        let r = env.step(&action);
        csv.check(&mut errors, row, "t", env.time_s());
        for (k, name) in STATE_COLS.iter().enumerate() {
            csv.check(&mut errors, row, name, env.state().to_array()[k]);
        }
        for (k, name) in OBS_COLS.iter().enumerate() {
            csv.check(&mut errors, row, name, r.observation[k]);
        }
        csv.check(&mut errors, row, "reward", r.reward);
        let term_text = csv.text(row, "terminated");
        let terminated = match term_text {
            "0" => false,
            "1" => true,
            other => panic!(
                "{} row {row} column terminated: {other:?} is not 0/1",
                csv.file
            ),
        };
        if terminated != r.terminated {
            errors.push(format!(
                "{} row {row} column terminated: expected {terminated}, got {}",
                csv.file, r.terminated
            ));
        }
        let outcome_text = csv.text(row, "outcome");
        let outcome = outcome_from_golden(outcome_text).unwrap_or_else(|| {
            panic!(
                "{} row {row} column outcome: unknown {outcome_text:?}",
                csv.file
            )
        });
        if outcome != r.outcome {
            errors.push(format!(
                "{} row {row} column outcome: expected {outcome:?}, got {:?}",
                csv.file, r.outcome
            ));
        }
        assert!(!r.truncated, "truncated is always false");
        if terminated && row + 1 != csv.rows.len() {
            errors.push(format!(
                "{} row {row}: terminated before the last row",
                csv.file
            ));
        }
    }
    errors
}

fn replay_eval_baseline(path: &Path, params: &QuadParams) -> Vec<String> {
    let csv = Csv::read(path);
    let mut errors = Vec::new();
    let tasks = Task::evaluation_set();
    assert_eq!(
        csv.rows.len(),
        tasks.len(),
        "{}: expected one row per evaluation trajectory",
        csv.file
    );
    for row in 0..csv.rows.len() {
        let name = csv.text(row, "trajectory");
        let task = *tasks
            .iter()
            .find(|t| t.name == name)
            .unwrap_or_else(|| panic!("{} row {row}: unknown trajectory {name:?}", csv.file));
        let steps = task.eval_horizon_steps();
        csv.check(&mut errors, row, "steps", steps as f64);
        let f = fly(&mut StaticGains::baseline(), params, task, steps, None);
        csv.check(&mut errors, row, "ise", f.ise);
        csv.check(&mut errors, row, "itse", f.itse);
    }
    errors
}

fn replay_references(path: &Path) -> Vec<String> {
    let csv = Csv::read(path);
    let mut errors = Vec::new();
    let tasks = Task::evaluation_set();
    for row in 0..csv.rows.len() {
        let name = csv.text(row, "trajectory");
        let task = tasks
            .iter()
            .find(|t| t.name == name)
            .unwrap_or_else(|| panic!("{} row {row}: unknown trajectory {name:?}", csv.file));
        let r = task.reference(csv.num(row, "t"));
        csv.check(&mut errors, row, "x_ref", r.x_m);
        csv.check(&mut errors, row, "y_ref", r.y_m);
        csv.check(&mut errors, row, "vx_ref", r.vx_m_s);
        csv.check(&mut errors, row, "vy_ref", r.vy_m_s);
    }
    assert!(csv.rows.len() >= 3, "{}: too few rows", csv.file);
    errors
}

#[test]
fn every_golden_file_replays() {
    let dir = golden_dir();
    let entries = fs::read_dir(&dir).unwrap_or_else(|e| {
        panic!(
            "golden directory {} is missing ({e}); set QUADGAIN_GOLDEN_DIR or place shared/ beside the checkout",
            dir.display()
        )
    });
    let mut files: Vec<PathBuf> = entries
        .map(|e| {
            e.unwrap_or_else(|e| panic!("reading {}: {e}", dir.display()))
                .path()
        })
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    let mut replayed = Vec::new();
    let mut errors = Vec::new();
    for path in &files {
        let name = path
            .file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_default();
        if let Some((_, why)) = SKIPPED.iter().find(|(f, _)| *f == name) {
            eprintln!("skipping {name}: {why}");
            continue;
        }
        let file_errors = if name.starts_with("episode_") && name.ends_with(".csv") {
            replay_episode(path)
        } else if name == "eval_baseline.csv" {
            replay_eval_baseline(path, &QuadParams::default())
        } else if name == "eval_baseline_lag40ms_tw16.csv" {
            replay_eval_baseline(path, &lag40ms_tw16())
        } else if name == "references.csv" {
            replay_references(path)
        } else {
            panic!(
                "golden file {} has no replay; add one or list it in SKIPPED",
                path.display()
            );
        };
        errors.extend(file_errors);
        replayed.push(name);
    }
    for (f, _) in KNOWN_GOALS {
        assert!(
            replayed.iter().any(|r| r == f),
            "{f} not found in {}",
            dir.display()
        );
    }
    assert!(
        replayed.iter().any(|r| r == "eval_baseline.csv"),
        "eval_baseline.csv missing in {}",
        dir.display()
    );
    assert!(
        replayed
            .iter()
            .any(|r| r == "eval_baseline_lag40ms_tw16.csv"),
        "eval_baseline_lag40ms_tw16.csv missing in {}",
        dir.display()
    );
    assert!(
        replayed.iter().any(|r| r == "references.csv"),
        "references.csv missing in {}",
        dir.display()
    );
    let shown: Vec<&String> = errors.iter().take(20).collect();
    assert!(
        errors.is_empty(),
        "{} golden mismatches, first {}:\n{:#?}",
        errors.len(),
        shown.len(),
        shown
    );
    eprintln!("replayed {} golden files: {replayed:?}", replayed.len());
}

#[test]
fn tolerance_is_not_vacuous() {
    assert!(close(1.0, 1.0 + 0.5e-9));
    assert!(!close(1.0, 1.0 + 2e-9));
    assert!(close(0.0, 1e-12));
    assert!(!close(0.0, 1e-11));
}
