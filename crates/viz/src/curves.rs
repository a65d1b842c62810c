//! Learning curves: line charts of training losses and validation metrics
//! (plain (x, y) series in, PNG or SVG out), drawn with the crate's SVG
//! writer and rasteriser so no system fonts are needed.

use std::path::Path;

use crate::output::{write_atomic, Format};
use crate::svg::{num, points, Svg};
use crate::Result;

/// One line of a chart.
#[derive(Clone, Debug)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

const COLOURS: [&str; 6] = [
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b",
];
const W: f64 = 640.0;
const H: f64 = 400.0;
const LEFT: f64 = 64.0;
const RIGHT: f64 = 150.0;
const TOP: f64 = 36.0;
const BOTTOM: f64 = 48.0;

/// Moving average over `k` points (curves of noisy per-step losses).
pub fn smooth(points: &[(f64, f64)], k: usize) -> Vec<(f64, f64)> {
    let k = k.max(1);
    (0..points.len())
        .map(|i| {
            let lo = i.saturating_sub(k - 1);
            let w = &points[lo..=i];
            (
                points[i].0,
                w.iter().map(|p| p.1).sum::<f64>() / w.len() as f64,
            )
        })
        .collect()
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        return (lo - 0.5, hi + 0.5);
    }
    (lo, hi)
}

/// The chart as an SVG document.
pub fn chart_svg(title: &str, x_label: &str, y_label: &str, series: &[Series]) -> String {
    let (x0, x1) = range(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
    let (y0, y1) = range(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
    let (pw, ph) = (W - LEFT - RIGHT, H - TOP - BOTTOM);
    let sx = |x: f64| LEFT + (x - x0) / (x1 - x0) * pw;
    let sy = |y: f64| TOP + ph - (y - y0) / (y1 - y0) * ph;
    let mut svg = Svg::new(W, H, "DejaVu Sans");
    svg.element(
        "rect",
        &[
            ("x", "0".into()),
            ("y", "0".into()),
            ("width", num(W)),
            ("height", num(H)),
            ("fill", "white".into()),
        ],
        None,
    );
    svg.element(
        "text",
        &[
            ("x", num(W / 2.0)),
            ("y", "22".into()),
            ("text-anchor", "middle".into()),
            ("font-size", "15".into()),
        ],
        Some(title),
    );
    svg.element(
        "rect",
        &[
            ("x", num(LEFT)),
            ("y", num(TOP)),
            ("width", num(pw)),
            ("height", num(ph)),
            ("fill", "none".into()),
            ("stroke", "#444".into()),
        ],
        None,
    );
    for k in 0..=4 {
        let f = k as f64 / 4.0;
        let (xv, yv) = (x0 + f * (x1 - x0), y0 + f * (y1 - y0));
        let grid = |x1: f64, y1: f64, x2: f64, y2: f64| {
            [
                ("x1", num(x1)),
                ("y1", num(y1)),
                ("x2", num(x2)),
                ("y2", num(y2)),
                ("stroke", "#ddd".into()),
            ]
        };
        svg.element("line", &grid(sx(xv), TOP, sx(xv), TOP + ph), None);
        svg.element("line", &grid(LEFT, sy(yv), LEFT + pw, sy(yv)), None);
        let fmt = |v: f64| {
            if v.abs() >= 100.0 {
                format!("{v:.0}")
            } else {
                format!("{v:.3}")
                    .trim_end_matches('0')
                    .trim_end_matches('.')
                    .to_string()
            }
        };
        svg.element(
            "text",
            &[
                ("x", num(sx(xv))),
                ("y", num(TOP + ph + 16.0)),
                ("text-anchor", "middle".into()),
                ("font-size", "11".into()),
            ],
            Some(&fmt(xv)),
        );
        svg.element(
            "text",
            &[
                ("x", num(LEFT - 6.0)),
                ("y", num(sy(yv) + 4.0)),
                ("text-anchor", "end".into()),
                ("font-size", "11".into()),
            ],
            Some(&fmt(yv)),
        );
    }
    svg.element(
        "text",
        &[
            ("x", num(LEFT + pw / 2.0)),
            ("y", num(H - 10.0)),
            ("text-anchor", "middle".into()),
            ("font-size", "12".into()),
        ],
        Some(x_label),
    );
    svg.element(
        "text",
        &[
            ("x", "16".into()),
            ("y", num(TOP + ph / 2.0)),
            ("text-anchor", "middle".into()),
            ("font-size", "12".into()),
            (
                "transform",
                format!("rotate(-90 16 {})", num(TOP + ph / 2.0)),
            ),
        ],
        Some(y_label),
    );
    for (i, s) in series.iter().enumerate() {
        let c = COLOURS[i % COLOURS.len()];
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .filter(|p| p.1.is_finite())
            .map(|&(x, y)| (sx(x), sy(y)))
            .collect();
        if pts.len() == 1 {
            svg.element(
                "circle",
                &[
                    ("cx", num(pts[0].0)),
                    ("cy", num(pts[0].1)),
                    ("r", "3".into()),
                    ("fill", c.into()),
                ],
                None,
            );
        } else {
            svg.element(
                "polyline",
                &[
                    ("points", points(&pts)),
                    ("fill", "none".into()),
                    ("stroke", c.into()),
                    ("stroke-width", "1.8".into()),
                ],
                None,
            );
        }
        let ly = TOP + 14.0 + 18.0 * i as f64;
        svg.element(
            "line",
            &[
                ("x1", num(W - RIGHT + 12.0)),
                ("y1", num(ly - 4.0)),
                ("x2", num(W - RIGHT + 32.0)),
                ("y2", num(ly - 4.0)),
                ("stroke", c.into()),
                ("stroke-width", "2".into()),
            ],
            None,
        );
        svg.element(
            "text",
            &[
                ("x", num(W - RIGHT + 38.0)),
                ("y", num(ly)),
                ("font-size", "11".into()),
            ],
            Some(&s.name),
        );
    }
    svg.finish()
}

/// Writes the chart to `path` (.png or .svg), atomically.
pub fn save_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<()> {
    let svg = chart_svg(title, x_label, y_label, series);
    let bytes = match Format::from_path(path)? {
        Format::Svg => svg.into_bytes(),
        Format::Png => crate::raster::svg_to_png(&svg)?,
    };
    write_atomic(path, &bytes)
}
