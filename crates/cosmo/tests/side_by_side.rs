//! Inference runs independent halves of a step (and of the text pass) side
//! by side on two threads; the outputs must be the ones computed in order on
//! one thread.

use burn::prelude::*;
use cosmo::bench;
use cosmo::branch::{Stage, StageText};
use cosmo::config::{GhostMode, NavModelConfig};
use cosmo::model::{EpisodeState, NavModel};
use cosmo::par::Par;
use cosmo::probe::toy_episode;
use vln::batch::TextBatch;

mod common;
use common::max_abs_diff;

fn vals<const D: usize>(t: &Tensor<D>) -> Vec<f32> {
    t.clone().into_data().try_to_vec::<f32>().unwrap()
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
}

fn text_parts(st: &EpisodeState) -> Vec<Vec<f32>> {
    let mut out = vec![vals(&st.text)];
    for part in st.global_text.iter().chain(&st.local_text) {
        match part {
            StageText::Cs3(t) => {
                out.push(vals(&t.h));
                out.push(vals(&t.u_last));
            }
            StageText::KeyValues(kv) => {
                out.push(vals(&kv.keys_t));
                out.push(vals(&kv.values));
            }
            StageText::Nothing => {}
        }
    }
    out
}

/// Everything the two-step toy episode returns, and the text parts.
fn run(model: &NavModel, cfg: &NavModelConfig, threads: usize) -> (Vec<Vec<f32>>, bool) {
    let device = Device::flex();
    pool(threads).install(|| {
        let on = Par::for_weights(model.global_pos.weight.val()).side_by_side();
        let (text, steps) = toy_episode(cfg, 7, 6, 2, 3);
        let mut state = model.begin_episode(&text, &device).unwrap();
        let mut out = text_parts(&state);
        for (pano, map) in &steps {
            let o = model.step(&mut state, pano, map).unwrap();
            out.push(vals(&o.fused));
            out.push(vals(&o.global));
            out.push(vals(&o.local));
            out.push(vals(&o.local_tokens));
            out.push(vals(o.objects.as_ref().unwrap()));
        }
        (out, on)
    })
}

#[test]
fn steps_side_by_side_equal_steps_in_order() {
    for cfg in [
        NavModelConfig {
            og_head: true,
            ..NavModelConfig::tiny()
        },
        // DUET's ghosts wait for the current node's encoding.
        NavModelConfig {
            og_head: true,
            ghost: GhostMode::MeanEncoded,
            ..NavModelConfig::tiny().replace_stage(Stage::Cs3, Stage::CrossModal)
        },
    ] {
        let model = cfg.init(&Device::flex());
        let (serial, off) = run(&model, &cfg, 1);
        let (side, on) = run(&model, &cfg, 2);
        assert!(!off && on, "one thread runs in order, two side by side");
        assert_eq!(serial, side, "bit for bit");
    }
}

/// The paper-sized step: big enough that its projections go to both
/// threads in column blocks (`par::share_blocks`) besides the halves.
#[test]
fn paper_sized_step_side_by_side_equals_step_in_order() {
    let cfg = bench::bench_config();
    let device = Device::flex();
    let model = cfg.init(&device);
    let inp = bench::nav_inputs(&cfg, 1);
    let step = |threads| {
        pool(threads).install(|| {
            let mut state = bench::nav_state(&model, &inp, &device);
            let o = model.step(&mut state, &inp.pano, &inp.map).unwrap();
            let mut out = text_parts(&state);
            out.extend([vals(&o.fused), vals(&o.global), vals(&o.local)]);
            out
        })
    };
    assert_eq!(step(1), step(2), "bit for bit");
}

#[test]
fn text_batch_split_over_threads_equals_one_pass() {
    let cfg = NavModelConfig::tiny();
    let device = Device::flex();
    let model = cfg.init(&device);
    // 5 rows of different lengths: an uneven split, padding in both halves.
    let (b, l) = (5, 9);
    let lens = [9, 3, 6, 1, 8];
    let ids: Vec<i64> = (0..b * l)
        .map(|i| (i as i64 * 7 + 3) % cfg.vocab as i64)
        .collect();
    let mask: Vec<bool> = (0..b * l).map(|i| i % l < lens[i / l]).collect();
    let text = TextBatch {
        batch: b,
        len: l,
        ids,
        mask,
    };
    let encode = |threads| {
        pool(threads).install(|| text_parts(&model.begin_episode(&text, &device).unwrap()))
    };
    let (one, two) = (encode(1), encode(2));
    assert_eq!(one.len(), two.len());
    for (a, b) in one.iter().zip(&two) {
        let diff = max_abs_diff(a, b);
        assert!(diff <= 1e-6, "text parts differ by {diff}");
    }
}
