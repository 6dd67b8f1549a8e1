//! Trains PPO in-process (SPEC 2 settings) for one or more seeds, evaluates each trained policy
//! deterministically (SPEC 1.5), prints the table and writes one checkpoint per seed.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use quadgain_actor::{QuadParams, evaluate};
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
    /// A JSON `PpoConfig` (missing fields take SPEC defaults); `--seeds` overrides its seed.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print only the final table.
    #[arg(long)]
    quiet: bool,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let mut base = match &args.config {
        Some(p) => serde_json::from_str::<PpoConfig>(
            &std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
        )
        .with_context(|| format!("parsing {}", p.display()))?,
        None => PpoConfig::default(),
    };
    if let Some(t) = args.total_timesteps {
        base.total_timesteps = t;
    }
    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("creating {}", args.out_dir.display()))?;

    let mut rows = Vec::new();
    for &seed in &args.seeds {
        let config = PpoConfig {
            seed,
            ..base.clone()
        };
        let start = Instant::now();
        let mut trainer = InprocTrainer::new(config)?;
        let mut log_lines = String::new();
        trainer.run(|log| {
            log_lines.push_str(&serde_json::to_string(log).unwrap_or_default());
            log_lines.push('\n');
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
        rows.push((seed, wall, report));
    }

    println!(
        "\n| seed | trajectory | baseline ISE | policy ISE | ΔISE | baseline ITSE | policy ITSE | ΔITSE |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (seed, _, report) in &rows {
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
    for (seed, wall, _) in &rows {
        println!("seed {seed}: wall time {wall:.1} s");
    }
    Ok(())
}
