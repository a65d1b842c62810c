//! Batches built from real environment observations on the fixture scan,
//! checked against DUET's layout rules computed independently here.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use vln::annotations::{load_split, Task};
use vln::batch::{
    epoch_batches, epoch_order, map_batch, pano_batch, pano_tokens, text_batch, NAV_CANDIDATE,
    NAV_OBJECT, NAV_OTHER,
};
use vln::env::{Episode, EpisodeSpec};
use vln::expert::Action;
use vln::features::{ObjectFeatureStore, ViewFeatureStore, FEAT_DIM};
use vln::graph::Connectivity;
use vln::loader::Prefetch;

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

#[test]
fn text_batch_pads_and_masks() {
    let b = text_batch(&[&[101, 7, 102], &[101, 102]], 0);
    assert_eq!((b.batch, b.len), (2, 3));
    assert_eq!(b.ids, [101, 7, 102, 101, 102, 0]);
    assert_eq!(b.mask, [true, true, true, true, true, false]);
}

#[test]
fn pano_tokens_follow_duet_order() {
    let (_conn, mut eps) = episodes(6);
    let views = ViewFeatureStore::open(dataset().join("features/views.hdf5")).unwrap();
    let objects = ObjectFeatureStore::open(dataset().join("features/objects.hdf5")).unwrap();
    // Take an expert step in some episodes so headings differ from the start.
    for e in eps.iter_mut().skip(3) {
        let a = e.expert();
        if let Action::MoveTo(_) = a {
            e.step(a).unwrap();
        }
    }
    let mut rows = Vec::new();
    for e in &eps {
        let obs = e.observe();
        let f = views.get(&e.spec.scan, obs.viewpoint).unwrap();
        let o = objects.get(&e.spec.scan, obs.viewpoint).unwrap();
        let t = pano_tokens(&obs, &f, Some(&o));
        let nc = obs.candidates.len();
        let distinct: BTreeSet<usize> = obs.candidates.iter().map(|c| c.view_index).collect();
        assert!(nc > 0);
        assert_eq!(t.len(), nc + (36 - distinct.len()) + o.len());
        // Candidates first, in candidate order, with their exact direction.
        for (k, c) in obs.candidates.iter().enumerate() {
            assert_eq!(t.nav_types[k], NAV_CANDIDATE);
            assert_eq!(t.view_ix[k], c.view_index as i64);
            assert_eq!(t.cand_vps[k], c.viewpoint);
            // The fixture stores the view index in feature column 0.
            assert_eq!(t.feats[k * FEAT_DIM], c.view_index as f32);
            let dh = c.heading - obs.heading;
            let want = [
                dh.sin() as f32,
                dh.cos() as f32,
                c.elevation.sin() as f32,
                c.elevation.cos() as f32,
                1.0,
                1.0,
                1.0,
            ];
            assert_eq!(t.loc[k], want);
        }
        // Then every unused view once, ascending.
        let others: Vec<i64> = (0..36)
            .filter(|ix| !distinct.contains(ix))
            .map(|ix| ix as i64)
            .collect();
        assert_eq!(&t.view_ix[nc..nc + others.len()], &others[..]);
        for (k, &ix) in others.iter().enumerate() {
            let tok = nc + k;
            assert_eq!(t.nav_types[tok], NAV_OTHER);
            assert_eq!(t.feats[tok * FEAT_DIM], ix as f32);
            let h = (ix % 12) as f64 * 30f64.to_radians() - obs.heading;
            let el = (ix / 12) as f64 * 30f64.to_radians() - 30f64.to_radians();
            let l = t.loc[tok];
            assert!(
                (l[0] - h.sin() as f32).abs() < 1e-6 && (l[1] - h.cos() as f32).abs() < 1e-6,
                "view {ix}"
            );
            assert!(
                (l[2] - el.sin() as f32).abs() < 1e-6 && (l[3] - el.cos() as f32).abs() < 1e-6,
                "view {ix}"
            );
        }
        // Then the objects with their box features.
        for i in 0..o.len() {
            let tok = nc + others.len() + i;
            assert_eq!(t.nav_types[tok], NAV_OBJECT);
            let [w, h] = o.sizes[i];
            assert_eq!(
                &t.loc[tok][4..],
                &[h / 480.0, w / 640.0, h * w / (480.0 * 640.0)]
            );
        }
        assert_eq!(t.obj_ids, o.obj_ids);
        rows.push(t);
    }
    let b = pano_batch(&rows);
    let n = rows.iter().map(|r| r.len()).max().unwrap();
    assert_eq!((b.batch, b.tokens), (rows.len(), n));
    for (r, t) in rows.iter().enumerate() {
        for k in 0..n {
            let i = r * n + k;
            assert_eq!(b.mask[i], k < t.len());
            if k < t.len() {
                assert_eq!(
                    b.feats[i * FEAT_DIM..(i + 1) * FEAT_DIM],
                    t.feats[k * FEAT_DIM..(k + 1) * FEAT_DIM]
                );
                assert_eq!(b.loc[i * 7..(i + 1) * 7], t.loc[k]);
                assert_eq!(b.nav_types[i], t.nav_types[k]);
            } else {
                assert!(b.feats[i * FEAT_DIM..(i + 1) * FEAT_DIM]
                    .iter()
                    .all(|&v| v == 0.0));
            }
        }
    }
}

#[test]
fn map_batch_puts_stop_then_visited_then_ghosts() {
    let (_conn, mut eps) = episodes(4);
    for e in eps.iter_mut().take(2) {
        for _ in 0..2 {
            if let a @ Action::MoveTo(_) = e.expert() {
                e.step(a).unwrap();
            }
        }
    }
    let maps: Vec<_> = eps.iter().map(|e| e.map()).collect();
    let dirs: Vec<_> = eps
        .iter()
        .map(|e| (e.observe().heading, e.observe().elevation))
        .collect();
    let b = map_batch(&maps, &dirs);
    assert_eq!(b.tokens, 1 + maps.iter().map(|m| m.len()).max().unwrap());
    for (r, m) in maps.iter().enumerate() {
        let n = b.tokens;
        let row = |k: usize| r * n + k;
        assert!(b.mask[row(0)] && b.nodes[row(0)].is_none() && b.step_ids[row(0)] == 0);
        let nodes: Vec<usize> = (1..=m.len()).map(|k| b.nodes[row(k)].unwrap()).collect();
        let nv = m.nodes().iter().filter(|x| x.visited).count();
        assert!(nodes[..nv].iter().all(|&i| m.node(i).visited));
        assert!(nodes[nv..].iter().all(|&i| !m.node(i).visited));
        assert_eq!(nodes.iter().collect::<BTreeSet<_>>().len(), m.len());
        let pos = m.position_features(dirs[r].0, dirs[r].1);
        for (t, &i) in nodes.iter().enumerate() {
            assert_eq!(b.pos[row(t + 1) * 7..row(t + 1) * 7 + 7], pos[i]);
            assert_eq!(
                b.step_ids[row(t + 1)],
                if m.node(i).visited {
                    m.node(i).step as i64
                } else {
                    0
                }
            );
            for (u, &j) in nodes.iter().enumerate() {
                assert_eq!(b.dist[row(t + 1) * n + u + 1], m.distance(i, j) as f32);
            }
            assert_eq!(b.dist[row(0) * n + t + 1], 0.0);
        }
        for k in m.len() + 1..n {
            assert!(!b.mask[row(k)]);
        }
    }
}

#[test]
fn seeded_shuffling_is_a_reproducible_permutation() {
    let a = epoch_order(1000, 7, 0);
    assert_eq!(a, epoch_order(1000, 7, 0));
    assert_ne!(a, epoch_order(1000, 7, 1));
    assert_ne!(a, epoch_order(1000, 8, 0));
    let mut s = a.clone();
    s.sort();
    assert_eq!(s, (0..1000).collect::<Vec<_>>());
    // Pinned by an independent Python transcription of SplitMix64 +
    // Fisher-Yates: the order must not drift with dependency versions.
    assert_eq!(epoch_order(10, 42, 3), [9, 7, 2, 6, 4, 0, 1, 8, 5, 3]);
    assert_eq!(epoch_order(10, 0, 0), [4, 9, 2, 5, 1, 7, 6, 0, 3, 8]);
    let batches = epoch_batches(10, 4, 1, 0, false);
    assert_eq!(batches.iter().map(Vec::len).collect::<Vec<_>>(), [4, 4, 2]);
    assert_eq!(batches.concat(), epoch_order(10, 1, 0));
    assert_eq!(epoch_batches(10, 4, 1, 0, true).len(), 2);
}

#[test]
fn prefetch_yields_everything_in_order_and_stops_when_dropped() {
    let got: Vec<u32> = Prefetch::spawn(3, 0..100u32).collect();
    assert_eq!(got, (0..100).collect::<Vec<_>>());

    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;
    let produced = Arc::new(AtomicUsize::new(0));
    let p2 = produced.clone();
    let mut it = Prefetch::spawn(
        2,
        (0..1_000_000usize).inspect(move |_| {
            p2.fetch_add(1, Ordering::SeqCst);
        }),
    );
    assert_eq!(it.next(), Some(0));
    std::thread::sleep(std::time::Duration::from_millis(50));
    // Bounded: queue depth + the item in hand + the one blocked in send.
    assert!(
        produced.load(Ordering::SeqCst) <= 4,
        "{}",
        produced.load(Ordering::SeqCst)
    );
    drop(it); // joins the producer; must not hang
    assert!(produced.load(Ordering::SeqCst) <= 5);
}
