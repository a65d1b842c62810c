//! A static HTML report of one or more prediction files against one
//! annotation file: summary metrics, breakdowns by instruction length and by
//! ground-truth path length, and a gallery of the best and worst episodes.
//!
//! Scores come from the navigation core's official scorer, so the report's
//! numbers are the leaderboard's; invalid predictions are listed, not scored.

use std::fmt::Write;
use std::path::{Path, PathBuf};

use vln::metrics::ground_truth::Task;
use vln::metrics::score::{score_predictions, ItemScores, ScoreReport};
use vln::metrics::{R2rMeans, R2rScores, ReverieMeans, ReverieScores};
use vln::preds::Prediction;

use crate::buckets::{length_bucket, length_labels, word_count};
use crate::output::{encode_map, write_atomic, Format};
use crate::source::Sources;
use crate::svg::escape;
use crate::{Error, Result};

/// One prediction file to report on.
pub struct Run {
    /// Column label, e.g. the file stem.
    pub name: String,
    pub file: PathBuf,
    pub preds: Vec<Prediction>,
}

#[derive(Debug, Clone)]
pub struct ReportOptions {
    /// Episodes in each of the best and worst galleries.
    pub gallery: usize,
    pub title: String,
}

/// What was written.
#[derive(Debug, Clone)]
pub struct ReportSummary {
    pub index: PathBuf,
    /// Map pictures written (relative to the report folder).
    pub maps: Vec<String>,
    pub scored: Vec<usize>,
}

/// One scored episode with what the breakdowns group by.
#[derive(Debug, Clone)]
pub struct Row {
    pub instr_id: String,
    pub words: usize,
    /// Ground-truth path length in edges.
    pub hops: usize,
    pub scores: ItemScores,
}

/// A breakdown row: its label and which episodes belong to it.
type Bucket = (String, Box<dyn Fn(&Row) -> bool>);

/// The metric columns of a task: (name, value of a set of rows).
type Column = (&'static str, fn(&[Row]) -> f64);

fn r2r(rows: &[Row]) -> R2rMeans {
    let v: Vec<R2rScores> = rows
        .iter()
        .filter_map(|r| {
            if let ItemScores::R2r(s) = r.scores {
                Some(s)
            } else {
                None
            }
        })
        .collect();
    R2rMeans::of(&v)
}
fn reverie(rows: &[Row]) -> ReverieMeans {
    let v: Vec<ReverieScores> = rows
        .iter()
        .filter_map(|r| {
            if let ItemScores::Reverie(s) = r.scores {
                Some(s)
            } else {
                None
            }
        })
        .collect();
    ReverieMeans::of(&v)
}

fn columns(task: Task) -> Vec<Column> {
    match task {
        Task::R2r => vec![
            ("SR", |r| r2r(r).sr),
            ("SPL", |r| r2r(r).spl),
            ("nDTW", |r| r2r(r).ndtw),
            ("SDTW", |r| r2r(r).sdtw),
            ("CLS", |r| r2r(r).cls),
            ("OSR", |r| r2r(r).osr),
            ("NE (m)", |r| r2r(r).ne),
            ("TL (m)", |r| r2r(r).tl),
        ],
        Task::Reverie => vec![
            ("SR", |r| reverie(r).sr),
            ("OSR", |r| reverie(r).osr),
            ("SPL", |r| reverie(r).spl),
            ("RGS", |r| reverie(r).rgs),
            ("RGSPL", |r| reverie(r).rgspl),
            ("TL (m)", |r| reverie(r).tl),
        ],
    }
}

/// Rows of a scored prediction file, with word and hop counts.
pub fn rows_of(src: &Sources, report: &ScoreReport) -> Vec<Row> {
    report
        .items
        .iter()
        .map(|it| {
            let words = src
                .instructions
                .get(&it.instr_id)
                .map_or(0, |s| word_count(s));
            let hops = src
                .gt
                .items
                .get(&it.instr_id)
                .map_or(0, |g| g.path.len().saturating_sub(1));
            Row {
                instr_id: it.instr_id.clone(),
                words,
                hops,
                scores: it.scores,
            }
        })
        .collect()
}

/// Best-first order: most efficient successes first (SPL, then path
/// fidelity or grounding); the tail is the clearest failures (R2R: stopped
/// farthest from the goal; REVERIE: never saw the target, longest walk).
pub fn rank(rows: &[Row]) -> Vec<usize> {
    let key = |r: &Row| -> (f64, f64, f64) {
        match r.scores {
            ItemScores::R2r(s) => (s.spl, s.ndtw, -s.ne),
            ItemScores::Reverie(s) => (s.spl + s.sr, s.osr + s.rgspl, -s.tl),
        }
    };
    let mut order: Vec<usize> = (0..rows.len()).collect();
    order.sort_by(|&a, &b| {
        key(&rows[b])
            .partial_cmp(&key(&rows[a]))
            .unwrap_or(std::cmp::Ordering::Equal)
            .then_with(|| rows[a].instr_id.cmp(&rows[b].instr_id))
    });
    order
}

/// Writes `out_dir/index.html` and the gallery maps under `out_dir/maps/`.
pub fn write_report(
    src: &Sources,
    runs: &[Run],
    out_dir: &Path,
    opts: &ReportOptions,
) -> Result<ReportSummary> {
    if runs.is_empty() {
        return Err(Error::invalid(
            "report",
            "--preds",
            "expected at least one prediction file",
        ));
    }
    std::fs::create_dir_all(out_dir.join("maps"))
        .map_err(|e| Error::io(out_dir.join("maps"), e))?;
    let task = src.task();
    let cols = columns(task);
    let mut reports = Vec::with_capacity(runs.len());
    for run in runs {
        let rep = score_predictions(&src.gt, &src.conn, src.obj2vps.as_ref(), &run.preds)?;
        let rows = rows_of(src, &rep);
        reports.push((rep, rows));
    }

    let mut h = String::new();
    let task_name = if task == Task::R2r { "R2R" } else { "REVERIE" };
    let _ = write!(
        h,
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title>\n<style>{CSS}</style></head><body>\n<h1>{t}</h1>\n<p class=\"muted\">{task_name} · annotations <code>{a}</code> · rates ×100, distances in metres</p>\n",
        t = escape(&opts.title),
        a = escape(&src.annotation_file().display().to_string()),
    );

    // Summary: one row per prediction file.
    h.push_str("<h2>Summary</h2>\n<table><tr><th>predictions</th><th>scored</th><th>invalid</th><th>not predicted</th>");
    for (c, _) in &cols {
        let _ = write!(h, "<th>{c}</th>");
    }
    h.push_str("</tr>\n");
    for (run, (rep, rows)) in runs.iter().zip(&reports) {
        let _ = write!(
            h,
            "<tr><td title=\"{}\">{}</td><td>{}</td><td>{}</td><td>{}</td>",
            escape(&run.file.display().to_string()),
            escape(&run.name),
            rows.len(),
            rep.errors.len(),
            rep.unpredicted
        );
        for (_, f) in &cols {
            let _ = write!(h, "<td>{}</td>", fmt(f(rows)));
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");
    for (run, (rep, _)) in runs.iter().zip(&reports) {
        if !rep.errors.is_empty() {
            let _ = write!(
                h,
                "<details><summary>{} invalid predictions in {}</summary><ul>",
                rep.errors.len(),
                escape(&run.name)
            );
            for e in rep.errors.iter().take(50) {
                let _ = write!(
                    h,
                    "<li><code>{}</code>: {}</li>",
                    escape(&e.instr_id),
                    escape(&e.msg)
                );
            }
            h.push_str("</ul></details>\n");
        }
    }

    // Breakdowns.
    let labels = length_labels(task);
    let by_words: Vec<Bucket> = (0..3)
        .map(|b| {
            (
                labels[b].clone(),
                Box::new(move |r: &Row| length_bucket(task, r.words) == b)
                    as Box<dyn Fn(&Row) -> bool>,
            )
        })
        .collect();
    let mut hops: Vec<usize> = reports
        .iter()
        .flat_map(|(_, rows)| rows.iter().map(|r| r.hops))
        .collect();
    hops.sort_unstable();
    hops.dedup();
    let by_hops: Vec<Bucket> = hops
        .iter()
        .map(|&n| {
            (
                format!("{n} edges"),
                Box::new(move |r: &Row| r.hops == n) as Box<dyn Fn(&Row) -> bool>,
            )
        })
        .collect();
    breakdown(
        &mut h,
        "By instruction length",
        "words per instruction (paper's Figure 4 buckets)",
        &by_words,
        runs,
        &reports,
        &cols,
    );
    breakdown(
        &mut h,
        "By path length",
        "edges in the ground-truth path",
        &by_hops,
        runs,
        &reports,
        &cols,
    );

    // Gallery of the first prediction file.
    let (_, rows) = &reports[0];
    let order = rank(rows);
    // One picture per annotated path: the three instructions of a path
    // usually score alike and would fill the gallery with one map.
    let path_of = |i: usize| {
        src.gt
            .items
            .get(&rows[i].instr_id)
            .map(|g| (g.scan.clone(), g.path.clone()))
    };
    let mut used = std::collections::HashSet::new();
    let mut pick = |it: &mut dyn Iterator<Item = usize>| -> Vec<usize> {
        it.filter(|&i| used.insert(path_of(i)))
            .take(opts.gallery)
            .collect()
    };
    let best = pick(&mut order.iter().copied().take(rows.len().div_ceil(2)));
    let worst = pick(&mut order.iter().rev().copied().take(rows.len() / 2));
    let mut maps = Vec::new();
    for (title, list) in [("Best episodes", &best), ("Worst episodes", &worst)] {
        if list.is_empty() {
            continue;
        }
        let _ = write!(
            h,
            "<h2>{title}</h2>\n<p class=\"muted\">{}</p>\n<div class=\"gallery\">\n",
            escape(&runs[0].name)
        );
        for &i in list {
            let row = &rows[i];
            let pred = runs[0]
                .preds
                .iter()
                .find(|p| p.instr_id == row.instr_id)
                .expect("scored items come from the run");
            let ep = src.episode(pred)?;
            let name = format!("maps/{}.png", file_safe(&row.instr_id));
            write_atomic(&out_dir.join(&name), &encode_map(&ep.scene, Format::Png)?)?;
            let caption = ep
                .scene
                .metrics
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(" · ");
            let _ = writeln!(
                h,
                "<figure><a href=\"{n}\"><img src=\"{n}\" alt=\"map of episode {id}\" loading=\"lazy\"></a><figcaption><b>{id}</b> {ok} — {c}</figcaption></figure>",
                n = escape(&name),
                id = escape(&row.instr_id),
                ok = if ep.scene.success == Some(true) { "<span class=\"ok\">success</span>" } else { "<span class=\"bad\">failure</span>" },
                c = escape(&caption),
            );
            maps.push(name);
        }
        h.push_str("</div>\n");
    }
    h.push_str("</body></html>\n");
    let index = out_dir.join("index.html");
    write_atomic(&index, h.as_bytes())?;
    Ok(ReportSummary {
        index,
        maps,
        scored: reports.iter().map(|(_, r)| r.len()).collect(),
    })
}

fn breakdown(
    h: &mut String,
    title: &str,
    what: &str,
    buckets: &[Bucket],
    runs: &[Run],
    reports: &[(ScoreReport, Vec<Row>)],
    cols: &[Column],
) {
    let _ = write!(
        h,
        "<h2>{title}</h2>\n<p class=\"muted\">{what}</p>\n<table><tr><th></th>"
    );
    for run in runs {
        let _ = write!(
            h,
            "<th class=\"run\" colspan=\"{}\">{}</th>",
            cols.len() + 1,
            escape(&run.name)
        );
    }
    h.push_str("</tr>\n<tr><th>bucket</th>");
    for _ in runs {
        h.push_str("<th>episodes</th>");
        for (c, _) in cols {
            let _ = write!(h, "<th>{c}</th>");
        }
    }
    h.push_str("</tr>\n");
    for (label, keep) in buckets {
        let _ = write!(h, "<tr><td>{}</td>", escape(label));
        for (_, rows) in reports {
            let sel: Vec<Row> = rows.iter().filter(|r| keep(r)).cloned().collect();
            let _ = write!(h, "<td>{}</td>", sel.len());
            for (_, f) in cols {
                let _ = write!(
                    h,
                    "<td>{}</td>",
                    if sel.is_empty() {
                        "–".into()
                    } else {
                        fmt(f(&sel))
                    }
                );
            }
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");
}

fn fmt(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2}")
    } else {
        "–".into()
    }
}

/// instr_ids are digits, letters and underscores; anything else becomes '_'.
fn file_safe(id: &str) -> String {
    id.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

const CSS: &str = "body{font-family:'DejaVu Sans',Verdana,sans-serif;margin:2em auto;max-width:1280px;color:#222;padding:0 1em}\
h1{font-size:1.6em}h2{font-size:1.25em;margin-top:1.6em}.muted{color:#666}\
table{border-collapse:collapse;font-size:.9em}th,td{border:1px solid #ddd;padding:.3em .6em;text-align:right}\
th{background:#f4f4f0}td:first-child{text-align:left}th.run{text-align:center}\
.gallery{display:grid;grid-template-columns:repeat(auto-fill,minmax(560px,1fr));gap:1em}\
figure{margin:0;border:1px solid #ddd;border-radius:6px;padding:.5em;background:#fff}figure img{width:100%;height:auto}\
figcaption{font-size:.85em;margin-top:.3em}.ok{color:#2e7d32;font-weight:bold}.bad{color:#c62828;font-weight:bold}";
