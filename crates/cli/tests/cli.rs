//! The `cosmo` binary end to end: every subcommand's success path, checked
//! against the files and JSON it writes, and bad inputs (malformed, truncated
//! or empty JSON, missing files, unknown ids, wrong flags): usage errors exit
//! with clap's 2, data errors with another non-zero code, stderr names the
//! file (and key) at fault and never holds a panic. Run folders and outputs
//! are never overwritten by surprise: each rule has its test here.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

// ---------------------------------------------------------------- helpers

/// A fresh, empty temp folder, removed when dropped.
struct Tmp(PathBuf);

impl Tmp {
    fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("cosmo_cli_{name}_{}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(&d).unwrap();
        Tmp(d)
    }
    fn join(&self, p: &str) -> PathBuf {
        self.0.join(p)
    }
}

impl Drop for Tmp {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.0).ok();
    }
}

struct Out {
    code: i32,
    stdout: String,
    stderr: String,
}

impl Out {
    fn json_line(&self) -> Value {
        let line = self.stdout.lines().last().unwrap_or_default();
        serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {line}"))
    }
}

fn arg(p: &Path) -> String {
    p.display().to_string()
}

/// Runs the binary (in the workspace root, where `configs/` and `tests/` are).
fn run(args: &[&str]) -> Out {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let o = Command::new(env!("CARGO_BIN_EXE_cosmo"))
        .args(args)
        .current_dir(root)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("run the cosmo binary");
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

fn ok(args: &[&str]) -> Out {
    let o = run(args);
    assert_eq!(o.code, 0, "cosmo {args:?} failed:\n{}", o.stderr);
    o
}

/// A data error: exit 1 (an error returned from `main`: not clap's usage
/// code 2, not a panic's 101, not a signal), stderr holding every `needle`.
fn fails(args: &[&str], needles: &[&str]) -> Out {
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
fn usage(args: &[&str], needle: &str) {
    let o = run(args);
    assert_eq!(o.code, 2, "cosmo {args:?}: expected exit 2\n{}", o.stderr);
    assert!(o.stderr.contains(needle), "`{needle}` not in\n{}", o.stderr);
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn read_json(p: &Path) -> Value {
    serde_json::from_str(&read(p)).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn write(p: &Path, text: &str) {
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, text).unwrap();
}

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures")
}

/// A synthetic dataset folder of `houses` small houses.
fn synth(out: &Path, houses: usize) -> Out {
    ok(&[
        "synth",
        "--out",
        &arg(out),
        "--houses",
        &houses.to_string(),
        "--train-paths",
        "2",
        "--unseen-paths",
        "2",
        "--logit-dim",
        "0",
        "--seed",
        "3",
    ])
}

/// A run preset of a tiny model on a tiny synthetic world, run folder `out`.
fn preset(out: &Path, pretrain: u64, finetune: u64, houses: usize) -> String {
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

fn records(log: &Path) -> Vec<Value> {
    read(log)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn steps_of(log: &Path, phase: &str) -> Vec<u64> {
    records(log)
        .iter()
        .filter(|r| r["phase"] == phase && r.get("loss").is_some())
        .map(|r| r["step"].as_u64().unwrap())
        .collect()
}

/// Every file directly in `dir` with a hash of its bytes (what a refused
/// command must leave as it was).
fn snapshot(dir: &Path) -> Vec<(String, u64)> {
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

// ------------------------------------------------------------ the commands

/// Every subcommand `cosmo --help` lists has a test in this file (this list)
/// and a working `--help`, nested ones too. In a debug build clap checks
/// each command's definition as it builds it for parsing, so this also runs
/// `Command::debug_assert` on every subcommand (`Cli` itself is private to
/// the binary; `cargo test -p cosmo-cli --bin cosmo` asserts it whole).
#[test]
fn cli_is_well_formed() {
    let tested = [
        "info", "score", "env", "viz", "report", "synth", "baseline", "data", "demo", "train",
        "pretrain", "eval", "bench",
    ];
    let help = ok(&["--help"]).stdout;
    let listed: Vec<&str> = help
        .split("Commands:")
        .nth(1)
        .expect("a Commands section")
        .lines()
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .filter_map(|l| l.split_whitespace().next())
        .filter(|c| *c != "help")
        .collect();
    assert_eq!(listed, tested, "{help}");
    for c in tested {
        let h = ok(&[c, "--help"]).stdout;
        assert!(h.contains("Usage: cosmo"), "{c}: {h}");
    }
    ok(&["env", "candidates", "--help"]);
    ok(&["data", "check", "--help"]);
    usage(&["no-such-command"], "unrecognized subcommand");
    usage(&[], "Usage");
}

#[test]
fn info_prints_the_model_and_refuses_unknown_models_and_bad_configs() {
    let j = ok(&["info", "--model", "tiny", "--json"]).json_line();
    assert!(j["parameters"].as_u64().unwrap() > 0, "{j}");
    assert!(j["macs"].as_u64().unwrap() > 0, "{j}");
    let table = ok(&["info", "--model", "tiny"]).stdout;
    assert!(table.contains(&j["parameters"].to_string()), "{table}");
    fails(&["info", "--model", "bogus"], &["unknown --model `bogus`"]);
    let t = Tmp::new("info");
    let missing = t.join("missing.toml");
    fails(&["info", "--config", &arg(&missing)], &["missing.toml"]);
    let bad = t.join("bad.toml");
    write(&bad, "preset = \"tiny\"\nno_such_key = 3\n");
    fails(
        &["info", "--config", &arg(&bad)],
        &["bad.toml", "no_such_key"],
    );
    write(&bad, "preset = \"tiny\"\nhidden = [");
    fails(&["info", "--config", &arg(&bad)], &["bad.toml"]);
    usage(&["info", "--json", "yes"], "unexpected argument");
}

#[test]
fn score_gives_the_metrics_and_never_overwrites_its_inputs() {
    let f = fixtures();
    let conn = arg(&f.join("connectivity"));
    let ann = arg(&f.join("r2r/R2R_val_unseen_subset.json"));
    let t = Tmp::new("score");
    let preds = t.join("preds.json");
    std::fs::copy(f.join("r2r/shortest_agent_subset.json"), &preds).unwrap();
    let p = arg(&preds);
    let (items, export) = (t.join("items.jsonl"), t.join("official.json"));
    let base = [
        "score",
        "--task",
        "r2r",
        "--connectivity",
        &conn,
        "--annotations",
        &ann,
    ];
    let with = |extra: &[&str]| -> Vec<String> {
        base.iter().chain(extra).map(|s| s.to_string()).collect()
    };
    fn strs(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    let j = ok(&strs(&with(&[
        "--preds",
        &p,
        "--json",
        "--per-item",
        &arg(&items),
        "--export",
        &arg(&export),
    ])))
    .json_line();
    assert_eq!(
        (j["sr"].as_f64(), j["spl"].as_f64()),
        (Some(100.0), Some(100.0)),
        "{j}"
    );
    assert_eq!(read(&items).lines().count(), 204);
    assert_eq!(read_json(&export).as_array().unwrap().len(), 204);

    // Outputs naming an input are refused, the input untouched (also
    // spelled another way).
    let before = std::fs::read(&preds).unwrap();
    let other = arg(&t.0.join(".").join("preds.json"));
    for flag in ["--export", "--per-item"] {
        fails(
            &strs(&with(&["--preds", &p, flag, &other])),
            &["preds.json", flag, "--preds"],
        );
    }
    fails(
        &strs(&with(&["--preds", &p, "--export", &ann])),
        &["--annotations"],
    );
    assert_eq!(std::fs::read(&preds).unwrap(), before);

    // Bad prediction files name themselves.
    let bad = t.join("bad.json");
    let text = String::from_utf8(before).unwrap();
    for body in [&text[..text.len() / 2], "", "{\"not\": \"a list\"}"] {
        write(&bad, body);
        fails(&strs(&with(&["--preds", &arg(&bad)])), &["bad.json"]);
    }
    write(
        &bad,
        r#"[{"instr_id": "no_such_0", "trajectory": [["x", 0, 0]]}]"#,
    );
    fails(
        &strs(&with(&["--preds", &arg(&bad)])),
        &["bad.json", "no_such_0"],
    );
    let missing = arg(&t.join("missing.json"));
    fails(&strs(&with(&["--preds", &missing])), &["missing.json"]);
    let bad_ann = t.join("bad_ann.json");
    write(&bad_ann, "[{\"path_id\": 1");
    fails(
        &[
            "score",
            "--task",
            "r2r",
            "--connectivity",
            &conn,
            "--annotations",
            &arg(&bad_ann),
            "--preds",
            &p,
        ],
        &["bad_ann.json"],
    );
    fails(
        &[
            "score",
            "--task",
            "reverie",
            "--connectivity",
            &conn,
            "--annotations",
            &ann,
            "--preds",
            &p,
        ],
        &["--bboxes"],
    );
    usage(
        &["score", "--task", "vln", "--connectivity", &conn],
        "invalid value",
    );
    usage(&["score", "--task", "r2r"], "required");
}

#[test]
fn env_candidates_lists_neighbours_and_names_bad_scans() {
    let f = fixtures();
    let conn = arg(&f.join("connectivity"));
    let out = ok(&[
        "env",
        "candidates",
        "--connectivity",
        &conn,
        "--scan",
        "8194nk5LbLH",
        "--json",
    ]);
    let j: Value = serde_json::from_str(out.stdout.trim()).unwrap();
    let vps = j.as_object().unwrap();
    assert!(!vps.is_empty());
    let first = vps
        .values()
        .find_map(|c| c.as_array()?.first().cloned())
        .unwrap();
    for k in [
        "viewpoint",
        "view_index",
        "heading",
        "elevation",
        "distance",
    ] {
        assert!(first.get(k).is_some(), "{k}: {first}");
    }
    let lines = ok(&[
        "env",
        "candidates",
        "--connectivity",
        &conn,
        "--scan",
        "8194nk5LbLH",
    ])
    .stdout;
    let n: usize = vps.values().map(|c| c.as_array().unwrap().len()).sum();
    assert_eq!(lines.lines().count(), n);
    fails(
        &[
            "env",
            "candidates",
            "--connectivity",
            &conn,
            "--scan",
            "noSuchScan",
        ],
        &["noSuchScan"],
    );
    let t = Tmp::new("env");
    write(&t.join("conn/broken_connectivity.json"), "[{\"image_id\": ");
    fails(
        &[
            "env",
            "candidates",
            "--connectivity",
            &arg(&t.join("conn")),
            "--scan",
            "broken",
        ],
        &["broken_connectivity.json"],
    );
    usage(&["env", "candidates", "--scan", "x"], "--connectivity");
    usage(&["env", "neighbours"], "unrecognized subcommand");
}

#[test]
fn viz_and_report_draw_episodes_and_name_bad_ids() {
    let f = fixtures();
    let conn = arg(&f.join("connectivity"));
    let ann = arg(&f.join("r2r/R2R_val_unseen_subset.json"));
    let preds = arg(&f.join("r2r/shortest_agent_subset.json"));
    let t = Tmp::new("viz");
    let svg = t.join("map.svg");
    let first = read_json(&f.join("r2r/shortest_agent_subset.json"))[0]["instr_id"]
        .as_str()
        .unwrap()
        .to_string();
    let out = ok(&[
        "viz",
        "--connectivity",
        &conn,
        "--annotations",
        &ann,
        "--preds",
        &preds,
        "--instr-id",
        &first,
        "--out",
        &arg(&svg),
    ]);
    assert!(out.stdout.contains("success"), "{}", out.stdout);
    assert!(read(&svg).contains("<svg"));
    fails(
        &[
            "viz",
            "--connectivity",
            &conn,
            "--annotations",
            &ann,
            "--preds",
            &preds,
            "--instr-id",
            "no_such_0",
            "--out",
            &arg(&svg),
        ],
        &["shortest_agent_subset.json", "no_such_0"],
    );
    let bad = t.join("bad.json");
    write(
        &bad,
        &format!(r#"[{{"instr_id": "{first}", "trajectory": [["nope", 0, 0]]}}]"#),
    );
    fails(
        &[
            "viz",
            "--connectivity",
            &conn,
            "--annotations",
            &ann,
            "--preds",
            &arg(&bad),
            "--instr-id",
            &first,
            "--out",
            &arg(&svg),
        ],
        &["bad.json", "nope"],
    );
    let copy = t.join("preds.json");
    std::fs::copy(f.join("r2r/shortest_agent_subset.json"), &copy).unwrap();
    let before = read(&copy);
    fails(
        &[
            "viz",
            "--connectivity",
            &conn,
            "--annotations",
            &ann,
            "--preds",
            &arg(&copy),
            "--instr-id",
            &first,
            "--out",
            &arg(&copy),
        ],
        &["--out", "--preds"],
    );
    assert_eq!(read(&copy), before);
    let dir = t.join("report");
    ok(&[
        "report",
        "--preds",
        &preds,
        "--connectivity",
        &conn,
        "--annotations",
        &ann,
        "--gallery",
        "1",
        "--out",
        &arg(&dir),
    ]);
    let html = read(&dir.join("index.html"));
    assert!(
        html.contains("shortest_agent_subset"),
        "report names its column"
    );
    let missing = arg(&t.join("missing.json"));
    fails(
        &[
            "report",
            "--preds",
            &missing,
            "--connectivity",
            &conn,
            "--annotations",
            &ann,
            "--out",
            &arg(&dir),
        ],
        &["missing.json"],
    );
    usage(
        &[
            "report",
            "--connectivity",
            &conn,
            "--annotations",
            &ann,
            "--out",
            "x",
        ],
        "--preds",
    );
}

#[test]
fn synth_writes_a_dataset_and_refuses_a_used_folder() {
    let t = Tmp::new("synth");
    let w = t.join("world");
    let out = synth(&w, 3);
    assert!(out.stdout.contains("3 scans"), "{}", out.stdout);
    for f in [
        "synth.json",
        "connectivity/scans.txt",
        "R2R/R2R_train.json",
        "features/views.hdf5",
    ] {
        assert!(w.join(f).is_file(), "{f}");
    }
    let conf = read_json(&w.join("synth.json"));
    assert_eq!(
        (conf["houses"].as_u64(), conf["seed"].as_u64()),
        (Some(3), Some(3))
    );

    // A used folder is refused and left as it was; --force writes into it.
    let scans = read(&w.join("connectivity/scans.txt"));
    let again = [
        "synth",
        "--out",
        &arg(&w),
        "--houses",
        "2",
        "--logit-dim",
        "0",
    ];
    fails(&again, &[&arg(&w), "folder is not empty", "--force"]);
    assert_eq!(read(&w.join("connectivity/scans.txt")), scans);
    let mut forced = again.to_vec();
    forced.extend(["--force", "--stats"]);
    let o = ok(&forced);
    assert_eq!(read_json(&w.join("synth.json"))["houses"].as_u64(), Some(2));
    // --stats says when it counts an earlier world's leftovers.
    assert!(o.stderr.contains("2 of them written now"), "{}", o.stderr);

    let file = t.join("file");
    write(&file, "x");
    fails(
        &["synth", "--out", &arg(&file), "--houses", "2"],
        &["exists and is not a folder"],
    );
    fails(
        &[
            "synth",
            "--out",
            &arg(&t.join("w768")),
            "--houses",
            "2",
            "--feature-dim",
            "16",
        ],
        &["feature_dim"],
    );
    usage(&["synth", "--out", "x", "--houses", "two"], "invalid value");
    usage(&["synth", "--houses", "2"], "--out");
}

#[test]
fn baseline_and_data_check_work_on_a_synthetic_folder() {
    let t = Tmp::new("baseline");
    let w = t.join("world");
    synth(&w, 3);
    let preds = t.join("preds.json");
    let out = ok(&[
        "baseline",
        "--policy",
        "shortest-to-random",
        "--data",
        &arg(&w),
        "--out",
        &arg(&preds),
    ]);
    let means = out.json_line();
    assert!(means["sr"].is_f64() && means["spl"].is_f64(), "{means}");
    let n = read_json(&w.join("R2R/R2R_val_unseen.json"))
        .as_array()
        .unwrap()
        .len();
    let written = read_json(&preds);
    assert!(n > 0);
    // One prediction per instruction.
    assert!(written.as_array().unwrap().len() >= n, "{written}");
    let o = ok(&["baseline", "--policy", "oracle", "--data", &arg(&w)]).json_line();
    assert_eq!(o["sr"].as_f64(), Some(100.0), "{o}");
    // The scorer agrees with the baseline's own means.
    let s = ok(&[
        "score",
        "--task",
        "r2r",
        "--connectivity",
        &arg(&w.join("connectivity")),
        "--annotations",
        &arg(&w.join("R2R/R2R_val_unseen.json")),
        "--preds",
        &arg(&preds),
        "--json",
    ])
    .json_line();
    assert_eq!(s["sr"], means["sr"]);

    // --out never overwrites the annotations it reads.
    let ann = w.join("R2R/R2R_val_unseen.json");
    let text = read(&ann);
    fails(
        &[
            "baseline",
            "--policy",
            "forward",
            "--data",
            &arg(&w),
            "--out",
            &arg(&ann),
        ],
        &["R2R_val_unseen.json", "--out", "annotations"],
    );
    assert_eq!(read(&ann), text);

    let check = ok(&["data", "check", "--task", "r2r", "--data", &arg(&w)]).stdout;
    assert!(check.contains("dataset check"), "{check}");
    ok(&["data", "check", "--task", "reverie", "--data", &arg(&w)]);

    // A truncated annotation file: the check fails naming it, and so does a baseline.
    write(&ann, &text[..text.len() / 2]);
    let c = fails(
        &["data", "check", "--task", "r2r", "--data", &arg(&w)],
        &["problem"],
    );
    assert!(c.stdout.contains("R2R_val_unseen.json"), "{}", c.stdout);
    fails(
        &["baseline", "--policy", "forward", "--data", &arg(&w)],
        &["R2R_val_unseen.json"],
    );
    write(&ann, "");
    fails(
        &["baseline", "--policy", "forward", "--data", &arg(&w)],
        &["R2R_val_unseen.json"],
    );
    fails(
        &[
            "baseline",
            "--policy",
            "forward",
            "--data",
            &arg(&t.join("nowhere")),
        ],
        &["nowhere"],
    );
    usage(
        &["baseline", "--policy", "teleport", "--data", "x"],
        "invalid value",
    );
    usage(&["data", "check", "--task", "r2r"], "--data");
}

// ------------------------------------------- training, run folders, eval

#[test]
fn train_refuses_a_used_run_folder_unless_resume_or_force() {
    let t = Tmp::new("train");
    let out = t.join("run");
    let cfg = t.join("tiny.toml");
    write(&cfg, &preset(&out, 0, 2, 5));
    let c = arg(&cfg);
    let first = ok(&["train", "--config", &c, "--quiet"]);
    assert!(
        first.stdout.contains("finetune: 2 steps"),
        "{}",
        first.stdout
    );
    let log = out.join("log.jsonl");
    assert_eq!(steps_of(&log, "finetune"), [1, 2]);
    assert!(records(&log)
        .iter()
        .any(|r| r["eval"] == true && r["val_unseen"]["sr"].is_f64()));
    for f in [
        "config.toml",
        "last.json",
        "last.model.safetensors",
        "best.json",
        "world/synth.json",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    assert_eq!(
        read_json(&out.join("last.json"))["state"]["step"].as_u64(),
        Some(2)
    );

    // Again without a flag: refused, saying which flag does what; nothing touched.
    let before = snapshot(&out);
    fails(
        &["train", "--config", &c],
        &[&arg(&out), "holds a run", "--resume", "--force"],
    );
    assert_eq!(snapshot(&out), before);

    // Resuming a finished run: nothing left to do, the log as it was.
    let r = ok(&["train", "--config", &c, "--resume", "--quiet"]);
    assert!(r.stdout.contains("finetune: 0 steps"), "{}", r.stdout);
    assert_eq!(steps_of(&log, "finetune"), [1, 2]);

    // Resuming with another config: refused naming the key; nothing touched.
    let changed = t.join("changed.toml");
    write(&changed, &preset(&out, 0, 3, 5));
    let before = snapshot(&out);
    fails(
        &["train", "--config", &arg(&changed), "--resume"],
        &["config.toml", "finetune.steps", "--force"],
    );
    assert_eq!(snapshot(&out), before);

    // A corrupt checkpoint: refused before the log or config is touched (a
    // resumed run drops the log's records past its checkpoint, here step 3).
    let mut text = read(&log);
    text.push_str("{\"phase\": \"finetune\", \"step\": 3, \"loss\": 1.0}\n");
    write(&log, &text);
    let manifest = out.join("last.json");
    let m = read(&manifest);
    write(&manifest, &m[..m.len() / 2]);
    let before = snapshot(&out);
    fails(&["train", "--config", &c, "--resume"], &["last.json"]);
    assert_eq!(snapshot(&out), before);
    let weights = out.join("last.model.safetensors");
    write(&manifest, &m);
    let w = std::fs::read(&weights).unwrap();
    std::fs::write(&weights, &w[..w.len() - 8]).unwrap();
    let before = snapshot(&out);
    fails(
        &["train", "--config", &c, "--resume"],
        &["last.model.safetensors", "truncated"],
    );
    assert_eq!(snapshot(&out), before);
    assert_eq!(steps_of(&log, "finetune"), [1, 2, 3]);

    // --force starts over: a new run with the changed config and world.
    write(&changed, &preset(&out, 0, 3, 6));
    ok(&["train", "--config", &arg(&changed), "--force", "--quiet"]);
    assert_eq!(steps_of(&log, "finetune"), [1, 2, 3]);
    assert_eq!(
        read_json(&out.join("world/synth.json"))["houses"].as_u64(),
        Some(6)
    );
    assert_eq!(
        read_json(&out.join("last.json"))["state"]["step"].as_u64(),
        Some(3)
    );
    usage(
        &["train", "--config", &c, "--resume", "--force"],
        "cannot be used with",
    );
}

#[test]
fn resume_needs_a_checkpoint_and_writes_nothing_without_one() {
    let t = Tmp::new("resume_nothing");
    let out = t.join("run");
    let cfg = t.join("tiny.toml");
    write(&cfg, &preset(&out, 0, 1, 5));
    let c = arg(&cfg);
    fails(
        &["train", "--config", &c, "--resume"],
        &[&arg(&out), "nothing to resume", "last.json"],
    );
    assert!(!out.exists(), "a refused resume creates nothing");

    // A run killed before its first checkpoint: config and log, no checkpoint.
    write(&out.join("config.toml"), "# stale\n");
    write(
        &out.join("log.jsonl"),
        "{\"phase\": \"finetune\", \"step\": 1, \"loss\": 1.0}\n",
    );
    let before = snapshot(&out);
    fails(
        &["train", "--config", &c],
        &["holds a run", "config.toml", "log.jsonl"],
    );
    fails(
        &["train", "--config", &c, "--resume"],
        &[
            "nothing to resume",
            "stopped before its first checkpoint",
            "--force",
        ],
    );
    fails(
        &["pretrain", "--config", &c],
        &["pretrain.steps", "tiny.toml"],
    );
    assert_eq!(snapshot(&out), before);
    ok(&["train", "--config", &c, "--force", "--quiet"]);
    assert_eq!(steps_of(&out.join("log.jsonl"), "finetune"), [1]);
    assert!(!read(&out.join("config.toml")).contains("stale"));

    // Bad presets name the file (and key); wrong flags are usage errors.
    let bad = t.join("bad.toml");
    write(&bad, "[run]\nname = \"x\"\nbogus = 1\n");
    fails(&["train", "--config", &arg(&bad)], &["bad.toml", "bogus"]);
    write(&bad, "[run\n");
    fails(&["train", "--config", &arg(&bad)], &["bad.toml"]);
    fails(
        &["train", "--config", &arg(&t.join("none.toml"))],
        &["none.toml"],
    );
    usage(&["train"], "--config");
    usage(
        &["train", "--config", &c, "--resmue"],
        "unexpected argument",
    );
}

#[test]
fn pretrain_then_train_resume_continues_and_pretrain_never_clobbers_a_run() {
    let t = Tmp::new("pretrain");
    let out = t.join("run");
    let cfg = t.join("tiny.toml");
    write(&cfg, &preset(&out, 2, 1, 5));
    let c = arg(&cfg);
    let p = ok(&["pretrain", "--config", &c, "--quiet"]);
    assert!(p.stdout.contains("pretrain: 2 steps"), "{}", p.stdout);
    let log = out.join("log.jsonl");
    assert_eq!(steps_of(&log, "pretrain"), [1, 2]);
    assert!(steps_of(&log, "finetune").is_empty());
    assert_eq!(
        read_json(&out.join("pretrain_last.json"))["state"]["phase"],
        "pretrain"
    );

    let before = snapshot(&out);
    fails(
        &["pretrain", "--config", &c],
        &["holds a run", "--resume", "--force"],
    );
    fails(&["train", "--config", &c], &["holds a run"]);
    assert_eq!(snapshot(&out), before);

    // train --resume fine-tunes from the pretraining checkpoint.
    let r = ok(&["train", "--config", &c, "--resume", "--quiet"]);
    assert!(r.stdout.contains("finetune: 1 steps"), "{}", r.stdout);
    assert_eq!(steps_of(&log, "pretrain"), [1, 2]);
    assert_eq!(steps_of(&log, "finetune"), [1]);

    // pretrain in the finished run: refused, the shared log kept.
    let before = snapshot(&out);
    fails(&["pretrain", "--config", &c], &["holds a run"]);
    let again = ok(&["pretrain", "--config", &c, "--resume", "--quiet"]);
    assert!(
        again.stdout.contains("pretrain: 0 steps"),
        "{}",
        again.stdout
    );
    assert_eq!(snapshot(&out), before);

    // pretrain --resume without a pretraining checkpoint.
    std::fs::remove_file(out.join("pretrain_last.json")).unwrap();
    fails(
        &["pretrain", "--config", &c, "--resume"],
        &["nothing to resume", "pretrain_last.json"],
    );
    ok(&["pretrain", "--config", &c, "--force", "--quiet"]);
    assert_eq!(steps_of(&log, "pretrain"), [1, 2]);
    assert!(
        !out.join("last.json").exists(),
        "--force starts the whole run over"
    );
}

#[test]
fn eval_scores_a_checkpoint_on_the_run_world_only() {
    let t = Tmp::new("eval");
    let out = t.join("run");
    let cfg = t.join("tiny.toml");
    write(&cfg, &preset(&out, 0, 1, 5));
    let c = arg(&cfg);
    ok(&["train", "--config", &c, "--quiet"]);
    let best = arg(&out.join("best"));
    let sub = t.join("submit.json");
    let e = ok(&[
        "eval",
        "--config",
        &c,
        "--checkpoint",
        &best,
        "--submit",
        &arg(&sub),
    ]);
    assert!(e.stdout.contains("val_unseen"), "{}", e.stdout);
    let n = read_json(&out.join("world/R2R/R2R_val_unseen.json"))
        .as_array()
        .unwrap()
        .len();
    let preds = read_json(&sub);
    assert_eq!(preds.as_array().unwrap().len(), n);
    assert!(preds[0]["instr_id"].is_string() && preds[0]["trajectory"].is_array());
    ok(&[
        "eval",
        "--config",
        &c,
        "--checkpoint",
        &format!("{best}.json"),
        "--split",
        "val_seen",
    ]);

    // A preset whose world differs is refused; the run's world is kept.
    let world = snapshot(&out.join("world"));
    let other = t.join("other.toml");
    write(&other, &preset(&out, 0, 1, 7));
    fails(
        &["eval", "--config", &arg(&other), "--checkpoint", &best],
        &["synth.json", "houses", "config: 7"],
    );
    assert_eq!(snapshot(&out.join("world")), world);

    // --submit never overwrites an input.
    let before = read(&cfg);
    fails(
        &[
            "eval",
            "--config",
            &c,
            "--checkpoint",
            &best,
            "--submit",
            &c,
        ],
        &["--submit", "--config"],
    );
    fails(
        &[
            "eval",
            "--config",
            &c,
            "--checkpoint",
            &best,
            "--submit",
            &format!("{best}.json"),
        ],
        &["--checkpoint"],
    );
    assert_eq!(read(&cfg), before);

    fails(
        &[
            "eval",
            "--config",
            &c,
            "--checkpoint",
            &arg(&out.join("nope")),
        ],
        &["nope.json"],
    );
    let manifest = out.join("best.json");
    write(&manifest, "{\"format\": \"cosmo-checkpoint\"");
    fails(
        &["eval", "--config", &c, "--checkpoint", &best],
        &["best.json"],
    );
    write(&manifest, "");
    fails(
        &["eval", "--config", &c, "--checkpoint", &best],
        &["best.json"],
    );
    fails(
        &[
            "eval",
            "--config",
            &c,
            "--checkpoint",
            &arg(&out.join("last")),
            "--split",
            "val_nowhere",
        ],
        &["val_nowhere"],
    );
    usage(&["eval", "--config", &c], "--checkpoint");
}

#[test]
fn bench_times_a_tiny_preset() {
    let t = Tmp::new("bench");
    let cfg = t.join("tiny.toml");
    write(&cfg, &preset(&t.join("run"), 1, 1, 5));
    let j = ok(&[
        "bench",
        "train",
        "--config",
        &arg(&cfg),
        "--steps",
        "1",
        "--json",
    ])
    .json_line();
    assert_eq!(j["config"], "tiny");
    assert!(j["finetune_samples_per_s"].as_f64().unwrap() > 0.0, "{j}");
    assert!(j["pretrain_samples_per_s"].as_f64().unwrap() > 0.0, "{j}");
    assert!(!t.join("run").exists(), "bench writes no run folder");
    usage(&["bench", "--only", "bogus"], "invalid value 'bogus'");
    fails(
        &["bench", "train", "--config", &arg(&t.join("none.toml"))],
        &["none.toml"],
    );
    usage(&["bench", "fly"], "invalid value");
}

/// The quick demo's folder is its own (`runs/demo-quick`), and earlier
/// runs of its agents are refused as they are, before any work.
#[test]
fn demo_refuses_earlier_runs_without_force() {
    let t = Tmp::new("demo_refuse");
    let out = t.join("demo");
    write(&out.join("demo_duet/config.toml"), "# an earlier run\n");
    write(&out.join("demo_duet/best.json"), "{}");
    let before = snapshot(&out.join("demo_duet"));
    let o = arg(&out);
    fails(
        &["demo", "--quick", "--quiet", "--out", &o],
        &[
            "demo_duet",
            "holds a run",
            "config.toml, best.json",
            "--force",
        ],
    );
    assert_eq!(snapshot(&out.join("demo_duet")), before);
    assert!(
        !out.join("demo_cosmo").exists(),
        "a refused demo writes nothing"
    );
    let help = ok(&["demo", "--help"]).stdout;
    assert!(help.contains("runs/demo-quick"), "{help}");
    usage(&["demo", "--quick", "--out"], "a value is required");
    usage(&["demo", "--quick", "--steps", "3"], "unexpected argument");
}

/// The quick demo end to end: both agents' runs and predictions, the JSON
/// line; stale runs replaced with --force and refused after.
#[test]
#[ignore = "about 4 minutes in a debug build (cargo test -p cosmo-cli --test cli -- --ignored)"]
fn demo_quick_trains_both_agents_and_replaces_old_runs_with_force() {
    let t = Tmp::new("demo");
    let out = t.join("demo");
    write(&out.join("demo_cosmo/config.toml"), "# an earlier run\n");
    write(&out.join("demo_cosmo/best.json"), "{}");
    let o = arg(&out);
    let run = ok(&["demo", "--quick", "--quiet", "--out", &o, "--force"]);
    let j = run.json_line();
    for k in ["cosmo", "duet"] {
        assert!(j[k]["sr"].is_f64(), "{k}: {j}");
    }
    assert!(j["baselines"]["random"]["sr"].is_f64(), "{j}");
    assert!(run.stdout.contains("| COSMO |"), "{}", run.stdout);
    for agent in ["demo_cosmo", "demo_duet"] {
        let preds = read_json(&out.join(agent).join("val_unseen_predictions.json"));
        assert!(!preds.as_array().unwrap().is_empty(), "{agent}");
        assert!(out.join(agent).join("last.json").is_file(), "{agent}");
        assert!(out.join(agent).join("loss.png").is_file(), "{agent}");
    }
    assert_ne!(
        read(&out.join("demo_cosmo/config.toml")),
        "# an earlier run\n"
    );
    fails(
        &["demo", "--quick", "--quiet", "--out", &o],
        &["holds a run"],
    );
}
