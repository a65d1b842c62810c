//! Exact resume: a run stopped right after a mid-way checkpoint and resumed
//! gives the same per-step losses and the same final weights as a run that
//! was never interrupted; damaged or foreign checkpoints are refused.

use std::path::Path;

use cosmo::train::checkpoint;
use cosmo::train::log::JsonlLog;
use cosmo::train::run::{prepare, train};

mod common;
use common::{checkpoint_weights, checkpointed as opts, max_abs_diff, tiny_run as config, Tmp};

/// Model init draws from burn's process-wide RNG: tests in this file run
/// one at a time so that one test's draws never interleave with another's.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn finetune_losses(dir: &Path) -> Vec<(u64, f64)> {
    JsonlLog::read(&dir.join("log.jsonl"))
        .iter()
        .filter(|r| r["phase"] == "finetune" && r.get("loss").is_some())
        .map(|r| (r["step"].as_u64().unwrap(), r["loss"].as_f64().unwrap()))
        .collect()
}

#[test]
fn killed_and_resumed_run_matches_uninterrupted_run() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (ta, tb) = (Tmp::new("resume_a"), Tmp::new("resume_b"));
    let (a, b) = (&ta.0, &tb.0);
    let (cfg_a, data_a) = prepare(&config(a)).unwrap();
    let full = train(&cfg_a, &data_a, &opts(false, None)).unwrap();
    assert_eq!(full.finetune.losses.len(), 6);

    let (cfg_b, data_b) = prepare(&config(b)).unwrap();
    let first = train(&cfg_b, &data_b, &opts(false, Some(4))).unwrap();
    assert_eq!(first.finetune.losses.len(), 4);
    // Progress past the last periodic checkpoint (step 3) is logged but lost
    // on a kill; stop_after keeps step 4 in a checkpoint, so resume at 4.
    let resumed = train(&cfg_b, &data_b, &opts(true, None)).unwrap();
    assert_eq!(resumed.finetune.resumed_from, Some(4));
    assert_eq!(resumed.finetune.losses.len(), 2);

    let (la, lb) = (finetune_losses(a), finetune_losses(b));
    assert_eq!(la.len(), 6);
    assert_eq!(
        lb.iter().map(|x| x.0).collect::<Vec<_>>(),
        vec![1, 2, 3, 4, 5, 6],
        "log keeps each step once"
    );
    for ((sa, x), (sb, y)) in la.iter().zip(&lb) {
        assert_eq!(sa, sb);
        assert!(
            (x - y).abs() <= 1e-6,
            "step {sa}: uninterrupted {x} vs resumed {y}"
        );
    }
    // The safetensors bytes may differ in metadata; the weights may not.
    let device = cosmo::device::cpu();
    let (wa, wb) = (
        checkpoint_weights(&a.join("last"), &device),
        checkpoint_weights(&b.join("last"), &device),
    );
    let worst = max_abs_diff(&wa, &wb);
    assert!(worst <= 1e-6, "final weights differ by up to {worst}");
}

#[test]
fn damaged_and_foreign_checkpoints_are_refused() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = Tmp::new("resume_bad");
    let d = &dir.0;
    let (cfg, data) = prepare(&config(d)).unwrap();
    let mut short = cfg.clone();
    short.finetune.steps = 1;
    short.pretrain.steps = 0;
    train(&short, &data, &opts(false, None)).unwrap();
    let base = d.join("last");
    let device = cosmo::device::cpu();
    assert!(checkpoint::load_nav(&base, Some(&cfg.model), &device).is_ok());

    // A different model config is refused, naming the differing key.
    let mut other = cfg.model.clone();
    other.hidden = 32;
    let e = checkpoint::load_nav(&base, Some(&other), &device)
        .err()
        .expect("foreign config refused")
        .to_string();
    assert!(e.contains("model_config") && e.contains("hidden"), "{e}");

    // A truncated weights file is refused with the expected and found sizes.
    let manifest = checkpoint::manifest_path(&base);
    let weights = checkpoint::weights_path(&base).unwrap();
    let bytes = std::fs::read(&weights).unwrap();
    std::fs::write(&weights, &bytes[..bytes.len() / 2]).unwrap();
    let e = checkpoint::load_nav(&base, None, &device)
        .err()
        .expect("truncated refused")
        .to_string();
    assert!(
        e.contains("truncated") && e.contains(&bytes.len().to_string()),
        "{e}"
    );
    std::fs::write(&weights, &bytes).unwrap();

    // Same size, flipped byte: the hash catches it.
    let mut flipped = bytes.clone();
    let k = flipped.len() - 3;
    flipped[k] ^= 0xff;
    std::fs::write(&weights, &flipped).unwrap();
    let e = checkpoint::load_nav(&base, None, &device)
        .err()
        .expect("corrupt refused")
        .to_string();
    assert!(e.contains("corrupt"), "{e}");

    // A JSON file that is not a cosmo manifest.
    std::fs::write(&manifest, r#"{"format": "something-else"}"#).unwrap();
    let e = checkpoint::load_nav(&base, None, &device)
        .err()
        .expect("foreign refused")
        .to_string();
    assert!(e.contains("not a cosmo checkpoint"), "{e}");
    // A truncated manifest.
    std::fs::write(&manifest, r#"{"format": "cosmo-check"#).unwrap();
    let e = checkpoint::load_nav(&base, None, &device)
        .err()
        .expect("truncated manifest refused")
        .to_string();
    assert!(e.contains("truncated"), "{e}");
}
