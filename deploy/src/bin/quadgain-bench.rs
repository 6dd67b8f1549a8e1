//! `quadgain-bench`: the end-to-end figures behind `deploy/bench.sh` — the paper run (sync and
//! async) with its time breakdown and CPU use, a scaling table over actor and env counts (full
//! training, and collection alone), and a long run's memory — as Markdown
//! ([`quadgain_deploy::bench`]).

use std::fmt::Debug;
use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use quadgain_cli::{Failure, UsageContext, finish};
use quadgain_deploy::bench::{self, BenchConfig};
use quadgain_deploy::launch::ActorNice;

/// Run the end-to-end benchmarks and print a Markdown report.
#[derive(Debug, Parser)]
#[command(name = "quadgain-bench", version, after_help = quadgain_cli::exit::EXIT_CODES)]
struct Args {
    /// Also write the report to FILE.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Work directory for the runs, kept [default: a fresh temporary directory, removed after
    /// a successful benchmark].
    #[arg(long)]
    work_dir: Option<PathBuf>,
    /// Updates per configuration of the scaling table, 1..=100.
    #[arg(long, default_value_t = 4)]
    scaling_updates: u64,
    /// Skip the scaling tables.
    #[arg(long)]
    no_scaling: bool,
    /// Pairs of paper runs without and with the live evaluator, 0..=10 (0 skips the table).
    #[arg(long, default_value_t = 3)]
    live_eval_pairs: usize,
    /// Updates per configuration of the collection-only table (`run.bench_collect_only`),
    /// 2..=1000.
    #[arg(long, default_value_t = 100)]
    collect_updates: u64,
    /// The memory run trains this many times the paper's steps, 0..=100 (0 = no memory run).
    #[arg(long, default_value_t = 10)]
    memory_factor: u64,
    /// Also train and evaluate seeds 0..N of the paper run in sync and in async mode and
    /// tabulate their learning results, 0..=20 (0 = skip).
    #[arg(long, default_value_t = 0)]
    learning_seeds: u64,
    /// Niceness of the actors in the async runs (the async paper run and the collection
    /// table), 0..=19 [default: the launcher's, 19].
    #[arg(long)]
    async_actor_nice: Option<u8>,
    /// A line of `cargo bench --bench ppo -- --ratio-only` output to include (bench.sh).
    #[arg(long)]
    update_ratio_line: Option<String>,
    /// A `floors:` line of `cargo bench --bench floors` output to include; repeatable (bench.sh).
    #[arg(long)]
    floors_line: Vec<String>,
    /// Also train seed 0 of this real-mix configuration (deploy/real-mix.toml) in sync and in
    /// async mode, without evaluation, and report its time breakdown and work floor.
    #[arg(long, value_name = "CONFIG")]
    real_mix: Option<PathBuf>,
    /// With --real-mix: alternated sync / async pairs of that seed, 1..=5; the targets judge
    /// the medians.
    #[arg(long, default_value_t = 1, requires = "real_mix")]
    real_mix_pairs: usize,
    /// Also copy the date line, the targets table and the scaling tables into FILE (the
    /// README), replacing what stands between `<!-- bench:begin -->` and `<!-- bench:end -->`.
    #[arg(long)]
    readme: Option<PathBuf>,
}

/// `value` of `flag`, if it lies in `allowed`.
fn in_range<T: PartialOrd + Debug + std::fmt::Display>(
    flag: &str,
    value: T,
    allowed: RangeInclusive<T>,
) -> Result<T> {
    if !allowed.contains(&value) {
        anyhow::bail!("{flag} {value} is out of range: allowed {allowed:?}");
    }
    Ok(value)
}

/// The flags as a checked [`BenchConfig`], and where to write the report besides stdout.
fn config(args: Args) -> Result<(BenchConfig, Option<PathBuf>, Option<PathBuf>)> {
    let async_actor_nice = match args.async_actor_nice {
        Some(n) => Some(ActorNice::new(n).ok_or_else(|| {
            anyhow::anyhow!("--async-actor-nice {n} is out of range: allowed 0..=19")
        })?),
        None => None,
    };
    let collect_updates = in_range(
        "--collect-updates",
        args.collect_updates,
        bench::COLLECT_UPDATES,
    )?;
    let memory_factor = in_range("--memory-factor", args.memory_factor, bench::MEMORY_FACTOR)?;
    let live_eval_pairs = in_range(
        "--live-eval-pairs",
        args.live_eval_pairs,
        bench::LIVE_EVAL_PAIRS,
    )?;
    let learning_seeds = in_range(
        "--learning-seeds",
        args.learning_seeds,
        bench::LEARNING_SEEDS,
    )?;
    let real_mix_pairs = in_range(
        "--real-mix-pairs",
        args.real_mix_pairs,
        bench::REAL_MIX_PAIRS,
    )?;
    let scaling_updates = in_range(
        "--scaling-updates",
        args.scaling_updates,
        bench::SCALING_UPDATES,
    )?;
    // The real-mix configuration is read now, not after the paper benchmarks' minutes.
    if let Some(path) = &args.real_mix {
        quadgain_learner::run_config::RunConfig::load(path)
            .with_context(|| format!("--real-mix {}", path.display()))?;
    }
    let work_dir = match &args.work_dir {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("quadgain-bench-{}", std::process::id())),
    };
    let bin_dir = std::env::current_exe()?
        .parent()
        .map(Path::to_path_buf)
        .context("cannot locate the quadgain binaries")?;
    let config = BenchConfig {
        work_dir,
        remove_work_dir: args.work_dir.is_none(),
        bin_dir,
        scaling_updates,
        scaling: !args.no_scaling,
        live_eval_pairs,
        collect_updates,
        memory_factor,
        learning_seeds,
        async_actor_nice,
        update_ratio_line: args.update_ratio_line,
        floors_lines: args.floors_line,
        real_mix: args.real_mix,
        real_mix_pairs,
    };
    Ok((config, args.out, args.readme))
}

fn main() -> ExitCode {
    // The launches' status lines (a run's warnings), "quadgain: …" on stderr.
    quadgain_cli::init_status_lines("quadgain");
    finish("quadgain-bench", bench_main(Args::parse()))
}

/// The benchmark of `args`: a bad flag or an output that cannot be written is a usage error
/// (exit 2, before any run), a failed run exit 1.
fn bench_main(args: Args) -> Result<(), Failure> {
    let (config, out, readme) = config(args).usage()?;
    bench::check_outputs(&config.work_dir, out.as_deref(), readme.as_deref()).usage()?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let report = rt.block_on(bench::run(&config)).inspect_err(|_| {
        if config.remove_work_dir {
            eprintln!("kept {} for inspection", config.work_dir.display());
        }
    })?;
    println!("{}", report.markdown);
    report.save(out.as_deref(), readme.as_deref())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(flags: &[&str]) -> Result<BenchConfig> {
        let args =
            Args::try_parse_from(std::iter::once("quadgain-bench").chain(flags.iter().copied()))?;
        Ok(config(args)?.0)
    }

    #[test]
    fn defaults_are_in_range() {
        let c = parse(&[]).unwrap();
        assert_eq!(
            (c.scaling_updates, c.collect_updates, c.memory_factor),
            (4, 100, 10)
        );
        assert!(c.scaling && c.remove_work_dir && c.async_actor_nice.is_none());
    }

    #[test]
    fn bad_values_name_the_flag_and_the_allowed_range() {
        for (flags, msg) in [
            (
                &["--collect-updates", "1"][..],
                "--collect-updates 1 is out of range: allowed 2..=1000",
            ),
            (
                &["--memory-factor", "101"],
                "--memory-factor 101 is out of range: allowed 0..=100",
            ),
            (
                &["--live-eval-pairs", "11"],
                "--live-eval-pairs 11 is out of range: allowed 0..=10",
            ),
            (
                // (Unit tests run in the package's directory: deploy/.)
                &["--real-mix", "real-mix.toml", "--real-mix-pairs", "0"],
                "--real-mix-pairs 0 is out of range: allowed 1..=5",
            ),
            (
                &["--real-mix", "/nonexistent/real-mix.toml"],
                "--real-mix /nonexistent/real-mix.toml",
            ),
            (
                &["--learning-seeds", "21"],
                "--learning-seeds 21 is out of range: allowed 0..=20",
            ),
            (
                &["--scaling-updates", "0"],
                "--scaling-updates 0 is out of range: allowed 1..=100",
            ),
            (
                &["--async-actor-nice", "20"],
                "--async-actor-nice 20 is out of range: allowed 0..=19",
            ),
        ] {
            let e = parse(flags).unwrap_err().to_string();
            assert_eq!(e, msg, "{flags:?}");
        }
        // Pairs of a real-mix run that is not asked for: refused, not ignored.
        let e = parse(&["--real-mix-pairs", "2"]).unwrap_err().to_string();
        assert!(e.contains("--real-mix"), "{e}");
        assert!(parse(&["--real-mix", "real-mix.toml", "--real-mix-pairs", "2"]).is_ok());
    }
}
