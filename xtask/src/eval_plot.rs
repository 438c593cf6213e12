//! The evaluation's figures in the house style of [`crate::plot`]: the strip plot of the
//! scores (the paper's Figs. 7 and 8) and the drawing overlays of desired vs drawn lines
//! (Fig. 9).

use crate::eval::{EpisodeRecord, EvalFile};
use crate::plot::{self, Axis, FAMILY};
use anyhow::{Result, anyhow};
use plotters::prelude::*;
use std::path::Path;

/// Colours of the tools, in the run's tool order (matplotlib's tab10).
pub const TOOL_PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

const TITLE_PX: u32 = 24;
const LABEL_PX: u32 = 16;
const TICK_PX: u32 = 14;
const LEGEND_PX: u32 = 15;
const ROW_H: u32 = 28;

/// A deterministic jitter in `[-half, half]` from an episode's ordinal.
fn jitter(ordinal: usize, half: f64) -> f64 {
    use rand_xoshiro::rand_core::{RngCore, SeedableRng};
    let z = rand_xoshiro::SplitMix64::seed_from_u64(ordinal as u64).next_u64();
    let u = (z >> 11) as f64 / (1u64 << 53) as f64;
    (2.0 * u - 1.0) * half
}

fn label(method: &str) -> String {
    membrane_control::Method::parse(method)
        .map_or(method.to_string(), |m| m.paper_label().to_string())
}

/// The legend rows: entries (colour, text) packed into rows no wider than `width`.
fn legend_rows(
    entries: &[(RGBColor, String)],
    width: u32,
) -> Result<Vec<Vec<(RGBColor, String, u32)>>> {
    let mut rows: Vec<Vec<(RGBColor, String, u32)>> = vec![Vec::new()];
    let mut used = 0u32;
    for (c, text) in entries {
        let w = plot::text_size(text, LEGEND_PX)?.0 + 20 + 24;
        if used + w > width.saturating_sub(40) && !rows.last().is_some_and(Vec::is_empty) {
            rows.push(Vec::new());
            used = 0;
        }
        used += w;
        if let Some(r) = rows.last_mut() {
            r.push((*c, text.clone(), w));
        }
    }
    Ok(rows)
}

fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    rows: &[Vec<(RGBColor, String, u32)>],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (aw, _) = area.dim_in_pixel();
    for (r, row) in rows.iter().enumerate() {
        let total: u32 = row.iter().map(|e| e.2).sum();
        let mut x = (aw.saturating_sub(total) / 2) as i32;
        let y = (r as u32 * ROW_H + ROW_H / 2) as i32;
        for (c, text, w) in row {
            area.draw(&Circle::new((x + 7, y), 5, c.filled()))?;
            let (_, th) = plot::text_size(text, LEGEND_PX)?;
            area.draw_text(
                text,
                &(FAMILY, LEGEND_PX).into_font().color(&BLACK),
                (x + 18, y - th as i32 / 2),
            )?;
            x += *w as i32;
        }
    }
    Ok(())
}

fn centred<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    text: &str,
    size: u32,
    (cx, y): (i32, i32),
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (tw, _) = plot::text_size(text, size)?;
    area.draw_text(
        text,
        &(FAMILY, size).into_font().color(&BLACK),
        (cx - tw as i32 / 2, y),
    )?;
    Ok(())
}

/// The strip plot of `file`: per method a train and a test column, one dot per trial coloured
/// by tool (small deterministic jitter), the mean as a bar and the standard deviation as a
/// whisker.
pub fn strip_plot(path: &Path, file: &EvalFile) -> Result<()> {
    plot::register_font()?;
    let drawing = file.task == "drawing";
    let n = file.method_order.len().max(1);
    let width = (230 * n as u32).max(900);
    let legend_entries: Vec<(RGBColor, String)> = file
        .tools
        .iter()
        .enumerate()
        .map(|(i, t)| {
            (
                TOOL_PALETTE[i % TOOL_PALETTE.len()],
                format!("{} ({})", t.name, t.split),
            )
        })
        .collect();
    let rows = legend_rows(&legend_entries, width)?;
    let legend_h = rows.len() as u32 * ROW_H + 6;
    let chart_h = 440;
    let bottom_h = 70;
    let height = 44 + legend_h + chart_h + bottom_h;
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE)?;
    let (title_area, rest) = root.split_vertically(44);
    let (legend_area, rest) = rest.split_vertically(legend_h);
    let (chart_area, _) = rest.split_vertically(chart_h);
    let title = if drawing {
        format!(
            "Drawing: line coverage per trial (higher is better), {} trials per tool",
            file.trials_per_tool
        )
    } else {
        format!(
            "Pivoting: angle error per trial (lower is better), {} trials per tool",
            file.trials_per_tool
        )
    };
    let (tw, th) = plot::text_size(&title, TITLE_PX)?;
    title_area.draw_text(
        &title,
        &(FAMILY, TITLE_PX).into_font().color(&BLACK),
        (
            (width.saturating_sub(tw) / 2) as i32,
            (44u32.saturating_sub(th) / 2) as i32,
        ),
    )?;
    draw_legend(&legend_area, &rows)?;

    let y_axis = if drawing {
        Axis::new("line coverage", 1.0)
    } else {
        Axis::new("angle error [deg]", 5.0)
    };
    let y_range = plot::axis_range(file.episodes.iter().map(|e| e.score), &y_axis);
    let x_range = (-0.8, 3.0 * (n as f64 - 1.0) + 1.8);
    let (y_ticks, y_dec) = plot::ticks(y_range);
    let y_tick_w = y_ticks
        .iter()
        .map(|v| plot::text_size(&format!("{v:.y_dec$}"), TICK_PX).map(|s| s.0))
        .try_fold(0, |m, w| w.map(|w| m.max(w)))?;
    let (_, desc_h) = plot::text_size(&y_axis.label, LABEL_PX)?;
    let mut chart = ChartBuilder::on(&chart_area)
        .margin_top(10)
        .margin_right(20)
        .margin_left(8)
        .x_label_area_size(0)
        .y_label_area_size(y_tick_w + desc_h + 24)
        .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)?;
    let y_fmt = |v: &f64| format!("{v:.y_dec$}");
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_labels(6)
        .y_label_formatter(&y_fmt)
        .y_desc(y_axis.label.as_str())
        .label_style((FAMILY, TICK_PX))
        .axis_desc_style((FAMILY, LABEL_PX))
        .light_line_style(RGBColor(240, 240, 240))
        .bold_line_style(RGBColor(215, 215, 215))
        .draw()?;
    // Separators between methods.
    for i in 1..n {
        let x = 3.0 * i as f64 - 1.0;
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(x, y_range.0), (x, y_range.1)],
            RGBColor(200, 200, 200).stroke_width(1),
        )))?;
    }
    for (i, m) in file.method_order.iter().enumerate() {
        for (j, split) in ["train", "test"].iter().enumerate() {
            let x0 = 3.0 * i as f64 + j as f64;
            let eps: Vec<&EpisodeRecord> = file
                .episodes
                .iter()
                .filter(|e| &e.method == m && e.split == *split)
                .collect();
            chart.draw_series(eps.iter().map(|e| {
                let t = file
                    .tools
                    .iter()
                    .position(|t| t.name == e.tool)
                    .unwrap_or(0);
                Circle::new(
                    (x0 + jitter(e.ordinal, 0.28), e.score),
                    4,
                    TOOL_PALETTE[t % TOOL_PALETTE.len()].mix(0.85).filled(),
                )
            }))?;
            if let Some(s) = file.methods.get(m).and_then(|s| s.get(*split)) {
                let black = BLACK.stroke_width(3);
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(x0 - 0.38, s.mean), (x0 + 0.38, s.mean)],
                    black,
                )))?;
                let (lo, hi) = (s.mean - s.std, s.mean + s.std);
                let thin = BLACK.stroke_width(2);
                chart.draw_series([
                    PathElement::new(vec![(x0, lo), (x0, hi)], thin),
                    PathElement::new(vec![(x0 - 0.12, lo), (x0 + 0.12, lo)], thin),
                    PathElement::new(vec![(x0 - 0.12, hi), (x0 + 0.12, hi)], thin),
                ])?;
            }
            let (px, py) = chart.backend_coord(&(x0, y_range.0));
            centred(&root, split, TICK_PX, (px, py + 6))?;
        }
        let (px, py) = chart.backend_coord(&(3.0 * i as f64 + 0.5, y_range.0));
        let text = label(m);
        let mut size = LABEL_PX;
        while size > 10 && plot::text_size(&text, size)?.0 > 220 {
            size -= 1;
        }
        centred(&root, &text, size, (px, py + 30))?;
    }
    root.present()
        .map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

/// The overlay figure of `method` in a drawing results file: for each trial whose masks the
/// file keeps, the desired line (grey), the ink (blue) and the marker tip's path (red) on the
/// board. Writes nothing when the file keeps no masks for the method.
pub fn overlay_plot(path: &Path, file: &EvalFile, method: &str) -> Result<()> {
    plot::register_font()?;
    let eps: Vec<&EpisodeRecord> = file
        .episodes
        .iter()
        .filter(|e| {
            e.method == method
                && e.drawing
                    .as_ref()
                    .is_some_and(|d| d.desired.is_some() && d.ink.is_some())
        })
        .take(8)
        .collect();
    if eps.is_empty() {
        return Ok(());
    }
    let cols = eps.len().min(4);
    let rows = eps.len().div_ceil(cols);
    let (pw, ph) = (380u32, 340u32);
    let (cap_h, title_h, legend_h) = (28u32, 44u32, 30u32);
    let (width, height) = (
        pw * cols as u32,
        title_h + legend_h + (ph + cap_h) * rows as u32,
    );
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE)?;
    let (title_area, rest) = root.split_vertically(title_h);
    let (legend_area, panels) = rest.split_vertically(legend_h);
    let title = format!(
        "Drawing {} with {}: desired vs drawn",
        file.path,
        label(method)
    );
    let (tw, th) = plot::text_size(&title, TITLE_PX)?;
    title_area.draw_text(
        &title,
        &(FAMILY, TITLE_PX).into_font().color(&BLACK),
        (
            (width.saturating_sub(tw) / 2) as i32,
            (title_h.saturating_sub(th) / 2) as i32,
        ),
    )?;
    let desired_c = RGBColor(190, 190, 190);
    let ink_c = RGBColor(31, 119, 180);
    let tip_c = RGBColor(214, 39, 40);
    let entries = vec![
        (desired_c, format!("desired {}", file.path)),
        (ink_c, "ink on the board".to_string()),
        (tip_c, "marker tip path".to_string()),
    ];
    let lrows = legend_rows(&entries, width)?;
    draw_legend(&legend_area, &lrows[..1.min(lrows.len())])?;
    for (area, e) in panels.split_evenly((rows, cols)).iter().zip(&eps) {
        let Some(d) = &e.drawing else { continue };
        let (Some(desired), Some(ink)) = (&d.desired, &d.ink) else {
            continue;
        };
        let to_mm = |p: &[f64; 2]| (p[0] * 1e3, p[1] * 1e3);
        let desired_px: Vec<(f64, f64)> = desired.pixel_centres_m().iter().map(to_mm).collect();
        let ink_px: Vec<(f64, f64)> = ink.pixel_centres_m().iter().map(to_mm).collect();
        let tip: Vec<(f64, f64)> = d.tip_board_m.iter().map(to_mm).collect();
        let all = desired_px.iter().chain(&ink_px).chain(&tip);
        let (mut x0, mut x1, mut y0, mut y1) = all.fold(
            (
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            ),
            |(a, b, c, dd), p| (a.min(p.0), b.max(p.0), c.min(p.1), dd.max(p.1)),
        );
        if x0 > x1 {
            (x0, x1, y0, y1) = (-50.0, 50.0, -50.0, 50.0);
        }
        let (chart_area, caption_area) = area.split_vertically(ph);
        // The data's extent with a margin; the narrow axis (across the line) at least 60 mm so
        // that the stroke's width and the ink beside it stay visible.
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        let sx = (x1 - x0 + 20.0).max(60.0);
        let sy = (y1 - y0 + 20.0).max(60.0);
        let xr = (cx - 0.5 * sx, cx + 0.5 * sx);
        let yr = (cy - 0.5 * sy, cy + 0.5 * sy);
        let mut chart = ChartBuilder::on(&chart_area)
            .margin(8)
            .x_label_area_size(40)
            .y_label_area_size(52)
            .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)?;
        let fmt = |v: &f64| format!("{v:.0}");
        chart
            .configure_mesh()
            .x_labels(5)
            .y_labels(5)
            .x_label_formatter(&fmt)
            .y_label_formatter(&fmt)
            .x_desc("board x [mm]")
            .y_desc("board y [mm]")
            .label_style((FAMILY, 12))
            .axis_desc_style((FAMILY, 14))
            .light_line_style(RGBColor(245, 245, 245))
            .bold_line_style(RGBColor(225, 225, 225))
            .draw()?;
        let h = 0.5 * desired.resolution_m * 1e3;
        chart.draw_series(
            desired_px.iter().map(|&(x, y)| {
                Rectangle::new([(x - h, y - h), (x + h, y + h)], desired_c.filled())
            }),
        )?;
        chart.draw_series(LineSeries::new(tip.clone(), tip_c.stroke_width(1)))?;
        chart.draw_series(tip.iter().map(|p| Circle::new(*p, 2, tip_c.filled())))?;
        let h = 0.5 * ink.resolution_m * 1e3;
        chart.draw_series(ink_px.iter().map(|&(x, y)| {
            Rectangle::new([(x - h, y - h), (x + h, y + h)], ink_c.mix(0.8).filled())
        }))?;
        let caption = format!(
            "{} ({}), trial {}: coverage {:.2}, precision {}",
            e.tool,
            e.split,
            e.trial,
            e.score,
            e.precision.map_or("-".into(), |p| format!("{p:.2}"))
        );
        let (cw, chh) = plot::text_size(&caption, 13)?;
        caption_area.draw_text(
            &caption,
            &(FAMILY, 13).into_font().color(&BLACK),
            (
                (pw.saturating_sub(cw) / 2) as i32,
                (cap_h.saturating_sub(chh) / 2) as i32,
            ),
        )?;
    }
    root.present()
        .map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jitter_is_deterministic_and_bounded() {
        for i in 0..200 {
            let j = jitter(i, 0.3);
            assert!(j.abs() <= 0.3, "{j}");
            assert_eq!(j, jitter(i, 0.3));
        }
        assert_ne!(jitter(0, 0.3), jitter(1, 0.3));
    }
}
