//! Paper-sized COSMO on this machine, medians over repeats: one text encoding
//! (40 tokens), one navigation step on the paper's probe (text already
//! encoded), one teacher-forced training step on the two-step toy episode at
//! 36 views (forward, backward, AdamW), each at batch 1 and 8.
//! Run: cargo bench -p cosmo --bench model

use std::time::Instant;

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::activation;
use cosmo::config::NavModelConfig;
use cosmo::inputs::{MapBatch, PanoBatch, TextBatch};
use cosmo::model::NavModel;
use cosmo::probe::{probe_step, probe_text, seed_probe_history, toy_episode, PROBE_VISITED};

fn median_ms(reps: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(|a, b| a.partial_cmp(b).unwrap());
    t[reps / 2]
}

fn rows<T: Clone>(x: &T, b: usize) -> Vec<T> {
    vec![x.clone(); b]
}

fn sync(t: Tensor<2>) {
    let _ = t.sum().into_scalar::<f32>();
}

fn main() {
    let cfg = NavModelConfig {
        dropout: 0.0,
        ..NavModelConfig::cosmo()
    };
    let device = Device::flex();
    let model = cfg.init(&device);
    let threads = rayon::current_num_threads();
    println!(
        "COSMO (D = {}), flex backend, {threads} threads, medians",
        cfg.hidden
    );
    for b in [1usize, 8] {
        let text = TextBatch::concat(&rows(&probe_text(&cfg), b));
        let (p, m) = probe_step(&cfg);
        let (pano, map) = (
            PanoBatch::concat(&rows(&p, b)),
            MapBatch::concat(&rows(&m, b)),
        );
        let enc = median_ms(10, || {
            let st = model.begin_episode(&text, &device).unwrap();
            let _ = st.text.sum().into_scalar::<f32>();
        });
        let mut st = model.begin_episode(&text, &device).unwrap();
        for r in 0..b {
            seed_probe_history_row(&mut st, r, cfg.hidden, &device);
        }
        let step = median_ms(10, || sync(model.step(&mut st, &pano, &map).unwrap().fused));
        println!("batch {b}: text encoding {enc:.1} ms, navigation step {step:.1} ms");
    }
    let ad = device.clone().autodiff();
    for b in [1usize, 8] {
        let mut m = cfg.init(&ad);
        let mut opt = AdamWConfig::new().init();
        let (text, steps) = toy_episode(&cfg, 40, 36, 0, 9);
        let text = TextBatch::concat(&rows(&text, b));
        let steps: Vec<(PanoBatch, MapBatch)> = steps
            .iter()
            .map(|(p, mp)| {
                (
                    PanoBatch::concat(&rows(p, b)),
                    MapBatch::concat(&rows(mp, b)),
                )
            })
            .collect();
        let ms = median_ms(3, || {
            let loss = episode_loss(&m, &text, &steps, &ad);
            let g = GradientsParams::from_grads(loss.backward(), &m);
            m = opt.step(1e-5, m.clone(), g);
        });
        println!("batch {b}: training step (2-step episode, fwd + bwd + AdamW) {ms:.0} ms");
    }
}

fn seed_probe_history_row(
    st: &mut cosmo::model::EpisodeState,
    r: usize,
    d: usize,
    device: &Device,
) {
    if r == 0 {
        seed_probe_history(st, d, device);
    } else {
        for id in 1..PROBE_VISITED as i64 {
            st.cache_node(r, id, Tensor::<1>::zeros([d], device));
        }
    }
}

fn episode_loss(
    m: &NavModel,
    text: &TextBatch,
    steps: &[(PanoBatch, MapBatch)],
    device: &Device,
) -> Tensor<1> {
    let mut st = m.begin_episode(text, device).unwrap();
    let mut total = Tensor::<1>::zeros([1], device);
    for (k, (p, mp)) in steps.iter().enumerate() {
        let out = m.step(&mut st, p, mp).unwrap();
        let target = 2 + k;
        total = total
            + activation::log_softmax(out.fused, 1)
                .narrow(1, target, 1)
                .mean()
                .neg()
                .reshape([1]);
    }
    total
}
