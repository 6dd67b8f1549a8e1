//! The bench's learning section: the paper run's evaluation over several seeds, sync and
//! async.

use std::time::Duration;

use quadgain_evaluation::PAPER_REDUCTION_PCT;
use quadgain_learner::run_config::{Mode, RunConfig};

use quadgain_study::seed_study::wilson_95;

use super::BenchError;
use super::measure::{Ctx, run};
use super::table::{eval_cell, median, worst_change};

/// Seeds 0..n of the paper run, sync and async alternated, each evaluated.
/// Seeds meeting the paper's mark on every trajectory, per mode, of `n` trained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct PassCounts {
    pub(crate) sync: usize,
    pub(crate) asynchronous: usize,
    pub(crate) n: usize,
}

impl PassCounts {
    /// Whether async's pass rate is within sync's 95 % Wilson interval or above it.
    pub(crate) fn async_within_sync(&self) -> bool {
        let (lo, _) = wilson_95(self.sync, self.n);
        self.asynchronous as f64 / self.n as f64 >= lo
    }
}

/// The training times of the section's runs, s, per mode in seed order (sync and async
/// alternated, so each seed is a pair that saw the same moments of the machine).
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct ModeTimes {
    pub(crate) sync_s: Vec<f64>,
    pub(crate) async_s: Vec<f64>,
}

pub(crate) async fn learning_seeds(
    ctx: &Ctx,
    n: u64,
) -> Result<(String, PassCounts, ModeTimes), BenchError> {
    let mut md = format!(
        "\nLearning result of the paper run for seeds 0–{} (`quadgain-bench --learning-seeds {n}`): \
         ΔISE waypoints / circle / figure_eight %, and the worst ΔISE or ΔITSE of the three \
         (target ≤ −40 %):\n\n| seed | sync | worst | async | worst |\n|---|---|---|---|---|\n",
        n - 1
    );
    let (mut w_sync, mut w_async) = (Vec::new(), Vec::new());
    let mut times = ModeTimes::default();
    // Per mode, each seed's ΔISE per trajectory (in the evaluation's order).
    let (mut ise_sync, mut ise_async): (Vec<Vec<f64>>, Vec<Vec<f64>>) = (Vec::new(), Vec::new());
    for seed in 0..n {
        let mut cells = Vec::new();
        for mode in [Mode::Sync, Mode::Async] {
            let mut cfg = RunConfig::default();
            cfg.run.mode = mode;
            cfg.ppo.seed = seed;
            let name = format!("seed-{seed}-{mode:?}").to_lowercase();
            let o = run(ctx, &name, cfg, true, Duration::from_millis(200)).await?;
            let w = worst_change(&o.eval);
            let ise: Vec<f64> = o.eval.as_ref().map_or_else(Vec::new, |e| {
                e.trajectories.iter().map(|t| t.ise_change_pct).collect()
            });
            match mode {
                Mode::Sync => (
                    w_sync.push(w),
                    ise_sync.push(ise),
                    times.sync_s.push(o.train_s),
                ),
                Mode::Async => (
                    w_async.push(w),
                    ise_async.push(ise),
                    times.async_s.push(o.train_s),
                ),
            };
            cells.push(format!("{} | {w:.1}", eval_cell(&o.eval)));
        }
        md += &format!("| {seed} | {} |\n", cells.join(" | "));
    }
    md += "\nOver these seeds (judge the modes by these, not by one seed; the README's 100-seed \
           study gives the sync distribution):\n\n\
           | mode | seeds meeting −40 % on every trajectory | 95 % Wilson interval | mean ΔISE waypoints / circle / figure_eight % | median worst % |\n\
           |---|---|---|---|---|\n";
    let passes = |worst: &[f64]| worst.iter().filter(|&&w| w <= -PAPER_REDUCTION_PCT).count();
    let counts = PassCounts {
        sync: passes(&w_sync),
        asynchronous: passes(&w_async),
        n: w_sync.len(),
    };
    for (mode, worst, ise) in [
        ("sync", &w_sync, &ise_sync),
        ("async", &w_async, &ise_async),
    ] {
        let k = passes(worst);
        let (lo, hi) = wilson_95(k, worst.len());
        md += &format!(
            "| {mode} | {k} of {} | {:.0}–{:.0} % | {} | {:.1} |\n",
            worst.len(),
            100.0 * lo,
            100.0 * hi,
            trajectory_means(ise),
            median(worst.clone()),
        );
    }
    Ok((md, counts, times))
}

/// The mean over seeds of each trajectory's ΔISE, as "a / b / c" (seeds without an
/// evaluation are left out; "—" if none has one).
fn trajectory_means(ise: &[Vec<f64>]) -> String {
    let scored: Vec<&Vec<f64>> = ise.iter().filter(|v| !v.is_empty()).collect();
    let Some(first) = scored.first() else {
        return "—".into();
    };
    (0..first.len())
        .map(|t| {
            let sum: f64 = scored
                .iter()
                .map(|v| v.get(t).copied().unwrap_or(f64::NAN))
                .sum();
            format!("{:.1}", sum / scored.len() as f64)
        })
        .collect::<Vec<_>>()
        .join(" / ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trajectory_means_average_each_trajectory_over_the_scored_seeds() {
        let ise = vec![vec![-40.0, -50.0, -60.0], vec![], vec![-20.0, -30.0, -41.0]];
        assert_eq!(trajectory_means(&ise), "-30.0 / -40.0 / -50.5");
        assert_eq!(trajectory_means(&[vec![]]), "—");
    }

    #[test]
    fn async_is_judged_against_syncs_interval() {
        // 6 of 10: Wilson 31–83 %. 3 of 10 (30 %) lies below it, 4 of 10 within.
        let c = |a| PassCounts {
            sync: 6,
            asynchronous: a,
            n: 10,
        };
        assert!(!c(3).async_within_sync());
        assert!(c(4).async_within_sync());
        assert!(c(9).async_within_sync());
    }
}
