use burn::prelude::*;
use burn::optim::{AdamWConfig, GradientsParams};
use cosmo::config::NavModelConfig;
use cosmo::inputs::*;
use std::time::Instant;

#[test]
fn probe() {
    let dev = Device::default().autodiff();
    for (name, cfg) in [("cosmo", NavModelConfig { hidden: 64, heads: 4, ffn: 128, vocab: 200, max_positions: 64, text_layers: 1, feat_dim: 32, node_layers: 1, ssm_state: 8, max_steps: 20, dropout: 0.0, ..NavModelConfig::cosmo() }),
        ("duet", NavModelConfig { hidden: 64, heads: 4, ffn: 128, vocab: 200, max_positions: 64, text_layers: 1, feat_dim: 32, node_layers: 1, max_steps: 20, dropout: 0.0, ..NavModelConfig::duet() })] {
    let mut model = cfg.init(&dev);
    let mut opt = AdamWConfig::new().init();
    let (b, l, v, f) = (8usize, 30usize, 36usize, 32usize);
    for it in 0..3 {
        let t0 = Instant::now();
        let text = TextBatch { batch: b, len: l, ids: (0..b*l).map(|i| (i % 200) as i64).collect(), mask: vec![true; b*l] };
        let mut st = model.begin_episode(&text, &dev).unwrap();
        let mut loss: Option<Tensor<1>> = None;
        for s in 0..6usize {
            let pano = PanoBatch { batch: b, tokens: v, feat_dim: f, feats: vec![0.1; b*v*f], loc: vec![0.5; b*v*7],
                nav_types: (0..b*v).map(|i| if i % v < 3 { 1 } else { 0 }).collect(), mask: vec![true; b*v],
                cand_map_token: (0..b*v).map(|i| if i % v < 3 { (s + 2 + i % v) as i64 } else { -1 }).collect(), local_pos: vec![0.1; b*(v+1)*14] };
            // map: stop, visited 0..s, current s, ghosts
            let g = 1 + (s+1) + 3;
            let mut kinds = vec![]; let mut ids = vec![]; let mut obs = vec![];
            for _r in 0..b {
                kinds.push(NodeKind::Stop); ids.push(-1); obs.push(vec![]);
                for k in 0..s { kinds.push(NodeKind::Visited); ids.push(k as i64); obs.push(vec![]); }
                kinds.push(NodeKind::Current); ids.push(s as i64); obs.push(vec![]);
                for k in 0..3 { kinds.push(NodeKind::Ghost); ids.push(100 + (s*3 + k) as i64); obs.push(vec![(s as i64, k)]); }
            }
            let map = MapBatch { batch: b, tokens: g, kinds, node_ids: ids, ghost_observers: obs, pos: vec![0.1; b*g*7],
                step_ids: vec![1; b*g], dist: vec![0.1; b*g*g] };
            let out = model.step(&mut st, &pano, &map).unwrap();
            let target = Tensor::<1, Int>::from_data(TensorData::new(vec![0i64; b], [b]), &dev);
            let lp = burn::tensor::activation::log_softmax(out.fused, 1);
            let nll = lp.gather(1, target.reshape([b, 1])).mean().neg();
            loss = Some(match loss { None => nll, Some(x) => x + nll });
        }
        let t1 = Instant::now();
        let grads = loss.unwrap().backward();
        let grads = GradientsParams::from_grads(grads, &model);
        model = opt.step(1e-4, model, grads);
        println!("{name} iter {it}: fwd {:?} total {:?}", t1 - t0, t0.elapsed());
    }
    }
}
