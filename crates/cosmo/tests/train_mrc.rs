//! MRC pretraining: the class logits reach the data apart from the
//! features, the task is refused without them, and the loss learns.

use std::path::Path;

mod common;
use common::Tmp;

use cosmo::train::data::NavData;
use cosmo::train::pretrain::check_tasks;
use cosmo::train::run::{prepare, train, RunOptions};
use cosmo::train::runconfig::RunConfig;
use vln::synth::{self, SynthConfig};

/// Model init draws from burn's process-wide RNG: one training test at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn synth_config(logit_dim: usize) -> SynthConfig {
    SynthConfig {
        seed: 4,
        houses: 3,
        feature_dim: 16,
        logit_dim,
        train_paths: 4,
        val_seen_paths: 1,
        unseen_paths: 1,
        instructions_per_path: 1,
        unseen_fraction: 0.15,
        ..SynthConfig::default()
    }
}

#[test]
fn logits_are_the_columns_after_the_features() {
    let t = Tmp::new("mrc_columns");
    let w = synth::generate(&synth_config(24));
    let data = NavData::from_synth(&w, &t.0, 40).unwrap();
    assert_eq!(data.logit_dim(), 24);
    for (h, house) in w.houses.iter().enumerate().take(2) {
        for vp in [0, house.n() - 1] {
            let all = w.view_features(h, vp);
            let feats = data.view_features(&house.scan, vp).unwrap();
            let logits = data.view_logits(&house.scan, vp).unwrap();
            assert_eq!((feats.len(), logits.len()), (36 * 16, 36 * 24));
            for view in 0..36 {
                let row = &all[view * 40..(view + 1) * 40];
                assert_eq!(&feats[view * 16..(view + 1) * 16], &row[..16]);
                assert_eq!(&logits[view * 24..(view + 1) * 24], &row[16..]);
            }
        }
    }
    let none = NavData::from_synth(&synth::generate(&synth_config(0)), &t.0, 40).unwrap();
    assert_eq!(none.logit_dim(), 0);
    let err = none
        .view_logits(&w.houses[0].scan, 0)
        .unwrap_err()
        .to_string();
    assert!(err.contains("no class logits"), "{err}");
}

fn config(out: &Path, logit_dim: usize, steps: u64) -> RunConfig {
    let text = format!(
        r#"
[run]
out_dir = "{}"
seed = 2
[data]
max_instr_len = 40
[data.synth]
seed = 4
houses = 3
feature_dim = 16
logit_dim = {logit_dim}
train_paths = 4
val_seen_paths = 1
unseen_paths = 1
instructions_per_path = 1
[model]
preset = "tiny"
feat_dim = 16
max_positions = 48
max_steps = 20
[pretrain]
steps = {steps}
batch = 6
mlm = 0.0
sap = 0.0
mrc = 1.0
log_every = 1
optim = {{ lr = 3e-3, warmup = 5, weight_decay = 0.0, grad_clip = 5.0 }}
[finetune]
steps = 1
batch = 2
eval_splits = ["val_unseen"]
optim = {{ lr = 1e-4, warmup = 0, weight_decay = 0.0, grad_clip = 5.0 }}
"#,
        out.display()
    );
    RunConfig::from_toml_str(&text, "mrc.toml").unwrap()
}

#[test]
fn mrc_is_refused_without_logits() {
    let t = Tmp::new("mrc_refused");
    let cfg = config(&t.0, 0, 5);
    let err = check_tasks(&cfg.pretrain, "mrc.toml", 0)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("pretrain.mrc") && err.contains("mrc.toml"),
        "{err}"
    );
    assert!(check_tasks(&cfg.pretrain, "mrc.toml", 1000).is_ok());
}

/// MRC alone on a few viewpoints: the KL to the masked views' class
/// distributions falls and the top class comes out right far above chance
/// (1 / 24 classes).
#[test]
fn mrc_loss_learns_the_view_classes() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let t = Tmp::new("mrc_learns");
    let (cfg, data) = prepare(&config(&t.0, 24, 80)).unwrap();
    train(&cfg, &data, &RunOptions::scratch()).unwrap();
    let log = cosmo::train::log::JsonlLog::read(&t.0.join("log.jsonl"));
    let (loss, acc): (Vec<f64>, Vec<f64>) = log
        .iter()
        .filter(|r| r["phase"] == "pretrain" && r["task"] == "mrc")
        .map(|r| (r["loss"].as_f64().unwrap(), r["mrc_acc"].as_f64().unwrap()))
        .unzip();
    assert_eq!(loss.len(), 80);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (l0, l1) = (mean(&loss[..10]), mean(&loss[70..]));
    let a1 = mean(&acc[70..]);
    eprintln!("mrc loss {l0:.3} -> {l1:.3}, top-1 agreement {a1:.2}");
    assert!(l1 < 0.6 * l0, "loss {l0} -> {l1}");
    assert!(a1 > 0.3, "top-1 agreement {a1}");
}
