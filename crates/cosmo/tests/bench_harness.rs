//! The bench harness measures what it claims: every repeat of a navigation
//! step starts from the same fresh episode (caches do not grow), the training
//! episode is a valid 6-step walk whose expert targets are selectable, and
//! the export holds every parameter and the outputs it was computed from.

use std::cell::Cell;

use burn::module::Module;
use burn::prelude::*;
use cosmo::bench::{self, TRAIN_STEPS};
use cosmo::config::NavModelConfig;
use cosmo::ops::MASKED;
use vln::batch::NodeKind;

/// Tiny widths, but room for the probe's 40 tokens.
fn cfg() -> NavModelConfig {
    NavModelConfig {
        max_positions: 64,
        ..NavModelConfig::tiny()
    }
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

#[test]
fn median_gives_every_repeat_its_own_fresh_setup() {
    let made = Cell::new(0);
    let mut seen = Vec::new();
    let ms = bench::median_ms(
        5,
        || {
            made.set(made.get() + 1);
            made.get()
        },
        |s| seen.push(s),
    );
    assert_eq!(
        seen,
        vec![1, 2, 3, 4, 5, 6],
        "one warm-up plus 5 repeats, each on its own setup"
    );
    assert!(ms >= 0.0 && ms.is_finite());
}

#[test]
fn fresh_states_give_identical_steps_with_each_rows_history() {
    let c = cfg();
    let device = Device::flex();
    let model = c.init(&device);
    for b in [1, 3] {
        let inp = bench::nav_inputs(&c, b);
        let mut s1 = bench::nav_state(&model, &inp, &device);
        let mut s2 = bench::nav_state(&model, &inp, &device);
        let o1 = host(model.step(&mut s1, &inp.pano, &inp.map).unwrap().fused);
        let o2 = host(model.step(&mut s2, &inp.pano, &inp.map).unwrap().fused);
        assert_eq!(o1, o2);
        assert_eq!(o1.len(), b * inp.map.tokens);
        // Every row sees its own cached history (5 visited nodes besides the current one).
        for r in 0..b {
            for id in 1..6 {
                assert!(s1.has_node(r, id), "row {r} node {id}");
            }
        }
    }
}

#[test]
fn training_episode_is_a_valid_walk_with_selectable_targets() {
    let c = cfg();
    let device = Device::flex();
    let model = c.init(&device);
    let ep = bench::train_episode(&c, 2);
    assert_eq!(ep.steps.len(), TRAIN_STEPS);
    let outs = model.forward_episode(&ep.text, &ep.steps, &device).unwrap();
    for (k, ((_, map), (out, tgt))) in ep
        .steps
        .iter()
        .zip(outs.iter().zip(&ep.targets))
        .enumerate()
    {
        let g = map.tokens;
        let fused = host(out.fused.clone());
        for (r, t) in tgt.iter().enumerate() {
            let t = *t as usize;
            let kind = map.kinds[r * g + t];
            let want = if k + 1 < TRAIN_STEPS {
                NodeKind::Ghost
            } else {
                NodeKind::Stop
            };
            assert_eq!(kind, want, "step {k} row {r}");
            assert!(fused[r * g + t] > MASKED / 2.0, "target must be selectable");
            assert!(fused[r * g + t].is_finite());
        }
    }
    let loss = host(bench::episode_loss(&model, &ep, &device))[0];
    assert!(loss.is_finite() && loss > 0.0, "loss {loss}");
}

#[test]
fn export_holds_every_parameter_and_its_own_outputs() {
    let c = cfg();
    let dir = std::env::temp_dir().join(format!("cosmo_bench_export_{}", std::process::id()));
    bench::export(&dir, &c).unwrap();
    let bytes = std::fs::read(dir.join("weights.safetensors")).unwrap();
    // safetensors: u64 header length, then a JSON header of name -> {shape, ..}.
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let elems: usize = header
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| *k != "__metadata__")
        .map(|(_, v)| {
            v["shape"]
                .as_array()
                .unwrap()
                .iter()
                .map(|d| d.as_u64().unwrap() as usize)
                .product::<usize>()
        })
        .sum();
    assert_eq!(elems, c.init(&Device::flex()).num_params());
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("reference.json")).unwrap())
            .unwrap();
    let inputs: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("inputs.json")).unwrap()).unwrap();
    let g = inputs["nav"]["b8"]["map"]["tokens"].as_u64().unwrap() as usize;
    assert_eq!(r["nav_b8"]["fused"].as_array().unwrap().len(), 8 * g);
    assert!(r["train_b8"]["loss"].as_f64().unwrap().is_finite());
    for name in bench::GRAD_PARAMS {
        let grad = r["train_b8"]["grads"][name].as_array().unwrap();
        assert!(
            grad.iter().any(|x| x.as_f64().unwrap() != 0.0),
            "{name} has a zero gradient"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
