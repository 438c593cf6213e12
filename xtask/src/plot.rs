//! The house style for every plot the project writes (PNG through `plotters`).
//!
//! A [`Figure`] is a title, one legend for the whole figure and a row of [`Panel`]s; each panel
//! has its axes, its curves (series `i` of every panel is legend entry `i`, in one colour) and a
//! one-line caption under it. The style, kept here so that every plot follows it:
//!
//! - axis ranges come from the data, padded so that no marker sits on the frame, and never
//!   narrower than the axis's `min_span` (an all-zero curve shows as zero on a readable axis,
//!   not on `0..0.001`); `include_zero` keeps zero on the axis;
//! - tick labels carry as many decimals as their spacing needs and no more;
//! - the label areas are sized from the measured width of the tick labels, so an axis label
//!   never overlaps them, and the right margin leaves room for the last x tick label;
//! - the legend sits in its own strip above the panels, never on the data;
//! - every panel has a one-line caption saying what it shows (shrunk to fit if long).

use anyhow::{Result, anyhow};
use plotters::coord::ranged1d::Ranged;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

/// The font family every text uses (the DejaVu Sans shipped under `assets/fonts/`).
pub const FAMILY: &str = "sans-serif";
/// Size of one panel's plotting area with its axes, pixels.
pub const PANEL_SIZE_PX: (u32, u32) = (520, 400);
/// Font sizes, pixels.
const TITLE_PX: u32 = 24;
const AXIS_LABEL_PX: u32 = 16;
const TICK_PX: u32 = 14;
const LEGEND_PX: u32 = 15;
const CAPTION_PX: u32 = 14;
/// Heights of the title, legend and caption strips, pixels.
const TITLE_H: u32 = 40;
const LEGEND_H: u32 = 30;
const CAPTION_H: u32 = 30;
/// Number of tick labels asked for per axis.
const TICKS: usize = 6;

/// The colours of legend entries 0, 1, ... (matplotlib's tab10).
pub const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// One axis of a panel.
#[derive(Debug, Clone)]
pub struct Axis {
    /// The label, with its unit: `force [N]`.
    pub label: String,
    /// The narrowest range shown, in the axis's unit.
    pub min_span: f64,
    /// Whether zero is always on the axis.
    pub include_zero: bool,
}

impl Axis {
    /// An axis labelled `label`, at least `min_span` wide, with zero on it.
    pub fn new(label: impl Into<String>, min_span: f64) -> Self {
        Self {
            label: label.into(),
            min_span,
            include_zero: true,
        }
    }
}

/// One panel: axes, curves and a caption.
#[derive(Debug, Clone)]
pub struct Panel {
    /// The x axis.
    pub x: Axis,
    /// The y axis.
    pub y: Axis,
    /// Curves; curve `i` is legend entry `i` of the figure.
    pub series: Vec<Vec<(f64, f64)>>,
    /// One line under the panel saying what it shows.
    pub caption: String,
}

/// A figure: a title, one legend and a row of panels.
#[derive(Debug, Clone)]
pub struct Figure {
    /// The title.
    pub title: String,
    /// Legend entries, one per series index.
    pub legend: Vec<String>,
    /// The panels, left to right.
    pub panels: Vec<Panel>,
}

/// Registers the shipped font with plotters (once per process).
pub fn register_font() -> Result<()> {
    // plotters keeps a registered font for the life of the process, so the bytes are read once
    // from the assets directory (`MEMBRANE_ASSETS` reaches it) and kept.
    static REGISTERED: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    let registered = REGISTERED.get_or_init(|| {
        let path = membrane_scene::assets_dir().join("fonts/DejaVuSans.ttf");
        let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font(FAMILY, FontStyle::Normal, bytes)
            .map_err(|_| format!("{}: not a font plotters can parse", path.display()))
    });
    registered
        .clone()
        .map_err(|reason| anyhow!("the plot font: {reason}"))
}

/// Width and height of `text` at `size_px`, pixels.
pub fn text_size(text: &str, size_px: u32) -> Result<(u32, u32)> {
    let font: FontDesc<'_> = (FAMILY, size_px).into();
    font.box_size(text)
        .map_err(|e| anyhow!("measuring {text:?}: {e:?}"))
}

/// The range an axis shows for `values`: their extent (with zero if asked), widened to
/// `min_span` about its centre (from zero when everything is on one side of it), padded by 4%
/// each side. Non-finite values are ignored; no values give `0..min_span`.
pub fn axis_range(values: impl IntoIterator<Item = f64>, axis: &Axis) -> (f64, f64) {
    let (mut lo, mut hi) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if lo > hi {
        (lo, hi) = (0.0, 0.0);
    }
    if axis.include_zero {
        (lo, hi) = (lo.min(0.0), hi.max(0.0));
    }
    let min_span = if axis.min_span > 0.0 {
        axis.min_span
    } else {
        1e-9
    };
    if hi - lo < min_span {
        if axis.include_zero && lo == 0.0 {
            hi = min_span;
        } else if axis.include_zero && hi == 0.0 {
            lo = -min_span;
        } else {
            let c = 0.5 * (lo + hi);
            (lo, hi) = (c - 0.5 * min_span, c + 0.5 * min_span);
        }
    }
    let pad = 0.04 * (hi - lo);
    (lo - pad, hi + pad)
}

/// The tick values plotters draws on `range`, and the decimals that write them exactly.
pub fn ticks(range: (f64, f64)) -> (Vec<f64>, usize) {
    let coord: RangedCoordf64 = (range.0..range.1).into();
    let values = coord.key_points(TICKS);
    let step = values
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(f64::INFINITY, f64::min);
    let decimals = (0..=6)
        .find(|&d| {
            let scale = 10f64.powi(d as i32);
            values
                .iter()
                .all(|v| ((v * scale).round() - v * scale).abs() < 1e-6 * scale * step.max(1e-12))
        })
        .unwrap_or(6);
    (values, decimals)
}

fn format_tick(v: f64, decimals: usize) -> String {
    // No "-0.0".
    let v = if v.abs() < 0.5 * 10f64.powi(-(decimals as i32)) {
        0.0
    } else {
        v
    };
    format!("{v:.decimals$}")
}

/// Writes `figure` to `path` as a PNG.
pub fn write_png(path: &Path, figure: &Figure) -> Result<()> {
    register_font()?;
    let n = figure.panels.len().max(1) as u32;
    let (w, h) = (
        PANEL_SIZE_PX.0 * n,
        TITLE_H + LEGEND_H + PANEL_SIZE_PX.1 + CAPTION_H,
    );
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE)?;
    let (title_area, rest) = root.split_vertically(TITLE_H);
    let (legend_area, panels_area) = rest.split_vertically(LEGEND_H);
    centred_text(&title_area, &figure.title, TITLE_PX, TITLE_PX)?;
    legend(&legend_area, &figure.legend)?;
    for (area, panel) in panels_area
        .split_evenly((1, n as usize))
        .iter()
        .zip(&figure.panels)
    {
        let (chart_area, caption_area) = area.split_vertically(PANEL_SIZE_PX.1);
        draw_panel(&chart_area, panel)?;
        centred_text(&caption_area, &panel.caption, CAPTION_PX, 10)?;
    }
    root.present()
        .map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

/// `text` centred in `area`, shrunk from `size_px` down to at least `min_px` to fit its width.
fn centred_text<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    text: &str,
    size_px: u32,
    min_px: u32,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (aw, ah) = area.dim_in_pixel();
    let mut size = size_px;
    let (mut tw, mut th) = text_size(text, size)?;
    while tw + 8 > aw && size > min_px {
        size -= 1;
        (tw, th) = text_size(text, size)?;
    }
    let x = (aw.saturating_sub(tw) / 2) as i32;
    let y = (ah.saturating_sub(th) / 2) as i32;
    area.draw_text(text, &(FAMILY, size).into_font().color(&BLACK), (x, y))?;
    Ok(())
}

/// One row of legend entries (a line in the series' colour, then its name), centred.
fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    entries: &[String],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (aw, ah) = area.dim_in_pixel();
    let sample_w = 28;
    let gap = 24;
    let widths: Vec<u32> = entries
        .iter()
        .map(|e| text_size(e, LEGEND_PX).map(|(w, _)| sample_w + 6 + w))
        .collect::<Result<_>>()?;
    let total: u32 = widths.iter().sum::<u32>() + gap * widths.len().saturating_sub(1) as u32;
    let mut x = (aw.saturating_sub(total) / 2) as i32;
    let y = (ah / 2) as i32;
    for (i, (entry, width)) in entries.iter().zip(&widths).enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        area.draw(&PathElement::new(
            vec![(x, y), (x + sample_w as i32, y)],
            colour.stroke_width(2),
        ))?;
        area.draw(&Circle::new(
            (x + sample_w as i32 / 2, y),
            3,
            colour.filled(),
        ))?;
        let (_, th) = text_size(entry, LEGEND_PX)?;
        area.draw_text(
            entry,
            &(FAMILY, LEGEND_PX).into_font().color(&BLACK),
            (x + sample_w as i32 + 6, y - th as i32 / 2),
        )?;
        x += (*width + gap) as i32;
    }
    Ok(())
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let xs = panel.series.iter().flatten().map(|p| p.0);
    let ys = panel.series.iter().flatten().map(|p| p.1);
    let x_range = axis_range(xs, &panel.x);
    let y_range = axis_range(ys, &panel.y);
    let (x_ticks, x_dec) = ticks(x_range);
    let (y_ticks, y_dec) = ticks(y_range);
    let size = |v: &f64, d: usize| text_size(&format_tick(*v, d), TICK_PX);
    let y_tick_w = y_ticks
        .iter()
        .map(|v| size(v, y_dec).map(|s| s.0))
        .try_fold(0, |m, w| w.map(|w| m.max(w)))?;
    let x_tick_h = x_ticks
        .iter()
        .map(|v| size(v, x_dec).map(|s| s.1))
        .try_fold(0, |m, h| h.map(|h| m.max(h)))?;
    // The last x tick label's half width past the plotting area, if the tick is at its end.
    let last_x_w = x_ticks
        .last()
        .map(|v| size(v, x_dec).map(|s| s.0))
        .transpose()?
        .unwrap_or(0);
    let (_, desc_h) = text_size(&panel.y.label, AXIS_LABEL_PX)?;
    // Tick marks and gaps: plotters puts 5 px marks and a few px padding between the axis,
    // the tick labels and the axis label.
    let y_area = y_tick_w + desc_h + 24;
    let x_area = x_tick_h + desc_h + 20;
    let mut chart = ChartBuilder::on(area)
        .margin_top(12)
        .margin_left(8)
        .margin_bottom(4)
        .margin_right((last_x_w / 2 + 10).max(16))
        .x_label_area_size(x_area)
        .y_label_area_size(y_area)
        .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)?;
    let x_fmt = |v: &f64| format_tick(*v, x_dec);
    let y_fmt = |v: &f64| format_tick(*v, y_dec);
    chart
        .configure_mesh()
        .x_labels(TICKS)
        .y_labels(TICKS)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .x_desc(panel.x.label.as_str())
        .y_desc(panel.y.label.as_str())
        .label_style((FAMILY, TICK_PX))
        .axis_desc_style((FAMILY, AXIS_LABEL_PX))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(210, 210, 210))
        .draw()?;
    for (i, points) in panel.series.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        chart.draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))?;
        chart.draw_series(points.iter().map(|p| Circle::new(*p, 3, colour.filled())))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_data_gets_a_readable_axis_with_zero_on_it() {
        let deg = Axis::new("tool angle [deg]", 2.0);
        let (lo, hi) = axis_range([0.0, 0.0, 0.0], &deg);
        assert!(lo <= 0.0 && hi >= 2.0 && hi - lo < 2.5, "{lo} {hi}");
        // Both signs: centred widening keeps the data inside.
        let (lo, hi) = axis_range([-0.1, 0.2], &deg);
        assert!(lo < -0.1 && hi > 0.2 && hi - lo >= 2.0, "{lo} {hi}");
        let (lo, hi) = axis_range([-0.3, -0.1], &deg);
        assert!(lo <= -2.0 && hi >= 0.0, "{lo} {hi}");
        // Wide data: its extent plus padding, zero included.
        let (lo, hi) = axis_range([5.0, 30.0], &Axis::new("x", 1.0));
        assert!(lo < 0.0 && lo > -2.0 && hi > 30.0 && hi < 32.0, "{lo} {hi}");
        let free = Axis {
            include_zero: false,
            ..Axis::new("x", 1.0)
        };
        let (lo, hi) = axis_range([10.0, 10.2, f64::NAN], &free);
        assert!(lo > 9.0 && lo < 10.0 && hi > 10.2 && hi < 11.0, "{lo} {hi}");
        assert_eq!(axis_range([], &Axis::new("x", 1.0)).0, -0.04);
    }

    #[test]
    fn tick_labels_carry_the_decimals_they_need() {
        let (t, d) = ticks((-1.2, 31.2));
        assert!(t.len() >= 3 && t.contains(&0.0) && d == 0, "{t:?} {d}");
        let (t, d) = ticks((-0.05, 1.05));
        assert!(d == 1 && t.len() >= 3, "{t:?} {d}");
        let labels: Vec<String> = t.iter().map(|v| format_tick(*v, d)).collect();
        assert!(labels.iter().all(|l| l != "-0.0"), "{labels:?}");
    }

    #[test]
    fn writes_a_png_of_the_layout_size() {
        let dir = std::env::temp_dir().join(format!("xtask-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("f.png");
        let curve: Vec<(f64, f64)> = (0..7).map(|i| (5.0 * i as f64, 0.1 * i as f64)).collect();
        let figure = Figure {
            title: "test".into(),
            legend: vec!["a".into(), "b".into()],
            panels: vec![
                Panel {
                    x: Axis::new("displacement [mm]", 1.0),
                    y: Axis::new("force [N]", 0.5),
                    series: vec![curve.clone(), vec![]],
                    caption: "a caption".into(),
                };
                2
            ],
        };
        write_png(&path, &figure).unwrap();
        let png = std::fs::read(&path).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let be = |i: usize| u32::from_be_bytes(png[i..i + 4].try_into().unwrap());
        assert_eq!(
            (be(16), be(20)),
            (
                2 * PANEL_SIZE_PX.0,
                TITLE_H + LEGEND_H + PANEL_SIZE_PX.1 + CAPTION_H
            )
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
