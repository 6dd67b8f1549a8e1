//! PNG plots of evaluated flights: x–y path against the reference, and the gains over time,
//! for one controller or several side by side (the report's Fig. 5 and 6).

use crate::eval::{EvalReport, Trace};
use plotters::prelude::*;
use plotters::style::FontStyle;
use quadgain_mdp::gains::GAIN_NAMES;
use quadgain_protocol::action_map::GainRanges;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use thiserror::Error;

/// DejaVu Sans, embedded so plots render the same on every machine.
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Plot size, pixels.
const SIZE: (u32, u32) = (900, 800);

/// Units of the gains, action order.
pub(crate) const GAIN_UNITS: [&str; 6] = ["1/s", "rad·s/m", "1/s", "N·s/rad", "1/s", "N·s/m"];

/// Line colours of the six gain panels (dark enough on white).
const GAIN_COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
];

/// Why a plot could not be written.
#[derive(Debug, Error)]
pub enum PlotError {
    /// The embedded font was rejected by plotters.
    #[error("the embedded DejaVuSans.ttf could not be registered as a font")]
    Font,
    /// A trajectory was evaluated without `record`, so it has no trace.
    #[error("trajectory {0} has no recorded trace (evaluate with record = true)")]
    MissingTrace(String),
    /// A trace has no steps.
    #[error("trajectory {0} has an empty trace")]
    EmptyTrace(String),
    /// The output directory could not be created.
    #[error("cannot create plot directory {path}: {source}")]
    Dir {
        /// Directory.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// Drawing or encoding failed.
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// File being drawn.
        path: PathBuf,
        /// plotters' message.
        message: String,
    },
}

pub(crate) fn register_font() -> Result<(), PlotError> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
    });
    if ok { Ok(()) } else { Err(PlotError::Font) }
}

/// `(min, max)` of `values` widened by 5 % (and to at least ±`floor` around the centre).
pub(crate) fn padded_range<'a>(values: impl Iterator<Item = &'a f64>, floor: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let half = ((hi - lo) / 2.0 * 1.05).max(floor);
    let mid = (hi + lo) / 2.0;
    (mid - half, mid + half)
}

/// Write `<dir>/<name>_path.png` and `<dir>/<name>_gains.png` for every trajectory of
/// `report`; returns the files written.
pub fn write_plots(report: &EvalReport, dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|source| PlotError::Dir {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut files = Vec::new();
    for t in &report.trajectories {
        let trace = t
            .trace
            .as_ref()
            .ok_or_else(|| PlotError::MissingTrace(t.name.clone()))?;
        if trace.t.is_empty() {
            return Err(PlotError::EmptyTrace(t.name.clone()));
        }
        let path = dir.join(format!("{}_path.png", t.name));
        plot_path(trace, &format!("{} — {}", t.name, report.controller), &path)?;
        files.push(path);
        let path = dir.join(format!("{}_gains.png", t.name));
        plot_gains(
            trace,
            &format!("{} — {} gains", t.name, report.controller),
            &path,
        )?;
        files.push(path);
    }
    Ok(files)
}

pub(crate) fn draw_err(path: &Path) -> impl Fn(Box<dyn std::error::Error + '_>) -> PlotError + '_ {
    move |e| PlotError::Draw {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// x–y path flown against the reference, equal scales, to `path`.
pub fn plot_path(trace: &Trace, title: &str, path: &Path) -> Result<(), PlotError> {
    register_font()?;
    let err = draw_err(path);
    let (x0, x1) = padded_range(trace.px.iter().chain(&trace.x_ref), 0.5);
    let (y0, y1) = padded_range(trace.py.iter().chain(&trace.y_ref), 0.5);
    // Equal metres per pixel on both axes (plot area is about 780 × 680 px).
    let half = ((x1 - x0) / 780.0).max((y1 - y0) / 680.0) / 2.0;
    let (xm, ym) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (x0, x1, y0, y1) = (
        xm - half * 780.0,
        xm + half * 780.0,
        ym - half * 680.0,
        ym + half * 680.0,
    );

    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(Box::new(e)))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 28))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(65)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(Box::new(e)))?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style(("sans-serif", 18))
        .axis_desc_style(("sans-serif", 20))
        .draw()
        .map_err(|e| err(Box::new(e)))?;
    let reference = trace.x_ref.iter().zip(&trace.y_ref).map(|(&x, &y)| (x, y));
    chart
        .draw_series(LineSeries::new(reference, BLACK.stroke_width(2)))
        .map_err(|e| err(Box::new(e)))?
        .label("reference")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 25, y)], BLACK.stroke_width(2)));
    let flown = trace.px.iter().zip(&trace.py).map(|(&x, &y)| (x, y));
    chart
        .draw_series(LineSeries::new(flown, RED.stroke_width(2)))
        .map_err(|e| err(Box::new(e)))?
        .label("flown")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 25, y)], RED.stroke_width(2)));
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 18))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| err(Box::new(e)))?;
    root.present().map_err(|e| err(Box::new(e)))?;
    Ok(())
}

/// The six gains over time, one panel each, to `path`; each panel's y axis spans the gain's
/// SPEC range (widened if the trace leaves it) plus 5 %.
pub fn plot_gains(trace: &Trace, title: &str, path: &Path) -> Result<(), PlotError> {
    register_font()?;
    let err = draw_err(path);
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(Box::new(e)))?;
    let root = root
        .titled(title, ("sans-serif", 28))
        .map_err(|e| err(Box::new(e)))?;
    let t_end = trace.t.last().copied().unwrap_or(1.0);
    for (i, panel) in root.split_evenly((3, 2)).iter().enumerate() {
        let values: Vec<f64> = trace.gains.iter().map(|g| g[i]).collect();
        let range = GainRanges::SPEC.to_array()[i];
        let (lo, hi) = padded_range(values.iter().chain([&range.lo, &range.hi]), 0.0);
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!("{} ({})", GAIN_NAMES[i], GAIN_UNITS[i]),
                ("sans-serif", 20),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..t_end, lo..hi)
            .map_err(|e| err(Box::new(e)))?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .x_labels(6)
            .y_labels(5)
            .draw()
            .map_err(|e| err(Box::new(e)))?;
        let series = trace.t.iter().copied().zip(values.iter().copied());
        chart
            .draw_series(LineSeries::new(series, GAIN_COLOURS[i].stroke_width(2)))
            .map_err(|e| err(Box::new(e)))?;
    }
    root.present().map_err(|e| err(Box::new(e)))?;
    Ok(())
}

/// A white RGB canvas of `size` pixels for `BitMapBackend::with_buffer`.
pub(crate) fn canvas(size: (u32, u32)) -> Vec<u8> {
    vec![255; size.0 as usize * size.1 as usize * 3]
}

/// Save the RGB `buf` of `size` pixels to `path` as an 8-bit palette PNG: the 256 most
/// frequent colours exactly (white, the lines, the text), every other (anti-aliasing blends) as
/// the nearest of them. A third of the size of plotters' RGB PNG, the same to the eye.
pub(crate) fn save_indexed(path: &Path, size: (u32, u32), buf: &[u8]) -> Result<(), PlotError> {
    use std::collections::HashMap;
    let err = |message: String| PlotError::Draw {
        path: path.to_path_buf(),
        message,
    };
    let mut counts: HashMap<[u8; 3], u32> = HashMap::new();
    for p in buf.chunks_exact(3) {
        *counts.entry([p[0], p[1], p[2]]).or_default() += 1;
    }
    let mut colours: Vec<([u8; 3], u32)> = counts.into_iter().collect();
    // Most frequent first; ties by colour, so the palette does not depend on hash order.
    colours.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    colours.truncate(256);
    let palette: Vec<[u8; 3]> = colours.iter().map(|c| c.0).collect();
    let mut index: HashMap<[u8; 3], u8> = palette
        .iter()
        .enumerate()
        .map(|(i, &c)| (c, i as u8))
        .collect();
    let mut pixels = Vec::with_capacity(buf.len() / 3);
    for p in buf.chunks_exact(3) {
        let c = [p[0], p[1], p[2]];
        let i = *index.entry(c).or_insert_with(|| {
            let d =
                |q: &[u8; 3]| -> i32 { (0..3).map(|k| (q[k] as i32 - c[k] as i32).pow(2)).sum() };
            (0..palette.len())
                .min_by_key(|&k| d(&palette[k]))
                .map_or(0, |k| k as u8)
        });
        pixels.push(i);
    }
    let file = std::fs::File::create(path).map_err(|e| err(e.to_string()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), size.0, size.1);
    enc.set_color(png::ColorType::Indexed);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_palette(palette.concat());
    enc.set_compression(png::Compression::Best);
    let mut writer = enc.write_header().map_err(|e| err(e.to_string()))?;
    writer
        .write_image_data(&pixels)
        .map_err(|e| err(e.to_string()))?;
    writer.finish().map_err(|e| err(e.to_string()))
}

/// One controller's flight in a comparison figure.
#[derive(Debug, Clone, Copy)]
pub struct Flown<'a> {
    /// Legend label, e.g. `policy`.
    pub label: &'a str,
    /// Line colour.
    pub colour: RGBColor,
    /// The recorded flight.
    pub trace: &'a Trace,
}

/// One panel of [`plot_paths_compare`]: a trajectory and the flights on it.
#[derive(Debug, Clone)]
pub struct PathPanel<'a> {
    /// Panel caption, e.g. the trajectory's name.
    pub caption: String,
    /// The flights; the reference is taken from the first.
    pub flights: Vec<Flown<'a>>,
}

/// Height of the legend strip under comparison figures, px.
const LEGEND_H: u32 = 56;

/// A legend of coloured line samples, centred in `area` (one row).
fn legend_strip<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    entries: &[(&str, RGBColor)],
    path: &Path,
) -> Result<(), PlotError> {
    let err = draw_err(path);
    let (w, h) = area.dim_in_pixel();
    // DejaVu Sans at 22 px: about 12 px per character; 40 px of sample and gap per entry.
    let widths: Vec<i32> = entries
        .iter()
        .map(|(l, _)| 40 + 12 * l.chars().count() as i32 + 36)
        .collect();
    let mut x = (w as i32 - widths.iter().sum::<i32>()).max(0) / 2;
    let y = h as i32 / 2;
    for ((label, colour), width) in entries.iter().zip(widths) {
        area.draw(&PathElement::new(
            vec![(x, y), (x + 32, y)],
            colour.stroke_width(4),
        ))
        .map_err(|e| err(Box::new(e)))?;
        area.draw(&Text::new(
            label.to_string(),
            (x + 40, y - 11),
            ("sans-serif", 22),
        ))
        .map_err(|e| err(Box::new(e)))?;
        x += width;
    }
    Ok(())
}

/// Legend entries of `flights`, the reference first when `reference`.
fn entries<'a>(flights: &[Flown<'a>], reference: bool) -> Vec<(&'a str, RGBColor)> {
    let mut v = Vec::new();
    if reference {
        v.push(("reference", BLACK));
    }
    v.extend(flights.iter().map(|f| (f.label, f.colour)));
    v
}

/// x–y paths of several controllers on each trajectory, one panel per trajectory in a row,
/// equal scales in every panel, the reference in black, one legend under the panels.
pub fn plot_paths_compare(
    panels: &[PathPanel<'_>],
    title: &str,
    path: &Path,
) -> Result<(), PlotError> {
    register_font()?;
    let err = draw_err(path);
    let n = panels.len().max(1) as u32;
    let (panel_w, panel_h) = (620u32, 600u32);
    let size = (panel_w * n, panel_h + 50 + LEGEND_H);
    let mut buf = canvas(size);
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(Box::new(e)))?;
        let root = root
            .titled(title, ("sans-serif", 30))
            .map_err(|e| err(Box::new(e)))?;
        let (top, bottom) = root.split_vertically(panel_h);
        let first = panels
            .first()
            .map(|p| p.flights.clone())
            .unwrap_or_default();
        legend_strip(&bottom, &entries(&first, true), path)?;
        for (area, panel) in top
            .split_evenly((1, panels.len().max(1)))
            .iter()
            .zip(panels)
        {
            let Some(lead) = panel.flights.first() else {
                continue;
            };
            let xs = panel
                .flights
                .iter()
                .flat_map(|f| f.trace.px.iter())
                .chain(&lead.trace.x_ref);
            let ys = panel
                .flights
                .iter()
                .flat_map(|f| f.trace.py.iter())
                .chain(&lead.trace.y_ref);
            let (x0, x1) = padded_range(xs, 0.5);
            let (y0, y1) = padded_range(ys, 0.5);
            // Equal metres per pixel: the plot area is the panel less margins, caption and labels.
            let (aw, ah) = area.dim_in_pixel();
            let (pw, ph) = (
                (aw as f64 - 20.0 - 70.0).max(50.0),
                (ah as f64 - 20.0 - 40.0 - 50.0).max(50.0),
            );
            let half = ((x1 - x0) / pw).max((y1 - y0) / ph) / 2.0;
            let (xm, ym) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.caption, ("sans-serif", 24))
                .margin(10)
                .x_label_area_size(50)
                .y_label_area_size(70)
                .build_cartesian_2d(
                    xm - half * pw..xm + half * pw,
                    ym - half * ph..ym + half * ph,
                )
                .map_err(|e| err(Box::new(e)))?;
            chart
                .configure_mesh()
                // No minor grid: cleaner, and smaller files.
                .light_line_style(WHITE)
                .x_desc("x (m)")
                .y_desc("y (m)")
                .label_style(("sans-serif", 18))
                .axis_desc_style(("sans-serif", 20))
                .draw()
                .map_err(|e| err(Box::new(e)))?;
            let reference = lead
                .trace
                .x_ref
                .iter()
                .zip(&lead.trace.y_ref)
                .map(|(&x, &y)| (x, y));
            chart
                .draw_series(LineSeries::new(reference, BLACK.stroke_width(2)))
                .map_err(|e| err(Box::new(e)))?;
            for f in &panel.flights {
                let flown = f.trace.px.iter().zip(&f.trace.py).map(|(&x, &y)| (x, y));
                chart
                    .draw_series(LineSeries::new(flown, f.colour.stroke_width(2)))
                    .map_err(|e| err(Box::new(e)))?;
            }
        }
        root.present().map_err(|e| err(Box::new(e)))?;
    }
    save_indexed(path, size, &buf)?;
    Ok(())
}

/// The six gains over time of several controllers on one trajectory, one panel per gain
/// (its SPEC range, widened if a trace leaves it, plus 5 %), one legend under the panels.
pub fn plot_gains_compare(
    flights: &[Flown<'_>],
    title: &str,
    path: &Path,
) -> Result<(), PlotError> {
    register_font()?;
    let err = draw_err(path);
    let size = (1100, 960 + LEGEND_H);
    let mut buf = canvas(size);
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(Box::new(e)))?;
        let root = root
            .titled(title, ("sans-serif", 28))
            .map_err(|e| err(Box::new(e)))?;
        let (top, bottom) = root.split_vertically(900);
        legend_strip(&bottom, &entries(flights, false), path)?;
        let t_end = flights
            .iter()
            .filter_map(|f| f.trace.t.last().copied())
            .fold(0.0, f64::max)
            .max(1e-3);
        for (i, panel) in top.split_evenly((3, 2)).iter().enumerate() {
            let range = GainRanges::SPEC.to_array()[i];
            let values = flights
                .iter()
                .flat_map(|f| f.trace.gains.iter().map(move |g| g[i]));
            let values: Vec<f64> = values.collect();
            let (lo, hi) = padded_range(values.iter().chain([&range.lo, &range.hi]), 0.0);
            let mut chart = gain_panel(panel, i, 0.0..t_end, (lo, hi), "t (s)", path)?;
            for f in flights {
                let series = f
                    .trace
                    .t
                    .iter()
                    .copied()
                    .zip(f.trace.gains.iter().map(|g| g[i]));
                chart
                    .draw_series(LineSeries::new(series, f.colour.stroke_width(2)))
                    .map_err(|e| err(Box::new(e)))?;
            }
        }
        root.present().map_err(|e| err(Box::new(e)))?;
    }
    save_indexed(path, size, &buf)?;
    Ok(())
}

/// One of the six panels of the side-by-side gain figures ([`plot_gains_compare`],
/// [`plot_gains_vs_error`]): gain `i`'s name and unit as caption, x over `x` labelled
/// `x_desc`, y over `lo..hi` in the gain's unit, the mesh drawn without a minor grid
/// (cleaner, and smaller files).
fn gain_panel<'a, DB: DrawingBackend>(
    panel: &'a DrawingArea<DB, plotters::coord::Shift>,
    i: usize,
    x: std::ops::Range<f64>,
    (lo, hi): (f64, f64),
    x_desc: &str,
    path: &Path,
) -> Result<
    ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    PlotError,
> {
    let err = draw_err(path);
    let mut chart = ChartBuilder::on(panel)
        .caption(
            format!("{} ({})", GAIN_NAMES[i], GAIN_UNITS[i]),
            ("sans-serif", 22),
        )
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(x, lo..hi)
        .map_err(|e| err(Box::new(e)))?;
    chart
        .configure_mesh()
        .light_line_style(WHITE)
        .x_desc(x_desc)
        .y_desc(GAIN_UNITS[i])
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .x_labels(6)
        .y_labels(5)
        .draw()
        .map_err(|e| err(Box::new(e)))?;
    Ok(chart)
}

/// Most policy points drawn in one panel of [`plot_gains_vs_error`] (evenly thinned beyond).
const MAX_SCATTER_POINTS: usize = 12_000;

/// `fig_gains_vs_error.png`: each gain against the error magnitude it is scheduled on
/// (`|e_x|` for Kpx, KpVx, Kpθ, Kpω; `|e_y|` for Kpy, KpVy), six panels with the gains' units:
/// the policy's choices over the suite flights as a scatter (when given), the tuned schedule as
/// its curve, the tuned static gains as a horizontal line; one legend under the panels.
pub fn plot_gains_vs_error(
    policy: Option<&[crate::suite::GainSample]>,
    schedule: &crate::schedule::GainSchedule,
    tuned_static: &quadgain_mdp::gains::Gains,
    path: &Path,
) -> Result<(), PlotError> {
    register_font()?;
    let err = draw_err(path);
    let size = (1100, 960 + LEGEND_H);
    let (c_policy, c_schedule, c_static) = (
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
    );
    let mut legend = Vec::new();
    if policy.is_some() {
        legend.push(("policy (suite flights)", c_policy));
    }
    legend.push(("tuned schedule", c_schedule));
    legend.push(("tuned static", c_static));
    let mut buf = canvas(size);
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(Box::new(e)))?;
        let root = root
            .titled(
                "Gains against the measured position error",
                ("sans-serif", 28),
            )
            .map_err(|e| err(Box::new(e)))?;
        let (top, bottom) = root.split_vertically(900);
        legend_strip(&bottom, &legend, path)?;
        // Action order [Kpx, KpVx, Kpθ, Kpω, Kpy, KpVy]: the first four on |e_x|.
        let on_x = |i: usize| i < 4;
        let samples = policy.unwrap_or(&[]);
        let err_of = |g: &crate::suite::GainSample, i: usize| {
            if on_x(i) { g.ex_abs_m } else { g.ey_abs_m }
        };
        let scale = |i: usize| {
            if on_x(i) {
                schedule.scale_x_m
            } else {
                schedule.scale_y_m
            }
        };
        let stride = samples.len().div_ceil(MAX_SCATTER_POINTS).max(1);
        for (i, panel) in top.split_evenly((3, 2)).iter().enumerate() {
            let range = GainRanges::SPEC.to_array()[i];
            let e_max = samples
                .iter()
                .map(|g| err_of(g, i))
                .filter(|e| e.is_finite())
                .fold(1.5 * scale(i), f64::max)
                .min(10.0);
            let (lo, hi) = padded_range([range.lo, range.hi].iter(), 0.0);
            let axis = if on_x(i) { "|e_x| (m)" } else { "|e_y| (m)" };
            let mut chart = gain_panel(panel, i, 0.0..e_max, (lo, hi), axis, path)?;
            let points = samples
                .iter()
                .step_by(stride)
                .map(|g| (err_of(g, i), g.gains.to_array()[i]))
                .filter(|(e, g)| e.is_finite() && g.is_finite() && *e <= e_max);
            chart
                .draw_series(points.map(|p| Circle::new(p, 2, c_policy.mix(0.35).filled())))
                .map_err(|e| err(Box::new(e)))?;
            let curve = (0..=400).map(|k| {
                let e = e_max * f64::from(k) / 400.0;
                let g = if on_x(i) {
                    schedule.gains_at(e, 0.0)
                } else {
                    schedule.gains_at(0.0, e)
                };
                (e, g.to_array()[i])
            });
            chart
                .draw_series(LineSeries::new(curve, c_schedule.stroke_width(3)))
                .map_err(|e| err(Box::new(e)))?;
            let st = tuned_static.to_array()[i];
            chart
                .draw_series(LineSeries::new(
                    [(0.0, st), (e_max, st)],
                    c_static.stroke_width(3),
                ))
                .map_err(|e| err(Box::new(e)))?;
        }
        root.present().map_err(|e| err(Box::new(e)))?;
    }
    save_indexed(path, size, &buf)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Decode a PNG to RGB.
    fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
        let mut d = png::Decoder::new(std::fs::File::open(path).unwrap());
        d.set_transformations(png::Transformations::EXPAND);
        let mut r = d.read_info().unwrap();
        assert_eq!(r.info().color_type, png::ColorType::Indexed);
        let mut out = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut out).unwrap();
        out.truncate(info.buffer_size());
        (info.width, info.height, out)
    }

    #[test]
    fn palette_png_keeps_the_256_most_frequent_colours_exactly() {
        // White, a red row of 40 pixels, and 255 single pixels (i, i, 0), i = 0..=254: 257
        // colours. Kept: white, red, and (0,0,0) … (253,253,0) (ties go by colour); the pixel
        // (254,254,0) becomes its nearest kept colour, (253,253,0).
        let (w, h) = (40u32, 30u32);
        let mut buf = canvas((w, h));
        let mut put = |k: usize, c: [u8; 3]| buf[3 * k..3 * k + 3].copy_from_slice(&c);
        for x in 0..40 {
            put(x, [200, 0, 0]);
        }
        for i in 0..255usize {
            put(40 + i, [i as u8, i as u8, 0]);
        }
        let path = std::env::temp_dir().join(format!("qg-palette-{}.png", std::process::id()));
        save_indexed(&path, (w, h), &buf).unwrap();
        let (dw, dh, rgb) = decode(&path);
        assert_eq!((dw, dh), (w, h));
        let mut want = buf.clone();
        want[3 * (40 + 254)..3 * (40 + 255)].copy_from_slice(&[253, 253, 0]);
        assert_eq!(rgb, want);
        std::fs::remove_file(&path).ok();
    }
}
