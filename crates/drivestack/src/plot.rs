//! Training curves as SVG line charts (drawn by `plotters`): one chart per group of metrics, the per-step values
//! smoothed by a trailing moving average so that trends read through the step-to-step noise.

use anyhow::{anyhow, Result};
use plotters::prelude::*;
use std::path::Path;

/// One named curve.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label.
    pub name: String,
    /// `(x, y)` points in x order; non-finite values are skipped.
    pub points: Vec<(f64, f64)>,
}

/// A chart's axes.
#[derive(Debug, Clone)]
pub struct Chart<'a> {
    /// Title above the chart.
    pub title: &'a str,
    /// Label of the x axis.
    pub x_label: &'a str,
    /// Logarithmic y axis (values ≤ 0 are skipped).
    pub log_y: bool,
    /// Trailing moving-average window (1: raw values).
    pub smooth: usize,
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];

/// The trailing moving average of `points` over `window` values.
pub fn smoothed(points: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    let w = window.max(1);
    let mut sum = 0.0;
    let mut out = Vec::with_capacity(points.len());
    for (i, &(x, y)) in points.iter().enumerate() {
        sum += y;
        if i >= w {
            sum -= points[i - w].1;
        }
        out.push((x, sum / (i + 1).min(w) as f64));
    }
    out
}

/// Draws `series` into the SVG file `path` (720 × 320). Errors when no series has a point to draw.
pub fn line_chart(path: &Path, chart: &Chart<'_>, series: &[Series]) -> Result<()> {
    let keep = |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite() && (!chart.log_y || y > 0.0);
    let lines: Vec<(String, Vec<(f64, f64)>)> = series
        .iter()
        .map(|s| {
            let clean: Vec<(f64, f64)> = s.points.iter().copied().filter(keep).collect();
            (s.name.clone(), smoothed(&clean, chart.smooth))
        })
        .filter(|(_, p)| !p.is_empty())
        .collect();
    let all = lines.iter().flat_map(|(_, p)| p.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in all {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if !x0.is_finite() {
        return Err(anyhow!("{}: no finite value to draw", chart.title));
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let draw = || -> std::result::Result<(), Box<dyn std::error::Error>> {
        let root = SVGBackend::new(path, (720, 320)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut builder = ChartBuilder::on(&root);
        builder.caption(chart.title, ("sans-serif", 18)).margin(12).x_label_area_size(36).y_label_area_size(64);
        let style = |c: RGBColor| ShapeStyle { color: c.to_rgba(), filled: false, stroke_width: 2 };
        macro_rules! finish {
            ($ctx:expr) => {{
                let mut ctx = $ctx;
                ctx.configure_mesh().x_desc(chart.x_label).light_line_style(WHITE.mix(0.0)).draw()?;
                for (i, (name, pts)) in lines.iter().enumerate() {
                    let c = PALETTE[i % PALETTE.len()];
                    ctx.draw_series(LineSeries::new(pts.iter().copied(), style(c)))?
                        .label(name.as_str())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style(c)));
                }
                ctx.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
            }};
        }
        if chart.log_y {
            let (lo, hi) = (y0 / 1.2, if y1 > y0 { y1 * 1.2 } else { y0 * 2.0 });
            finish!(builder.build_cartesian_2d(x0..x1, (lo..hi).log_scale())?);
        } else {
            let pad = if y1 > y0 { 0.05 * (y1 - y0) } else { 0.5 };
            finish!(builder.build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?);
        }
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow!("drawing {}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_moving_average_trails_over_its_window() {
        let p = [(0.0, 1.0), (1.0, 3.0), (2.0, 5.0), (3.0, 7.0)];
        let s: Vec<f64> = smoothed(&p, 2).into_iter().map(|(_, y)| y).collect();
        assert_eq!(s, [1.0, 2.0, 4.0, 6.0]);
        assert_eq!(smoothed(&p, 1), p);
    }

    #[test]
    fn a_chart_is_an_svg_with_its_title_and_legend_and_an_empty_one_is_an_error() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("c.svg");
        let series = [
            Series { name: "loss".into(), points: (1..50).map(|i| (i as f64, 10.0 / i as f64)).collect() },
            Series { name: "kl".into(), points: vec![(1.0, f64::NAN), (2.0, 0.5)] },
        ];
        let chart = Chart { title: "stage 1", x_label: "step", log_y: true, smooth: 5 };
        line_chart(&path, &chart, &series).expect("draws");
        let svg = std::fs::read_to_string(&path).expect("written");
        assert!(svg.starts_with("<svg") && svg.contains("stage 1") && svg.contains("loss") && svg.contains("kl"));
        let empty = [Series { name: "x".into(), points: vec![(1.0, -1.0)] }];
        assert!(line_chart(&dir.path().join("e.svg"), &chart, &empty).is_err());
    }
}
