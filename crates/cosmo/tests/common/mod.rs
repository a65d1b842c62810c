//! Helpers shared by the test files (each includes this module and uses
//! some of it).
#![allow(dead_code)]

use std::path::PathBuf;

use cosmo::train::data::NavData;
use cosmo::train::evaluate::EvalResult;

/// The device of the tests that hold on every device:
/// `COSMO_TEST_DEVICE` as `--device` spells it (CI's GPU build sets
/// `vulkan:cpu`), else the CPU.
pub fn test_device() -> cosmo::burn::prelude::Device {
    let spec = std::env::var("COSMO_TEST_DEVICE").unwrap_or_else(|_| "cpu".into());
    let spec: cosmo::device::DeviceSpec = spec
        .parse()
        .unwrap_or_else(|e| panic!("COSMO_TEST_DEVICE: {e}"));
    spec.open()
        .unwrap_or_else(|e| panic!("COSMO_TEST_DEVICE: {e}"))
}

/// Every float parameter of a checkpoint's model, in visiting order.
pub fn checkpoint_weights(
    base: &std::path::Path,
    device: &cosmo::burn::prelude::Device,
) -> Vec<f32> {
    use cosmo::burn::module::{Module, ModuleVisitor, Param};
    use cosmo::burn::prelude::*;
    struct All(Vec<f32>);
    impl ModuleVisitor for All {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            self.0.extend(
                p.val()
                    .into_data()
                    .convert::<f32>()
                    .as_slice::<f32>()
                    .unwrap(),
            );
        }
    }
    let m = cosmo::train::checkpoint::load_nav(base, None, device).unwrap();
    let mut v = All(Vec::new());
    m.visit(&mut v);
    v.0
}

/// max |a - b| over equal-length slices (0 if empty), or NaN if any
/// difference is NaN: a fold with `f32::max` skips NaN, so a NaN output
/// would pass every tolerance.
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, |m, d| {
            if m.is_nan() || d.is_nan() {
                f32::NAN
            } else {
                m.max(d)
            }
        })
}

#[test]
fn max_abs_diff_is_the_largest_difference() {
    assert_eq!(max_abs_diff(&[1.0, -2.0, 3.0], &[1.5, 1.0, 3.0]), 3.0);
    assert_eq!(max_abs_diff(&[], &[]), 0.0);
}

#[test]
fn a_nan_anywhere_makes_the_difference_nan() {
    let want = [0.0f32; 3];
    for i in 0..3 {
        let mut got = want;
        got[i] = f32::NAN;
        assert!(max_abs_diff(&got, &want).is_nan(), "NaN at {i}");
    }
    let inf = [f32::INFINITY];
    assert!(
        max_abs_diff(&inf, &inf).is_nan(),
        "two infinities do not agree"
    );
}

#[test]
#[should_panic(expected = "off by NaN")]
fn a_nan_output_fails_a_tolerance() {
    let d = max_abs_diff(&[1.0, f32::NAN, 3.0], &[1.0, 2.0, 3.0]);
    assert!(d < 1e-5, "off by {d}");
}

/// Checks an R2R evaluation's SR, OSR, SPL (x100), NE and TL (metres)
/// against the same means recounted from its predictions by their
/// definitions (Anderson et al. 2018): NE is the shortest-path distance from
/// the last viewpoint to the path's end, success is NE < 3 m, oracle success
/// is some viewpoint within 3 m, SPL is success x reference length /
/// max(length taken, reference length).
pub fn assert_r2r_means_recounted(data: &NavData, ev: &EvalResult) {
    let items = data.split(&ev.split).unwrap();
    assert_eq!(
        ev.predictions.len(),
        items.len(),
        "one prediction per episode"
    );
    let mut sums = [0f64; 5];
    for it in items {
        let pred = ev.predictions.iter().find(|p| p.instr_id == it.instr_id);
        let g = &data.graphs[&it.scan];
        let vps: Vec<usize> = pred
            .expect("a prediction for each episode")
            .viewpoints()
            .iter()
            .map(|vp| g.index_of(vp).unwrap())
            .collect();
        let length = |p: &[usize]| p.windows(2).map(|w| g.distance(w[0], w[1])).sum::<f64>();
        let goal = *it.path.last().unwrap();
        let ne = g.distance(*vps.last().unwrap(), goal);
        let success = f64::from(ne < 3.0);
        let oracle = f64::from(vps.iter().any(|&v| g.distance(v, goal) < 3.0));
        let (tl, reference) = (length(&vps), length(&it.path));
        let spl = success * reference / tl.max(reference);
        for (sum, x) in sums.iter_mut().zip([success, oracle, spl, ne, tl]) {
            *sum += x;
        }
    }
    let n = items.len() as f64;
    let m = &ev.means;
    for (name, got, sum, scale) in [
        ("SR", m.sr, sums[0], 100.0),
        ("OSR", m.osr, sums[1], 100.0),
        ("SPL", m.spl, sums[2], 100.0),
        ("NE", m.ne, sums[3], 1.0),
        ("TL", m.tl, sums[4], 1.0),
    ] {
        let want = scale * sum / n;
        assert!(
            (got - want).abs() < 1e-9,
            "{name}: evaluator {got}, recounted {want}"
        );
    }
}

/// A fresh, empty temp folder, removed when dropped (also when the test
/// panics). `name` must be unique within its test file; the process id keeps
/// test files running at once apart.
pub struct Tmp(pub PathBuf);

impl Tmp {
    pub fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("cosmo_{name}_{}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(&d).unwrap();
        Tmp(d)
    }
}

impl Drop for Tmp {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.0).ok();
    }
}

/// (phase, step, loss) of every training step a run folder's log holds.
pub fn losses(dir: &std::path::Path) -> Vec<(String, u64, f64)> {
    cosmo::train::log::JsonlLog::read(&dir.join("log.jsonl"))
        .iter()
        .filter(|r| r.get("loss").is_some())
        .map(|r| {
            (
                r["phase"].as_str().unwrap().to_string(),
                r["step"].as_u64().unwrap(),
                r["loss"].as_f64().unwrap(),
            )
        })
        .collect()
}

/// A tiny synthetic run writing to `out`: 2 pretraining steps, then 6
/// fine-tuning steps of batch 2 with a checkpoint every 3.
pub fn tiny_run(out: &std::path::Path) -> cosmo::train::runconfig::RunConfig {
    let text = format!(
        r#"
[run]
out_dir = "{}"
seed = 11
[data]
max_instr_len = 40
[data.synth]
seed = 2
houses = 5
feature_dim = 16
logit_dim = 0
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
steps = 2
batch = 2
log_every = 1
mrc = 0.0
optim = {{ lr = 1e-3, warmup = 1, weight_decay = 0.01, grad_clip = 1.0 }}
[finetune]
steps = 6
batch = 2
log_every = 1
checkpoint_every = 3
eval_splits = ["val_unseen"]
optim = {{ lr = 1e-3, warmup = 2, weight_decay = 0.01, grad_clip = 1.0 }}
"#,
        out.display()
    );
    cosmo::train::runconfig::RunConfig::from_toml_str(&text, "tiny_run.toml").unwrap()
}

/// Options of a quiet run that writes checkpoints (`stop_after`: stop there
/// as if killed right after the checkpoint).
pub fn checkpointed(resume: bool, stop_after: Option<u64>) -> cosmo::train::run::RunOptions {
    cosmo::train::run::RunOptions {
        resume,
        quiet: true,
        no_checkpoints: false,
        stop_after,
        ..cosmo::train::run::RunOptions::scratch()
    }
}

/// A tensor's values, read to the host as f32.
pub fn host<const D: usize>(t: cosmo::burn::prelude::Tensor<D>) -> Vec<f32> {
    t.into_data().iter::<f32>().collect()
}

/// A tiny DUET: COSMO's tiny widths with DUET's structure.
pub fn tiny_duet() -> cosmo::config::NavModelConfig {
    use cosmo::config::NavModelConfig;
    let duet = NavModelConfig::duet();
    NavModelConfig {
        node_pre_ln: duet.node_pre_ln,
        node_final_ln: duet.node_final_ln,
        ghost: duet.ghost,
        global_stages: duet.global_stages,
        local_stages: duet.local_stages,
        ..NavModelConfig::tiny()
    }
}

/// Every output of the two-step toy episode: the text encoding and each
/// step's fused, global and local scores, local tokens and object scores.
pub fn episode_outputs(
    model: &cosmo::model::NavModel,
    cfg: &cosmo::config::NavModelConfig,
    dev: &cosmo::burn::prelude::Device,
) -> Vec<Vec<f32>> {
    let (text, steps) = cosmo::probe::toy_episode(cfg, 7, 6, 2, 3);
    let mut st = model.begin_episode(&text, dev).unwrap();
    let mut out = vec![host(st.text.clone())];
    for (pano, map) in &steps {
        let o = model.step(&mut st, pano, map).unwrap();
        out.extend([
            host(o.fused),
            host(o.global),
            host(o.local),
            host(o.local_tokens),
        ]);
        out.extend(o.objects.map(host));
    }
    out
}
