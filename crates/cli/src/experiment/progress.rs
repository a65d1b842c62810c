//! One progress view of all cells: on a terminal one bar per cell (its
//! position read from the cell's log, as the cell's own bars are off),
//! elsewhere a plain line whenever a cell starts, finishes or fails.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde_json::Value;

use cosmo::train::experiment::{Cell, Experiment};
use cosmo::train::log::JsonlLog;

pub struct Board {
    /// The terminal's bars (None: plain lines, or nothing when quiet).
    bars: Option<(MultiProgress, Vec<ProgressBar>)>,
    names: Vec<String>,
    logs: Vec<PathBuf>,
    pretrain_steps: Vec<u64>,
    running: Vec<std::sync::atomic::AtomicBool>,
    left: AtomicUsize,
    quiet: bool,
}

impl Board {
    pub fn new(exp: &Experiment, cells: &[Cell], quiet: bool) -> Self {
        let cfgs: Vec<_> = cells.iter().map(|c| exp.cell_config(*c)).collect();
        let bars = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let m = MultiProgress::with_draw_target(ProgressDrawTarget::stderr_with_hz(4));
            let style = ProgressStyle::with_template("{prefix:>24} [{bar:30}] {pos}/{len} {msg}")
                .expect("valid template")
                .progress_chars("=> ");
            let bars = cfgs
                .iter()
                .map(|cfg| {
                    let b = m.add(ProgressBar::new(cfg.pretrain.steps + cfg.finetune.steps));
                    b.set_style(style.clone());
                    b.set_prefix(cfg.run.name.clone());
                    b.set_message("queued");
                    b
                })
                .collect();
            (m, bars)
        });
        Board {
            bars,
            names: cfgs.iter().map(|c| c.run.name.clone()).collect(),
            logs: cfgs
                .iter()
                .map(|c| c.run.out_dir.join("log.jsonl"))
                .collect(),
            pretrain_steps: cfgs.iter().map(|c| c.pretrain.steps).collect(),
            running: cells.iter().map(|_| Default::default()).collect(),
            left: AtomicUsize::new(cells.len()),
            quiet,
        }
    }

    fn say(&self, i: usize, what: &str) {
        if self.quiet {
            return;
        }
        match &self.bars {
            Some((_, bars)) => bars[i].set_message(what.to_string()),
            None => eprintln!(
                "experiment: [{}/{}] {}: {what}",
                i + 1,
                self.names.len(),
                self.names[i]
            ),
        }
    }

    pub fn started(&self, i: usize, what: &str) {
        self.running[i].store(true, Ordering::SeqCst);
        self.say(i, what);
    }

    pub fn done(&self, i: usize) {
        self.end(i, "done".into());
    }

    pub fn failed(&self, i: usize, why: &str) {
        self.end(i, format!("failed: {why}"));
    }

    fn end(&self, i: usize, what: String) {
        self.running[i].store(false, Ordering::SeqCst);
        if let Some((_, bars)) = &self.bars {
            self.position(i);
            bars[i].finish_with_message(what);
        } else {
            self.say(i, &what);
        }
        self.left.fetch_sub(1, Ordering::SeqCst);
    }

    /// Moves cell `i`'s bar to the last step its log records.
    fn position(&self, i: usize) {
        let Some((_, bars)) = &self.bars else { return };
        let step = JsonlLog::read(&self.logs[i])
            .iter()
            .rev()
            .find_map(|r| {
                let s = r.get("step").and_then(Value::as_u64)?;
                match r.get("phase").and_then(Value::as_str)? {
                    "pretrain" => Some(s),
                    _ => Some(self.pretrain_steps[i] + s),
                }
            })
            .unwrap_or(0);
        bars[i].set_position(step);
    }

    /// Keeps the running cells' bars moving until every cell has ended.
    pub fn tick_until_done(&self) {
        if self.bars.is_none() {
            return;
        }
        while self.left.load(Ordering::SeqCst) > 0 {
            for (i, r) in self.running.iter().enumerate() {
                if r.load(Ordering::SeqCst) {
                    self.position(i);
                }
            }
            std::thread::sleep(Duration::from_millis(500));
        }
    }
}
