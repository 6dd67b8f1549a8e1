//! `quadgain-report RUN_DIR`: the paper's figures and table of a training run, into
//! `RUN_DIR/report/`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use quadgain_cli::{Failure, UsageContext, finish};
use quadgain_evaluation::report::{self, ReportOptions, write_report};

/// Draw a run's figures (outcomes per window, training curves, mean reward, the step task
/// flown by an early and a late policy, the evaluation trajectories flown and the gains over
/// time) and its evaluation table (baseline, tuned static gains and policy, with safety).
/// A run without static.json gets one, searched as `quadgain-eval --tune-static` does.
/// What it cannot draw (a short run has no checkpoint of update 12 or 28) it lists, with the
/// reason, in report.md and on stderr.
/// A run whose config.toml has a non-ideal plant or task = "mix" also gets the evaluation
/// suite's table and fig_gains_vs_error.png (docs/evaluation.md, "Suite on the realistic plant").
#[derive(Debug, Parser)]
#[command(name = "quadgain-report", version, after_help = quadgain_cli::exit::EXIT_CODES)]
struct Args {
    /// The run directory (holds metrics.jsonl, checkpoints/, eval.json and static.json).
    run_dir: PathBuf,
    /// Update of the early policy flown on the step task (the paper: 12).
    #[arg(long, default_value_t = 12)]
    early: u64,
    /// Update of the late policy (the paper: 28).
    #[arg(long, default_value_t = 28)]
    late: u64,
    /// The launcher's own report of its run, made under the run's lock once training is over
    /// (a live run's directory is refused otherwise).
    #[arg(long, hide = true)]
    in_run: bool,
}

fn main() -> ExitCode {
    quadgain_protocol::transport::owner_only_files();
    finish("quadgain-report", make(&Args::parse()))
}

/// The report of `args.run_dir`: a missing directory or one without a run, an unwritable
/// `report/` or an unusable run file (`config.toml`, `metrics.jsonl`, `static.json`, a
/// checkpoint) is a usage error (exit 2), a failure while drawing or searching a runtime one.
fn make(args: &Args) -> Result<(), Failure> {
    report::check_run(&args.run_dir, args.in_run).usage()?;
    report::check_outputs(&args.run_dir).usage()?;
    let options = ReportOptions {
        early: args.early,
        late: args.late,
        ..ReportOptions::default()
    };
    let written = write_report(&args.run_dir, &options).map_err(|e| {
        if e.is_input() {
            Failure::usage(e)
        } else {
            Failure::from(e)
        }
    })?;
    for f in &written.files {
        eprintln!("wrote {}", f.display());
    }
    // What a short run lacks, and which flag chooses otherwise (also in report.md).
    for s in &written.skipped {
        eprintln!("quadgain-report: {s}");
    }
    Ok(())
}
