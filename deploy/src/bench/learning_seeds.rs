//! The bench's learning section: the paper run's evaluation over several seeds, sync and
//! async.

use std::time::Duration;

use quadgain_evaluation::PAPER_REDUCTION_PCT;
use quadgain_learner::run_config::{Mode, RunConfig};

use super::BenchError;
use super::measure::{Ctx, run};
use super::table::{eval_cell, median, worst_change};

/// Seeds 0..n of the paper run, sync and async alternated, each evaluated.
pub(crate) async fn learning_seeds(ctx: &Ctx, n: u64) -> Result<String, BenchError> {
    let mut md = format!(
        "\nLearning result of the paper run for seeds 0–{} (`quadgain-bench --learning-seeds {n}`): \
         ΔISE waypoints / circle / figure_eight %, and the worst ΔISE or ΔITSE of the three \
         (target ≤ −40 %):\n\n| seed | sync | worst | async | worst |\n|---|---|---|---|---|\n",
        n - 1
    );
    let (mut w_sync, mut w_async) = (Vec::new(), Vec::new());
    for seed in 0..n {
        let mut cells = Vec::new();
        for mode in [Mode::Sync, Mode::Async] {
            let mut cfg = RunConfig::default();
            cfg.run.mode = mode;
            cfg.ppo.seed = seed;
            let name = format!("seed-{seed}-{mode:?}").to_lowercase();
            let o = run(ctx, &name, cfg, true, Duration::from_millis(200)).await?;
            let w = worst_change(&o.eval);
            match mode {
                Mode::Sync => w_sync.push(w),
                Mode::Async => w_async.push(w),
            }
            cells.push(format!("{} | {w:.1}", eval_cell(&o.eval)));
        }
        md += &format!("| {seed} | {} |\n", cells.join(" | "));
    }
    let met = |v: &[f64]| v.iter().filter(|&&w| w <= -PAPER_REDUCTION_PCT).count();
    md += &format!(
        "\nSeeds meeting −40 % on every trajectory: sync {} of {n}, async {} of {n}; median worst: \
         sync {:.1} %, async {:.1} %.\n",
        met(&w_sync),
        met(&w_async),
        median(w_sync.clone()),
        median(w_async.clone()),
    );
    Ok(md)
}
