//! DUET's fusion and backtracking rule, checked entry by entry against the
//! weighted global and local scores the step also returns.

use burn::prelude::*;
use cosmo::config::NavModelConfig;
use cosmo::ops::MASKED;
use cosmo::probe::toy_episode;

fn vals(t: Tensor<2>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn fused_scores_follow_the_backtracking_rule() {
    let cfg = NavModelConfig::tiny();
    let device = Device::flex();
    let model = cfg.init(&device);
    let (text, mut steps) = toy_episode(&cfg, 6, 5, 0, 4);
    // Step 2 at node 1: view 0 -> visited node 0 (token 1), view 2 -> ghost
    // token 3; make view 4 a plain view, so ghost token 4 is not a candidate.
    let pano = &mut steps[1].0;
    pano.nav_types[4] = 0;
    pano.cand_map_token[4] = -1;
    pano.local_pos[5 * 14 + 7..6 * 14]
        .iter_mut()
        .for_each(|x| *x = 0.0);
    let outs = model.forward_episode(&text, &steps, &device).unwrap();
    let o = &outs[1];
    let (f, g, l) = (
        vals(o.fused.clone()),
        vals(o.global.clone()),
        vals(o.local.clone()),
    );
    let close = |a: f32, b: f32| (a - b).abs() < 1e-5;
    assert!(close(f[0], g[0] + l[0]), "stop: global + local");
    assert_eq!(
        (f[1], f[2]),
        (MASKED, MASKED),
        "visited and current nodes are not actions"
    );
    assert!(
        close(f[3], g[3] + l[1 + 2]),
        "candidate ghost: its own view's local score"
    );
    assert!(
        close(f[4], g[4] + l[1]),
        "non-candidate ghost: the visited candidate's local score"
    );
    // Local scores exist only for stop and candidate views.
    let local_valid: Vec<bool> = l.iter().map(|x| *x != MASKED).collect();
    assert_eq!(local_valid, vec![true, true, false, true, false, false]);
    let mask: Vec<bool> = o
        .fused_mask
        .clone()
        .into_data()
        .try_to_vec::<bool>()
        .unwrap();
    assert_eq!(mask, vec![true, false, false, true, true]);
    // Step 1 has no visited candidate: ghosts take their own candidate view.
    let (f, g, l) = (
        vals(outs[0].fused.clone()),
        vals(outs[0].global.clone()),
        vals(outs[0].local.clone()),
    );
    assert!(close(f[2], g[2] + l[1 + 1]) && close(f[3], g[3] + l[1 + 3]));
}
