//! Fuzzing cosmo's input files (issue 16, item 5) as property tests: TOML
//! run presets (`RunConfig`), TOML model configs (`NavModelConfig`) and
//! checkpoint manifests (`checkpoint::read_manifest`, then `load_nav`).
//! Each target gets arbitrary text or bytes, and structure-aware edits of a
//! valid document (the shipped `configs/*.toml`, a checkpoint just saved):
//! keys deleted, duplicated, retyped, emptied, numbers made NaN / infinite /
//! negative / huge, unknown keys added, text truncated or spliced.
//!
//! The property: Ok or Err, never a panic; an Err names the file and, for a
//! document that parses, the key; an Ok passes its own range checks and
//! survives a round trip through the text cosmo writes. The edit machinery
//! is vln's (`crates/vln/tests/fuzz_common`), with a TOML tree here.
//!
//! Longer runs: `PROPTEST_CASES=20000 cargo test -p cosmo --test
//! fuzz_inputs -- --nocapture` (each target prints its case count).

#[path = "../../vln/tests/fuzz_common/mod.rs"]
mod fuzz_common;

use std::path::{Path, PathBuf};
use std::sync::LazyLock;

use cosmo::burn::prelude::Device;
use cosmo::config::NavModelConfig;
use cosmo::error::CosmoError;
use cosmo::train::checkpoint;
use cosmo::train::runconfig::RunConfig;
use fuzz_common::*;
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::TestRunner;
use serde_json::Value;

// ---------------------------------------------------------------- harness

fn configs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

/// A folder of its own per target under target/tmp, removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new(target: &str) -> Self {
        let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
        // Statics never drop: sweep the folders of runs that have ended.
        if Path::new("/proc/self").exists() {
            for e in std::fs::read_dir(tmp).into_iter().flatten().flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                let pid = name
                    .strip_prefix("cosmo-fuzz-")
                    .and_then(|r| r.split('-').next());
                if pid.is_some_and(|p| !Path::new("/proc").join(p).exists()) {
                    let _ = std::fs::remove_dir_all(e.path());
                }
            }
        }
        let d = tmp.join(format!("cosmo-fuzz-{}-{target}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        Scratch(d)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn edited(seeds: usize) -> impl Strategy<Value = (usize, Vec<Edit>, Vec<ByteEdit>)> {
    (0..seeds, edits(), byte_edits(1))
}

/// An Err from reading `file`: it names the file; a document that parsed
/// (`parsed`) is refused by key.
fn assert_names(e: &CosmoError, file: &str, parsed: bool) -> &'static str {
    let msg = e.to_string();
    assert!(msg.starts_with(file), "error does not name {file}: {msg}");
    match e {
        CosmoError::Config { key, detail, .. } => {
            assert!(!detail.is_empty(), "no detail: {msg}");
            assert!(!parsed || !key.is_empty(), "no key: {msg}");
            if key.is_empty() {
                "err syntax"
            } else {
                "err key"
            }
        }
        CosmoError::Load { detail, .. } => {
            assert!(!detail.is_empty(), "no detail: {msg}");
            "err load"
        }
        CosmoError::Input { .. } | CosmoError::Device { .. } => {
            panic!("a file error that names no file: {msg}")
        }
    }
}

// ---------------------------------------------------------------- TOML trees

impl Doc for toml::Value {
    fn len(&self) -> usize {
        match self {
            toml::Value::Array(a) => a.len(),
            toml::Value::Table(t) => t.len(),
            _ => 0,
        }
    }
    fn child(&self, i: usize) -> Option<&Self> {
        match self {
            toml::Value::Array(a) => a.get(i),
            toml::Value::Table(t) => t.values().nth(i),
            _ => None,
        }
    }
    fn child_mut(&mut self, i: usize) -> Option<&mut Self> {
        match self {
            toml::Value::Array(a) => a.get_mut(i),
            toml::Value::Table(t) => t.iter_mut().nth(i).map(|(_, v)| v),
            _ => None,
        }
    }
    fn remove(&mut self, i: usize) {
        match self {
            toml::Value::Array(a) => {
                a.remove(i);
            }
            toml::Value::Table(t) => {
                let k = t.keys().nth(i).cloned().unwrap();
                t.remove(&k);
            }
            _ => {}
        }
    }
    fn duplicate(&mut self, i: usize) {
        match self {
            toml::Value::Array(a) => {
                let v = a[i].clone();
                a.insert(i + 1, v);
            }
            toml::Value::Table(t) => {
                let n = t.len();
                let v = t.values().nth(i).cloned().unwrap();
                *t.iter_mut().nth((i + 1) % n).unwrap().1 = v;
            }
            _ => {}
        }
    }
    fn set(&mut self, i: usize, v: Self) {
        if let Some(c) = self.child_mut(i) {
            *c = v;
        }
    }
    fn swap(&mut self, i: usize, j: usize) {
        match self {
            toml::Value::Array(a) => a.swap(i, j),
            toml::Value::Table(_) => {
                let a = self.child(i).cloned().unwrap();
                let b = self.child(j).cloned().unwrap();
                self.set(i, b);
                self.set(j, a);
            }
            _ => {}
        }
    }
    fn add(&mut self, v: Self) {
        match self {
            toml::Value::Array(a) => a.push(v),
            toml::Value::Table(t) => {
                t.insert(format!("fuzz_unknown_{}", t.len()), v);
            }
            _ => {}
        }
    }
    fn emptied(&self) -> Self {
        match self {
            toml::Value::Array(_) => toml::Value::Array(Vec::new()),
            toml::Value::Table(_) => toml::Value::Table(Default::default()),
            toml::Value::String(_) => toml::Value::String(String::new()),
            toml::Value::Integer(_) => toml::Value::Integer(0),
            toml::Value::Float(_) => toml::Value::Float(0.0),
            v => v.clone(),
        }
    }
    fn string(s: String) -> Self {
        toml::Value::String(s)
    }
    fn strings(&self, out: &mut Vec<String>) {
        match self {
            toml::Value::String(s) => out.push(s.clone()),
            toml::Value::Array(a) => a.iter().for_each(|v| v.strings(out)),
            toml::Value::Table(t) => t.iter().for_each(|(k, v)| {
                out.push(k.clone());
                v.strings(out);
            }),
            _ => {}
        }
    }
    fn palette() -> Vec<Self> {
        use toml::Value as T;
        let mut table = toml::Table::new();
        table.insert("".into(), T::Integer(1));
        vec![
            T::Integer(0),
            T::Integer(-1),
            T::Integer(1),
            T::Integer(i64::MAX),
            T::Integer(i64::MIN),
            T::Integer(1 << 40),
            T::Float(f64::NAN),
            T::Float(f64::INFINITY),
            T::Float(f64::NEG_INFINITY),
            T::Float(-0.0),
            T::Float(1e300),
            T::Float(-1e-300),
            T::Float(0.5),
            T::Boolean(true),
            T::String(String::new()),
            T::String("x".into()),
            T::String("tiny".into()),
            T::String("reverie".into()),
            T::String("files".into()),
            T::Array(Vec::new()),
            T::Array(vec![
                T::String("val_seen".into()),
                T::String("val_seen".into()),
            ]),
            T::Table(Default::default()),
            T::Table(table),
            T::Datetime("1979-05-27T07:32:00Z".parse().unwrap()),
        ]
    }
}

/// The shipped TOML files named `<prefix>*.toml`, as (name, tree).
fn toml_seeds(prefix: &str) -> Vec<(String, toml::Value)> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(configs())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy();
            n.starts_with(prefix) && n.ends_with(".toml")
        })
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no configs/{prefix}*.toml");
    files
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            let t: toml::Table = toml::from_str(&text).unwrap();
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                toml::Value::Table(t),
            )
        })
        .collect()
}

/// The TOML text of an edited seed, or None where the edits made a tree TOML
/// cannot write (the case is then counted, not run).
fn edited_toml(
    seeds: &[(String, toml::Value)],
    (i, e, b): &(usize, Vec<Edit>, Vec<ByteEdit>),
) -> Option<String> {
    let mut doc = seeds[*i].1.clone();
    apply(&mut doc, e);
    let text = match &doc {
        toml::Value::Table(t) => toml::to_string(t).ok()?,
        other => format!("x = {other}"),
    };
    Some(mutate_text(&text, b))
}

// ---------------------------------------------------------------- run presets

const RUN_FILE: &str = "fuzz/run.toml";

fn check_run(text: &str) -> &'static str {
    let parsed = toml::from_str::<toml::Table>(text).is_ok();
    match RunConfig::from_toml_str(text, RUN_FILE) {
        Err(e) => assert_names(&e, RUN_FILE, parsed),
        Ok(cfg) => {
            assert!(parsed);
            assert_eq!(cfg.check(), Ok(()));
            // What cosmo stores beside a checkpoint reads back the same.
            let back = RunConfig::from_toml_str(&cfg.to_toml(), "<to_toml>")
                .unwrap_or_else(|e| panic!("to_toml does not read back: {e}"));
            assert_eq!(back, cfg);
            "ok"
        }
    }
}

#[test]
fn fuzz_run_presets_edited() {
    let seeds = toml_seeds("run_");
    fuzz(
        file!(),
        "run presets (edited)",
        1000,
        edited(seeds.len()),
        |c| match edited_toml(&seeds, c) {
            Some(text) => check_run(&text),
            None => "unwritable tree",
        },
    );
}

#[test]
fn fuzz_run_presets_text() {
    let strategy = prop_oneof![any_text(), syntaxish()];
    fuzz(file!(), "run presets (text)", 500, strategy, |t| {
        check_run(t)
    });
}

// ---------------------------------------------------------------- model configs

const MODEL_FILE: &str = "fuzz/model.toml";

fn check_model(text: &str) -> &'static str {
    let parsed = toml::from_str::<toml::Table>(text).is_ok();
    match NavModelConfig::from_toml_str(text, MODEL_FILE) {
        Err(e) => assert_names(&e, MODEL_FILE, parsed),
        Ok(cfg) => {
            assert!(parsed);
            assert_eq!(cfg.check(), Ok(()));
            let again = toml::to_string(&cfg).unwrap();
            let back = NavModelConfig::from_toml_str(&again, "<again>")
                .unwrap_or_else(|e| panic!("written config does not read back: {e}"));
            assert_eq!(back, cfg);
            "ok"
        }
    }
}

#[test]
fn fuzz_model_configs_edited() {
    let seeds = toml_seeds("model_");
    fuzz(
        file!(),
        "model configs (edited)",
        1000,
        edited(seeds.len()),
        |c| match edited_toml(&seeds, c) {
            Some(text) => check_model(&text),
            None => "unwritable tree",
        },
    );
}

#[test]
fn fuzz_model_configs_text() {
    let strategy = prop_oneof![any_text(), syntaxish()];
    fuzz(file!(), "model configs (text)", 500, strategy, |t| {
        check_model(t)
    });
}

// ---------------------------------------------------------------- manifests

/// A tiny checkpoint saved by `checkpoint::save` (its data files stay in
/// the folder, so an edited manifest written beside it still finds them),
/// and the manifest as JSON.
struct Saved {
    dir: Scratch,
    manifest: Value,
}

static SAVED: LazyLock<Saved> = LazyLock::new(|| {
    let dir = Scratch::new("checkpoint");
    let cfg = NavModelConfig::tiny();
    let model = cfg.init(&Device::default());
    let base = dir.0.join("ck");
    let state = serde_json::json!({"phase": "finetune", "step": 3, "best": {"score": 0.5}});
    checkpoint::save(&base, &model, &cfg, None, state).unwrap();
    let text = std::fs::read_to_string(checkpoint::manifest_path(&base)).unwrap();
    Saved {
        manifest: serde_json::from_str(&text).unwrap(),
        dir,
    }
});

/// Reads the manifest in `text` (written as `<dir>/<name>.json`, beside the
/// saved checkpoint's files; one name per test, as tests run in parallel)
/// and, when it validates, loads the model.
fn check_manifest(name: &str, text: &[u8]) -> &'static str {
    let saved = &*SAVED;
    let base = saved.dir.0.join(name);
    let file = checkpoint::manifest_path(&base);
    std::fs::write(&file, text).unwrap();
    let file = file.display().to_string();
    let parsed = serde_json::from_slice::<Value>(text).is_ok();
    match checkpoint::read_manifest(&base) {
        Err(e) => {
            let label = assert_names(&e, &file, false);
            if parsed && !matches!(e, CosmoError::Config { .. }) {
                "err malformed"
            } else {
                label
            }
        }
        Ok(m) => {
            assert_eq!(m.model_config.check(), Ok(()));
            assert!(!m.model.name.is_empty() && !m.model.name.contains('/'));
            let tiny = NavModelConfig::tiny();
            match checkpoint::load_nav(&base, Some(&tiny), &Device::default()) {
                Ok(_) => {
                    assert_eq!(m.model_config, tiny);
                    "ok (loads)"
                }
                Err(e) => {
                    // Errors name the manifest or the data file it names.
                    let msg = e.to_string();
                    assert!(
                        msg.starts_with(&file)
                            || msg.starts_with(&saved.dir.0.display().to_string()),
                        "load error names no checkpoint file: {msg}"
                    );
                    "ok (load refused)"
                }
            }
        }
    }
}

#[test]
fn fuzz_manifests_edited() {
    let seeds = [("ck.json".to_string(), SAVED.manifest.clone())];
    fuzz(
        file!(),
        "manifests (edited)",
        500,
        edited(seeds.len()),
        |(i, e, b)| {
            let mut doc = seeds[*i].1.clone();
            apply(&mut doc, e);
            check_manifest("edited", mutate_text(&json_text(&doc), b).as_bytes())
        },
    );
}

#[test]
fn fuzz_manifests_bytes() {
    let strategy = prop_oneof![
        prop::collection::vec(any::<u8>(), 0..300),
        syntaxish().prop_map(String::into_bytes),
    ];
    fuzz(file!(), "manifests (bytes)", 300, strategy, |b| {
        check_manifest("bytes", b)
    });
}

/// The seeds are valid: every shipped preset reads, the saved checkpoint
/// loads through the fuzzed path, and edits do change documents.
#[test]
fn seeds_are_valid() {
    for (name, seed) in toml_seeds("run_") {
        let text = toml::to_string(&seed).unwrap();
        assert_eq!(check_run(&text), "ok", "{name}");
    }
    for (name, seed) in toml_seeds("model_") {
        let text = toml::to_string(&seed).unwrap();
        assert_eq!(check_model(&text), "ok", "{name}");
    }
    let text = serde_json::to_vec(&SAVED.manifest).unwrap();
    assert_eq!(check_manifest("seed", &text), "ok (loads)");
    let seeds = toml_seeds("run_");
    let mut runner = TestRunner::deterministic();
    let changed = (0..32)
        .filter(|_| {
            let c = edited(seeds.len()).new_tree(&mut runner).unwrap().current();
            edited_toml(&seeds, &c).is_none_or(|t| t != toml::to_string(&seeds[c.0].1).unwrap())
        })
        .count();
    assert!(
        changed > 16,
        "only {changed} of 32 edits changed the document"
    );
}
