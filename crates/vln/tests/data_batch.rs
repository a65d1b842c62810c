//! Step inputs built from real environment observations on the fixture
//! scan, checked against the layout rules recomputed here from the
//! observations themselves. The fixture stores each view's index in feature
//! column 0, so a token's feature says which view it is.

use std::path::{Path, PathBuf};

use vln::annotations::{load_split, Task};
use vln::batch::{
    step_inputs, text_batch, EpisodeMemory, NodeKind, PanoOrder, PanoRow, StepInputs, VpObjects,
};
use vln::env::{Episode, EpisodeSpec};
use vln::expert::Action;
use vln::features::{ObjectFeatureStore, ViewFeatureStore, FEAT_DIM};
use vln::graph::Connectivity;

fn dataset() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/annotations/dataset")
}

fn episodes(n: usize) -> (Connectivity, Vec<Episode>) {
    let dir = dataset();
    let conn = Connectivity::new(dir.join("connectivity")).unwrap();
    // The _enc file needs no tokenizer.
    let r2r = load_split(&dir, Task::R2r, "train", None, None).unwrap();
    let eps = r2r.items[..n]
        .iter()
        .map(|it| {
            let spec = EpisodeSpec {
                instr_id: it.instr_id.clone(),
                scan: it.scan.clone(),
                start: it.path[0].clone(),
                heading: it.heading,
                path: it.path.clone(),
                goals: it.goals.clone(),
            };
            Episode::new(&conn, spec).unwrap()
        })
        .collect();
    (conn, eps)
}

/// Each episode's current features: the fixture's views and objects.
fn features(eps: &[Episode]) -> Vec<(Vec<f32>, VpObjects)> {
    let views = ViewFeatureStore::open(dataset().join("features/views.hdf5")).unwrap();
    let objects = ObjectFeatureStore::open(dataset().join("features/objects.hdf5")).unwrap();
    eps.iter()
        .map(|e| {
            let vp = e.observe().viewpoint;
            let o = objects.get(&e.spec.scan, vp).unwrap();
            let objs = VpObjects {
                feats: o.feats.clone(),
                directions: o.directions.clone(),
                sizes: o.sizes.clone(),
                obj_ids: o.obj_ids.clone(),
            };
            (views.get(&e.spec.scan, vp).unwrap().feats.clone(), objs)
        })
        .collect()
}

fn build(
    order: PanoOrder,
    eps: &[Episode],
    memory: &mut [EpisodeMemory],
    step: usize,
    max_step_id: usize,
) -> StepInputs {
    let feats = features(eps);
    let obs: Vec<_> = eps.iter().map(Episode::observe).collect();
    let rows: Vec<PanoRow<'_>> = feats
        .iter()
        .map(|(v, o)| PanoRow {
            views: v,
            objects: Some(o),
        })
        .collect();
    let inputs = step_inputs(order, &obs, &rows, FEAT_DIM, memory, step, max_step_id).unwrap();
    inputs.pano.validate().unwrap();
    inputs.map.validate().unwrap();
    inputs
}

/// Six episodes, the last three one expert step in, so headings differ.
fn stepped_episodes() -> Vec<Episode> {
    let (_conn, mut eps) = episodes(6);
    for e in eps.iter_mut().skip(3) {
        if let a @ Action::MoveTo(_) = e.expert() {
            e.step(a).unwrap();
        }
    }
    eps
}

/// The nearest candidate of each view that has one.
fn nearest_candidates(e: &Episode) -> Vec<Option<usize>> {
    let obs = e.observe();
    (0..36)
        .map(|view| {
            obs.candidates
                .iter()
                .filter(|c| c.view_index == view)
                .min_by(|a, b| a.distance.total_cmp(&b.distance))
                .map(|c| c.viewpoint)
        })
        .collect()
}

fn close(a: f32, b: f64) -> bool {
    (a as f64 - b).abs() < 1e-6
}

#[test]
fn text_batch_pads_and_masks() {
    let b = text_batch(&[&[101, 7, 102], &[101, 102]], 0);
    assert_eq!((b.batch, b.len), (2, 3));
    assert_eq!(b.ids, [101, 7, 102, 101, 102, 0]);
    assert_eq!(b.mask, [true, true, true, true, true, false]);
    b.validate().unwrap();
}

#[test]
fn view_order_puts_view_t_at_token_t_then_the_objects() {
    let eps = stepped_episodes();
    let mut memory = vec![EpisodeMemory::default(); eps.len()];
    let inp = build(PanoOrder::Views, &eps, &mut memory, 1, 10);
    let (p, f) = (&inp.pano, FEAT_DIM);
    let feats = features(&eps);
    let n_obj = feats.iter().map(|(_, o)| o.len()).max().unwrap();
    assert!(n_obj > 0, "the fixture has objects");
    let v = 36 + n_obj;
    assert_eq!((p.batch, p.tokens, p.feat_dim), (eps.len(), v, f));
    for (r, e) in eps.iter().enumerate() {
        let obs = e.observe();
        let pos = obs.map.position_features(obs.heading, obs.elevation);
        let near = nearest_candidates(e);
        assert!(near.iter().any(Option::is_some));
        let cur = obs.map.current();
        assert!((0..36).all(|view| memory[r].token_of(cur, view) == view));
        for t in 0..36 {
            let i = r * v + t;
            assert_eq!(p.feats[i * f], t as f32, "token {t} is view {t}");
            assert!(p.mask[i]);
            let h = (t % 12) as f64 * 30f64.to_radians() - obs.heading;
            let el = (t / 12) as f64 * 30f64.to_radians() - 30f64.to_radians() - obs.elevation;
            let l = &p.loc[i * 7..i * 7 + 7];
            assert!(close(l[0], h.sin()) && close(l[1], h.cos()), "view {t}");
            assert!(close(l[2], el.sin()) && close(l[3], el.cos()), "view {t}");
            assert_eq!(&l[4..], &[1.0; 3]);
            let lp = &p.local_pos[(r * (v + 1) + 1 + t) * 14..(r * (v + 1) + 2 + t) * 14];
            assert_eq!(&lp[..7], &pos[0]);
            match near[t] {
                Some(vp) => {
                    let node = obs.map.node_of(vp).unwrap();
                    assert_eq!((p.nav_types[i], p.cand_map_token[i]), (1, 1 + node as i64));
                    assert_eq!(&lp[7..], &pos[node]);
                }
                None => {
                    assert_eq!((p.nav_types[i], p.cand_map_token[i]), (0, -1));
                    assert_eq!(&lp[7..], &[0.0; 7]);
                }
            }
        }
        let o = &feats[r].1;
        for j in 0..v - 36 {
            let i = r * v + 36 + j;
            assert_eq!(p.mask[i], j < o.len());
            if j < o.len() {
                assert_eq!(p.nav_types[i], 2);
                assert_eq!(p.feats[i * f..(i + 1) * f], o.feats[j * f..(j + 1) * f]);
                let [w, h] = o.sizes[j];
                assert_eq!(
                    &p.loc[i * 7 + 4..i * 7 + 7],
                    &[h / 480.0, w / 640.0, h * w / (480.0 * 640.0)]
                );
            } else {
                assert!(p.feats[i * f..(i + 1) * f].iter().all(|&x| x == 0.0));
            }
        }
    }
}

#[test]
fn candidates_first_is_the_view_order_permuted() {
    let eps = stepped_episodes();
    let mut m1 = vec![EpisodeMemory::default(); eps.len()];
    let mut m2 = m1.clone();
    let a = build(PanoOrder::Views, &eps, &mut m1, 1, 10);
    let b = build(PanoOrder::CandidatesFirst, &eps, &mut m2, 1, 10);
    let (pa, pb, f, v) = (&a.pano, &b.pano, FEAT_DIM, a.pano.tokens);
    assert_eq!(pb.tokens, v);
    for (r, e) in eps.iter().enumerate() {
        let near = nearest_candidates(e);
        let cands: Vec<usize> = (0..36).filter(|&x| near[x].is_some()).collect();
        let others: Vec<usize> = (0..36).filter(|&x| near[x].is_none()).collect();
        let layout: Vec<usize> = cands.iter().chain(&others).copied().collect();
        for (t, &view) in layout.iter().enumerate() {
            let (i, k) = (r * v + t, r * v + view);
            assert_eq!(pb.feats[i * f], view as f32, "row {r} token {t}");
            assert_eq!(m2[r].token_of(e.map().current(), view), t);
            assert_eq!(pb.feats[i * f..(i + 1) * f], pa.feats[k * f..(k + 1) * f]);
            assert_eq!(pb.loc[i * 7..(i + 1) * 7], pa.loc[k * 7..(k + 1) * 7]);
            assert_eq!(pb.nav_types[i], pa.nav_types[k]);
            assert_eq!(pb.nav_types[i], (t < cands.len()) as i64);
            assert_eq!(pb.cand_map_token[i], pa.cand_map_token[k]);
            let row = |p: &vln::batch::PanoBatch, t: usize| {
                p.local_pos[(r * (v + 1) + 1 + t) * 14..(r * (v + 1) + 2 + t) * 14].to_vec()
            };
            assert_eq!(row(pb, t), row(pa, view));
        }
        // Objects and padding keep their places.
        let tail = |p: &vln::batch::PanoBatch| p.feats[(r * v + 36) * f..(r + 1) * v * f].to_vec();
        assert_eq!(tail(pb), tail(pa));
    }
    // The map differs only in where ghosts find their observers' views
    // (checked here for ghosts seen from the current node; the memory of
    // earlier steps is the next test's).
    let (ma, mb) = (&a.map, &b.map);
    assert_eq!(
        (&ma.kinds, &ma.node_ids, &ma.pos),
        (&mb.kinds, &mb.node_ids, &mb.pos)
    );
    assert_eq!((&ma.step_ids, &ma.dist), (&mb.step_ids, &mb.dist));
    let mut checked = 0;
    for (i, obs) in ma.ghost_observers.iter().enumerate() {
        let r = i / ma.tokens;
        let current = eps[r].map().current() as i64;
        for (&(id, view), &(id_b, tok)) in obs.iter().zip(&mb.ghost_observers[i]) {
            assert_eq!(id, id_b);
            if id == current {
                assert_eq!(tok, m2[r].token_of(current as usize, view));
                checked += 1;
            }
        }
    }
    assert!(checked > 0);
}

#[test]
fn map_tokens_follow_the_map_and_ghosts_name_their_observers_tokens() {
    let (_conn, mut eps) = episodes(3);
    let max_step_id = 2;
    let mut memory = vec![EpisodeMemory::default(); eps.len()];
    // Per row: the step at which each map node was last current, and the
    // pano of every step, recorded here independently of the builder.
    let mut last_current: Vec<Vec<usize>> = vec![Vec::new(); eps.len()];
    let mut panos = Vec::new();
    for step in 1..=4 {
        for (r, e) in eps.iter().enumerate() {
            let cur = e.map().current();
            last_current[r].resize(e.map().len().max(cur + 1), 0);
            last_current[r][cur] = step;
        }
        let inp = build(
            PanoOrder::CandidatesFirst,
            &eps,
            &mut memory,
            step,
            max_step_id,
        );
        let (m, g) = (&inp.map, inp.map.tokens);
        assert_eq!(g, 1 + eps.iter().map(|e| e.map().len()).max().unwrap());
        for (r, e) in eps.iter().enumerate() {
            let tm = e.map();
            let obs = e.observe();
            let pos = tm.position_features(obs.heading, obs.elevation);
            assert_eq!(m.kinds[r * g], NodeKind::Stop);
            for k in 0..tm.len() {
                let t = r * g + 1 + k;
                let node = tm.node(k);
                let kind = if k == tm.current() {
                    NodeKind::Current
                } else if node.visited {
                    NodeKind::Visited
                } else {
                    NodeKind::Ghost
                };
                assert_eq!((m.kinds[t], m.node_ids[t]), (kind, k as i64));
                assert_eq!(m.pos[t * 7..t * 7 + 7], pos[k]);
                let want_step = if node.visited {
                    last_current[r][k].min(max_step_id)
                } else {
                    0
                };
                assert_eq!(m.step_ids[t], want_step as i64, "row {r} node {k}");
                for u in 0..tm.len() {
                    let d = tm.distance(k, u);
                    let want = if d.is_finite() { d / 30.0 } else { 1.0 };
                    assert!(close(m.dist[t * g + 1 + u], want), "{k} -> {u}");
                }
                // Each observer's token, in the pano of the step at which it
                // was last current, is the view that saw this ghost.
                let observers = &m.ghost_observers[t];
                if node.visited {
                    assert!(observers.is_empty());
                    continue;
                }
                assert_eq!(observers.len(), node.seen_from.len());
                for (&(id, tok), &(n, view)) in observers.iter().zip(&node.seen_from) {
                    assert_eq!(id, n as i64);
                    let then: &StepInputs = if last_current[r][n] == step {
                        &inp
                    } else {
                        &panos[last_current[r][n] - 1]
                    };
                    let v = then.pano.tokens;
                    assert_eq!(then.pano.feats[(r * v + tok) * FEAT_DIM], view as f32);
                }
            }
            for t in 1 + tm.len()..g {
                assert_eq!(m.kinds[r * g + t], NodeKind::Pad);
            }
        }
        panos.push(inp);
        for e in eps.iter_mut() {
            if let a @ Action::MoveTo(_) = e.expert() {
                e.step(a).unwrap();
            }
        }
    }
    assert!(
        eps.iter().any(|e| e.map().ghosts().count() > 0),
        "the walk must leave ghosts to check"
    );
}
