//! `quadgain-eval`: score a gain controller on the three evaluation trajectories (SPEC 1.5)
//! and the safety envelope (SPEC 5.1) against the baseline; table, JSON and plots; and the
//! search of tuned static gains (`--tune-static`).

use anyhow::{Context, Result};
use clap::{ArgGroup, Args, Parser};
use quadgain_actor::eval::{ControllerChoice, EvalReport, safety, safety_task_count};
use quadgain_actor::tune::{TuneSettings, load_static, tune};
use quadgain_actor::{EnvConfig, GainRanges, Gains, PlantPreset, QuadParams, evaluate, plots};
use quadgain_protocol::checkpoint::Checkpoint;
use quadgain_protocol::layout::N_PARAMS;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Evaluate a controller of the planar quadrotor against the baseline gains.
#[derive(Debug, Parser)]
#[command(name = "quadgain-eval", version)]
#[command(group(ArgGroup::new("controller").required(true)
    .args(["baseline", "gains", "checkpoint", "static_file", "tune_static", "follow"])))]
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
    /// Search the best static gains on the training task that are safe on the safety
    /// envelope, save them (--out) and evaluate them.
    #[arg(long)]
    tune_static: bool,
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
    /// `--follow RUN_ID [--run-dir DIR]`: the live evaluator (`quadgain_actor::follow`).
    #[command(flatten)]
    follow: quadgain_actor::follow::FollowArgs,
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
    /// Threads of the search [default: every core]; the result does not depend on it.
    #[arg(long, value_name = "N",
          value_parser = clap::value_parser!(u16).range(1..=256))]
    threads: Option<u16>,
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
        threads: Option<usize>,
        out: PathBuf,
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
        if !cli.tune_static {
            for (given, flag) in [
                (t.out.is_some(), "--out"),
                (t.random.is_some(), "--random"),
                (t.generations.is_some(), "--generations"),
                (t.seed.is_some(), "--seed"),
                (t.threads.is_some(), "--threads"),
            ] {
                if given {
                    anyhow::bail!("{flag} is an option of --tune-static, which is not given");
                }
            }
        }
        let choice = |c| -> Result<Job> { Ok(Job::Evaluate(c)) };
        let job = match (
            cli.baseline,
            cli.gains,
            cli.checkpoint,
            cli.static_file,
            cli.tune_static,
        ) {
            (true, None, None, None, false) => choice(ControllerChoice::Baseline),
            (false, Some(text), None, None, false) => choice(ControllerChoice::Static(
                Gains::parse_list(&text, &GainRanges::SPEC).context("invalid --gains")?,
            )),
            (false, None, Some(path), None, false) => {
                let ckpt = Checkpoint::load(&path)?;
                if ckpt.params.len() != N_PARAMS {
                    anyhow::bail!(
                        "{}: holds {} parameters, this build's layout has {N_PARAMS}",
                        path.display(),
                        ckpt.params.len()
                    );
                }
                choice(ControllerChoice::Policy(ckpt.params))
            }
            (false, None, None, Some(path), false) => choice(ControllerChoice::TunedStatic(
                load_static(&path).context("invalid --static")?,
            )),
            (false, None, None, None, true) => {
                let d = TuneSettings::default();
                let t = cli.tune;
                Ok(Job::Tune {
                    settings: TuneSettings {
                        random: t.random.map_or(d.random, |n| n as usize),
                        generations: t.generations.map_or(d.generations, |n| n as usize),
                        seed: t.seed.unwrap_or(d.seed),
                        ..d
                    },
                    threads: t.threads.map(usize::from),
                    out: t.out.unwrap_or_else(|| PathBuf::from("static.json")),
                })
            }
            // clap's required, exclusive group rules out the other combinations.
            _ => anyhow::bail!(
                "give exactly one of --baseline, --gains, --checkpoint, --static or --tune-static"
            ),
        }?;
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
        let params = env.resolve().context("invalid plant")?;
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

/// Run the search, save its result, and return the controller to evaluate.
fn tune_static(
    params: &QuadParams,
    settings: &TuneSettings,
    threads: Option<usize>,
    out: &std::path::Path,
) -> Result<ControllerChoice> {
    let t0 = Instant::now();
    let pool_threads = threads.unwrap_or_else(rayon::current_num_threads);
    let result = tune(params, settings, threads)?;
    let s = &result.search;
    eprintln!(
        "tuned static gains [{}]: training-step ISE {:.6} (baseline {:.6}, {:+.1} %), \
         diverges on {} of {} setpoint steps; {} candidates, {} flown on the envelope, \
         {} disqualified; {:.1} s on {pool_threads} thread(s)",
        result
            .gains
            .to_array()
            .map(|g| format!("{g:.4}"))
            .join(", "),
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
    let json = serde_json::to_string_pretty(&result).context("serialising the tuned gains")?;
    std::fs::write(out, json + "\n").with_context(|| format!("writing {}", out.display()))?;
    eprintln!("wrote {}", out.display());
    Ok(ControllerChoice::TunedStatic(result.gains))
}

fn run(config: &EvalConfig) -> Result<()> {
    let params = config.params;
    let choice = match &config.job {
        Job::Evaluate(c) => c.clone(),
        Job::Tune {
            settings,
            threads,
            out,
        } => tune_static(&params, settings, *threads, out)?,
    };
    let mut ctrl = choice.build();
    let mut report = evaluate(ctrl.as_mut(), &params, config.plots_dir.is_some());
    report.controller = choice.label().to_string();
    report.safety = Some(safety(ctrl.as_mut(), &params));
    debug_assert_eq!(report.safety.map(|s| s.steps), Some(safety_task_count()));

    let json = serde_json::to_string_pretty(&report).context("serialising the report")?;
    let text = table(&report);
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
    if let Some(dir) = &config.plots_dir {
        let files = plots::write_plots(&report, dir)?;
        eprintln!("wrote {} plots to {}", files.len(), dir.display());
    }
    Ok(())
}

fn main() -> ExitCode {
    quadgain_protocol::transport::owner_only_files();
    let cli = Cli::parse();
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
