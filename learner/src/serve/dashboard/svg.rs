//! Small inline SVG line charts for the dashboard. Hand-written rather than plotters' SVG
//! backend: a plotters chart with its mesh is about 10 KB, and a refresh carries a dozen charts
//! within the page's 100 KB budget; these are a polyline per series (at most
//! [`MAX_CHART_POINTS`] points, one decimal) with their axis extremes, about 2–4 KB each.

use std::fmt::Write;

/// Points drawn per series; longer series are sampled evenly (first and last kept).
pub const MAX_CHART_POINTS: usize = 240;
const WIDTH_PX: f64 = 340.0;
const HEIGHT_PX: f64 = 150.0;
/// Room left of the plot for the y labels, and under it for the x labels.
const LEFT_PX: f64 = 46.0;
const BOTTOM_PX: f64 = 18.0;
const TOP_PX: f64 = 20.0;
const RIGHT_PX: f64 = 8.0;

/// One curve: its name, colour (CSS) and (x, y) points; non-finite points are skipped.
pub struct Series<'a> {
    /// Legend name.
    pub name: &'a str,
    /// CSS colour.
    pub colour: &'a str,
    /// The points, x increasing.
    pub points: Vec<(f64, f64)>,
}

/// Escapes text for HTML and SVG bodies and attribute values.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '&' => out.push_str("&amp;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// At most `max` of `points`, evenly spaced, the first and last kept.
fn sampled(points: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if points.len() <= max {
        return points.to_vec();
    }
    let step = (points.len() - 1) as f64 / (max - 1) as f64;
    (0..max).map(|i| points[((i as f64 * step).round() as usize).min(points.len() - 1)]).collect()
}

/// A short label for an axis value.
fn label(v: f64) -> String {
    let a = v.abs();
    if a >= 1e6 {
        format!("{:.1}M", v / 1e6)
    } else if a >= 1e4 {
        format!("{:.0}k", v / 1e3)
    } else if a >= 100.0 || v == v.round() {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

/// A line chart titled `title` with `x_name` under its x axis; "no data yet" when every series
/// is empty.
pub fn line_chart(title: &str, x_name: &str, series: &[Series<'_>]) -> String {
    let drawn: Vec<(&Series<'_>, Vec<(f64, f64)>)> = series
        .iter()
        .map(|s| {
            let finite: Vec<(f64, f64)> = s.points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()).collect();
            (s, sampled(&finite, MAX_CHART_POINTS))
        })
        .collect();
    let all = || drawn.iter().flat_map(|(_, p)| p.iter());
    let mut svg = format!(r#"<svg class="chart" viewBox="0 0 {WIDTH_PX} {HEIGHT_PX}" width="{WIDTH_PX}" height="{HEIGHT_PX}" role="img" aria-label="{t}"><text x="{LEFT_PX}" y="13" class="t">{t}</text>"#, t = escape(title));
    if all().next().is_none() {
        let _ = write!(svg, r#"<text x="{}" y="{}" class="n">no data yet</text></svg>"#, WIDTH_PX / 2.0 - 30.0, HEIGHT_PX / 2.0);
        return svg;
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in all() {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if x1 - x0 < 1e-12 {
        (x0, x1) = (x0 - 1.0, x1 + 1.0);
    }
    if y1 - y0 < 1e-12 {
        let pad = y0.abs().max(1.0) * 0.05;
        (y0, y1) = (y0 - pad, y1 + pad);
    }
    let (pw, ph) = (WIDTH_PX - LEFT_PX - RIGHT_PX, HEIGHT_PX - TOP_PX - BOTTOM_PX);
    let px = |x: f64| LEFT_PX + (x - x0) / (x1 - x0) * pw;
    let py = |y: f64| TOP_PX + (1.0 - (y - y0) / (y1 - y0)) * ph;
    let bottom = TOP_PX + ph;
    let _ = write!(
        svg,
        r#"<path class="a" d="M{LEFT_PX} {TOP_PX}V{bottom}H{r}"/><text x="{lx}" y="{ty}" class="y">{ymax}</text><text x="{lx}" y="{bottom}" class="y">{ymin}</text><text x="{LEFT_PX}" y="{xb}" class="x">{xmin}</text><text x="{r}" y="{xb}" class="x e">{xmax}</text><text x="{mid}" y="{xb}" class="x m">{xn}</text>"#,
        r = LEFT_PX + pw,
        lx = LEFT_PX - 3.0,
        ty = TOP_PX + 4.0,
        ymax = label(y1),
        ymin = label(y0),
        xb = HEIGHT_PX - 4.0,
        xmin = label(x0),
        xmax = label(x1),
        mid = LEFT_PX + pw / 2.0,
        xn = escape(x_name),
    );
    let mut legend_x = WIDTH_PX - RIGHT_PX;
    for (s, points) in drawn.iter().rev() {
        if points.is_empty() {
            continue;
        }
        if let [(x, y)] = points[..] {
            // One point draws no line: a dot.
            let _ = write!(svg, r#"<circle r="2.5" cx="{:.1}" cy="{:.1}" fill="{}"/>"#, px(x), py(y), escape(s.colour));
        } else {
            svg.push_str(r#"<polyline fill="none" stroke-width="1.5" stroke=""#);
            svg.push_str(&escape(s.colour));
            svg.push_str(r#"" points=""#);
            for &(x, y) in points {
                let _ = write!(svg, "{:.1},{:.1} ", px(x), py(y));
            }
            svg.push_str(r#""/>"#);
        }
        if drawn.len() > 1 {
            let _ = write!(svg, r#"<text x="{legend_x}" y="13" class="l" fill="{}">{}</text>"#, escape(s.colour), escape(s.name));
            legend_x -= 7.0 * s.name.chars().count() as f64 + 10.0;
        }
    }
    svg.push_str("</svg>");
    svg
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chart_draws_every_finite_series_within_its_budget() {
        let long: Vec<(f64, f64)> = (0..10_000).map(|i| (f64::from(i), f64::from(i).sin())).collect();
        let svg = line_chart("loss <&>", "update", &[
            Series { name: "policy", colour: "#c33", points: long },
            Series { name: "value", colour: "#36c", points: vec![(0.0, f64::NAN), (1.0, 2.0)] },
        ]);
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>"));
        assert!(svg.contains("loss &lt;&amp;&gt;"), "the title is escaped");
        assert_eq!(svg.matches("<polyline").count(), 1);
        assert_eq!(svg.matches("<circle").count(), 1, "the series with one finite point is a dot");
        assert!(svg.len() < 8_000, "{} bytes", svg.len());
        assert!(!svg.contains("NaN"));
    }

    #[test]
    fn an_empty_chart_says_so() {
        let svg = line_chart("entropy", "update", &[Series { name: "e", colour: "#000", points: vec![] }]);
        assert!(svg.contains("no data yet") && !svg.contains("polyline"));
    }
}
