//! The report of a training run: the paper's figures from `metrics.jsonl`, the checkpoints and
//! `eval.json` (Fig. 2 outcomes per monitoring window, Fig. 3 training curves, Fig. 4a mean
//! episode reward, Fig. 4b/4c the training step flown by an early and a late policy).

use std::path::{Path, PathBuf};

use plotters::prelude::*;
use quadgain_protocol::checkpoint::Checkpoint;
use serde_json::Value;

use crate::eval::{Trace, fly};
use crate::params::QuadParams;
use crate::plots::{PlotError, draw_err, padded_range, register_font};
use crate::policy::PolicyController;
use crate::task::Task;

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file of the run could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// `metrics.jsonl` has a line that is not JSON.
    #[error("{path}, line {line}: {message}")]
    BadMetrics {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// serde_json's message.
        message: String,
    },
    /// `metrics.jsonl` has no update yet.
    #[error("{0} holds no update yet: nothing to draw")]
    NoUpdates(PathBuf),
    /// A checkpoint could not be loaded.
    #[error(transparent)]
    Checkpoint(#[from] quadgain_protocol::checkpoint::CheckpointError),
    /// A plot could not be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// The report file could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// One line of a panel: label, colour and points.
struct Series {
    label: String,
    colour: RGBColor,
    points: Vec<(f64, f64)>,
    /// Draw markers instead of a line (a reference that is a single point).
    markers: bool,
}

/// One panel: title, axis labels and its lines.
struct Panel {
    title: String,
    x_label: String,
    y_label: String,
    series: Vec<Series>,
}

const BLUE: RGBColor = RGBColor(31, 119, 180);
const RED: RGBColor = RGBColor(214, 39, 40);
const GREEN: RGBColor = RGBColor(44, 160, 44);
const ORANGE: RGBColor = RGBColor(255, 127, 14);

/// Draw `panels` stacked vertically into one PNG.
fn draw_panels(path: &Path, title: &str, panels: &[Panel]) -> Result<(), PlotError> {
    register_font()?;
    let height = 330 * panels.len() as u32 + 50;
    let root = BitMapBackend::new(path, (900, height)).into_drawing_area();
    let err = draw_err(path);
    root.fill(&WHITE).map_err(|e| err(Box::new(e)))?;
    let root = root
        .titled(title, ("sans-serif", 26))
        .map_err(|e| err(Box::new(e)))?;
    for (area, panel) in root.split_evenly((panels.len(), 1)).iter().zip(panels) {
        let xs = panel
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| &p.0));
        let ys = panel
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| &p.1));
        let (x0, x1) = padded_range(xs, 1e-9);
        let (y0, y1) = padded_range(ys, 1e-6);
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(Box::new(e)))?;
        chart
            .configure_mesh()
            .x_desc(panel.x_label.as_str())
            .y_desc(panel.y_label.as_str())
            .draw()
            .map_err(|e| err(Box::new(e)))?;
        for s in &panel.series {
            let colour = s.colour;
            let drawn = if s.markers {
                chart.draw_series(
                    s.points
                        .iter()
                        .map(|&p| Cross::new(p, 8, colour.stroke_width(3))),
                )
            } else {
                chart.draw_series(LineSeries::new(
                    s.points.iter().copied(),
                    colour.stroke_width(2),
                ))
            };
            drawn
                .map_err(|e| err(Box::new(e)))?
                .label(s.label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(Box::new(e)))?;
    }
    root.present().map_err(|e| err(Box::new(e)))?;
    Ok(())
}

/// Read `metrics.jsonl` of a run.
pub fn read_metrics(run_dir: &Path) -> Result<Vec<Value>, ReportError> {
    let path = run_dir.join("metrics.jsonl");
    let text = std::fs::read_to_string(&path).map_err(|source| ReportError::Read {
        path: path.clone(),
        source,
    })?;
    let mut out = Vec::new();
    for (i, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        out.push(
            serde_json::from_str(line).map_err(|e| ReportError::BadMetrics {
                path: path.clone(),
                line: i + 1,
                message: e.to_string(),
            })?,
        );
    }
    if out.is_empty() {
        return Err(ReportError::NoUpdates(path));
    }
    Ok(out)
}

fn curve(metrics: &[Value], key: &str) -> Vec<(f64, f64)> {
    metrics
        .iter()
        .filter_map(|m| Some((m["env_steps"].as_f64()?, m[key].as_f64()?)))
        .collect()
}

fn series(label: &str, colour: RGBColor, points: Vec<(f64, f64)>) -> Series {
    Series {
        label: label.to_owned(),
        colour,
        points,
        markers: false,
    }
}

fn panel(title: &str, y_label: &str, series: Vec<Series>) -> Panel {
    Panel {
        title: title.to_owned(),
        x_label: "environment steps".to_owned(),
        y_label: y_label.to_owned(),
        series,
    }
}

/// Fly the training step task for 5 s with the policy of `ckpt`, recording the path.
fn fly_step(ckpt: &Path) -> Result<Trace, ReportError> {
    let c = Checkpoint::load(ckpt)?;
    let mut ctrl = PolicyController::new(c.params)
        .expect("a verified checkpoint holds a full parameter vector");
    let mut trace = Trace::default();
    fly(
        &mut ctrl,
        &QuadParams::default(),
        Task::training(),
        500,
        Some(&mut trace),
    );
    Ok(trace)
}

/// Write the report of `run_dir` into `run_dir/report/`; returns the files written.
/// `early` and `late` are the updates whose checkpoints fly the step task (the paper: 12, 28);
/// a missing checkpoint skips that figure with a note in the report.
pub fn write_report(run_dir: &Path, early: u64, late: u64) -> Result<Vec<PathBuf>, ReportError> {
    let metrics = read_metrics(run_dir)?;
    let out = run_dir.join("report");
    std::fs::create_dir_all(&out).map_err(|source| ReportError::Write {
        path: out.clone(),
        source,
    })?;
    let mut files = Vec::new();
    let mut notes = Vec::new();

    // Fig. 2: outcomes per monitoring window (the counts logged when a window closes).
    let window = |key: &str| -> Vec<(f64, f64)> {
        metrics
            .iter()
            .filter_map(|m| Some((m["env_steps"].as_f64()?, m[key].as_f64()?)))
            .collect()
    };
    let f2 = out.join("fig2_outcomes.png");
    draw_panels(
        &f2,
        "Episode outcomes per monitoring window",
        &[panel(
            "successes, deviations and time-outs per window",
            "episodes",
            vec![
                series("success", GREEN, window("window_successes")),
                series("deviation", RED, window("window_deviations")),
                series("time-out", ORANGE, window("window_timeouts")),
            ],
        )],
    )?;
    files.push(f2);

    // Fig. 3: training curves.
    let f3 = out.join("fig3_training.png");
    draw_panels(
        &f3,
        "Training curves",
        &[
            panel(
                "entropy loss",
                "entropy loss",
                vec![series(
                    "entropy loss",
                    BLUE,
                    curve(&metrics, "entropy_loss"),
                )],
            ),
            panel(
                "explained variance",
                "explained variance",
                vec![series(
                    "explained variance",
                    GREEN,
                    curve(&metrics, "explained_variance"),
                )],
            ),
            panel(
                "value loss",
                "value loss",
                vec![series("value loss", RED, curve(&metrics, "value_loss"))],
            ),
        ],
    )?;
    files.push(f3);

    // Fig. 4a: mean episode reward.
    let f4a = out.join("fig4a_reward.png");
    draw_panels(
        &f4a,
        "Mean episode reward (last 100 episodes)",
        &[panel(
            "mean episode reward",
            "reward",
            vec![series(
                "mean episode reward",
                BLUE,
                curve(&metrics, "mean_episode_reward"),
            )],
        )],
    )?;
    files.push(f4a);

    // Fig. 4b/4c: the step task flown by an early and a late policy.
    let ckpt = |u: u64| {
        run_dir
            .join("checkpoints")
            .join(format!("update-{u:04}.ckpt"))
    };
    let mut flights = Vec::new();
    for (u, colour) in [(early, ORANGE), (late, BLUE)] {
        if ckpt(u).exists() {
            flights.push((u, colour, fly_step(&ckpt(u))?));
        } else {
            notes.push(format!(
                "no checkpoint of update {u} ({}); its flight is not drawn",
                ckpt(u).display()
            ));
        }
    }
    if !flights.is_empty() {
        let path_series = |f: &dyn Fn(&Trace) -> Vec<(f64, f64)>| -> Vec<Series> {
            flights
                .iter()
                .map(|(u, c, t)| series(&format!("policy of update {u}"), *c, f(t)))
                .collect()
        };
        let reference = |f: &dyn Fn(&Trace) -> Vec<(f64, f64)>| f(&flights[0].2);
        let xy = |t: &Trace| t.px.iter().copied().zip(t.py.iter().copied()).collect();
        let xy_ref = |t: &Trace| {
            t.x_ref
                .iter()
                .copied()
                .zip(t.y_ref.iter().copied())
                .collect()
        };
        let xt = |t: &Trace| t.t.iter().copied().zip(t.px.iter().copied()).collect();
        let xt_ref = |t: &Trace| t.t.iter().copied().zip(t.x_ref.iter().copied()).collect();
        let yt = |t: &Trace| t.t.iter().copied().zip(t.py.iter().copied()).collect();
        let yt_ref = |t: &Trace| t.t.iter().copied().zip(t.y_ref.iter().copied()).collect();
        let with_ref = |mut v: Vec<Series>, r: Vec<(f64, f64)>| {
            v.push(series("reference", RGBColor(0, 0, 0), r));
            v
        };
        let f4b = out.join("fig4bc_step_task.png");
        draw_panels(
            &f4b,
            "Training step task flown by an early and a late policy",
            &[
                Panel {
                    title: "path (x–y); the reference is the goal point".into(),
                    x_label: "x (m)".into(),
                    y_label: "y (m)".into(),
                    series: {
                        let mut v = path_series(&xy);
                        let mut goal = reference(&xy_ref);
                        goal.dedup();
                        v.push(Series {
                            markers: true,
                            ..series("reference (goal)", RGBColor(0, 0, 0), goal)
                        });
                        v
                    },
                },
                Panel {
                    title: "x(t)".into(),
                    x_label: "t (s)".into(),
                    y_label: "x (m)".into(),
                    series: with_ref(path_series(&xt), reference(&xt_ref)),
                },
                Panel {
                    title: "y(t)".into(),
                    x_label: "t (s)".into(),
                    y_label: "y (m)".into(),
                    series: with_ref(path_series(&yt), reference(&yt_ref)),
                },
            ],
        )?;
        files.push(f4b);
    }

    // The live evaluator's ISE/ITSE against env steps (eval_curve.jsonl, when the run had one).
    match crate::curve::write_curve(run_dir, &out) {
        Ok(Some(p)) => files.push(p),
        Ok(None) => {}
        Err(e) => notes.push(format!("the live evaluation curve is not drawn: {e}")),
    }

    // The table and an index.
    let mut md = String::from("# Run report\n\n");
    if let Ok(text) = std::fs::read_to_string(run_dir.join("eval.json"))
        && let Ok(eval) = serde_json::from_str::<Value>(&text)
    {
        md += &format!(
            "Controller: {}.\n\n| trajectory | baseline ISE | ISE | ΔISE | baseline ITSE | ITSE | ΔITSE |\n|---|---|---|---|---|---|---|\n",
            eval["controller"].as_str().unwrap_or("?")
        );
        for t in eval["trajectories"].as_array().into_iter().flatten() {
            let f = |k: &str| t[k].as_f64().unwrap_or(f64::NAN);
            md += &format!(
                "| {} | {:.4} | {:.4} | {:+.1} % | {:.4} | {:.4} | {:+.1} % |\n",
                t["name"].as_str().unwrap_or("?"),
                f("baseline_ise"),
                f("ise"),
                f("ise_change_pct"),
                f("baseline_itse"),
                f("itse"),
                f("itse_change_pct")
            );
        }
        if let Some(d) = eval["safety_divergences"].as_u64() {
            md += &format!("\nSafety envelope: diverges on {d} of 80 setpoint steps.\n");
        }
    } else {
        notes.push("no eval.json in the run directory; no table".into());
    }
    md += "\nFigures:\n\n";
    for f in &files {
        if let Some(name) = f.file_name() {
            md += &format!("- [{0}]({0})\n", name.to_string_lossy());
        }
    }
    for n in &notes {
        md += &format!("\nNote: {n}.\n");
    }
    let index = out.join("report.md");
    std::fs::write(&index, md).map_err(|source| ReportError::Write {
        path: index.clone(),
        source,
    })?;
    files.push(index);
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadgain_protocol::checkpoint::{AdamState, CheckpointHeader, RngState};
    use quadgain_protocol::layout::N_PARAMS;

    fn run_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("qg-report-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("checkpoints")).unwrap();
        d
    }

    fn is_png(p: &Path) -> bool {
        std::fs::read(p).is_ok_and(|b| b.len() > 5000 && b.starts_with(b"\x89PNG\r\n\x1a\n"))
    }

    #[test]
    fn a_run_directory_gives_every_figure_and_the_table() {
        let d = run_dir("full");
        let mut lines = String::new();
        for u in 1..=4u64 {
            let w = u % 2 == 0;
            lines += &serde_json::json!({
                "update": u, "env_steps": u * 6144, "entropy_loss": -8.5 + 0.1 * u as f64,
                "explained_variance": 0.2 * u as f64, "value_loss": 1.0 / u as f64,
                "mean_episode_reward": u as f64,
                "window_successes": if w { Some(50 + u) } else { None },
                "window_deviations": if w { Some(0) } else { None },
                "window_timeouts": if w { Some(1) } else { None },
            })
            .to_string();
            lines.push('\n');
        }
        std::fs::write(d.join("metrics.jsonl"), lines).unwrap();
        let ckpt = Checkpoint {
            header: CheckpointHeader {
                run_config: "{}".into(),
                policy_version: 12,
                env_steps: 0,
                update_index: 12,
            },
            params: vec![0.0; N_PARAMS],
            adam: AdamState::zeros(N_PARAMS),
            rng: RngState {
                seed: [0; 32],
                stream: 0,
                word_pos: 0,
            },
        };
        ckpt.save(&d.join("checkpoints/update-0012.ckpt")).unwrap();
        let files = write_report(&d, 12, 28).unwrap();
        for name in [
            "fig2_outcomes.png",
            "fig3_training.png",
            "fig4a_reward.png",
            "fig4bc_step_task.png",
        ] {
            let p = d.join("report").join(name);
            assert!(files.contains(&p) && is_png(&p), "{name}");
        }
        let md = std::fs::read_to_string(d.join("report/report.md")).unwrap();
        assert!(md.contains("no checkpoint of update 28"), "{md}");
        assert!(md.contains("no eval.json"), "{md}");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn a_run_without_metrics_is_a_named_error() {
        let d = run_dir("empty");
        let err = write_report(&d, 12, 28).unwrap_err().to_string();
        assert!(err.contains("metrics.jsonl"), "{err}");
        std::fs::write(d.join("metrics.jsonl"), "{\"update\": 1}\nnot json\n").unwrap();
        let err = write_report(&d, 12, 28).unwrap_err().to_string();
        assert!(err.contains("line 2"), "{err}");
        std::fs::remove_dir_all(&d).ok();
    }
}
