//! The live evaluator's curve: ISE and ITSE of every scored policy version against environment
//! steps, from `eval_curve.jsonl`, with each trajectory's baseline as a dashed line.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::follow::CurveLine;
use crate::plots::{PlotError, draw_err, padded_range, register_font};
use quadgain_protocol::run_dir::RunDir;

/// File name of the figure in the report directory.
pub const CURVE_PNG: &str = "fig_live_ise.png";

/// Why the curve could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum CurveError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A line is not a curve line.
    #[error("{path}, line {line}: {message}")]
    BadLine {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// serde_json's message.
        message: String,
    },
    /// Drawing failed.
    #[error(transparent)]
    Plot(#[from] PlotError),
}

/// Read `RUN_DIR/eval_curve.jsonl`; `None` when the run had no live evaluator.
pub fn read_curve(run_dir: &Path) -> Result<Option<Vec<CurveLine>>, CurveError> {
    let path = RunDir::new(run_dir).eval_curve();
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(CurveError::Read { path, source }),
    };
    let mut lines = Vec::new();
    for (i, l) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        lines.push(serde_json::from_str(l).map_err(|e| CurveError::BadLine {
            path: path.clone(),
            line: i + 1,
            message: e.to_string(),
        })?);
    }
    Ok(Some(lines))
}

const COLOURS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
];

/// Draw `out_dir/fig_live_ise.png` from the run's curve; `None` when there is no curve (or no
/// line with known environment steps).
pub fn write_curve(run_dir: &Path, out_dir: &Path) -> Result<Option<PathBuf>, CurveError> {
    let Some(lines) = read_curve(run_dir)? else {
        return Ok(None);
    };
    let lines: Vec<&CurveLine> = lines.iter().filter(|l| l.env_steps.is_some()).collect();
    let Some(first) = lines.first() else {
        return Ok(None);
    };
    let names: Vec<&str> = first.trajectories.iter().map(|t| t.name.as_str()).collect();
    let path = out_dir.join(CURVE_PNG);
    draw(&path, &lines, &names)?;
    Ok(Some(path))
}

/// One trajectory's line in a panel: its scores against env steps and its baseline.
struct TrajectorySeries<'a> {
    name: &'a str,
    points: Vec<(f64, f64)>,
    baseline: f64,
}

fn draw(path: &Path, lines: &[&CurveLine], names: &[&str]) -> Result<(), PlotError> {
    register_font()?;
    let err = draw_err(path);
    let root = BitMapBackend::new(path, (900, 760)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(Box::new(e)))?;
    let root = root
        .titled(
            "Live evaluation: each policy version as training broadcast it",
            ("sans-serif", 24),
        )
        .map_err(|e| err(Box::new(e)))?;
    type Pick = fn(&crate::eval::TrajectoryScore) -> (f64, f64);
    let metrics: [(&str, &str, Pick); 2] = [
        ("ISE", "ISE (m²·s)", |t| (t.ise, t.baseline_ise)),
        ("ITSE", "ITSE (m²·s²)", |t| (t.itse, t.baseline_itse)),
    ];
    for (area, (what, y_label, pick)) in root.split_evenly((2, 1)).iter().zip(metrics) {
        let series: Vec<TrajectorySeries> = names
            .iter()
            .map(|&name| {
                let mut baseline = f64::NAN;
                let pts = lines
                    .iter()
                    .filter_map(|l| {
                        let t = l.trajectories.iter().find(|t| t.name == name)?;
                        let (v, b) = pick(t);
                        baseline = b;
                        Some((l.env_steps? as f64, v))
                    })
                    .collect();
                TrajectorySeries {
                    name,
                    points: pts,
                    baseline,
                }
            })
            .collect();
        let xs: Vec<f64> = series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.0))
            .collect();
        let ys: Vec<f64> = series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1).chain([s.baseline]))
            .collect();
        let (x0, x1) = padded_range(xs.iter(), 1.0);
        let (y0, y1) = padded_range(ys.iter(), 1e-6);
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("{what} of the three evaluation trajectories (dashed: baseline gains)"),
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0.max(0.0)..x1, y0.max(0.0)..y1)
            .map_err(|e| err(Box::new(e)))?;
        chart
            .configure_mesh()
            .x_desc("environment steps")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_desc(y_label)
            .draw()
            .map_err(|e| err(Box::new(e)))?;
        for (i, s) in series.iter().enumerate() {
            let (name, pts, baseline) = (s.name, &s.points, &s.baseline);
            let c = COLOURS[i % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
                .map_err(|e| err(Box::new(e)))?
                .label(format!("{name} (policy)"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))
                .map_err(|e| err(Box::new(e)))?;
            if baseline.is_finite() {
                chart
                    .draw_series(DashedLineSeries::new(
                        [(x0.max(0.0), *baseline), (x1, *baseline)],
                        8,
                        6,
                        c.stroke_width(1),
                    ))
                    .map_err(|e| err(Box::new(e)))?;
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(Box::new(e)))?;
    }
    root.present().map_err(|e| err(Box::new(e)))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::TrajectoryScore;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("qg-curve-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn line(v: u64, steps: Option<u64>, ise: f64) -> String {
        let t = |name: &str, k: f64| TrajectoryScore {
            name: name.into(),
            steps: 100,
            ise: ise * k,
            itse: 2.0 * ise * k,
            baseline_ise: 0.3 * k,
            baseline_itse: 0.6 * k,
            ise_change_pct: 0.0,
            itse_change_pct: 0.0,
            trace: None,
        };
        serde_json::to_string(&CurveLine {
            policy_version: v,
            env_steps: steps,
            source: "broadcast".into(),
            skipped_before: 0,
            eval_s: 0.05,
            trajectories: vec![
                t("waypoints", 1.0),
                t("circle", 1.2),
                t("figure_eight", 1.4),
            ],
            safety_diverged: 0,
            safety_steps: 80,
        })
        .unwrap()
    }

    #[test]
    fn a_curve_is_drawn_and_a_run_without_one_draws_nothing() {
        let d = dir("draw");
        assert!(write_curve(&d, &d).unwrap().is_none());
        let text = [
            line(0, Some(0), 0.3),
            line(3, None, 0.2),
            line(4, Some(24576), 0.15),
            line(9, Some(55296), 0.1),
        ]
        .join("\n");
        std::fs::write(RunDir::new(&d).eval_curve(), text).unwrap();
        assert_eq!(read_curve(&d).unwrap().unwrap().len(), 4);
        let p = write_curve(&d, &d)
            .unwrap()
            .expect("a curve with steps is drawn");
        let png = std::fs::read(&p).unwrap();
        assert!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 5000);
        std::fs::write(RunDir::new(&d).eval_curve(), "{\"policy_version\": 1}\n").unwrap();
        let e = write_curve(&d, &d).unwrap_err().to_string();
        assert!(e.contains("line 1"), "{e}");
        std::fs::remove_dir_all(&d).ok();
    }
}
