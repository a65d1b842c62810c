//! Experiments: a grid of runs, (variant, seed) cells, each an ordinary
//! run of a preset (see [`super::run`]). This module is the framework-free
//! part `cosmo experiment` builds on: the experiment file (TOML), each
//! cell's [`RunConfig`], whether a cell has finished, what its log says,
//! and the statistics over seeds.
//!
//! ```toml
//! base = "configs/run_demo_cosmo.toml"      # relative to this file
//! seeds = [1, 2, 3]                          # replaces run.seed
//! out_dir = "runs/exp/rss"                   # default: runs/exp/<file stem>
//! [[variant]]
//! name = "cosmo"
//! [[variant]]
//! name = "rss_mamba"
//! set = { "model.hidden" = 64 }              # dotted keys of the base preset
//! [[variant]]
//! name = "duet"
//! preset = "configs/run_demo_duet.toml"      # instead of base
//! ```

use std::path::{Path, PathBuf};

use serde_json::{Map, Value};

use crate::error::CosmoError;

use super::checkpoint;
use super::runconfig::{RunConfig, Task};
use super::trainer::TrainerState;

/// One variant: a preset with key overrides, its config checked.
#[derive(Clone, Debug)]
pub struct Variant {
    pub name: String,
    /// The preset it starts from (the experiment's `base`, or its own `preset`).
    pub preset: PathBuf,
    /// `set`: (dotted key, value), in file order.
    pub set: Vec<(String, toml::Value)>,
    /// The preset with `set` applied (run.seed, name and out_dir are the cell's).
    pub config: RunConfig,
}

#[derive(Clone, Debug)]
pub struct Experiment {
    pub file: PathBuf,
    pub seeds: Vec<u64>,
    pub out_dir: PathBuf,
    pub variants: Vec<Variant>,
}

/// One (variant, seed) cell of the grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cell {
    pub variant: usize,
    pub seed: u64,
}

const TOP_KEYS: [&str; 4] = ["base", "seeds", "out_dir", "variant"];
const VARIANT_KEYS: [&str; 3] = ["name", "set", "preset"];

impl Experiment {
    /// Reads and checks an experiment file, every variant's preset included,
    /// so that a bad key fails before any cell runs. Errors name the file
    /// (the experiment's, or a preset's for an error inside it) and the key.
    pub fn from_file(file: &Path) -> Result<Self, CosmoError> {
        let name = file.display().to_string();
        let err = |key: &str, detail: String| CosmoError::Config {
            file: name.clone(),
            key: key.into(),
            detail,
        };
        let text = std::fs::read_to_string(file).map_err(|e| CosmoError::Load {
            file: name.clone(),
            detail: e.to_string(),
        })?;
        let root: toml::Table = toml::from_str(&text).map_err(|e| err("", e.to_string()))?;
        if let Some(k) = root.keys().find(|k| !TOP_KEYS.contains(&k.as_str())) {
            return Err(err(
                k,
                format!("unknown key (expected one of {TOP_KEYS:?})"),
            ));
        }
        // Presets are named relative to the experiment file.
        let here = file.parent().unwrap_or(Path::new(""));
        let path_at = |key: &str, v: &toml::Value| -> Result<PathBuf, CosmoError> {
            let s = v
                .as_str()
                .ok_or_else(|| err(key, format!("{v}: expected a path (a string)")))?;
            let p = here.join(s);
            if !p.is_file() {
                return Err(err(
                    key,
                    format!(
                        "{}: no such preset file (paths are relative to the experiment file)",
                        p.display()
                    ),
                ));
            }
            Ok(p)
        };
        let base = root.get("base").map(|v| path_at("base", v)).transpose()?;
        let seeds = seeds(root.get("seeds")).map_err(|d| err("seeds", d))?;
        let out_dir = match root.get("out_dir") {
            None => {
                let stem = file.file_stem().unwrap_or_default().to_string_lossy();
                Path::new("runs/exp").join(stem.as_ref())
            }
            Some(toml::Value::String(s)) if !s.is_empty() => PathBuf::from(s),
            Some(v) => return Err(err("out_dir", format!("{v}: expected a folder path"))),
        };
        let list = match root.get("variant") {
            Some(toml::Value::Array(a)) if !a.is_empty() => a,
            Some(toml::Value::Array(_)) | None => {
                return Err(err(
                    "variant",
                    "expected at least one [[variant]] table with a name".into(),
                ))
            }
            Some(v) => return Err(err("variant", format!("{v}: expected [[variant]] tables"))),
        };
        let mut variants: Vec<Variant> = Vec::with_capacity(list.len());
        for (i, v) in list.iter().enumerate() {
            let at = |k: &str| format!("variant[{i}].{k}");
            let t = v
                .as_table()
                .ok_or_else(|| err(&format!("variant[{i}]"), format!("{v}: expected a table")))?;
            if let Some(k) = t.keys().find(|k| !VARIANT_KEYS.contains(&k.as_str())) {
                return Err(err(
                    &at(k),
                    format!("unknown key (expected one of {VARIANT_KEYS:?})"),
                ));
            }
            let vname = match t.get("name") {
                Some(toml::Value::String(s)) => s.clone(),
                Some(v) => return Err(err(&at("name"), format!("{v}: expected a string"))),
                None => {
                    return Err(err(
                        &at("name"),
                        "missing: every variant needs a name".into(),
                    ))
                }
            };
            folder_name(&vname).map_err(|d| err(&at("name"), d))?;
            if variants.iter().any(|o| o.name == vname) {
                return Err(err(
                    &at("name"),
                    format!(
                        "`{vname}` names two variants (names are folder names: make them unique)"
                    ),
                ));
            }
            let preset = match (t.get("preset"), &base) {
                (Some(p), _) => path_at(&at("preset"), p)?,
                (None, Some(b)) => b.clone(),
                (None, None) => {
                    return Err(err(
                        "base",
                        format!("missing: variant `{vname}` names no preset, so the experiment needs a base preset"),
                    ))
                }
            };
            let set = match t.get("set") {
                None => Vec::new(),
                Some(toml::Value::Table(s)) => super::run::dotted_entries(s),
                Some(v) => {
                    return Err(err(
                        &at("set"),
                        format!(
                        "{v}: expected a table of dotted keys, e.g. {{ \"model.hidden\" = 64 }}"
                    ),
                    ))
                }
            };
            let config = variant_config(file, &vname, &preset, &set)?;
            if config.finetune.steps == 0 {
                return Err(CosmoError::Config {
                    file: preset.display().to_string(),
                    key: "finetune.steps".into(),
                    detail: format!(
                        "0 in variant `{vname}`: an experiment compares fine-tuned runs' validations"
                    ),
                });
            }
            if let Some(first) = variants.first() {
                if first.config.run.task != config.run.task {
                    return Err(err(
                        &at("name"),
                        format!(
                            "variant `{vname}` runs {:?} but `{}` runs {:?}: one experiment compares one task (run.task)",
                            config.run.task, first.name, first.config.run.task
                        ),
                    ));
                }
            }
            variants.push(Variant {
                name: vname,
                preset,
                set,
                config,
            });
        }
        Ok(Experiment {
            file: file.to_path_buf(),
            seeds,
            out_dir,
            variants,
        })
    }

    /// Every cell, variant by variant, seeds in file order.
    pub fn cells(&self) -> Vec<Cell> {
        (0..self.variants.len())
            .flat_map(|variant| self.seeds.iter().map(move |&seed| Cell { variant, seed }))
            .collect()
    }

    pub fn task(&self) -> Task {
        self.variants[0].config.run.task
    }

    /// The cell's run folder: `out_dir/<variant>/seed<N>`.
    pub fn cell_dir(&self, c: Cell) -> PathBuf {
        self.out_dir
            .join(&self.variants[c.variant].name)
            .join(format!("seed{}", c.seed))
    }

    /// The cell's run preset: the variant's, with the cell's seed, name
    /// (`<variant>-seed<N>`, which labels progress) and run folder.
    pub fn cell_config(&self, c: Cell) -> RunConfig {
        let v = &self.variants[c.variant];
        let mut cfg = v.config.clone();
        cfg.run.seed = c.seed;
        cfg.run.name = format!("{}-seed{}", v.name, c.seed);
        cfg.run.out_dir = self.cell_dir(c);
        cfg
    }
}

fn seeds(v: Option<&toml::Value>) -> Result<Vec<u64>, String> {
    let list = match v {
        Some(toml::Value::Array(a)) => a,
        Some(v) => return Err(format!("{v}: expected a list of seeds, e.g. [1, 2, 3]")),
        None => return Err("missing: expected a list of seeds, e.g. [1, 2, 3]".into()),
    };
    if list.is_empty() {
        return Err("[]: expected at least one seed".into());
    }
    let mut out: Vec<u64> = Vec::with_capacity(list.len());
    for s in list {
        let n = s
            .as_integer()
            .and_then(|n| u64::try_from(n).ok())
            .ok_or_else(|| format!("{s}: expected a non-negative integer"))?;
        if out.contains(&n) {
            return Err(format!("{n} is listed twice"));
        }
        out.push(n);
    }
    Ok(out)
}

/// A variant name is a folder name: letters, digits, `_`, `-`, `.`, not
/// starting with `.`.
fn folder_name(s: &str) -> Result<(), String> {
    let ok = !s.is_empty()
        && !s.starts_with('.')
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if ok {
        Ok(())
    } else {
        Err(format!(
            "`{s}`: expected a folder name (letters, digits, _ - ., not starting with .)"
        ))
    }
}

/// Sets dotted `key` in a preset's TOML, creating the tables on its way;
/// Err(detail) where a part of the way is a value, not a table.
pub fn set_dotted(root: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err("expected a dotted key such as model.hidden".into());
    }
    let (last, path) = parts.split_last().expect("split gives one part at least");
    let mut t = root;
    for (i, p) in path.iter().enumerate() {
        let entry = t
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = match entry {
            toml::Value::Table(inner) => inner,
            v => {
                return Err(format!(
                    "`{}` is {v} in the preset, not a table",
                    parts[..=i].join(".")
                ))
            }
        };
    }
    t.insert(last.to_string(), value);
    Ok(())
}

/// The variant's preset with `set` applied, parsed and checked as a run
/// preset: an error in the preset itself names the preset, one a `set` key
/// causes names the experiment file, the variant and the key.
fn variant_config(
    file: &Path,
    name: &str,
    preset: &Path,
    set: &[(String, toml::Value)],
) -> Result<RunConfig, CosmoError> {
    let base = RunConfig::from_toml_file(preset)?;
    if set.is_empty() {
        return Ok(base);
    }
    let label = format!("{} (variant `{name}`)", file.display());
    let text = std::fs::read_to_string(preset).map_err(|e| CosmoError::Load {
        file: preset.display().to_string(),
        detail: e.to_string(),
    })?;
    let mut root: toml::Table = toml::from_str(&text).map_err(|e| CosmoError::Load {
        file: preset.display().to_string(),
        detail: e.to_string(),
    })?;
    for (k, v) in set {
        set_dotted(&mut root, k, v.clone()).map_err(|detail| CosmoError::Config {
            file: label.clone(),
            key: format!("set.\"{k}\""),
            detail,
        })?;
    }
    let text = toml::to_string(&root).map_err(|e| CosmoError::Load {
        file: label.clone(),
        detail: e.to_string(),
    })?;
    RunConfig::from_toml_str(&text, &label).map_err(|e| match e {
        // An override's own key is named as the file spells it.
        CosmoError::Config { file, key, detail }
            if set
                .iter()
                .any(|(k, _)| *k == key || k.starts_with(&format!("{key}."))) =>
        {
            CosmoError::Config {
                file,
                key: format!("set.\"{key}\""),
                detail,
            }
        }
        e => e,
    })
}

/// Whether the run in `cfg.run.out_dir` has finished: its `last`
/// checkpoint is at the final fine-tuning step and its log holds the
/// validation of that step.
pub fn finished(cfg: &RunConfig) -> bool {
    let out = &cfg.run.out_dir;
    let steps = cfg.finetune.steps;
    let at_end = checkpoint::read_manifest(&out.join("last"))
        .ok()
        .and_then(|m| serde_json::from_value::<TrainerState>(m.state).ok())
        .is_some_and(|s| s.phase == "finetune" && s.step == steps);
    at_end
        && super::log::JsonlLog::read(&out.join("log.jsonl"))
            .iter()
            .any(|r| is_validation(r) && r["step"].as_u64() == Some(steps))
}

fn is_validation(r: &Value) -> bool {
    r.get("eval").is_some() && r["phase"] == "finetune"
}

/// The split an experiment reports of a run validating `splits`:
/// val_unseen when validated, else the first.
pub fn reported_split(splits: &[String]) -> &str {
    splits
        .iter()
        .find(|s| *s == "val_unseen")
        .or(splits.first())
        .map_or("val_unseen", String::as_str)
}

/// The metrics of the last validation of `split` in a run's log records
/// (`log.jsonl`: `{"phase": "finetune", "step", "eval": true, "<split>":
/// {"sr", "spl", ...}}`), with its step.
pub fn final_validation(records: &[Value], split: &str) -> Option<(u64, Map<String, Value>)> {
    records
        .iter()
        .rev()
        .filter(|r| is_validation(r))
        .find_map(|r| Some((r["step"].as_u64()?, r.get(split)?.as_object()?.clone())))
}

/// (step, value) of `metric` at every validation of `split`.
pub fn validation_curve(records: &[Value], split: &str, metric: &str) -> Vec<(u64, f64)> {
    records
        .iter()
        .filter(|r| is_validation(r))
        .filter_map(|r| Some((r["step"].as_u64()?, r.get(split)?.get(metric)?.as_f64()?)))
        .collect()
}

/// The metrics an experiment tabulates (log keys; rates x100, NE in metres).
pub fn metrics(task: Task) -> &'static [&'static str] {
    match task {
        Task::R2r => &["sr", "spl", "osr", "ne"],
        Task::Reverie => &["sr", "spl", "osr", "rgs", "rgspl"],
    }
}

/// Mean and sample standard deviation (n - 1; 0 for one value; NaN for none).
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = xs.iter().sum::<f64>() / n;
    if xs.len() == 1 {
        return (mean, 0.0);
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

/// Runs `f` on a fresh rayon pool of one thread (the CPU kernels' rayon
/// calls stay on it) with a stack deep enough for backward passes, as
/// `cosmo demo` runs each agent: one cell per core.
pub fn on_one_thread<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .stack_size(64 << 20)
        .thread_name(|_| "cosmo-cell".into())
        .build()
        .expect("build a one-thread pool");
    pool.install(|| {
        crate::par::keep_to_this_thread();
        f()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_std_over_seeds() {
        assert_eq!(mean_std(&[5.0]), (5.0, 0.0));
        let (m, s) = mean_std(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        assert!((s - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn dotted_keys_create_tables_and_refuse_values_on_the_way() {
        let mut t: toml::Table = toml::from_str("[model]\npreset = \"tiny\"\n").unwrap();
        set_dotted(&mut t, "model.hidden", 64.into()).unwrap();
        set_dotted(&mut t, "finetune.eval_every", 2.into()).unwrap();
        assert_eq!(t["model"]["hidden"].as_integer(), Some(64));
        assert_eq!(t["finetune"]["eval_every"].as_integer(), Some(2));
        let e = set_dotted(&mut t, "model.preset.x", 1.into()).unwrap_err();
        assert!(e.contains("model.preset"), "{e}");
        assert!(set_dotted(&mut t, "model..x", 1.into()).is_err());
    }

    #[test]
    fn the_reported_split_is_val_unseen_when_validated() {
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        assert_eq!(
            reported_split(&s(&["val_seen", "val_unseen"])),
            "val_unseen"
        );
        assert_eq!(reported_split(&s(&["val_seen"])), "val_seen");
    }
}
