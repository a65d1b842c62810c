//! The GPU path (`--features gpu`) or LibTorch's (`--features torch`)
//! against the CPU one: every fused op, the selective scan (values and all
//! gradients), the whole model's outputs and gradients, a short training
//! run, data-parallel shares on both devices and checkpoints moved between
//! devices. On the CPU the fused kernels run; on the GPU the scan's CubeCL
//! kernels and burn's composed ops do, on LibTorch composed ops only (the
//! scan step by step), so the CPU kernels are the other path's oracle and
//! the other way round.
//!
//! The device is `COSMO_TEST_DEVICE` (default `vulkan:cpu`, Mesa's lavapipe,
//! what CI runs; `torch` in a build with `torch` only); shapes are small
//! because lavapipe is slow.
//!
//! ```text
//! COSMO_TEST_DEVICE=vulkan:cpu cargo test -p cosmo --features gpu --test gpu
//! COSMO_TEST_DEVICE=torch cargo test -p cosmo --features torch --test gpu
//! ```
#![cfg(any(feature = "gpu", feature = "torch"))]

use std::path::Path;

use burn::module::{Module, ModuleVisitor, Param};
use burn::nn::{LayerNormConfig, LinearConfig};
use burn::prelude::*;
use cosmo::bench::{self, filler};
use cosmo::config::NavModelConfig;
use cosmo::device::{cpu, DeviceSpec};
use cosmo::model::NavModel;
use cosmo::train::evaluate::EvalResult;
use cosmo::train::run::{eval_checkpoint, prepare, train};
use cosmo::train::runconfig::RunConfig;
use cosmo::{fused, scan};

mod common;
use common::{
    checkpoint_weights, checkpointed, episode_outputs, host, losses, max_abs_diff, tiny_duet, Tmp,
};

const TOL: f32 = 1e-4;

/// Model and layer init draw from burn's process-wide RNG (on the CPU for
/// every device): the tests that init hold this, so that no test's draws
/// land between the training test's seed and its draws.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn alone() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn gpu_spec() -> DeviceSpec {
    let fallback = if cfg!(feature = "gpu") {
        "vulkan:cpu"
    } else {
        "torch"
    };
    let s = std::env::var("COSMO_TEST_DEVICE").unwrap_or_else(|_| fallback.into());
    s.parse()
        .unwrap_or_else(|e| panic!("COSMO_TEST_DEVICE: {e}"))
}

fn gpu() -> Device {
    gpu_spec()
        .open()
        .unwrap_or_else(|e| panic!("{e} (set COSMO_TEST_DEVICE)"))
}

fn close(what: &str, got: &[f32], want: &[f32], tol: f32) {
    let scale = want.iter().fold(1f32, |m, x| m.max(x.abs()));
    let d = max_abs_diff(got, want);
    assert!(d <= tol * scale, "{what}: off by {d} (scale {scale})");
}

#[test]
fn the_device_is_not_the_cpu_backend() {
    assert!(gpu_spec() != DeviceSpec::Cpu);
    assert!(!cosmo::device::is_cpu(&gpu()));
    assert!(cosmo::device::is_cpu(&cpu()));
    assert!(cosmo::device::is_cpu(&cpu().autodiff()));
}

/// `f` of one input on both devices (given the device, autodiff or not):
/// outputs, and the gradient of a weighted sum of the outputs, must agree.
fn op_on_both<const D: usize>(
    what: &str,
    shape: [usize; D],
    seed: u64,
    f: impl Fn(Tensor<D>, &Device) -> Tensor<D>,
) {
    let n: usize = shape.iter().product();
    let (x, w) = (filler(n, seed), filler(n, seed + 1));
    let input = |dev: &Device| Tensor::<1>::from_floats(x.as_slice(), dev).reshape(shape);
    let tracked = |dev: &Device| {
        let x = input(dev).require_grad();
        let y = f(x.clone(), dev);
        let loss = (y.clone() * Tensor::<1>::from_floats(w.as_slice(), dev).reshape(shape)).sum();
        let g = loss.backward();
        (host(y), host(x.grad(&g).expect("x has a gradient")))
    };
    let (y_cpu, g_cpu) = tracked(&cpu().autodiff());
    let (y_gpu, g_gpu) = tracked(&gpu().autodiff());
    close(&format!("{what} forward"), &y_gpu, &y_cpu, TOL);
    close(&format!("{what} backward"), &g_gpu, &g_cpu, TOL);
    // Inference: the CPU's forward kernels, not their tracked wrappers.
    let plain = |dev: &Device| host(f(input(dev), dev));
    close(
        &format!("{what} inference"),
        &plain(&gpu()),
        &plain(&cpu()),
        TOL,
    );
}

#[test]
fn activations_equal_the_cpu_kernels() {
    op_on_both("gelu", [3, 5, 33], 1, |x, _| fused::gelu(x.mul_scalar(3.0)));
    op_on_both("silu", [3, 5, 33], 2, |x, _| fused::silu(x.mul_scalar(3.0)));
    for (beta, seed) in [(1.0, 3), (2.0, 4)] {
        op_on_both(&format!("softplus beta {beta}"), [4, 17], seed, |x, _| {
            fused::softplus(x.mul_scalar(30.0), beta)
        });
    }
    // More elements than one workgroup holds, read through a transpose.
    op_on_both("gelu, transposed", [40, 130], 6, |x, _| {
        fused::gelu(x.mul_scalar(3.0).transpose()).transpose()
    });
}

/// softmax(x scale + mask) with `mask` = 0 or -1e9 as `keep(item, query,
/// key)` says, broadcast over the heads, and over the queries too unless
/// `per_query`.
fn softmax_case(
    shape: [usize; 4],
    seed: u64,
    per_query: bool,
    keep: impl Fn(usize, usize, usize) -> bool,
) {
    let [b, _, queries, s] = shape;
    let q = if per_query { queries } else { 1 };
    let mask: Vec<f32> = (0..b * q * s)
        .map(|i| match keep(i / (q * s), i / s % q, i % s) {
            true => 0.0,
            false => -1e9,
        })
        .collect();
    op_on_both(
        &format!("masked softmax {shape:?}"),
        shape,
        seed,
        |x, dev| {
            let m = Tensor::<1>::from_floats(mask.as_slice(), dev).reshape([b, 1, q, s]);
            fused::masked_softmax_fused(x.mul_scalar(4.0), 0.125, m)
        },
    );
}

#[test]
fn masked_softmax_equals_the_cpu_kernel() {
    // Item 0 attends to 6 keys, item 1 to all 9.
    softmax_case([2, 3, 4, 9], 5, false, |item, _, key| item == 1 || key < 6);
    // Rows longer than a workgroup's units, masked per query.
    softmax_case([2, 2, 3, 300], 6, true, |item, query, key| {
        key < 100 * (query + 1) - 37 * item
    });
}

#[test]
fn layer_norm_and_linear_equal_the_cpu_kernels() {
    let _one = alone();
    let (d, n) = (37, 23);
    let mut ln = LayerNormConfig::new(d).init(&cpu());
    ln.gamma = Param::from_tensor(
        Tensor::<1>::from_floats(filler(d, 7).as_slice(), &cpu()).add_scalar(1.0),
    );
    ln.beta = Some(Param::from_tensor(Tensor::<1>::from_floats(
        filler(d, 8).as_slice(),
        &cpu(),
    )));
    op_on_both("layer norm", [2, 5, d], 9, |x, dev| {
        fused::layer_norm(
            &ln.clone().to_device(dev),
            x.mul_scalar(3.0).add_scalar(0.5),
        )
    });
    // Rows longer than a workgroup's units (the paper's hidden size is 768).
    let wide = 600;
    let mut ln_wide = LayerNormConfig::new(wide).init(&cpu());
    ln_wide.gamma = Param::from_tensor(
        Tensor::<1>::from_floats(filler(wide, 11).as_slice(), &cpu()).add_scalar(1.0),
    );
    op_on_both("layer norm, wide rows", [3, 7, wide], 12, |x, dev| {
        fused::layer_norm(&ln_wide.clone().to_device(dev), x.mul_scalar(2.0))
    });
    // d -> n -> d, so that the one-input helper serves the linear too.
    let (lin, back) = (
        LinearConfig::new(d, n).init(&cpu()),
        LinearConfig::new(n, d).init(&cpu()),
    );
    op_on_both("linear", [3, 4, d], 10, |x, dev| {
        let (lin, back) = (lin.clone().to_device(dev), back.clone().to_device(dev));
        fused::linear(&back, fused::linear(&lin, x))
    });
}

/// Scan inputs: u, delta (> 0), a (< 0), b, c, d, with the last steps of
/// item 1 padded (delta = u = 0) as the callers pad.
fn scan_inputs(bs: usize, t: usize, e: usize, n: usize) -> [Vec<f32>; 6] {
    let mut u = filler(bs * t * e, 11);
    let mut delta: Vec<f32> = filler(bs * t * e, 12)
        .iter()
        .map(|x| (1.0 + (2.0 * x).exp()).ln() * 0.5)
        .collect();
    for ti in t - 2..t {
        for ei in 0..e {
            let i = (t + ti) * e + ei;
            u[i] = 0.0;
            delta[i] = 0.0;
        }
    }
    let a = filler(e * n, 13)
        .iter()
        .map(|x| -(x.abs() + 0.1) * 2.0)
        .collect();
    [
        u,
        delta,
        a,
        filler(bs * t * n, 14),
        filler(bs * t * n, 15),
        filler(e, 16),
    ]
}

#[test]
fn selective_scan_values_and_all_gradients_equal_the_cpu_kernels() {
    scan_on_both(2, 9, 12, 5);
}

/// The paper's RSS sizes (E = 624, N = 16, 2 x 37 steps): more threads
/// than one workgroup holds, as the kernels launch on a real model.
#[test]
fn selective_scan_kernels_hold_at_the_papers_sizes() {
    scan_on_both(2, 74, 624, 16);
}

fn scan_on_both(bs: usize, t: usize, e: usize, n: usize) {
    let x = scan_inputs(bs, t, e, n);
    let (wy, wh) = (filler(bs * t * e, 17), filler(bs * e * n, 18));
    let run = |dev: &Device| {
        let flat = |i: usize| Tensor::<1>::from_floats(x[i].as_slice(), dev);
        let three = |i: usize, s: [usize; 3]| flat(i).reshape(s).require_grad();
        let u = three(0, [bs, t, e]);
        let delta = three(1, [bs, t, e]);
        let a = flat(2).reshape([e, n]).require_grad();
        let b = three(3, [bs, t, n]);
        let c = three(4, [bs, t, n]);
        let d = flat(5).require_grad();
        let y = scan::selective_scan(
            u.clone(),
            delta.clone(),
            a.clone(),
            b.clone(),
            c.clone(),
            d.clone(),
        );
        let h = scan::selective_scan_final_state(u.clone(), delta.clone(), a.clone(), b.clone());
        let weights = |v: &[f32], s: [usize; 3]| Tensor::<1>::from_floats(v, dev).reshape(s);
        let loss = (y.clone() * weights(&wy, [bs, t, e])).sum()
            + (h.clone() * weights(&wh, [bs, e, n])).sum();
        let g = loss.backward();
        let grads = vec![
            host(u.grad(&g).unwrap()),
            host(delta.grad(&g).unwrap()),
            host(a.grad(&g).unwrap()),
            host(b.grad(&g).unwrap()),
            host(c.grad(&g).unwrap()),
            host(d.grad(&g).unwrap()),
        ];
        (host(y), host(h), grads)
    };
    let (y_cpu, h_cpu, g_cpu) = run(&cpu().autodiff());
    let (y_gpu, h_gpu, g_gpu) = run(&gpu().autodiff());
    close("scan y", &y_gpu, &y_cpu, TOL);
    close("scan final state", &h_gpu, &h_cpu, TOL);
    for (name, (g, w)) in ["u", "delta", "a", "b", "c", "d"]
        .iter()
        .zip(g_gpu.iter().zip(&g_cpu))
    {
        close(&format!("d loss / d {name}"), g, w, TOL);
    }
}

/// Each parameter's gradient, in visiting order.
fn param_grads(model: &NavModel, grads: &burn::tensor::Gradients) -> Vec<Vec<f32>> {
    struct V<'a>(&'a burn::tensor::Gradients, Vec<Vec<f32>>);
    impl ModuleVisitor for V<'_> {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            self.1.extend(p.val().grad(self.0).map(host));
        }
    }
    let mut v = V(grads, Vec::new());
    model.visit(&mut v);
    v.1
}

#[test]
fn whole_model_outputs_and_gradients_equal_the_cpus() {
    let _one = alone();
    for (name, cfg) in [("cosmo", NavModelConfig::tiny()), ("duet", tiny_duet())] {
        let tracked = cfg.init(&cpu().autodiff());
        let model = tracked.valid();
        let on_cpu = episode_outputs(&model, &cfg, &cpu());
        let on_gpu = episode_outputs(&model.clone().to_device(&gpu()), &cfg, &gpu());
        assert_eq!(on_cpu.len(), on_gpu.len());
        for (i, (g, c)) in on_gpu.iter().zip(&on_cpu).enumerate() {
            close(&format!("{name} output {i}"), g, c, TOL);
        }
        // A teacher-forced batch-2 episode: loss and every gradient.
        let ep = bench::train_episode(&cfg, 2);
        let grads = |dev: &Device| {
            let m = tracked.clone().fork(dev);
            let loss = bench::episode_loss(&m, &ep, dev);
            let value = host(loss.clone());
            let g = loss.backward();
            (value, param_grads(&m, &g))
        };
        let (l_cpu, g_cpu) = grads(&cpu().autodiff());
        let (l_gpu, g_gpu) = grads(&gpu().autodiff());
        close(&format!("{name} loss"), &l_gpu, &l_cpu, TOL);
        assert_eq!(
            g_cpu.len(),
            g_gpu.len(),
            "{name}: the same parameters have gradients"
        );
        assert!(!g_cpu.is_empty());
        for (i, (g, c)) in g_gpu.iter().zip(&g_cpu).enumerate() {
            close(&format!("{name} gradient of parameter {i}"), g, c, TOL);
        }
    }
}

fn run_config(out: &Path, device: DeviceSpec) -> RunConfig {
    let text = format!(
        r#"
[run]
out_dir = "{}"
seed = 5
device = "{device}"
[data]
max_instr_len = 24
[data.synth]
seed = 3
houses = 4
feature_dim = 8
logit_dim = 0
train_paths = 4
val_seen_paths = 1
unseen_paths = 2
instructions_per_path = 1
[model]
preset = "tiny"
feat_dim = 8
max_positions = 32
max_steps = 12
[pretrain]
steps = 2
batch = 2
log_every = 1
mrc = 0.0
optim = {{ lr = 1e-3, warmup = 1, weight_decay = 0.01, grad_clip = 1.0 }}
[finetune]
steps = 4
batch = 2
log_every = 1
checkpoint_every = 2
eval_every = 2
eval_splits = ["val_unseen"]
optim = {{ lr = 1e-3, warmup = 1, weight_decay = 0.01, grad_clip = 1.0 }}
"#,
        out.display()
    );
    RunConfig::from_toml_str(&text, "gpu.toml").unwrap()
}

fn assert_same_eval(what: &str, a: &EvalResult, b: &EvalResult) {
    assert_eq!(
        a.predictions, b.predictions,
        "{what}: the same trajectories"
    );
    let (x, y) = (&a.means, &b.means);
    assert_eq!((x.sr, x.spl, x.osr), (y.sr, y.spl, y.osr), "{what}");
    assert!(
        (x.ne - y.ne).abs() < 1e-9,
        "{what}: NE {} vs {}",
        x.ne,
        y.ne
    );
}

#[test]
fn training_on_the_gpu_gives_the_cpu_losses_and_checkpoints_cross_devices() {
    let _one = alone();
    let (tc, tg) = (Tmp::new("gpu_cpu"), Tmp::new("gpu_gpu"));
    let (dc, dg) = (&tc.0, &tg.0);
    let opts = checkpointed(false, None);
    let mut outcomes = Vec::new();
    for (dir, spec) in [(dc, DeviceSpec::Cpu), (dg, gpu_spec())] {
        let (cfg, data) = prepare(&run_config(dir, spec)).unwrap();
        let out = train(&cfg, &data, &opts).unwrap();
        outcomes.push((cfg, data, out));
    }
    let (lc, lg) = (losses(dc), losses(dg));
    assert_eq!(lc.len(), 6, "2 pretraining and 4 fine-tuning steps: {lc:?}");
    for ((pc, sc, c), (pg, sg, g)) in lc.iter().zip(&lg) {
        assert_eq!((pc, sc), (pg, sg));
        assert!(
            (c - g).abs() <= 1e-3 * c.abs().max(1.0),
            "{pc} step {sc}: loss {g} on the GPU, {c} on the CPU"
        );
    }
    assert_eq!(lc.len(), lg.len());

    // The GPU run's checkpoint scores the same on either device, and the
    // CPU run's the same on the GPU; both end where the runs' own final
    // validations did.
    let (cfg_gpu, _, out_gpu) = outcomes.pop().unwrap();
    let (cfg_cpu, data, out_cpu) = outcomes.pop().unwrap();
    for (what, dir, own) in [("GPU run", dg, &out_gpu), ("CPU run", dc, &out_cpu)] {
        let base = dir.join("last");
        let here = eval_checkpoint(&cfg_cpu, &data, &base, "val_unseen").unwrap();
        let there = eval_checkpoint(&cfg_gpu, &data, &base, "val_unseen").unwrap();
        assert_same_eval(&format!("{what}'s last on both devices"), &here, &there);
        assert_same_eval(
            &format!("{what}'s last and its final validation"),
            &here,
            &own.evals[0],
        );
        assert_eq!(here.episodes, 2);
    }
    // Weights loaded on the GPU are the file's, exactly.
    let last = dg.join("last");
    assert_eq!(
        checkpoint_weights(&last, &cpu()),
        checkpoint_weights(&last, &gpu())
    );
}

/// Data-parallel training with one share on the GPU (second, then first,
/// where it holds the model and the optimizer): gradients cross devices
/// each step, and the losses are the all-CPU two-share run's.
#[test]
fn data_parallel_shares_on_the_cpu_and_the_gpu_give_the_all_cpu_losses() {
    let _one = alone();
    let mut runs = Vec::new();
    for (name, devices) in [
        ("dp_cpu_cpu", [DeviceSpec::Cpu, DeviceSpec::Cpu]),
        ("dp_cpu_gpu", [DeviceSpec::Cpu, gpu_spec()]),
        ("dp_gpu_cpu", [gpu_spec(), DeviceSpec::Cpu]),
    ] {
        let dir = Tmp::new(&format!("gpu_{name}"));
        let mut cfg = run_config(&dir.0, devices[0]);
        cfg.run.devices = devices.to_vec();
        cfg.check().unwrap();
        let (cfg, data) = prepare(&cfg).unwrap();
        train(&cfg, &data, &checkpointed(false, None)).unwrap();
        runs.push((name, losses(&dir.0)));
    }
    let (_, want) = &runs[0];
    assert_eq!(
        want.len(),
        6,
        "2 pretraining and 4 fine-tuning steps: {want:?}"
    );
    for (name, got) in &runs[1..] {
        assert_eq!(got.len(), want.len(), "{name}");
        for ((pw, sw, w), (pg, sg, g)) in want.iter().zip(got) {
            assert_eq!((pw, sw), (pg, sg), "{name}");
            assert!(
                (w - g).abs() <= 1e-3 * w.abs().max(1.0),
                "{name}: {pw} step {sw}: loss {g}, all-CPU {w}"
            );
        }
    }
}
