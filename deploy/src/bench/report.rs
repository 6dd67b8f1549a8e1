//! The bench's report: the paper runs, the targets table, the scaling tables and the memory
//! run, composed as Markdown in the order the sections appear.

use std::time::Duration;

use quadgain_evaluation::EvalReport;
use quadgain_learner::run_config::{Mode, RunConfig};
use quadgain_study::seed_study::wilson_95;

use super::interval::interval_after;
use super::learning_seeds::learning_seeds;
use super::live_eval::live_eval_overhead;
use super::measure::{Ctx, Outcome, run, scaled, steady_rate};
use super::real_mix::real_mix;
use super::table::{
    breakdown_rows, cpu_cell, eval_cell, figure_list, floors_figure, median, met, worst_change,
};
use super::{BenchConfig, BenchError, BenchReport};

/// Every run the configuration asks for, in order, and the report composed from them.
pub(crate) async fn report(opts: &BenchConfig, ctx: &Ctx) -> Result<BenchReport, BenchError> {
    let mut head = format!(
        "Measured {} on {} ({} cores) by `deploy/bench.sh`.\n\n",
        humantime::format_rfc3339_seconds(std::time::SystemTime::now()),
        cpu_model(),
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    head += &machine_line(&opts.floors_lines);
    let mut targets =
        String::from("| target (issue 5; 7 and 19 where marked) | measured | |\n|---|---|---|\n");
    let mut scaling = String::new();
    let mut md = String::from(
        "## Paper run\n\n`deploy/run-local.sh` with `deploy/paper.toml` (3 actors, 245 760 steps); CPU is the \
         learner's and actors' utime + stime over the training wall time (evaluation excluded).\n\n\
         | paper run | training s | vs SB3 109 s | CPU (all processes) | learner / actors CPU | peak RSS learner / largest process | ΔISE waypoints / circle / figure_eight % |\n\
         |---|---|---|---|---|---|---|\n",
    );
    let mut paper = Vec::new();
    let mut live_ratio = None;
    // Every sync paper run of this bench (the table's, then the live-evaluator section's runs
    // without it): the time targets judge their median, not one draw of this VM's drift.
    let mut sync_runs_s = Vec::new();
    for mode in [Mode::Sync, Mode::Async] {
        let mut cfg = RunConfig::default();
        cfg.run.mode = mode;
        let name = format!("paper-{mode:?}").to_lowercase();
        let o = run(ctx, &name, cfg, true, Duration::from_millis(100)).await?;
        md += &format!(
            "| {mode:?} | {:.2} | {:.1}× | {:.0} % | {} / {} | {:.1} / {:.1} MiB | {} |\n",
            o.train_s,
            109.0 / o.train_s,
            o.cpu_pct,
            cpu_cell(o.learner_cpu_pct),
            cpu_cell(o.actors_cpu_pct),
            o.summary["peak_rss_kib"].as_f64().unwrap_or(f64::NAN) / 1024.0,
            o.max_rss_kib as f64 / 1024.0,
            eval_cell(&o.eval)
        );
        paper.push(o);
    }
    let (sync, asy) = (&paper[0], &paper[1]);
    sync_runs_s.push(sync.train_s);
    md += "\nWhere the sync paper run's learner time goes:\n\n";
    md += &breakdown_rows(&sync.summary);
    md += "\nThe async run's:\n\n";
    md += &breakdown_rows(&asy.summary);
    if opts.live_eval_pairs > 0 {
        let live = live_eval_overhead(ctx, opts.live_eval_pairs).await?;
        md += &live.text;
        live_ratio = Some((live.ratio, live.interval));
        sync_runs_s.extend(live.without_s);
    }
    let (paper_s, paper_cell) = sync_runs(&sync_runs_s);
    let mut passes = None;
    // Alternated sync / async pairs of paper runs: the one above, then the learning seeds'.
    let (mut pair_sync_s, mut pair_async_s) = (vec![sync.train_s], vec![asy.train_s]);
    if opts.learning_seeds > 0 {
        let (text, counts, times) = learning_seeds(ctx, opts.learning_seeds).await?;
        md += &text;
        passes = Some(counts);
        pair_sync_s.extend(times.sync_s);
        pair_async_s.extend(times.async_s);
    }
    if let Some(config) = &opts.real_mix {
        let r = real_mix(ctx, config, opts.real_mix_pairs, &opts.floors_lines).await?;
        md += &r.markdown;
        targets += &r.targets;
    }
    targets += &format!(
        "| 1. paper run ≥ 20× SB3 (109 s), aim 40× | sync {paper_cell} = {:.1}× | {} |\n",
        109.0 / paper_s,
        met(109.0 / paper_s >= 20.0)
    );
    if !opts.floors_lines.is_empty() {
        md += "\n## Floors\n\n`cargo bench --workspace --bench floors` (the update's own matrix products timed alone, quadgain's kernel and matrixmultiply alternated round by round; then the update with either), `cargo bench --workspace --bench rollout_floor` (a recorded decision against the policy's forward pass and the plant steps timed alone) and `cargo bench --workspace --bench collection_tail [-- --rotate 8 | --actors 2 --setting paper --envs K]` (a sync round's three rollouts started at once, against one alone; then the same rollouts back to back, all at once against one alone, for 200 ms rounds: with two paper rollouts, the ceiling of the 1 → 2 actors target):\n\n";
        for line in &opts.floors_lines {
            md += &format!("- {}\n", line.trim().trim_start_matches("floors: "));
        }
        // The paper run beside the floor of its updates' products on two cores.
        let floor = paper_products_floor_s(&opts.floors_lines);
        targets += &format!(
            "| 19. sync paper run ≤ {PAPER_TARGET_S} s (≥ 70× SB3) | {paper_cell} = {:.1}×; its updates' products alone on two cores {} | {} |\n",
            109.0 / paper_s,
            floor.map_or("—".to_owned(), |f| format!(
                "{f:.2} s ({:.2}× that floor)",
                paper_s / f
            )),
            met(paper_s <= PAPER_TARGET_S)
        );
        // The back-to-back median when the floors bench printed it, else the ratio of bests.
        let bests = update_products_ratio(&opts.floors_lines);
        let ratio = match (paired_update_ratio(&opts.floors_lines), bests) {
            (Some((median, rounds)), bests) => Some((
                median,
                format!(
                    "median {median:.2} of rounds measuring both back to back ({rounds}){}",
                    bests.map_or(String::new(), |b| format!(
                        "; the bests of separate runs give {b:.2}"
                    ))
                ),
            )),
            (None, bests) => bests.map(|r| (r, format!("{r:.2}"))),
        };
        if let Some((r, cell)) = ratio {
            targets += &format!(
                "| 19. update ≥ 0.8 of its own products' two-core rate (batch 64) | {cell} | {} |\n",
                met(r >= 0.8)
            );
        }
        if let Some(floor) = floor {
            let update_s = sync.summary["breakdown"]["update_s"]
                .as_f64()
                .unwrap_or(f64::NAN);
            md += &format!(
                "\nSync paper run {:.2} s against {floor:.2} s for its updates' products alone on two cores: {:.2}× the floor (the update alone: {:.2} s, {:.2}×).\n",
                sync.train_s,
                sync.train_s / floor,
                update_s,
                update_s / floor,
            );
        }
    }
    if let Some(line) = &opts.update_ratio_line {
        md += &format!(
            "\n## PPO update\n\n`cargo bench --workspace --bench ppo -- --ratio-only` (plain timer, one run):\n\n> {}\n",
            line.trim()
        );
        let ratio = line
            .split("efficiency ratio ")
            .nth(1)
            .and_then(|r| r.split(';').next())
            .and_then(|r| r.trim().parse::<f64>().ok())
            .unwrap_or(f64::NAN);
        targets += &format!(
            "| 2. update ≥ 0.5 × the 64³ gemm's GFLOP/s, one core | {ratio:.2} | {} |\n",
            met(ratio >= 0.5)
        );
    }
    let b_wait = |o: &Outcome| {
        o.summary["breakdown"]["wait_s"]
            .as_f64()
            .unwrap_or(f64::NAN)
    };
    targets += &format!(
        "| 4. async ≥ 180 % CPU | {:.0} % (sync {:.0} %) | {} |\n",
        asy.cpu_pct,
        sync.cpu_pct,
        met(asy.cpu_pct >= 180.0),
    );
    targets += &async_vs_sync_row(&pair_sync_s, &pair_async_s, (b_wait(sync), b_wait(asy)));
    targets += &format!(
        "| 4. async learning result ≥ 40 % on every trajectory (ISE and ITSE), seed 0 alone (one seed decides little: see the next row) | worst {:.1} % (sync {:.1} %) | {} |\n",
        -worst_change(&asy.eval),
        -worst_change(&sync.eval),
        met(asy
            .eval
            .as_ref()
            .is_some_and(EvalReport::meets_paper_criterion))
    );
    if let Some(p) = passes {
        let (lo, hi) = wilson_95(p.sync, p.n);
        targets += &format!(
            "| 4. (issue 19) async's learning over seeds 0–{}: its pass rate within or above sync's 95 % interval | async {} of {n}, sync {} of {n} ({:.0}–{:.0} %) | {} |\n",
            p.n - 1,
            p.asynchronous,
            p.sync,
            100.0 * lo,
            100.0 * hi,
            met(p.async_within_sync()),
            n = p.n,
        );
    }
    let ipc = sync.summary["breakdown"]["ipc_share_pct"]
        .as_f64()
        .unwrap_or(f64::NAN);
    targets += &format!(
        "| 5. IPC < 1 % of a run | {ipc:.2} % | {} |\n",
        met(ipc < 1.0)
    );

    if opts.scaling {
        scaling += &format!(
            "\nTraining ({} updates of 2048 steps per env, sync, update on 2 threads): env steps/s \
             and updates/s over the training wall time (start-up included).\n\n\
             | actors | envs/actor | env steps/s | updates/s | CPU |\n|---|---|---|---|---|\n",
            opts.scaling_updates
        );
        for k in [1usize, 4] {
            for n in [1usize, 2, 3, 4, 6, 8] {
                let cfg = scaled(n, k, opts.scaling_updates);
                let name = format!("scale-{n}x{k}");
                let o = run(ctx, &name, cfg, false, Duration::from_millis(200)).await?;
                scaling += &format!(
                    "| {n} | {k} | {:.0} | {:.2} | {:.0} % |\n",
                    o.env_steps as f64 / o.train_s,
                    o.updates as f64 / o.train_s,
                    o.cpu_pct
                );
            }
        }
        scaling += &format!(
            "\nCollection alone ({} rounds per configuration, async, `run.bench_collect_only = true`: the \
             real actor processes collect and publish, the learner receives and validates every fragment \
             and answers with the next policy version at once, without values, update or checkpoints). \
             env steps/s between the first and the last round; learner / actors CPU from `/proc` samples \
             every 50 ms (— where a run ended before one caught it):\n\n\
             | actors | envs/actor | env steps/s | vs 1 actor | vs the best of its column | CPU | learner / actors CPU | stale fragments |\n\
             |---|---|---|---|---|---|---|---|\n",
            opts.collect_updates
        );
        let collect = |n: usize, k: usize, name: String| {
            let mut cfg = scaled(n, k, opts.collect_updates);
            cfg.run.mode = Mode::Async;
            cfg.run.bench_collect_only = true;
            // These runs last 0.1–0.5 s: a coarser interval would miss their processes.
            async move { run(ctx, &name, cfg, false, Duration::from_millis(50)).await }
        };
        let mut pairs_md = String::new();
        for k in [1usize, 4] {
            let mut rows = Vec::new();
            for n in [1usize, 2, 3, 4, 6, 8] {
                let o = collect(n, k, format!("collect-{n}x{k}")).await?;
                rows.push((
                    n,
                    steady_rate(&o),
                    o.cpu_pct,
                    (o.learner_cpu_pct, o.actors_cpu_pct),
                    o.summary["fragments_stale"].as_u64(),
                ));
            }
            let one = rows[0].1;
            let peak = rows.iter().map(|r| r.1).fold(0.0, f64::max);
            for (n, rate, cpu, (learner, actors), stale) in &rows {
                scaling += &format!(
                    "| {n} | {k} | {rate:.0} | {:.2}× | {:.0} % | {cpu:.0} % | {} / {} | {} |\n",
                    rate / one,
                    100.0 * rate / peak,
                    cpu_cell(*learner),
                    cpu_cell(*actors),
                    stale.map_or("—".to_owned(), |s| s.to_string())
                );
            }
            // The 1 → 2 target from alternated pairs, not from the table's one run of each:
            // a run lasts well under a second, so one slow moment of the VM decides it.
            let (mut ones, mut twos) = (Vec::new(), Vec::new());
            for i in 0..COLLECT_PAIRS {
                for (n, rates) in [(1, &mut ones), (2, &mut twos)] {
                    let o = collect(n, k, format!("collect-pair{i}-{n}x{k}")).await?;
                    rates.push(steady_rate(&o));
                }
            }
            let (two, line) = collection_pairs(k, &ones, &twos);
            pairs_md += &line;
            let eight = rows[5].1 / peak;
            let ceiling = two_rollouts_ceiling(&opts.floors_lines, k).map_or(String::new(), |c| {
                format!(
                    "; this machine's ceiling: two such rollouts back to back at once collect at \
                     {c:.2}× one alone's rate (`collection_tail`)"
                )
            });
            let interval = interval_after(&twos, &ones);
            targets += &format!(
                "| 3. collection 1 → 2 actors ≥ 1.8×, {k} env(s)/actor | {two:.2}×{interval} (medians of {COLLECT_PAIRS} alternated pairs; the table's single runs {:.2}×){ceiling} | {} |\n\
                 | 3. collection at 8 actors ≥ 90 % of the peak, {k} env(s)/actor | {:.0} % | {} |\n",
                rows[1].1 / one,
                met(two >= 1.8),
                100.0 * eight,
                met(eight >= 0.9)
            );
        }
        scaling += &format!(
            "\nThe target 1 → 2 actors, from the same collection-only runs alternated 1 actor, 2 \
             actors, {COLLECT_PAIRS} times (env steps/s of each run; the ratio of the medians):\n\n{pairs_md}"
        );
    }

    if !scaling.is_empty() {
        md += "\n## Scaling\n";
        md += &scaling;
    }
    if opts.memory_factor > 0 {
        let mut cfg = RunConfig::default();
        cfg.ppo.total_timesteps *= opts.memory_factor;
        let o = run(ctx, "memory", cfg, false, Duration::from_millis(500)).await?;
        md += &format!(
            "\n## Memory\n\nA sync paper run of {}× the steps ({} updates, {:.1} s): resident set of every process, \
             sampled every 0.5 s from `/proc/PID/statm`; \"after warm-up\" is the first sample after a tenth \
             of the process's life.\n\n\
             | process | after warm-up MiB | last MiB | peak MiB | growth (largest after warm-up vs at warm-up) |\n|---|---|---|---|---|\n",
            opts.memory_factor, o.updates, o.train_s
        );
        let mut worst: f64 = 0.0;
        for (pid, p) in &o.procs {
            let (Some(&(t0, _)), Some(&(t1, last))) = (p.rss.first(), p.rss.last()) else {
                continue;
            };
            let warm = p
                .rss
                .iter()
                .find(|(t, _)| *t >= t0 + 0.1 * (t1 - t0))
                .map_or(last, |&(_, r)| r);
            let peak = p.rss.iter().map(|r| r.1).max().unwrap_or(0);
            // The largest sample after warm-up against the one at warm-up (the last sample can
            // fall into the shutdown, when memory is being returned).
            let peak_after = p
                .rss
                .iter()
                .filter(|(t, _)| *t >= t0 + 0.1 * (t1 - t0))
                .map(|r| r.1)
                .max()
                .unwrap_or(last);
            let growth = 100.0 * (peak_after as f64 - warm as f64) / warm.max(1) as f64;
            worst = worst.max(growth);
            md += &format!(
                "| {} ({pid}) | {:.1} | {:.1} | {:.1} | {growth:+.1} % |\n",
                p.name,
                warm as f64 / 1024.0,
                last as f64 / 1024.0,
                peak as f64 / 1024.0
            );
        }
        targets += &format!(
            "| 6. no memory growth over a {}× run (largest RSS after warm-up ≤ +2 % of the RSS at warm-up) | worst {worst:+.1} % | {} |\n",
            opts.memory_factor,
            met(worst <= 2.0)
        );
    }
    if let Some((r, interval)) = live_ratio {
        targets += &format!(
            "| 7. (issue 7) the live evaluator does not slow training: sync paper run with / \
             without `--live-eval`, ratio of medians ≤ 1.03 | {r:.3}{interval} | {} |\n",
            met(r <= 1.03)
        );
    }
    head += "## Targets\n\n";
    // Rows in the order (they are measured in another); the header stays first.
    let mut rows: Vec<&str> = targets.lines().collect();
    let body = rows.split_off(2);
    let mut body: Vec<&str> = body;
    body.sort_by_key(|r| r.get(2..3).unwrap_or("").to_owned());
    let targets = rows.into_iter().chain(body).collect::<Vec<_>>().join("\n") + "\n";
    head += &targets;
    head += "\n";
    let readme = format!("{head}{scaling}");
    Ok(BenchReport {
        markdown: head + &md,
        readme,
    })
}

/// The CPU's model name from /proc/cpuinfo.
fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_owned())
        })
        .unwrap_or_else(|| "an unknown CPU".into())
}

/// Alternated pairs of collection-only runs with 1 and 2 actors behind the 1 → 2 target.
const COLLECT_PAIRS: usize = 5;

/// The 1 → 2 pairs at `k` envs per actor (env steps/s of each run): the ratio of the medians,
/// and the report's line with each run and both medians.
fn collection_pairs(k: usize, ones: &[f64], twos: &[f64]) -> (f64, String) {
    let (m1, m2) = (median(ones.to_vec()), median(twos.to_vec()));
    let line = format!(
        "- {k} env(s)/actor: 1 actor {} (median {m1:.0}); 2 actors {} (median {m2:.0}): **{:.2}×**{}\n",
        figure_list(ones, 0),
        figure_list(twos, 0),
        m2 / m1,
        interval_after(twos, ones)
    );
    (m2 / m1, line)
}

/// The sync paper runs' training times, s: their median, and the target cell (the one figure,
/// or the median of several and each run's).
fn sync_runs(runs_s: &[f64]) -> (f64, String) {
    let m = median(runs_s.to_vec());
    let cell = match runs_s {
        [one] => format!("{one:.2} s"),
        runs => format!(
            "median {m:.2} s of {} runs ({})",
            runs.len(),
            figure_list(runs, 2)
        ),
    };
    (m, cell)
}

/// Issue 4's "async faster than sync" row, judged on the medians of the alternated pairs of
/// paper runs (`sync_s[i]` beside `async_s[i]`; the first is the paper pair whose learner
/// waited `waited_s` = (sync, async) seconds for fragments): one pair's difference is within
/// this VM's run-to-run swings, as the other time targets' medians are. Both slices start with
/// that pair, so neither is empty.
fn async_vs_sync_row(sync_s: &[f64], async_s: &[f64], waited_s: (f64, f64)) -> String {
    let (first_sync, first_async) = (sync_s[0], async_s[0]);
    let first = format!(
        "{first_async:.2} s vs {first_sync:.2} s (learner waited {:.2} vs {:.2} s)",
        waited_s.1, waited_s.0
    );
    if sync_s.len() == 1 {
        return format!(
            "| 4. async faster than sync | {first} | {} |\n",
            met(first_async < first_sync)
        );
    }
    let (ms, ma) = (median(sync_s.to_vec()), median(async_s.to_vec()));
    format!(
        "| 4. async faster than sync | async median {ma:.2} s vs sync median {ms:.2} s over {} \
         alternated pairs (the paper run's, then the learning seeds'); the paper pair alone \
         {first} | {} |\n",
        sync_s.len(),
        met(ma < ms)
    )
}

/// Issue 19's time target of a sync paper run, s.
const PAPER_TARGET_S: f64 = 1.5;

/// The paper run's floor, s: its 40 updates' products alone on two cores, from the floors
/// bench's line "floors: the 40 updates of PpoConfig's default run (batch 64): … the products
/// alone take A s on one core, B s on two": B.
fn paper_products_floor_s(floors: &[String]) -> Option<f64> {
    floors_figure(
        floors,
        "updates of PpoConfig's default run (batch 64)",
        ", ",
        " s on two",
    )
}

/// What this VM's two cores gave during the run, from the batch-64 floors line: "The update's
/// matrix products (batch 64) took A s on one core and B s on two here: a two-core speed-up
/// of A/B. …", then a blank line; empty without the line. A VM whose second core is busy
/// elsewhere shows it here, and every wall-clock figure of the report moves with it.
fn machine_line(floors: &[String]) -> String {
    let line = "updates of PpoConfig's default run (batch 64)";
    let one = floors_figure(floors, line, "take ", " s on one core");
    match (one, paper_products_floor_s(floors)) {
        (Some(one), Some(two)) if two > 0.0 => format!(
            "The update's matrix products (batch 64) took {one:.2} s on one core and {two:.2} s on \
             two here: a two-core speed-up of {:.2} (2 at most). The wall-clock figures below move \
             with it.\n\n",
            one / two
        ),
        _ => String::new(),
    }
}

/// The two-thread update's rate as a share of its own products' two-core rate at batch 64,
/// from the floors bench's line "floors: update (batch 64, 2 thread(s)): … = R of the
/// products' …": R.
fn update_products_ratio(floors: &[String]) -> Option<f64> {
    floors_figure(
        floors,
        "update (batch 64, 2 thread(s))",
        "= ",
        " of the products'",
    )
}

/// The most a second actor of `k` envs can add here: from the `collection_tail` bench's line
/// "floors: collection without pause: 2 paper rollouts of 2048 decisions[ × k envs], back to
/// back … collect at R× the rate of one alone …": R.
fn two_rollouts_ceiling(floors: &[String], k: usize) -> Option<f64> {
    let envs = if k > 1 {
        format!(" × {k} envs")
    } else {
        String::new()
    };
    floors_figure(
        floors,
        &format!("collection without pause: 2 paper rollouts of 2048 decisions{envs}, back"),
        "collect at ",
        "× the rate",
    )
}

/// The same ratio measured back to back, round by round, from the floors bench's line
/// "floors: update (batch 64, 2 thread(s)) beside its products on two cores, … ratios A, B, …;
/// median M": `(M, "A, B, …")`.
fn paired_update_ratio(floors: &[String]) -> Option<(f64, String)> {
    let line = floors
        .iter()
        .find(|l| l.contains("update (batch 64, 2 thread(s)) beside its products"))?;
    let (head, median) = line.rsplit_once("; median ")?;
    let (_, rounds) = head.rsplit_once("ratios ")?;
    Some((median.trim().parse().ok()?, rounds.to_owned()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn async_against_sync_is_judged_on_the_pairs_medians() {
        // One pair: that pair decides.
        let one = async_vs_sync_row(&[3.2], &[3.8], (0.15, 0.32));
        assert_eq!(
            one,
            "| 4. async faster than sync | 3.80 s vs 3.20 s (learner waited 0.32 vs 0.15 s) | \
             **missed** |\n"
        );
        // Three pairs: the first has async slower, the medians (2.9 vs 3.0) have it faster.
        let three = async_vs_sync_row(&[3.2, 3.0, 2.8], &[3.8, 2.7, 2.9], (0.15, 0.32));
        assert!(
            three.starts_with(
                "| 4. async faster than sync | async median 2.90 s vs sync median 3.00 s over 3 \
                 alternated pairs"
            ),
            "{three}"
        );
        assert!(three.ends_with("| met |\n"), "{three}");
    }

    #[test]
    fn reads_the_back_to_back_ratios_and_their_median() {
        let lines = [
            "floors: update (batch 512, 2 thread(s)) beside its products on two cores, back to \
             back in 3 rounds (fastest of 3 updates against 200 ms of products each): ratios \
             0.90, 0.80, 0.85; median 0.85",
            "floors: update (batch 64, 2 thread(s)) beside its products on two cores, back to \
             back in 3 rounds (fastest of 3 updates against 200 ms of products each): ratios \
             0.61, 0.72, 0.66; median 0.66",
        ]
        .map(String::from);
        assert_eq!(
            paired_update_ratio(&lines),
            Some((0.66, "0.61, 0.72, 0.66".to_owned()))
        );
        assert_eq!(paired_update_ratio(&lines[..1]), None);
    }

    #[test]
    fn reads_the_paper_floor_and_the_update_ratio_from_the_floors_lines() {
        let lines = [
            "floors: the 40 updates of PpoConfig's default run (batch 512): 3.37 GFLOP each; the \
             products alone take 1.82 s on one core, 1.01 s on two",
            "floors: the 40 updates of PpoConfig's default run (batch 64): 3.37 GFLOP each; the \
             products alone take 1.71 s on one core, 0.94 s on two",
            "floors: update (batch 512, 2 thread(s)): 33.3 ms quadgain kernel, 37.6 ms \
             matrixmultiply (1.13× faster); 101.4 GFLOP/s = 0.68 of the products' 148.6 GFLOP/s \
             on 2 core(s)",
            "floors: update (batch 64, 2 thread(s)): 37.2 ms quadgain kernel, 43.9 ms \
             matrixmultiply (1.18× faster); 90.6 GFLOP/s = 0.63 of the products' 143.0 GFLOP/s \
             on 2 core(s)",
        ]
        .map(String::from);
        assert_eq!(paper_products_floor_s(&lines), Some(0.94));
        assert_eq!(update_products_ratio(&lines), Some(0.63));
        // 1.71 / 0.94 = 1.82 (by hand).
        assert_eq!(
            machine_line(&lines),
            "The update's matrix products (batch 64) took 1.71 s on one core and 0.94 s on two \
             here: a two-core speed-up of 1.82 (2 at most). The wall-clock figures below move \
             with it.\n\n"
        );
        assert_eq!(machine_line(&lines[..1]), "");
        assert_eq!(paper_products_floor_s(&lines[..1]), None);
        assert_eq!(update_products_ratio(&lines[..3]), None);
    }

    #[test]
    fn reads_the_two_rollouts_ceiling_of_its_env_count() {
        let lines = [
            "floors: collection without pause: 3 real-mix rollouts of 2048 decisions, back to \
             back on 2 core(s), all at once, collect at 1.99× the rate of one alone (median of \
             10 alternated rounds of 200 ms each; 2 if they did not slow each other down)",
            "floors: collection without pause: 2 paper rollouts of 2048 decisions × 4 envs, back \
             to back on 2 core(s), all at once, collect at 1.92× the rate of one alone (median \
             of 10 alternated rounds of 200 ms each; 2 if they did not slow each other down)",
            "floors: collection without pause: 2 paper rollouts of 2048 decisions, back to back \
             on 2 core(s), all at once, collect at 1.87× the rate of one alone (median of 10 \
             alternated rounds of 200 ms each, from 1.09× to 2.43×; 2 if they did not slow each \
             other down)",
        ]
        .map(String::from);
        assert_eq!(two_rollouts_ceiling(&lines, 1), Some(1.87));
        assert_eq!(two_rollouts_ceiling(&lines, 4), Some(1.92));
        assert_eq!(two_rollouts_ceiling(&lines, 8), None);
        assert_eq!(two_rollouts_ceiling(&lines[..1], 1), None);
    }

    #[test]
    fn the_collection_pairs_line_gives_each_run_and_the_ratio_of_medians() {
        assert_eq!(
            collection_pairs(
                4,
                &[60000.0, 64000.0, 62000.0],
                &[130000.0, 100000.0, 124000.0]
            ),
            (
                2.0,
                // The interval's ends are the extreme ratios 100000 / 64000 and 130000 / 60000:
                // a resampled median of three is the lowest (or highest) run with probability
                // 7/27, so each extreme ratio has 49/729 ≈ 6.7 % > 2.5 %.
                "- 4 env(s)/actor: 1 actor 60000, 64000, 62000 (median 62000); 2 actors 130000, \
                 100000, 124000 (median 124000): **2.00×** (95 % bootstrap interval 1.56–2.17)\n"
                    .to_owned()
            )
        );
    }

    #[test]
    fn the_paper_runs_cell_gives_the_median_and_each_run() {
        assert_eq!(sync_runs(&[1.944]), (1.944, "1.94 s".to_owned()));
        assert_eq!(
            sync_runs(&[1.94, 1.64, 1.68, 1.65, 1.66, 1.66]),
            (
                1.66,
                "median 1.66 s of 6 runs (1.94, 1.64, 1.68, 1.65, 1.66, 1.66)".to_owned()
            )
        );
        assert_eq!(
            sync_runs(&[2.0, 1.0, 1.5]),
            (1.5, "median 1.50 s of 3 runs (2.00, 1.00, 1.50)".to_owned())
        );
    }
}
