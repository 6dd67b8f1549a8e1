//! `quadgain-report RUN_DIR`: the paper's figures and table of a training run, into
//! `RUN_DIR/report/`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use quadgain_actor::report::write_report;

/// Draw a run's figures (outcomes per window, training curves, mean reward, the step task
/// flown by an early and a late policy) and its evaluation table.
#[derive(Debug, Parser)]
#[command(name = "quadgain-report", version)]
struct Args {
    /// The run directory (holds metrics.jsonl, checkpoints/ and eval.json).
    run_dir: PathBuf,
    /// Update of the early policy flown on the step task (the paper: 12).
    #[arg(long, default_value_t = 12)]
    early: u64,
    /// Update of the late policy (the paper: 28).
    #[arg(long, default_value_t = 28)]
    late: u64,
}

fn main() -> ExitCode {
    quadgain_protocol::transport::owner_only_files();
    let args = Args::parse();
    match write_report(&args.run_dir, args.early, args.late) {
        Ok(files) => {
            for f in files {
                eprintln!("wrote {}", f.display());
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("quadgain-report: error: {e}");
            ExitCode::FAILURE
        }
    }
}
