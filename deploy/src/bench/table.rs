//! Cells and small tables of the bench's report: verdicts, time breakdowns, evaluation
//! results, medians.

use quadgain_evaluation::EvalReport;

/// A target's verdict cell.
pub(crate) fn met(ok: bool) -> &'static str {
    if ok { "met" } else { "**missed**" }
}

/// The learner's time breakdown of a run (its summary.json) as a Markdown table, and its IPC
/// latencies.
pub(crate) fn breakdown_rows(s: &serde_json::Value) -> String {
    let b = &s["breakdown"];
    let wall = b["wall_s"].as_f64().unwrap_or(f64::NAN);
    let mut t = String::from("| phase | s | share |\n|---|---|---|\n");
    for (name, key) in [
        ("process start-up", "startup_s"),
        ("waiting for fragments", "wait_s"),
        ("— of which rollout (slowest actor)", "rollout_s"),
        ("values + GAE", "assemble_s"),
        ("PPO update", "update_s"),
        ("weight broadcast", "publish_s"),
        ("checkpoints + metrics I/O", "io_s"),
        ("other", "other_s"),
    ] {
        let v = b[key].as_f64().unwrap_or(f64::NAN);
        t += &format!("| {name} | {v:.3} | {:.1} % |\n", 100.0 * v / wall);
    }
    t += &format!(
        "\nIPC: fragments p50 {:.0} µs, p99 {:.0} µs; weights p50 {:.0} µs, p99 {:.0} µs (send → receipt); \
         {:.2} % of the run on the learner's critical path (one of each per update, at most its wait \
         for fragments: in async mode fragments queue while it updates).\n",
        b["fragment_latency_p50_us"].as_f64().unwrap_or(f64::NAN),
        b["fragment_latency_p99_us"].as_f64().unwrap_or(f64::NAN),
        b["weights_latency_p50_us"].as_f64().unwrap_or(f64::NAN),
        b["weights_latency_p99_us"].as_f64().unwrap_or(f64::NAN),
        b["ipc_share_pct"].as_f64().unwrap_or(f64::NAN),
    );
    t
}

/// A run's ΔISE per trajectory, `a / b / c` %; `—` if it was not evaluated.
pub(crate) fn eval_cell(e: &Option<EvalReport>) -> String {
    let Some(e) = e else {
        return "—".into();
    };
    e.trajectories
        .iter()
        .map(|t| format!("{:.1}", t.ise_change_pct))
        .collect::<Vec<_>>()
        .join(" / ")
}

/// The number in the first of the `floors:` lines that contains `line_with`: what stands
/// after the last `after` in the part of the line before the first `before` (e.g. "…, 0.94 s
/// on two" with `", "` and `" s on two"` gives 0.94). `None` if no line has it.
pub(crate) fn floors_figure(
    floors: &[String],
    line_with: &str,
    after: &str,
    before: &str,
) -> Option<f64> {
    let line = floors.iter().find(|l| l.contains(line_with))?;
    let head = line.split(before).next()?;
    head.rsplit(after).next()?.trim().parse().ok()
}

/// A CPU share as a table cell: "12 %", or "—" when no sample caught the processes.
pub(crate) fn cpu_cell(pct: Option<f64>) -> String {
    pct.map_or_else(|| "—".to_owned(), |p| format!("{p:.0} %"))
}

/// `xs` with `decimals` decimals, comma-separated ("1.64, 1.68"): each run's figure beside a
/// median.
pub(crate) fn figure_list(xs: &[f64], decimals: usize) -> String {
    xs.iter()
        .map(|x| format!("{x:.decimals$}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Median of `xs` (not empty).
pub(crate) fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    if n % 2 == 1 {
        xs[n / 2]
    } else {
        (xs[n / 2 - 1] + xs[n / 2]) / 2.0
    }
}

/// The least improvement of a run's evaluation ([`EvalReport::worst_change_pct`]); NaN if it
/// was not evaluated.
pub(crate) fn worst_change(e: &Option<EvalReport>) -> f64 {
    e.as_ref().map_or(f64::NAN, EvalReport::worst_change_pct)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cpu_share_no_sample_caught_is_a_dash_not_minus_zero() {
        // An empty f64 sum is −0.0, which printed as "-0 %" before.
        assert_eq!(cpu_cell(None), "—");
        assert_eq!(cpu_cell(Some(12.4)), "12 %");
        assert_eq!(cpu_cell(Some(0.0)), "0 %");
    }

    #[test]
    fn a_floors_figure_is_read_between_its_markers() {
        let floors = vec![
            "floors: other line, 9.9 s on two".to_owned(),
            "floors: the run's products take 1.72 s on one core, 0.95 s on two".to_owned(),
        ];
        assert_eq!(
            floors_figure(&floors, "products take", ", ", " s on two"),
            Some(0.95)
        );
        assert_eq!(
            floors_figure(&floors, "no such line", ", ", " s on two"),
            None
        );
    }
}
