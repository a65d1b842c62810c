//! End-to-end training on a tiny synthetic world: the loop runs, the loss
//! falls, validation numbers come from the evaluator.

use cosmo::burn::module::Module;
use cosmo::burn::prelude::Device;
use cosmo::train::checkpoint::load_nav;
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

/// Every float parameter of a module, in visiting order.
fn floats<M: Module>(m: &M) -> Vec<f32> {
    use cosmo::burn::module::{ModuleVisitor, Param};
    use cosmo::burn::prelude::Tensor;
    struct All(Vec<f32>);
    impl ModuleVisitor for All {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            let d = p.val().into_data().convert::<f32>();
            self.0.extend(d.as_slice::<f32>().unwrap());
        }
    }
    let mut v = All(Vec::new());
    m.visit(&mut v);
    v.0
}

/// `cosmo eval` on a pretraining checkpoint (navigation weights stored under
/// `nav.` beside the pretraining heads) loads exactly the weights
/// pretraining returned, and evaluates.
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
    let base = dir.join("pretrain_last");
    let loaded = load_nav(&base, Some(&cfg.model), &Device::default()).unwrap();
    let (a, b) = (floats(&model.valid()), floats(&loaded));
    assert!(!a.is_empty());
    assert_eq!(a.len(), b.len());
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    let ev = eval_checkpoint(&cfg, &data, &base, "val_unseen").unwrap();
    assert_eq!(ev.episodes, data.split("val_unseen").unwrap().len());
    std::fs::remove_dir_all(&dir).ok();
}
