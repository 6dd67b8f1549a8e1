//! The bench's realistic-plant section: one seed of a real-mix configuration trained in sync
//! and in async mode, each with its time breakdown, beside the floor its CPU work sets.

use std::path::Path;
use std::time::Duration;

use quadgain_learner::run_config::{Mode, RunConfig};

use super::BenchError;
use super::measure::{Ctx, Outcome, run};
use super::table::{breakdown_rows, floors_figure, met};

/// The section's Markdown and its rows of the targets table.
pub(crate) struct RealMix {
    /// `## Realistic-plant run` with its tables.
    pub(crate) markdown: String,
    /// Rows for the targets table (issue 19).
    pub(crate) targets: String,
}

/// A real-mix seed's training-time target of issue 19, s.
const TARGET_S: f64 = 35.0;

/// Trains seed 0 of the configuration at `config` (`deploy/real-mix.toml`) in sync, then in
/// async mode, without evaluation.
///
/// `floors` are the `floors:` lines bench.sh passed: the rollout floor's is quoted beside the
/// sync run's wait for fragments.
pub(crate) async fn real_mix(
    ctx: &Ctx,
    config: &Path,
    floors: &[String],
) -> Result<RealMix, BenchError> {
    let base = RunConfig::load(config).map_err(|source| BenchError::Config {
        path: config.to_path_buf(),
        source,
    })?;
    let mut runs: Vec<(Mode, Outcome)> = Vec::new();
    for mode in [Mode::Sync, Mode::Async] {
        let mut cfg = base.clone();
        cfg.run.mode = mode;
        let name = format!("real-mix-{mode:?}").to_lowercase();
        runs.push((
            mode,
            run(ctx, &name, cfg, false, Duration::from_millis(500)).await?,
        ));
    }
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get()) as f64;
    let mut md = format!(
        "\n## Realistic-plant run\n\nSeed 0 of `{}` (3 actors; the realistic plant, the \"mix\" tasks, \
         action repeat 5, minibatch 512), trained without evaluation. The work floor is the CPU \
         time all its processes used, spread over {cores:.0} cores without an idle moment: no \
         overlap of collection and update can train faster than that.\n\n\
         | mode | training s | updates | env steps | CPU (all processes) | work floor s | vs floor |\n\
         |---|---|---|---|---|---|---|\n",
        config.display()
    );
    for (mode, o) in &runs {
        let floor = o.train_s * o.cpu_pct / 100.0 / cores;
        md += &format!(
            "| {mode:?} | {:.2} | {} | {} | {:.0} % | {floor:.2} | {:.2}× |\n",
            o.train_s,
            o.updates,
            o.env_steps,
            o.cpu_pct,
            o.train_s / floor
        );
    }
    for (mode, o) in &runs {
        md += &format!("\nWhere the {mode:?} run's learner time goes:\n\n");
        md += &breakdown_rows(&o.summary);
    }
    let (sync, asy) = (&runs[0].1, &runs[1].1);
    if let Some(floor) = collection_floor_s(floors) {
        let wait = sync.summary["breakdown"]["wait_s"]
            .as_f64()
            .unwrap_or(f64::NAN);
        md += &format!(
            "\nThe sync run waited {wait:.2} s for its fragments; their collection on two cores \
             at the rollout floor (policy forward + plant steps, `rollout_floor`) takes \
             {floor:.2} s: {:.2}× the floor.\n",
            wait / floor
        );
    }
    let work_floor = |o: &Outcome| o.train_s * o.cpu_pct / 100.0 / cores;
    let targets = format!(
        "| 19. real-mix seed trains in ≤ {TARGET_S:.0} s | sync {:.2} s; its work floor {:.2} s | {} |\n\
         | 19. async faster than sync on real-mix | {:.2} s vs {:.2} s; async's work floor {:.2} s | {} |\n",
        sync.train_s,
        work_floor(sync),
        met(sync.train_s <= TARGET_S),
        asy.train_s,
        sync.train_s,
        work_floor(asy),
        met(asy.train_s < sync.train_s),
    );
    Ok(RealMix {
        markdown: md,
        targets,
    })
}

/// The real-mix run's collection time at the rollout floor, s, from `rollout_floor`'s line
/// "floors: rollout, real-mix: the run's … take A s of collection on two cores at this rate,
/// B s at the floor" (`actor/benches/rollout_floor.rs`): B.
fn collection_floor_s(floors: &[String]) -> Option<f64> {
    floors_figure(
        floors,
        "rollout, real-mix: the run's",
        ", ",
        " s at the floor",
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_collection_floor_from_rollout_floors_line() {
        let lines = [
            "floors: rollout, paper: the run's 40 updates × 3 actors × 2048 decisions take \
             0.14 s of collection on two cores at this rate, 0.11 s at the floor",
            "floors: rollout, real-mix: the run's 977 updates × 3 actors × 2048 decisions take \
             9.54 s of collection on two cores at this rate, 8.89 s at the floor",
        ]
        .map(String::from);
        assert_eq!(collection_floor_s(&lines), Some(8.89));
        assert_eq!(collection_floor_s(&lines[..1]), None);
    }
}
