//! The seed-study job behind `quadgain-train-inproc`: its checked configuration, and every seed
//! trained, saved, checked against its checkpoint and summarised into `study.json`.

use std::path::{Path, PathBuf};

use quadgain_evaluation::output::OutputError;
use quadgain_learner::PpoConfig;
use quadgain_learner::config::ConfigError;
use quadgain_learner::run_config::{RunConfig, RunConfigError};
use quadgain_learner::stats::WindowCounts;
use quadgain_protocol::checkpoint::{Checkpoint, CheckpointError, write_atomically};
use quadgain_protocol::env_config::EnvConfig;

use crate::inproc::UpdateLog;
use crate::seed_study::{SeedResult, StudySummary, for_each_seed, summarise, train_and_evaluate};

/// Allowed numbers of seeds trained at once.
pub const JOBS: std::ops::RangeInclusive<usize> = 1..=64;

/// A study as asked for on the command line; `None` takes the default.
#[derive(Debug, Clone, Default)]
pub struct StudyRequest {
    /// Seeds to train, each once.
    pub seeds: Vec<u64>,
    /// Directory for `seed<N>.ckpt`, `seed<N>.log.jsonl` and `study.json`.
    pub out_dir: PathBuf,
    /// Environment steps per seed [default: the configuration's].
    pub total_timesteps: Option<u64>,
    /// Learning rate [default: the configuration's].
    pub learning_rate: Option<f64>,
    /// A run config (`.toml`, its `[ppo]` table; its `[env]` must be the paper's) or a JSON
    /// `PpoConfig` [default: SPEC's].
    pub config: Option<PathBuf>,
    /// Seeds trained at once, in [`JOBS`] [default: the cores available].
    pub jobs: Option<usize>,
}

/// A checked study: what [`run_study`] trains.
#[derive(Debug, Clone)]
pub struct StudyConfig {
    /// Seeds to train, distinct, in the order their results are listed.
    pub seeds: Vec<u64>,
    /// Output directory.
    pub out_dir: PathBuf,
    /// Every seed's configuration but its seed.
    pub base: PpoConfig,
    /// Seeds trained at once.
    pub jobs: usize,
}

impl StudyConfig {
    /// The output directory (`--out-dir`, created if missing) takes files: checked before any
    /// seed trains, so a bad path fails at once instead of after the first seed's training.
    pub fn check_outputs(&self) -> Result<(), OutputError> {
        quadgain_evaluation::output::check_dir("--out-dir", &self.out_dir)
    }
}

/// Why a study cannot be made or failed.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The run config cannot be read or is invalid.
    #[error(transparent)]
    RunConfig(#[from] RunConfigError),
    /// The run config's `[env]` is not the paper's.
    #[error(
        "{}: [env] must be the paper's (ideal plant, paper task and reward): the in-process loop \
         trains and evaluates SPEC 1 only",
        .0.display()
    )]
    NotPaperEnv(PathBuf),
    /// A PPO configuration is out of range.
    #[error(transparent)]
    Ppo(#[from] ConfigError),
    /// A JSON `PpoConfig` does not parse.
    #[error("parsing {}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// serde_json's error.
        source: serde_json::Error,
    },
    /// A seed was given twice.
    #[error("--seeds: seed {0} is given twice (each seed may appear once)")]
    DuplicateSeed(u64),
    /// `--jobs` is out of range.
    #[error("--jobs {0} is out of range: allowed 1..=64")]
    Jobs(usize),
    /// A file or directory could not be read, written or created.
    #[error("{what}")]
    Io {
        /// What was being done, naming the file.
        what: String,
        /// The error.
        source: std::io::Error,
    },
    /// A checkpoint or `study.json` could not be written or read.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The checkpoint read back is not what was trained.
    #[error("{}: the checkpoint read back differs from the trained parameters", .0.display())]
    CheckpointMismatch(PathBuf),
    /// `study.json` could not be serialised.
    #[error("serialising the study")]
    Serialise(#[source] serde_json::Error),
    /// `study.json` could not be written.
    #[error("writing {}", path.display())]
    WriteStudy {
        /// The file.
        path: PathBuf,
        /// The error.
        source: CheckpointError,
    },
}

fn io_err(what: String) -> impl FnOnce(std::io::Error) -> StudyError {
    move |source| StudyError::Io { what, source }
}

impl StudyRequest {
    /// The study this asks for, every value checked before anything is written or trained.
    pub fn resolve(self) -> Result<StudyConfig, StudyError> {
        let mut base = match &self.config {
            Some(p) if p.extension().is_some_and(|e| e == "toml") => {
                let run = RunConfig::load(p)?;
                if run.env != EnvConfig::default() {
                    return Err(StudyError::NotPaperEnv(p.clone()));
                }
                run.ppo
            }
            Some(p) => serde_json::from_str::<PpoConfig>(
                &std::fs::read_to_string(p).map_err(io_err(format!("reading {}", p.display())))?,
            )
            .map_err(|source| StudyError::Parse {
                path: p.clone(),
                source,
            })?,
            None => PpoConfig::default(),
        };
        if let Some(t) = self.total_timesteps {
            base.total_timesteps = t;
        }
        if let Some(lr) = self.learning_rate {
            base.learning_rate = lr;
        }
        base.validate()?;
        // A seed given twice would train twice and count twice in the study's statistics.
        let mut seen = std::collections::BTreeSet::new();
        if let Some(&dup) = self.seeds.iter().find(|&&s| !seen.insert(s)) {
            return Err(StudyError::DuplicateSeed(dup));
        }
        let jobs = self
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        if !JOBS.contains(&jobs) {
            return Err(StudyError::Jobs(jobs));
        }
        Ok(StudyConfig {
            seeds: self.seeds,
            out_dir: self.out_dir,
            base,
            jobs,
        })
    }
}

/// What [`run_study`] reports while it runs (from the seeds' threads).
#[derive(Debug, Clone, Copy)]
pub enum StudyEvent<'a> {
    /// Seed `seed` finished an update.
    Update {
        /// The seed.
        seed: u64,
        /// The update's log line.
        log: &'a UpdateLog,
    },
    /// Seed `seed` is trained, saved and checked.
    SeedDone(&'a SeedDone),
}

/// How a seed's training went.
#[derive(Debug, Clone)]
pub struct SeedDone {
    /// The seed.
    pub seed: u64,
    /// Updates trained (the final policy version).
    pub updates: u64,
    /// Environment steps taken.
    pub env_steps: u64,
    /// Wall time of training and evaluation, s.
    pub wall_s: f64,
    /// Seconds in rollouts.
    pub rollout_s: f64,
    /// Seconds in updates.
    pub update_s: f64,
    /// Every training episode's ending.
    pub episodes: WindowCounts,
    /// The checkpoint written.
    pub checkpoint: PathBuf,
}

/// A finished study.
#[derive(Debug)]
pub struct StudyOutcome {
    /// Every seed's result, in the order asked for.
    pub rows: Vec<SeedResult>,
    /// The seeds judged together.
    pub summary: StudySummary,
    /// Where `study.json` was written.
    pub study_json: PathBuf,
}

/// Trains and evaluates every seed of `config` (`config.jobs` at a time), writes each one's
/// checkpoint and training log, then `study.json` (the configuration, every seed's outcome and
/// the summary).
pub fn run_study(
    config: &StudyConfig,
    on_event: &(dyn Fn(StudyEvent<'_>) + Sync),
) -> Result<StudyOutcome, StudyError> {
    let out_dir = &config.out_dir;
    std::fs::create_dir_all(out_dir).map_err(io_err(format!("creating {}", out_dir.display())))?;
    // An earlier study's summary goes before the first seed trains: a study stopped halfway
    // leaves no study.json that disagrees with the checkpoints beside it.
    let path = out_dir.join("study.json");
    match std::fs::remove_file(&path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(io_err(format!("removing {}", path.display()))(e));
        }
        _ => {}
    }
    // One seed at a time: give its updates both cores (results do not depend on it).
    let threads = if config.jobs == 1 || config.seeds.len() == 1 {
        2
    } else {
        1
    };
    let rows = for_each_seed(&config.seeds, config.jobs, |seed| {
        train_seed(seed, &config.base, threads, out_dir, on_event)
    })
    .into_iter()
    .collect::<Result<Vec<_>, _>>()?;
    let summary = summarise(&rows);
    // The whole study for scripts: the configuration, every seed's outcome and the summary.
    let study = serde_json::json!({ "config": config.base, "seeds": rows, "summary": summary });
    let mut bytes = serde_json::to_vec_pretty(&study).map_err(StudyError::Serialise)?;
    bytes.push(b'\n');
    write_atomically(&path, &bytes).map_err(|source| StudyError::WriteStudy {
        path: path.clone(),
        source,
    })?;
    Ok(StudyOutcome {
        rows,
        summary,
        study_json: path,
    })
}

/// Trains and evaluates one seed, writes its checkpoint and training log, and checks that the
/// checkpoint read back holds exactly the parameters evaluated.
fn train_seed(
    seed: u64,
    base: &PpoConfig,
    threads: usize,
    out_dir: &Path,
    on_event: &(dyn Fn(StudyEvent<'_>) + Sync),
) -> Result<SeedResult, StudyError> {
    let config = PpoConfig {
        seed,
        ..base.clone()
    };
    let mut log_lines = String::new();
    let (trainer, result) = train_and_evaluate(config, threads, |log| {
        log_lines.push_str(&serde_json::to_string(log).unwrap_or_default());
        log_lines.push('\n');
        on_event(StudyEvent::Update { seed, log });
    })?;
    let (rollout_s, update_s) = trainer.timings();
    let ckpt_path = out_dir.join(format!("seed{seed}.ckpt"));
    trainer
        .ppo()
        .checkpoint(trainer.env_steps())
        .save(&ckpt_path)?;
    std::fs::write(out_dir.join(format!("seed{seed}.log.jsonl")), log_lines)
        .map_err(io_err("writing the training log".into()))?;
    // What `quadgain-eval --checkpoint` would evaluate is what was evaluated here.
    let loaded = Checkpoint::load(&ckpt_path)?;
    if loaded.params != trainer.ppo().params() {
        return Err(StudyError::CheckpointMismatch(ckpt_path));
    }
    on_event(StudyEvent::SeedDone(&SeedDone {
        seed,
        updates: trainer.ppo().policy_version(),
        env_steps: trainer.env_steps(),
        wall_s: result.wall_s,
        rollout_s,
        update_s,
        episodes: *trainer.stats().total(),
        checkpoint: ckpt_path,
    }));
    Ok(result)
}

/// Every seed's evaluation as a Markdown table (with a blank line before it), one line per
/// trajectory.
pub fn results_table(rows: &[SeedResult]) -> String {
    let mut t = String::from(
        "\n| seed | trajectory | baseline ISE | policy ISE | ΔISE | baseline ITSE | policy ITSE | ΔITSE |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for SeedResult { seed, report, .. } in rows {
        for r in &report.trajectories {
            t += &format!(
                "| {seed} | {} | {:.4} | {:.4} | {:+.1} % | {:.4} | {:.4} | {:+.1} % |\n",
                r.name,
                r.baseline_ise,
                r.ise,
                r.ise_change_pct,
                r.baseline_itse,
                r.itse,
                r.itse_change_pct
            );
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request() -> StudyRequest {
        StudyRequest {
            seeds: vec![0, 1],
            out_dir: PathBuf::from("/nonexistent/never"),
            jobs: Some(1),
            ..StudyRequest::default()
        }
    }

    #[test]
    fn an_earlier_studys_summary_is_gone_before_the_first_seed_trains() {
        let dir = std::env::temp_dir().join(format!("qg-study-stale-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let study = dir.join("study.json");
        std::fs::write(&study, "{\"from\": \"an earlier study\"}").unwrap();
        let config = StudyRequest {
            seeds: vec![0],
            out_dir: dir.clone(),
            total_timesteps: Some(6144),
            ..request()
        }
        .resolve()
        .unwrap();
        // The first event comes from the first seed's training: by then the old summary is
        // gone (a study stopped there leaves none).
        let seen = std::sync::Mutex::new(None);
        run_study(&config, &|_| {
            seen.lock().unwrap().get_or_insert(study.exists());
        })
        .unwrap();
        assert_eq!(*seen.lock().unwrap(), Some(false));
        let text = std::fs::read_to_string(&study).unwrap();
        assert!(text.contains("\"seeds\""), "the new summary: {text}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn flags_are_checked_before_anything_is_written() {
        let e = StudyRequest {
            seeds: vec![4, 1, 4],
            ..request()
        }
        .resolve()
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "--seeds: seed 4 is given twice (each seed may appear once)"
        );
        let e = StudyRequest {
            jobs: Some(65),
            ..request()
        }
        .resolve()
        .unwrap_err();
        assert_eq!(e.to_string(), "--jobs 65 is out of range: allowed 1..=64");
        let c = StudyRequest {
            total_timesteps: Some(12288),
            ..request()
        }
        .resolve()
        .unwrap();
        assert_eq!((c.base.total_timesteps, c.jobs), (12288, 1));
    }
}
