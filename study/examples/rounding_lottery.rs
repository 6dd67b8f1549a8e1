//! How much of one seed's learning result is decided by rounding: trains a seed with SPEC's
//! settings once as is and then with one initial weight moved by one f32 ulp (a relative change
//! of ~1e-7, the size of one rounding difference), for several weights, and tabulates the
//! evaluations.
//!
//! `cargo run --release --example rounding_lottery -- [SEED] [VARIANTS]`
//! (defaults: seed 1, 20 variants; the weights moved are `policy.w1[0..VARIANTS]`). The
//! unperturbed run must reproduce `quadgain-train-inproc --seeds SEED` bit for bit: the example
//! checks it against a fresh trainer before it reports anything.

use anyhow::{Context, Result, bail};
use quadgain_evaluation::{EvalReport, PAPER_REDUCTION_PCT};
use quadgain_learner::{Ppo, PpoConfig};
use quadgain_protocol::layout::LAYOUT;
use quadgain_study::seed_study::{for_each_seed, train_and_evaluate, train_and_evaluate_from};

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let seed: u64 = args
        .next()
        .map_or(Ok(1), |s| s.parse())
        .context("SEED: an integer")?;
    let variants: usize = args
        .next()
        .map_or(Ok(20), |s| s.parse())
        .context("VARIANTS: an integer")?;
    let w1 = LAYOUT.policy.w1;
    if !(1..=w1.len()).contains(&variants) {
        bail!(
            "VARIANTS = {variants} is out of range: allowed 1..={}",
            w1.len()
        );
    }
    let config = PpoConfig {
        seed,
        ..PpoConfig::default()
    };
    let start = Ppo::new(config.clone())?.checkpoint(0);

    // Variant 0 is the seed as is; variant k moves policy.w1[k - 1] one ulp away from zero.
    let jobs = std::thread::available_parallelism().map_or(1, |n| n.get());
    let ids: Vec<u64> = (0..=variants as u64).collect();
    let runs = for_each_seed(&ids, jobs, |k| -> Result<(Option<f32>, EvalReport)> {
        let mut ckpt = start.clone();
        let moved = (k > 0).then(|| {
            let p = &mut ckpt.params[w1.offset + k as usize - 1];
            *p = f32::from_bits(p.to_bits() + 1);
            *p
        });
        let ppo = Ppo::from_checkpoint(&ckpt)?;
        Ok((moved, train_and_evaluate_from(ppo, 1, |_| {}).1.report))
    })
    .into_iter()
    .collect::<Result<Vec<_>>>()?;

    // The unperturbed variant is the seed itself, as every other tool trains it.
    let (_, reference) = train_and_evaluate(config, 2, |_| {})?;
    if reference.report != runs[0].1 {
        bail!("the unperturbed run differs from seed {seed} trained afresh");
    }

    println!(
        "seed {seed}, SPEC 2 settings; ΔISE / ΔITSE % per trajectory (waypoints, circle, figure_eight)\n"
    );
    println!("| variant | weight moved by 1 ulp | ΔISE | ΔITSE | worst | meets 40 % |");
    println!("|---|---|---|---|---|---|");
    let mut worst = Vec::new();
    for (k, (moved, report)) in runs.iter().enumerate() {
        let w = report.worst_change_pct();
        worst.push(w);
        let what = moved.map_or("none (the seed as is)".to_string(), |v| {
            format!("policy.w1[{}] → {v:e}", k - 1)
        });
        let t = &report.trajectories;
        println!(
            "| {k} | {what} | {:+.1} / {:+.1} / {:+.1} | {:+.1} / {:+.1} / {:+.1} | {w:+.1} | {} |",
            t[0].ise_change_pct,
            t[1].ise_change_pct,
            t[2].ise_change_pct,
            t[0].itse_change_pct,
            t[1].itse_change_pct,
            t[2].itse_change_pct,
            if report.meets_paper_criterion() {
                "yes"
            } else {
                "no"
            }
        );
    }
    let perturbed = &worst[1..];
    let passing = perturbed
        .iter()
        .filter(|&&w| w <= -PAPER_REDUCTION_PCT)
        .count();
    let mut sorted = perturbed.to_vec();
    sorted.sort_by(f64::total_cmp);
    println!(
        "\n{passing} of {} one-ulp variants meet the criterion; their worst change ranges {:+.1} \
         … {:+.1} % (median {:+.1} %), the seed as is {:+.1} %",
        perturbed.len(),
        sorted[0],
        sorted[sorted.len() - 1],
        sorted[sorted.len() / 2],
        worst[0]
    );
    Ok(())
}
