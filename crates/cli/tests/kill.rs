//! Kill safety of `cosmo train`, with the real binary and real SIGKILLs:
//! killed during a step and at every moment of a checkpoint write (between
//! the renames of its files, before and after the commit), then resumed, a
//! run ends with the same weights, the same best checkpoint and the same log
//! as one never interrupted; torn log lines and stale temp files are
//! cleared. A NaN loss stops the run and keeps the last good checkpoint
//! (`--nan-policy skip` drops the step instead).
//!
//! The moments come from `COSMO_FAILPOINTS` (cosmo::train::failpoint): the
//! binary announces the point on stderr and stalls there until killed.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::Value;

mod common;

use common::{command, records, run_with, Out, Tmp};

/// Fine-tuning steps of the tiny run; checkpoints every 2, validation every 2.
const STEPS: u64 = 6;

/// The tiny preset of the binary's tests with checkpoints and validation
/// every 2 steps, its run in `dir/run`, written to `dir/tiny.toml`.
fn preset(dir: &Path) -> PathBuf {
    let text = common::preset(&dir.join("run"), 0, STEPS, 3).replace(
        "checkpoint_every = 1",
        "checkpoint_every = 2\neval_every = 2",
    );
    assert!(
        text.contains("eval_every = 2"),
        "the shared preset changed:\n{text}"
    );
    common::write(&dir.join("tiny.toml"), &text);
    dir.join("tiny.toml")
}

/// `cosmo train --config cfg --quiet extra...` to its end, with
/// `failpoints` armed.
fn train(cfg: &Path, extra: &[&str], failpoints: Option<&str>) -> Out {
    let cfg = cfg.display().to_string();
    let mut args = vec!["train", "--config", cfg.as_str(), "--quiet"];
    args.extend(extra);
    let env: Vec<(&str, &str)> = failpoints
        .map(|f| ("COSMO_FAILPOINTS", f))
        .into_iter()
        .collect();
    run_with(&args, &env)
}

fn train_ok(cfg: &Path, extra: &[&str]) {
    let d = train(cfg, extra, None);
    assert_eq!(d.code, 0, "cosmo train {extra:?} failed:\n{}", d.stderr);
}

/// Where a running `cosmo train` is killed.
enum At<'a> {
    /// A failpoint (it stalls there; killed once it says so).
    Point(&'a str),
    /// Once the log holds the loss of this fine-tuning step: mid-step.
    AfterStep(u64),
}

/// Starts `cosmo train` (resumed when `resume`) and SIGKILLs it `at`.
fn kill(cfg: &Path, run: &Path, resume: bool, at: At<'_>) {
    let mut c = command();
    c.args(["train", "--config", &cfg.display().to_string(), "--quiet"]);
    if resume {
        c.arg("--resume");
    }
    if let At::Point(p) = at {
        c.env("COSMO_FAILPOINTS", p);
    }
    let mut child = c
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
    let deadline = Instant::now() + Duration::from_secs(600);
    let mut said = Vec::new();
    loop {
        assert!(
            Instant::now() < deadline,
            "never reached the kill point; stderr:\n{}",
            said.join("\n")
        );
        if let Ok(Some(status)) = child.try_wait() {
            panic!(
                "cosmo ended ({status}) before the kill point; stderr:\n{}",
                said.join("\n")
            );
        }
        while let Ok(line) = rx.try_recv() {
            said.push(line);
        }
        let reached = match at {
            At::Point(p) => {
                let name = p.split('@').next().unwrap_or(p);
                said.iter()
                    .any(|l| *l == format!("failpoint {name} reached"))
            }
            At::AfterStep(s) => last_logged_step(&run.join("log.jsonl")) >= s,
        };
        if reached {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().expect("SIGKILL"); // std sends SIGKILL on Unix
    child.wait().unwrap();
}

/// The last step the log has a loss for, read as a running run writes it
/// (missing, or with a torn line: those are skipped here).
fn last_logged_step(log: &Path) -> u64 {
    std::fs::read_to_string(log)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|r| r.get("loss").is_some())
        .filter_map(|r| r["step"].as_u64())
        .max()
        .unwrap_or(0)
}

/// (step, loss) of every fine-tuning record with a loss (every line of the
/// log must be a whole record).
fn losses(log: &Path) -> Vec<(u64, f64)> {
    records(log)
        .iter()
        .filter(|r| r["phase"] == "finetune")
        .filter_map(|r| Some((r["step"].as_u64()?, r["loss"].as_f64()?)))
        .collect()
}

/// (step, SR, SPL) of every validation record.
fn validations(log: &Path) -> Vec<(u64, f64, f64)> {
    records(log)
        .iter()
        .filter(|r| r.get("eval").is_some())
        .map(|r| {
            let v = &r["val_unseen"];
            (
                r["step"].as_u64().unwrap(),
                v["sr"].as_f64().unwrap(),
                v["spl"].as_f64().unwrap(),
            )
        })
        .collect()
}

fn manifest(run: &Path, base: &str) -> Value {
    let p = run.join(format!("{base}.json"));
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The tensors of checkpoint `base`'s weights (read through its manifest),
/// by name, as f32 values: safetensors is an 8-byte header length, a JSON
/// header of dtype/shape/offsets, then the data (its metadata may differ
/// between runs; the numbers may not).
fn tensors(run: &Path, base: &str) -> Vec<(String, Vec<f32>)> {
    let m = manifest(run, base);
    let bytes = std::fs::read(run.join(m["model"]["name"].as_str().unwrap())).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Map<String, Value> = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let data = &bytes[8 + n..];
    let mut out: Vec<(String, Vec<f32>)> = header
        .iter()
        .filter(|(k, _)| *k != "__metadata__")
        .map(|(k, t)| {
            assert_eq!(t["dtype"], "F32", "{k}");
            let (a, b) = (
                t["data_offsets"][0].as_u64().unwrap() as usize,
                t["data_offsets"][1].as_u64().unwrap() as usize,
            );
            let v = data[a..b]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
                .collect();
            (k.clone(), v)
        })
        .collect();
    out.sort_by(|x, y| x.0.cmp(&y.0));
    out
}

/// The files of the run folder, names only, sorted (`world/` aside), with
/// the content hash in a checkpoint file's name as `#`.
fn listing(run: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(run)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n != "world")
        .map(|n| {
            let parts: Vec<&str> = n.split('.').collect();
            match parts.as_slice() {
                [base, kind @ ("model" | "optim"), hash, ext] if hash.len() == 16 => {
                    format!("{base}.{kind}.#.{ext}")
                }
                _ => n,
            }
        })
        .collect();
    v.sort();
    v
}

/// The run in `got` ended as the uninterrupted `want`: same losses per step
/// (each step once), same validations, same weights of last and best, and
/// one version of each checkpoint's files, no temp file.
fn same_run(want: &Path, got: &Path, what: &str) {
    assert_eq!(
        losses(&got.join("log.jsonl")),
        losses(&want.join("log.jsonl")),
        "{what}: losses"
    );
    assert_eq!(
        validations(&got.join("log.jsonl")),
        validations(&want.join("log.jsonl")),
        "{what}: validations"
    );
    for base in ["last", "best"] {
        assert_eq!(
            manifest(got, base)["state"],
            manifest(want, base)["state"],
            "{what}: {base} state"
        );
        let (a, b) = (tensors(want, base), tensors(got, base));
        assert_eq!(a.len(), b.len(), "{what}: {base} tensors");
        for ((name, x), (_, y)) in a.iter().zip(&b) {
            let worst = x
                .iter()
                .zip(y)
                .map(|(p, q)| (p - q).abs())
                // NaN-propagating: a NaN weight must fail, not vanish.
                .fold(0.0f32, |m, d| {
                    if m.is_nan() || d.is_nan() {
                        f32::NAN
                    } else {
                        m.max(d)
                    }
                });
            assert!(
                worst <= 1e-6,
                "{what}: {base} tensor {name} differs by {worst}"
            );
        }
    }
    assert_eq!(
        listing(got),
        listing(want),
        "{what}: files of the run folder"
    );
}

/// An uninterrupted run of the tiny preset in `dir/run`.
fn reference(dir: &Path) -> PathBuf {
    let cfg = preset(dir);
    train_ok(&cfg, &[]);
    let run = dir.join("run");
    assert_eq!(losses(&run.join("log.jsonl")).len() as u64, STEPS);
    run
}

#[test]
fn killed_anywhere_then_resumed_ends_as_the_uninterrupted_run() {
    let t = Tmp::new("moments");
    let want = reference(&t.0.join("ref"));
    // Checkpoints of `last` are written at steps 2, 4, 6; `best` whenever
    // validation (steps 2, 4, 6) improves, so its first write is at step 2.
    // Each moment with the step of the `last` checkpoint it leaves committed:
    // before the manifest's rename the previous one, after it the new one.
    let moments = [
        ("checkpoint:last:model@2", Some(2)),
        ("checkpoint:last:optim@2", Some(2)),
        ("checkpoint:last:manifest@2", Some(4)),
        ("checkpoint:best:model@1", None),
        ("checkpoint:best:manifest@1", None),
        ("checkpoint:last:optim@3", Some(4)),
    ];
    for (point, committed) in moments {
        let dir = t.0.join(point.replace([':', '@'], "_"));
        let cfg = preset(&dir);
        let run = dir.join("run");
        kill(&cfg, &run, false, At::Point(point));
        if committed.is_none() {
            assert!(!run.join("last.json").exists(), "{point}");
            // Killed before the first `last` (best comes first at step 2):
            // nothing to resume, and the refusal says how to start over.
            let d = train(&cfg, &["--resume"], None);
            assert_eq!(d.code, 1, "{point}: {}", d.stderr);
            assert!(
                d.stderr.contains("nothing to resume") && d.stderr.contains("--force"),
                "{point}: {}",
                d.stderr
            );
            train_ok(&cfg, &["--force"]);
            same_run(&want, &run, point);
            continue;
        }
        // What a kill leaves always loads: the committed manifest names
        // files that exist with the sizes and hashes it records.
        let m = manifest(&run, "last");
        assert_eq!(m["state"]["step"].as_u64(), committed, "{point}");
        assert!(
            run.join(m["model"]["name"].as_str().unwrap()).exists(),
            "{point}"
        );
        assert!(
            run.join(m["optimizer"]["name"].as_str().unwrap()).exists(),
            "{point}"
        );
        train_ok(&cfg, &["--resume"]);
        same_run(&want, &run, point);
    }
}

#[test]
fn killed_mid_step_twice_with_a_torn_log_then_resumed_ends_as_the_uninterrupted_run() {
    let t = Tmp::new("midstep");
    let want = reference(&t.0.join("ref"));
    let dir = t.0.join("killed");
    let cfg = preset(&dir);
    let run = dir.join("run");
    kill(&cfg, &run, false, At::AfterStep(3));
    // A record torn by a crash, and a temp file of a dead writer.
    let log = run.join("log.jsonl");
    let mut text = std::fs::read_to_string(&log).unwrap();
    text.push_str(r#"{"phase": "finetune", "step": 4, "lo"#);
    std::fs::write(&log, text).unwrap();
    std::fs::write(run.join(".last.json.tmp999999"), b"{").unwrap();
    kill(&cfg, &run, true, At::AfterStep(5));
    let d = train(&cfg, &["--resume"], None);
    assert_eq!(d.code, 0, "{}", d.stderr);
    same_run(&want, &run, "killed mid-step twice");
    assert!(!run.join(".last.json.tmp999999").exists());
    // Every line of the log is a whole record.
    let text = std::fs::read_to_string(&log).unwrap();
    for line in text.lines() {
        serde_json::from_str::<Value>(line).unwrap_or_else(|e| panic!("{e}: {line}"));
    }
}

#[test]
fn a_nan_loss_stops_the_run_and_keeps_the_last_good_checkpoint() {
    let t = Tmp::new("nan");
    let want = reference(&t.0.join("ref"));
    let dir = t.0.join("nan");
    let cfg = preset(&dir);
    let run = dir.join("run");
    let d = train(&cfg, &[], Some("loss-nan@3"));
    assert_eq!(d.code, 1, "a NaN loss is a data error:\n{}", d.stderr);
    let last = run.join("last.json").display().to_string();
    for needle in [
        last.as_str(),
        "finetune step 3",
        "NaN",
        "step 2",
        "--nan-policy skip",
    ] {
        assert!(d.stderr.contains(needle), "`{needle}` not in\n{}", d.stderr);
    }
    assert_eq!(manifest(&run, "last")["state"]["step"], 2);
    let steps: Vec<u64> = losses(&run.join("log.jsonl")).iter().map(|r| r.0).collect();
    assert_eq!(steps, [1, 2], "no loss is logged for the NaN step");
    assert!(records(&run.join("log.jsonl"))
        .iter()
        .any(|r| r["step"] == 3 && r.get("stopped").is_some()));
    // The kept checkpoint resumes to the run that never saw a NaN.
    train_ok(&cfg, &["--resume"]);
    same_run(&want, &run, "resumed after a NaN stop");

    // --nan-policy skip: the step's update is dropped, the run goes on.
    let dir = t.0.join("skip");
    let cfg = preset(&dir);
    let run = dir.join("run");
    let d = train(&cfg, &["--nan-policy", "skip"], Some("loss-nan@3"));
    assert_eq!(d.code, 0, "{}", d.stderr);
    let steps: Vec<u64> = losses(&run.join("log.jsonl")).iter().map(|r| r.0).collect();
    assert_eq!(steps, [1, 2, 4, 5, 6]);
    assert!(records(&run.join("log.jsonl"))
        .iter()
        .any(|r| r["step"] == 3 && r.get("skipped").is_some()));
    assert_eq!(manifest(&run, "last")["state"]["step"], STEPS);
    // Steps 1 and 2 are the reference's; the skipped update changes the rest.
    let (a, b) = (
        losses(&want.join("log.jsonl")),
        losses(&run.join("log.jsonl")),
    );
    assert_eq!(a[..2], b[..2]);
    assert_ne!(tensors(&want, "last"), tensors(&run, "last"));
}

/// Replays the loss scaler over a run's log (steps 1..=STEPS of fine-tuning,
/// each a loss record or an overflow record, with the scale it ran at):
/// 2^16 to start, halved after each overflow. Returns the steps that
/// overflowed and the scale and good-step count the run ends with.
fn replay_loss_scale(log: &Path) -> (Vec<u64>, Value) {
    let log = records(log);
    let (mut scale, mut good, mut overflowed) = (65536.0, 0u64, Vec::new());
    for step in 1..=STEPS {
        let rec = log
            .iter()
            .find(|r| r["phase"] == "finetune" && r["step"] == step && r.get("eval").is_none())
            .unwrap_or_else(|| panic!("no record of step {step}"));
        assert_eq!(rec["loss_scale"], Value::from(scale), "step {step}: {rec}");
        if rec["overflow"] == true {
            assert!(
                rec.get("loss").is_none(),
                "step {step}: an overflowed step has no loss"
            );
            (scale, good) = (scale / 2.0, 0);
            overflowed.push(step);
        } else {
            assert!(rec["loss"].is_f64(), "step {step}: {rec}");
            good += 1;
        }
    }
    (
        overflowed,
        serde_json::json!({"scale": scale, "good_steps": good}),
    )
}

#[test]
fn an_f16_overflow_skips_its_step_halves_the_loss_scale_and_a_resume_keeps_it() {
    let t = Tmp::new("f16");
    let f16_preset = |dir: &Path| {
        let cfg = preset(dir);
        let text = common::read(&cfg);
        let f16 = text.replace("[run]\n", "[run]\nprecision = \"f16\"\n");
        assert_ne!(f16, text, "the shared preset changed:\n{text}");
        common::write(&cfg, &f16);
        cfg
    };
    // The 3rd step's gradients overflow f16 (its scaled loss times 1e30);
    // at 2^16 the tiny model's may overflow by themselves too.
    let dir = t.0.join("whole");
    let cfg = f16_preset(&dir);
    let whole = dir.join("run");
    let d = train(&cfg, &[], Some("f16-overflow@3"));
    assert_eq!(
        d.code, 0,
        "an overflow is a scaler's everyday work:\n{}",
        d.stderr
    );
    let (overflowed, end) = replay_loss_scale(&whole.join("log.jsonl"));
    assert!(overflowed.contains(&3), "overflowed at {overflowed:?}");
    assert!(
        overflowed.len() < STEPS as usize - 1,
        "overflowed at {overflowed:?}"
    );
    let state = |run: &Path| manifest(run, "last")["state"].clone();
    assert_eq!(state(&whole)["loss_scale"], end);
    // Before any update, the loss is the f32 run's to f16's accuracy.
    let f32_run = reference(&t.0.join("f32"));
    let (first, first_f16) = (
        losses(&f32_run.join("log.jsonl"))[0],
        losses(&whole.join("log.jsonl"))[0],
    );
    assert_eq!((first.0, first_f16.0), (1, 1));
    let rel = ((first_f16.1 - first.1) / first.1).abs();
    assert!(
        rel > 0.0 && rel < 1e-2,
        "step 1: f16 loss {} vs f32 {}",
        first_f16.1,
        first.1
    );
    // Killed after the checkpoint of step 4 and resumed: the scale and its
    // count go on from the checkpoint (2^16 again would give the same
    // losses, scaling by a power of two being exact, so the log and the
    // state are what show it).
    let dir = t.0.join("killed");
    let cfg = f16_preset(&dir);
    let run = dir.join("run");
    kill(
        &cfg,
        &run,
        false,
        At::Point("checkpoint:last:manifest@2,f16-overflow@3"),
    );
    assert_eq!(state(&run)["step"], 4);
    train_ok(&cfg, &["--resume"]);
    same_run(&whole, &run, "f16, killed after the overflow and resumed");
    assert_eq!(replay_loss_scale(&run.join("log.jsonl")), (overflowed, end));
    assert_eq!(state(&run)["loss_scale"], state(&whole)["loss_scale"]);
}

#[test]
fn f16_gradients_that_overflow_24_steps_in_a_row_stop_the_run_at_the_last_checkpoint() {
    use cosmo::train::mixed::MAX_OVERFLOWS_IN_A_ROW as MAX;
    let t = Tmp::new("f16-stuck");
    let dir = t.0.join("stuck");
    let run = dir.join("run");
    let text = common::preset(&run, 0, MAX + 6, 3)
        .replace("checkpoint_every = 1", "checkpoint_every = 2")
        .replace("[run]\n", "[run]\nprecision = \"f16\"\n");
    assert!(
        text.contains("checkpoint_every = 2") && text.contains("precision = \"f16\""),
        "the shared preset changed:\n{text}"
    );
    let cfg = dir.join("tiny.toml");
    common::write(&cfg, &text);
    // Every step from the 3rd overflows, whatever the scale.
    let d = train(&cfg, &[], Some("f16-overflow@3.."));
    assert_eq!(
        d.code, 1,
        "a scaler that cannot recover stops:\n{}",
        d.stderr
    );
    let log = records(&run.join("log.jsonl"));
    let finetune: Vec<&Value> = log
        .iter()
        .filter(|r| r["phase"] == "finetune" && r.get("eval").is_none())
        .collect();
    let last = finetune.last().expect("no fine-tuning record");
    let stop = last["step"].as_u64().expect("a step number");
    // The last MAX records are overflows, each at half the scale before it;
    // the one before them (if any) is an update, so these were in a row.
    let (steps, stuck) = finetune.split_at(finetune.len() - MAX as usize);
    assert!(stuck.iter().all(|r| r["overflow"] == true), "{stuck:?}");
    let scales: Vec<f64> = stuck
        .iter()
        .map(|r| r["loss_scale"].as_f64().unwrap())
        .collect();
    for w in scales.windows(2) {
        assert_eq!(
            w[1],
            w[0] / 2.0,
            "the scale is halved after each: {scales:?}"
        );
    }
    assert!(steps.last().is_none_or(|r| r["loss"].is_f64()), "{steps:?}");
    assert!(
        (MAX..=MAX + 2).contains(&stop),
        "step 3 on overflows, step 2 may by itself: stopped at {stop}"
    );
    let manifest_file = run.join("last.json").display().to_string();
    let said = format!("finetune step {stop}");
    for needle in [
        said.as_str(),
        &format!("overflowed {MAX} steps in a row"),
        "run.precision = \"bf16\"",
        manifest_file.as_str(),
    ] {
        assert!(d.stderr.contains(needle), "`{needle}` not in\n{}", d.stderr);
    }
    // The kept checkpoint is the last one written before the stop, with
    // the scale the overflows brought it down to.
    let kept = manifest(&run, "last")["state"].clone();
    assert_eq!(kept["step"].as_u64(), Some((stop - 1) / 2 * 2), "{kept}");
    assert!(
        kept["loss_scale"]["scale"].as_f64().unwrap() < 1.0,
        "{kept}"
    );
}
