//! What a finished cell's folder says (its log, effective config, speed and
//! predictions), and the statistics over seeds: one [`Row`] per variant,
//! written as results.md, results.json and results.csv.

use std::fmt::Write;
use std::path::PathBuf;

use anyhow::{anyhow, Context};
use serde_json::{json, Map, Value};

use cosmo::train::experiment::{
    final_validation, mean_std, metrics, reported_split, validation_curve, Cell, Experiment,
};
use cosmo::train::log::JsonlLog;
use cosmo::train::runconfig::{RunConfig, Task};

use super::breakdown::{self, Bucket};
use super::cell::CELL_FILE;

/// One finished cell, as its folder records it.
pub struct CellResult {
    pub cell: Cell,
    /// The split reported (val_unseen when validated) and its last validation step.
    pub split: String,
    pub step: u64,
    /// The final validation, in [`metrics`] order.
    pub values: Vec<f64>,
    /// SR at every validation of `split`.
    pub curve: Vec<(u64, f64)>,
    /// Fine-tuning episodes/s (None: trained by a process killed before it said).
    pub episodes_per_s: Option<f64>,
    pub breakdown: Option<[Bucket; 3]>,
    /// The effective config the run was trained with (its config.toml).
    pub config: RunConfig,
}

/// Reads a finished cell's folder.
pub fn read_cell(exp: &Experiment, c: Cell) -> anyhow::Result<CellResult> {
    let dir = exp.cell_dir(c);
    let config = RunConfig::from_toml_file(&dir.join("config.toml"))?;
    let log = dir.join("log.jsonl");
    let records = JsonlLog::read(&log);
    let split = reported_split(&config.finetune.eval_splits).to_string();
    let (step, m) = final_validation(&records, &split)
        .ok_or_else(|| anyhow!("{}: no validation of {split}", log.display()))?;
    let values = metrics(config.run.task)
        .iter()
        .map(|k| {
            m.get(*k).and_then(Value::as_f64).ok_or_else(|| {
                anyhow!("{}: the step {step} validation has no `{k}`", log.display())
            })
        })
        .collect::<anyhow::Result<Vec<f64>>>()?;
    let summary = dir.join(CELL_FILE);
    let cell_file: Value = serde_json::from_slice(
        &std::fs::read(&summary).with_context(|| format!("{}", summary.display()))?,
    )
    .with_context(|| format!("{}", summary.display()))?;
    Ok(CellResult {
        cell: c,
        curve: validation_curve(&records, &split, "sr"),
        split,
        step,
        values,
        episodes_per_s: cell_file["finetune"]["episodes_per_s"].as_f64(),
        breakdown: breakdown::of_cell(&config, &dir)?,
        config,
    })
}

/// One instruction-length bucket over seeds: SR and SPL as (mean, std).
pub struct BucketStats {
    pub label: String,
    pub episodes: usize,
    pub sr: (f64, f64),
    pub spl: (f64, f64),
}

/// One variant over its finished seeds.
pub struct Row {
    pub name: String,
    pub task: Task,
    pub seeds: Vec<u64>,
    pub split: String,
    pub step: u64,
    /// (metric, mean, std), in [`metrics`] order.
    pub stats: Vec<(&'static str, f64, f64)>,
    pub per_seed: Vec<(u64, Vec<f64>)>,
    /// `cosmo info`'s parameters and MACs of the trained model config.
    pub parameters: Option<usize>,
    pub macs: Option<u64>,
    /// Mean and std of fine-tuning episodes/s over the seeds that report it.
    pub episodes_per_s: (f64, f64),
    pub breakdown: Vec<BucketStats>,
    /// SR validation curve: (step, mean, std) over the seeds validated there.
    pub curve: Vec<(u64, f64, f64)>,
}

pub fn aggregate(exp: &Experiment, cells: &[CellResult]) -> anyhow::Result<Vec<Row>> {
    let task = exp.task();
    let names = metrics(task);
    let mut rows = Vec::new();
    for (vi, v) in exp.variants.iter().enumerate() {
        let mine: Vec<&CellResult> = cells.iter().filter(|c| c.cell.variant == vi).collect();
        let column = |k: usize| mine.iter().map(|c| c.values[k]).collect::<Vec<f64>>();
        let stats = names
            .iter()
            .enumerate()
            .map(|(k, n)| {
                let (m, s) = mean_std(&column(k));
                (*n, m, s)
            })
            .collect();
        let info = mine
            .first()
            .map(|c| cosmo::probe::model_info(&c.config.model, &cosmo::device::cpu()));
        let speeds: Vec<f64> = mine.iter().filter_map(|c| c.episodes_per_s).collect();
        let with_breakdown: Vec<&[Bucket; 3]> =
            mine.iter().filter_map(|c| c.breakdown.as_ref()).collect();
        let breakdown = (0..3)
            .filter_map(|b| {
                let first = with_breakdown.first()?;
                let sr: Vec<f64> = with_breakdown.iter().map(|x| x[b].sr).collect();
                let spl: Vec<f64> = with_breakdown.iter().map(|x| x[b].spl).collect();
                Some(BucketStats {
                    label: first[b].label.clone(),
                    episodes: first[b].episodes,
                    sr: mean_std(&sr),
                    spl: mean_std(&spl),
                })
            })
            .collect();
        let mut steps: Vec<u64> = mine
            .iter()
            .flat_map(|c| c.curve.iter().map(|p| p.0))
            .collect();
        steps.sort_unstable();
        steps.dedup();
        let curve = steps
            .iter()
            .map(|&s| {
                let at: Vec<f64> = mine
                    .iter()
                    .filter_map(|c| c.curve.iter().find(|p| p.0 == s).map(|p| p.1))
                    .collect();
                let (m, sd) = mean_std(&at);
                (s, m, sd)
            })
            .collect();
        rows.push(Row {
            name: v.name.clone(),
            task,
            seeds: mine.iter().map(|c| c.cell.seed).collect(),
            split: mine.first().map_or_else(
                || reported_split(&v.config.finetune.eval_splits).to_string(),
                |c| c.split.clone(),
            ),
            step: mine.first().map_or(v.config.finetune.steps, |c| c.step),
            stats,
            per_seed: mine
                .iter()
                .map(|c| (c.cell.seed, c.values.clone()))
                .collect(),
            parameters: info.as_ref().map(|i| i.parameters),
            macs: info.as_ref().map(|i| i.macs),
            episodes_per_s: mean_std(&speeds),
            breakdown,
            curve,
        });
    }
    Ok(rows)
}

impl Row {
    /// The variant as `--json` and results.json give it (rates x100, the
    /// logs' values unrounded; NaN, for no finished seed, is null).
    pub fn json(&self) -> Value {
        let mut v = Map::new();
        v.insert("variant".into(), json!(self.name));
        v.insert("seeds".into(), json!(self.seeds.len()));
        v.insert("seed_list".into(), json!(self.seeds));
        v.insert("split".into(), json!(self.split));
        v.insert("step".into(), json!(self.step));
        for (k, m, s) in &self.stats {
            v.insert(format!("{k}_mean"), json!(m));
            v.insert(format!("{k}_std"), json!(s));
        }
        v.insert("parameters".into(), json!(self.parameters));
        v.insert("macs".into(), json!(self.macs));
        v.insert(
            "train_episodes_per_s_mean".into(),
            json!(self.episodes_per_s.0),
        );
        v.insert(
            "train_episodes_per_s_std".into(),
            json!(self.episodes_per_s.1),
        );
        let buckets: Vec<Value> = self
            .breakdown
            .iter()
            .map(|b| {
                json!({"words": b.label, "episodes": b.episodes, "sr_mean": b.sr.0,
                       "sr_std": b.sr.1, "spl_mean": b.spl.0, "spl_std": b.spl.1})
            })
            .collect();
        v.insert("by_instruction_length".into(), json!(buckets));
        let per_seed: Vec<Value> = self
            .per_seed
            .iter()
            .map(|(seed, vals)| {
                let mut o = Map::new();
                o.insert("seed".into(), json!(seed));
                for ((k, _, _), x) in self.stats.iter().zip(vals) {
                    o.insert((*k).into(), json!(x));
                }
                Value::Object(o)
            })
            .collect();
        v.insert("per_seed".into(), json!(per_seed));
        Value::Object(v)
    }
}

fn header(k: &str) -> &'static str {
    match k {
        "sr" => "SR",
        "spl" => "SPL",
        "osr" => "OSR",
        "ne" => "NE (m)",
        "rgs" => "RGS",
        "rgspl" => "RGSPL",
        _ => "?",
    }
}

fn pm((m, s): (f64, f64), digits: usize) -> String {
    if m.is_nan() {
        return "–".into();
    }
    format!("{m:.digits$} ± {s:.digits$}")
}

/// results.md: the table over seeds and the breakdowns.
pub fn table(exp: &Experiment, rows: &[Row]) -> String {
    let mut t = String::new();
    let seeds: Vec<String> = exp.seeds.iter().map(u64::to_string).collect();
    let _ = writeln!(t, "# Experiment `{}`\n", exp.file.display());
    let _ = writeln!(
        t,
        "{} variants x seeds [{}]. Each cell's final validation (the last one its log \
         records; split and step per row), mean ± sample std over the finished seeds \
         (n - 1; a variant with one finished seed shows std 0). Rates x100, NE in metres. \
         Parameters and MACs as `cosmo info` gives them (MACs: the text and one navigation \
         step on the paper's probe); train episodes/s: fine-tuning, of the process that \
         trained each cell (one thread per cell).\n",
        rows.len(),
        seeds.join(", ")
    );
    let names = rows.first().map_or(&[][..], |r| metrics(r.task));
    let _ = write!(t, "| variant | seeds | split (step) |");
    for k in names {
        let _ = write!(t, " {} |", header(k));
    }
    let _ = writeln!(t, " parameters | MACs (G) | train episodes/s |");
    let _ = writeln!(
        t,
        "|---|---:|---|{}---:|---:|---:|",
        "---:|".repeat(names.len())
    );
    for r in rows {
        let _ = write!(
            t,
            "| {} | {} | {} ({}) |",
            r.name,
            r.seeds.len(),
            r.split,
            r.step
        );
        for (k, m, s) in &r.stats {
            let _ = write!(t, " {} |", pm((*m, *s), if *k == "ne" { 2 } else { 1 }));
        }
        let _ = writeln!(
            t,
            " {} | {} | {} |",
            r.parameters.map_or("–".into(), |p| p.to_string()),
            r.macs
                .map_or("–".into(), |m| format!("{:.4}", m as f64 / 1e9)),
            pm(r.episodes_per_s, 1)
        );
    }
    if rows.iter().any(|r| !r.breakdown.is_empty()) {
        let _ = writeln!(
            t,
            "\n## By instruction length\n\nThe final model (`last`) of each cell on all of \
             val_unseen, scored as `cosmo report` scores it; mean ± std over seeds.\n"
        );
        let _ = writeln!(t, "| variant | instruction | episodes | SR | SPL |");
        let _ = writeln!(t, "|---|---|---:|---:|---:|");
        for r in rows {
            for b in &r.breakdown {
                let _ = writeln!(
                    t,
                    "| {} | {} | {} | {} | {} |",
                    r.name,
                    b.label,
                    b.episodes,
                    pm(b.sr, 1),
                    pm(b.spl, 1)
                );
            }
        }
    }
    t
}

fn csv(rows: &[Row]) -> String {
    let mut t = String::new();
    let names = rows.first().map_or(&[][..], |r| metrics(r.task));
    t.push_str("variant,seeds,split,step");
    for k in names {
        let _ = write!(t, ",{k}_mean,{k}_std");
    }
    t.push_str(",parameters,macs,train_episodes_per_s_mean,train_episodes_per_s_std\n");
    let num = |x: f64| {
        if x.is_nan() {
            String::new()
        } else {
            x.to_string()
        }
    };
    for r in rows {
        let _ = write!(t, "{},{},{},{}", r.name, r.seeds.len(), r.split, r.step);
        for (_, m, s) in &r.stats {
            let _ = write!(t, ",{},{}", num(*m), num(*s));
        }
        let _ = writeln!(
            t,
            ",{},{},{},{}",
            r.parameters.map_or(String::new(), |p| p.to_string()),
            r.macs.map_or(String::new(), |m| m.to_string()),
            num(r.episodes_per_s.0),
            num(r.episodes_per_s.1)
        );
    }
    t
}

/// Writes results.md, results.json and results.csv; returns their paths.
pub fn write(exp: &Experiment, rows: &[Row]) -> anyhow::Result<Vec<PathBuf>> {
    let json = json!({
        "experiment": exp.file,
        "seeds": exp.seeds,
        "cells": rows.iter().map(Row::json).collect::<Vec<_>>(),
    });
    let files = [
        ("results.md", table(exp, rows)),
        ("results.json", serde_json::to_string_pretty(&json)? + "\n"),
        ("results.csv", csv(rows)),
    ];
    let mut out = Vec::new();
    for (name, text) in files {
        let p = exp.out_dir.join(name);
        vln::atomic::write_atomic(&p, text.as_bytes())?;
        out.push(p);
    }
    Ok(out)
}
