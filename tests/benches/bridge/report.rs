//! The benchmark's figures per run, their medians per kind, the bridged / local ratios, as a
//! table for people and as JSON.

use crate::runs::{Figures, Kind};

/// One figure of a run: key (JSON), label (table), value (`None`: not measured for this kind).
pub struct Figure {
    /// JSON key.
    pub key: &'static str,
    /// Table label with its unit.
    pub label: &'static str,
    /// The value.
    pub value: Option<f64>,
}

/// Every figure of run `f`, in table order.
pub fn figures(f: &Figures) -> Vec<Figure> {
    let updates = f.num(&["updates"]);
    let steps = f.num(&["env_steps"]);
    let trained = f.num(&["fragments_trained"]);
    let accepted = f.num(&["fragments_accepted"]);
    let bridged = |x: Option<f64>| if f.kind == Kind::Bridged { x } else { None };
    let cpu = f.bridge_cpu_s;
    let link = f.link_bytes.map(|(tx, rx)| (tx as f64, rx as f64));
    let fig = |key, label, value| Figure { key, label, value };
    vec![
        fig(
            "env_steps_per_s",
            "env steps/s (steady)",
            Some(f.steps_per_s),
        ),
        fig(
            "fragment_latency_p50_us",
            "fragment latency p50, µs",
            Some(f.num(&["breakdown", "fragment_latency_p50_us"])),
        ),
        fig(
            "fragment_latency_p99_us",
            "fragment latency p99, µs",
            Some(f.num(&["breakdown", "fragment_latency_p99_us"])),
        ),
        fig(
            "weights_latency_p50_us",
            "weights latency p50, µs",
            Some(f.num(&["breakdown", "weights_latency_p50_us"])),
        ),
        fig(
            "weights_latency_p99_us",
            "weights latency p99, µs",
            Some(f.num(&["breakdown", "weights_latency_p99_us"])),
        ),
        fig(
            "learner_update_ms",
            "learner GAE+PPO per update, ms",
            Some(
                1e3 * (f.num(&["breakdown", "assemble_s"]) + f.num(&["breakdown", "update_s"]))
                    / updates,
            ),
        ),
        fig(
            "learner_wait_s",
            "learner waiting for fragments, s (start-up incl.)",
            Some(f.num(&["breakdown", "wait_s"])),
        ),
        fig(
            "learner_wall_ms_per_update",
            "learner wall per update (start-up incl.), ms",
            Some(1e3 * f.num(&["wall_s"]) / updates),
        ),
        fig("fragments_trained", "fragments trained", Some(trained)),
        fig(
            "learner_cpu_ms_per_fragment",
            "learner CPU per fragment, ms",
            Some(1e3 * f.learner_cpu_s / trained),
        ),
        fig(
            "bridge_learner_host_cpu_ms_per_fragment",
            "learner-host bridge CPU/fragment, ms",
            bridged(cpu.map(|c| 1e3 * c.0 / trained)),
        ),
        fig(
            "bridge_actor_host_cpu_ms_per_fragment",
            "actor-host bridge CPU/fragment, ms",
            bridged(cpu.map(|c| 1e3 * c.1 / trained)),
        ),
        fig(
            "link_to_learner_bytes_per_env_step",
            "link → learner, B per env step",
            link.map(|l| l.0 / steps),
        ),
        fig(
            "link_to_actors_bytes_per_env_step",
            "link → actors, B per env step",
            link.map(|l| l.1 / steps),
        ),
        fig(
            "link_to_learner_bytes_per_fragment",
            "link → learner, kB per fragment",
            link.map(|l| l.0 / accepted / 1e3),
        ),
        fig(
            "link_to_actors_bytes_per_update",
            "link → actors, kB per update",
            link.map(|l| l.1 / updates / 1e3),
        ),
    ]
}

/// Median of the values present (NaN when none).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// Per figure key: label, the local median, the bridged median, and bridged / local.
pub struct Row {
    /// JSON key.
    pub key: &'static str,
    /// Table label.
    pub label: &'static str,
    /// Median over the local runs (NaN when not measured locally).
    pub local: f64,
    /// Median over the bridged runs.
    pub bridged: f64,
    /// Each run's value, local runs first, in run order.
    pub each: Vec<(Kind, usize, Option<f64>)>,
}

impl Row {
    /// bridged / local of the medians, NaN when either is missing.
    pub fn ratio(&self) -> f64 {
        self.bridged / self.local
    }

    /// Median over the repetitions of bridged / local within one repetition (two adjacent
    /// runs, so a slow spell of the shared machine mostly hits both); NaN when not measured
    /// for both kinds.
    pub fn paired_ratio(&self) -> f64 {
        let of = |kind: Kind, rep: usize| {
            self.each
                .iter()
                .find(|e| e.0 == kind && e.1 == rep)
                .and_then(|e| e.2)
        };
        let reps = self.each.iter().map(|e| e.1).max().map_or(0, |m| m + 1);
        median(
            (0..reps)
                .filter_map(|r| Some(of(Kind::Bridged, r)? / of(Kind::Local, r)?))
                .collect(),
        )
    }
}

/// The rows of the summary table over `runs`.
pub fn rows(runs: &[Figures]) -> Vec<Row> {
    let per_run: Vec<(Kind, usize, Vec<Figure>)> =
        runs.iter().map(|r| (r.kind, r.rep, figures(r))).collect();
    let Some((_, _, first)) = per_run.first() else {
        return Vec::new();
    };
    (0..first.len())
        .map(|i| {
            let each: Vec<(Kind, usize, Option<f64>)> = per_run
                .iter()
                .map(|(k, rep, f)| (*k, *rep, f[i].value))
                .collect();
            let med = |kind: Kind| {
                median(
                    each.iter()
                        .filter(|e| e.0 == kind)
                        .filter_map(|e| e.2)
                        .collect(),
                )
            };
            Row {
                key: first[i].key,
                label: first[i].label,
                local: med(Kind::Local),
                bridged: med(Kind::Bridged),
                each,
            }
        })
        .collect()
}

/// A number for the table: 4 significant figures or so, "–" when missing.
fn cell(x: f64) -> String {
    if !x.is_finite() {
        "–".into()
    } else if x.abs() >= 1000.0 {
        format!("{x:.0}")
    } else if x.abs() >= 10.0 {
        format!("{x:.1}")
    } else {
        format!("{x:.3}")
    }
}

/// The Markdown table: figure, local median, bridged median, ratio, and each run's value.
pub fn table(rows: &[Row]) -> String {
    let mut out = String::from(
        "| figure | local (median) | bridged (median) | bridged / local (medians) | bridged / local (paired, median) | each run (L = local, B = bridged, by repetition) |\n|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let each: Vec<String> = r
            .each
            .iter()
            .map(|(k, rep, v)| {
                let tag = if *k == Kind::Local { 'L' } else { 'B' };
                format!("{tag}{rep} {}", cell(v.unwrap_or(f64::NAN)))
            })
            .collect();
        out += &format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            r.label,
            cell(r.local),
            cell(r.bridged),
            cell(r.ratio()),
            cell(r.paired_ratio()),
            each.join(", ")
        );
    }
    out
}

/// A finite number as JSON, else null.
fn num(x: f64) -> serde_json::Value {
    serde_json::Number::from_f64(x).map_or(serde_json::Value::Null, serde_json::Value::Number)
}

/// The JSON report: `context` (machine, command, date…), the rows and every run's raw
/// figures and summary.
pub fn json(context: serde_json::Value, rows: &[Row], runs: &[Figures]) -> serde_json::Value {
    let table: serde_json::Map<String, serde_json::Value> = rows
        .iter()
        .map(|r| {
            let v = serde_json::json!({
                "local_median": num(r.local),
                "bridged_median": num(r.bridged),
                "bridged_over_local": num(r.ratio()),
                "bridged_over_local_paired": num(r.paired_ratio()),
            });
            (r.key.to_owned(), v)
        })
        .collect();
    let runs: Vec<serde_json::Value> = runs
        .iter()
        .map(|f| {
            let figs: serde_json::Map<String, serde_json::Value> = figures(f)
                .into_iter()
                .map(|x| (x.key.to_owned(), x.value.map_or(serde_json::Value::Null, num)))
                .collect();
            serde_json::json!({
                "kind": f.kind.name(),
                "rep": f.rep,
                "figures": figs,
                "learner_cpu_s": num(f.learner_cpu_s),
                "bridge_cpu_s": f.bridge_cpu_s.map(|c| serde_json::json!({"learner_host": num(c.0), "actor_host": num(c.1)})),
                "bridge_exited_by_itself": f.bridge_exited.map(|e| serde_json::json!({"learner_host": e.0, "actor_host": e.1})),
                "link_bytes_host1": f.link_bytes.map(|l| serde_json::json!({"tx_to_learner": l.0, "rx_from_learner": l.1})),
                "actors_left_running": f.actors_left,
                "summary": f.summary,
            })
        })
        .collect();
    serde_json::json!({"context": context, "table": table, "runs": runs})
}
