//! `cosmo experiment --config FILE [--jobs N] [--json]`: every (variant,
//! seed) cell of an experiment file (`cosmo::train::experiment`) trained as
//! `cosmo train` trains a preset, `--jobs` cells at a time, each on one
//! thread and in its own run folder `<out_dir>/<variant>/seed<N>`; then the
//! mean +- std over seeds of each variant's final validation, written to
//! `results.md`, `results.json`, `results.csv` and `validation.png`.
//!
//! The experiment folder is reused: a finished cell is read back (its
//! folder left as it is), a killed one resumes from its checkpoint, one
//! killed before its first checkpoint starts over; `--force` deletes the
//! folder first.
//!
//! - `cell`: runs (or reads back) one cell;
//! - `results`: reads a finished cell folder and aggregates over seeds;
//! - `breakdown`: SR / SPL by instruction length, as `cosmo report`;
//! - `plot`: the validation curves, mean and band over seeds;
//! - `progress`: one line per cell.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{bail, Context};

use cosmo::train::experiment::{on_one_thread, Cell, Experiment};

mod breakdown;
mod cell;
mod plot;
mod progress;
mod results;

#[derive(clap::Args)]
pub struct Args {
    /// Experiment file (TOML): a base preset, [[variant]] tables (key
    /// overrides or another preset) and seeds; see experiments/README.md.
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// Cells trained at a time, each on one thread [default: one per core].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub jobs: Option<u64>,
    /// Delete the experiment folder (every cell's run) and start over;
    /// without it the folder is reused: finished cells are read back,
    /// killed ones resume from their checkpoints.
    #[arg(long)]
    pub force: bool,
    /// No progress output on stderr.
    #[arg(long)]
    pub quiet: bool,
    #[arg(long, help = crate::args::JSON_HELP)]
    pub json: bool,
}

/// What the experiment writes in its folder, besides the cells.
const OUTPUTS: [&str; 5] = [
    "experiment.toml",
    "results.md",
    "results.json",
    "results.csv",
    "validation.png",
];

pub fn run(a: Args) -> anyhow::Result<()> {
    let exp = Experiment::from_file(&a.config)?;
    let mut inputs: Vec<(&str, &Path)> = vec![("--config", exp.file.as_path())];
    inputs.extend(
        exp.variants
            .iter()
            .map(|v| ("a variant's preset", v.preset.as_path())),
    );
    for name in OUTPUTS {
        crate::outputs::not_an_input("the experiment folder", &exp.out_dir.join(name), &inputs)?;
    }
    if a.force {
        clear(&exp.out_dir, &inputs)?;
    }
    std::fs::create_dir_all(&exp.out_dir).with_context(|| {
        format!(
            "{}: cannot create the experiment folder",
            exp.out_dir.display()
        )
    })?;
    // The file the results came from, kept beside them.
    vln::atomic::write_atomic(
        &exp.out_dir.join("experiment.toml"),
        &std::fs::read(&exp.file)?,
    )?;

    let cells = exp.cells();
    let jobs = jobs(&exp, a.jobs, a.quiet);
    let board = progress::Board::new(&exp, &cells, a.quiet);
    let outcomes = run_cells(&exp, &cells, jobs, &board);

    let mut done = Vec::new();
    let mut failed = Vec::new();
    for (c, r) in cells.iter().zip(outcomes) {
        match r.and_then(|_| results::read_cell(&exp, *c)) {
            Ok(cell) => done.push(cell),
            Err(e) => failed.push(format!("{}: {e:#}", exp.cell_config(*c).run.name)),
        }
    }
    let rows = results::aggregate(&exp, &done)?;
    let mut files = results::write(&exp, &rows)?;
    files.extend(plot::draw(&exp, &rows)?);
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "cells": rows.iter().map(results::Row::json).collect::<Vec<_>>(),
                "out_dir": &exp.out_dir,
                "files": files,
            })
        );
    } else {
        print!("{}", results::table(&exp, &rows));
        for f in &files {
            println!("wrote {}", f.display());
        }
    }
    if !failed.is_empty() {
        bail!(
            "{}: {} of {} cells failed (the results hold the others; rerun to retry them):\n  {}",
            exp.file.display(),
            failed.len(),
            cells.len(),
            failed.join("\n  ")
        );
    }
    Ok(())
}

/// Cells at a time: `--jobs`, else one per core; one at a time when a
/// model has dropout, whose draws come from burn's shared generator (the
/// rule `cosmo demo` follows), so that a cell's numbers never depend on
/// what trains beside it.
fn jobs(exp: &Experiment, asked: Option<u64>, quiet: bool) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let want = asked.map_or(cores, |j| j as usize);
    let dropout = exp.variants.iter().find(|v| v.config.model.dropout > 0.0);
    match dropout {
        Some(v) if want > 1 => {
            if !quiet {
                cosmo::train::log::note(&format!(
                    "experiment: variant `{}` has model.dropout > 0: cells run one at a time",
                    v.name
                ));
            }
            1
        }
        _ => want.max(1),
    }
}

/// Runs every cell, `jobs` at a time, each on its own one-thread pool;
/// one result per cell, in order.
fn run_cells(
    exp: &Experiment,
    cells: &[Cell],
    jobs: usize,
    board: &progress::Board,
) -> Vec<anyhow::Result<()>> {
    let next = AtomicUsize::new(0);
    let slots: Vec<std::sync::Mutex<Option<anyhow::Result<()>>>> =
        cells.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..jobs.min(cells.len()) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(&c) = cells.get(i) else { break };
                let r = on_one_thread(|| cell::run(exp, c, i, board));
                *slots[i].lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
            });
        }
        board.tick_until_done();
    });
    slots
        .into_iter()
        .map(|m| {
            m.into_inner()
                .unwrap_or_else(|p| p.into_inner())
                .expect("every cell ran")
        })
        .collect()
}

/// `--force`: deletes the experiment folder, refusing one that holds an
/// input or does not look like an experiment's (no experiment.toml).
fn clear(dir: &Path, inputs: &[(&str, &Path)]) -> anyhow::Result<()> {
    if !dir.exists() {
        return Ok(());
    }
    let abs = dir.canonicalize()?;
    for (what, p) in inputs {
        if p.canonicalize().is_ok_and(|p| p.starts_with(&abs)) {
            bail!(
                "{}: --force would delete {what} {} inside it; move the input or pick another out_dir",
                dir.display(),
                p.display()
            );
        }
    }
    let empty = std::fs::read_dir(dir)?.next().is_none();
    if !empty && !dir.join("experiment.toml").exists() {
        bail!(
            "{}: --force deletes an experiment folder, and this one holds no experiment.toml; delete it yourself or pick another out_dir",
            dir.display()
        );
    }
    std::fs::remove_dir_all(dir)
        .with_context(|| format!("{}: cannot delete (--force)", dir.display()))
}
