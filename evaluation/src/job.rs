//! The evaluation job of `quadgain-eval`: a validated [`EvalConfig`] and [`run`], which scores a controller, runs a search or flies the suite, and writes the table, JSON and plots.
//!
//! The binary parses and checks its flags into an [`EvalConfig`] (loading the files they
//! name), calls [`run`] with its standard output and error, and maps the [`JobError`] to its
//! exit code. The searches and their summary lines are in `search`, the suite job in
//! `suite_job`.

mod search;
mod suite_job;

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::controller::Controller;
use crate::eval::{ControllerChoice, EvalReport, evaluate, safety, safety_task_count};
use crate::output::{self, OutputError};
use crate::plots;
use crate::plots::PlotError;
use crate::schedule::GainSchedule;
use crate::suite::{SuiteError, SuiteSpec};
use crate::tune::{Objective, TuneError, TuneSettings};
use quadgain_mdp::gains::Gains;
use quadgain_mdp::params::QuadParams;

/// Where the JSON of a job goes.
#[derive(Debug, Clone, PartialEq)]
pub enum JsonTarget {
    /// The `out` writer of [`run`] (the binary's standard output); the table then goes to
    /// `err`, so the output stays parseable.
    Stdout,
    /// This file; the table goes to `out`.
    File(PathBuf),
}

/// What to evaluate: a controller known now, or the result of a search.
#[derive(Debug, Clone, PartialEq)]
pub enum Job {
    /// Score this controller.
    Evaluate(ControllerChoice),
    /// Search the tuned static gains, save them to `out` and score them.
    Tune {
        /// The search's settings.
        settings: TuneSettings,
        /// What it minimises.
        objective: Objective,
        /// Threads of the search (`None`: every core).
        threads: Option<usize>,
        /// Where the result is saved.
        out: PathBuf,
    },
    /// Search the tuned gain schedule from `from` (or, without it, from static gains searched
    /// first), save it to `out` and score it.
    TuneSchedule {
        /// The search's settings.
        settings: TuneSettings,
        /// What it minimises.
        objective: Objective,
        /// Threads of the search (`None`: every core).
        threads: Option<usize>,
        /// The static gains the search starts from; `None`: searched first (default settings).
        from: Option<Gains>,
        /// Where the result is saved.
        out: PathBuf,
    },
    /// The evaluation suite.
    Suite(SuiteJob),
}

/// The evaluation suite of baseline, tuned static gains, tuned schedule and, if given, the
/// policy; the tuned controllers not given are searched (mix objective, default settings).
#[derive(Debug, Clone, PartialEq)]
pub struct SuiteJob {
    /// Noise seeds and held-out steps.
    pub spec: SuiteSpec,
    /// Threads of the searches and the suite (`None`: every core).
    pub threads: Option<usize>,
    /// The tuned static gains, if given.
    pub tuned_static: Option<Gains>,
    /// The tuned schedule, if given.
    pub schedule: Option<GainSchedule>,
    /// The policy's parameters, if given.
    pub policy: Option<Vec<f32>>,
}

/// The evaluation job, validated: what to do, on which plant, and where the results go.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalConfig {
    /// What to do.
    pub job: Job,
    /// The plant flown.
    pub params: QuadParams,
    /// Where the JSON goes, if anywhere.
    pub json: Option<JsonTarget>,
    /// The directory the plots are written to, if any.
    pub plots_dir: Option<PathBuf>,
}

impl EvalConfig {
    /// Every setting of the job in its range (a search's settings and objective, the suite's
    /// counts): checked before the job starts, as the job itself checks them again.
    pub fn validate(&self) -> Result<(), JobError> {
        match &self.job {
            Job::Tune {
                settings,
                objective,
                ..
            }
            | Job::TuneSchedule {
                settings,
                objective,
                ..
            } => {
                settings.validate()?;
                if let Objective::Mix(m) = objective {
                    m.validate()?;
                }
            }
            Job::Suite(suite) => suite.spec.validate()?,
            Job::Evaluate(_) => {}
        }
        Ok(())
    }

    /// Every output of the job can be written (`--json FILE`, `--plots DIR`, the `--out` of a
    /// search): checked before the job starts, so a bad path fails at once instead of after
    /// the evaluation or search. Missing directories are created.
    pub fn check_outputs(&self) -> Result<(), OutputError> {
        if let Some(JsonTarget::File(path)) = &self.json {
            output::check_file("--json", path)?;
        }
        if let Some(dir) = &self.plots_dir {
            output::check_dir("--plots", dir)?;
        }
        if let Job::Tune { out, .. } | Job::TuneSchedule { out, .. } = &self.job {
            output::check_file("--out", out)?;
        }
        Ok(())
    }
}

/// Why the evaluation job failed.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    /// A search failed (or its settings are out of range).
    #[error(transparent)]
    Tune(#[from] TuneError),
    /// The suite could not be flown.
    #[error(transparent)]
    Suite(#[from] SuiteError),
    /// A plot could not be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// A result could not be serialised.
    #[error("serialising the {what}")]
    Serialise {
        /// What: "result" (a search's file) or "report" (the JSON).
        what: &'static str,
        /// serde_json's error.
        #[source]
        source: serde_json::Error,
    },
    /// A search's result file could not be written.
    #[error("writing {}", .path.display())]
    WriteResult {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The JSON file could not be written.
    #[error("writing JSON to {}", .path.display())]
    WriteJson {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The JSON could not be written to the `out` writer.
    #[error("writing JSON to stdout")]
    JsonStdout(#[source] std::io::Error),
    /// The table or a progress line could not be written.
    #[error("writing the output")]
    Output(#[source] std::io::Error),
    /// The plots directory could not be created.
    #[error("creating {}", .path.display())]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The suite's thread pool could not be built.
    #[error("building the suite's thread pool")]
    ThreadPool(#[source] rayon::ThreadPoolBuildError),
}

/// Run the job of `config`: the table (or the JSON, with [`JsonTarget::Stdout`]) goes to
/// `out`, progress lines ("tuned static gains …", "wrote …") and timings to `err`.
pub fn run(config: &EvalConfig, out: &mut dyn Write, err: &mut dyn Write) -> Result<(), JobError> {
    let params = config.params;
    let choice = match &config.job {
        Job::Evaluate(c) => c.clone(),
        Job::Tune {
            settings,
            objective,
            threads,
            out: file,
        } => ControllerChoice::TunedStatic(search::tune_static_gains(
            &params,
            settings,
            objective,
            *threads,
            Some(file),
            err,
        )?),
        Job::TuneSchedule {
            settings,
            objective,
            threads,
            from,
            out: file,
        } => {
            let start = match from {
                Some(g) => *g,
                None => {
                    say(err, "no --from: searching the static gains to start from")?;
                    search::tune_static_gains(
                        &params,
                        &TuneSettings::default(),
                        objective,
                        *threads,
                        None,
                        err,
                    )?
                }
            };
            ControllerChoice::Schedule(search::tune_schedule_from(
                &params,
                settings,
                objective,
                *threads,
                &start,
                Some(file),
                err,
            )?)
        }
        Job::Suite(suite) => return suite_job::run_suite_job(config, suite, out, err),
    };
    let mut ctrl = choice.build();
    let report = score(
        ctrl.as_mut(),
        choice.label(),
        &params,
        config.plots_dir.is_some(),
    );
    debug_assert_eq!(report.safety.map(|s| s.steps), Some(safety_task_count()));

    emit(config, &table(&report), &report, out, err)?;
    if let Some(dir) = &config.plots_dir {
        let files = plots::write_plots(&report, dir)?;
        say(
            err,
            &format!("wrote {} plots to {}", files.len(), dir.display()),
        )?;
    }
    Ok(())
}

/// One controller's evaluation exactly as `quadgain-eval --json` writes it: the paper's
/// trajectories against the baseline (with their traces when `traces`: the plots' data),
/// under `label`, and its safety envelope. The Python package's `evaluate` calls this too.
pub fn score(
    ctrl: &mut dyn Controller,
    label: &str,
    params: &QuadParams,
    traces: bool,
) -> EvalReport {
    let mut report = evaluate(ctrl, params, traces);
    report.controller = label.to_string();
    report.safety = Some(safety(ctrl, params));
    report
}

/// The table of one controller's scores against the baseline, and its safety envelope.
pub fn table(report: &EvalReport) -> String {
    let mut s = format!("controller: {}\n", report.controller);
    s += &format!(
        "{:<13} {:>12} {:>12} {:>8} {:>12} {:>12} {:>8}\n",
        "trajectory", "base ISE", "ctrl ISE", "ΔISE %", "base ITSE", "ctrl ITSE", "ΔITSE %"
    );
    for t in &report.trajectories {
        s += &format!(
            "{:<13} {:>12.6} {:>12.6} {:>8.1} {:>12.6} {:>12.6} {:>8.1}\n",
            t.name,
            t.baseline_ise,
            t.ise,
            t.ise_change_pct,
            t.baseline_itse,
            t.itse,
            t.itse_change_pct
        );
    }
    if let Some(safety) = report.safety {
        s += &format!(
            "safety envelope: diverges on {} of {} setpoint steps\n",
            safety.diverged, safety.steps
        );
    }
    s
}

/// Write `line` and a newline to `err`.
fn say(err: &mut dyn Write, line: &str) -> Result<(), JobError> {
    writeln!(err, "{line}").map_err(JobError::Output)
}

/// Save a search's result as pretty JSON to `file`, and say so on `err`.
fn write_json<T: serde::Serialize>(
    value: &T,
    file: &Path,
    err: &mut dyn Write,
) -> Result<(), JobError> {
    let json = serde_json::to_string_pretty(value).map_err(|source| JobError::Serialise {
        what: "result",
        source,
    })?;
    std::fs::write(file, json + "\n").map_err(|source| JobError::WriteResult {
        path: file.to_path_buf(),
        source,
    })?;
    say(err, &format!("wrote {}", file.display()))
}

/// Write the table and the JSON where `config.json` says: the table to `out`, or to `err`
/// when the JSON owns `out`.
fn emit(
    config: &EvalConfig,
    text: &str,
    doc: &impl serde::Serialize,
    out: &mut dyn Write,
    err: &mut dyn Write,
) -> Result<(), JobError> {
    let json = serde_json::to_string_pretty(doc).map_err(|source| JobError::Serialise {
        what: "report",
        source,
    })?;
    match &config.json {
        Some(JsonTarget::Stdout) => {
            err.write_all(text.as_bytes()).map_err(JobError::Output)?;
            writeln!(out, "{json}").map_err(JobError::JsonStdout)?;
        }
        Some(JsonTarget::File(path)) => {
            out.write_all(text.as_bytes()).map_err(JobError::Output)?;
            std::fs::write(path, json + "\n").map_err(|source| JobError::WriteJson {
                path: path.clone(),
                source,
            })?;
        }
        None => out.write_all(text.as_bytes()).map_err(JobError::Output)?,
    }
    // The next line of `err` must not overtake the table (`out` may be buffered).
    out.flush().map_err(JobError::Output)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn baseline(json: Option<JsonTarget>) -> EvalConfig {
        EvalConfig {
            job: Job::Evaluate(ControllerChoice::Baseline),
            params: QuadParams::default(),
            json,
            plots_dir: None,
        }
    }

    fn run_to_buffers(config: &EvalConfig) -> (String, String) {
        let (mut out, mut err) = (Vec::new(), Vec::new());
        run(config, &mut out, &mut err).unwrap();
        let text = |b: Vec<u8>| String::from_utf8(b).expect("the job writes UTF-8");
        (text(out), text(err))
    }

    #[test]
    fn the_table_goes_to_out_unless_the_json_owns_it() {
        let (out, err) = run_to_buffers(&baseline(None));
        assert!(
            out.starts_with("controller: baseline\ntrajectory "),
            "{out}"
        );
        assert!(
            out.ends_with("safety envelope: diverges on 0 of 80 setpoint steps\n"),
            "{out}"
        );
        assert_eq!(err, "");
        // With the JSON on `out`, `out` is only the JSON and the table moves to `err`.
        let (json, table) = run_to_buffers(&baseline(Some(JsonTarget::Stdout)));
        assert_eq!(table, out);
        let doc: serde_json::Value = serde_json::from_str(&json).unwrap();
        assert_eq!(doc["controller"], "baseline");
        assert!(json.ends_with("}\n"), "{json}");
    }

    #[test]
    fn an_unwritable_json_file_is_an_error_naming_it() {
        let path = PathBuf::from("/nonexistent-dir/x.json");
        let config = baseline(Some(JsonTarget::File(path.clone())));
        let e = run(&config, &mut Vec::new(), &mut Vec::new()).unwrap_err();
        assert!(
            matches!(&e, JobError::WriteJson { path: p, .. } if *p == path),
            "{e:?}"
        );
        assert_eq!(e.to_string(), "writing JSON to /nonexistent-dir/x.json");
    }
}
