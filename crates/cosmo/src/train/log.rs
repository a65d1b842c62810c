//! Run logging: one JSON object per line (append-only JSONL; a resumed run
//! first drops the records past its checkpoint so the log matches the
//! weights, and any line a crash tore), and a progress bar with loss, lr, steps/s and ETA. When stderr
//! is not a terminal the bar is replaced by a plain line every few seconds,
//! so piped runs still show progress.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde_json::Value;

use crate::error::CosmoError;

pub struct JsonlLog {
    path: PathBuf,
    file: Option<std::fs::File>,
}

impl JsonlLog {
    /// Opens `path` for appending, keeping only records whose `step` is at
    /// most `keep_until` (all records when None; a fresh file when Some(0)
    /// and the phase restarts). A line that is not a JSON object (a record
    /// torn by a crash or power cut) is dropped, with a note.
    pub fn open(path: &Path, keep_until: Option<(&str, u64)>) -> Result<Self, CosmoError> {
        let err = |e: std::io::Error| CosmoError::Load {
            file: path.display().to_string(),
            detail: e.to_string(),
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(err)?;
        }
        let old = match std::fs::read(path) {
            Ok(b) => String::from_utf8_lossy(&b).into_owned(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(err(e)),
        };
        let (mut kept, mut torn, mut past) = (Vec::new(), 0usize, 0usize);
        for line in old.lines() {
            match serde_json::from_str::<Value>(line) {
                Ok(v) if v.is_object() => {
                    let later = keep_until.is_some_and(|(phase, step)| {
                        v.get("phase").and_then(Value::as_str) == Some(phase)
                            && v.get("step").and_then(Value::as_u64).unwrap_or(0) > step
                    });
                    if later {
                        past += 1;
                    } else {
                        kept.push(line);
                    }
                }
                _ => torn += 1,
            }
        }
        if torn > 0 {
            note(&format!(
                "{}: dropped {torn} torn line(s) (a crash mid-write)",
                path.display()
            ));
        }
        let clean = old.is_empty() || old.ends_with('\n');
        if torn > 0 || past > 0 || !clean {
            let mut text = kept.join("\n");
            if !text.is_empty() {
                text.push('\n');
            }
            super::checkpoint::atomic_write(path, text.as_bytes())?;
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(err)?;
        Ok(JsonlLog {
            path: path.to_path_buf(),
            file: Some(file),
        })
    }

    /// A log that writes nothing (quick runs, tests).
    pub fn none() -> Self {
        JsonlLog {
            path: PathBuf::new(),
            file: None,
        }
    }

    /// Appends one record, in one write (a kill never interleaves records).
    pub fn write(&mut self, record: &Value) -> Result<(), CosmoError> {
        if let Some(f) = &mut self.file {
            let line = format!("{record}\n");
            f.write_all(line.as_bytes()).map_err(|e| CosmoError::Load {
                file: self.path.display().to_string(),
                detail: e.to_string(),
            })?;
        }
        Ok(())
    }

    /// Flushes the records written so far to disk (before a checkpoint
    /// that covers them is committed).
    pub fn sync(&self) -> Result<(), CosmoError> {
        if let Some(f) = &self.file {
            f.sync_data().map_err(|e| CosmoError::Load {
                file: self.path.display().to_string(),
                detail: format!("cannot flush the log: {e}"),
            })?;
        }
        Ok(())
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Every record of a JSONL file (unparsable lines skipped).
    pub fn read(path: &Path) -> Vec<Value> {
        std::fs::read_to_string(path)
            .unwrap_or_default()
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect()
    }
}

/// Every bar of the process, so that runs training side by side draw
/// their bars one under the other instead of over each other.
fn bars() -> &'static MultiProgress {
    static BARS: OnceLock<MultiProgress> = OnceLock::new();
    BARS.get_or_init(|| MultiProgress::with_draw_target(ProgressDrawTarget::stderr_with_hz(4)))
}

/// Prints a line to stderr above any progress bars.
pub fn note(line: &str) {
    if std::io::stderr().is_terminal() {
        bars().println(line).ok();
    } else {
        eprintln!("{line}");
    }
}

/// Progress of one phase.
pub struct Progress {
    bar: Option<ProgressBar>,
    label: String,
    total: u64,
    start_step: u64,
    started: Instant,
    last_plain: Instant,
    quiet: bool,
}

impl Progress {
    pub fn new(label: &str, start: u64, total: u64, quiet: bool) -> Self {
        let tty = std::io::stderr().is_terminal();
        let bar = (!quiet && tty).then(|| {
            let b = bars().add(ProgressBar::new(total));
            b.set_style(
                ProgressStyle::with_template(
                    "{prefix:>20} [{bar:30}] {pos}/{len} {msg} ({per_sec}, ETA {eta})",
                )
                .expect("valid template")
                .progress_chars("=> "),
            );
            b.set_prefix(label.to_string());
            b.set_position(start);
            b
        });
        let now = Instant::now();
        Progress {
            bar,
            label: label.into(),
            total,
            start_step: start,
            started: now,
            last_plain: now,
            quiet,
        }
    }

    /// Reports that `step` steps are done.
    pub fn update(&mut self, step: u64, msg: &str) {
        if let Some(b) = &self.bar {
            b.set_position(step);
            b.set_message(msg.to_string());
        } else if !self.quiet
            && (self.last_plain.elapsed() >= Duration::from_secs(5) || step == self.total)
        {
            self.last_plain = Instant::now();
            let rate = self.rate(step);
            let eta = if rate > 0.0 {
                (self.total.saturating_sub(step)) as f64 / rate
            } else {
                0.0
            };
            eprintln!(
                "{:>20} {step}/{} {msg} ({rate:.2} steps/s, ETA {eta:.0}s)",
                self.label, self.total
            );
        }
    }

    pub fn rate(&self, step: u64) -> f64 {
        let secs = self.started.elapsed().as_secs_f64();
        if secs > 0.0 {
            step.saturating_sub(self.start_step) as f64 / secs
        } else {
            0.0
        }
    }

    pub fn println(&self, line: &str) {
        if self.quiet {
            return;
        }
        note(line);
    }

    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
            bars().remove(b);
        }
    }
}

/// Curves of a run's JSONL log: (name, points) per line.
pub struct Curves {
    /// Training loss per step, per phase.
    pub losses: Vec<(String, Vec<(f64, f64)>)>,
    /// Validation SR and SPL per split, by fine-tuning step.
    pub validation: Vec<(String, Vec<(f64, f64)>)>,
}

pub fn curves(records: &[Value]) -> Curves {
    let mut losses: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    let mut validation: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    fn push(list: &mut Vec<(String, Vec<(f64, f64)>)>, name: String, p: (f64, f64)) {
        match list.iter_mut().find(|(n, _)| *n == name) {
            Some((_, v)) => v.push(p),
            None => list.push((name, vec![p])),
        }
    }
    for r in records {
        let phase = r.get("phase").and_then(Value::as_str).unwrap_or("?");
        let step = r.get("step").and_then(Value::as_f64).unwrap_or(0.0);
        if let Some(l) = r.get("loss").and_then(Value::as_f64) {
            push(&mut losses, format!("{phase} loss"), (step, l));
        }
        if r.get("eval").is_some() {
            for (split, m) in r.as_object().into_iter().flatten() {
                for metric in ["sr", "spl"] {
                    if let Some(v) = m.get(metric).and_then(Value::as_f64) {
                        push(
                            &mut validation,
                            format!("{split} {}", metric.to_uppercase()),
                            (step, v),
                        );
                    }
                }
            }
        }
    }
    Curves { losses, validation }
}
