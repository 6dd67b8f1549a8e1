//! `quadgain-eval`: score a gain controller on the three evaluation trajectories (SPEC 1.5)
//! and the safety envelope (SPEC 5.1) against the baseline; table, JSON and plots.

use anyhow::{Context, Result};
use clap::{ArgGroup, Parser};
use quadgain_actor::eval::{ControllerChoice, EvalReport, safety_divergences, safety_task_count};
use quadgain_actor::{GainRanges, Gains, QuadParams, evaluate, plots};
use quadgain_protocol::checkpoint::Checkpoint;
use quadgain_protocol::layout::N_PARAMS;
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// Evaluate a controller of the planar quadrotor against the baseline gains.
#[derive(Debug, Parser)]
#[command(name = "quadgain-eval", version)]
#[command(group(ArgGroup::new("controller").required(true).args(["baseline", "gains", "checkpoint", "follow"])))]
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
    /// Write the scores as JSON to FILE, or to standard output with `-`.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Write NAME_path.png and NAME_gains.png for each trajectory NAME into DIR.
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
    /// `--follow RUN_ID [--run-dir DIR]`: the live evaluator (`quadgain_actor::follow`).
    #[command(flatten)]
    follow: quadgain_actor::follow::FollowArgs,
}

/// Where the JSON goes.
#[derive(Debug, Clone, PartialEq)]
enum JsonTarget {
    Stdout,
    File(PathBuf),
}

/// The command line, validated.
#[derive(Debug, Clone, PartialEq)]
struct EvalConfig {
    controller: ControllerChoice,
    json: Option<JsonTarget>,
    plots_dir: Option<PathBuf>,
}

impl EvalConfig {
    fn from_cli(cli: Cli) -> Result<EvalConfig> {
        let controller = match (cli.baseline, cli.gains, cli.checkpoint) {
            (true, None, None) => ControllerChoice::Baseline,
            (false, Some(text), None) => ControllerChoice::Static(
                Gains::parse_list(&text, &GainRanges::SPEC).context("invalid --gains")?,
            ),
            (false, None, Some(path)) => {
                let ckpt = Checkpoint::load(&path)?;
                if ckpt.params.len() != N_PARAMS {
                    anyhow::bail!(
                        "{}: holds {} parameters, this build's layout has {N_PARAMS}",
                        path.display(),
                        ckpt.params.len()
                    );
                }
                ControllerChoice::Policy(ckpt.params)
            }
            // clap's required, exclusive group rules out the other combinations.
            _ => anyhow::bail!("give exactly one of --baseline, --gains or --checkpoint"),
        };
        let json = cli.json.map(|p| {
            if p.as_os_str() == "-" {
                JsonTarget::Stdout
            } else {
                JsonTarget::File(p)
            }
        });
        Ok(EvalConfig {
            controller,
            json,
            plots_dir: cli.plots,
        })
    }
}

/// The JSON document: the report plus the safety-envelope count.
#[derive(Serialize)]
struct JsonOut<'a> {
    #[serde(flatten)]
    report: &'a EvalReport,
    safety_divergences: usize,
    safety_steps: usize,
}

fn table(report: &EvalReport, divergences: usize) -> String {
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
    s += &format!(
        "safety envelope: diverges on {divergences} of {} setpoint steps\n",
        safety_task_count()
    );
    s
}

fn run(config: &EvalConfig) -> Result<()> {
    let params = QuadParams::default();
    let mut ctrl = config.controller.build();
    let mut report = evaluate(ctrl.as_mut(), &params, config.plots_dir.is_some());
    report.controller = config.controller.label().to_string();
    let divergences = safety_divergences(ctrl.as_mut(), &params);

    let doc = JsonOut {
        report: &report,
        safety_divergences: divergences,
        safety_steps: safety_task_count(),
    };
    let json = serde_json::to_string_pretty(&doc).context("serialising the report")?;
    let text = table(&report, divergences);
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
