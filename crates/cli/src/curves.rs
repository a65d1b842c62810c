//! Learning-curve pictures of a run folder (shared by train and demo).

use std::path::{Path, PathBuf};

use vln_viz::curves::{save_chart, smooth, Series};

/// Draws `<run>/loss.png` and, when validated, `<run>/validation.png` from
/// the run's JSONL log; returns the files written.
pub fn draw_run_curves(log: &Path, title: &str) -> anyhow::Result<Vec<PathBuf>> {
    let c = cosmo::train::log::curves(&cosmo::train::log::JsonlLog::read(log));
    let dir = log.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    if !c.losses.is_empty() {
        let series: Vec<Series> = c
            .losses
            .iter()
            .map(|(n, p)| Series {
                name: n.clone(),
                points: smooth(p, 5),
            })
            .collect();
        let path = dir.join("loss.png");
        save_chart(
            &path,
            &format!("{title}: training loss"),
            "step",
            "loss (5-point mean)",
            &series,
        )?;
        out.push(path);
    }
    if !c.validation.is_empty() {
        let series: Vec<Series> = c
            .validation
            .iter()
            .map(|(n, p)| Series {
                name: n.clone(),
                points: p.clone(),
            })
            .collect();
        let path = dir.join("validation.png");
        save_chart(
            &path,
            &format!("{title}: validation"),
            "fine-tuning step",
            "x100",
            &series,
        )?;
        out.push(path);
    }
    Ok(out)
}
