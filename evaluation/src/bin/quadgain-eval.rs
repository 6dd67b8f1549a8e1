//! `quadgain-eval`: score a gain controller on the three evaluation trajectories (SPEC 1.5)
//! and the safety envelope (SPEC 5.1) against the baseline; table, JSON and plots; the
//! searches of tuned static gains (`--tune-static`) and of the gain schedule (`--tune-schedule`);
//! and the evaluation suite (`--suite`: trajectories × noise seeds, held-out steps, safety).

use anyhow::{Context, Result};
use clap::{ArgGroup, Args, Parser};
use quadgain_evaluation::eval::{ControllerChoice, EvalReport, safety, safety_task_count};
use quadgain_evaluation::schedule::{GainSchedule, load_schedule};
use quadgain_evaluation::static_file::load_static;
use quadgain_evaluation::suite::{SuiteReport, SuiteSpec, record_gains, run_suite};
use quadgain_evaluation::tune::{
    MixObjective, Objective, TuneSettings, schedule_settings, tune_schedule, tune_static,
};
use quadgain_evaluation::{evaluate, plots};
use quadgain_mdp::{EnvConfig, GainRanges, Gains, PlantPreset, QuadParams};
use quadgain_protocol::checkpoint::Checkpoint;
use quadgain_protocol::layout::N_PARAMS;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Evaluate a controller of the planar quadrotor against the baseline gains.
#[derive(Debug, Parser)]
#[command(name = "quadgain-eval", version)]
#[command(group(ArgGroup::new("controller").required(true).multiple(true)
    .args(["baseline", "gains", "checkpoint", "static_file", "schedule_file", "tune_static",
           "tune_schedule", "suite", "follow"])))]
struct Cli {
    /// Evaluate the baseline static gains [1.25, -0.3, 7.5, 13, 1.75, 10].
    #[arg(long)]
    baseline: bool,
    /// Evaluate static gains KPX,KPVX,KPTH,KPW,KPY,KPVY (each inside its SPEC range).
    #[arg(
        long,
        value_name = "KPX,KPVX,KPTH,KPW,KPY,KPVY",
        allow_hyphen_values = true
    )]
    gains: Option<String>,
    /// Evaluate the policy saved in checkpoint FILE (its mean action, clipped).
    #[arg(long, value_name = "FILE")]
    checkpoint: Option<PathBuf>,
    /// Evaluate the tuned static gains saved in FILE by --tune-static.
    #[arg(long = "static", value_name = "FILE")]
    static_file: Option<PathBuf>,
    /// Evaluate the gain schedule saved in FILE by --tune-schedule.
    #[arg(long = "schedule", value_name = "FILE")]
    schedule_file: Option<PathBuf>,
    /// Search the best static gains on the training task that are safe on the safety
    /// envelope, save them (--out) and evaluate them.
    #[arg(long)]
    tune_static: bool,
    /// Search the best safe error-magnitude gain schedule (SPEC 5.4), starting from the static
    /// gains of --from (or, without it, of a --tune-static search run first), save it (--out)
    /// and evaluate it.
    #[arg(long)]
    tune_schedule: bool,
    /// The evaluation suite: baseline, tuned static (--static FILE, else searched), tuned
    /// schedule (--schedule FILE, else searched) and the policy of --checkpoint FILE if given,
    /// on the trajectories × noise seeds, held-out steps and the safety envelope.
    #[arg(long)]
    suite: bool,
    #[command(flatten)]
    suite_args: SuiteArgs,
    #[command(flatten)]
    tune: TuneArgs,
    /// Write the scores as JSON to FILE, or to standard output with `-`.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Write NAME_path.png and NAME_gains.png for each trajectory NAME into DIR.
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
    /// Plant preset: ideal (SPEC 1.1) or real (SPEC 5.2). Default: ideal.
    #[arg(long, value_name = "ideal|real", conflicts_with = "env_config")]
    plant: Option<String>,
    /// Take the plant from the [env] table of this TOML file (e.g. a run's config.toml).
    #[arg(long, value_name = "FILE")]
    env_config: Option<PathBuf>,
    /// `--follow RUN_ID [--run-dir DIR]`: the live evaluator (`quadgain_evaluation::follow`).
    #[command(flatten)]
    follow: quadgain_evaluation::follow::FollowArgs,
}

/// Options of `--tune-static` (defaults: `TuneSettings::default()`).
#[derive(Debug, Args)]
#[command(next_help_heading = "Tuning (with --tune-static)")]
struct TuneArgs {
    /// Save the tuned gains to FILE [default: static.json].
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Random points of the gain box added to the 64 corners [default: 256].
    #[arg(long, value_name = "N",
          value_parser = clap::value_parser!(u32).range(0..=100_000))]
    random: Option<u32>,
    /// Generations of the (1+λ) evolution strategy, λ = 16 [default: 40].
    #[arg(long, value_name = "G",
          value_parser = clap::value_parser!(u32).range(0..=10_000))]
    generations: Option<u32>,
    /// Seed of the random points and mutations [default: 0].
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
    /// Threads of the search or the suite [default: every core]; the result does not depend
    /// on it.
    #[arg(long, value_name = "N",
          value_parser = clap::value_parser!(u16).range(1..=256))]
    threads: Option<u16>,
    /// What the search minimises: `step` (the paper's training step) or `mix` (mean
    /// ISE/ISE_baseline over a fixed seeded set of mix episodes) [default: step].
    #[arg(long, value_name = "step|mix")]
    objective: Option<ObjectiveArg>,
    /// Episodes of the mix objective [default: 64].
    #[arg(long, value_name = "N",
          value_parser = clap::value_parser!(u32).range(1..=10_000))]
    episodes: Option<u32>,
    /// The mix objective's disqualifying distance, m: a candidate whose d exceeds it on a
    /// training episode or a safety flight is out, 1..=10 [default: 5, half SPEC 5.1's 10 m].
    #[arg(long, value_name = "M")]
    margin: Option<f64>,
    /// With --tune-schedule: the static.json whose gains the schedule search starts from.
    #[arg(long, value_name = "FILE")]
    from: Option<PathBuf>,
}

/// `--objective`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ObjectiveArg {
    Step,
    Mix,
}

/// Options of `--suite` (defaults: `SuiteSpec::default()`).
#[derive(Debug, Args)]
#[command(next_help_heading = "Suite (with --suite)")]
struct SuiteArgs {
    /// K: noise seeds 0..K of every trajectory and safety step [default: 5].
    #[arg(long, value_name = "K",
          value_parser = clap::value_parser!(u32).range(1..=1000))]
    noise_seeds: Option<u32>,
    /// H: held-out random steps [default: 32].
    #[arg(long, value_name = "H",
          value_parser = clap::value_parser!(u32).range(1..=1000))]
    heldout: Option<u32>,
}

/// Where the JSON goes.
#[derive(Debug, Clone, PartialEq)]
enum JsonTarget {
    Stdout,
    File(PathBuf),
}

/// What to evaluate: a controller known now, or the result of a search.
#[derive(Debug, Clone, PartialEq)]
enum Job {
    Evaluate(ControllerChoice),
    Tune {
        settings: TuneSettings,
        objective: Objective,
        threads: Option<usize>,
        out: PathBuf,
    },
    TuneSchedule {
        settings: TuneSettings,
        objective: Objective,
        threads: Option<usize>,
        from: Option<PathBuf>,
        out: PathBuf,
    },
    Suite {
        spec: SuiteSpec,
        threads: Option<usize>,
        tuned_static: Option<Gains>,
        schedule: Option<GainSchedule>,
        policy: Option<Vec<f32>>,
    },
}

/// The command line, validated.
#[derive(Debug, Clone, PartialEq)]
struct EvalConfig {
    job: Job,
    /// The plant flown (`--plant` / `--env-config`; default ideal).
    params: QuadParams,
    json: Option<JsonTarget>,
    plots_dir: Option<PathBuf>,
}

impl EvalConfig {
    fn from_cli(cli: Cli) -> Result<EvalConfig> {
        // (clap's `requires` cannot see a flag that defaults to false, so checked here.)
        let t = &cli.tune;
        let tuning = cli.tune_static || cli.tune_schedule;
        let (of_tuning, of_suite) = (
            "--tune-static / --tune-schedule, which is not given",
            "--suite, which is not given",
        );
        for (given, flag, ok, of) in [
            (t.out.is_some(), "--out", tuning, of_tuning),
            (t.random.is_some(), "--random", tuning, of_tuning),
            (t.generations.is_some(), "--generations", tuning, of_tuning),
            (t.seed.is_some(), "--seed", tuning, of_tuning),
            (t.objective.is_some(), "--objective", tuning, of_tuning),
            (t.episodes.is_some(), "--episodes", tuning, of_tuning),
            (t.margin.is_some(), "--margin", tuning, of_tuning),
            (
                t.from.is_some(),
                "--from",
                cli.tune_schedule,
                "--tune-schedule, which is not given",
            ),
            (
                t.threads.is_some(),
                "--threads",
                tuning || cli.suite,
                "--tune-static / --tune-schedule / --suite, none of which is given",
            ),
            (
                cli.suite_args.noise_seeds.is_some(),
                "--noise-seeds",
                cli.suite,
                of_suite,
            ),
            (
                cli.suite_args.heldout.is_some(),
                "--heldout",
                cli.suite,
                of_suite,
            ),
        ] {
            if given && !ok {
                anyhow::bail!("{flag} is an option of {of}");
            }
        }
        let load_policy = |path: &PathBuf| -> Result<Vec<f32>> {
            let ckpt = Checkpoint::load(path)?;
            if ckpt.params.len() != N_PARAMS {
                anyhow::bail!(
                    "{}: holds {} parameters, this build's layout has {N_PARAMS}",
                    path.display(),
                    ckpt.params.len()
                );
            }
            Ok(ckpt.params)
        };
        let objective = match t.objective.unwrap_or(ObjectiveArg::Step) {
            ObjectiveArg::Step => {
                if t.episodes.is_some() || t.margin.is_some() {
                    anyhow::bail!("--episodes and --margin are options of --objective mix");
                }
                Objective::TrainingStep
            }
            ObjectiveArg::Mix => Objective::Mix(MixObjective {
                episodes: t
                    .episodes
                    .map_or(MixObjective::default().episodes, |n| n as usize),
                divergence_m: t.margin.unwrap_or(MixObjective::default().divergence_m),
                ..MixObjective::default()
            }),
        };
        let settings = |d: TuneSettings| TuneSettings {
            random: t.random.map_or(d.random, |n| n as usize),
            generations: t.generations.map_or(d.generations, |n| n as usize),
            seed: t.seed.unwrap_or(d.seed),
            ..d
        };
        let threads = t.threads.map(usize::from);
        // `check_jobs` has ruled out every other combination.
        let job = if cli.suite {
            Job::Suite {
                spec: SuiteSpec {
                    noise_seeds: cli
                        .suite_args
                        .noise_seeds
                        .map_or(SuiteSpec::default().noise_seeds, |n| n as usize),
                    heldout_steps: cli
                        .suite_args
                        .heldout
                        .map_or(SuiteSpec::default().heldout_steps, |n| n as usize),
                },
                threads,
                tuned_static: cli
                    .static_file
                    .as_deref()
                    .map(load_static)
                    .transpose()
                    .context("invalid --static")?,
                schedule: cli
                    .schedule_file
                    .as_deref()
                    .map(load_schedule)
                    .transpose()
                    .context("invalid --schedule")?,
                policy: cli.checkpoint.as_ref().map(load_policy).transpose()?,
            }
        } else if cli.baseline {
            Job::Evaluate(ControllerChoice::Baseline)
        } else if let Some(text) = &cli.gains {
            Job::Evaluate(ControllerChoice::Static(
                Gains::parse_list(text, &GainRanges::SPEC).context("invalid --gains")?,
            ))
        } else if let Some(path) = &cli.checkpoint {
            Job::Evaluate(ControllerChoice::Policy(load_policy(path)?))
        } else if let Some(path) = &cli.static_file {
            Job::Evaluate(ControllerChoice::TunedStatic(
                load_static(path).context("invalid --static")?,
            ))
        } else if let Some(path) = &cli.schedule_file {
            Job::Evaluate(ControllerChoice::Schedule(
                load_schedule(path).context("invalid --schedule")?,
            ))
        } else if cli.tune_static {
            Job::Tune {
                settings: settings(TuneSettings::default()),
                objective,
                threads,
                out: t
                    .out
                    .clone()
                    .unwrap_or_else(|| PathBuf::from("static.json")),
            }
        } else {
            Job::TuneSchedule {
                settings: settings(schedule_settings()),
                objective,
                threads,
                from: t.from.clone(),
                out: t
                    .out
                    .clone()
                    .unwrap_or_else(|| PathBuf::from("schedule.json")),
            }
        };
        let env = match (&cli.plant, &cli.env_config) {
            (Some(name), _) => {
                EnvConfig::preset(name.parse::<PlantPreset>().context("invalid --plant")?)
            }
            (None, Some(path)) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading --env-config {}", path.display()))?;
                EnvConfig::from_toml_table(&text, &path.display().to_string())
                    .map_err(anyhow::Error::msg)?
            }
            (None, None) => EnvConfig::default(),
        };
        let params = QuadParams::from_env(&env).context("invalid plant")?;
        let json = cli.json.map(|p| {
            if p.as_os_str() == "-" {
                JsonTarget::Stdout
            } else {
                JsonTarget::File(p)
            }
        });
        Ok(EvalConfig {
            job,
            params,
            json,
            plots_dir: cli.plots,
        })
    }
}

fn table(report: &EvalReport) -> String {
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

fn objective_text(objective: &Objective) -> String {
    match objective {
        Objective::TrainingStep => "the training step".into(),
        Objective::Mix(m) => format!(
            "{} mix episodes (seed {}; safety with {} noise seeds; disqualified beyond {} m)",
            m.episodes, m.seed, m.safety_seeds, m.divergence_m
        ),
    }
}

fn write_json<T: serde::Serialize>(value: &T, out: &std::path::Path) -> Result<()> {
    let json = serde_json::to_string_pretty(value).context("serialising the result")?;
    std::fs::write(out, json + "\n").with_context(|| format!("writing {}", out.display()))?;
    eprintln!("wrote {}", out.display());
    Ok(())
}

fn fmt_gains(g: &Gains) -> String {
    g.to_array().map(|g| format!("{g:.4}")).join(", ")
}

/// Run the static search and return its gains (saved to `out` if given).
fn tune_static_gains(
    params: &QuadParams,
    settings: &TuneSettings,
    objective: &Objective,
    threads: Option<usize>,
    out: Option<&std::path::Path>,
) -> Result<Gains> {
    let t0 = Instant::now();
    let pool_threads = threads.unwrap_or_else(rayon::current_num_threads);
    let result = tune_static(params, settings, objective, threads)?;
    let s = &result.search;
    let mix = result.mix.as_ref().map_or(String::new(), |m| {
        format!(
            "mix objective ISE/ISE_baseline {:.4} ({:+.1} %), ",
            m.ise_ratio, m.ise_change_pct
        )
    });
    eprintln!(
        "tuned static gains [{}] on {}: {mix}training-step ISE {:.6} (baseline {:.6}, {:+.1} %), \
         diverges on {} of {} setpoint steps; {} candidates, {} flown on the envelope, \
         {} disqualified; {:.1} s on {pool_threads} thread(s)",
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
    );
    if let Some(out) = out {
        write_json(&result, out)?;
    }
    Ok(result.gains)
}

/// Run the schedule search from `start` and return the schedule (saved to `out` if given).
fn tune_schedule_from(
    params: &QuadParams,
    settings: &TuneSettings,
    objective: &Objective,
    threads: Option<usize>,
    start: &Gains,
    out: Option<&std::path::Path>,
) -> Result<GainSchedule> {
    let t0 = Instant::now();
    let pool_threads = threads.unwrap_or_else(rayon::current_num_threads);
    let r = tune_schedule(params, settings, objective, start, threads)?;
    let s = &r.search;
    let mix = r.mix.as_ref().map_or(String::new(), |m| {
        format!(
            "mix objective ISE/ISE_baseline {:.4} ({:+.1} %), ",
            m.ise_ratio, m.ise_change_pct
        )
    });
    eprintln!(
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
    );
    if let Some(out) = out {
        write_json(&r, out)?;
    }
    Ok(r.schedule)
}

/// The suite: the tuned controllers not given are searched (mix objective, defaults), then
/// every controller flies the suite; table, JSON, plots.
fn run_suite_job(config: &EvalConfig) -> Result<()> {
    let Job::Suite {
        spec,
        threads,
        tuned_static,
        schedule,
        policy,
    } = &config.job
    else {
        unreachable!("run_suite_job is called for Job::Suite only")
    };
    let params = config.params;
    let t0 = Instant::now();
    let objective = Objective::Mix(MixObjective::default());
    let tuned_static = match tuned_static {
        Some(g) => *g,
        None => {
            eprintln!("no --static: searching the tuned static gains (--objective mix)");
            tune_static_gains(
                &params,
                &TuneSettings::default(),
                &objective,
                *threads,
                None,
            )?
        }
    };
    let schedule = match schedule {
        Some(s) => *s,
        None => {
            eprintln!("no --schedule: searching the tuned schedule (--objective mix)");
            tune_schedule_from(
                &params,
                &schedule_settings(),
                &objective,
                *threads,
                &tuned_static,
                None,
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
        .context("building the suite's thread pool")?;
    let t1 = Instant::now();
    let reports: Vec<SuiteReport> = pool.install(|| {
        choices
            .iter()
            .map(|c| run_suite(spec, &params, c.label(), &|| c.build()))
            .collect::<Result<_, _>>()
    })?;
    // The timing goes to stderr: the table is deterministic (deploy/real/suite.md).
    eprintln!(
        "suite flown in {:.1} s ({:.1} s in all)",
        t1.elapsed().as_secs_f64(),
        t0.elapsed().as_secs_f64()
    );
    let text = format!(
        "suite on plant {}: {} trajectories × {} noise seeds, {} held-out steps, safety \
         envelope × {} noise seeds\n{}",
        params.plant_name(),
        reports[0].trajectories.len(),
        spec.noise_seeds,
        spec.heldout_steps,
        spec.noise_seeds,
        quadgain_evaluation::suite::table(&reports)
    );
    let doc = serde_json::json!({
        "plant": params.plant_name(),
        "suite": spec,
        "schedule": schedule,
        "tuned_static": tuned_static,
        "controllers": reports,
    });
    emit(config, &text, &doc)?;
    if let Some(dir) = &config.plots_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let samples = policy.as_ref().map(|p| {
            let c = ControllerChoice::Policy(p.clone());
            pool.install(|| record_gains(spec, &params, &|| c.build()))
        });
        let path = dir.join("fig_gains_vs_error.png");
        plots::plot_gains_vs_error(samples.as_deref(), &schedule, &tuned_static, &path)?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

/// Print the table and write the JSON where `--json` says.
fn emit(config: &EvalConfig, text: &str, doc: &impl serde::Serialize) -> Result<()> {
    let json = serde_json::to_string_pretty(doc).context("serialising the report")?;
    match &config.json {
        // JSON owns stdout; the table goes to stderr so the output stays parseable.
        Some(JsonTarget::Stdout) => {
            eprint!("{text}");
            writeln!(std::io::stdout().lock(), "{json}").context("writing JSON to stdout")?;
        }
        Some(JsonTarget::File(path)) => {
            print!("{text}");
            std::fs::write(path, json + "\n")
                .with_context(|| format!("writing JSON to {}", path.display()))?;
        }
        None => print!("{text}"),
    }
    Ok(())
}

fn run(config: &EvalConfig) -> Result<()> {
    let params = config.params;
    let choice = match &config.job {
        Job::Evaluate(c) => c.clone(),
        Job::Tune {
            settings,
            objective,
            threads,
            out,
        } => ControllerChoice::TunedStatic(tune_static_gains(
            &params,
            settings,
            objective,
            *threads,
            Some(out),
        )?),
        Job::TuneSchedule {
            settings,
            objective,
            threads,
            from,
            out,
        } => {
            let start = match from {
                Some(path) => load_static(path).context("invalid --from")?,
                None => {
                    eprintln!("no --from: searching the static gains to start from");
                    tune_static_gains(&params, &TuneSettings::default(), objective, *threads, None)?
                }
            };
            ControllerChoice::Schedule(tune_schedule_from(
                &params,
                settings,
                objective,
                *threads,
                &start,
                Some(out),
            )?)
        }
        Job::Suite { .. } => return run_suite_job(config),
    };
    let mut ctrl = choice.build();
    let mut report = evaluate(ctrl.as_mut(), &params, config.plots_dir.is_some());
    report.controller = choice.label().to_string();
    report.safety = Some(safety(ctrl.as_mut(), &params));
    debug_assert_eq!(report.safety.map(|s| s.steps), Some(safety_task_count()));

    emit(config, &table(&report), &report)?;
    if let Some(dir) = &config.plots_dir {
        let files = plots::write_plots(&report, dir)?;
        eprintln!("wrote {} plots to {}", files.len(), dir.display());
    }
    Ok(())
}

/// The job flags given must be exactly one of them, or `--suite` with any of its inputs
/// `--static`, `--schedule`, `--checkpoint`; else a usage error (exit 2), as clap's.
fn check_jobs(cli: &Cli) -> Result<(), clap::Error> {
    use clap::CommandFactory;
    let given: Vec<&str> = [
        (cli.baseline, "--baseline"),
        (cli.gains.is_some(), "--gains"),
        (cli.checkpoint.is_some(), "--checkpoint"),
        (cli.static_file.is_some(), "--static"),
        (cli.schedule_file.is_some(), "--schedule"),
        (cli.tune_static, "--tune-static"),
        (cli.tune_schedule, "--tune-schedule"),
        (cli.suite, "--suite"),
        (cli.follow.follow.is_some(), "--follow"),
    ]
    .into_iter()
    .filter_map(|(g, f)| g.then_some(f))
    .collect();
    let suite_inputs = ["--suite", "--static", "--schedule", "--checkpoint"];
    let ok = given.len() == 1 || (cli.suite && given.iter().all(|f| suite_inputs.contains(f)));
    if ok {
        return Ok(());
    }
    Err(Cli::command().error(
        clap::error::ErrorKind::ArgumentConflict,
        format!(
            "{} cannot be used together: give one of --baseline, --gains, --checkpoint, \
             --static, --schedule, --tune-static, --tune-schedule, --follow, or --suite with \
             any of its inputs --static, --schedule, --checkpoint",
            given.join(", ")
        ),
    ))
}

fn main() -> ExitCode {
    quadgain_protocol::transport::owner_only_files();
    let cli = Cli::parse();
    if let Err(e) = check_jobs(&cli) {
        e.exit();
    }
    if let Some(code) = cli.follow.run_if_asked() {
        return code;
    }
    match EvalConfig::from_cli(cli).and_then(|c| run(&c)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("quadgain-eval: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
