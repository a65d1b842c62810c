//! Helpers of the binary's test files: temp folders, running `cosmo` and
//! checking how it ended, the tiny synthetic world and run preset, logs.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

/// A fresh, empty temp folder, removed when dropped.
pub struct Tmp(pub PathBuf);

impl Tmp {
    pub fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("cosmo_cli_{name}_{}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(&d).unwrap();
        Tmp(d)
    }
    pub fn join(&self, p: &str) -> PathBuf {
        self.0.join(p)
    }
}

impl Drop for Tmp {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.0).ok();
    }
}

pub struct Out {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
}

impl Out {
    pub fn json_line(&self) -> Value {
        let line = self.stdout.lines().last().unwrap_or_default();
        serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {line}"))
    }
}

pub fn arg(p: &Path) -> String {
    p.display().to_string()
}

/// The binary, to run in the workspace root (where `configs/` and `tests/`
/// are), with no failpoint armed (`cosmo::train::failpoint`).
pub fn command() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cosmo"));
    c.current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."))
        .env("RUST_BACKTRACE", "0")
        .env_remove("COSMO_FAILPOINTS");
    c
}

/// Runs the binary to its end; it must not panic.
pub fn run(args: &[&str]) -> Out {
    run_with(args, &[])
}

/// [`run`] with environment variables set.
pub fn run_with(args: &[&str], env: &[(&str, &str)]) -> Out {
    let mut c = command();
    c.args(args);
    for (k, v) in env {
        c.env(k, v);
    }
    let o = c.output().expect("run the cosmo binary");
    let out = Out {
        code: o.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
    };
    assert!(
        !out.stderr.contains("panicked at"),
        "cosmo {args:?} panicked:\n{}",
        out.stderr
    );
    out
}

pub fn ok(args: &[&str]) -> Out {
    let o = run(args);
    assert_eq!(o.code, 0, "cosmo {args:?} failed:\n{}", o.stderr);
    o
}

/// A data error: exit 1 (an error returned from `main`: not clap's usage
/// code 2, not a panic's 101, not a signal), stderr holding every `needle`.
pub fn fails(args: &[&str], needles: &[&str]) -> Out {
    let o = run(args);
    assert!(
        o.code == 1,
        "cosmo {args:?}: expected a data error, got exit {}\n{}",
        o.code,
        o.stderr
    );
    for n in needles {
        assert!(
            o.stderr.contains(n),
            "cosmo {args:?}: `{n}` not in\n{}",
            o.stderr
        );
    }
    o
}

/// A usage error: clap's exit code 2, stderr holding `needle`.
pub fn usage(args: &[&str], needle: &str) {
    let o = run(args);
    assert_eq!(o.code, 2, "cosmo {args:?}: expected exit 2\n{}", o.stderr);
    assert!(o.stderr.contains(needle), "`{needle}` not in\n{}", o.stderr);
}

pub fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

pub fn read_json(p: &Path) -> Value {
    serde_json::from_str(&read(p)).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

pub fn write(p: &Path, text: &str) {
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, text).unwrap();
}

pub fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures")
}

/// A synthetic dataset folder of `houses` small houses.
pub fn synth(out: &Path, houses: usize) -> Out {
    synth_with(out, houses, &[])
}

/// [`synth`] with more flags (`--stats`, `--json`, ...).
pub fn synth_with(out: &Path, houses: usize, extra: &[&str]) -> Out {
    let (out, houses) = (arg(out), houses.to_string());
    let mut args = vec![
        "synth",
        "--out",
        out.as_str(),
        "--houses",
        houses.as_str(),
        "--train-paths",
        "2",
        "--unseen-paths",
        "2",
        "--logit-dim",
        "0",
        "--seed",
        "3",
    ];
    args.extend(extra);
    ok(&args)
}

/// A run preset of a tiny model on a tiny synthetic world, run folder `out`.
pub fn preset(out: &Path, pretrain: u64, finetune: u64, houses: usize) -> String {
    format!(
        r#"[run]
name = "tiny"
out_dir = "{}"
seed = 3
[data]
max_instr_len = 40
[data.synth]
seed = 5
houses = {houses}
feature_dim = 16
logit_dim = 0
train_paths = 2
val_seen_paths = 1
unseen_paths = 2
instructions_per_path = 1
[model]
preset = "tiny"
feat_dim = 16
max_positions = 48
max_steps = 12
[pretrain]
steps = {pretrain}
batch = 2
log_every = 1
mrc = 0.0
optim = {{ lr = 1e-3, warmup = 1, weight_decay = 0.0, grad_clip = 5.0 }}
[finetune]
steps = {finetune}
batch = 2
log_every = 1
checkpoint_every = 1
max_actions = 6
eval_splits = ["val_unseen"]
optim = {{ lr = 1e-3, warmup = 0, weight_decay = 0.0, grad_clip = 5.0 }}
"#,
        out.display()
    )
}

pub fn records(log: &Path) -> Vec<Value> {
    read(log)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

pub fn steps_of(log: &Path, phase: &str) -> Vec<u64> {
    records(log)
        .iter()
        .filter(|r| r["phase"] == phase && r.get("loss").is_some())
        .map(|r| r["step"].as_u64().unwrap())
        .collect()
}

/// Every file directly in `dir` with a hash of its bytes (what a refused
/// command must leave as it was).
pub fn snapshot(dir: &Path) -> Vec<(String, u64)> {
    use std::hash::{Hash, Hasher};
    let mut v: Vec<(String, u64)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .map(|p| {
            let mut h = std::collections::hash_map::DefaultHasher::new();
            std::fs::read(&p).unwrap().hash(&mut h);
            (arg(&p), h.finish())
        })
        .collect();
    v.sort();
    v
}
