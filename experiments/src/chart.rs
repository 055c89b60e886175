//! PNG charts of the study (plotters on an RGB buffer, encoded by tiny-skia): learning
//! curves and grouped bar charts. The text font (DejaVu Sans, `assets/fonts/`) is built in,
//! so the charts look the same on every machine.

use anyhow::{anyhow, Context, Result};
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::Path;
use std::sync::Once;

const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

/// Colours of successive series.
const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // the font is built in: failing to parse it is a build defect
        plotters::style::register_font(FAMILY, FontStyle::Normal, FONT)
            .unwrap_or_else(|_| panic!("the built-in font parses"));
    });
}

/// One line of a line chart.
pub struct Line {
    /// Legend label.
    pub label: String,
    /// Points (x, y).
    pub points: Vec<(f64, f64)>,
}

/// Writes a line chart to `path` (PNG, 900 x 500).
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    lines: &[Line],
) -> Result<()> {
    register_font();
    let (w, h) = (900u32, 500u32);
    let mut rgb = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        let pts = lines.iter().flat_map(|l| l.points.iter());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(x, y) in pts.filter(|p| p.0.is_finite() && p.1.is_finite()) {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
        if x0 > x1 {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        let pad = ((y1 - y0) * 0.05).max(1e-6);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FAMILY, 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1.max(x0 + 1e-9), (y0 - pad)..(y1 + pad))
            .map_err(drawing(path))?;
        let big = x1.abs().max(x0.abs()) >= 1e5;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .x_label_formatter(&|x| {
                if big {
                    format!("{:.1}M", x / 1e6)
                } else {
                    format!("{x}")
                }
            })
            .label_style((FAMILY, 14))
            .draw()
            .map_err(drawing(path))?;
        for (i, l) in lines.iter().enumerate() {
            let c = PALETTE[i % PALETTE.len()];
            chart
                .draw_series(LineSeries::new(l.points.iter().copied(), c.stroke_width(2)))
                .map_err(drawing(path))?
                .label(l.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
        }
        if lines.len() > 1 {
            // the legend goes where the curves end up away from: above falling ones (losses),
            // below rising ones (returns)
            let fall: f64 = lines
                .iter()
                .filter_map(|l| Some(l.points.first()?.1 - l.points.last()?.1))
                .filter(|d| d.is_finite())
                .sum();
            let corner = if fall > 0.0 {
                SeriesLabelPosition::UpperRight
            } else {
                SeriesLabelPosition::LowerRight
            };
            chart
                .configure_series_labels()
                .position(corner)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font((FAMILY, 14))
                .draw()
                .map_err(drawing(path))?;
        }
        root.present().map_err(drawing(path))?;
    }
    save_rgb(path, &rgb, w, h)
}

/// Writes a grouped bar chart to `path` (PNG): one group per entry of `groups`, one bar per
/// series in each group, the value printed above each bar.
pub fn bar_chart(
    path: &Path,
    title: &str,
    y_label: &str,
    groups: &[String],
    series: &[(String, Vec<f64>)],
    y_range: (f64, f64),
) -> Result<()> {
    register_font();
    let (w, h) = (1000u32, 520u32);
    let mut rgb = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        let n = groups.len().max(1);
        let k = series.len().max(1);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FAMILY, 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..n as f64, y_range.0..y_range.1)
            .map_err(drawing(path))?;
        let labels = groups.to_vec();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n * 2 + 1)
            .x_label_formatter(&|x| {
                let i = x.floor() as usize;
                if (x - i as f64 - 0.5).abs() < 1e-6 && i < labels.len() {
                    labels[i].clone()
                } else {
                    String::new()
                }
            })
            .y_desc(y_label)
            .label_style((FAMILY, 14))
            .draw()
            .map_err(drawing(path))?;
        let width = 0.8 / k as f64;
        for (j, (name, values)) in series.iter().enumerate() {
            let c = PALETTE[j % PALETTE.len()];
            let bars = values
                .iter()
                .enumerate()
                .filter(|(_, v)| v.is_finite())
                .map(|(i, &v)| {
                    let x = i as f64 + 0.1 + j as f64 * width;
                    Rectangle::new([(x, y_range.0), (x + width * 0.92, v)], c.filled())
                });
            chart
                .draw_series(bars)
                .map_err(drawing(path))?
                .label(name.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
            let texts = values
                .iter()
                .enumerate()
                .filter(|(_, v)| v.is_finite())
                .map(|(i, &v)| {
                    let x = i as f64 + 0.1 + j as f64 * width;
                    Text::new(
                        format!("{v:.1}"),
                        (x, v + (y_range.1 - y_range.0) * 0.012),
                        (FAMILY, 12),
                    )
                });
            chart.draw_series(texts).map_err(drawing(path))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FAMILY, 14))
            .draw()
            .map_err(drawing(path))?;
        root.present().map_err(drawing(path))?;
    }
    save_rgb(path, &rgb, w, h)
}

/// Turns a plotters drawing error into one that names the chart's file.
fn drawing<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> anyhow::Error + '_ {
    move |e| anyhow!("chart {}: {e}", path.display())
}

/// Encodes an RGB buffer as PNG, written atomically.
fn save_rgb(path: &Path, rgb: &[u8], w: u32, h: u32) -> Result<()> {
    let mut pixmap = tiny_skia::Pixmap::new(w, h).context("chart size")?;
    for (px, c) in pixmap.pixels_mut().iter_mut().zip(rgb.chunks_exact(3)) {
        *px = tiny_skia::PremultipliedColorU8::from_rgba(c[0], c[1], c[2], 255)
            .context("opaque colours are valid")?;
    }
    let bytes = pixmap
        .encode_png()
        .with_context(|| format!("encoding {}", path.display()))?;
    gapsim_env::scenario::write_atomic_bytes(path, &bytes)
        .with_context(|| format!("writing {}", path.display()))
}
