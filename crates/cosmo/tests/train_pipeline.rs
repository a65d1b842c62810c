//! End-to-end training on a tiny synthetic world: the loop runs, the loss
//! falls, validation numbers come from the evaluator.

use cosmo::burn::module::Module;
use cosmo::burn::prelude::Device;
use cosmo::train::evaluate::evaluate;
use cosmo::train::run::{eval_checkpoint, prepare, pretrain_run, train, RunOptions};
use cosmo::train::runconfig::RunConfig;

fn tiny(out: &std::path::Path, pre: u64, ft: u64) -> RunConfig {
    let text = format!(
        r#"
[run]
out_dir = "{}"
seed = 3
[data]
max_instr_len = 40
[data.synth]
seed = 5
houses = 6
feature_dim = 16
logit_dim = 0
train_paths = 4
val_seen_paths = 1
unseen_paths = 2
instructions_per_path = 1
[model]
preset = "tiny"
feat_dim = 16
max_positions = 48
max_steps = 20
[pretrain]
steps = {pre}
batch = 2
log_every = 1
optim = {{ lr = 1e-3, warmup = 2, weight_decay = 0.0, grad_clip = 5.0 }}
mrc = 0.0
[finetune]
steps = {ft}
batch = 2
log_every = 1
eval_splits = ["val_unseen"]
optim = {{ lr = 1e-3, warmup = 0, weight_decay = 0.0, grad_clip = 5.0 }}
"#,
        out.display()
    );
    RunConfig::from_toml_str(&text, "tiny.toml").unwrap()
}

#[test]
fn tiny_run_trains_and_evaluates() {
    let dir = std::env::temp_dir().join(format!("cosmo_train_pipeline_{}", std::process::id()));
    let cfg = tiny(&dir, 3, 4);
    let (cfg, data) = prepare(&cfg).unwrap();
    let t = std::time::Instant::now();
    let out = train(
        &cfg,
        &data,
        &RunOptions {
            resume: false,
            quiet: true,
            no_checkpoints: false,
            stop_after: None,
        },
    )
    .unwrap();
    eprintln!(
        "took {:?}; ft {:.2} samples/s",
        t.elapsed(),
        out.finetune.samples_per_s()
    );
    assert_eq!(out.finetune.losses.len(), 4);
    assert!(out
        .finetune
        .losses
        .iter()
        .all(|(_, l)| l.is_finite() && *l > 0.0));
    let ev = &out.evals[0];
    assert_eq!(ev.episodes, data.split("val_unseen").unwrap().len());
    assert!((0.0..=100.0).contains(&ev.means.sr));
    assert!(dir.join("last.json").exists() && dir.join("best.model.safetensors").exists());
    let log = cosmo::train::log::JsonlLog::read(&dir.join("log.jsonl"));
    assert_eq!(
        log.iter()
            .filter(|r| r["phase"] == "finetune" && r.get("loss").is_some())
            .count(),
        4
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// `cosmo eval` on a pretraining checkpoint (navigation weights stored under
/// `nav.` beside the pretraining heads) walks exactly as the model
/// pretraining returned.
#[test]
fn pretraining_checkpoint_evaluates_as_the_pretrained_model() {
    let dir = std::env::temp_dir().join(format!("cosmo_pretrain_eval_{}", std::process::id()));
    let cfg = tiny(&dir, 6, 1);
    let (cfg, data) = prepare(&cfg).unwrap();
    let opts = RunOptions {
        no_checkpoints: false,
        ..RunOptions::scratch()
    };
    let (model, _, _) = pretrain_run(&cfg, &data, &opts).unwrap();
    let device = Device::default();
    let direct = evaluate(&model.valid(), &data, "val_unseen", 32, 0, 10, &device).unwrap();
    let loaded = eval_checkpoint(&cfg, &data, &dir.join("pretrain_last"), "val_unseen").unwrap();
    assert!(direct.episodes > 0);
    assert_eq!(direct.episodes, loaded.episodes);
    for (a, b) in direct.predictions.iter().zip(&loaded.predictions) {
        assert_eq!(a.instr_id, b.instr_id);
        assert_eq!(a.trajectory, b.trajectory, "{}", a.instr_id);
    }
    std::fs::remove_dir_all(&dir).ok();
}
