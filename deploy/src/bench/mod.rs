//! The end-to-end benchmark behind `quadgain-bench` and `deploy/bench.sh`: the paper run (sync
//! and async) with its time breakdown and CPU use, a scaling table over actor and env counts
//! (full training, and collection alone), and a long run's memory — as a Markdown report.

mod interval;
mod learning_seeds;
mod live_eval;
mod measure;
pub mod readme;
mod real_mix;
mod report;
mod sampler;
mod table;

use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};
use std::process::ExitStatus;

use crate::launch::{ActorNice, LaunchError};
use quadgain_evaluation::output::{self, OutputError};

/// Allowed updates per configuration of the scaling table.
pub const SCALING_UPDATES: RangeInclusive<u64> = 1..=100;
/// Allowed pairs of paper runs without and with the live evaluator (0 skips the table).
pub const LIVE_EVAL_PAIRS: RangeInclusive<usize> = 0..=10;
/// Allowed sync / async pairs of the realistic-plant section.
pub const REAL_MIX_PAIRS: RangeInclusive<usize> = 1..=5;
/// Allowed updates per configuration of the collection-only table.
pub const COLLECT_UPDATES: RangeInclusive<u64> = 2..=1000;
/// Allowed factors of the memory run over the paper's steps (0: no memory run).
pub const MEMORY_FACTOR: RangeInclusive<u64> = 0..=100;
/// Allowed numbers of seeds of the learning table (0 skips it).
pub const LEARNING_SEEDS: RangeInclusive<u64> = 0..=20;

/// What to measure and where; values within the ranges above (the caller checks them).
#[derive(Debug, Clone)]
pub struct BenchConfig {
    /// Work directory for the runs, created if missing.
    pub work_dir: PathBuf,
    /// Remove the work directory after a successful benchmark (it is kept on failure).
    pub remove_work_dir: bool,
    /// Directory of the quadgain binaries.
    pub bin_dir: PathBuf,
    /// Updates per configuration of the scaling table, in [`SCALING_UPDATES`].
    pub scaling_updates: u64,
    /// Measure the scaling tables.
    pub scaling: bool,
    /// Pairs of paper runs without and with the live evaluator, in [`LIVE_EVAL_PAIRS`].
    pub live_eval_pairs: usize,
    /// Updates per configuration of the collection-only table, in [`COLLECT_UPDATES`].
    pub collect_updates: u64,
    /// The memory run trains this many times the paper's steps, in [`MEMORY_FACTOR`].
    pub memory_factor: u64,
    /// Seeds 0..N of the learning table, in [`LEARNING_SEEDS`].
    pub learning_seeds: u64,
    /// Niceness of the actors in the async runs [default: the launcher's].
    pub async_actor_nice: Option<ActorNice>,
    /// A line of `cargo bench --bench ppo -- --ratio-only` output to include.
    pub update_ratio_line: Option<String>,
    /// The `floors:` lines of `cargo bench --bench floors` to include (may be empty).
    pub floors_lines: Vec<String>,
    /// A real-mix configuration (`deploy/real-mix.toml`) whose seed 0 is trained in sync and
    /// async mode for the realistic-plant section; `None` skips it.
    pub real_mix: Option<PathBuf>,
    /// Alternated sync / async pairs of the real-mix seed, in [`REAL_MIX_PAIRS`].
    pub real_mix_pairs: usize,
}

/// The Markdown report, and the part of it that goes into the README.
#[derive(Debug, Clone)]
pub struct BenchReport {
    /// The whole report.
    pub markdown: String,
    /// The date line, the targets table and the scaling tables (with their `## Targets`
    /// heading; see [`BenchReport::readme_block`]).
    readme: String,
}

impl BenchReport {
    /// What goes between the README's markers: the date line, the targets table and the
    /// scaling tables.
    pub fn readme_block(&self) -> String {
        self.readme.replace("## Targets\n\n", "")
    }

    /// Writes the report to `out` and splices its block into the README at `readme`, each if
    /// given.
    pub fn save(&self, out: Option<&Path>, readme: Option<&Path>) -> Result<(), BenchError> {
        if let Some(out) = out {
            std::fs::write(out, &self.markdown).map_err(BenchError::io("writing", out))?;
        }
        if let Some(readme) = readme {
            let text =
                std::fs::read_to_string(readme).map_err(BenchError::io("reading", readme))?;
            std::fs::write(readme, readme::splice(&text, &self.readme_block())?)
                .map_err(BenchError::io("writing", readme))?;
        }
        Ok(())
    }
}

/// Why the benchmark failed.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A file or directory could not be read, written or created.
    #[error("{what} {}", path.display())]
    Io {
        /// `reading`, `writing` or `creating`.
        what: &'static str,
        /// The file or directory.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A run's JSON output could not be parsed.
    #[error("parsing {}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The error.
        source: serde_json::Error,
    },
    /// A training run failed.
    #[error("run {name}")]
    Launch {
        /// The run's name in the work directory.
        name: String,
        /// The launcher's error.
        source: LaunchError,
    },
    /// `quadgain-eval` could not be started.
    #[error("running quadgain-eval")]
    Eval(#[source] std::io::Error),
    /// `quadgain-eval` failed.
    #[error("quadgain-eval failed: {0}")]
    EvalFailed(ExitStatus),
    /// A run configuration the bench was given cannot be used.
    #[error("configuration {}", .path.display())]
    Config {
        /// The file.
        path: PathBuf,
        /// Why.
        source: quadgain_learner::run_config::RunConfigError,
    },
    /// The README lacks the bench block's markers.
    #[error("the README has no {} … {} markers", readme::BEGIN, readme::END)]
    NoMarkers,
    /// The README's markers are the wrong way round.
    #[error("{} comes before {}", readme::END, readme::BEGIN)]
    MarkersOutOfOrder,
    /// An output of the benchmark cannot be written.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// `--readme FILE` cannot take the report (unreadable, or without the bench markers).
    #[error("--readme {}", .path.display())]
    Readme {
        /// The README.
        path: PathBuf,
        /// Why.
        source: Box<BenchError>,
    },
}

impl BenchError {
    fn io<'a>(what: &'static str, path: &'a Path) -> impl FnOnce(std::io::Error) -> Self + 'a {
        move |source| Self::Io {
            what,
            path: path.to_path_buf(),
            source,
        }
    }

    fn json(path: &Path) -> impl FnOnce(serde_json::Error) -> Self + '_ {
        move |source| Self::Json {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// The benchmark's outputs can be written, checked before its runs (which take hours):
/// `--out FILE` and `--work-dir DIR` (created if missing), and `--readme FILE`, which must be
/// readable, writable and hold the bench block's markers.
pub fn check_outputs(
    work_dir: &Path,
    out: Option<&Path>,
    readme: Option<&Path>,
) -> Result<(), BenchError> {
    if let Some(out) = out {
        output::check_file("--out", out)?;
    }
    if let Some(path) = readme {
        let bad = |source| BenchError::Readme {
            path: path.to_path_buf(),
            source: Box::new(source),
        };
        let text = std::fs::read_to_string(path)
            .map_err(BenchError::io("reading", path))
            .map_err(bad)?;
        readme::splice(&text, "").map_err(bad)?;
        output::check_file("--readme", path)?;
    }
    // Last: nothing is left behind when an output above is refused.
    output::check_dir("--work-dir", work_dir)?;
    Ok(())
}

/// Runs every measurement `config` asks for and returns the report; removes the work directory
/// afterwards if asked to and the benchmark succeeded.
pub async fn run(config: &BenchConfig) -> Result<BenchReport, BenchError> {
    let work = &config.work_dir;
    std::fs::create_dir_all(work).map_err(BenchError::io("creating", work))?;
    let ctx = measure::Ctx {
        work: work.clone(),
        bin_dir: config.bin_dir.clone(),
        async_actor_nice: config.async_actor_nice,
    };
    let r = report::report(config, &ctx).await;
    if r.is_ok() && config.remove_work_dir {
        // Its own scratch directory (the runs' checkpoints and logs): kept only on failure.
        let _ = std::fs::remove_dir_all(work);
    }
    r
}
