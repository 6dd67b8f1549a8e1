//! The flags of `quadgain-eval` (clap), and their checks into the job's validated
//! [`EvalConfig`].

use anyhow::{Context, Result};
use clap::{ArgGroup, Args, Parser};
use quadgain_evaluation::eval::ControllerChoice;
use quadgain_evaluation::job::{EvalConfig, Job, JsonTarget, SuiteJob};
use quadgain_evaluation::schedule::load_schedule;
use quadgain_evaluation::static_file::load_static;
use quadgain_evaluation::suite::SuiteSpec;
use quadgain_evaluation::tune::{MixObjective, Objective, TuneSettings, schedule_settings};
use quadgain_mdp::{EnvConfig, GainRanges, Gains, PlantPreset, QuadParams};
use quadgain_protocol::checkpoint::Checkpoint;
use std::path::PathBuf;

use crate::follow_cli::FollowArgs;

/// Evaluate a controller of the planar quadrotor against the baseline gains.
#[derive(Debug, Parser)]
#[command(name = "quadgain-eval", version, after_help = quadgain_cli::exit::EXIT_CODES)]
#[command(group(ArgGroup::new("controller").required(true).multiple(true)
    .args(["baseline", "gains", "checkpoint", "static_file", "schedule_file", "tune_static",
           "tune_schedule", "suite", "follow"])))]
pub struct Cli {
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
    pub follow: FollowArgs,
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

/// The job of the command line `cli` (any but `--follow`), validated: the files it names
/// are read and checked, the plant resolved, the settings in range. A misused flag is an
/// error naming it.
pub fn eval_config(cli: Cli) -> Result<EvalConfig> {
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
    // Checkpoint::load verifies the file, its shapes against this build's layout included.
    let load_policy = |path: &PathBuf| -> Result<Vec<f32>> { Ok(Checkpoint::load(path)?.params) };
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
    let mut job = if cli.suite {
        Job::Suite(SuiteJob {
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
        })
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
            from: None,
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
    // Read last: the job read it after everything above, and the errors keep that order.
    if let (Job::TuneSchedule { from, .. }, Some(path)) = (&mut job, &t.from) {
        *from = Some(load_static(path).context("invalid --from")?);
    }
    let json = cli.json.map(|p| {
        if p.as_os_str() == "-" {
            JsonTarget::Stdout
        } else {
            JsonTarget::File(p)
        }
    });
    let config = EvalConfig {
        job,
        params,
        json,
        plots_dir: cli.plots,
    };
    config.validate()?;
    Ok(config)
}

/// The job flags given must be exactly one of them, or `--suite` with any of its inputs
/// `--static`, `--schedule`, `--checkpoint`; else a usage error (exit 2), as clap's.
pub fn check_jobs(cli: &Cli) -> Result<(), clap::Error> {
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
