//! Data-parallel training (`run.devices`, `cosmo::train::parallel`):
//! - a batch split over devices gives the whole batch's loss and gradients
//!   where the loss is a mean over rows (the oracle: one device, one batch);
//! - a run over two devices is deterministic (its shares run in threads)
//!   and resumes exactly; `run.devices = ["cpu"]` is the single-device run.
//!
//! Shares on a GPU device beside the CPU are in `gpu.rs`.

use std::path::Path;

use cosmo::burn::module::{Module, ModuleVisitor, Param};
use cosmo::burn::nn::{Linear, LinearConfig};
use cosmo::burn::prelude::*;
use cosmo::device::DeviceSpec;
use cosmo::train::mixed::StepPrecision;
use cosmo::train::parallel::{step_on, Shard};
use cosmo::train::rng::Rng;
use cosmo::train::run::{prepare, train, RunOptions};
use cosmo::train::runconfig::RunConfig;
use cosmo::train::trainer::StepInfo;

mod common;
use common::{checkpoint_weights, checkpointed as opts, losses, max_abs_diff, tiny_run, Tmp};

/// burn's random draws (model init) are process-wide: one test at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

const ROWS: usize = 5;

/// Row r of the batch: 3 inputs.
fn row(r: usize) -> [f32; 3] {
    [
        r as f32 * 0.5 - 1.0,
        (r * r) as f32 * 0.1,
        1.0 / (r as f32 + 1.0),
    ]
}

/// The mean over this share's rows of |W x + b|^2.
fn row_mean_loss(
    m: &Linear,
    _step: u64,
    shard: &Shard<'_>,
    _rng: &mut Rng,
) -> Result<(Tensor<1>, StepInfo), cosmo::error::CosmoError> {
    let rows = shard.take((0..ROWS).collect());
    let n = rows.len();
    let x: Vec<f32> = rows.iter().flat_map(|&r| row(r)).collect();
    let x = Tensor::<2>::from_data(TensorData::new(x, [n, 3]), shard.device);
    let y = m.forward(x);
    let loss = y.square().sum_dim(1).mean().reshape([1]);
    Ok((
        loss,
        StepInfo {
            samples: n,
            fields: Default::default(),
        },
    ))
}

/// Every gradient of `m`'s parameters, in visiting order.
fn grads_of(m: &Linear, g: &cosmo::burn::optim::GradientsParams) -> Vec<f32> {
    struct V<'a>(&'a cosmo::burn::optim::GradientsParams, Vec<f32>);
    impl ModuleVisitor for V<'_> {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            let t = self
                .0
                .get::<D>(p.id)
                .expect("every parameter has a gradient");
            self.1.extend(t.into_data().iter::<f32>());
        }
    }
    let mut v = V(g, Vec::new());
    m.visit(&mut v);
    v.1
}

#[test]
fn a_split_batch_gives_the_whole_batchs_loss_and_gradients() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let cpu = cosmo::device::cpu().autodiff();
    let model = LinearConfig::new(3, 2).init(&cpu);
    let whole = step_on(
        &model,
        0,
        1,
        std::slice::from_ref(&cpu),
        false,
        StepPrecision::F32,
        &row_mean_loss,
    )
    .unwrap();
    assert_eq!(whole.info.samples, ROWS);
    let whole_grads = grads_of(&model, &whole.grads);
    // 5 rows over 2 devices (2 + 3) and over 3 (1 + 2 + 2): the shares'
    // means weighted by their rows are the whole batch's mean.
    for devices in [vec![cpu.clone(); 2], vec![cpu.clone(); 3]] {
        let split = step_on(
            &model,
            0,
            1,
            &devices,
            false,
            StepPrecision::F32,
            &row_mean_loss,
        )
        .unwrap();
        assert_eq!(split.info.samples, ROWS);
        assert!(
            (split.loss - whole.loss).abs() <= 1e-5 * whole.loss.abs().max(1.0),
            "{} devices: loss {} vs {}",
            devices.len(),
            split.loss,
            whole.loss
        );
        let worst = max_abs_diff(&grads_of(&model, &split.grads), &whole_grads);
        assert!(
            worst <= 1e-5,
            "{} devices: gradients differ by {worst}",
            devices.len()
        );
    }
}

/// The shared tiny run with another seed, fine-tuning batches of 3 (an
/// uneven split over two devices) and `run.devices` set.
fn config(out: &Path, devices: &[DeviceSpec]) -> RunConfig {
    let mut cfg = tiny_run(out);
    cfg.run.seed = 5;
    cfg.finetune.batch = 3;
    if let Some(first) = devices.first() {
        cfg.run.device = *first;
    }
    cfg.run.devices = devices.to_vec();
    cfg.check().unwrap();
    cfg
}

const TWO: [DeviceSpec; 2] = [DeviceSpec::Cpu, DeviceSpec::Cpu];

fn assert_same_losses(a: &[(String, u64, f64)], b: &[(String, u64, f64)], tol: f64, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: {a:?} vs {b:?}");
    for (x, y) in a.iter().zip(b) {
        assert_eq!((&x.0, x.1), (&y.0, y.1), "{what}");
        assert!(
            (x.2 - y.2).abs() <= tol,
            "{what}: {} step {}: {} vs {}",
            x.0,
            x.1,
            x.2,
            y.2
        );
    }
}

fn run(dir: &Path, devices: &[DeviceSpec], o: RunOptions) -> cosmo::train::run::RunOutcome {
    let (cfg, data) = prepare(&config(dir, devices)).unwrap();
    train(&cfg, &data, &o).unwrap()
}

#[test]
fn a_two_device_run_is_deterministic_resumes_exactly_and_one_device_is_the_plain_run() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dirs = ["a", "b", "one", "plain"].map(|n| Tmp::new(&format!("parallel_{n}")));
    let [a, b, one, plain] = [0, 1, 2, 3].map(|i| dirs[i].0.as_path());
    run(a, &TWO, opts(false, None));
    let la = losses(a);
    assert_eq!(
        la.len(),
        2 + 6,
        "2 pretraining and 6 fine-tuning steps: {la:?}"
    );
    assert!(la.iter().all(|l| l.2.is_finite()), "{la:?}");

    // Killed after step 4 (a checkpoint) and resumed: the same losses and
    // weights as the uninterrupted run, whatever order the threads ran in.
    run(b, &TWO, opts(false, Some(4)));
    let resumed = run(b, &TWO, opts(true, None));
    assert_eq!(resumed.finetune.resumed_from, Some(4));
    assert_same_losses(&la, &losses(b), 1e-6, "resumed two-device run");
    let cpu = cosmo::device::cpu();
    let worst = max_abs_diff(
        &checkpoint_weights(&a.join("last"), &cpu),
        &checkpoint_weights(&b.join("last"), &cpu),
    );
    assert!(worst <= 1e-6, "final weights differ by up to {worst}");

    // One device listed is the run without the key, step for step.
    run(one, &[DeviceSpec::Cpu], opts(false, None));
    run(plain, &[], opts(false, None));
    let lp = losses(plain);
    assert_same_losses(&losses(one), &lp, 0.0, "run.devices = [\"cpu\"]");
    // Two shares normalise over their own rows: another step than one
    // device's (if this ever held, the split would not be taking effect).
    assert!(
        la.iter().zip(&lp).any(|(x, y)| (x.2 - y.2).abs() > 1e-6),
        "two devices gave the one-device losses: {la:?}"
    );
}

/// With dropout the shares draw masks from burn's one generator: they take
/// turns, so two runs of the same split draw the same masks and give the
/// same losses; and the masks are drawn (the losses differ from dropout 0).
#[test]
fn two_shares_with_dropout_are_deterministic() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut got = Vec::new();
    for (name, dropout) in [("drop_a", 0.3), ("drop_b", 0.3), ("drop_none", 0.0)] {
        let dir = Tmp::new(&format!("parallel_{name}"));
        let mut cfg = config(&dir.0, &TWO);
        cfg.model.dropout = dropout;
        cfg.pretrain.steps = 0;
        let (cfg, data) = prepare(&cfg).unwrap();
        train(&cfg, &data, &opts(false, None)).unwrap();
        got.push(losses(&dir.0));
    }
    assert_eq!(got[0].len(), 6, "{:?}", got[0]);
    assert_same_losses(&got[0], &got[1], 0.0, "the same split with dropout, twice");
    assert!(
        got[0].iter().zip(&got[2]).any(|(x, y)| x.2 != y.2),
        "dropout 0.3 gave the dropout-0 losses: {:?}",
        got[0]
    );
}
