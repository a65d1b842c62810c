//! `validation.png`: each variant's validation SR by fine-tuning step, the
//! mean over seeds as a line and mean +- std as a band. Drawn with the viz
//! crate's SVG writer and rasteriser (`vln_viz::curves` draws lines only).

use std::path::PathBuf;

use vln_viz::svg::{num, points, Svg};

use cosmo::train::experiment::Experiment;

use super::results::Row;

const COLOURS: [&str; 6] = [
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b",
];
/// The plot area's width; the legend beside it is as wide as its longest label.
const PLOT_W: f64 = 434.0;
const H: f64 = 400.0;
const LEFT: f64 = 56.0;
/// The legend's width at least, and per character of a label (DejaVu Sans
/// at 11 px averages under 6.7 px a character).
const RIGHT_MIN: f64 = 150.0;
const LABEL_CHAR_W: f64 = 6.7;
const TOP: f64 = 36.0;
const BOTTOM: f64 = 48.0;

/// Draws the chart when some variant was validated; returns the file.
pub fn draw(exp: &Experiment, rows: &[Row]) -> anyhow::Result<Vec<PathBuf>> {
    let drawn: Vec<&Row> = rows.iter().filter(|r| !r.curve.is_empty()).collect();
    if drawn.is_empty() {
        return Ok(Vec::new());
    }
    let all = || drawn.iter().flat_map(|r| r.curve.iter());
    let (x0, x1) = span(all().map(|p| p.0 as f64));
    let (y0, y1) = span(all().flat_map(|p| [p.1 - p.2, p.1 + p.2]));
    let label = |r: &Row| format!("{} (n={})", r.name, r.seeds.len());
    let longest = drawn.iter().map(|r| label(r).chars().count()).max();
    let right = (50.0 + LABEL_CHAR_W * longest.unwrap_or(0) as f64).max(RIGHT_MIN);
    let (pw, ph) = (PLOT_W, H - TOP - BOTTOM);
    let w = LEFT + pw + right;
    let sx = |x: f64| LEFT + (x - x0) / (x1 - x0) * pw;
    let sy = |y: f64| TOP + ph - (y - y0) / (y1 - y0) * ph;
    let mut svg = Svg::new(w, H, "DejaVu Sans");
    let text = |svg: &mut Svg, x: f64, y: f64, anchor: &str, size: &str, s: &str| {
        svg.element(
            "text",
            &[
                ("x", num(x)),
                ("y", num(y)),
                ("text-anchor", anchor.into()),
                ("font-size", size.into()),
            ],
            Some(s),
        )
    };
    let background: [(&str, String); 5] = [
        ("x", "0".into()),
        ("y", "0".into()),
        ("width", num(w)),
        ("height", num(H)),
        ("fill", "white".into()),
    ];
    svg.element("rect", &background, None);
    let split = &drawn[0].split;
    let title = format!("{}: validation SR on {split}", exp.file.display());
    text(&mut svg, w / 2.0, 22.0, "middle", "14", &title);
    for k in 0..=4 {
        let f = k as f64 / 4.0;
        let (xv, yv) = (x0 + f * (x1 - x0), y0 + f * (y1 - y0));
        // Over a few steps the ticks fall between them: decimals.
        let xs = if x1 - x0 >= 8.0 {
            format!("{xv:.0}")
        } else {
            format!("{xv:.2}")
        };
        text(&mut svg, sx(xv), TOP + ph + 16.0, "middle", "11", &xs);
        text(
            &mut svg,
            LEFT - 6.0,
            sy(yv) + 4.0,
            "end",
            "11",
            &format!("{yv:.1}"),
        );
    }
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
    text(
        &mut svg,
        LEFT + pw / 2.0,
        H - 10.0,
        "middle",
        "12",
        "fine-tuning step",
    );
    text(&mut svg, 14.0, TOP - 10.0, "start", "12", "SR (x100)");
    for (i, r) in drawn.iter().enumerate() {
        let c = COLOURS[i % COLOURS.len()];
        let line: Vec<(f64, f64)> = r.curve.iter().map(|p| (sx(p.0 as f64), sy(p.1))).collect();
        // The band: mean + std forwards, mean - std back.
        let mut band: Vec<(f64, f64)> = r
            .curve
            .iter()
            .map(|p| (sx(p.0 as f64), sy(p.1 + p.2)))
            .collect();
        band.extend(
            r.curve
                .iter()
                .rev()
                .map(|p| (sx(p.0 as f64), sy(p.1 - p.2))),
        );
        svg.element(
            "polygon",
            &[
                ("points", points(&band)),
                ("fill", c.into()),
                ("fill-opacity", "0.2".into()),
            ],
            None,
        );
        svg.element(
            "polyline",
            &[
                ("points", points(&line)),
                ("fill", "none".into()),
                ("stroke", c.into()),
                ("stroke-width", "1.8".into()),
            ],
            None,
        );
        for &(x, y) in &line {
            svg.element(
                "circle",
                &[
                    ("cx", num(x)),
                    ("cy", num(y)),
                    ("r", "2.5".into()),
                    ("fill", c.into()),
                ],
                None,
            );
        }
        let ly = TOP + 14.0 + 18.0 * i as f64;
        svg.element(
            "rect",
            &[
                ("x", num(w - right + 12.0)),
                ("y", num(ly - 9.0)),
                ("width", "20".into()),
                ("height", "10".into()),
                ("fill", c.into()),
                ("fill-opacity", "0.5".into()),
            ],
            None,
        );
        text(&mut svg, w - right + 38.0, ly, "start", "11", &label(r));
    }
    let path = exp.out_dir.join("validation.png");
    let png = vln_viz::raster::svg_to_png(&svg.finish())?;
    vln::atomic::write_atomic(&path, &png)?;
    Ok(vec![path])
}

/// The range of `vals` (finite ones), widened when flat.
fn span(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = vals
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        (0.0, 1.0)
    } else if hi - lo < 1e-9 {
        (lo - 0.5, hi + 0.5)
    } else {
        (lo, hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A variant named at some length keeps its whole legend label inside
    /// the picture: the columns at the right edge stay white.
    #[test]
    fn long_variant_names_fit_in_the_legend() {
        let dir = std::env::temp_dir().join(format!("cosmo_plot_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let exp = Experiment {
            file: "experiments/x.toml".into(),
            seeds: vec![1],
            out_dir: dir.clone(),
            variants: Vec::new(),
        };
        let row = |name: &str, sr: f64| Row {
            name: name.into(),
            task: cosmo::train::runconfig::Task::R2r,
            seeds: vec![1, 2, 3],
            split: "val_unseen".into(),
            step: 200,
            stats: Vec::new(),
            per_seed: Vec::new(),
            parameters: None,
            macs: None,
            episodes_per_s: (0.0, 0.0),
            breakdown: Vec::new(),
            curve: vec![(100, sr, 2.0), (200, sr + 5.0, 3.0)],
        };
        for name in ["cosmo", "pretrain_400_on_path_with_detours_off_and_more"] {
            let rows = [row("base", 40.0), row(name, 50.0)];
            let files = draw(&exp, &rows).unwrap();
            let png = std::fs::read(&files[0]).unwrap();
            let pix = resvg::tiny_skia::Pixmap::decode_png(&png).unwrap();
            let (w, h) = (pix.width() as usize, pix.height() as usize);
            let data = pix.data();
            for y in 0..h {
                for x in w - 6..w {
                    let p = &data[(y * w + x) * 4..][..3];
                    assert_eq!(p, [255, 255, 255], "{name}: ink at ({x}, {y}) of {w} x {h}");
                }
            }
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
