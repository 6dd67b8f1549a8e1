//! The bench's live-evaluator section: the sync paper run without and with `--live-eval`,
//! alternated, and what the follower scored.

use std::time::Duration;

use quadgain_learner::run_config::RunConfig;
use quadgain_protocol::run_dir::RunDir;

use super::BenchError;
use super::interval::interval_after;
use super::measure::{Ctx, run_with};
use super::table::{figure_list, median};

/// What [`live_eval_overhead`] measured.
pub(crate) struct LiveEval {
    /// The report's section.
    pub text: String,
    /// Median training time with the live evaluator over median without.
    pub ratio: f64,
    /// The ratio's 95 % bootstrap interval as written after it ([`interval_after`]; empty for
    /// one pair).
    pub interval: String,
    /// Training times of the runs without it, s: sync paper runs like the report's own.
    pub without_s: Vec<f64>,
}

/// The live evaluator's section of the report, and the ratio of the median training times
/// with / without it: the sync paper run without and with `--live-eval`, alternated `pairs`
/// times in this run, so both see the same machine (training wall times, their ratio, and
/// what the follower scored).
pub(crate) async fn live_eval_overhead(ctx: &Ctx, pairs: usize) -> Result<LiveEval, BenchError> {
    let (mut off, mut on) = (Vec::new(), Vec::new());
    let (mut scored, mut skipped, mut versions) = (Vec::new(), Vec::new(), 0u64);
    let mut with_safety = Vec::new();
    for i in 0..pairs {
        for live in [false, true] {
            let name = format!("live-{}-{i}", if live { "on" } else { "off" });
            let o = run_with(
                ctx,
                &name,
                RunConfig::default(),
                false,
                live,
                Duration::from_millis(200),
            )
            .await?;
            if !live {
                off.push(o.train_s);
                continue;
            }
            on.push(o.train_s);
            versions = o.updates + 1;
            let p = RunDir::new(ctx.work.join(&name)).eval_curve();
            let text = std::fs::read_to_string(&p).map_err(BenchError::io("reading", &p))?;
            let lines: Vec<serde_json::Value> = text
                .lines()
                .map(serde_json::from_str)
                .collect::<Result<_, _>>()
                .map_err(BenchError::json(&p))?;
            scored.push(lines.len() as f64);
            with_safety.push(
                lines
                    .iter()
                    .filter(|l| l["safety_steps"].as_u64().is_some_and(|n| n > 0))
                    .count() as f64,
            );
            skipped.push(
                lines
                    .iter()
                    .filter_map(|l| l["skipped_before"].as_f64())
                    .sum::<f64>(),
            );
        }
    }
    let (m_off, m_on) = (median(off.clone()), median(on.clone()));
    let interval = interval_after(&on, &off);
    let spread = |v: &[f64]| {
        let (lo, hi) = v.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        });
        hi / lo
    };
    let text = format!(
        "\nLive evaluator (`--live-eval`: scoring at SCHED_IDLE, the safety envelope every 10 \
         versions and for the final one) beside the sync paper run, {pairs} pair(s) alternated in \
         this run:\n\n\
         | | training s (each run) | median | slowest / fastest |\n|---|---|---|---|\n\
         | without | {} | {m_off:.2} | {:.3} |\n| with | {} | {m_on:.2} | {:.3} |\n\n\
         Ratio with / without (medians): **{:.3}**{} (issue 7 asks for no measurable \
         slow-down: within the run-to-run noise, ≤ ~1.03). The follower scored a median {:.0} of the \
         {versions} policy versions (0–{}), {:.0} of them with the safety envelope, and skipped \
         {:.0}; it always scores the final one in full.\n\n\
         Why it used to cost 1.34× (2026-12-12 16:46Z, rayon): the update forked and joined \
         twice per minibatch with `rayon::join`, whose idle workers spin with \
         `sched_yield` before they sleep; a yield hands the core to any runnable thread, the \
         follower's SCHED_IDLE scorer included, and the yielding thread, still runnable, gets \
         it back only at a tick, since wake-up preemption needs a wake-up. The update now forks \
         on `learner::two_core` (a persistent helper; both sides spin with `spin_loop` ≤ 50 µs, \
         then block on a futex, so a woken update thread preempts the scorer at once), and the \
         follower flies the safety envelope (~87 % of a scoring) every 10 versions. \
         `cargo bench --workspace --bench fork_join` shows the mechanism alone: the \
         update's fork/join pattern beside two SCHED_IDLE spinners, rayon vs TwoCore.\n",
        figure_list(&off, 2),
        spread(&off),
        figure_list(&on, 2),
        spread(&on),
        m_on / m_off,
        interval,
        median(scored),
        versions.saturating_sub(1),
        median(with_safety),
        median(skipped),
    );
    Ok(LiveEval {
        text,
        ratio: m_on / m_off,
        interval,
        without_s: off,
    })
}
