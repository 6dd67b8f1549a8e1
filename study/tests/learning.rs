//! The learning result (SPEC 2 settings, in-process, seed 0): PPO must lower ISE and ITSE by at
//! least 40 % against the baseline on each evaluation trajectory, and train the way SPEC 4
//! reports for SB3 (never deviates or times out, explained variance ~0.97–0.99, std ~0.9).
//!
//! Training is a single step-response task and the evaluation tracks three smooth trajectories
//! it never saw, so the outcome varies a lot with the seed: over seeds 0–99, 62 meet the 40 %
//! criterion on all three trajectories (seed 0: −57.1 / −59.6 / −66.8 % ISE;
//! `quadgain-train-inproc --quiet --seeds $(seq -s, 0 99)`). Runs are bit-for-bit
//! deterministic on one machine and on any x86-64 CPU with FMA (matrixmultiply's AVX2+FMA and
//! AVX-512 kernels give identical tables over seeds 0–99: `deploy/kernels.sh`); a CPU without
//! FMA rounds differently and draws another trajectory (seed 0 there: −64.1 % worst) — which
//! is why the second test judges ten seeds together. How much one rounding matters, measured by
//! moving one initial weight by one ulp (`cargo run --release -p quadgain-learner --example
//! rounding_lottery -- 0 20`): 17 of 20 such variants of seed 0 still pass, so on such a CPU
//! the seed-0 test would fail about one time in seven. The ten-seed test holds on both: seeds
//! 0–9 give −47.4 % / −48.4 % with 7 passing on the AVX kernel (`deploy/kernels.sh
//! "$(seq -s, 0 9)"`), and each of the ten blocks of ten in seeds 0–99 clears its bounds on
//! either kernel (the same command for 10–19 … 90–99).

use quadgain_evaluation::PAPER_REDUCTION_PCT;
use quadgain_learner::PpoConfig;
use quadgain_study::seed_study::{for_each_seed, summarise, train_and_evaluate};

#[test]
fn seed_0_lowers_ise_and_itse_by_40_percent_on_every_trajectory() {
    let mut last = None;
    let config = PpoConfig {
        seed: 0,
        ..PpoConfig::default()
    };
    let (trainer, result) =
        train_and_evaluate(config, 2, |log| last = Some(*log)).expect("SPEC defaults are valid");
    let last = last.expect("40 updates ran");
    assert_eq!(last.update, 40);
    assert_eq!(trainer.env_steps(), 245_760);

    assert_eq!(
        (result.deviations, result.timeouts),
        (0, 0),
        "training left the envelope"
    );
    let successes = trainer.stats().total().successes;
    assert!(successes > 1000, "{successes} successful episodes");
    let (ev, std) = (last.train.explained_variance, last.train.std);
    assert!(ev > 0.95, "final explained variance {ev}");
    assert!((0.8..0.98).contains(&std), "final policy std {std}");

    let report = &result.report;
    assert_eq!(report.trajectories.len(), 3);
    for t in &report.trajectories {
        println!(
            "seed 0 {:13} ISE {:.4} vs {:.4} ({:+.1} %), ITSE {:.4} vs {:.4} ({:+.1} %)",
            t.name,
            t.ise,
            t.baseline_ise,
            t.ise_change_pct,
            t.itse,
            t.baseline_itse,
            t.itse_change_pct
        );
    }
    assert!(
        report.meets_paper_criterion(),
        "worst ΔISE or ΔITSE {:.1} % (need ≤ −{PAPER_REDUCTION_PCT} % on every trajectory)",
        report.worst_change_pct()
    );
}

/// Seeds 0–9 judged together, so that the test guards the distribution of results rather than
/// one draw (which another CPU's rounding changes): the mean ΔISE and the mean ΔITSE over the
/// ten seeds and three trajectories must be ≤ −30 %, at least 2 of the 10 seeds must meet the
/// paper's criterion, and no seed's training may deviate or time out.
///
/// Measured here (`quadgain-train-inproc --quiet --seeds $(seq -s, 0 99)`, blocks of ten
/// seeds): seeds 0–9 give −45.7 % / −46.5 % with 5 passing; the ten blocks 0–9 … 90–99 give
/// mean ΔISE −35.2 … −52.8 % and 3 … 9 passing, so a sound implementation clears the bounds
/// with room. Shown to fail: with a learning rate of 1e-7 (no learning) the ten seeds give
/// 0.0 % and 0 passing. It is a guard on learning as a whole, not on the exact math: training
/// through terminations (GAE without its termination mask) still passed it (−50.3 %, 7 of 10),
/// and so did a learning rate of 3e-5 (−56.4 %, 10 of 10) — those are `gae.rs`'s hand-worked
/// tests' and the config's business.
#[test]
fn ten_seeds_lower_ise_and_itse_by_30_percent_on_average() {
    let seeds: Vec<u64> = (0..10).collect();
    let rows = for_each_seed(&seeds, 2, |seed| {
        let config = PpoConfig {
            seed,
            ..PpoConfig::default()
        };
        train_and_evaluate(config, 1, |_| {})
            .expect("SPEC defaults are valid")
            .1
    });
    assert_eq!(rows.len(), 10);
    for r in &rows {
        let t = &r.report.trajectories;
        println!(
            "seed {}: ΔISE {:+.1} / {:+.1} / {:+.1} %, {} deviations, {} time-outs",
            r.seed,
            t[0].ise_change_pct,
            t[1].ise_change_pct,
            t[2].ise_change_pct,
            r.deviations,
            r.timeouts
        );
    }
    let s = summarise(&rows);
    print!("{s}");
    assert_eq!(s.failed_training_episodes, 0, "training left the envelope");
    let (ise, itse) = (s.mean_ise_change_pct, s.mean_itse_change_pct);
    assert!(
        ise <= -30.0 && itse <= -30.0,
        "mean ΔISE {ise:.1} %, mean ΔITSE {itse:.1} % (need ≤ −30 %)"
    );
    assert!(
        s.passing.len() >= 2,
        "{} of 10 seeds meet the 40 % criterion (need ≥ 2)",
        s.passing.len()
    );
}
