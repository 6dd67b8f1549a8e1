//! The learning result (SPEC 2 settings, in-process, seed 0): PPO must lower ISE and ITSE by at
//! least 40 % against the baseline on each evaluation trajectory, and train the way SPEC 4
//! reports for SB3 (never deviates or times out, explained variance ~0.97–0.99, std ~0.9).
//!
//! Training is a single step-response task and the evaluation tracks three smooth trajectories
//! it never saw, so the outcome varies a lot with the seed: over seeds 0–99, 62 meet the 40 %
//! criterion on all three trajectories (seed 0: −57.1 / −59.6 / −66.8 % ISE;
//! `quadgain-train-inproc --quiet --seeds $(seq -s, 0 99)`). Runs are bit-for-bit
//! deterministic on one machine; a CPU with other SIMD kernels (matrixmultiply picks
//! AVX-512 / AVX2 / SSE at run time) rounds differently and draws another trajectory — which is
//! why the second test judges ten seeds together.

use quadgain_actor::{EvalReport, QuadParams, evaluate};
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

/// Train `seed` with SPEC's settings on one thread; the episode outcomes and the evaluation.
fn train_and_evaluate(seed: u64) -> (u32, u32, EvalReport) {
    let mut trainer = InprocTrainer::new(PpoConfig {
        seed,
        ..PpoConfig::default()
    })
    .expect("SPEC defaults are valid");
    trainer.set_threads(1);
    trainer.run(|_| {});
    let total = trainer.stats().total();
    let mut ctrl = PolicyController::new(trainer.ppo().params().to_vec())
        .expect("the learner holds a full parameter vector");
    let report = evaluate(&mut ctrl, &QuadParams::default(), false);
    (total.deviations, total.timeouts, report)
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
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for worker in 0..2 {
            let (seeds, results) = (&seeds, &results);
            scope.spawn(move || {
                for &seed in seeds.iter().skip(worker).step_by(2) {
                    let r = train_and_evaluate(seed);
                    results
                        .lock()
                        .expect("no worker panics while holding the lock")
                        .push((seed, r));
                }
            });
        }
    });
    let mut results = results.into_inner().expect("both workers finished");
    results.sort_by_key(|(seed, _)| *seed);
    assert_eq!(results.len(), 10);
    let (mut ise, mut itse, mut n, mut passing) = (0.0, 0.0, 0.0, 0);
    for (seed, (deviations, timeouts, report)) in &results {
        assert_eq!(
            (*deviations, *timeouts),
            (0, 0),
            "seed {seed}: training left the envelope"
        );
        let t = &report.trajectories;
        println!(
            "seed {seed}: ΔISE {:+.1} / {:+.1} / {:+.1} %",
            t[0].ise_change_pct, t[1].ise_change_pct, t[2].ise_change_pct
        );
        for t in t {
            ise += t.ise_change_pct;
            itse += t.itse_change_pct;
            n += 1.0;
        }
        if t.iter()
            .all(|t| t.ise_change_pct <= -40.0 && t.itse_change_pct <= -40.0)
        {
            passing += 1;
        }
    }
    let (ise, itse) = (ise / n, itse / n);
    println!("mean ΔISE {ise:+.1} %, mean ΔITSE {itse:+.1} %, {passing} of 10 pass");
    assert!(
        ise <= -30.0 && itse <= -30.0,
        "mean ΔISE {ise:.1} %, mean ΔITSE {itse:.1} % (need ≤ −30 %)"
    );
    assert!(
        passing >= 2,
        "{passing} of 10 seeds meet the 40 % criterion (need ≥ 2)"
    );
}
