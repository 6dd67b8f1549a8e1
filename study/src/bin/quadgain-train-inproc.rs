//! Trains PPO in-process (SPEC 2 settings) for one or more seeds, evaluates each trained policy
//! deterministically (SPEC 1.5), prints the table and the seed study's summary
//! ([`quadgain_study::seed_study`]) and writes one checkpoint and training log per seed.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use quadgain_learner::PpoConfig;
use quadgain_learner::run_config::RunConfig;
use quadgain_protocol::checkpoint::{Checkpoint, write_atomically};
use quadgain_study::seed_study::{SeedResult, for_each_seed, summarise, train_and_evaluate};

#[derive(Debug, Parser)]
#[command(about = "In-process PPO training on the SPEC task, evaluation table and checkpoints")]
struct Args {
    /// Seeds to train, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
    seeds: Vec<u64>,
    /// Directory for `seed<N>.ckpt`, `seed<N>.log.jsonl` and `study.json` (the configuration,
    /// every seed's evaluation and the summary).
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
            if run.env != quadgain_protocol::env_config::EnvConfig::default() {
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
    // Every flag is checked before anything is written or trained.
    base.validate()?;
    // A seed given twice would train twice and count twice in the study's statistics.
    let mut seen = std::collections::BTreeSet::new();
    if let Some(dup) = args.seeds.iter().find(|&&s| !seen.insert(s)) {
        anyhow::bail!("--seeds: seed {dup} is given twice (each seed may appear once)");
    }
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if !(1..=64).contains(&jobs) {
        anyhow::bail!("--jobs {jobs} is out of range: allowed 1..=64");
    }
    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("creating {}", args.out_dir.display()))?;
    // One seed at a time: give its updates both cores (results do not depend on it).
    let threads = if jobs == 1 || args.seeds.len() == 1 {
        2
    } else {
        1
    };
    let rows = for_each_seed(&args.seeds, jobs, |seed| {
        train_seed(seed, &base, threads, &args)
    })
    .into_iter()
    .collect::<Result<Vec<_>>>()?;

    println!(
        "\n| seed | trajectory | baseline ISE | policy ISE | ΔISE | baseline ITSE | policy ITSE | ΔITSE |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for SeedResult { seed, report, .. } in &rows {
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
    for SeedResult { seed, wall_s, .. } in &rows {
        println!("seed {seed}: wall time {wall_s:.1} s");
    }
    let summary = summarise(&rows);
    if !rows.is_empty() {
        print!("\n{summary}");
    }
    // The whole study for scripts: the configuration, every seed's outcome and the summary.
    let study = serde_json::json!({ "config": base, "seeds": rows, "summary": summary });
    let path = args.out_dir.join("study.json");
    let mut bytes = serde_json::to_vec_pretty(&study).context("serialising the study")?;
    bytes.push(b'\n');
    write_atomically(&path, &bytes).with_context(|| format!("writing {}", path.display()))?;
    println!("study: {}", path.display());
    Ok(())
}

/// Trains and evaluates one seed, writes its checkpoint and training log, and checks that the
/// checkpoint read back holds exactly the parameters evaluated.
fn train_seed(seed: u64, base: &PpoConfig, threads: usize, args: &Args) -> Result<SeedResult> {
    let config = PpoConfig {
        seed,
        ..base.clone()
    };
    let mut log_lines = String::new();
    let (trainer, result) = train_and_evaluate(config, threads, |log| {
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
    })?;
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
    // What `quadgain-eval --checkpoint` would evaluate is what was evaluated here.
    let loaded = Checkpoint::load(&ckpt_path)?;
    if loaded.params != trainer.ppo().params() {
        anyhow::bail!(
            "{}: the checkpoint read back differs from the trained parameters",
            ckpt_path.display()
        );
    }
    let total = trainer.stats().total();
    println!(
        "seed {seed}: {} updates, {} steps, {:.1} s (rollouts {rollout_s:.1} s, updates \
             {update_s:.1} s); episodes {} ({} success, {} deviation, {} timeout); checkpoint {}",
        trainer.ppo().policy_version(),
        trainer.env_steps(),
        result.wall_s,
        total.episodes(),
        total.successes,
        total.deviations,
        total.timeouts,
        ckpt_path.display()
    );
    Ok(result)
}
