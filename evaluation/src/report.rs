//! The report of a training run: the paper's figures from `metrics.jsonl`, the checkpoints and
//! `eval.json` (Fig. 2 outcomes per monitoring window, Fig. 3 training curves, Fig. 4a mean
//! episode reward, Fig. 4b/4c the training step flown by an early and a late policy, Fig. 5 the
//! evaluation trajectories flown, Fig. 6 the gains over time) and the evaluation table of
//! baseline, tuned static gains (`static.json`) and policy with their safety envelopes; for a
//! run on a non-ideal plant or the mix task also the evaluation suite's table (baseline, tuned
//! static, tuned schedule, policy) and the gains-against-error figure.

use std::path::{Path, PathBuf};

use plotters::prelude::*;
use quadgain_protocol::checkpoint::Checkpoint;
use quadgain_protocol::run_dir::{CHECKPOINTS, RunDir, numbered_checkpoint_name};
use serde_json::Value;

use crate::controller::{Controller, StaticGains};
use crate::eval::ControllerChoice;
use crate::eval::{EvalReport, Trace, evaluate, fly, safety};
use crate::output::{self, OutputError};
use crate::plots::plot_gains_vs_error;
use crate::plots::{
    Flown, PathPanel, PlotError, canvas, draw_err, padded_range, plot_gains_compare,
    plot_paths_compare, register_font, save_indexed,
};
use crate::policy::PolicyController;
use crate::schedule::{GainSchedule, load_schedule, schedule_from_str};
use crate::select::numbered_checkpoints;
use crate::static_file::{StaticFileError, load_static, static_from_str};
use crate::suite::{SuiteSpec, record_gains, run_suite};
use crate::tune::{
    MixObjective, Objective, TuneError, TuneSettings, schedule_settings, tune, tune_schedule,
    tune_static,
};
use quadgain_mdp::env::TaskFamily;
use quadgain_mdp::gains::{GAIN_NAMES, Gains};
use quadgain_mdp::params::QuadParams;
use quadgain_mdp::task::Task;
use quadgain_protocol::env_config::EnvConfig;

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file of the run could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// `metrics.jsonl` has a line that is not JSON.
    #[error("{path}, line {line}: {message}")]
    BadMetrics {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// serde_json's message.
        message: String,
    },
    /// `metrics.jsonl` has no update yet.
    #[error("{0} holds no update yet: nothing to draw")]
    NoUpdates(PathBuf),
    /// A checkpoint could not be loaded.
    #[error(transparent)]
    Checkpoint(#[from] quadgain_protocol::checkpoint::CheckpointError),
    /// A plot could not be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// The run's `static.json` is unusable.
    #[error(transparent)]
    StaticFile(#[from] StaticFileError),
    /// The run has no `static.json` and the search failed.
    #[error(transparent)]
    Tune(#[from] TuneError),
    /// The run's `config.toml` has an unusable `[env]` table.
    #[error("{0}")]
    Config(String),
    /// The suite could not be flown.
    #[error(transparent)]
    Suite(#[from] crate::suite::SuiteError),
    /// The report file could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The directory holds no training run (no `metrics.jsonl`): nothing is drawn or made in
    /// it.
    #[error("RUN_DIR {0}: not a training run (it has no metrics.jsonl); nothing was written")]
    NotARun(PathBuf),
    /// A live run holds the directory: its checkpoints and metrics are still being written.
    #[error(
        "RUN_DIR {}: a live run is training in it{} (its metrics and checkpoints are not final); \
         nothing was written: report it once the run has ended",
        .dir.display(),
        .holder.map_or_else(String::new, |p| format!(" (pid {p})"))
    )]
    Live {
        /// The run directory.
        dir: PathBuf,
        /// The live holder's pid, as `run.lock` names it.
        holder: Option<u32>,
    },
}

impl ReportError {
    /// Whether the run's files are at fault (not a run, or its `config.toml`, `metrics.jsonl`,
    /// `static.json` or a checkpoint unreadable or malformed), not the making of the report: a
    /// usage error of `quadgain-report` (exit 2), as a bad input file is for every binary.
    pub fn is_input(&self) -> bool {
        matches!(
            self,
            Self::Config(_)
                | Self::Read { .. }
                | Self::BadMetrics { .. }
                | Self::NoUpdates(_)
                | Self::Checkpoint(_)
                | Self::StaticFile(_)
                | Self::NotARun(_)
                | Self::Live { .. }
        )
    }
}

/// The run directory `run_dir` exists and the report's directory in it (`report/`, created
/// if missing) can be written: checked before any figure is drawn or search run.
pub fn check_outputs(run_dir: &Path) -> Result<(), OutputError> {
    output::check_existing_dir("RUN_DIR", run_dir)?;
    output::check_dir("RUN_DIR", &RunDir::new(run_dir).report())
}

/// `run_dir` holds a training run (its `metrics.jsonl`) that no live process holds
/// (`run.lock`), unless `in_run` (the launcher's own report, made under the run's lock once
/// training is over): checked before [`check_outputs`] makes `report/` in it.
pub fn check_run(run_dir: &Path, in_run: bool) -> Result<(), ReportError> {
    let layout = RunDir::new(run_dir);
    if run_dir.is_dir() && !layout.metrics().is_file() {
        return Err(ReportError::NotARun(run_dir.to_path_buf()));
    }
    if in_run {
        return Ok(());
    }
    match quadgain_protocol::lock::ExclusiveLock::holder(&layout.run_lock()) {
        Some(holder) => Err(ReportError::Live {
            dir: run_dir.to_path_buf(),
            holder,
        }),
        None => Ok(()),
    }
}

/// One line of a panel: label, colour and points.
struct Series {
    label: String,
    colour: RGBColor,
    points: Vec<(f64, f64)>,
    /// Draw markers instead of a line (a reference that is a single point).
    markers: bool,
}

/// One panel: title, axis labels and its lines.
struct Panel {
    title: String,
    x_label: String,
    y_label: String,
    series: Vec<Series>,
}

const BLUE: RGBColor = RGBColor(31, 119, 180);
const RED: RGBColor = RGBColor(214, 39, 40);
const GREEN: RGBColor = RGBColor(44, 160, 44);
const ORANGE: RGBColor = RGBColor(255, 127, 14);

/// x-axis label of the training curves (ticks in thousands).
const STEPS_LABEL: &str = "environment steps";

/// Draw `panels` stacked vertically into one PNG.
fn draw_panels(path: &Path, title: &str, panels: &[Panel]) -> Result<(), PlotError> {
    register_font()?;
    let height = 330 * panels.len() as u32 + 50;
    let size = (900, height);
    let mut buf = canvas(size);
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        let err = draw_err(path);
        root.fill(&WHITE).map_err(|e| err(Box::new(e)))?;
        let root = root
            .titled(title, ("sans-serif", 26))
            .map_err(|e| err(Box::new(e)))?;
        for (area, panel) in root.split_evenly((panels.len(), 1)).iter().zip(panels) {
            let xs = panel
                .series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| &p.0));
            let ys = panel
                .series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| &p.1));
            let (x0, x1) = padded_range(xs, 1e-9);
            let (y0, y1) = padded_range(ys, 1e-6);
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.title, ("sans-serif", 22))
                .margin(12)
                .x_label_area_size(48)
                .y_label_area_size(80)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|e| err(Box::new(e)))?;
            let steps_axis = panel.x_label == STEPS_LABEL;
            let thousands = |v: &f64| format!("{:.0}k", v / 1000.0);
            let plain = |v: &f64| plotters::data::float::pretty_print_float(*v, false);
            let x_fmt: &dyn Fn(&f64) -> String = if steps_axis { &thousands } else { &plain };
            chart
                .configure_mesh()
                // No minor grid: cleaner, and smaller files.
                .light_line_style(WHITE)
                .x_label_formatter(x_fmt)
                .x_desc(panel.x_label.as_str())
                .y_desc(panel.y_label.as_str())
                .label_style(("sans-serif", 16))
                .axis_desc_style(("sans-serif", 18))
                .draw()
                .map_err(|e| err(Box::new(e)))?;
            for s in &panel.series {
                let colour = s.colour;
                let drawn = if s.markers {
                    chart.draw_series(
                        s.points
                            .iter()
                            .map(|&p| Cross::new(p, 8, colour.stroke_width(3))),
                    )
                } else {
                    chart.draw_series(LineSeries::new(
                        s.points.iter().copied(),
                        colour.stroke_width(2),
                    ))
                };
                drawn
                    .map_err(|e| err(Box::new(e)))?
                    .label(s.label.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
                    });
            }
            chart
                .configure_series_labels()
                .label_font(("sans-serif", 17))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(|e| err(Box::new(e)))?;
        }
        root.present().map_err(|e| err(Box::new(e)))?;
    }
    save_indexed(path, size, &buf)?;
    Ok(())
}

/// Read `metrics.jsonl` of a run.
pub fn read_metrics(run_dir: &Path) -> Result<Vec<Value>, ReportError> {
    let path = RunDir::new(run_dir).metrics();
    let text = std::fs::read_to_string(&path).map_err(|source| ReportError::Read {
        path: path.clone(),
        source,
    })?;
    let mut out = Vec::new();
    for (i, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        out.push(
            serde_json::from_str(line).map_err(|e| ReportError::BadMetrics {
                path: path.clone(),
                line: i + 1,
                message: e.to_string(),
            })?,
        );
    }
    if out.is_empty() {
        return Err(ReportError::NoUpdates(path));
    }
    Ok(out)
}

fn curve(metrics: &[Value], key: &str) -> Vec<(f64, f64)> {
    metrics
        .iter()
        .filter_map(|m| Some((m["env_steps"].as_f64()?, m[key].as_f64()?)))
        .collect()
}

fn series(label: &str, colour: RGBColor, points: Vec<(f64, f64)>) -> Series {
    Series {
        label: label.to_owned(),
        colour,
        points,
        markers: false,
    }
}

fn panel(title: &str, y_label: &str, series: Vec<Series>) -> Panel {
    Panel {
        title: title.to_owned(),
        x_label: STEPS_LABEL.to_owned(),
        y_label: y_label.to_owned(),
        series,
    }
}

/// Fly the training step task for 5 s with the policy of `ckpt` on `params`, recording the path.
fn fly_step(ckpt: &Path, params: &QuadParams) -> Result<Trace, ReportError> {
    let c = Checkpoint::load(ckpt)?;
    let mut ctrl = PolicyController::new(c.params)
        .expect("a verified checkpoint holds a full parameter vector");
    let mut trace = Trace::default();
    fly(&mut ctrl, params, Task::training(), 500, Some(&mut trace));
    Ok(trace)
}

/// What [`write_report`] draws, and how it makes what the run lacks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReportOptions {
    /// Update of the early policy flown on the step task (the paper: 12). Default 12.
    pub early: u64,
    /// Update of the late policy (the paper: 28). Default 28.
    pub late: u64,
    /// Search run (and saved as `static.json`) when the run has no `static.json`.
    /// Default: `TuneSettings::default()`, as `quadgain-eval --tune-static`.
    pub tune: TuneSettings,
    /// The suite flown when the run's `config.toml` has a non-ideal plant or the mix task.
    /// Default: `SuiteSpec::default()`.
    pub suite: SuiteSpec,
    /// Settings of the searches the suite section runs when the run's plant is neither `real`
    /// (whose tuned files are built in) nor has `suite_static.json` / `suite_schedule.json`:
    /// static, then schedule. Default: those of `quadgain-eval --tune-static` and
    /// `--tune-schedule`.
    pub suite_tune: (TuneSettings, TuneSettings),
}

impl Default for ReportOptions {
    fn default() -> Self {
        ReportOptions {
            early: 12,
            late: 28,
            tune: TuneSettings::default(),
            suite: SuiteSpec::default(),
            suite_tune: (TuneSettings::default(), schedule_settings()),
        }
    }
}

/// `evaluation/data/real/static.json`, built in: the tuned static gains of the `real` plant
/// (`deploy/real/make.sh`).
const REAL_STATIC: &str = include_str!("../data/real/static.json");
/// `evaluation/data/real/schedule.json`, built in: the tuned schedule of the `real` plant.
const REAL_SCHEDULE: &str = include_str!("../data/real/schedule.json");

/// The run's plant and episode setup from `config.toml`'s `[env]` table, if the file exists.
fn run_env(run_dir: &Path) -> Result<Option<EnvConfig>, ReportError> {
    let path = RunDir::new(run_dir).config();
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    EnvConfig::from_toml_table(&text, &path.display().to_string())
        .map(Some)
        .map_err(ReportError::Config)
}

/// The tuned static gains and schedule of the suite on `params`: the run's
/// `suite_static.json` and `suite_schedule.json` if both exist; else, on the `real` plant, the
/// built-in `deploy/real/` files; else searched here (mix objective) and saved as those two
/// files. The note says which.
fn suite_controllers(
    run_dir: &Path,
    params: &QuadParams,
    settings: &(TuneSettings, TuneSettings),
) -> Result<(Gains, GainSchedule, String), ReportError> {
    let (sp, cp) = (
        run_dir.join("suite_static.json"),
        run_dir.join("suite_schedule.json"),
    );
    if sp.exists() && cp.exists() {
        return Ok((
            load_static(&sp)?,
            load_schedule(&cp)?,
            "from the run's suite_static.json and suite_schedule.json".into(),
        ));
    }
    if *params == QuadParams::REAL {
        return Ok((
            static_from_str(REAL_STATIC, Path::new("evaluation/data/real/static.json"))?,
            schedule_from_str(REAL_SCHEDULE, Path::new("evaluation/data/real/schedule.json"))?,
            "evaluation/data/real/static.json and schedule.json, built in (made by deploy/real/make.sh)"
                .into(),
        ));
    }
    let objective = Objective::Mix(MixObjective::default());
    let st = tune_static(params, &settings.0, &objective, None)?;
    let sc = tune_schedule(params, &settings.1, &objective, &st.gains, None)?;
    for (path, json) in [
        (&sp, serde_json::to_string_pretty(&st)),
        (&cp, serde_json::to_string_pretty(&sc)),
    ] {
        let json = json.expect("tuning results serialise: plain numbers and strings");
        std::fs::write(path, json + "\n").map_err(|source| ReportError::Write {
            path: path.clone(),
            source,
        })?;
    }
    Ok((
        st.gains,
        sc.schedule,
        "the run had no suite_static.json / suite_schedule.json: searched here \
         (`--objective mix`, default settings) and saved"
            .into(),
    ))
}

/// The suite section of `report.md` and `fig_gains_vs_error.png`, when the run's plant is not
/// the ideal one or its task is mix; `None` otherwise.
/// `env` is the run's `[env]` (if it has a config.toml) and `params` its resolved plant.
fn suite_section(
    run_dir: &Path,
    out: &Path,
    env: Option<&EnvConfig>,
    params: QuadParams,
    policy: Option<&[f32]>,
    options: &ReportOptions,
) -> Result<Option<(String, PathBuf)>, ReportError> {
    let Some(env) = env else {
        return Ok(None);
    };
    if params == QuadParams::SPEC && env.task != TaskFamily::Mix {
        return Ok(None);
    }
    let (tuned, schedule, from) = suite_controllers(run_dir, &params, &options.suite_tune)?;
    let mut choices = vec![
        ControllerChoice::Baseline,
        ControllerChoice::TunedStatic(tuned),
        ControllerChoice::Schedule(schedule),
    ];
    if let Some(p) = policy {
        choices.push(ControllerChoice::Policy(p.to_vec()));
    }
    let spec = &options.suite;
    let reports = choices
        .iter()
        .map(|c| run_suite(spec, &params, c.label(), &|| c.build()))
        .collect::<Result<Vec<_>, _>>()?;
    let samples = policy.map(|p| {
        let c = ControllerChoice::Policy(p.to_vec());
        record_gains(spec, &params, &|| c.build())
    });
    let fig = out.join("fig_gains_vs_error.png");
    plot_gains_vs_error(samples.as_deref(), &schedule, &tuned, &fig)?;
    let mut md = format!(
        "\n## Suite on the run's plant ({})\n\n\
         Mean ISE (m²·s) over {} noise seeds per trajectory, with the change against the \
         baseline and against the tuned static gains; {} held-out random steps (mean ISE of \
         those that did not diverge, and how many diverged); the safety envelope flown with \
         each noise seed (a step counts if any flight diverges). Tuned controllers: {from}. \
         Same as `quadgain-eval --suite --env-config config.toml` with those files \
         (docs/evaluation.md, \"Suite on the realistic plant\").\n\n",
        params.plant_name(),
        spec.noise_seeds,
        spec.heldout_steps,
    );
    md += &crate::suite::table(&reports);
    Ok(Some((md, fig)))
}

/// One controller of the evaluation table: label, colour, its scores with traces and safety.
struct Scored {
    label: &'static str,
    colour: RGBColor,
    report: EvalReport,
}

/// Evaluate `ctrl` with traces, and its safety envelope.
fn score(
    label: &'static str,
    colour: RGBColor,
    ctrl: &mut dyn Controller,
    params: &QuadParams,
) -> Scored {
    let mut report = evaluate(ctrl, params, true);
    report.controller = label.to_owned();
    report.safety = Some(safety(ctrl, params));
    Scored {
        label,
        colour,
        report,
    }
}

/// The run's tuned static gains: `static.json` if there is one, else a search with
/// `settings`, saved there; the note says which.
fn tuned_static(
    run_dir: &Path,
    params: &QuadParams,
    settings: &TuneSettings,
) -> Result<(Gains, String), ReportError> {
    let path = RunDir::new(run_dir).static_gains();
    if path.exists() {
        return Ok((load_static(&path)?, "from static.json".into()));
    }
    let t = tune(params, settings, None)?;
    let json = serde_json::to_string_pretty(&t)
        .expect("a TunedStatic serialises: plain numbers and strings");
    std::fs::write(&path, json + "\n").map_err(|source| ReportError::Write {
        path: path.clone(),
        source,
    })?;
    Ok((
        t.gains,
        format!(
            "the run had no static.json: searched here (seed {}, {} random points, {} generations) and saved",
            settings.seed, settings.random, settings.generations
        ),
    ))
}

/// The flight of `s` on trajectory `i`, for a comparison plot.
fn flown(s: &Scored, i: usize) -> Option<Flown<'_>> {
    s.report.trajectories[i].trace.as_ref().map(|trace| Flown {
        label: s.label,
        colour: s.colour,
        trace,
    })
}

/// `0.1234 (−57.1 %)`, or the bare value for the baseline.
fn cell(value: f64, base: f64, relative: bool) -> String {
    if relative {
        format!("{value:.4} ({:+.1} %)", 100.0 * (value - base) / base).replace('-', "−")
    } else {
        format!("{value:.4}")
    }
}

/// Paper Table 3 with the tuned static gains and every controller's safety envelope.
fn table(rows: &[(&str, &EvalReport)]) -> String {
    let Some((_, base)) = rows.first() else {
        return String::new();
    };
    let names: Vec<&str> = base.trajectories.iter().map(|t| t.name.as_str()).collect();
    let mut md = String::from("| controller |");
    for kind in ["ISE", "ITSE"] {
        for n in &names {
            md += &format!(" {n} {kind} |");
        }
    }
    md += " diverges on (safety envelope) |\n|---|";
    md += &"---|".repeat(2 * names.len() + 1);
    md.push('\n');
    for (i, (label, r)) in rows.iter().enumerate() {
        md += &format!("| {label} |");
        for t in &r.trajectories {
            md += &format!(" {} |", cell(t.ise, t.baseline_ise, i > 0));
        }
        for t in &r.trajectories {
            md += &format!(" {} |", cell(t.itse, t.baseline_itse, i > 0));
        }
        md += &match r.safety {
            Some(s) => format!(" {} of {} steps |\n", s.diverged, s.steps),
            None => " not measured |\n".to_owned(),
        };
    }
    // The policy against the tuned static gains, when both are there.
    let find = |l: &str| rows.iter().find(|(label, _)| *label == l).map(|(_, r)| *r);
    if let (Some(p), Some(st)) = (find("policy"), find("tuned static")) {
        md += "| policy vs tuned static |";
        let pct = |a: f64, b: f64| format!(" {:+.1} % |", 100.0 * (a - b) / b).replace('-', "−");
        for (a, b) in p.trajectories.iter().zip(&st.trajectories) {
            md += &pct(a.ise, b.ise);
        }
        for (a, b) in p.trajectories.iter().zip(&st.trajectories) {
            md += &pct(a.itse, b.itse);
        }
        md += " |\n";
    }
    md
}

/// A figure or table row the report left out, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Skipped {
    /// Which one ("Fig. 4b/4c", "Fig. 4c", …).
    pub what: String,
    /// Why, and what to do about it.
    pub why: String,
}

impl std::fmt::Display for Skipped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} skipped: {}", self.what, self.why)
    }
}

/// What [`write_report`] did: the files it wrote and what it left out.
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    /// The files written, `report.md` last.
    pub files: Vec<PathBuf>,
    /// Every figure or table row left out, with the reason; `report.md` lists them too
    /// (section "Skipped").
    pub skipped: Vec<Skipped>,
}

/// Write the report of `run_dir` into `run_dir/report/`; returns the files written and what
/// was skipped. `options.early` and `options.late` are the updates whose checkpoints fly
/// the step task; a missing checkpoint skips its figure, and the report says which and why
/// (as for the policy without `latest.ckpt` and a live curve that cannot be drawn). A run
/// without `static.json` gets one (see [`ReportOptions::tune`]).
///
/// The pipeline: the training figures (Fig. 2, 3, 4a), the run's plant, the step task
/// (Fig. 4b/4c), the live evaluation curve, the evaluated controllers and their figures
/// (Fig. 5, 6), then `report.md`: the table, the suite section, the figures, what was
/// skipped and the notes.
pub fn write_report(run_dir: &Path, options: &ReportOptions) -> Result<Written, ReportError> {
    let metrics = read_metrics(run_dir)?;
    let out = report_dir(run_dir)?;
    let mut made = Made::default();
    made.files.push(fig2_outcomes(&metrics, &out)?);
    made.files.push(fig3_training(&metrics, &out)?);
    made.files.push(fig4a_reward(&metrics, &out)?);
    let (env, params) = run_plant(run_dir)?;
    fig4bc_step_task(run_dir, &out, &metrics, &params, options, &mut made)?;
    live_curve(run_dir, &out, &mut made);
    let evaluated = evaluate_controllers(run_dir, &params, options, &mut made)?;
    made.files.push(fig5_trajectories(&evaluated.scored, &out)?);
    made.files.extend(fig6_gains(&evaluated.scored, &out)?);
    let rows = table_rows(run_dir, &evaluated.scored, &mut made.notes);
    let mut md = evaluation_section(&params, &rows, &evaluated);
    if let Some((section, fig)) = suite_section(
        run_dir,
        &out,
        env.as_ref(),
        params,
        evaluated.policy_params.as_deref(),
        options,
    )? {
        md += &section;
        made.files.push(fig);
    }
    md += &figures_section(&made.files);
    md += &skipped_section(&made.skipped);
    md += &notes_section(&made.notes);
    made.files.push(write_index(&out, &md)?);
    Ok(Written {
        files: made.files,
        skipped: made.skipped,
    })
}

/// What the report has made so far: the files written, the notes for `report.md` and what
/// it skipped.
#[derive(Default)]
struct Made {
    files: Vec<PathBuf>,
    notes: Vec<String>,
    skipped: Vec<Skipped>,
}

/// `run_dir/report/`, created if need be.
fn report_dir(run_dir: &Path) -> Result<PathBuf, ReportError> {
    let out = RunDir::new(run_dir).report();
    std::fs::create_dir_all(&out).map_err(|source| ReportError::Write {
        path: out.clone(),
        source,
    })?;
    Ok(out)
}

/// Fig. 2: outcomes per monitoring window (the counts logged when a window closes).
fn fig2_outcomes(metrics: &[Value], out: &Path) -> Result<PathBuf, ReportError> {
    let f2 = out.join("fig2_outcomes.png");
    draw_panels(
        &f2,
        "Episode outcomes per monitoring window",
        &[panel(
            "successes, deviations and time-outs per window",
            "episodes",
            vec![
                series("success", GREEN, curve(metrics, "window_successes")),
                series("deviation", RED, curve(metrics, "window_deviations")),
                series("time-out", ORANGE, curve(metrics, "window_timeouts")),
            ],
        )],
    )?;
    Ok(f2)
}

/// Fig. 3: training curves (entropy loss, explained variance, value loss).
fn fig3_training(metrics: &[Value], out: &Path) -> Result<PathBuf, ReportError> {
    let f3 = out.join("fig3_training.png");
    draw_panels(
        &f3,
        "Training curves",
        &[
            panel(
                "entropy loss",
                "entropy loss",
                vec![series("entropy loss", BLUE, curve(metrics, "entropy_loss"))],
            ),
            panel(
                "explained variance",
                "explained variance",
                vec![series(
                    "explained variance",
                    GREEN,
                    curve(metrics, "explained_variance"),
                )],
            ),
            panel(
                "value loss",
                "value loss",
                vec![series("value loss", RED, curve(metrics, "value_loss"))],
            ),
        ],
    )?;
    Ok(f3)
}

/// Fig. 4a: mean episode reward.
fn fig4a_reward(metrics: &[Value], out: &Path) -> Result<PathBuf, ReportError> {
    let f4a = out.join("fig4a_reward.png");
    draw_panels(
        &f4a,
        "Mean episode reward (last 100 episodes)",
        &[panel(
            "mean episode reward",
            "reward",
            vec![series(
                "mean episode reward",
                BLUE,
                curve(metrics, "mean_episode_reward"),
            )],
        )],
    )?;
    Ok(f4a)
}

/// The run's plant (config.toml's [env]; the ideal one without it), with the `[env]` table:
/// every flight of the report is flown on it, so the table's rows (and eval.json's policy
/// row, flown by the launcher on the same plant) compare like with like.
fn run_plant(run_dir: &Path) -> Result<(Option<EnvConfig>, QuadParams), ReportError> {
    let env = run_env(run_dir)?;
    let params = match &env {
        Some(env) => QuadParams::from_env(env)
            .map_err(|e| ReportError::Config(format!("config.toml: {e}")))?,
        None => QuadParams::default(),
    };
    Ok((env, params))
}

/// `checkpoints/update-NNNN.ckpt` of `run_dir`.
fn update_checkpoint(run_dir: &Path, update: u64) -> PathBuf {
    RunDir::new(run_dir).numbered_checkpoint(update)
}

/// Fig. 4b/4c: the step task flown by the early (4b) and the late (4c) policy, those whose
/// checkpoint exists; what is missing is skipped, and [`step_task_skip`] says why.
fn fig4bc_step_task(
    run_dir: &Path,
    out: &Path,
    metrics: &[Value],
    params: &QuadParams,
    options: &ReportOptions,
    made: &mut Made,
) -> Result<(), ReportError> {
    let mut flights = Vec::new();
    let mut missing = Vec::new();
    for (u, colour, fig) in [(options.early, ORANGE, "4b"), (options.late, BLUE, "4c")] {
        let ckpt = update_checkpoint(run_dir, u);
        if ckpt.exists() {
            flights.push((u, colour, fly_step(&ckpt, params)?));
        } else {
            missing.push((fig, u));
        }
    }
    if !missing.is_empty() {
        let numbered: Vec<u64> = numbered_checkpoints(&RunDir::new(run_dir).checkpoints(), 0)
            .map(|found| found.into_iter().map(|(u, _)| u).collect())
            .unwrap_or_default();
        made.skipped
            .push(step_task_skip(&missing, updates_done(metrics), &numbered));
    }
    if flights.is_empty() {
        return Ok(());
    }
    let f4b = out.join("fig4bc_step_task.png");
    draw_panels(
        &f4b,
        "Training step task flown by an early and a late policy",
        &step_task_panels(&flights),
    )?;
    made.files.push(f4b);
    Ok(())
}

/// The updates a run has done: the largest `update` of its metrics (their number without one).
fn updates_done(metrics: &[Value]) -> u64 {
    metrics
        .iter()
        .filter_map(|m| m["update"].as_u64())
        .max()
        .unwrap_or(metrics.len() as u64)
}

/// What is skipped of Fig. 4b/4c: `missing` (figure, update; not empty) have no checkpoint,
/// in a run of `updates` updates whose numbered checkpoints are of `numbered`.
fn step_task_skip(missing: &[(&str, u64)], updates: u64, numbered: &[u64]) -> Skipped {
    let mut files: Vec<String> = missing
        .iter()
        .map(|&(_, u)| format!("{CHECKPOINTS}/{}", numbered_checkpoint_name(u)))
        .collect();
    files.dedup();
    let list = |us: &[u64]| -> String {
        let text = |us: &[u64]| us.iter().map(u64::to_string).collect::<Vec<_>>();
        if us.len() <= 8 {
            text(us).join(", ")
        } else {
            let (head, tail) = (text(&us[..3]), text(&us[us.len() - 3..]));
            format!(
                "{}, …, {} ({} in all)",
                head.join(", "),
                tail.join(", "),
                us.len()
            )
        }
    };
    let have = match numbered {
        [] => "no numbered checkpoint".to_owned(),
        [u] => format!("one numbered checkpoint, of update {u}"),
        _ => format!("numbered checkpoints of updates {}", list(numbered)),
    };
    let plural = if updates == 1 { "" } else { "s" };
    let (what, choose) = match missing {
        [(fig, _)] if *fig == "4b" => ("Fig. 4b", "choose another with --early"),
        [_] => ("Fig. 4c", "choose another with --late"),
        _ => ("Fig. 4b/4c", "choose others with --early/--late"),
    };
    Skipped {
        what: what.to_owned(),
        why: format!(
            "{} not found (the run has {updates} update{plural} and {have}); {choose}",
            files.join(" and ")
        ),
    }
}

/// The three panels of Fig. 4b/4c (path, x(t), y(t)) of `flights` (update, colour, trace;
/// not empty), each with the reference of the first flight.
fn step_task_panels(flights: &[(u64, RGBColor, Trace)]) -> [Panel; 3] {
    let path_series = |f: &dyn Fn(&Trace) -> Vec<(f64, f64)>| -> Vec<Series> {
        flights
            .iter()
            .map(|(u, c, t)| series(&format!("policy of update {u}"), *c, f(t)))
            .collect()
    };
    let reference = |f: &dyn Fn(&Trace) -> Vec<(f64, f64)>| f(&flights[0].2);
    let xy = |t: &Trace| t.px.iter().copied().zip(t.py.iter().copied()).collect();
    let xy_ref = |t: &Trace| {
        t.x_ref
            .iter()
            .copied()
            .zip(t.y_ref.iter().copied())
            .collect()
    };
    let xt = |t: &Trace| t.t.iter().copied().zip(t.px.iter().copied()).collect();
    let xt_ref = |t: &Trace| t.t.iter().copied().zip(t.x_ref.iter().copied()).collect();
    let yt = |t: &Trace| t.t.iter().copied().zip(t.py.iter().copied()).collect();
    let yt_ref = |t: &Trace| t.t.iter().copied().zip(t.y_ref.iter().copied()).collect();
    let with_ref = |mut v: Vec<Series>, r: Vec<(f64, f64)>| {
        v.push(series("reference", RGBColor(0, 0, 0), r));
        v
    };
    [
        Panel {
            title: "path (x–y); the reference is the goal point".into(),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            series: {
                let mut v = path_series(&xy);
                let mut goal = reference(&xy_ref);
                goal.dedup();
                v.push(Series {
                    markers: true,
                    ..series("reference (goal)", RGBColor(0, 0, 0), goal)
                });
                v
            },
        },
        Panel {
            title: "x(t)".into(),
            x_label: "t (s)".into(),
            y_label: "x (m)".into(),
            series: with_ref(path_series(&xt), reference(&xt_ref)),
        },
        Panel {
            title: "y(t)".into(),
            x_label: "t (s)".into(),
            y_label: "y (m)".into(),
            series: with_ref(path_series(&yt), reference(&yt_ref)),
        },
    ]
}

/// The live evaluator's ISE/ITSE against env steps (eval_curve.jsonl, when the run had one).
fn live_curve(run_dir: &Path, out: &Path, made: &mut Made) {
    match crate::curve::write_curve(run_dir, out) {
        Ok(Some(p)) => made.files.push(p),
        Ok(None) => {}
        Err(e) => made.skipped.push(Skipped {
            what: format!("The live evaluation curve ({})", crate::curve::CURVE_PNG),
            why: e.to_string(),
        }),
    }
}

/// The controllers of the evaluation, flown with traces on the run's plant: baseline, tuned
/// static gains and, if the run has a final checkpoint, the policy.
struct Evaluated {
    /// Baseline, tuned static and (if any) policy, in that order.
    scored: Vec<Scored>,
    /// The tuned static gains.
    tuned_gains: Gains,
    /// Where they come from (for the table's text).
    tuned_from: String,
    /// The policy's parameters (`checkpoints/latest.ckpt`), if the run has them.
    policy_params: Option<Vec<f32>>,
}

/// Fly the evaluation (Fig. 5, Fig. 6 and the table): baseline, tuned static gains and the
/// final policy on the three trajectories, on the run's plant.
fn evaluate_controllers(
    run_dir: &Path,
    params: &QuadParams,
    options: &ReportOptions,
    made: &mut Made,
) -> Result<Evaluated, ReportError> {
    let mut scored = vec![score(
        "baseline",
        BLUE,
        &mut StaticGains::baseline(),
        params,
    )];
    let (tuned_gains, tuned_from) = tuned_static(run_dir, params, &options.tune)?;
    scored.push(score(
        "tuned static",
        GREEN,
        &mut StaticGains(tuned_gains),
        params,
    ));
    let latest = RunDir::new(run_dir).latest_checkpoint();
    let mut policy_params = None;
    if latest.exists() {
        let c = Checkpoint::load(&latest)?;
        policy_params = Some(c.params.clone());
        let mut ctrl = PolicyController::new(c.params)
            .expect("a verified checkpoint holds a full parameter vector");
        scored.push(score("policy", RED, &mut ctrl, params));
    } else {
        made.skipped.push(Skipped {
            what: "The policy's table rows and its flights in Fig. 5/6".into(),
            why: "checkpoints/latest.ckpt not found (the run has no final checkpoint)".into(),
        });
    }
    Ok(Evaluated {
        scored,
        tuned_gains,
        tuned_from,
        policy_params,
    })
}

/// Fig. 5: the evaluation trajectories, reference and every controller's path.
fn fig5_trajectories(scored: &[Scored], out: &Path) -> Result<PathBuf, ReportError> {
    let n_traj = scored[0].report.trajectories.len();
    let f5 = out.join("fig5_trajectories.png");
    let panels: Vec<PathPanel> = (0..n_traj)
        .map(|i| PathPanel {
            caption: scored[0].report.trajectories[i].name.clone(),
            flights: scored.iter().filter_map(|s| flown(s, i)).collect(),
        })
        .collect();
    plot_paths_compare(
        &panels,
        "Evaluation trajectories: reference and flown paths",
        &f5,
    )?;
    Ok(f5)
}

/// Fig. 6: the six gains over time, one file per trajectory.
fn fig6_gains(scored: &[Scored], out: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let mut files = Vec::new();
    for (i, t) in scored[0].report.trajectories.iter().enumerate() {
        let name = &t.name;
        let f6 = out.join(format!("fig6_gains_{name}.png"));
        let flights: Vec<Flown> = scored.iter().filter_map(|s| flown(s, i)).collect();
        plot_gains_compare(
            &flights,
            &format!("The six gains over time on {name}: policy against static gains"),
            &f6,
        )?;
        files.push(f6);
    }
    Ok(files)
}

/// The table's rows: the scored controllers, the policy's row taken from eval.json (the
/// evaluation job's record) when it scores the policy; notes say which.
fn table_rows<'a>(
    run_dir: &Path,
    scored: &'a [Scored],
    notes: &mut Vec<String>,
) -> Vec<(&'a str, EvalReport)> {
    let eval_path = RunDir::new(run_dir).eval_json();
    let recorded = match std::fs::read_to_string(&eval_path) {
        Ok(text) => match serde_json::from_str::<EvalReport>(&text) {
            Ok(r) if r.controller == "policy" => Some(r),
            Ok(r) => {
                notes.push(format!(
                    "eval.json scores controller {:?}, not the policy; not used",
                    r.controller
                ));
                None
            }
            Err(e) => {
                notes.push(format!("eval.json is unreadable ({e}); not used"));
                None
            }
        },
        Err(_) => {
            notes.push("no eval.json in the run directory".into());
            None
        }
    };
    let mut rows: Vec<(&str, EvalReport)> =
        scored.iter().map(|s| (s.label, s.report.clone())).collect();
    if let (Some(mut r), Some(row)) = (recorded, rows.iter_mut().find(|(l, _)| *l == "policy")) {
        if r.safety.is_none() {
            r.safety = row.1.safety;
        }
        row.1 = r;
    } else if rows.iter().any(|(l, _)| *l == "policy") {
        notes.push("the policy's row is computed from checkpoints/latest.ckpt".into());
    }
    rows
}

/// The head of `report.md` and its evaluation section: the table and the tuned gains.
fn evaluation_section(
    params: &QuadParams,
    rows: &[(&str, EvalReport)],
    evaluated: &Evaluated,
) -> String {
    let mut md = String::from("# Run report\n\n## Evaluation (paper Table 3)\n\n");
    md += &format!(
        "ISE (m²·s) and ITSE (m²·s²) on the three evaluation trajectories (SPEC 1.5), flown on \
         the run's plant ({}), the change against the baseline in brackets; the safety envelope \
         (SPEC 5.1) counts the setpoint steps, of 80, on which a controller diverges \
         (d > 10 m).\n\n",
        params.plant_name()
    );
    let refs: Vec<(&str, &EvalReport)> = rows.iter().map(|(l, r)| (*l, r)).collect();
    md += &table(&refs);
    md += &format!(
        "\nTuned static gains ({}; `quadgain-eval --tune-static`, the best static \
         gains on the training step that diverge on none of the 80 steps): {}.\n",
        evaluated.tuned_from,
        GAIN_NAMES
            .iter()
            .zip(evaluated.tuned_gains.to_array())
            .map(|(n, g)| format!("{n} {g:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    md
}

/// The figures section of `report.md`: every image written so far.
fn figures_section(files: &[PathBuf]) -> String {
    let mut md = String::from("\n## Figures\n\n");
    for f in files {
        if let Some(name) = f.file_name() {
            md += &format!("![{0}]({0})\n\n", name.to_string_lossy());
        }
    }
    md
}

/// The section of `report.md` that lists what was skipped (none when nothing was).
fn skipped_section(skipped: &[Skipped]) -> String {
    if skipped.is_empty() {
        return String::new();
    }
    let mut md = String::from("## Skipped\n\n");
    for s in skipped {
        md += &format!("- {s}.\n");
    }
    md + "\n"
}

/// The notes at the end of `report.md`.
fn notes_section(notes: &[String]) -> String {
    notes.iter().map(|n| format!("Note: {n}.\n\n")).collect()
}

/// Write `md` as `out/report.md`; returns its path.
fn write_index(out: &Path, md: &str) -> Result<PathBuf, ReportError> {
    let index = out.join(quadgain_protocol::run_dir::REPORT_MD);
    std::fs::write(&index, md).map_err(|source| ReportError::Write {
        path: index.clone(),
        source,
    })?;
    Ok(index)
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadgain_protocol::checkpoint::{AdamState, CheckpointHeader, RngState};
    use quadgain_protocol::layout::N_PARAMS;

    fn run_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("qg-report-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("checkpoints")).unwrap();
        d
    }

    fn is_png(p: &Path) -> bool {
        std::fs::read(p).is_ok_and(|b| b.len() > 5000 && b.starts_with(b"\x89PNG\r\n\x1a\n"))
    }

    fn zero_checkpoint(update: u64) -> Checkpoint {
        Checkpoint {
            header: CheckpointHeader {
                run_config: "{}".into(),
                policy_version: update,
                env_steps: 0,
                update_index: update,
            },
            params: vec![0.0; N_PARAMS],
            adam: AdamState::zeros(N_PARAMS),
            rng: RngState {
                seed: [0; 32],
                stream: 0,
                word_pos: 0,
            },
            resume: Default::default(),
        }
    }

    fn write_metrics(d: &Path) {
        let mut lines = String::new();
        for u in 1..=4u64 {
            let w = u % 2 == 0;
            lines += &serde_json::json!({
                "update": u, "env_steps": u * 6144, "entropy_loss": -8.5 + 0.1 * u as f64,
                "explained_variance": 0.2 * u as f64, "value_loss": 1.0 / u as f64,
                "mean_episode_reward": u as f64,
                "window_successes": if w { Some(50 + u) } else { None },
                "window_deviations": if w { Some(0) } else { None },
                "window_timeouts": if w { Some(1) } else { None },
            })
            .to_string();
            lines.push('\n');
        }
        std::fs::write(d.join("metrics.jsonl"), lines).unwrap();
    }

    /// A search small enough for a unit test (the corners, 2 random points, 1 generation).
    fn small() -> ReportOptions {
        ReportOptions {
            tune: TuneSettings {
                random: 2,
                generations: 1,
                offspring: 4,
                ..TuneSettings::default()
            },
            ..ReportOptions::default()
        }
    }

    #[test]
    fn a_run_directory_gives_every_figure_and_the_table() {
        let d = run_dir("full");
        write_metrics(&d);
        // All-zero weights: the policy's mean action is 0, exactly the baseline gains.
        zero_checkpoint(12)
            .save(&d.join("checkpoints/update-0012.ckpt"))
            .unwrap();
        zero_checkpoint(40)
            .save(&d.join("checkpoints/latest.ckpt"))
            .unwrap();
        let files = write_report(&d, &small()).unwrap().files;
        for name in [
            "fig2_outcomes.png",
            "fig3_training.png",
            "fig4a_reward.png",
            "fig4bc_step_task.png",
            "fig5_trajectories.png",
            "fig6_gains_waypoints.png",
            "fig6_gains_circle.png",
            "fig6_gains_figure_eight.png",
        ] {
            let p = d.join("report").join(name);
            assert!(files.contains(&p) && is_png(&p), "{name}");
        }
        let md = std::fs::read_to_string(d.join("report/report.md")).unwrap();
        assert!(
            md.contains(
                "- Fig. 4c skipped: checkpoints/update-0028.ckpt not found (the run has 4 \
                 updates and one numbered checkpoint, of update 12); choose another with --late."
            ),
            "{md}"
        );
        assert!(md.contains("no eval.json"), "{md}");
        assert!(
            md.contains("![fig5_trajectories.png](fig5_trajectories.png)"),
            "{md}"
        );
        // The three rows; baseline ISE of waypoints is 0.2512 (golden), and the zero policy
        // flies exactly the baseline.
        assert!(
            md.contains("| baseline | 0.2512 | 0.3578 | 0.4280 |"),
            "{md}"
        );
        assert!(md.contains("| tuned static | "), "{md}");
        assert!(
            md.contains("| policy | 0.2512 (+0.0 %) | 0.3578 (+0.0 %) |"),
            "{md}"
        );
        assert!(md.contains("| policy vs tuned static |"), "{md}");
        assert_eq!(md.matches("| 0 of 80 steps |").count(), 3, "{md}");
        // The run had no static.json: the report searched and saved one.
        assert!(md.contains("the run had no static.json"), "{md}");
        let saved = crate::static_file::load_static(&d.join("static.json")).unwrap();
        assert!(md.contains(&format!("kpx {:.4}", saved.kpx)), "{md}");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn a_real_mix_run_gets_the_suite_table_and_the_gains_figure() {
        let d = run_dir("suite");
        write_metrics(&d);
        zero_checkpoint(40)
            .save(&d.join("checkpoints/latest.ckpt"))
            .unwrap();
        std::fs::write(
            d.join("static.json"),
            serde_json::json!({"gains": Gains::baseline()}).to_string(),
        )
        .unwrap();
        let opts = ReportOptions {
            suite: SuiteSpec {
                noise_seeds: 2,
                heldout_steps: 4,
            },
            ..small()
        };
        // An ideal run with the paper's task: no suite section.
        std::fs::write(d.join("config.toml"), "[env]\nplant = \"ideal\"\n").unwrap();
        write_report(&d, &opts).unwrap();
        let md = std::fs::read_to_string(d.join("report/report.md")).unwrap();
        assert!(!md.contains("## Suite"), "{md}");
        // A real run with mix: the suite with the built-in tuned files and the figure.
        std::fs::write(
            d.join("config.toml"),
            "[ppo]\nn_steps = 2048\n\n[env]\nplant = \"real\"\ntask = \"mix\"\n",
        )
        .unwrap();
        let files = write_report(&d, &opts).unwrap().files;
        let fig = d.join("report/fig_gains_vs_error.png");
        assert!(files.contains(&fig) && is_png(&fig));
        let md = std::fs::read_to_string(d.join("report/report.md")).unwrap();
        assert!(md.contains("## Suite on the run's plant (real)"), "{md}");
        assert!(
            md.contains("evaluation/data/real/static.json and schedule.json, built in"),
            "{md}"
        );
        assert!(md.contains("![fig_gains_vs_error.png](fig_gains_vs_error.png)"));
        // The zero policy flies the baseline's gains: its row's numbers are the baseline's.
        let row = |label: &str| {
            md.lines()
                .find(|l| l.starts_with(&format!("| {label} |")))
                .unwrap_or_else(|| panic!("no row {label}: {md}"))
                .to_owned()
        };
        let cells = |l: String| -> Vec<String> {
            l.split('|').skip(2).map(|c| c.trim().to_owned()).collect()
        };
        let (b, p) = (cells(row("baseline")), cells(row("policy")));
        assert_eq!(b[0].split(' ').next(), p[0].split(' ').next(), "{md}");
        assert_eq!(b[6..], p[6..], "held-out and safety columns: {md}");
        assert!(row("tuned_schedule").contains("of 80"), "{md}");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn the_table_is_flown_on_the_runs_plant() {
        // A run on `real` (config.toml's [env]): baseline, tuned static (static.json: the
        // baseline gains) and the policy (zero weights: the baseline gains too) are all flown
        // on `real`, so all three rows are the baseline's ISE on `real`, 0.2566 on waypoints,
        // not the ideal plant's 0.2512.
        let d = run_dir("plant");
        write_metrics(&d);
        zero_checkpoint(40)
            .save(&d.join("checkpoints/latest.ckpt"))
            .unwrap();
        std::fs::write(d.join("config.toml"), "[env]\nplant = \"real\"\n").unwrap();
        std::fs::write(
            d.join("static.json"),
            serde_json::json!({"gains": Gains::baseline()}).to_string(),
        )
        .unwrap();
        write_report(&d, &small()).unwrap();
        let md = std::fs::read_to_string(d.join("report/report.md")).unwrap();
        let real = evaluate(&mut StaticGains::baseline(), &QuadParams::REAL, false);
        let wp = format!("{:.4}", real.trajectories[0].ise);
        assert_eq!(wp, "0.2566");
        for row in ["baseline", "tuned static", "policy"] {
            let want = if row == "baseline" {
                format!("| {row} | {wp} |")
            } else {
                format!("| {row} | {wp} (+0.0 %) |")
            };
            assert!(md.contains(&want), "{want}\n{md}");
        }
        assert!(md.contains("flown on the run's plant (real)"), "{md}");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn the_table_uses_static_json_and_eval_json_of_the_run() {
        let d = run_dir("given");
        write_metrics(&d);
        zero_checkpoint(40)
            .save(&d.join("checkpoints/latest.ckpt"))
            .unwrap();
        // static.json holding the baseline gains; eval.json with made-up policy numbers.
        let g = Gains::baseline();
        std::fs::write(
            d.join("static.json"),
            serde_json::json!({"gains": g}).to_string(),
        )
        .unwrap();
        let traj = |name: &str| {
            serde_json::json!({"name": name, "steps": 1900, "ise": 0.1, "itse": 1.0,
                "baseline_ise": 0.2, "baseline_itse": 4.0, "ise_change_pct": -50.0,
                "itse_change_pct": -75.0})
        };
        std::fs::write(
            d.join("eval.json"),
            serde_json::json!({"controller": "policy",
                "trajectories": [traj("waypoints"), traj("circle"), traj("figure_eight")],
                "safety": {"diverged": 7, "steps": 80}})
            .to_string(),
        )
        .unwrap();
        write_report(&d, &small()).unwrap();
        let md = std::fs::read_to_string(d.join("report/report.md")).unwrap();
        assert!(md.contains("| tuned static | 0.2512 (+0.0 %) |"), "{md}");
        assert!(md.contains("| policy | 0.1000 (−50.0 %) |"), "{md}");
        assert!(md.contains("1.0000 (−75.0 %) | 7 of 80 steps |"), "{md}");
        assert!(md.contains("from static.json"), "{md}");
        // policy 0.1 against tuned static 0.251238: −60.2 %.
        assert!(md.contains("| policy vs tuned static | −60.2 % |"), "{md}");

        // A static.json with a gain out of range is a named error.
        std::fs::write(
            d.join("static.json"),
            serde_json::json!({"gains": {"kpx": 5.0, "kpvx": -0.3, "kpth": 7.5, "kpw": 13.0,
                "kpy": 1.75, "kpvy": 10.0}})
            .to_string(),
        )
        .unwrap();
        let err = write_report(&d, &small()).unwrap_err().to_string();
        assert!(
            err.contains("static.json") && err.contains("kpx") && err.contains("[0.5, 2]"),
            "{err}"
        );
        std::fs::remove_dir_all(&d).ok();
    }

    /// A run of 4 updates with checkpoints of updates 2 and 4, latest.ckpt and static.json.
    fn short_run(tag: &str) -> PathBuf {
        let d = run_dir(tag);
        write_metrics(&d);
        for (u, name) in [
            (2, "update-0002.ckpt"),
            (4, "update-0004.ckpt"),
            (4, "latest.ckpt"),
        ] {
            zero_checkpoint(u)
                .save(&d.join("checkpoints").join(name))
                .unwrap();
        }
        std::fs::write(
            d.join("static.json"),
            serde_json::json!({"gains": Gains::baseline()}).to_string(),
        )
        .unwrap();
        d
    }

    #[test]
    fn a_short_run_says_which_figures_it_skipped_and_why() {
        let d = short_run("short");
        // The paper's updates 12 and 28 are past the run's end: Fig. 4b/4c are skipped.
        let written = write_report(&d, &small()).unwrap();
        let note = "Fig. 4b/4c skipped: checkpoints/update-0012.ckpt and \
                    checkpoints/update-0028.ckpt not found (the run has 4 updates and numbered \
                    checkpoints of updates 2, 4); choose others with --early/--late";
        let skipped: Vec<String> = written.skipped.iter().map(|s| s.to_string()).collect();
        assert_eq!(skipped, [note]);
        let fig = d.join("report/fig4bc_step_task.png");
        assert!(!written.files.contains(&fig) && !fig.exists());
        let md = std::fs::read_to_string(d.join("report/report.md")).unwrap();
        assert!(md.contains(&format!("\n## Skipped\n\n- {note}.\n")), "{md}");
        assert!(!md.contains("fig4bc_step_task.png"), "{md}");

        // Without latest.ckpt the policy is skipped too, and says so.
        std::fs::remove_file(d.join("checkpoints/latest.ckpt")).unwrap();
        let written = write_report(&d, &small()).unwrap();
        let policy = "The policy's table rows and its flights in Fig. 5/6 skipped: \
                      checkpoints/latest.ckpt not found (the run has no final checkpoint)";
        let skipped: Vec<String> = written.skipped.iter().map(|s| s.to_string()).collect();
        assert_eq!(skipped, [note, policy]);
        let md = std::fs::read_to_string(d.join("report/report.md")).unwrap();
        assert!(md.contains(&format!("- {policy}.\n")), "{md}");
        assert!(!md.contains("| policy |"), "{md}");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn early_and_late_pointing_at_existing_checkpoints_draw_the_step_task() {
        let d = short_run("early-late");
        let options = ReportOptions {
            early: 2,
            late: 4,
            ..small()
        };
        let written = write_report(&d, &options).unwrap();
        assert_eq!(written.skipped, []);
        let fig = d.join("report/fig4bc_step_task.png");
        assert!(written.files.contains(&fig) && is_png(&fig));
        let md = std::fs::read_to_string(d.join("report/report.md")).unwrap();
        assert!(
            md.contains("![fig4bc_step_task.png](fig4bc_step_task.png)"),
            "{md}"
        );
        assert!(!md.contains("## Skipped"), "{md}");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn the_step_task_skip_names_the_missing_figure_and_the_flag() {
        let s = step_task_skip(&[("4b", 12)], 1, &[]);
        assert_eq!(
            s.to_string(),
            "Fig. 4b skipped: checkpoints/update-0012.ckpt not found (the run has 1 update \
             and no numbered checkpoint); choose another with --early"
        );
        let many: Vec<u64> = (1..=20).map(|u| 5 * u).collect();
        let s = step_task_skip(&[("4b", 7), ("4c", 7)], 100, &many);
        assert_eq!(
            s.why,
            "checkpoints/update-0007.ckpt not found (the run has 100 updates and numbered \
             checkpoints of updates 5, 10, 15, …, 90, 95, 100 (20 in all)); choose others with \
             --early/--late"
        );
    }

    #[test]
    fn a_run_without_metrics_is_a_named_error() {
        let d = run_dir("empty");
        let err = write_report(&d, &ReportOptions::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("metrics.jsonl"), "{err}");
        std::fs::write(d.join("metrics.jsonl"), "{\"update\": 1}\nnot json\n").unwrap();
        let err = write_report(&d, &ReportOptions::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("line 2"), "{err}");
        std::fs::remove_dir_all(&d).ok();
    }
}
