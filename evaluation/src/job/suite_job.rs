//! The suite job of `quadgain-eval --suite`: the tuned controllers not given are searched, then every controller flies the suite; table, JSON and the gains-against-error figure.

use std::io::Write;
use std::time::Instant;

use super::search::{tune_schedule_from, tune_static_gains};
use super::{EvalConfig, JobError, SuiteJob, emit, say};
use crate::eval::ControllerChoice;
use crate::plots;
use crate::suite::{SuiteReport, record_gains, run_suite};
use crate::tune::{MixObjective, Objective, TuneSettings, schedule_settings};

/// Run `job`, the suite of `config`, writing where `config` says; the searches (mix
/// objective, default settings) run first for the tuned controllers not given.
pub(super) fn run_suite_job(
    config: &EvalConfig,
    job: &SuiteJob,
    out: &mut dyn Write,
    err: &mut dyn Write,
) -> Result<(), JobError> {
    let SuiteJob {
        spec,
        threads,
        tuned_static,
        schedule,
        policy,
    } = job;
    let params = config.params;
    let t0 = Instant::now();
    let objective = Objective::Mix(MixObjective::default());
    let tuned_static = match tuned_static {
        Some(g) => *g,
        None => {
            say(
                err,
                "no --static: searching the tuned static gains (--objective mix)",
            )?;
            tune_static_gains(
                &params,
                &TuneSettings::default(),
                &objective,
                *threads,
                None,
                err,
            )?
        }
    };
    let schedule = match schedule {
        Some(s) => *s,
        None => {
            say(
                err,
                "no --schedule: searching the tuned schedule (--objective mix)",
            )?;
            tune_schedule_from(
                &params,
                &schedule_settings(),
                &objective,
                *threads,
                &tuned_static,
                None,
                err,
            )?
        }
    };
    let mut choices = vec![
        ControllerChoice::Baseline,
        ControllerChoice::TunedStatic(tuned_static),
        ControllerChoice::Schedule(schedule),
    ];
    if let Some(p) = policy {
        choices.push(ControllerChoice::Policy(p.clone()));
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(JobError::ThreadPool)?;
    let t1 = Instant::now();
    let reports: Vec<SuiteReport> = pool.install(|| {
        choices
            .iter()
            .map(|c| run_suite(spec, &params, c.label(), &|| c.build()))
            .collect::<Result<_, _>>()
    })?;
    // The timing goes to `err`: the table is deterministic (deploy/real/suite.md).
    say(
        err,
        &format!(
            "suite flown in {:.1} s ({:.1} s in all)",
            t1.elapsed().as_secs_f64(),
            t0.elapsed().as_secs_f64()
        ),
    )?;
    let text = format!(
        "suite on plant {}: {} trajectories × {} noise seeds, {} held-out steps, safety \
         envelope × {} noise seeds\n{}",
        params.plant_name(),
        reports[0].trajectories.len(),
        spec.noise_seeds,
        spec.heldout_steps,
        spec.noise_seeds,
        crate::suite::table(&reports)
    );
    let doc = serde_json::json!({
        "plant": params.plant_name(),
        "suite": spec,
        "schedule": schedule,
        "tuned_static": tuned_static,
        "controllers": reports,
    });
    emit(config, &text, &doc, out, err)?;
    if let Some(dir) = &config.plots_dir {
        std::fs::create_dir_all(dir).map_err(|source| JobError::CreateDir {
            path: dir.clone(),
            source,
        })?;
        let samples = policy.as_ref().map(|p| {
            let c = ControllerChoice::Policy(p.clone());
            pool.install(|| record_gains(spec, &params, &|| c.build()))
        });
        let path = dir.join("fig_gains_vs_error.png");
        plots::plot_gains_vs_error(samples.as_deref(), &schedule, &tuned_static, &path)?;
        say(err, &format!("wrote {}", path.display()))?;
    }
    Ok(())
}
