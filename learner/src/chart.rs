//! Every PNG chart of the learner's commands: a white canvas with the bundled font
//! ([`save_chart`]), grids of line panels over rows ([`draw_panels`]: training curves,
//! warm-start rounds, load-test timelines) and bar panels with error bars ([`draw_bars`]: the
//! evaluation table).

use std::path::Path;

/// Draws a `width × height` chart with `draw` on a white canvas (the bundled font registered)
/// and writes it as a PNG.
pub fn save_chart(
    path: &std::path::Path,
    (width, height): (u32, u32),
    draw: impl FnOnce(&plotters::drawing::DrawingArea<plotters::prelude::BitMapBackend<'_>, plotters::coord::Shift>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    use anyhow::Context;
    use plotters::prelude::*;
    mantm_common::render::register_fonts();
    let mut buf = vec![255u8; (width * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        draw(&root)?;
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    image::RgbImage::from_raw(width, height, buf)
        .context("chart buffer size")?
        .save(path)
        .with_context(|| format!("writing {}", path.display()))
}

/// One line of a chart panel: its legend and its value for a row (`None` where it has none).
pub type Series<R> = (&'static str, fn(&R) -> Option<f64>);

/// Draws `panels` (title and lines) as a `layout` = (rows, columns) grid of line charts of
/// `rows` against `x` (axis name and value) into a PNG, 400 px per panel row.
pub fn draw_panels<R>(path: &Path, rows: &[R], x: (&str, fn(&R) -> f64), layout: (usize, usize), panels: Vec<(&str, Vec<Series<R>>)>) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let (x_desc, x_of) = x;
    save_chart(path, (1200, 400 * layout.0 as u32), |root| {
        for (area, (title, series)) in root.split_evenly(layout).iter().zip(panels) {
            let points: Vec<Vec<(f64, f64)>> = series
                .iter()
                .map(|(_, f)| rows.iter().filter_map(|r| f(r).filter(|v| v.is_finite()).map(|v| (x_of(r), v))).collect())
                .collect();
            let all = points.iter().flatten();
            let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
            let (lo, hi) = if lo.is_finite() { (lo.min(0.0), if hi > lo { hi } else { lo + 1.0 }) } else { (0.0, 1.0) };
            let x_max = rows.last().map_or(1.0, x_of).max(1.0);
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 16))
                .margin(10)
                .x_label_area_size(30)
                .y_label_area_size(50)
                .build_cartesian_2d(0f64..x_max, lo..hi + (hi - lo) * 0.05)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            chart.configure_mesh().x_desc(x_desc).label_style(("sans-serif", 12)).draw().map_err(|e| anyhow::anyhow!("{e}"))?;
            for (i, ((name, _), pts)) in series.iter().zip(points).enumerate() {
                let colour = mantm_common::render::AGENT_COLOURS[i % 8];
                chart
                    .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
                    .map_err(|e| anyhow::anyhow!("{e}"))?
                    .label(*name)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2)));
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 12))
                .draw()
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        Ok(())
    })
}

/// One bar panel: its title, each bar's (mean, 95 % CI half-width), and a fixed y maximum (0:
/// from the data).
#[derive(Debug, Clone)]
pub struct BarPanel<'a> {
    /// Panel title.
    pub title: &'a str,
    /// (mean, CI half-width) per bar, in `labels` order.
    pub values: Vec<(f64, f64)>,
    /// Top of the y axis (0: the largest mean + CI, plus 10 %).
    pub fixed_max: f64,
}

/// Draws `panels` side by side, one bar per label with its error bar, into a PNG.
pub fn draw_bars(path: &Path, labels: &[String], panels: Vec<BarPanel<'_>>) -> anyhow::Result<()> {
    use plotters::prelude::*;
    save_chart(path, (400 * panels.len().max(1) as u32, 420), |root| {
        for (panel, BarPanel { title, values, fixed_max }) in root.split_evenly((1, panels.len().max(1))).iter().zip(panels) {
            let top = if fixed_max > 0.0 { fixed_max } else { values.iter().map(|(m, c)| m + c).fold(1.0, f64::max) * 1.1 };
            let n = values.len();
            let mut chart = ChartBuilder::on(panel)
                .caption(title, ("sans-serif", 16))
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(50)
                .build_cartesian_2d((0..n.saturating_sub(1)).into_segmented(), 0f64..top)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_label_formatter(&|v| match v {
                    SegmentValue::CenterOf(i) => labels.get(*i).cloned().unwrap_or_default(),
                    _ => String::new(),
                })
                .label_style(("sans-serif", 12))
                .draw()
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            chart
                .draw_series(values.iter().enumerate().map(|(i, (m, _))| {
                    let colour = mantm_common::render::AGENT_COLOURS[i % 8];
                    Rectangle::new([(SegmentValue::Exact(i), 0.0), (SegmentValue::Exact(i + 1), *m)], colour.mix(0.7).filled())
                }))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            chart
                .draw_series(values.iter().enumerate().map(|(i, (m, c))| {
                    ErrorBar::new_vertical(SegmentValue::CenterOf(i), m - c, *m, m + c, BLACK.stroke_width(2), 10)
                }))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        Ok(())
    })
}
