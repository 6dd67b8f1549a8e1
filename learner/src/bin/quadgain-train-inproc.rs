//! Trains PPO in-process (SPEC 2 settings) for one or more seeds, evaluates each trained policy
//! deterministically (SPEC 1.5), prints the table and writes one checkpoint per seed.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use quadgain_actor::{EvalReport, QuadParams, evaluate};
use quadgain_learner::run_config::RunConfig;
use quadgain_learner::{InprocTrainer, PolicyController, PpoConfig};
use quadgain_protocol::checkpoint::Checkpoint;

#[derive(Debug, Parser)]
#[command(about = "In-process PPO training on the SPEC task, evaluation table and checkpoints")]
struct Args {
    /// Seeds to train, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
    seeds: Vec<u64>,
    /// Directory for `seed<N>.ckpt` and `seed<N>.log.jsonl`.
    #[arg(long, default_value = "runs/inproc")]
    out_dir: PathBuf,
    /// Override SPEC's 240 000 environment steps.
    #[arg(long)]
    total_timesteps: Option<u64>,
    /// Override the learning rate (SPEC: 3e-4), after `--config`.
    #[arg(long)]
    learning_rate: Option<f64>,
    /// A run config (`.toml`, as deploy/run-local.sh takes: its `[ppo]` table; its `[env]`
    /// must be the paper's) or a JSON `PpoConfig`; missing keys take SPEC defaults, and
    /// `--seeds` overrides the seed.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print only the final table.
    #[arg(long)]
    quiet: bool,
    /// Seeds trained at once, one per thread, 1..=64 [default: the cores available].
    #[arg(long)]
    jobs: Option<usize>,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let mut base = match &args.config {
        Some(p) if p.extension().is_some_and(|e| e == "toml") => {
            let run = RunConfig::load(p)?;
            if run.env != quadgain_actor::EnvConfig::default() {
                anyhow::bail!(
                    "{}: [env] must be the paper's (ideal plant, paper task and reward): the \
                     in-process loop trains and evaluates SPEC 1 only",
                    p.display()
                );
            }
            run.ppo
        }
        Some(p) => serde_json::from_str::<PpoConfig>(
            &std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
        )
        .with_context(|| format!("parsing {}", p.display()))?,
        None => PpoConfig::default(),
    };
    if let Some(t) = args.total_timesteps {
        base.total_timesteps = t;
    }
    if let Some(lr) = args.learning_rate {
        base.learning_rate = lr;
    }
    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("creating {}", args.out_dir.display()))?;

    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if !(1..=64).contains(&jobs) {
        anyhow::bail!("--jobs {jobs} is out of range: allowed 1..=64");
    }
    // Each seed is an independent run: `jobs` threads take seeds from a shared counter.
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(args.seeds.len()) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&seed) = args.seeds.get(i) else {
                        break;
                    };
                    let r = train_seed(seed, &base, &args);
                    results
                        .lock()
                        .expect("no thread panics while holding the results lock")
                        .push((seed, r));
                }
            });
        }
    });
    let mut rows = Vec::new();
    let mut results = results
        .into_inner()
        .expect("every training thread has finished");
    results.sort_by_key(|(seed, _)| *seed);
    for (_, r) in results {
        rows.push(r?);
    }

    println!(
        "\n| seed | trajectory | baseline ISE | policy ISE | ΔISE | baseline ITSE | policy ITSE | ΔITSE |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for SeedRun { seed, report, .. } in &rows {
        for t in &report.trajectories {
            println!(
                "| {seed} | {} | {:.4} | {:.4} | {:+.1} % | {:.4} | {:.4} | {:+.1} % |",
                t.name,
                t.baseline_ise,
                t.ise,
                t.ise_change_pct,
                t.baseline_itse,
                t.itse,
                t.itse_change_pct
            );
        }
    }
    for SeedRun { seed, wall_s, .. } in &rows {
        println!("seed {seed}: wall time {wall_s:.1} s");
    }
    summarise(&rows);
    Ok(())
}

/// One seed's training and evaluation.
struct SeedRun {
    seed: u64,
    /// Training wall time, s.
    wall_s: f64,
    /// Mean episode reward of the last update's 100 most recent episodes (NaN if none ended).
    final_reward: f64,
    report: EvalReport,
}

/// Pass rate of the paper's criterion (ISE and ITSE ≥ 40 % lower on every trajectory) with its
/// 95 % Wilson interval, the mean and median change per trajectory over the seeds run, and how
/// well the final training reward predicts the evaluation (Pearson r with the mean ΔISE).
fn summarise(rows: &[SeedRun]) {
    if rows.is_empty() {
        return;
    }
    let passing: Vec<u64> = rows
        .iter()
        .filter(|r| {
            r.report
                .trajectories
                .iter()
                .all(|t| t.ise_change_pct <= -40.0 && t.itse_change_pct <= -40.0)
        })
        .map(|r| r.seed)
        .collect();
    let (lo, hi) = wilson_95(passing.len(), rows.len());
    println!(
        "\n{} of {} seeds lower ISE and ITSE by >= 40 % on every trajectory (95 % Wilson interval \
         {:.0}-{:.0} %; passing: {passing:?})",
        passing.len(),
        rows.len(),
        100.0 * lo,
        100.0 * hi
    );
    for (k, t0) in rows[0].report.trajectories.iter().enumerate() {
        let mut v: Vec<f64> = rows
            .iter()
            .map(|r| r.report.trajectories[k].ise_change_pct)
            .collect();
        v.sort_by(f64::total_cmp);
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "{:<13} ΔISE mean {mean:+.1} %, median {:+.1} %, worst {:+.1} %, best {:+.1} %",
            t0.name,
            v[v.len() / 2],
            v[v.len() - 1],
            v[0]
        );
    }
    let rewards: Vec<f64> = rows.iter().map(|r| r.final_reward).collect();
    let mean_dise: Vec<f64> = rows
        .iter()
        .map(|r| {
            let t = &r.report.trajectories;
            t.iter().map(|t| t.ise_change_pct).sum::<f64>() / t.len() as f64
        })
        .collect();
    if let Some(r) = pearson(&rewards, &mean_dise) {
        println!(
            "final training reward ({:.2} to {:.2}) vs mean ΔISE over the trajectories: Pearson r = {r:+.2}",
            rewards.iter().copied().fold(f64::INFINITY, f64::min),
            rewards.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        );
    }
}

/// 95 % Wilson score interval of a proportion of `k` in `n` (z = 1.96).
fn wilson_95(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (z, n) = (1.96_f64, n as f64);
    let p = k as f64 / n;
    let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / (1.0 + z * z / n);
    (centre - half, centre + half)
}

/// Pearson correlation of `x` and `y`; `None` with fewer than 3 pairs, a non-finite value or
/// no spread.
fn pearson(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len();
    if n < 3 || y.len() != n || x.iter().chain(y).any(|v| !v.is_finite()) {
        return None;
    }
    let (mx, my) = (
        x.iter().sum::<f64>() / n as f64,
        y.iter().sum::<f64>() / n as f64,
    );
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

fn train_seed(seed: u64, base: &PpoConfig, args: &Args) -> Result<SeedRun> {
    let config = PpoConfig {
        seed,
        ..base.clone()
    };
    let start = Instant::now();
    let mut trainer = InprocTrainer::new(config)?;
    // One seed at a time: give its updates both cores (results do not depend on it).
    trainer.set_threads(if args.jobs == Some(1) || args.seeds.len() == 1 {
        2
    } else {
        1
    });
    let mut log_lines = String::new();
    let mut final_reward = f64::NAN;
    trainer.run(|log| {
        log_lines.push_str(&serde_json::to_string(log).unwrap_or_default());
        log_lines.push('\n');
        final_reward = log.ep_rew_mean.unwrap_or(f64::NAN);
        if args.quiet {
            return;
        }
        let t = &log.train;
        print!(
            "seed {seed} upd {:>3} steps {:>6} ep_rew {:>8.3} ep_len {:>5.0} ev {:>6.3} \
                 vloss {:>8.4} pg {:>7.4} kl {:.4} clip {:.3} std {:.3} fps {:>6.0}",
            log.update,
            log.env_steps,
            log.ep_rew_mean.unwrap_or(f64::NAN),
            log.ep_len_mean.unwrap_or(f64::NAN),
            t.explained_variance,
            t.value_loss,
            t.policy_gradient_loss,
            t.approx_kl,
            t.clip_fraction,
            t.std,
            log.fps
        );
        if let Some(w) = log.window {
            print!(
                " | window: {} success, {} deviation, {} timeout, mean return {:.3}",
                w.successes,
                w.deviations,
                w.timeouts,
                w.mean_return().unwrap_or(f64::NAN)
            );
        }
        println!();
    });
    let wall = start.elapsed().as_secs_f64();
    let (rollout_s, update_s) = trainer.timings();
    let ckpt_path = args.out_dir.join(format!("seed{seed}.ckpt"));
    trainer
        .ppo()
        .checkpoint(trainer.env_steps())
        .save(&ckpt_path)?;
    std::fs::write(
        args.out_dir.join(format!("seed{seed}.log.jsonl")),
        log_lines,
    )
    .context("writing the training log")?;
    // Evaluate from the file, as the eval job would.
    let loaded = Checkpoint::load(&ckpt_path)?;
    let mut ctrl = PolicyController::new(loaded.params)
        .expect("a verified checkpoint holds a full parameter vector");
    let report = evaluate(&mut ctrl, &QuadParams::default(), false);
    let total = trainer.stats().total();
    println!(
        "seed {seed}: {} updates, {} steps, {wall:.1} s (rollouts {rollout_s:.1} s, updates \
             {update_s:.1} s); episodes {} ({} success, {} deviation, {} timeout); checkpoint {}",
        trainer.ppo().policy_version(),
        trainer.env_steps(),
        total.episodes(),
        total.successes,
        total.deviations,
        total.timeouts,
        ckpt_path.display()
    );
    Ok(SeedRun {
        seed,
        wall_s: wall,
        final_reward,
        report,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wilson_interval_matches_hand_worked_values() {
        // 62 of 100: centre (0.62 + 0.019208) / 1.038416 = 0.615561, half-width
        // 1.96 * sqrt(0.002356 + 0.00009604) / 1.038416 = 1.96 * 0.049518 / 1.038416 = 0.093465.
        let (lo, hi) = wilson_95(62, 100);
        assert!(
            (lo - 0.522096).abs() < 1e-5 && (hi - 0.709026).abs() < 1e-5,
            "{lo} {hi}"
        );
        // 0 of 10: [0, 3.8416 / 13.8416 = 0.277540].
        let (lo, hi) = wilson_95(0, 10);
        assert!(
            lo.abs() < 1e-12 && (hi - 0.277540).abs() < 1e-5,
            "{lo} {hi}"
        );
    }

    #[test]
    fn pearson_matches_a_hand_worked_example() {
        // x = 1, 2, 3; y = 2, 4, 7: sxy = 5, sxx = 2, syy = 38/3, r = 5 / sqrt(76/3).
        let r = pearson(&[1.0, 2.0, 3.0], &[2.0, 4.0, 7.0]).unwrap();
        assert!((r - 5.0 / (76.0_f64 / 3.0).sqrt()).abs() < 1e-12, "{r}");
        assert!((pearson(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]).unwrap() + 1.0).abs() < 1e-12);
        assert_eq!(pearson(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]), None);
        assert_eq!(pearson(&[1.0, f64::NAN, 3.0], &[1.0, 2.0, 3.0]), None);
    }
}
