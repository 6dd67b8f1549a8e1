//! The bench's realistic-plant section: one seed of a real-mix configuration trained in sync
//! and in async mode (alternated pairs), with the time breakdown of the first pair, beside the
//! floor each run's CPU work sets.

use std::path::Path;
use std::time::Duration;

use quadgain_learner::run_config::{Mode, RunConfig};

use super::BenchError;
use super::measure::{Ctx, Outcome, run};
use super::table::{breakdown_rows, figure_list, floors_figure, median, met};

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
/// async mode, `pairs` times, without evaluation. The targets judge the median of each mode's
/// runs: on this VM one run's time moves by up to ~15 % from one minute to the next, more than
/// async's margin over sync can be.
///
/// `floors` are the `floors:` lines bench.sh passed: the rollout floor's is quoted beside the
/// sync run's wait for fragments.
pub(crate) async fn real_mix(
    ctx: &Ctx,
    config: &Path,
    pairs: usize,
    floors: &[String],
) -> Result<RealMix, BenchError> {
    let base = RunConfig::load(config).map_err(|source| BenchError::Config {
        path: config.to_path_buf(),
        source,
    })?;
    let mut runs: Vec<(Mode, Outcome)> = Vec::new();
    for pair in 0..pairs {
        for mode in [Mode::Sync, Mode::Async] {
            let mut cfg = base.clone();
            cfg.run.mode = mode;
            let name = format!("real-mix-{mode:?}-{pair}").to_lowercase();
            runs.push((
                mode,
                run(ctx, &name, cfg, false, Duration::from_millis(500)).await?,
            ));
        }
    }
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get()) as f64;
    let mut md = format!(
        "\n## Realistic-plant run\n\nSeed 0 of `{}` (3 actors; the realistic plant, the \"mix\" tasks, \
         action repeat 5, minibatch 512), trained without evaluation. The work floor is the CPU \
         time all its processes used, spread over {cores:.0} cores without an idle moment: no \
         overlap of collection and update can train faster than that. {pairs} alternated \
         sync / async pair(s), in the order run.\n\n\
         | mode | training s | updates | env steps | CPU (all processes) | work floor s | vs floor |\n\
         |---|---|---|---|---|---|---|\n",
        config.display()
    );
    let work_floor = |o: &Outcome| o.train_s * o.cpu_pct / 100.0 / cores;
    for (mode, o) in &runs {
        let floor = work_floor(o);
        md += &format!(
            "| {mode:?} | {:.2} | {} | {} | {:.0} % | {floor:.2} | {:.2}× |\n",
            o.train_s,
            o.updates,
            o.env_steps,
            o.cpu_pct,
            o.train_s / floor
        );
    }
    for (mode, o) in &runs[..2] {
        md += &format!("\nWhere the first {mode:?} run's learner time goes:\n\n");
        md += &breakdown_rows(&o.summary);
    }
    let sync = &runs[0].1;
    if let Some(floor) = collection_floor_s(floors) {
        let wait = sync.summary["breakdown"]["wait_s"]
            .as_f64()
            .unwrap_or(f64::NAN);
        md += &format!(
            "\nThe first sync run waited {wait:.2} s for its fragments; their collection on two cores \
             at the rollout floor (policy forward + plant steps, `rollout_floor`) takes \
             {floor:.2} s: {:.2}× the floor.\n",
            wait / floor
        );
    }
    let of = |m: Mode, f: &dyn Fn(&Outcome) -> f64| -> Vec<f64> {
        runs.iter()
            .filter(|(mode, _)| *mode == m)
            .map(|(_, o)| f(o))
            .collect()
    };
    let targets = target_rows(
        &of(Mode::Sync, &|o| o.train_s),
        &of(Mode::Async, &|o| o.train_s),
        median(of(Mode::Sync, &work_floor)),
        median(of(Mode::Async, &work_floor)),
    );
    Ok(RealMix {
        markdown: md,
        targets,
    })
}

/// The two rows of the targets table from each mode's training times, s (one per pair, in
/// order), and the medians of their work floors, s: the medians are judged.
fn target_rows(sync_s: &[f64], async_s: &[f64], sync_floor_s: f64, async_floor_s: f64) -> String {
    let cell = |times: &[f64]| match times {
        [one] => format!("{one:.2} s"),
        _ => format!(
            "median {:.2} s ({})",
            median(times.to_vec()),
            figure_list(times, 2)
        ),
    };
    let (sync_m, async_m) = (median(sync_s.to_vec()), median(async_s.to_vec()));
    format!(
        "| 19. real-mix seed trains in ≤ {TARGET_S:.0} s | sync {}; its work floor {sync_floor_s:.2} s | {} |\n\
         | 19. async faster than sync on real-mix | async {} vs sync {}; async's work floor {async_floor_s:.2} s | {} |\n",
        cell(sync_s),
        met(sync_m <= TARGET_S),
        cell(async_s),
        cell(sync_s),
        met(async_m < sync_m),
    )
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
    fn the_targets_judge_the_medians_of_the_pairs() {
        // Async is slower in the first pair and faster in the other two: its median wins.
        let rows = target_rows(&[50.0, 60.0, 55.0], &[51.0, 52.0, 54.0], 47.0, 48.5);
        assert_eq!(
            rows,
            "| 19. real-mix seed trains in ≤ 35 s | sync median 55.00 s (50.00, 60.00, 55.00); \
             its work floor 47.00 s | **missed** |\n\
             | 19. async faster than sync on real-mix | async median 52.00 s (51.00, 52.00, \
             54.00) vs sync median 55.00 s (50.00, 60.00, 55.00); async's work floor 48.50 s | \
             met |\n"
        );
        let one = target_rows(&[34.0], &[36.0], 33.0, 34.0);
        assert!(
            one.contains("sync 34.00 s; its work floor 33.00 s | met |"),
            "{one}"
        );
        assert!(one.contains("async 36.00 s vs sync 34.00 s;"), "{one}");
        assert!(one.ends_with("| **missed** |\n"), "{one}");
    }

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
