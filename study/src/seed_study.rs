//! Seed studies: train many seeds in parallel and judge the learning result as a distribution.
//!
//! One PPO run on SPEC's single step-response task, evaluated on three trajectories it never
//! saw, is one draw from a wide distribution (over seeds 0–99, 62 meet the paper's criterion).
//! This module trains seeds side by side ([`for_each_seed`], [`train_and_evaluate`]) and
//! summarises them ([`summarise`]): the pass rate with its Wilson interval, the spread per
//! trajectory, whether the training reward predicts the evaluation, and how typical SPEC 4's
//! three Stable-Baselines3 seeds are of the distribution measured here ([`Sb3Typicality`]).

use std::fmt;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use quadgain_evaluation::{EvalReport, PAPER_REDUCTION_PCT, evaluate};
use quadgain_mdp::{QuadParams, Task};
use serde::Serialize;

use crate::inproc::{InprocTrainer, UpdateLog};
use quadgain_evaluation::PolicyController;
use quadgain_learner::config::{ConfigError, PpoConfig};
use quadgain_learner::ppo::Ppo;

/// SPEC 4: Stable-Baselines3's ΔISE, %, for seeds 0, 1, 2 (rows) on waypoints, circle and
/// figure_eight (columns).
pub const SB3_ISE_CHANGE_PCT: [[f64; 3]; 3] = [
    [-61.5, -63.8, -67.6],
    [-47.1, -49.8, -53.7],
    [-45.8, -45.2, -50.2],
];

/// One seed's training and evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct SeedResult {
    /// The seed trained.
    pub seed: u64,
    /// Training wall time, s.
    pub wall_s: f64,
    /// `rollout/ep_rew_mean` after the last update (NaN if no episode ended).
    pub final_reward: f64,
    /// Training episodes that ended by deviation.
    pub deviations: u64,
    /// Training episodes that ended by time-out.
    pub timeouts: u64,
    /// The deterministic evaluation of the final parameters (SPEC 1.5).
    pub report: EvalReport,
}

/// Runs `f` once per seed on up to `jobs` threads (each takes the next seed as it finishes
/// one); the results come back in the order of `seeds`. `jobs` is clamped to `1..=seeds.len()`.
pub fn for_each_seed<R: Send>(seeds: &[u64], jobs: usize, f: impl Fn(u64) -> R + Sync) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let done = Mutex::new(Vec::with_capacity(seeds.len()));
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, seeds.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&seed) = seeds.get(i) else {
                        break;
                    };
                    let r = f(seed);
                    done.lock()
                        .expect("no seed thread panics while holding the results lock")
                        .push((i, r));
                }
            });
        }
    });
    let mut done = done.into_inner().expect("every seed thread has finished");
    done.sort_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, r)| r).collect()
}

/// Trains `config` (its seed, SPEC's task and plant) to its step budget with `threads` cores
/// per update (1 or 2; the result does not depend on it), calling `on_update` after each
/// update, then evaluates the final parameters deterministically. Returns the trainer too, for
/// its checkpoint.
pub fn train_and_evaluate(
    config: PpoConfig,
    threads: usize,
    on_update: impl FnMut(&UpdateLog),
) -> Result<(InprocTrainer, SeedResult), ConfigError> {
    Ok(train_and_evaluate_from(
        Ppo::new(config)?,
        threads,
        on_update,
    ))
}

/// [`train_and_evaluate`] from a learner as it stands (e.g. [`Ppo::from_checkpoint`]), with
/// fresh environments and samplers ([`InprocTrainer::from_ppo`]).
pub fn train_and_evaluate_from(
    ppo: Ppo,
    threads: usize,
    mut on_update: impl FnMut(&UpdateLog),
) -> (InprocTrainer, SeedResult) {
    let seed = ppo.config().seed;
    let start = Instant::now();
    let mut trainer = InprocTrainer::from_ppo(ppo, QuadParams::default(), Task::training());
    trainer.set_threads(threads);
    let mut final_reward = f64::NAN;
    trainer.run(|log| {
        final_reward = log.ep_rew_mean.unwrap_or(f64::NAN);
        on_update(log);
    });
    let wall_s = start.elapsed().as_secs_f64();
    let mut ctrl = PolicyController::new(trainer.ppo().params().to_vec())
        .expect("the learner holds a full parameter vector");
    let report = evaluate(&mut ctrl, &QuadParams::default(), false);
    let total = trainer.stats().total();
    let result = SeedResult {
        seed,
        wall_s,
        final_reward,
        deviations: total.deviations.into(),
        timeouts: total.timeouts.into(),
        report,
    };
    (trainer, result)
}

/// ΔISE over the seeds on one trajectory, %.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrajectorySpread {
    /// The trajectory's name.
    pub name: String,
    /// Mean ΔISE.
    pub mean: f64,
    /// Median ΔISE (the upper median for an even count).
    pub median: f64,
    /// Largest (worst) ΔISE.
    pub worst: f64,
    /// Smallest (best) ΔISE.
    pub best: f64,
    /// Mean ΔITSE.
    pub mean_itse: f64,
}

/// How typical SPEC 4's three SB3 seeds are of a study's seeds, over every set of three of
/// them: the fraction whose mean ΔISE (3 seeds × 3 trajectories) is at least as good as SB3's
/// (−53.9 %), and the fraction whose nine ΔISE are all at least as good as SB3's worst
/// (−45.2 %). A small fraction (say < 1 %) would say the implementation learns worse than SB3;
/// a fraction of 10–50 % says SB3's reported seeds are an ordinary draw.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sb3Typicality {
    /// Sets of three seeds compared: C(n, 3).
    pub triples: u64,
    /// Fraction of them with mean ΔISE ≤ SB3's mean.
    pub mean_as_good: f64,
    /// Fraction of them with every ΔISE ≤ SB3's worst.
    pub all_as_good: f64,
}

/// What a study's seeds say together (serialised: `study.json`'s `summary`; NaN as `null`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StudySummary {
    /// Seeds in the study.
    pub seeds: usize,
    /// Seeds meeting the paper's criterion ([`EvalReport::meets_paper_criterion`]).
    pub passing: Vec<u64>,
    /// 95 % Wilson interval of the pass rate.
    pub pass_rate_95: (f64, f64),
    /// Per trajectory, in the table order.
    pub trajectories: Vec<TrajectorySpread>,
    /// The paper's criterion on the means over the seeds (SPEC 4's convention for SB3's ΔITSE):
    /// mean ΔISE and mean ΔITSE at least [`PAPER_REDUCTION_PCT`] below the baseline on every
    /// trajectory.
    pub mean_meets_paper_criterion: bool,
    /// Mean ΔISE over seeds and trajectories, %.
    pub mean_ise_change_pct: f64,
    /// Mean ΔITSE over seeds and trajectories, %.
    pub mean_itse_change_pct: f64,
    /// Training episodes that deviated or timed out, over all seeds.
    pub failed_training_episodes: u64,
    /// Range of the final training reward over the seeds.
    pub final_reward_range: (f64, f64),
    /// Pearson r of the final training reward with each seed's mean ΔISE (`None` with fewer than
    /// 3 seeds, a non-finite value or no spread).
    pub reward_vs_ise_r: Option<f64>,
    /// `None` with fewer than 3 seeds or trajectories other than SPEC's three.
    pub sb3: Option<Sb3Typicality>,
}

/// Summarises a study (any order of seeds; an empty one gives an empty summary).
pub fn summarise(rows: &[SeedResult]) -> StudySummary {
    let passing: Vec<u64> = rows
        .iter()
        .filter(|r| r.report.meets_paper_criterion())
        .map(|r| r.seed)
        .collect();
    // Every report holds evaluate's three trajectories; a shorter one limits the spread (no
    // panic on a hand-made row).
    let n_traj = rows
        .iter()
        .map(|r| r.report.trajectories.len())
        .min()
        .unwrap_or(0);
    let trajectories: Vec<TrajectorySpread> = (0..n_traj)
        .map(|k| {
            let mut v: Vec<f64> = rows
                .iter()
                .map(|r| r.report.trajectories[k].ise_change_pct)
                .collect();
            v.sort_by(f64::total_cmp);
            TrajectorySpread {
                name: rows[0].report.trajectories[k].name.clone(),
                mean: mean(&v),
                median: v[v.len() / 2],
                worst: v[v.len() - 1],
                best: v[0],
                mean_itse: mean(
                    &rows
                        .iter()
                        .map(|r| r.report.trajectories[k].itse_change_pct)
                        .collect::<Vec<_>>(),
                ),
            }
        })
        .collect();
    let mean_meets_paper_criterion = !trajectories.is_empty()
        && trajectories
            .iter()
            .all(|t| t.mean <= -PAPER_REDUCTION_PCT && t.mean_itse <= -PAPER_REDUCTION_PCT);
    let all = |f: fn(&quadgain_evaluation::TrajectoryScore) -> f64| {
        mean(
            &rows
                .iter()
                .flat_map(|r| r.report.trajectories.iter().map(f))
                .collect::<Vec<_>>(),
        )
    };
    let seed_mean_ise: Vec<f64> = rows
        .iter()
        .map(|r| {
            mean(
                &r.report
                    .trajectories
                    .iter()
                    .map(|t| t.ise_change_pct)
                    .collect::<Vec<_>>(),
            )
        })
        .collect();
    let rewards: Vec<f64> = rows.iter().map(|r| r.final_reward).collect();
    StudySummary {
        seeds: rows.len(),
        pass_rate_95: wilson_95(passing.len(), rows.len()),
        passing,
        trajectories,
        mean_meets_paper_criterion,
        mean_ise_change_pct: all(|t| t.ise_change_pct),
        mean_itse_change_pct: all(|t| t.itse_change_pct),
        failed_training_episodes: rows.iter().map(|r| r.deviations + r.timeouts).sum(),
        final_reward_range: (
            rewards.iter().copied().fold(f64::INFINITY, f64::min),
            rewards.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        ),
        reward_vs_ise_r: pearson(&rewards, &seed_mean_ise),
        sb3: sb3_typicality(rows),
    }
}

/// [`Sb3Typicality`] of `rows`, by enumerating every set of three seeds.
fn sb3_typicality(rows: &[SeedResult]) -> Option<Sb3Typicality> {
    let n = rows.len();
    if n < 3 || rows.iter().any(|r| r.report.trajectories.len() != 3) {
        return None;
    }
    let sb3 = SB3_ISE_CHANGE_PCT.as_flattened();
    let sb3_mean = mean(sb3);
    let sb3_worst = sb3.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let ise = |r: &SeedResult| -> Vec<f64> {
        r.report
            .trajectories
            .iter()
            .map(|t| t.ise_change_pct)
            .collect()
    };
    let sums: Vec<f64> = rows.iter().map(|r| ise(r).iter().sum()).collect();
    let good: Vec<bool> = rows
        .iter()
        .map(|r| ise(r).iter().all(|&c| c <= sb3_worst))
        .collect();
    let (mut triples, mut mean_as_good, mut all_as_good) = (0u64, 0u64, 0u64);
    for i in 0..n {
        for j in i + 1..n {
            for k in j + 1..n {
                triples += 1;
                // The tolerance absorbs the summation order only: SPEC's figures have 1 decimal.
                let m = (sums[i] + sums[j] + sums[k]) / 9.0;
                mean_as_good += u64::from(m <= sb3_mean + 1e-9);
                all_as_good += u64::from(good[i] && good[j] && good[k]);
            }
        }
    }
    Some(Sb3Typicality {
        triples,
        mean_as_good: mean_as_good as f64 / triples as f64,
        all_as_good: all_as_good as f64 / triples as f64,
    })
}

impl fmt::Display for StudySummary {
    /// The summary as `quadgain-train-inproc` prints it under the table.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (lo, hi) = self.pass_rate_95;
        writeln!(
            f,
            "{} of {} seeds lower ISE and ITSE by >= 40 % on every trajectory (95 % Wilson \
             interval {:.0}-{:.0} %; passing: {:?})",
            self.passing.len(),
            self.seeds,
            100.0 * lo,
            100.0 * hi,
            self.passing
        )?;
        for t in &self.trajectories {
            writeln!(
                f,
                "{:<13} ΔISE mean {:+.1} %, median {:+.1} %, worst {:+.1} %, best {:+.1} %; ΔITSE \
                 mean {:+.1} %",
                t.name, t.mean, t.median, t.worst, t.best, t.mean_itse
            )?;
        }
        writeln!(
            f,
            "the means over the seeds {} ISE and ITSE by >= 40 % on every trajectory",
            if self.mean_meets_paper_criterion {
                "lower"
            } else {
                "do not lower"
            }
        )?;
        writeln!(
            f,
            "mean over seeds and trajectories: ΔISE {:+.1} %, ΔITSE {:+.1} %; training episodes \
             that deviated or timed out: {}",
            self.mean_ise_change_pct, self.mean_itse_change_pct, self.failed_training_episodes
        )?;
        if let Some(r) = self.reward_vs_ise_r {
            writeln!(
                f,
                "final training reward ({:.2} to {:.2}) vs mean ΔISE over the trajectories: \
                 Pearson r = {r:+.2}",
                self.final_reward_range.0, self.final_reward_range.1
            )?;
        }
        if let Some(s) = self.sb3 {
            writeln!(
                f,
                "SPEC 4's SB3 seeds 0-2 against these seeds, over all {} sets of three: {:.1} % \
                 have a mean ΔISE as good (<= -53.9 %), {:.1} % have all nine ΔISE as good as \
                 SB3's worst (<= -45.2 %)",
                s.triples,
                100.0 * s.mean_as_good,
                100.0 * s.all_as_good
            )?;
        }
        Ok(())
    }
}

/// Arithmetic mean; NaN for an empty slice.
fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// 95 % Wilson score interval of a proportion of `k` in `n` (z = 1.96); `(0, 1)` for `n = 0`.
pub fn wilson_95(k: usize, n: usize) -> (f64, f64) {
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
pub fn pearson(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len();
    if n < 3 || y.len() != n || x.iter().chain(y).any(|v| !v.is_finite()) {
        return None;
    }
    let (mx, my) = (mean(x), mean(y));
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadgain_evaluation::TrajectoryScore;

    /// A seed whose ΔISE on the three trajectories is `ise` (ΔITSE 1 point better) and whose
    /// final training reward is `reward`.
    fn row(seed: u64, ise: [f64; 3], reward: f64) -> SeedResult {
        let names = ["waypoints", "circle", "figure_eight"];
        SeedResult {
            seed,
            wall_s: 1.0,
            final_reward: reward,
            deviations: 0,
            timeouts: seed % 2,
            report: EvalReport {
                controller: "policy".into(),
                trajectories: ise
                    .iter()
                    .zip(names)
                    .map(|(&c, name)| TrajectoryScore {
                        name: name.into(),
                        steps: 1,
                        ise: 1.0,
                        itse: 1.0,
                        baseline_ise: 1.0,
                        baseline_itse: 1.0,
                        ise_change_pct: c,
                        itse_change_pct: c - 1.0,
                        trace: None,
                    })
                    .collect(),
                safety: None,
            },
        }
    }

    #[test]
    fn the_summary_matches_a_hand_worked_study() {
        // Seed means: a −70, b −50, c −54.667 (one trajectory at −44), d −40.
        let rows = [
            row(0, [-70.0, -70.0, -70.0], 11.0),
            row(1, [-50.0, -50.0, -50.0], 12.0),
            row(2, [-60.0, -60.0, -44.0], 13.0),
            row(3, [-40.0, -40.0, -40.0], 14.0),
        ];
        let s = summarise(&rows);
        assert_eq!(s.seeds, 4);
        // Passing needs ISE and ITSE ≤ −40 everywhere: a, b; c has −44 (ITSE −45) so it passes
        // too; d's ISE is exactly −40 (passes) and its ITSE −41.
        assert_eq!(s.passing, vec![0, 1, 2, 3]);
        let w = &s.trajectories[2];
        assert_eq!(w.name, "figure_eight");
        // figure_eight: −70, −50, −44, −40 → mean −51, upper median −44.
        assert_eq!(
            (w.mean, w.median, w.worst, w.best),
            (-51.0, -44.0, -40.0, -70.0)
        );
        assert_eq!(w.mean_itse, -52.0);
        // Means per trajectory: waypoints and circle −55, figure_eight −51: all ≤ −40.
        assert!(s.mean_meets_paper_criterion);
        // Mean over 12 values: (−210 − 150 − 164 − 120) / 12 = −53.667; ITSE 1 point lower.
        assert!((s.mean_ise_change_pct + 644.0 / 12.0).abs() < 1e-12);
        assert!((s.mean_itse_change_pct + 656.0 / 12.0).abs() < 1e-12);
        assert_eq!(s.failed_training_episodes, 2);
        assert_eq!(s.final_reward_range, (11.0, 14.0));
        // Triples: abc −58.22 (as good as −53.86), abd −53.33, acd −54.89 (as good), bcd
        // −48.22 → 2 of 4. All nine ≤ −45.2 needs three of {a, b}: none.
        let sb3 = s.sb3.expect("4 seeds × 3 trajectories");
        assert_eq!(sb3.triples, 4);
        assert_eq!((sb3.mean_as_good, sb3.all_as_good), (0.5, 0.0));
        let text = s.to_string();
        assert!(text.starts_with("4 of 4 seeds"), "{text}");
        assert!(text.contains("the means over the seeds lower"), "{text}");
        // Seed d's waypoints at +20 puts the waypoints mean at exactly −40 (ITSE −41): still
        // met; at +24, −39: not.
        let mut moved = rows.clone();
        moved[3].report.trajectories[0].ise_change_pct = 20.0;
        moved[3].report.trajectories[0].itse_change_pct = 19.0;
        assert!(summarise(&moved).mean_meets_paper_criterion);
        moved[3].report.trajectories[0].ise_change_pct = 24.0;
        let s = summarise(&moved);
        assert!(!s.mean_meets_paper_criterion);
        assert!(s.to_string().contains("do not lower"));
        assert!(text.contains("50.0 % have a mean ΔISE as good"), "{text}");
    }

    #[test]
    fn sb3_s_own_seeds_are_as_good_as_themselves() {
        // The three SB3 rows against themselves: one triple, as good on both counts.
        let rows: Vec<SeedResult> = SB3_ISE_CHANGE_PCT
            .iter()
            .enumerate()
            .map(|(i, &ise)| row(i as u64, ise, 1.0 + i as f64))
            .collect();
        let sb3 = summarise(&rows).sb3.expect("3 seeds");
        assert_eq!(
            (sb3.triples, sb3.mean_as_good, sb3.all_as_good),
            (1, 1.0, 1.0)
        );
        // One seed a point worse on every trajectory: the mean, −53.86 + 1/3 = −53.52, is no
        // longer as good, while every ΔISE is still ≤ −45.2.
        let mut worse = rows.clone();
        for t in &mut worse[1].report.trajectories {
            t.ise_change_pct += 1.0;
        }
        let sb3 = summarise(&worse).sb3.expect("3 seeds");
        assert_eq!((sb3.mean_as_good, sb3.all_as_good), (0.0, 1.0));
        assert_eq!(summarise(&rows[..2]).sb3, None);
    }

    #[test]
    fn an_empty_study_summarises_to_nothing() {
        let s = summarise(&[]);
        assert_eq!((s.seeds, s.passing.len(), s.trajectories.len()), (0, 0, 0));
        assert_eq!((s.reward_vs_ise_r, s.sb3), (None, None));
        assert!(!s.mean_meets_paper_criterion);
        // A report with fewer trajectories limits the spread instead of panicking.
        let mut short = row(1, [-50.0, -50.0, -50.0], 1.0);
        short.report.trajectories.pop();
        let s = summarise(&[row(0, [-60.0, -60.0, -60.0], 1.0), short]);
        assert_eq!(s.trajectories.len(), 2);
        assert_eq!(s.trajectories[1].mean, -55.0);
        assert_eq!(s.sb3, None);
    }

    #[test]
    fn seeds_run_on_several_threads_come_back_in_their_order() {
        let seeds = [5, 3, 9, 1, 7];
        for jobs in [0, 1, 2, 8] {
            assert_eq!(
                for_each_seed(&seeds, jobs, |s| s * 10),
                vec![50, 30, 90, 10, 70]
            );
        }
        assert!(for_each_seed(&[], 2, |s| s).is_empty());
    }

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
