//! The measuring code behind `cosmo bench` and `benches/model.rs`: medians of
//! text encoding, one navigation step and one training step on fixed inputs,
//! and the export of those inputs, the weights and the outputs, so that an
//! independent implementation (bench/torch/) can run the same function.
//!
//! Timings are medians over repeats after one warm-up; the caller states the
//! thread count (rayon's pool). Nothing here asserts a wall time.

use std::path::Path;
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::activation;
use serde::Serialize;
use serde_json::{json, Value};
use vln::batch::{MapBatch, NodeKind, PanoBatch, TextBatch};

use crate::branch::StageText;
use crate::config::NavModelConfig;
use crate::device::DeviceSpec;
use crate::error::CosmoError;
use crate::model::{EpisodeState, NavModel};
use crate::precision::Precision;
use crate::probe::{probe_step, probe_text, PROBE_VISITED};

/// Steps of the teacher-forced training episode.
pub const TRAIN_STEPS: usize = 6;
pub const TRAIN_VIEWS: usize = 36;

/// Repeats per measurement (the median is reported).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Repeats {
    pub text: usize,
    pub nav: usize,
    pub train: usize,
}

impl Default for Repeats {
    fn default() -> Self {
        Self {
            text: 10,
            nav: 20,
            train: 3,
        }
    }
}

/// What `cosmo bench --json` prints. All times are medians in milliseconds.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    pub model: String,
    /// `burn-flex` on the CPU, else the device as `--device` spells it.
    pub backend: String,
    /// What computed: the GPU adapter as its driver names it, or the CPU's
    /// model ([`crate::device::describe`]).
    pub device: String,
    /// What the matrix products computed in (`--precision`; see
    /// [`crate::precision`]): f32, f16 or bf16.
    pub precision: String,
    pub threads: usize,
    pub repeats: Repeats,
    /// Text encoder plus the branches' once-per-episode text parts, 8 x 40 tokens.
    pub text_encode_ms_b1: f64,
    pub text_encode_ms_b8: f64,
    /// One step on the probe inputs, text already encoded.
    pub nav_step_ms_b1: f64,
    pub nav_step_ms_b8: f64,
    /// Teacher-forced 6-step episode: forward, backward, AdamW.
    pub train_step_ms_b8: f64,
    /// Training episodes per second at batch 8 (from `train_step_ms_b8`).
    pub train_samples_per_s_b8: f64,
    /// The machine's reference rate: burn f32 matmul in G multiply-adds/s, at
    /// the FFN shape of a batch-8 local branch (296x312 @ 312x1200) and at 1024^3.
    pub gemm_gmacs_ffn_b8: f64,
    pub gemm_gmacs_1024: f64,
}

/// The paper-sized COSMO as benchmarked: dropout off so that runs (and a
/// peer implementation) compute one deterministic function.
pub fn bench_config() -> NavModelConfig {
    NavModelConfig {
        dropout: 0.0,
        ..NavModelConfig::cosmo()
    }
}

/// Median of `f` over `reps` runs (after one warm-up), each on a fresh value
/// from `setup`, which runs outside the timed region.
pub fn median_ms<S>(reps: usize, mut setup: impl FnMut() -> S, mut f: impl FnMut(S)) -> f64 {
    f(setup());
    let mut t: Vec<f64> = (0..reps.max(1))
        .map(|_| {
            let s = setup();
            let start = Instant::now();
            f(s);
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(|a, b| a.total_cmp(b));
    t[t.len() / 2]
}

/// The device an op bench runs on: the environment variable `var`, spelled
/// as `--device` is, or the CPU; a bad spelling or a device that does not
/// open panics naming `var` (benches have no error path).
pub fn bench_device(var: &str) -> Device {
    let spec = std::env::var(var).unwrap_or_else(|_| "cpu".into());
    let spec: crate::device::DeviceSpec = spec.parse().unwrap_or_else(|e| panic!("{var}: {e}"));
    spec.open().unwrap_or_else(|e| panic!("{var}: {e}"))
}

/// Deterministic values in [-1, 1) (an LCG; the exported inputs carry them).
pub fn filler(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E3779B97F4A7C15) ^ 0xD1B54A32D192ED03;
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// Inputs of one navigation step at batch `b`: the probe's text and step in
/// every row, and the 5 previously visited nodes' cached vectors per row.
pub struct NavInputs {
    pub text: TextBatch,
    pub pano: PanoBatch,
    pub map: MapBatch,
    /// (row, node id, vector `[D]`).
    pub history: Vec<(usize, i64, Vec<f32>)>,
}

pub fn nav_inputs(cfg: &NavModelConfig, b: usize) -> NavInputs {
    let (p, m) = probe_step(cfg);
    let history = (0..b)
        .flat_map(|r| {
            (1..PROBE_VISITED as i64)
                .map(move |id| (r, id, filler(cfg.hidden, 1000 + 10 * r as u64 + id as u64)))
        })
        .collect();
    NavInputs {
        text: TextBatch::concat(&vec![probe_text(cfg); b]),
        pano: PanoBatch::concat(&vec![p; b]),
        map: MapBatch::concat(&vec![m; b]),
        history,
    }
}

/// A fresh episode with the text encoded and the history cached.
pub fn nav_state(model: &NavModel, inp: &NavInputs, device: &Device) -> EpisodeState {
    let mut st = model
        .begin_episode(&inp.text, device)
        .expect("bench text is valid");
    for (r, id, v) in &inp.history {
        let d = v.len();
        st.cache_node(
            *r,
            *id,
            Tensor::<1>::from_data(TensorData::new(v.clone(), [d]), device),
        );
    }
    st
}

/// A teacher-forced episode: the text, each step's inputs and each row's
/// target map token.
pub struct TrainEpisode {
    pub text: TextBatch,
    pub steps: Vec<(PanoBatch, MapBatch)>,
    pub targets: Vec<Vec<i64>>,
}

/// A 6-step walk along a corridor: at step k the agent stands on node k
/// (visited 0..k-1 behind it), sees the next node k+1 from view 12, a side
/// node 100+k from view 15 and, from view 0, the node it came from (a
/// backtracking candidate); side nodes stay ghosts. The expert goes forward,
/// then stops. Rows differ in features and text.
pub fn train_episode(cfg: &NavModelConfig, b: usize) -> TrainEpisode {
    let v = TRAIN_VIEWS;
    let rows: Vec<TextBatch> = (0..b)
        .map(|r| {
            let (l, vocab) = (40.min(cfg.max_positions), cfg.vocab as i64);
            let mut ids: Vec<i64> = filler(l, 7 + r as u64)
                .iter()
                .map(|x| ((x.abs() * 2.0e4) as i64) % vocab)
                .collect();
            ids[0] = 101 % vocab;
            ids[l - 1] = 102 % vocab;
            TextBatch {
                batch: 1,
                len: l,
                ids,
                mask: vec![true; l],
            }
        })
        .collect();
    let mut steps = Vec::new();
    let mut targets = Vec::new();
    for k in 0..TRAIN_STEPS {
        let g = 2 * k + 4;
        let mut panos = Vec::new();
        let mut maps = Vec::new();
        for r in 0..b {
            let seed = 100 * (k as u64 + 1) + 10_000 * r as u64;
            let mut nav_types = vec![0i64; v];
            let mut cand = vec![-1i64; v];
            let mut cands = vec![(12, (k + 2) as i64), (15, (2 * k + 3) as i64)];
            if k > 0 {
                cands.push((0, k as i64)); // token of node k-1
            }
            for (view, tok) in &cands {
                nav_types[*view] = 1;
                cand[*view] = *tok;
            }
            let mut local_pos = filler((v + 1) * 14, seed + 3);
            for t in 0..v {
                if nav_types[t] != 1 {
                    local_pos[(t + 1) * 14 + 7..(t + 2) * 14].fill(0.0);
                }
            }
            panos.push(PanoBatch {
                batch: 1,
                tokens: v,
                feat_dim: cfg.feat_dim,
                feats: filler(v * cfg.feat_dim, seed),
                loc: filler(v * 7, seed + 1),
                nav_types,
                mask: vec![true; v],
                cand_map_token: cand,
                local_pos,
            });
            let mut kinds = vec![NodeKind::Stop];
            let mut node_ids = vec![-1i64];
            let mut obs = vec![vec![]];
            let mut step_ids = vec![0i64];
            for j in 0..=k {
                kinds.push(if j == k {
                    NodeKind::Current
                } else {
                    NodeKind::Visited
                });
                node_ids.push(j as i64);
                obs.push(vec![]);
                step_ids.push(j as i64 + 1);
            }
            kinds.push(NodeKind::Ghost);
            node_ids.push(k as i64 + 1);
            obs.push(vec![(k as i64, 12)]);
            step_ids.push(0);
            for j in 0..=k {
                kinds.push(NodeKind::Ghost);
                node_ids.push(100 + j as i64);
                obs.push(vec![(j as i64, 15)]);
                step_ids.push(0);
            }
            let mut pos = filler(g * 7, seed + 4);
            pos[..7].fill(0.0);
            let mut dist = vec![0f32; g * g];
            for i in 1..g {
                for j in 1..g {
                    dist[i * g + j] = (i as f32 - j as f32).abs() * 2.5 / 30.0;
                }
            }
            maps.push(MapBatch {
                batch: 1,
                tokens: g,
                kinds,
                node_ids,
                ghost_observers: obs,
                pos,
                step_ids,
                dist,
            });
        }
        steps.push((PanoBatch::concat(&panos), MapBatch::concat(&maps)));
        let t = if k + 1 < TRAIN_STEPS { k as i64 + 2 } else { 0 };
        targets.push(vec![t; b]);
    }
    TrainEpisode {
        text: TextBatch::concat(&rows),
        steps,
        targets,
    }
}

/// Sum over steps of the batch-mean cross-entropy of the fused scores.
pub fn episode_loss(m: &NavModel, ep: &TrainEpisode, device: &Device) -> Tensor<1> {
    let outs = m
        .forward_episode(&ep.text, &ep.steps, device)
        .expect("bench episode is valid");
    let mut total = Tensor::<1>::zeros([1], device);
    for (out, tgt) in outs.into_iter().zip(&ep.targets) {
        let b = tgt.len();
        let idx =
            Tensor::<1, Int>::from_data(TensorData::new(tgt.clone(), [b]), device).reshape([b, 1]);
        let nll = activation::log_softmax(out.fused, 1)
            .gather(1, idx)
            .mean()
            .neg()
            .reshape([1]);
        total = total + nll;
    }
    total
}

fn sync<const D: usize>(t: Tensor<D>) {
    let _ = t.sum().into_scalar::<f32>();
}

pub fn text_encode_ms(model: &NavModel, b: usize, reps: usize, device: &Device) -> f64 {
    let inp = nav_inputs(&bench_config(), b);
    median_ms(
        reps,
        || (),
        |_| {
            let st = model.begin_episode(&inp.text, device).unwrap();
            sync(st.text);
            for part in st.global_text.iter().chain(&st.local_text) {
                match part {
                    StageText::Cs3(t) => sync(t.h.clone()),
                    StageText::KeyValues(kv) => sync(kv.values.clone()),
                    StageText::Nothing => {}
                }
            }
        },
    )
}

pub fn nav_step_ms(model: &NavModel, b: usize, reps: usize, device: &Device) -> f64 {
    let inp = nav_inputs(&bench_config(), b);
    let fresh = nav_state(model, &inp, device);
    median_ms(
        reps,
        || fresh.clone(),
        |mut st| sync(model.step(&mut st, &inp.pano, &inp.map).unwrap().fused),
    )
}

/// One AdamW training step (lr 1e-5, burn's AdamW defaults) per repeat;
/// the model keeps training across repeats.
pub fn train_step_ms(cfg: &NavModelConfig, b: usize, reps: usize, device: &Device) -> f64 {
    let ad = device.clone().autodiff();
    let ep = train_episode(cfg, b);
    let mut m = Some(cfg.init(&crate::device::cpu().autodiff()).fork(&ad));
    let mut opt = AdamWConfig::new().init();
    median_ms(
        reps,
        || (),
        |_| {
            let model = m.take().unwrap();
            let loss = episode_loss(&model, &ep, &ad);
            let g = GradientsParams::from_grads(loss.backward(), &model);
            m = Some(opt.step(1e-5, model, g));
        },
    )
}

/// G multiply-adds per second of one `[m,k]` @ `[k,n]` f32 matmul (median).
pub fn gemm_gmacs(m: usize, k: usize, n: usize, reps: usize, device: &Device) -> f64 {
    let a = Tensor::<2>::from_data(TensorData::new(filler(m * k, 1), [m, k]), device);
    let b = Tensor::<2>::from_data(TensorData::new(filler(k * n, 2), [k, n]), device);
    let ms = median_ms(reps, || (), |_| sync(a.clone().matmul(b.clone())));
    (m * k * n) as f64 / (ms * 1e-3) / 1e9
}

/// Worker threads of the CPU backend (rayon's pool; RAYON_NUM_THREADS sets it).
pub fn threads() -> usize {
    rayon::current_num_threads()
}

/// The whole report on `device` in `precision`'s scope (weights initialised
/// on the CPU, so that every device runs the same model). The training step
/// is timed without a loss scale (one multiply by a scalar, at f16).
pub fn run(
    reps: Repeats,
    spec: DeviceSpec,
    precision: Precision,
) -> Result<BenchReport, CosmoError> {
    let cfg = bench_config();
    let device = spec.open_for(precision)?;
    let model = cfg.init(&crate::device::cpu()).to_device(&device);
    let _autocast = crate::precision::scope(precision);
    let mut r = BenchReport {
        model: "cosmo".into(),
        backend: match spec {
            DeviceSpec::Cpu => "burn-flex".into(),
            gpu => gpu.to_string(),
        },
        device: crate::device::describe(&device),
        precision: precision.to_string(),
        threads: threads(),
        repeats: reps,
        text_encode_ms_b1: text_encode_ms(&model, 1, reps.text, &device),
        text_encode_ms_b8: text_encode_ms(&model, 8, reps.text, &device),
        nav_step_ms_b1: nav_step_ms(&model, 1, reps.nav, &device),
        nav_step_ms_b8: nav_step_ms(&model, 8, reps.nav, &device),
        train_step_ms_b8: train_step_ms(&cfg, 8, reps.train, &device),
        train_samples_per_s_b8: 0.0,
        gemm_gmacs_ffn_b8: gemm_gmacs(296, 312, 1200, 4 * reps.nav, &device),
        gemm_gmacs_1024: gemm_gmacs(1024, 1024, 1024, reps.text, &device),
    };
    r.train_samples_per_s_b8 = 8.0 / (r.train_step_ms_b8 * 1e-3);
    Ok(r)
}

/// One measurement by name (text = text encoding at batch 8, nav1, nav8,
/// train8) in `precision`'s scope, e.g. to run under a profiler; Ok(None)
/// for an unknown name.
pub fn run_one(
    part: &str,
    reps: usize,
    train_reps: usize,
    spec: DeviceSpec,
    precision: Precision,
) -> Result<Option<f64>, CosmoError> {
    let device = &spec.open_for(precision)?;
    let cfg = bench_config();
    let model = cfg.init(&crate::device::cpu()).to_device(device);
    let _autocast = crate::precision::scope(precision);
    Ok(Some(match part {
        "text" => text_encode_ms(&model, 8, reps, device),
        "nav1" => nav_step_ms(&model, 1, reps, device),
        "nav8" => nav_step_ms(&model, 8, reps, device),
        "train8" => train_step_ms(&cfg, 8, train_reps, device),
        _ => return Ok(None),
    }))
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

fn text_json(t: &TextBatch) -> Value {
    json!({"batch": t.batch, "len": t.len, "ids": t.ids, "mask": t.mask})
}

fn pano_json(p: &PanoBatch) -> Value {
    json!({"batch": p.batch, "tokens": p.tokens, "feat_dim": p.feat_dim, "feats": p.feats,
           "loc": p.loc, "nav_types": p.nav_types, "mask": p.mask,
           "cand_map_token": p.cand_map_token, "local_pos": p.local_pos})
}

fn map_json(m: &MapBatch) -> Value {
    let kinds: Vec<&str> = m
        .kinds
        .iter()
        .map(|k| match k {
            NodeKind::Stop => "stop",
            NodeKind::Visited => "visited",
            NodeKind::Current => "current",
            NodeKind::Ghost => "ghost",
            NodeKind::Pad => "pad",
        })
        .collect();
    json!({"batch": m.batch, "tokens": m.tokens, "kinds": kinds, "node_ids": m.node_ids,
           "ghost_observers": m.ghost_observers, "pos": m.pos, "step_ids": m.step_ids,
           "dist": m.dist})
}

/// Parameters whose training gradients are exported (small, spread over the model).
pub const GRAD_PARAMS: [&str; 6] = [
    "fuse_head.fc2.weight",
    "global_pos.weight",
    "graph_bias.weight",
    "local_head.fc1.bias",
    "view_embedding.loc.weight",
    "text.layers.0.attn_norm.gamma",
];

fn grad_of(model: &NavModel, grads: &burn::tensor::Gradients, name: &str) -> Vec<f32> {
    let g = |p: &burn::module::Param<Tensor<2>>| host(p.val().grad(grads).expect("has a grad"));
    let g1 = |p: &burn::module::Param<Tensor<1>>| host(p.val().grad(grads).expect("has a grad"));
    match name {
        "fuse_head.fc2.weight" => g(&model.fuse_head.fc2.weight),
        "global_pos.weight" => g(&model.global_pos.weight),
        "graph_bias.weight" => g(&model.graph_bias.weight),
        "local_head.fc1.bias" => g1(model.local_head.fc1.bias.as_ref().unwrap()),
        "view_embedding.loc.weight" => g(&model.view_embedding.loc.weight),
        "text.layers.0.attn_norm.gamma" => g1(&model.text.layers[0].attn_norm.gamma),
        _ => unreachable!("GRAD_PARAMS lists every name"),
    }
}

/// Writes `weights.safetensors` (burn parameter names, enum variants skipped,
/// linear weights in burn's [in, out] layout), `inputs.json` (every bench
/// input) and `reference.json` (this implementation's outputs on them) for
/// `cfg` (the bench uses [`bench_config`]).
pub fn export(dir: &Path, cfg: &NavModelConfig) -> Result<(), CosmoError> {
    let err = |detail: String| CosmoError::Load {
        file: dir.display().to_string(),
        detail,
    };
    std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
    let device = Device::flex();
    let ad = device.clone().autodiff();
    let model_ad = cfg.init(&ad);
    let model = model_ad.valid();
    let mut store = SafetensorsStore::from_file(dir.join("weights.safetensors"))
        .overwrite(true)
        .skip_enum_variants(true);
    model
        .save_into(&mut store)
        .map_err(|e| err(format!("{e:?}")))?;

    let mut nav = serde_json::Map::new();
    let mut reference = serde_json::Map::new();
    for b in [1usize, 8] {
        let inp = nav_inputs(cfg, b);
        let mut st = nav_state(&model, &inp, &device);
        let out = model
            .step(&mut st, &inp.pano, &inp.map)
            .map_err(|e| err(e.to_string()))?;
        nav.insert(
            format!("b{b}"),
            json!({"text": text_json(&inp.text), "pano": pano_json(&inp.pano),
                   "map": map_json(&inp.map), "history": inp.history}),
        );
        reference.insert(
            format!("nav_b{b}"),
            json!({"text": host(st.text.clone()), "fused": host(out.fused),
                   "global": host(out.global), "local": host(out.local)}),
        );
    }
    let ep = train_episode(cfg, 8);
    let loss = episode_loss(&model_ad, &ep, &ad);
    let loss_v = host(loss.clone())[0];
    let grads = loss.backward();
    let grads_json: serde_json::Map<String, Value> = GRAD_PARAMS
        .iter()
        .map(|n| (n.to_string(), json!(grad_of(&model_ad, &grads, n))))
        .collect();
    reference.insert(
        "train_b8".into(),
        json!({"loss": loss_v, "grads": grads_json}),
    );
    let inputs = json!({
        "config": cfg,
        "nav": nav,
        "train": {"text": text_json(&ep.text),
                  "steps": ep.steps.iter().map(|(p, m)| json!({"pano": pano_json(p), "map": map_json(m)})).collect::<Vec<_>>(),
                  "targets": ep.targets},
    });
    let write = |name: &str, v: &Value| {
        std::fs::write(dir.join(name), serde_json::to_string(v).unwrap())
            .map_err(|e| err(e.to_string()))
    };
    write("inputs.json", &inputs)?;
    write("reference.json", &Value::Object(reference))?;
    Ok(())
}
