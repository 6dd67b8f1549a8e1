//! The learning result (SPEC 2 settings, in-process, seed 0): PPO must lower ISE and ITSE by at
//! least 40 % against the baseline on each evaluation trajectory, and train the way SPEC 4
//! reports for SB3 (never deviates or times out, explained variance ~0.97–0.99, std ~0.9).
//!
//! Training is a single step-response task and the evaluation tracks three smooth trajectories
//! it never saw, so the outcome varies a lot with the seed: over seeds 0–23, 16 meet the 40 %
//! criterion on all three trajectories (seed 0: −49 / −47 / −50 % ISE). Runs are bit-for-bit
//! deterministic on one machine; a CPU with other SIMD kernels (matrixmultiply picks
//! AVX-512 / AVX2 / SSE at run time) rounds differently and draws another trajectory.

use quadgain_actor::{QuadParams, evaluate};
use quadgain_learner::{InprocTrainer, PolicyController, PpoConfig};

#[test]
fn seed_0_lowers_ise_and_itse_by_40_percent_on_every_trajectory() {
    let mut trainer = InprocTrainer::new(PpoConfig {
        seed: 0,
        ..PpoConfig::default()
    })
    .expect("SPEC defaults are valid");
    let mut last = None;
    trainer.run(|log| last = Some(*log));
    let last = last.expect("40 updates ran");
    assert_eq!(last.update, 40);
    assert_eq!(trainer.env_steps(), 245_760);

    let total = trainer.stats().total();
    assert_eq!(
        (total.deviations, total.timeouts),
        (0, 0),
        "training left the envelope"
    );
    assert!(
        total.successes > 1000,
        "{} successful episodes",
        total.successes
    );
    let (ev, std) = (last.train.explained_variance, last.train.std);
    assert!(ev > 0.95, "final explained variance {ev}");
    assert!((0.8..0.98).contains(&std), "final policy std {std}");

    let mut ctrl = PolicyController::new(trainer.ppo().params().to_vec())
        .expect("the learner holds a full parameter vector");
    let report = evaluate(&mut ctrl, &QuadParams::default(), false);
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
    for t in &report.trajectories {
        assert!(
            t.ise_change_pct <= -40.0 && t.itse_change_pct <= -40.0,
            "{}: ΔISE {:.1} %, ΔITSE {:.1} % (need ≤ −40 %)",
            t.name,
            t.ise_change_pct,
            t.itse_change_pct
        );
    }
}
