//! `cosmo experiment`: a 2-variant x 2-seed grid of the tiny preset runs,
//! its table is the cells' own logs over seeds, a rerun reads finished
//! cells back untouched, and a grid SIGKILLed mid-way resumes (the finished
//! cell not redone, the killed one from its checkpoint) to the results of
//! the uninterrupted grid. Bad experiment files name the file and the key.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::mpsc;
use std::time::{Duration, Instant, SystemTime};

use serde_json::Value;

mod common;

use common::{arg, command, fails, records, run_with, Tmp};

/// Fine-tuning steps of a cell; checkpoints and validations every step.
const STEPS: u64 = 2;
const SEEDS: [u64; 2] = [1, 2];
const VARIANTS: [&str; 2] = ["base", "narrow"];

/// The tiny preset in `dir/tiny.toml` and an experiment over it in
/// `dir/exp.toml` (variant `narrow` halves model.hidden), its folder `dir/exp`.
fn experiment(dir: &Path) -> PathBuf {
    let preset = common::preset(&dir.join("unused"), 0, STEPS, 3).replace(
        "checkpoint_every = 1",
        "checkpoint_every = 1\neval_every = 1",
    );
    assert!(
        preset.contains("eval_every = 1"),
        "the shared preset changed"
    );
    common::write(&dir.join("tiny.toml"), &preset);
    let exp = format!(
        r#"base = "tiny.toml"
seeds = [1, 2]
out_dir = "{}"
[[variant]]
name = "base"
[[variant]]
name = "narrow"
set = {{ "model.hidden" = 8 }}
"#,
        dir.join("exp").display()
    );
    common::write(&dir.join("exp.toml"), &exp);
    dir.join("exp.toml")
}

fn cell(dir: &Path, variant: &str, seed: u64) -> PathBuf {
    dir.join("exp").join(variant).join(format!("seed{seed}"))
}

/// Mean and sample std (n - 1).
fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}

/// The val_unseen metrics of the last validation in a cell's log.
fn final_validation(cell: &Path) -> Value {
    records(&cell.join("log.jsonl"))
        .into_iter()
        .rev()
        .find(|r| r.get("eval").is_some())
        .expect("a validation record")["val_unseen"]
        .clone()
}

/// The JSON's variants with what depends on timing left out.
fn results(v: &Value) -> Vec<Value> {
    v["cells"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let mut c = c.clone();
            let o = c.as_object_mut().unwrap();
            o.retain(|k, _| !k.starts_with("train_episodes_per_s"));
            c
        })
        .collect()
}

/// Every file of a folder tree with its bytes' hash and mtime.
fn tree(dir: &Path) -> Vec<(String, u64, SystemTime)> {
    use std::hash::{Hash, Hasher};
    let mut out = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                todo.push(p);
                continue;
            }
            let mut h = std::collections::hash_map::DefaultHasher::new();
            std::fs::read(&p).unwrap().hash(&mut h);
            let mtime = p.metadata().unwrap().modified().unwrap();
            out.push((arg(&p), h.finish(), mtime));
        }
    }
    out.sort();
    out
}

/// `cosmo experiment --config exp --json extra...`, to its end.
fn grid(exp: &Path, extra: &[&str]) -> common::Out {
    let e = arg(exp);
    let mut args = vec!["experiment", "--config", e.as_str(), "--json"];
    args.extend(extra);
    let o = run_with(&args, &[]);
    assert_eq!(o.code, 0, "cosmo {args:?} failed:\n{}", o.stderr);
    o
}

/// Starts the grid with a failpoint armed and SIGKILLs it once it stalls there.
fn kill_at(exp: &Path, point: &str) {
    let mut child = command()
        .args(["experiment", "--config", &arg(exp), "--jobs", "1"])
        .env("COSMO_FAILPOINTS", point)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start cosmo");
    let (tx, rx) = mpsc::channel();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let name = point.split('@').next().unwrap();
    let deadline = Instant::now() + Duration::from_secs(300);
    let mut said = Vec::new();
    while !said
        .iter()
        .any(|l| *l == format!("failpoint {name} reached"))
    {
        assert!(
            Instant::now() < deadline,
            "no failpoint:\n{}",
            said.join("\n")
        );
        if let Ok(Some(s)) = child.try_wait() {
            panic!("cosmo ended ({s}) first:\n{}", said.join("\n"));
        }
        said.extend(rx.try_iter());
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().expect("SIGKILL");
    child.wait().unwrap();
}

#[test]
fn a_grid_runs_resumes_after_a_kill_and_tabulates_its_cells_logs() {
    let t = Tmp::new("experiment_grid");
    // The uninterrupted grid, two cells at a time.
    let want_dir = t.join("whole");
    let exp = experiment(&want_dir);
    let out = grid(&exp, &["--jobs", "2"]);
    let json = out.json_line();
    let cells = json["cells"].as_array().unwrap();
    assert_eq!(cells.len(), VARIANTS.len());
    for (c, variant) in cells.iter().zip(VARIANTS) {
        assert_eq!(c["variant"], variant);
        assert_eq!(c["seeds"], SEEDS.len());
        assert_eq!(c["split"], "val_unseen");
        assert_eq!(c["step"], STEPS);
        // The table is the cells' own final validations over seeds.
        let finals: Vec<Value> = SEEDS
            .iter()
            .map(|s| final_validation(&cell(&want_dir, variant, *s)))
            .collect();
        for k in ["sr", "spl", "osr", "ne"] {
            let xs: Vec<f64> = finals.iter().map(|f| f[k].as_f64().unwrap()).collect();
            let (m, s) = mean_std(&xs);
            let (gm, gs) = (
                c[format!("{k}_mean")].as_f64(),
                c[format!("{k}_std")].as_f64(),
            );
            assert!(
                (gm.unwrap() - m).abs() < 1e-9,
                "{variant} {k}: {gm:?} vs {m}"
            );
            assert!(
                (gs.unwrap() - s).abs() < 1e-9,
                "{variant} {k} std: {gs:?} vs {s}"
            );
        }
        assert!(c["parameters"].as_u64().unwrap() > 0 && c["macs"].as_u64().unwrap() > 0);
        assert!(c["train_episodes_per_s_mean"].as_f64().unwrap() > 0.0);
        // Breakdowns by instruction length cover every val_unseen episode.
        let buckets = c["by_instruction_length"].as_array().unwrap();
        assert_eq!(buckets.len(), 3, "{c}");
        let episodes: u64 = buckets
            .iter()
            .map(|b| b["episodes"].as_u64().unwrap())
            .sum();
        assert_eq!(Some(episodes), finals[0]["episodes"].as_u64(), "{c}");
    }
    assert_ne!(
        cells[0]["parameters"], cells[1]["parameters"],
        "set model.hidden"
    );
    for f in [
        "results.md",
        "results.json",
        "results.csv",
        "validation.png",
        "experiment.toml",
    ] {
        assert!(want_dir.join("exp").join(f).is_file(), "{f}");
    }
    let md = common::read(&want_dir.join("exp/results.md"));
    assert!(md.contains("| base | 2 |") && md.contains("±"), "{md}");
    assert!(
        md.contains("By instruction length") && md.contains("< 20 words"),
        "{md}"
    );
    assert_eq!(
        results(&common::read_json(&want_dir.join("exp/results.json"))),
        results(&json)
    );
    assert_eq!(
        common::read(&want_dir.join("exp/results.csv"))
            .lines()
            .count(),
        3
    );

    // A rerun reads every finished cell back and changes none of them.
    let before = tree(&want_dir.join("exp/base"));
    let again = grid(&exp, &["--quiet"]);
    assert_eq!(results(&again.json_line()), results(&json));
    assert_eq!(tree(&want_dir.join("exp/base")), before);

    // One cell at a time, SIGKILLed at the first checkpoint of the second
    // cell (the first one's two `last` checkpoints are the 1st and 2nd).
    let dir = t.join("killed");
    let exp = experiment(&dir);
    kill_at(&exp, "checkpoint:last:manifest@3");
    let first = cell(&dir, "base", 1);
    assert!(first.join("cell.json").is_file(), "the first cell finished");
    assert!(!cell(&dir, "base", 2).join("cell.json").exists());
    let before = tree(&first);
    std::thread::sleep(Duration::from_millis(20)); // an mtime would move
    let out = grid(&exp, &["--jobs", "1"]);
    assert_eq!(tree(&first), before, "the finished cell was redone");
    for needle in ["base-seed1: finished earlier", "base-seed2: resuming"] {
        assert!(
            out.stderr.contains(needle),
            "`{needle}` not in\n{}",
            out.stderr
        );
    }
    assert_eq!(results(&out.json_line()), results(&json));
    // The resumed cell's log is the uninterrupted one's, each step once.
    let losses = |c: &Path| -> Vec<(u64, f64)> {
        records(&c.join("log.jsonl"))
            .iter()
            .filter_map(|r| Some((r["step"].as_u64()?, r["loss"].as_f64()?)))
            .collect()
    };
    assert_eq!(
        losses(&cell(&dir, "base", 2)),
        losses(&cell(&want_dir, "base", 2))
    );
}

#[test]
fn bad_experiment_files_name_the_file_and_the_key() {
    let t = Tmp::new("experiment_bad");
    let exp = experiment(&t.0);
    let good = common::read(&exp);
    let case = |name: &str, text: &str, keys: &[&str]| {
        let f = t.join(&format!("{name}.toml"));
        common::write(&f, text);
        let mut needles = vec![arg(&f)];
        needles.extend(keys.iter().map(|k| k.to_string()));
        let needles: Vec<&str> = needles.iter().map(String::as_str).collect();
        fails(&["experiment", "--config", &arg(&f)], &needles);
    };
    case(
        "unknown_key",
        &good.replace("\"model.hidden\" = 8", "\"model.hiden\" = 8"),
        &["model.hiden", "narrow"],
    );
    case(
        "no_base",
        &good.replace("tiny.toml", "missing.toml"),
        &["base", "missing.toml"],
    );
    case(
        "twice",
        &good.replace("name = \"narrow\"", "name = \"base\""),
        &["variant[1].name", "base"],
    );
    case("no_seeds", &good.replace("[1, 2]", "[]"), &["seeds"]);
    case(
        "typo",
        &good.replace("seeds =", "seed ="),
        &["seed", "unknown key"],
    );
    case(
        "not_a_table",
        &good.replace("\"model.hidden\" = 8", "\"model.preset.x\" = 8"),
        &["model.preset.x"],
    );
    // Nothing of a refused experiment was written.
    assert!(!t.join("exp").exists());
    // --force deletes experiment folders only.
    let stray = t.join("exp/keep.txt");
    common::write(&stray, "mine");
    fails(
        &["experiment", "--config", &arg(&exp), "--force"],
        &["experiment.toml", &arg(&t.join("exp"))],
    );
    assert!(stray.exists());
}
