//! The `--follow` flags of `quadgain-eval` (clap) and the follower's exit codes.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use quadgain_cli::exit;
use quadgain_evaluation::follow::{
    self, CPU_BUDGET, CPU_BUDGET_RANGE, FollowConfig, FollowEnd, FollowError, SAFETY_EVERY,
};

/// The `--follow` flags of `quadgain-eval` (flattened into its command line).
#[derive(Debug, Clone, clap::Args)]
pub struct FollowArgs {
    /// Follow the training run RUN_ID: score every new policy version as the learner
    /// broadcasts it (the newest when behind), appending to RUN_DIR/eval_curve.jsonl.
    #[arg(long, value_name = "RUN_ID")]
    pub follow: Option<String>,
    /// With --follow: the run directory of that run [default: the current directory].
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
    /// With --follow: seconds to wait for the learner to appear, 1..=3600.
    #[arg(long, value_name = "S", default_value_t = 30,
          value_parser = clap::value_parser!(u64).range(1..=3600))]
    pub follow_join_timeout_s: u64,
    /// With --follow: score at normal CPU priority instead of SCHED_IDLE (faster on a busy
    /// machine, but it then competes with training for the cores).
    #[arg(long)]
    pub follow_normal_priority: bool,
    /// With --follow: while training goes on, fly the safety envelope (80 setpoint steps,
    /// ~87 % of a version's scoring) only when the last version it was flown for is at least
    /// N versions older, 1..=1000 (1 = every version); the first and the final version always
    /// get it.
    #[arg(long, value_name = "N", default_value_t = SAFETY_EVERY,
          value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub follow_safety_every: u64,
    /// With --follow: while training goes on, score only while the scoring's time stays within
    /// this fraction of one core since the follower started, 0.001..=1 (1 = no budget); when
    /// over it, the newest version is scored once the budget allows.
    #[arg(long, value_name = "F", default_value_t = CPU_BUDGET, value_parser = parse_budget)]
    pub follow_cpu_budget: f64,
}

/// `--follow-cpu-budget`: a fraction of one core inside [`CPU_BUDGET_RANGE`].
fn parse_budget(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if CPU_BUDGET_RANGE.contains(&v) => Ok(v),
        _ => Err(format!(
            "{s} is out of range: allowed 0.001..=1 (a fraction of one core)"
        )),
    }
}

impl FollowArgs {
    /// The follower's settings if `--follow` was given, `Ok(None)` if no follow flag was, an
    /// error naming the flag if one was given without `--follow`.
    pub fn config(&self) -> Result<Option<FollowConfig>, String> {
        let Some(run_id) = self.follow.as_deref() else {
            let stray = [
                (self.run_dir.is_some(), "--run-dir"),
                (self.follow_join_timeout_s != 30, "--follow-join-timeout-s"),
                (self.follow_normal_priority, "--follow-normal-priority"),
                (
                    self.follow_safety_every != SAFETY_EVERY,
                    "--follow-safety-every",
                ),
                (self.follow_cpu_budget != CPU_BUDGET, "--follow-cpu-budget"),
            ];
            return match stray.iter().find(|(given, _)| *given) {
                Some((_, flag)) => Err(format!("{flag} is only valid with --follow RUN_ID")),
                None => Ok(None),
            };
        };
        let dir = self.run_dir.clone().unwrap_or_else(|| PathBuf::from("."));
        let mut cfg = FollowConfig::new(run_id, &dir);
        cfg.join_timeout = Duration::from_secs(self.follow_join_timeout_s);
        cfg.idle_priority = !self.follow_normal_priority;
        cfg.safety_every = self.follow_safety_every;
        cfg.cpu_budget = self.follow_cpu_budget;
        Ok(Some(cfg))
    }
}

/// `quadgain-eval --follow`: log to stderr, run the follower (it stops on SIGINT/SIGTERM),
/// print its summary as JSON on stdout. Exit 0 when the run ended (shutdown or learner gone),
/// 130 when interrupted, 2 for a bad run id, 1 on another error.
pub fn run(cfg: &FollowConfig) -> ExitCode {
    quadgain_cli::init_logging(None);
    match follow::run(cfg) {
        Ok(s) => {
            println!(
                "{}",
                serde_json::to_string(&s).expect("the summary is plain data")
            );
            if s.end == FollowEnd::Interrupted {
                ExitCode::from(exit::INTERRUPTED)
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(e @ (FollowError::RunId(_) | FollowError::Setting(_))) => {
            eprintln!("quadgain-eval: error: --follow: {e}");
            ExitCode::from(exit::USAGE)
        }
        Err(e @ FollowError::Signal(_)) => {
            eprintln!("quadgain-eval: error: {e}");
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("quadgain-eval: error: --follow {}: {e}", cfg.run_id);
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cpu_budget_flag_names_its_range() {
        assert_eq!(parse_budget("0.25"), Ok(0.25));
        for bad in ["0", "1.5", "nan", "x"] {
            let e = parse_budget(bad).unwrap_err();
            assert!(e.contains("0.001..=1"), "{e}");
        }
    }
}
