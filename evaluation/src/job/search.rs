//! The searches of the evaluation job (tuned static gains, tuned schedule), each with its summary line.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use super::{JobError, say, write_json};
use crate::schedule::GainSchedule;
use crate::tune::{MixScore, Objective, TuneSettings, tune_schedule, tune_static};
use quadgain_mdp::gains::Gains;
use quadgain_mdp::params::QuadParams;

/// What `objective` minimises, for the summary lines.
fn objective_text(objective: &Objective) -> String {
    match objective {
        Objective::TrainingStep => "the training step".into(),
        Objective::Mix(m) => format!(
            "{} mix episodes (seed {}; safety with {} noise seeds; disqualified beyond {} m)",
            m.episodes, m.seed, m.safety_seeds, m.divergence_m
        ),
    }
}

/// The six gains, 4 decimals, comma-separated.
fn fmt_gains(g: &Gains) -> String {
    g.to_array().map(|g| format!("{g:.4}")).join(", ")
}

/// The mix objective's part of a summary line (empty for the training step).
fn mix_text(mix: Option<&MixScore>) -> String {
    mix.map_or(String::new(), |m| {
        format!(
            "mix objective ISE/ISE_baseline {:.4} ({:+.1} %), ",
            m.ise_ratio, m.ise_change_pct
        )
    })
}

/// Run the static search and return its gains (saved to `file` if given); its summary goes
/// to `err`.
pub(super) fn tune_static_gains(
    params: &QuadParams,
    settings: &TuneSettings,
    objective: &Objective,
    threads: Option<usize>,
    file: Option<&Path>,
    err: &mut dyn Write,
) -> Result<Gains, JobError> {
    let t0 = Instant::now();
    let pool_threads = threads.unwrap_or_else(rayon::current_num_threads);
    let result = tune_static(params, settings, objective, threads)?;
    let s = &result.search;
    let mix = mix_text(result.mix.as_ref());
    say(
        err,
        &format!(
            "tuned static gains [{}] on {}: {mix}training-step ISE {:.6} (baseline {:.6}, \
             {:+.1} %), diverges on {} of {} setpoint steps; {} candidates, {} flown on the \
             envelope, {} disqualified; {:.1} s on {pool_threads} thread(s)",
            fmt_gains(&result.gains),
            objective_text(objective),
            result.training_task.ise,
            result.training_task.baseline_ise,
            result.training_task.ise_change_pct,
            result.safety.diverged,
            result.safety.steps,
            s.candidates,
            s.safety_checked,
            s.disqualified,
            t0.elapsed().as_secs_f64()
        ),
    )?;
    if let Some(file) = file {
        write_json(&result, file, err)?;
    }
    Ok(result.gains)
}

/// Run the schedule search from `start` and return the schedule (saved to `file` if given);
/// its summary goes to `err`.
pub(super) fn tune_schedule_from(
    params: &QuadParams,
    settings: &TuneSettings,
    objective: &Objective,
    threads: Option<usize>,
    start: &Gains,
    file: Option<&Path>,
    err: &mut dyn Write,
) -> Result<GainSchedule, JobError> {
    let t0 = Instant::now();
    let pool_threads = threads.unwrap_or_else(rayon::current_num_threads);
    let r = tune_schedule(params, settings, objective, start, threads)?;
    let s = &r.search;
    let mix = mix_text(r.mix.as_ref());
    say(
        err,
        &format!(
            "tuned schedule near [{}] far [{}] scales x {:.3} m, y {:.3} m on {}: {mix}\
             diverges on {} of {} setpoint steps; {} candidates, {} flown on the envelope, \
             {} disqualified; {:.1} s on {pool_threads} thread(s)",
            fmt_gains(&r.schedule.near),
            fmt_gains(&r.schedule.far),
            r.schedule.scale_x_m,
            r.schedule.scale_y_m,
            objective_text(objective),
            r.safety.diverged,
            r.safety.steps,
            s.candidates,
            s.safety_checked,
            s.disqualified,
            t0.elapsed().as_secs_f64()
        ),
    )?;
    if let Some(file) = file {
        write_json(&r, file, err)?;
    }
    Ok(r.schedule)
}
