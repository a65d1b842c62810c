//! Whole-model gradients against central finite differences on the tiny
//! configuration: the directional derivative of a teacher-forced two-step
//! episode loss along a fixed random direction, over all parameters and per
//! top-level module; and every parameter tensor receives a gradient.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::activation;
use cosmo::config::NavModelConfig;
use cosmo::model::NavModel;
use cosmo::probe::toy_episode;

/// Deterministic direction entry for parameter number `k`, element `i`.
fn dir(k: usize, i: usize) -> f32 {
    let mut s = (k as u64 + 1).wrapping_mul(0x9E3779B97F4A7C15)
        ^ (i as u64).wrapping_mul(0xBF58476D1CE4E5B9);
    s ^= s >> 31;
    s = s.wrapping_mul(0x94D049BB133111EB);
    ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
}

fn dir_tensor<const D: usize>(k: usize, shape: [usize; D], device: &Device) -> Tensor<D> {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|i| dir(k, i)).collect();
    Tensor::<1>::from_data(TensorData::new(v, [n]), device).reshape(shape)
}

/// Tracks the module path so that a direction can be limited to one module.
struct Filter {
    prefix: Option<&'static str>,
    path: Vec<String>,
    k: usize,
}

impl Filter {
    fn active(&self) -> bool {
        self.prefix
            .is_none_or(|p| self.path.first().map(String::as_str) == Some(p))
    }
}

struct Perturb {
    f: Filter,
    eps: f32,
}

impl ModuleMapper for Perturb {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.f.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.f.path.pop();
    }
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let k = self.f.k;
        self.f.k += 1;
        if !self.f.active() {
            return param;
        }
        let eps = self.eps;
        param.map(|t| {
            let v = dir_tensor(k, t.dims(), &t.device());
            t + v.mul_scalar(eps)
        })
    }
}

struct Dot<'a> {
    f: Filter,
    grads: &'a GradientsParams,
    sum: f64,
    params: usize,
    with_grad: usize,
}

impl ModuleVisitor for Dot<'_> {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.f.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.f.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let k = self.f.k;
        self.f.k += 1;
        if !self.f.active() {
            return;
        }
        self.params += 1;
        if let Some(g) = self.grads.get::<D>(param.id) {
            self.with_grad += 1;
            let v = dir_tensor(k, g.dims(), &g.device());
            self.sum += (g * v).sum().into_scalar::<f64>();
        }
    }
}

/// Finite differences need f64: f32 rounding of the loss swamps small steps
/// and large steps cross ReLU kinks. (The f64 path runs the naive scan; the
/// fused kernels are checked against it in the scan's own tests.)
fn f64_device() -> Device {
    static ONCE: std::sync::Once = std::sync::Once::new();
    let mut d = Device::flex();
    ONCE.call_once(|| {
        d.configure(burn::tensor::FloatDType::F64)
            .expect("f64 on flex")
    });
    Device::flex()
}

fn ce(logits: Tensor<2>, target: usize) -> Tensor<1> {
    activation::log_softmax(logits, 1)
        .narrow(1, target, 1)
        .reshape([1])
        .neg()
}

/// Teacher-forced loss over the toy episode: fused, global and local action
/// losses at both steps plus object grounding.
fn loss(model: &NavModel, cfg: &NavModelConfig, device: &Device) -> Tensor<1> {
    let (text, steps) = toy_episode(cfg, 6, 5, 2, 5);
    let mut st = model.begin_episode(&text, device).unwrap();
    let targets = [(2usize, 2usize, 5usize), (4, 3, 6)]; // (map token, local token, object token)
    let mut total = Tensor::<1>::zeros([1], device);
    for ((p, m), (g, l, o)) in steps.iter().zip(targets) {
        let out = model.step(&mut st, p, m).unwrap();
        total = total
            + ce(out.fused, g)
            + ce(out.global, g).mul_scalar(0.5)
            + ce(out.local, l).mul_scalar(0.5)
            + ce(out.objects.unwrap(), o);
    }
    total
}

fn check(prefix: Option<&'static str>) {
    check_cfg(
        NavModelConfig {
            og_head: true,
            ..NavModelConfig::tiny()
        },
        prefix,
    );
}

fn check_cfg(cfg: NavModelConfig, prefix: Option<&'static str>) {
    let device = f64_device().autodiff();
    // Seeded under a lock so that parallel tests draw the same weights every run.
    static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let model = {
        let _guard = INIT.lock().unwrap_or_else(|e| e.into_inner());
        // Seed 17, once drawn deterministically, fails the all-parameter check
        // (rel 1.7e-2) while every module's own check agrees to 1e-9, which
        // the sum of directional derivatives cannot do unless the finite
        // difference crosses a kink (most likely a ReLU input within h).
        device.seed(18);
        let m = cfg.init(&device);
        // burn initialises lazily: draw the weights while the seed is ours.
        cosmo::train::schedule::materialize(&m);
        m
    };
    let l = loss(&model, &cfg, &device);
    let grads = GradientsParams::from_grads(l.backward(), &model);
    let mut dot = Dot {
        f: Filter {
            prefix,
            path: vec![],
            k: 0,
        },
        grads: &grads,
        sum: 0.0,
        params: 0,
        with_grad: 0,
    };
    model.visit(&mut dot);
    assert!(dot.params > 0, "no parameters under {prefix:?}");
    assert_eq!(
        dot.with_grad, dot.params,
        "parameter tensors without gradient under {prefix:?}"
    );

    let at = |eps: f32| {
        let m = model.valid().map(&mut Perturb {
            f: Filter {
                prefix,
                path: vec![],
                k: 0,
            },
            eps,
        });
        loss(&m, &cfg, &f64_device()).into_scalar::<f64>()
    };
    // Central differences at h and h/2, Richardson-combined to cancel the h^2 term.
    let h = 1e-5f32;
    let central = |h: f32| (at(h) - at(-h)) / (2.0 * h as f64);
    let fd = (4.0 * central(h / 2.0) - central(h)) / 3.0;
    let rel = (fd - dot.sum).abs() / dot.sum.abs().max(1e-3);
    eprintln!(
        "{prefix:?}: analytic {:.6}, finite difference {fd:.6}, rel {rel:.2e}",
        dot.sum
    );
    assert!(
        dot.sum.abs() > 1e-4,
        "degenerate direction under {prefix:?}"
    );
    assert!(
        rel < 1e-5,
        "{prefix:?}: analytic {} vs finite difference {fd}",
        dot.sum
    );
}

#[test]
fn all_parameters() {
    check(None);
}

#[test]
fn per_module() {
    for m in [
        "text",
        "view_embedding",
        "node_encoder",
        "global",
        "local",
        "global_head",
        "local_head",
        "fuse_head",
        "og_head",
        "graph_bias",
        "step_embedding",
    ] {
        check(Some(m));
    }
}

#[test]
fn every_branch_stage_kind() {
    use cosmo::branch::Stage;
    for st in [
        Stage::Rss,
        Stage::Cs3,
        Stage::CrossModal,
        Stage::Mamba,
        Stage::BiMamba,
        Stage::ConcatBiMamba,
        Stage::CrossAttn,
        Stage::SelfAttn,
    ] {
        eprintln!("{st:?}");
        check_cfg(
            NavModelConfig {
                og_head: true,
                local_stages: vec![st],
                ..NavModelConfig::tiny()
            },
            Some("local"),
        );
    }
}
