//! The top-down episode map: one panel per floor the episode touches, the
//! header with outcome and metrics above, the instruction wrapped beneath.

use std::collections::BTreeMap;

use crate::floors::{assign_floors, Floors};
use crate::projection::{Projection, Rect};
use crate::scene::EpisodeScene;
use crate::style::*;
use crate::svg::{num, points, Svg};
use crate::text::{wrap, FONT_FAMILY};

const TITLE_SIZE: f64 = 20.0;
const BODY_SIZE: f64 = 14.0;
const INSTR_SIZE: f64 = 16.0;
const INSTR_LINE: f64 = 22.0;
const HEADER_H: f64 = 118.0;
const PANEL_LABEL_H: f64 = 26.0;
/// World padding (m) around the outermost viewpoints of the house.
const WORLD_PAD_M: f64 = 1.0;
/// Room (m) kept around the paths and goals.
const FOCUS_PAD_M: f64 = 2.5;
/// Smallest window side (m), so a short path still shows its surroundings.
const MIN_WINDOW_M: f64 = 14.0;

/// The world box (x, y = min corner, w, h in metres) the panels show: the
/// paths and goals with some room around them, at least `MIN_WINDOW_M` wide
/// so a short path still shows the rooms around it, never beyond the house.
fn world_window(scene: &EpisodeScene, floors: &Floors, shown: &[usize]) -> Rect {
    let bbox = |it: &mut dyn Iterator<Item = usize>| {
        let mut b = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for i in it {
            let n = &scene.nodes[i];
            b = (b.0.min(n.x), b.1.max(n.x), b.2.min(n.y), b.3.max(n.y));
        }
        (b.0 <= b.1).then_some(b)
    };
    let house = bbox(&mut (0..scene.nodes.len()).filter(|&i| shown.contains(&floors.of_node[i])));
    let goals = scene.goal_nodes();
    let focus = bbox(
        &mut scene
            .truth
            .iter()
            .chain(&scene.predicted)
            .chain(&goals)
            .copied(),
    );
    let Some(house) = house else {
        return Rect {
            x: 0.0,
            y: 0.0,
            w: 1.0,
            h: 1.0,
        };
    };
    let house = (
        house.0 - WORLD_PAD_M,
        house.1 + WORLD_PAD_M,
        house.2 - WORLD_PAD_M,
        house.3 + WORLD_PAD_M,
    );
    let Some(f) = focus else {
        return Rect {
            x: house.0,
            y: house.2,
            w: house.1 - house.0,
            h: house.3 - house.2,
        };
    };
    // One axis: pad the focus, widen it to the minimum, then pull it back
    // inside the house where that does not cut into the padded focus.
    let axis = |lo: f64, hi: f64, h_lo: f64, h_hi: f64| {
        let (flo, fhi) = (lo - FOCUS_PAD_M, hi + FOCUS_PAD_M);
        let extra = (MIN_WINDOW_M - (fhi - flo)).max(0.0) / 2.0;
        let (wlo, whi) = (flo - extra, fhi + extra);
        (wlo.max(h_lo).min(flo), whi.min(h_hi).max(fhi))
    };
    let (x0, x1) = axis(f.0, f.1, house.0, house.1);
    let (y0, y1) = axis(f.2, f.3, house.2, house.3);
    Rect {
        x: x0,
        y: y0,
        w: x1 - x0,
        h: y1 - y0,
    }
}

/// Where everything goes; public so tests can check positions against it.
#[derive(Debug, Clone)]
pub struct MapLayout {
    pub width: f64,
    pub height: f64,
    pub floors: Floors,
    pub panels: Vec<Panel>,
    pub instruction_lines: Vec<String>,
    /// Baseline of the first instruction line.
    pub instruction_top: f64,
}

/// One floor's drawing area.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Floor index in `MapLayout::floors` (0 = lowest).
    pub floor: usize,
    /// Whole panel, label strip included.
    pub rect: Rect,
    /// Maps world metres into this panel's drawing area.
    pub proj: Projection,
}

impl MapLayout {
    /// The panel that shows `node`, if its floor is shown.
    pub fn panel_of(&self, node: usize) -> Option<&Panel> {
        let f = *self.floors.of_node.get(node)?;
        self.panels.iter().find(|p| p.floor == f)
    }

    /// Picture position of `node`, if its floor is shown.
    pub fn position(&self, scene: &EpisodeScene, node: usize) -> Option<(f64, f64)> {
        let n = &scene.nodes[node];
        self.panel_of(node).map(|p| p.proj.project(n.x, n.y))
    }
}

/// Lays out the picture: floors shown are those the paths or goals touch
/// (all floors when there is no path); all panels share one world window and
/// scale, so the same spot of the house sits at the same place in each.
pub fn layout(scene: &EpisodeScene) -> crate::Result<MapLayout> {
    scene.validate()?;
    let floor_z: Vec<f64> = scene.nodes.iter().map(|n| n.floor_z).collect();
    let floors = assign_floors(&floor_z);

    let mut shown: Vec<usize> = scene
        .truth
        .iter()
        .chain(&scene.predicted)
        .chain(&scene.goal_nodes())
        .map(|&i| floors.of_node[i])
        .collect();
    if shown.is_empty() {
        shown = (0..floors.count()).collect();
    }
    shown.sort_unstable();
    shown.dedup();
    let window = world_window(scene, &floors, &shown);
    let (min_x, max_x, min_y, max_y) =
        (window.x, window.x + window.w, window.y, window.y + window.h);

    let cols = shown.len().clamp(1, 2);
    let rows = shown.len().div_ceil(cols).max(1);
    let panel_w = (WIDTH - 2.0 * MARGIN - (cols as f64 - 1.0) * PANEL_GAP) / cols as f64;
    let inner_w = panel_w - 16.0;
    let max_inner_h = if cols == 1 { 760.0 } else { 600.0 };
    let scale = (inner_w / (max_x - min_x)).min(max_inner_h / (max_y - min_y));
    let inner_h = ((max_y - min_y) * scale).max(120.0);
    let panel_h = inner_h + PANEL_LABEL_H + 16.0;

    let panels = shown
        .iter()
        .enumerate()
        .map(|(k, &floor)| {
            let rect = Rect {
                x: MARGIN + (k % cols) as f64 * (panel_w + PANEL_GAP),
                y: HEADER_H + (k / cols) as f64 * (panel_h + PANEL_GAP),
                w: panel_w,
                h: panel_h,
            };
            let area = Rect {
                x: rect.x + 8.0,
                y: rect.y + PANEL_LABEL_H + 8.0,
                w: inner_w,
                h: inner_h,
            };
            Panel {
                floor,
                rect,
                proj: Projection::fit(min_x, max_x, min_y, max_y, area),
            }
        })
        .collect();

    let instruction_top = HEADER_H + rows as f64 * (panel_h + PANEL_GAP) + 24.0;
    let instruction_lines = wrap(&scene.instruction, INSTR_SIZE, false, WIDTH - 2.0 * MARGIN);
    let height = instruction_top + INSTR_LINE * (instruction_lines.len() as f64 + 0.5) + MARGIN;
    Ok(MapLayout {
        width: WIDTH,
        height,
        floors,
        panels,
        instruction_lines,
        instruction_top,
    })
}

/// The episode map as an SVG document.
pub fn render_svg(scene: &EpisodeScene) -> crate::Result<String> {
    let lay = layout(scene)?;
    let mut svg = Svg::new(lay.width, lay.height, FONT_FAMILY);
    svg.element(
        "rect",
        &[
            ("width", "100%".into()),
            ("height", "100%".into()),
            ("fill", "#ffffff".into()),
        ],
        None,
    );
    draw_header(&mut svg, scene);
    for panel in &lay.panels {
        draw_panel(&mut svg, scene, &lay, panel);
    }
    let mut y = lay.instruction_top;
    text(
        &mut svg,
        MARGIN,
        y,
        "Instruction",
        BODY_SIZE,
        true,
        MUTED,
        "start",
    );
    for line in &lay.instruction_lines {
        y += INSTR_LINE;
        text(&mut svg, MARGIN, y, line, INSTR_SIZE, false, TEXT, "start");
    }
    Ok(svg.finish())
}

#[allow(clippy::too_many_arguments)]
fn text(svg: &mut Svg, x: f64, y: f64, s: &str, size: f64, bold: bool, fill: &str, anchor: &str) {
    let mut a = vec![
        ("x", num(x)),
        ("y", num(y)),
        ("font-size", num(size)),
        ("fill", fill.to_string()),
    ];
    if bold {
        a.push(("font-weight", "bold".into()));
    }
    if anchor != "start" {
        a.push(("text-anchor", anchor.into()));
    }
    svg.element("text", &a, Some(s));
}

/// Small text with a white halo so it stays readable over lines.
fn label(svg: &mut Svg, x: f64, y: f64, s: &str, fill: &str, class: &str, anchor: &str) {
    svg.element(
        "text",
        &[
            ("class", class.into()),
            ("x", num(x)),
            ("y", num(y)),
            ("font-size", "13".into()),
            ("font-weight", "bold".into()),
            ("fill", fill.into()),
            ("stroke", "#ffffff".into()),
            ("stroke-width", "3.5".into()),
            ("stroke-linejoin", "round".into()),
            ("paint-order", "stroke".into()),
            ("text-anchor", anchor.into()),
        ],
        Some(s),
    );
}

fn draw_header(svg: &mut Svg, scene: &EpisodeScene) {
    text(
        svg,
        MARGIN,
        36.0,
        &scene.title,
        TITLE_SIZE,
        true,
        TEXT,
        "start",
    );
    if let Some(ok) = scene.success {
        let (word, colour) = if ok {
            ("SUCCESS", SUCCESS)
        } else {
            ("FAILURE", FAILURE)
        };
        let w = crate::text::text_width(word, 15.0, true) + 20.0;
        let x = WIDTH - MARGIN - w;
        svg.element(
            "rect",
            &[
                ("class", "outcome".into()),
                ("x", num(x)),
                ("y", "16".into()),
                ("width", num(w)),
                ("height", "28".into()),
                ("rx", "5".into()),
                ("fill", colour.into()),
            ],
            None,
        );
        text(
            svg,
            x + w / 2.0,
            36.0,
            word,
            15.0,
            true,
            "#ffffff",
            "middle",
        );
    }
    if !scene.outcome_note.is_empty() {
        let right = WIDTH - MARGIN - crate::text::text_width("FAILURE", 15.0, true) - 34.0;
        text(
            svg,
            right,
            36.0,
            &scene.outcome_note,
            BODY_SIZE,
            false,
            MUTED,
            "end",
        );
    }
    // Metric names bold, values plain; whitespace runs collapse in SVG, so
    // each piece is placed by its measured width.
    let mut x = MARGIN;
    for (k, v) in &scene.metrics {
        text(svg, x, 64.0, k, BODY_SIZE, true, TEXT, "start");
        x += crate::text::text_width(k, BODY_SIZE, true) + 5.0;
        text(svg, x, 64.0, v, BODY_SIZE, false, TEXT, "start");
        x += crate::text::text_width(v, BODY_SIZE, false) + 22.0;
    }
    draw_legend(svg, scene, 96.0);
}

fn draw_legend(svg: &mut Svg, scene: &EpisodeScene, y: f64) {
    let mut x = MARGIN;
    let item = |svg: &mut Svg, x: &mut f64, s: &str| {
        text(svg, *x + 38.0, y + 5.0, s, 13.0, false, MUTED, "start");
        *x += 38.0 + crate::text::text_width(s, 13.0, false) + 24.0;
    };
    line(svg, (x, y), (x + 30.0, y), EDGE, 1.5, None, "legend");
    item(svg, &mut x, "navigation graph");
    line(
        svg,
        (x, y),
        (x + 24.0, y),
        TRUTH,
        TRUTH_WIDTH,
        Some(TRUTH_OPACITY),
        "legend",
    );
    item(svg, &mut x, "ground truth");
    line(
        svg,
        (x, y),
        (x + 24.0, y),
        PREDICTED,
        PREDICTED_WIDTH,
        None,
        "legend",
    );
    arrow(svg, (x, y), (x + 24.0, y));
    item(svg, &mut x, "agent, numbered by step");
    start_marker(svg, (x + 15.0, y));
    item(svg, &mut x, "start");
    star(svg, (x + 15.0, y), 9.0);
    let goal = if scene.goal_label.is_empty() {
        "goal"
    } else {
        &scene.goal_label
    };
    item(svg, &mut x, goal);
}

fn line(
    svg: &mut Svg,
    a: (f64, f64),
    b: (f64, f64),
    colour: &str,
    width: f64,
    opacity: Option<f64>,
    class: &str,
) {
    let mut at = vec![
        ("class", class.to_string()),
        ("x1", num(a.0)),
        ("y1", num(a.1)),
        ("x2", num(b.0)),
        ("y2", num(b.1)),
        ("stroke", colour.to_string()),
        ("stroke-width", num(width)),
        ("stroke-linecap", "round".into()),
    ];
    if let Some(o) = opacity {
        at.push(("stroke-opacity", num(o)));
    }
    svg.element("line", &at, None);
}

/// A filled triangle 40% of the way along a->b, pointing from a to b (off
/// centre, so going back along the same edge draws a second, distinct arrow).
fn arrow(svg: &mut Svg, a: (f64, f64), b: (f64, f64)) {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = (dx * dx + dy * dy).sqrt();
    if len < 1e-9 {
        return;
    }
    let (ux, uy) = (dx / len, dy / len);
    let (mx, my) = (a.0 + 0.4 * dx, a.1 + 0.4 * dy);
    let s = 6.0;
    let tip = (mx + ux * s, my + uy * s);
    let l = (mx - ux * s - uy * s * 0.8, my - uy * s + ux * s * 0.8);
    let r = (mx - ux * s + uy * s * 0.8, my - uy * s - ux * s * 0.8);
    svg.element(
        "polygon",
        &[
            ("class", "arrow".into()),
            ("points", points(&[tip, l, r])),
            ("fill", PREDICTED.into()),
        ],
        None,
    );
}

fn start_marker(svg: &mut Svg, c: (f64, f64)) {
    svg.element(
        "circle",
        &[
            ("class", "start".into()),
            ("cx", num(c.0)),
            ("cy", num(c.1)),
            ("r", "7".into()),
            ("fill", "#ffffff".into()),
            ("stroke", START.into()),
            ("stroke-width", "3".into()),
        ],
        None,
    );
}

fn star(svg: &mut Svg, c: (f64, f64), r: f64) {
    let pts: Vec<(f64, f64)> = (0..10)
        .map(|k| {
            let rad = if k % 2 == 0 { r } else { r * 0.45 };
            let t = std::f64::consts::PI * (k as f64) / 5.0;
            (c.0 + rad * t.sin(), c.1 - rad * t.cos())
        })
        .collect();
    svg.element(
        "polygon",
        &[
            ("class", "goal".into()),
            ("points", points(&pts)),
            ("fill", GOAL_FILL.into()),
            ("stroke", GOAL_STROKE.into()),
            ("stroke-width", "1.5".into()),
            ("stroke-linejoin", "round".into()),
        ],
        None,
    );
}

/// "+3.4", "-2.9", and "0.0" rather than "-0.0".
fn signed(v: f64) -> String {
    if v.abs() < 0.05 {
        "0.0".into()
    } else {
        format!("{v:+.1}")
    }
}

/// A round-length bar in the panel's bottom-right corner: a reader's only
/// way to turn the picture back into metres.
fn scale_bar(svg: &mut Svg, panel: &Panel) {
    let metres = [1.0, 2.0, 5.0, 10.0, 20.0, 50.0]
        .into_iter()
        .rev()
        .find(|m| m * panel.proj.scale <= panel.rect.w / 5.0)
        .unwrap_or(1.0);
    let len = metres * panel.proj.scale;
    let (x1, y) = (
        panel.rect.x + panel.rect.w - 14.0,
        panel.rect.y + panel.rect.h - 14.0,
    );
    let x0 = x1 - len;
    let d = format!(
        "M{},{} V{} H{} V{}",
        num(x0),
        num(y - 5.0),
        num(y),
        num(x1),
        num(y - 5.0)
    );
    svg.element(
        "path",
        &[
            ("class", "scale-bar".into()),
            ("d", d),
            ("fill", "none".into()),
            ("stroke", MUTED.into()),
            ("stroke-width", "1.5".into()),
        ],
        None,
    );
    text(
        svg,
        (x0 + x1) / 2.0,
        y - 6.0,
        &format!("{metres} m"),
        12.0,
        false,
        MUTED,
        "middle",
    );
}

/// Splits a path into runs of consecutive nodes on one floor.
fn runs_on_floor(path: &[usize], floors: &Floors, floor: usize) -> Vec<Vec<usize>> {
    let mut runs: Vec<Vec<usize>> = Vec::new();
    let mut prev_on = false;
    for &n in path {
        let on = floors.of_node[n] == floor;
        if on {
            if !prev_on {
                runs.push(Vec::new());
            }
            runs.last_mut().unwrap().push(n);
        }
        prev_on = on;
    }
    runs
}

fn polyline(
    svg: &mut Svg,
    pts: &[(f64, f64)],
    colour: &str,
    width: f64,
    opacity: Option<f64>,
    class: &str,
) {
    let mut at = vec![
        ("class", class.to_string()),
        ("points", points(pts)),
        ("fill", "none".into()),
        ("stroke", colour.to_string()),
        ("stroke-width", num(width)),
        ("stroke-linecap", "round".into()),
        ("stroke-linejoin", "round".into()),
    ];
    if let Some(o) = opacity {
        at.push(("stroke-opacity", num(o)));
    }
    svg.element("polyline", &at, None);
}

fn draw_panel(svg: &mut Svg, scene: &EpisodeScene, lay: &MapLayout, panel: &Panel) {
    let floors = &lay.floors;
    let r = panel.rect;
    svg.open(
        "g",
        &[
            ("class", "floor".into()),
            ("data-floor", panel.floor.to_string()),
        ],
    );
    svg.element(
        "rect",
        &[
            ("x", num(r.x)),
            ("y", num(r.y)),
            ("width", num(r.w)),
            ("height", num(r.h)),
            ("rx", "6".into()),
            ("fill", PANEL_BG.into()),
            ("stroke", PANEL_BORDER.into()),
        ],
        None,
    );
    let title = if floors.count() == 1 {
        "Single floor".to_string()
    } else {
        format!(
            "Level {} of {} (floor at {} m)",
            panel.floor + 1,
            floors.count(),
            signed(floors.height[panel.floor])
        )
    };
    text(
        svg,
        r.x + 10.0,
        r.y + 19.0,
        &title,
        BODY_SIZE,
        true,
        MUTED,
        "start",
    );
    scale_bar(svg, panel);
    // Viewpoints outside the window are cut at the panel's edge.
    let clip = format!("clip-floor-{}", panel.floor);
    svg.open("clipPath", &[("id", clip.clone())]);
    let body = Rect {
        x: r.x + 1.0,
        y: r.y + PANEL_LABEL_H,
        w: r.w - 2.0,
        h: r.h - PANEL_LABEL_H - 1.0,
    };
    svg.element(
        "rect",
        &[
            ("x", num(body.x)),
            ("y", num(body.y)),
            ("width", num(body.w)),
            ("height", num(body.h)),
        ],
        None,
    );
    svg.close("clipPath");
    svg.open("g", &[("clip-path", format!("url(#{clip})"))]);

    let on = |n: usize| floors.of_node[n] == panel.floor;
    let at = |n: usize| panel.proj.project(scene.nodes[n].x, scene.nodes[n].y);

    for &(a, b) in &scene.edges {
        if on(a) && on(b) {
            line(svg, at(a), at(b), EDGE, 1.5, None, "edge");
        }
    }
    for (i, n) in scene.nodes.iter().enumerate() {
        if on(i) {
            let (x, y) = at(i);
            svg.element(
                "circle",
                &[
                    ("class", "node".into()),
                    ("data-vp", n.id.clone()),
                    ("cx", num(x)),
                    ("cy", num(y)),
                    ("r", "2.5".into()),
                    ("fill", NODE.into()),
                ],
                None,
            );
        }
    }

    for run in runs_on_floor(&scene.truth, floors, panel.floor) {
        let pts: Vec<_> = run.iter().map(|&n| at(n)).collect();
        polyline(
            svg,
            &pts,
            TRUTH,
            TRUTH_WIDTH,
            Some(TRUTH_OPACITY),
            "path-truth",
        );
    }
    for run in runs_on_floor(&scene.predicted, floors, panel.floor) {
        let pts: Vec<_> = run.iter().map(|&n| at(n)).collect();
        polyline(svg, &pts, PREDICTED, PREDICTED_WIDTH, None, "path-pred");
        for w in pts.windows(2) {
            let (dx, dy) = (w[1].0 - w[0].0, w[1].1 - w[0].1);
            // Arrows only where the segment is long enough to hold one.
            if (dx * dx + dy * dy).sqrt() > 30.0 {
                arrow(svg, w[0], w[1]);
            }
        }
    }

    // Where the agent stopped: a solid square in its colour,
    // under the goal star so a success shows both.
    if let Some(&stop) = scene.predicted.last().filter(|&&s| on(s)) {
        let (x, y) = at(stop);
        svg.element(
            "rect",
            &[
                ("class", "stop".into()),
                ("x", num(x - 5.0)),
                ("y", num(y - 5.0)),
                ("width", "10".into()),
                ("height", "10".into()),
                ("fill", PREDICTED.into()),
                ("stroke", "#ffffff".into()),
                ("stroke-width", "1.5".into()),
            ],
            None,
        );
    }
    for g in scene.goal_nodes() {
        if on(g) {
            star(svg, at(g), 11.0);
        }
    }
    let start = scene.predicted.first().or(scene.truth.first()).copied();
    if let Some(s) = start.filter(|&s| on(s)) {
        start_marker(svg, at(s));
    }

    // Step numbers, one label per viewpoint listing every visit ("2,5").
    let mut visits: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (step, &n) in scene.predicted.iter().enumerate().skip(1) {
        visits.entry(n).or_default().push(step);
    }
    let last = scene.predicted.len().saturating_sub(1);
    for (&n, steps) in &visits {
        if !on(n) {
            continue;
        }
        let mut s = steps
            .iter()
            .map(|k| k.to_string())
            .collect::<Vec<_>>()
            .join(",");
        if steps.last() == Some(&last) {
            s.push_str(" stop");
        }
        let (x, y) = at(n);
        label(svg, x + 9.0, y - 8.0, &s, PREDICTED, "step", "start");
    }

    // Where a path changes floor, say which way and to which level; the
    // truth's changes only where the agent did not make the same one.
    let changes = |path: &[usize]| -> Vec<(usize, usize)> {
        path.windows(2)
            .filter(|w| floors.of_node[w[0]] != floors.of_node[w[1]])
            .map(|w| (w[0], w[1]))
            .collect()
    };
    let agent = changes(&scene.predicted);
    let truth: Vec<_> = changes(&scene.truth)
        .into_iter()
        .filter(|c| !agent.contains(c))
        .collect();
    let both = agent.iter().any(|c| changes(&scene.truth).contains(c));
    for (list, who, colour, dy) in [
        (
            &agent,
            if both { "agent & truth" } else { "agent" },
            PREDICTED,
            22.0,
        ),
        (&truth, "truth", "#b35900", 38.0),
    ] {
        for &(a, b) in list.iter() {
            let (fa, fb) = (floors.of_node[a], floors.of_node[b]);
            if fa == panel.floor {
                let arrow = if fb > fa { "↑" } else { "↓" };
                let (x, y) = at(a);
                label(
                    svg,
                    x + 9.0,
                    y + dy,
                    &format!("{who} {arrow} level {}", fb + 1),
                    colour,
                    "floor-change",
                    "start",
                );
            }
            if fb == panel.floor {
                let (x, y) = at(b);
                label(
                    svg,
                    x + 9.0,
                    y + dy,
                    &format!("{who} from level {}", fa + 1),
                    colour,
                    "floor-change",
                    "start",
                );
            }
        }
    }
    svg.close("g");
    svg.close("g");
}
