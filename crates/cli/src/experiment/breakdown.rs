//! SR and SPL by instruction length (R2R < 20 / 20-40 / > 40 words,
//! REVERIE < 15 / 15-30 / > 30) of a cell's val_unseen predictions, with
//! the buckets and word counts `cosmo report` uses (`vln_viz::report`).

use std::path::Path;

use vln::metrics::ground_truth::Task as GtTask;
use vln::metrics::score::{score_predictions, ItemScores};
use vln::metrics::{R2rMeans, ReverieMeans};
use vln_viz::buckets::{length_bucket, length_labels};
use vln_viz::report::rows_of;
use vln_viz::Sources;

use cosmo::train::runconfig::{RunConfig, Task};

use super::cell::PREDICTIONS;

/// One instruction-length bucket of one cell (rates x100).
#[derive(Clone, Debug)]
pub struct Bucket {
    pub label: String,
    pub episodes: usize,
    pub sr: f64,
    pub spl: f64,
}

/// The cell's three buckets, None when it wrote no val_unseen predictions.
pub fn of_cell(cfg: &RunConfig, dir: &Path) -> anyhow::Result<Option<[Bucket; 3]>> {
    let preds = dir.join(PREDICTIONS);
    if !preds.exists() {
        return Ok(None);
    }
    // The dataset the run trained on: its own synthetic world, or data.dir.
    let data = match cfg.data.source.as_str() {
        "files" => cfg.data.dir.clone().unwrap_or_default(),
        _ => dir.join("world"),
    };
    let task = match cfg.run.task {
        Task::R2r => GtTask::R2r,
        Task::Reverie => GtTask::Reverie,
    };
    let missing = |what: &str| anyhow::anyhow!("{}: no {what} for the breakdowns", data.display());
    let conn = vln::check::connectivity_dir(&data).ok_or_else(|| missing("connectivity/"))?;
    let ann = vln::annotations::annotation_file(&data, task, "val_unseen")
        .ok_or_else(|| missing("val_unseen annotation file"))?;
    let src = Sources::load(&conn, &ann, vln::annotations::bbox_source(&data).as_deref())?;
    let report = score_predictions(
        &src.gt,
        &src.conn,
        src.obj2vps.as_ref(),
        &vln::preds::read_predictions(&preds)?,
    )?;
    let rows = rows_of(&src, &report);
    let labels = length_labels(task);
    Ok(Some(std::array::from_fn(|b| {
        let scores: Vec<ItemScores> = rows
            .iter()
            .filter(|r| length_bucket(task, r.words) == b)
            .map(|r| r.scores)
            .collect();
        let (sr, spl) = rates(&scores);
        Bucket {
            label: labels[b].clone(),
            episodes: scores.len(),
            sr,
            spl,
        }
    })))
}

/// SR and SPL of a set of episodes (REVERIE's by the target's goal viewpoints).
fn rates(scores: &[ItemScores]) -> (f64, f64) {
    let r2r: Vec<_> = scores
        .iter()
        .filter_map(|s| match s {
            ItemScores::R2r(x) => Some(*x),
            _ => None,
        })
        .collect();
    let reverie: Vec<_> = scores
        .iter()
        .filter_map(|s| match s {
            ItemScores::Reverie(x) => Some(*x),
            _ => None,
        })
        .collect();
    if reverie.is_empty() {
        let m = R2rMeans::of(&r2r);
        (m.sr, m.spl)
    } else {
        let m = ReverieMeans::of(&reverie);
        (m.sr, m.spl)
    }
}
