//! Choosing a run's checkpoint on training-side data only: the tuning's mix objective and the safety envelope flown with validation noise seeds, never the evaluation suite's.
//!
//! The tuned static gains and the tuned schedule (`crate::tune`) are the best of many
//! candidates by the mix objective, subject to safety on the envelope. The selection treats
//! a run's numbered checkpoints as candidates the same way. It differs from the tuning in one
//! respect, and that difference makes it stricter: the envelope is flown with **validation** noise
//! seeds (`seed_base …`, disjoint from the suite's `0 … K−1`), so a selected policy
//! meets the suite's envelope on draws the selection never saw.
//!
//! **Rule** (fixed before it was run on any policy): a checkpoint is *eligible* if it diverges
//! (`d > 10 m`) on none of the 80 steps with any validation seed and stays within the margin on
//! every mix episode (a finite objective). The chosen checkpoint is the eligible one with the
//! lowest objective. Ties go to the later update. If none is eligible, the chosen one
//! is the one with the fewest divergences, then the lowest objective, and the selection says
//! it is not safe.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::eval::safety_task_count;
use crate::output::{self, OutputError};
use crate::policy::PolicyController;
use crate::tune::{MixObjective, Scorer, TUNE_DIVERGENCE_M};
use quadgain_mdp::params::QuadParams;
use quadgain_mdp::{EnvConfig, EnvConfigError};
use quadgain_protocol::checkpoint::{Checkpoint, CheckpointError, write_atomically};
use quadgain_protocol::layout::N_PARAMS;
use quadgain_protocol::run_dir::{RunDir, parse_numbered_checkpoint};

/// Settings of a selection. `Default`: 64 mix episodes, 10 validation seeds from 1 000 000,
/// a 5 m margin.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SelectSettings {
    /// Episodes of the mix objective (the tuning's seeded set, `MixObjective` seed 0).
    /// Default 64, as the tuning.
    pub episodes: usize,
    /// Validation noise seeds each of the 80 envelope steps is flown with. Default 10 (twice
    /// the suite's K = 5).
    pub safety_seeds: usize,
    /// The first validation noise seed; the seeds are `seed_base … seed_base + safety_seeds −
    /// 1`. Default 1 000 000, beyond every seed the suite can fly (K ≤ 1000).
    pub seed_base: u64,
    /// The objective's disqualifying distance on a mix episode, m, and the distance the
    /// envelope's "over the margin" count uses. Default 5 m, as the tuning.
    pub margin_m: f64,
}

impl Default for SelectSettings {
    fn default() -> Self {
        SelectSettings {
            episodes: MixObjective::default().episodes,
            safety_seeds: 10,
            seed_base: 1_000_000,
            margin_m: TUNE_DIVERGENCE_M,
        }
    }
}

/// Smallest validation seed accepted: above the suite's largest K (1000).
pub const MIN_SEED_BASE: u64 = 1000;

/// Why a selection could not run.
#[derive(Debug, thiserror::Error)]
pub enum SelectError {
    /// A setting is out of its range.
    #[error("selection setting {field} = {value} is out of range {range}")]
    Setting {
        /// The field.
        field: &'static str,
        /// The value given.
        value: String,
        /// The allowed range.
        range: &'static str,
    },
    /// The checkpoint directory could not be read.
    #[error("reading {}: {source}", .dir.display())]
    Read {
        /// The directory.
        dir: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// No numbered checkpoint at or after the first update asked for.
    #[error("no numbered checkpoint (update-NNNN.ckpt) at update ≥ {from} in {}", .dir.display())]
    NoCheckpoint {
        /// The directory.
        dir: PathBuf,
        /// The first update asked for.
        from: u64,
    },
    /// The run's `config.toml` could not be read.
    #[error("reading the run's {}", .path.display())]
    RunConfig {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The run's `config.toml` has an unusable `[env]` table.
    #[error("{0}")]
    Env(String),
    /// The run's `[env]` names an invalid plant.
    #[error("invalid plant")]
    Plant(#[source] EnvConfigError),
    /// A checkpoint could not be loaded or the selected copy written.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// A checkpoint's parameter vector does not fit this build's layout.
    #[error("{}: holds {params} parameters, this build's layout has {N_PARAMS}", .path.display())]
    Layout {
        /// The checkpoint.
        path: PathBuf,
        /// How many parameters it holds.
        params: usize,
    },
    /// The thread pool could not be built.
    #[error("building the thread pool")]
    ThreadPool(#[source] rayon::ThreadPoolBuildError),
    /// The chosen checkpoint could not be read back for the copy.
    #[error("reading {}", .path.display())]
    ReadChosen {
        /// The checkpoint.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The selection could not be serialised.
    #[error("serialising the selection")]
    Serialise(#[source] serde_json::Error),
}

impl SelectError {
    /// Whether a setting or the run's files are at fault (its configuration, its
    /// `checkpoints/` missing or unreadable, a checkpoint damaged or of another layout): a
    /// usage error of `quadgain-select` (exit 2), as a bad input file is for every binary.
    pub fn is_usage(&self) -> bool {
        matches!(
            self,
            Self::Setting { .. }
                | Self::NoCheckpoint { .. }
                | Self::RunConfig { .. }
                | Self::Env(_)
                | Self::Plant(_)
                | Self::Read { .. }
                | Self::Checkpoint(_)
                | Self::Layout { .. }
        )
    }
}

/// The run directory `run_dir` exists and takes the selection's files (`selection.md`,
/// `selection.json`, and `checkpoints/selected.ckpt` when `checkpoints/` exists): checked
/// before any checkpoint is scored.
pub fn check_outputs(run_dir: &Path) -> Result<(), OutputError> {
    output::check_existing_dir("RUN_DIR", run_dir)?;
    let checkpoints = RunDir::new(run_dir).checkpoints();
    if checkpoints.exists() {
        output::check_existing_dir("RUN_DIR", &checkpoints)?;
    }
    Ok(())
}

impl SelectSettings {
    /// Check the fields against their ranges (those of the tuning's mix objective).
    pub fn validate(&self) -> Result<(), SelectError> {
        let objective = self.objective();
        objective.validate().map_err(|e| match e {
            crate::tune::TuneError::Setting {
                field,
                value,
                range,
            } => SelectError::Setting {
                field: match field {
                    "divergence_m" => "margin_m",
                    f => f,
                },
                value,
                range,
            },
            other => SelectError::Setting {
                field: "settings",
                value: other.to_string(),
                range: "valid",
            },
        })?;
        if self.seed_base < MIN_SEED_BASE || self.seed_base.checked_add(100).is_none() {
            return Err(SelectError::Setting {
                field: "seed_base",
                value: self.seed_base.to_string(),
                range: "[1000, 2^64 − 101]",
            });
        }
        Ok(())
    }

    /// The mix objective scored (the tuning's set, with this margin).
    fn objective(&self) -> MixObjective {
        MixObjective {
            episodes: self.episodes,
            safety_seeds: self.safety_seeds,
            divergence_m: self.margin_m,
            ..MixObjective::default()
        }
    }

    /// The validation noise seeds.
    pub fn seeds(&self) -> Vec<u64> {
        (self.seed_base..self.seed_base + self.safety_seeds as u64).collect()
    }
}

/// One scored checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// Its update number.
    pub update: u64,
    /// Its file.
    pub path: PathBuf,
    /// Mean ISE/ISE_baseline over the mix episodes; `null` in JSON (`+∞` here) if a mix
    /// episode went past the margin.
    #[serde(with = "finite_or_null")]
    pub objective: f64,
    /// Envelope steps past the margin with some validation seed.
    pub over_margin: usize,
    /// Envelope steps past 10 m with some validation seed (of 80).
    pub diverged: usize,
}

impl Candidate {
    fn eligible(&self) -> bool {
        self.diverged == 0 && self.objective.is_finite()
    }
}

/// The scored checkpoints and the choice.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Selection {
    /// The settings used.
    pub settings: SelectSettings,
    /// Every candidate, in update order.
    pub candidates: Vec<Candidate>,
    /// Index of the chosen one in `candidates`.
    pub chosen: usize,
    /// Whether the chosen one is eligible (safe on the validation envelope).
    pub safe: bool,
}

impl Selection {
    /// The chosen checkpoint.
    pub fn chosen(&self) -> &Candidate {
        &self.candidates[self.chosen]
    }
}

/// The numbered checkpoints `update-NNNN.ckpt` of `dir` with update ≥ `from`, in update
/// order.
pub fn numbered_checkpoints(dir: &Path, from: u64) -> Result<Vec<(u64, PathBuf)>, SelectError> {
    let read = |source| SelectError::Read {
        dir: dir.to_path_buf(),
        source,
    };
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(read)? {
        let path = entry.map_err(read)?.path();
        let update = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(parse_numbered_checkpoint);
        if let Some(u) = update.filter(|&u| u >= from) {
            found.push((u, path));
        }
    }
    found.sort();
    if found.is_empty() {
        return Err(SelectError::NoCheckpoint {
            dir: dir.to_path_buf(),
            from,
        });
    }
    Ok(found)
}

/// A checkpoint to score: its update, its file and its policy's parameters.
#[derive(Debug, Clone)]
pub struct Policy {
    /// Update number.
    pub update: u64,
    /// File.
    pub path: PathBuf,
    /// The flat parameter vector (checked against the layout by the caller).
    pub params: Vec<f32>,
}

/// Score every policy (in parallel on the current rayon pool; the result does not depend on
/// the number of threads) and choose by the rule of this module's documentation.
pub fn select(
    plant: &QuadParams,
    settings: &SelectSettings,
    policies: &[Policy],
) -> Result<Selection, SelectError> {
    settings.validate()?;
    let scorer = Scorer::mix_with_safety_seeds(plant, &settings.objective(), settings.seeds());
    let candidates: Vec<Candidate> = policies
        .par_iter()
        .map(|p| {
            let mut ctrl = PolicyController::new(p.params.clone())
                .expect("select's callers check the parameter vector against the layout");
            let objective = scorer.score(&mut ctrl);
            let (over_margin, diverged) = scorer.envelope_counts(&mut ctrl);
            Candidate {
                update: p.update,
                path: p.path.clone(),
                objective,
                over_margin,
                diverged,
            }
        })
        .collect();
    let (chosen, safe) = choose(&candidates);
    Ok(Selection {
        settings: *settings,
        candidates,
        chosen,
        safe,
    })
}

/// The rule: the eligible candidate with the lowest objective (ties: the later); else the
/// fewest divergences, then the lowest objective. `(index, eligible)`; `candidates` must not
/// be empty.
fn choose(candidates: &[Candidate]) -> (usize, bool) {
    let key = |c: &Candidate| (!c.eligible(), c.diverged, c.objective);
    let mut best = 0;
    for (i, c) in candidates.iter().enumerate().skip(1) {
        let (a, b) = (key(c), key(&candidates[best]));
        // `<=` on the objective gives ties to the later update (candidates are in order).
        if (a.0, a.1) < (b.0, b.1) || ((a.0, a.1) == (b.0, b.1) && a.2 <= b.2) {
            best = i;
        }
    }
    (best, candidates[best].eligible())
}

/// Markdown table of a selection, the chosen row in bold.
pub fn table(sel: &Selection) -> String {
    let s = &sel.settings;
    let mut md = format!(
        "checkpoint selection: mix objective over {} episodes (margin {} m), envelope × {} \
         validation seeds from {}\n\n| update | mix objective | envelope over {} m | \
         envelope diverged |\n|---|---|---|---|\n",
        s.episodes, s.margin_m, s.safety_seeds, s.seed_base, s.margin_m
    );
    for (i, c) in sel.candidates.iter().enumerate() {
        let obj = if c.objective.is_finite() {
            format!("{:.4}", c.objective)
        } else {
            "past the margin".to_owned()
        };
        let row = format!(
            "{} | {obj} | {} | {} of {}",
            c.update,
            c.over_margin,
            c.diverged,
            safety_task_count()
        );
        if i == sel.chosen {
            md.push_str(&format!("| **{}** |\n", row.replace(" | ", "** | **")));
        } else {
            md.push_str(&format!("| {row} |\n"));
        }
    }
    md.push_str(&format!(
        "\nchosen: update {} ({})\n",
        sel.chosen().update,
        if sel.safe {
            "safe on the validation envelope"
        } else {
            "NOT safe: no candidate is; the one with the fewest divergences"
        }
    ));
    md
}

/// A selection of a run's checkpoint, as `quadgain-select RUN_DIR` asks for it.
#[derive(Debug, Clone, PartialEq)]
pub struct SelectJob {
    /// The run directory (holds `config.toml` and `checkpoints/update-NNNN.ckpt`).
    pub run_dir: PathBuf,
    /// First update considered; `None`: half of the last numbered update.
    pub from_update: Option<u64>,
    /// The selection's settings (checked by [`select`]).
    pub settings: SelectSettings,
    /// Threads (`None`: every core); the result does not depend on it.
    pub threads: Option<usize>,
}

/// What [`run_selection`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct SelectOutcome {
    /// The scored candidates and the choice.
    pub selection: Selection,
    /// Its markdown table ([`table`]), as saved in `RUN_DIR/selection.md`.
    pub table: String,
    /// The copy of the chosen checkpoint, `RUN_DIR/checkpoints/selected.ckpt`.
    pub selected: PathBuf,
}

/// Choose the checkpoint of `job.run_dir` on the run's plant: score its numbered checkpoints
/// from `job.from_update` on (and `latest.ckpt`, when it holds a later update), copy the
/// chosen one to `checkpoints/selected.ckpt` (read back through the verifying loader) and
/// write `selection.md` and `selection.json` into the run directory.
pub fn run_selection(job: &SelectJob) -> Result<SelectOutcome, SelectError> {
    let config = RunDir::new(&job.run_dir).config();
    let text = std::fs::read_to_string(&config).map_err(|source| SelectError::RunConfig {
        path: config.clone(),
        source,
    })?;
    let env = EnvConfig::from_toml_table(&text, &config.display().to_string())
        .map_err(SelectError::Env)?;
    let plant = QuadParams::from_env(&env).map_err(SelectError::Plant)?;
    let dir = RunDir::new(&job.run_dir).checkpoints();
    let all = numbered_checkpoints(&dir, 0)?;
    let last = all.last().map_or(0, |(u, _)| *u);
    let from = job.from_update.unwrap_or(last / 2);
    let files: Vec<(u64, PathBuf)> = all.into_iter().filter(|(u, _)| *u >= from).collect();
    if files.is_empty() {
        return Err(SelectError::NoCheckpoint { dir, from });
    }
    let policy = |update: u64, path: PathBuf, ckpt: Checkpoint| -> Result<Policy, SelectError> {
        if ckpt.params.len() != N_PARAMS {
            return Err(SelectError::Layout {
                path,
                params: ckpt.params.len(),
            });
        }
        Ok(Policy {
            update,
            path,
            params: ckpt.params,
        })
    };
    let mut policies = files
        .into_iter()
        .map(|(update, path)| policy(update, path.clone(), Checkpoint::load(&path)?))
        .collect::<Result<Vec<_>, _>>()?;
    // The final policy is in latest.ckpt only when the run's last update is not a multiple of
    // `checkpoint_every`: a candidate too, under its own update number.
    let latest = RunDir::new(&job.run_dir).latest_checkpoint();
    if latest.exists() {
        let ckpt = Checkpoint::load(&latest)?;
        let update = ckpt.header.update_index;
        if update > last {
            policies.push(policy(update, latest, ckpt)?);
        }
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(job.threads.unwrap_or(0))
        .build()
        .map_err(SelectError::ThreadPool)?;
    let selection = pool.install(|| select(&plant, &job.settings, &policies))?;
    let md = table(&selection);
    let chosen = selection.chosen();
    let bytes = std::fs::read(&chosen.path).map_err(|source| SelectError::ReadChosen {
        path: chosen.path.clone(),
        source,
    })?;
    let selected = dir.join("selected.ckpt");
    write_atomically(&selected, &bytes)?;
    // Read back through the verifying loader: the copy is a valid checkpoint.
    Checkpoint::load(&selected)?;
    let json = serde_json::to_string_pretty(&selection).map_err(SelectError::Serialise)?;
    for (name, body) in [("selection.md", &md), ("selection.json", &json)] {
        write_atomically(&job.run_dir.join(name), body.as_bytes())?;
    }
    Ok(SelectOutcome {
        selection,
        table: md,
        selected,
    })
}

/// `f64` as a JSON number, `+∞` as `null`.
mod finite_or_null {
    use serde::{Deserialize, Deserializer, Serializer};

    /// A finite `x` as a number, any other as `null`.
    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_finite() {
            s.serialize_f64(*x)
        } else {
            s.serialize_none()
        }
    }

    /// A number as itself, `null` as `+∞`.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadgain_protocol::layout::{LAYOUT, N_PARAMS};

    fn cand(update: u64, objective: f64, diverged: usize) -> Candidate {
        Candidate {
            update,
            path: PathBuf::from(format!("update-{update:04}.ckpt")),
            objective,
            over_margin: diverged,
            diverged,
        }
    }

    #[test]
    fn the_rule_takes_the_best_safe_one_and_ties_go_to_the_later() {
        let c = [
            cand(4, 0.30, 0),
            cand(8, 0.20, 2), // better but unsafe
            cand(12, 0.25, 0),
            cand(16, f64::INFINITY, 0), // past the margin on a mix episode
            cand(20, 0.25, 0),
        ];
        assert_eq!(choose(&c), (4, true));
        // None eligible: the fewest divergences, then the objective.
        let c = [cand(4, 0.2, 3), cand(8, 0.3, 1), cand(12, 0.25, 1)];
        assert_eq!(choose(&c), (2, false));
    }

    #[test]
    fn numbered_checkpoints_are_found_in_update_order_from_the_first_asked() {
        let dir = std::env::temp_dir().join(format!("qg-select-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for name in [
            "update-0012.ckpt",
            "update-0004.ckpt",
            "update-0100.ckpt",
            "latest.ckpt",
            "update-x.ckpt",
            "update-0008.ckpt.tmp",
        ] {
            std::fs::write(dir.join(name), b"").unwrap();
        }
        let found = numbered_checkpoints(&dir, 5).unwrap();
        let updates: Vec<u64> = found.iter().map(|(u, _)| *u).collect();
        assert_eq!(updates, [12, 100]);
        assert!(matches!(
            numbered_checkpoints(&dir, 101),
            Err(SelectError::NoCheckpoint { from: 101, .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_settings_name_the_field() {
        let bad = |s: SelectSettings, field: &str| match s.validate() {
            Err(SelectError::Setting { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: {other:?}"),
        };
        let d = SelectSettings::default();
        bad(SelectSettings { episodes: 0, ..d }, "episodes");
        bad(
            SelectSettings {
                safety_seeds: 0,
                ..d
            },
            "safety_seeds",
        );
        bad(SelectSettings { margin_m: 0.5, ..d }, "margin_m");
        bad(SelectSettings { seed_base: 4, ..d }, "seed_base");
        assert!(d.validate().is_ok());
        assert_eq!(d.seeds().first(), Some(&1_000_000));
        assert_eq!(d.seeds().len(), 10);
    }

    #[test]
    fn a_policy_that_flies_the_baseline_scores_one_and_an_unsafe_one_is_not_chosen() {
        // All-zero weights fly the baseline gains: the mix objective is ISE/ISE_base = 1 on
        // every episode (the SPEC plant diverges on none of the envelope's steps). A head bias
        // of ±1 flies SPEC 5.1's corner [2.0, −0.5, 10, 10, 3.0, 15], which diverges on 12 of
        // the 80 steps of the (noise-free) SPEC plant.
        let plant = QuadParams::default();
        let settings = SelectSettings {
            episodes: 4,
            safety_seeds: 1,
            ..SelectSettings::default()
        };
        let mut hot = vec![0.0f32; N_PARAMS];
        for (b, a) in hot[LAYOUT.policy.b3.range()]
            .iter_mut()
            .zip([1.0, -1.0, 1.0, -1.0, 1.0, 1.0])
        {
            *b = a;
        }
        let policies = [
            Policy {
                update: 4,
                path: PathBuf::from("a"),
                params: hot,
            },
            Policy {
                update: 8,
                path: PathBuf::from("b"),
                params: vec![0.0; N_PARAMS],
            },
        ];
        let sel = select(&plant, &settings, &policies).unwrap();
        let base = &sel.candidates[1];
        assert!((base.objective - 1.0).abs() < 1e-12, "{base:?}");
        assert_eq!((base.diverged, base.over_margin), (0, 0));
        let hot = &sel.candidates[0];
        assert_eq!(hot.diverged, 12, "{hot:?}");
        assert!(hot.over_margin >= 12, "{hot:?}");
        assert_eq!((sel.chosen, sel.safe), (1, true));
    }

    fn checkpoint(update: u64, params: Vec<f32>) -> Checkpoint {
        use quadgain_protocol::checkpoint::{AdamState, CheckpointHeader, RngState};
        Checkpoint {
            header: CheckpointHeader {
                run_config: "{}".into(),
                policy_version: update,
                env_steps: 0,
                update_index: update,
            },
            adam: AdamState::zeros(params.len()),
            params,
            rng: RngState {
                seed: [0; 32],
                stream: 0,
                word_pos: 0,
            },
            resume: Default::default(),
        }
    }

    #[test]
    fn a_run_selection_scores_the_later_half_and_latest_and_copies_the_chosen() {
        let run = std::env::temp_dir().join(format!("qg-select-run-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&run);
        let dir = run.join("checkpoints");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(run.join("config.toml"), "[env]\nplant = \"ideal\"\n").unwrap();
        // Update 2 is before half of the last numbered one (8): not a candidate. Update 8
        // holds a bias of +5 on the head (every gain at its upper end, unsafe); latest.ckpt
        // (update 10, later than every numbered one) the zero policy, the baseline.
        let mut hot = vec![0.0f32; N_PARAMS];
        hot[LAYOUT.policy.b3.range()].fill(5.0);
        for (u, params, name) in [
            (2, vec![0.0; N_PARAMS], "update-0002.ckpt"),
            (4, vec![0.0; N_PARAMS], "update-0004.ckpt"),
            (8, hot, "update-0008.ckpt"),
            (10, vec![0.0; N_PARAMS], "latest.ckpt"),
        ] {
            checkpoint(u, params).save(&dir.join(name)).unwrap();
        }
        let job = SelectJob {
            run_dir: run.clone(),
            from_update: None,
            settings: SelectSettings {
                episodes: 2,
                safety_seeds: 1,
                ..SelectSettings::default()
            },
            threads: Some(1),
        };
        let o = run_selection(&job).unwrap();
        let updates: Vec<u64> = o.selection.candidates.iter().map(|c| c.update).collect();
        assert_eq!(updates, [4, 8, 10]);
        // 4 and 10 tie (both the baseline): the later one.
        assert_eq!((o.selection.chosen().update, o.selection.safe), (10, true));
        assert_eq!(o.selected, dir.join("selected.ckpt"));
        assert_eq!(
            std::fs::read(&o.selected).unwrap(),
            std::fs::read(dir.join("latest.ckpt")).unwrap()
        );
        assert_eq!(
            std::fs::read_to_string(run.join("selection.md")).unwrap(),
            o.table
        );
        let json: Selection =
            serde_json::from_str(&std::fs::read_to_string(run.join("selection.json")).unwrap())
                .unwrap();
        assert_eq!(json.chosen, o.selection.chosen);
        // Nothing from update 11 on: a named error.
        let late = SelectJob {
            from_update: Some(11),
            ..job
        };
        assert!(matches!(
            run_selection(&late),
            Err(SelectError::NoCheckpoint { from: 11, .. })
        ));
        std::fs::remove_dir_all(&run).ok();
    }
}
