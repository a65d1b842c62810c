//! The instruction reaches the policy: when a one-word instruction names the
//! first move's direction, SAP learns to follow it, and far better than the
//! same training with the words shuffled between episodes (which leaves only
//! the visual and geometric prior). A text path that is cut, detached or
//! masked away fails this test.

mod common;
use common::Tmp;

use cosmo::train::log::JsonlLog;
use cosmo::train::run::{prepare, train, RunOptions};
use cosmo::train::runconfig::RunConfig;
use vln::geometry::wrap_2pi;

/// Model init draws from burn's process-wide RNG: one training at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

const STEPS: u64 = 150;

fn config(out: &std::path::Path) -> RunConfig {
    let text = format!(
        r#"
[run]
out_dir = "{}"
seed = 2
[data]
max_instr_len = 40
[data.synth]
seed = 9
houses = 24
feature_dim = 32
logit_dim = 0
train_paths = 30
val_seen_paths = 1
unseen_paths = 1
instructions_per_path = 1
[model]
preset = "cosmo"
hidden = 64
heads = 4
ffn = 128
text_layers = 1
node_layers = 1
ssm_state = 8
dropout = 0.0
feat_dim = 32
max_positions = 48
max_steps = 20
[pretrain]
steps = {STEPS}
batch = 8
mlm = 0.0
sap = 1.0
mrc = 0.0
log_every = 1
optim = {{ lr = 2e-3, warmup = 5, weight_decay = 0.0, grad_clip = 5.0 }}
[finetune]
steps = 1
batch = 2
eval_splits = ["val_unseen"]
optim = {{ lr = 1e-4, warmup = 0, weight_decay = 0.0, grad_clip = 5.0 }}
"#,
        out.display()
    );
    RunConfig::from_toml_str(&text, "language.toml").unwrap()
}

/// Mean SAP accuracy over the last 20 steps when every training episode is
/// cut to its first move and its instruction is `[CLS] w [SEP]`, `w` naming
/// the move's heading (one of 12 30-degree bins relative to the start
/// heading); `shuffled` gives each episode another episode's word.
fn sap_accuracy(name: &str, shuffled: bool) -> f64 {
    let t = Tmp::new(name);
    let (cfg, mut data) = prepare(&config(&t.0)).unwrap();
    let (cls, sep, first) = (
        data.specials.cls,
        data.specials.sep,
        data.specials.first_word,
    );
    let graphs = data.graphs.clone();
    let items = data.splits.get_mut("train").unwrap();
    let bins: Vec<u32> = items
        .iter()
        .map(|it| {
            let (h, _) = graphs[&it.scan].direction(it.path[0], it.path[1]);
            let rel = wrap_2pi(h - it.heading);
            ((rel / (std::f64::consts::TAU / 12.0)).round() as u32) % 12
        })
        .collect();
    let n = items.len();
    assert!(n >= 200, "{n} training episodes");
    for (k, it) in items.iter_mut().enumerate() {
        it.path.truncate(2);
        it.goals = vec![it.path[1]];
        let word = if shuffled {
            bins[(k + n / 2) % n]
        } else {
            bins[k]
        };
        it.tokens = vec![cls, first + 3 + word, sep];
    }
    train(&cfg, &data, &RunOptions::scratch()).unwrap();
    let acc: Vec<f64> = JsonlLog::read(&t.0.join("log.jsonl"))
        .iter()
        .filter(|r| r["phase"] == "pretrain")
        .filter_map(|r| r["sap_acc"].as_f64())
        .collect();
    assert_eq!(acc.len() as u64, STEPS);
    acc[acc.len() - 20..].iter().sum::<f64>() / 20.0
}

#[test]
fn sap_follows_a_one_word_instruction() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let told = sap_accuracy("language_told", false);
    let shuffled = sap_accuracy("language_shuffled", true);
    eprintln!("SAP accuracy (move + stop): told {told:.3}, shuffled {shuffled:.3}");
    assert!(told >= 0.9, "told {told:.3}");
    assert!(
        told >= shuffled + 0.1,
        "told {told:.3} shuffled {shuffled:.3}"
    );
}
