//! The generated world against independent checks: graph statistics, path
//! shapes, instruction geometry and grounding, split hygiene, features.

use std::collections::HashSet;

use vln::synth::house::{hdist, heading_to};
use vln::synth::language::{mentions, resolve_r2r, resolve_reverie, Mention};
use vln::synth::objects::{CATEGORIES, ROOM_KINDS};
use vln::synth::paths::{dijkstra, obj2vps};
use vln::synth::render::{seen_objects, wrap};
use vln::synth::{generate, Split, SynthConfig, SynthWorld};

fn small(seed: u64) -> SynthWorld {
    generate(&SynthConfig {
        seed,
        houses: 12,
        feature_dim: 96,
        logit_dim: 200,
        train_paths: 12,
        val_seen_paths: 2,
        unseen_paths: 12,
        ..SynthConfig::default()
    })
}

#[test]
fn same_seed_same_world_other_seed_other_world() {
    let (a, b, c) = (small(7), small(7), small(8));
    let key = |w: &SynthWorld| -> Vec<String> {
        w.r2r
            .iter()
            .map(|i| {
                format!(
                    "{}:{:?}:{}:{:?}",
                    w.houses[i.house].scan, i.path, i.heading, i.instructions
                )
            })
            .collect()
    };
    assert_eq!(key(&a), key(&b));
    assert_ne!(key(&a), key(&c));
    assert_eq!(a.view_features(3, 2), b.view_features(3, 2));
    assert_ne!(a.view_features(3, 2), c.view_features(3, 2));
    assert_eq!(a.reverie.len(), b.reverie.len());
}

#[test]
fn graphs_look_like_r2r() {
    let w = small(1);
    let (mut deg, mut nodes, mut len, mut edges) = (0usize, 0usize, 0.0, 0usize);
    for h in &w.houses {
        let (d, _) = dijkstra(h, 0);
        assert!(
            d.iter().all(|x| x.is_finite()),
            "{} is not connected",
            h.scan
        );
        for i in 0..h.n() {
            assert!(!h.adj[i].contains(&i));
            for &j in &h.adj[i] {
                assert!(h.adj[j].contains(&i), "edges are undirected");
                if j > i {
                    len += h.edge_len(i, j);
                    edges += 1;
                }
            }
            deg += h.adj[i].len();
        }
        nodes += h.n();
        // Every viewpoint lies inside its room's rectangle.
        for v in &h.viewpoints {
            let r = &h.rooms[v.room];
            assert!(
                r.contains(v.pos[0], v.pos[1]),
                "{} outside its {:?}",
                v.id,
                r.kind
            );
        }
        for o in &h.objects {
            assert!(CATEGORIES[o.category].rooms.contains(&h.rooms[o.room].kind));
        }
    }
    let (deg, len) = (deg as f64 / nodes as f64, len / edges as f64);
    // R2R: average degree 4.06, edges 2.27 m.
    assert!((3.2..=4.8).contains(&deg), "average degree {deg}");
    assert!((1.9..=2.6).contains(&len), "mean edge {len}");
}

#[test]
fn splits_hold_out_houses() {
    let w = small(2);
    let scans = |s: Split| -> HashSet<usize> {
        w.r2r_split(s)
            .chain(w.reverie_split(s))
            .map(|i| i.house)
            .collect()
    };
    let train = scans(Split::Train);
    assert!(scans(Split::ValSeen).is_subset(&train));
    assert!(scans(Split::ValUnseen).is_disjoint(&train));
    assert!(scans(Split::Test).is_disjoint(&train));
    assert!(scans(Split::Test).is_disjoint(&scans(Split::ValUnseen)));
    for s in [Split::Train, Split::ValSeen, Split::ValUnseen, Split::Test] {
        assert!(w.r2r_split(s).count() > 0, "{s:?} empty");
    }
}

/// Augmentation adds pretraining data and changes nothing else: the world
/// without it is a prefix of the world with it, train_aug lies only in
/// training and augmentation houses, and the augmentation houses in no
/// other split.
#[test]
fn augmentation_adds_train_aug_and_leaves_the_rest_as_it_was() {
    let base = small(3);
    let aug = generate(&SynthConfig {
        aug_houses: 4,
        aug_paths: 5,
        ..base.config.clone()
    });
    assert!(base.r2r_split(Split::TrainAug).next().is_none());
    assert_eq!(aug.houses.len(), 16);
    assert_eq!(&aug.house_split[..12], &base.house_split[..]);
    assert!(aug.house_split[12..].iter().all(|s| *s == Split::TrainAug));
    for (a, b) in aug.houses.iter().zip(&base.houses) {
        assert_eq!(a.scan, b.scan);
        assert_eq!(a.adj, b.adj);
    }
    let key = |w: &SynthWorld, s: Split| -> Vec<String> {
        w.r2r_split(s)
            .chain(w.reverie_split(s))
            .map(|i| {
                let at = format!("{}:{}:{:?}", i.path_id, i.house, i.path);
                format!("{at}:{}:{:?}", i.heading, i.instructions)
            })
            .collect()
    };
    for s in [Split::Train, Split::ValSeen, Split::ValUnseen, Split::Test] {
        assert_eq!(key(&aug, s), key(&base, s), "{s:?} changed");
    }
    assert_eq!(aug.view_features(3, 2), base.view_features(3, 2));
    let aug_houses: HashSet<usize> = (12..16).collect();
    let mut per_house = std::collections::HashMap::<usize, usize>::new();
    for it in aug.r2r_split(Split::TrainAug) {
        let hs = aug.house_split[it.house];
        assert!(
            hs == Split::Train || hs == Split::TrainAug,
            "train_aug in a {hs:?} house"
        );
        *per_house.entry(it.house).or_default() += 1;
    }
    assert!(per_house.values().all(|&n| n <= 5), "{per_house:?}");
    assert!(
        aug_houses.iter().all(|h| per_house.contains_key(h)),
        "{per_house:?}"
    );
    assert!(
        per_house.keys().any(|h| !aug_houses.contains(h)),
        "no augmented paths in the training houses"
    );
    for s in [Split::Train, Split::ValSeen, Split::ValUnseen, Split::Test] {
        assert!(aug
            .r2r_split(s)
            .chain(aug.reverie_split(s))
            .all(|i| i.house < 12));
    }
    assert!(aug.reverie_split(Split::TrainAug).count() > 0);
}

fn turn_sign(text: &str) -> Option<f64> {
    // The first turn phrase of the instruction, if it opens with one.
    let t = text.to_lowercase();
    let t = t
        .trim_start_matches("from where you are, ")
        .trim_start_matches("starting here, ")
        .trim_start_matches("okay, ");
    for (p, s) in [
        ("turn left", -1.0),
        ("make a left", -1.0),
        ("take a left", -1.0),
        ("go left", -1.0),
        ("hang a left", -1.0),
    ] {
        if t.starts_with(p) {
            return Some(s);
        }
    }
    for (p, s) in [
        ("turn right", 1.0),
        ("make a right", 1.0),
        ("take a right", 1.0),
        ("go right", 1.0),
        ("hang a right", 1.0),
    ] {
        if t.starts_with(p) {
            return Some(s);
        }
    }
    None
}

#[test]
fn r2r_paths_and_instructions_are_grounded() {
    let w = small(3);
    let mut turns_checked = 0;
    for it in &w.r2r {
        let h = &w.houses[it.house];
        let edges = it.path.len() - 1;
        assert!((4..=6).contains(&edges), "{edges} edges");
        let len: f64 = it.path.windows(2).map(|p| h.edge_len(p[0], p[1])).sum();
        assert!((len - it.distance).abs() < 0.01);
        // Ground truth is a shortest path.
        let (d, _) = dijkstra(h, it.path[0]);
        assert!((d[*it.path.last().unwrap()] - len).abs() < 1e-6);
        assert_eq!(it.instructions.len(), 3);
        let seen: Vec<usize> = it
            .path
            .iter()
            .flat_map(|&v| seen_objects(h, v).into_iter().map(|s| s.obj))
            .collect();
        for ins in &it.instructions {
            let n = ins.split_whitespace().count();
            assert!((10..=60).contains(&n), "{n} words: {ins}");
            assert_eq!(resolve_r2r(h, ins), it.path.last().copied(), "{ins}");
            // Every object named is visible from some viewpoint of the path.
            for m in mentions(ins) {
                if let Mention::Object {
                    category, colour, ..
                } = m
                {
                    assert!(
                        seen.iter().any(|&o| h.objects[o].category == category
                            && colour.is_none_or(|c| h.objects[o].attrs.colour == c)),
                        "{} not visible along the path: {ins}",
                        CATEGORIES[category].name
                    );
                }
            }
            // A leading left/right agrees with the first move's geometry.
            if let Some(sign) = turn_sign(ins) {
                let (a, b) = (h.viewpoints[it.path[0]].pos, h.viewpoints[it.path[1]].pos);
                let rel = wrap(heading_to(a, b) - it.heading).to_degrees();
                assert!(
                    rel * sign > 60.0 && rel.abs() < 150.0,
                    "'{ins}' but the first move turns {rel:.0} deg"
                );
                turns_checked += 1;
            }
        }
    }
    assert!(
        turns_checked > 10,
        "only {turns_checked} leading turns checked"
    );
}

#[test]
fn reverie_targets_are_present_and_named() {
    let w = small(4);
    for h in 0..w.houses.len() {
        let house = &w.houses[h];
        let o2v = obj2vps(house);
        for it in w.reverie.iter().filter(|i| i.house == h) {
            let t = it.target.unwrap();
            let end = *it.path.last().unwrap();
            assert!(
                o2v[t].contains(&end),
                "path does not end where the target is visible"
            );
            assert!(hdist(house.viewpoints[end].pos, house.objects[t].pos) <= 3.0 + 1e-9);
            for ins in &it.instructions {
                let name = CATEGORIES[house.objects[t].category].name;
                assert!(
                    ins.to_lowercase().contains(name),
                    "{ins} does not name {name}"
                );
                let room = house.rooms[house.objects[t].room].kind;
                assert!(
                    room.names().iter().any(|n| ins.to_lowercase().contains(n)),
                    "{ins} does not name the {room:?}"
                );
                assert_eq!(resolve_reverie(house, ins), Some(t), "{ins}");
            }
        }
    }
    assert!(w.reverie.len() > 50);
}

#[test]
fn instruction_phrasing_varies() {
    let w = small(5);
    let all: Vec<&String> = w.r2r.iter().flat_map(|i| &i.instructions).collect();
    let distinct: HashSet<&String> = all.iter().copied().collect();
    assert!(
        distinct.len() * 100 >= all.len() * 95,
        "{} distinct of {}",
        distinct.len(),
        all.len()
    );
    let lens: Vec<usize> = all.iter().map(|s| s.split_whitespace().count()).collect();
    let (lo, hi) = (*lens.iter().min().unwrap(), *lens.iter().max().unwrap());
    assert!(lo <= 14 && hi >= 35, "lengths span only {lo}-{hi}");
    let openers: HashSet<String> = all
        .iter()
        .map(|s| s.split_whitespace().take(2).collect::<Vec<_>>().join(" "))
        .collect();
    assert!(openers.len() >= 15, "{} distinct openings", openers.len());
}

fn cos(a: &[f32], b: &[f32]) -> f32 {
    let d: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    d / (a.iter().map(|x| x * x).sum::<f32>().sqrt() * b.iter().map(|x| x * x).sum::<f32>().sqrt())
}

#[test]
fn adjacent_views_correlate_more_than_opposite_views() {
    let w = small(6);
    let (fd, row) = (
        w.config.feature_dim,
        w.config.feature_dim + w.config.logit_dim,
    );
    let (mut near, mut far, mut n) = (0.0, 0.0, 0);
    for h in 0..w.houses.len() {
        for v in 0..w.houses[h].n().min(6) {
            let f = w.view_features(h, v);
            for ix in 12..24 {
                let a = &f[ix * row..ix * row + fd];
                let b = &f[(12 + (ix + 1) % 12) * row..(12 + (ix + 1) % 12) * row + fd];
                let c = &f[(12 + (ix + 6) % 12) * row..(12 + (ix + 6) % 12) * row + fd];
                near += cos(a, b);
                far += cos(a, c);
                n += 1;
            }
        }
    }
    let (near, far) = (near / n as f32, far / n as f32);
    assert!(near > far + 0.03, "adjacent {near:.3} vs opposite {far:.3}");
}

/// Nearest-centroid probe: room kinds fitted on training houses are read off
/// the features of unseen houses, i.e. rooms are linearly recognisable.
#[test]
fn room_kind_is_linearly_recognisable_in_unseen_houses() {
    let w = small(9);
    let (fd, row) = (
        w.config.feature_dim,
        w.config.feature_dim + w.config.logit_dim,
    );
    let mut sums = vec![vec![0f64; fd]; ROOM_KINDS.len()];
    let mut counts = vec![0usize; ROOM_KINDS.len()];
    let (mut right, mut total) = (0, 0);
    for pass in 0..2 {
        for (h, house) in w.houses.iter().enumerate() {
            let train = w.house_split[h] == Split::Train;
            if train != (pass == 0) {
                continue;
            }
            for v in 0..house.n() {
                let k = house.rooms[house.viewpoints[v].room].kind.index();
                let f = w.view_features(h, v);
                // Mean over the panorama's horizontal views.
                let mut m = vec![0f64; fd];
                for ix in 12..24 {
                    for (d, x) in m.iter_mut().zip(&f[ix * row..ix * row + fd]) {
                        *d += *x as f64 / 12.0;
                    }
                }
                if pass == 0 {
                    sums[k].iter_mut().zip(&m).for_each(|(s, x)| *s += x);
                    counts[k] += 1;
                } else {
                    let best = (0..ROOM_KINDS.len())
                        .filter(|&c| counts[c] > 0)
                        .max_by(|&a, &b| {
                            let score = |c: usize| -> f64 {
                                let cen: Vec<f64> =
                                    sums[c].iter().map(|s| s / counts[c] as f64).collect();
                                -cen.iter()
                                    .zip(&m)
                                    .map(|(a, b)| (a - b).powi(2))
                                    .sum::<f64>()
                            };
                            score(a).total_cmp(&score(b))
                        })
                        .unwrap();
                    right += usize::from(best == k);
                    total += 1;
                }
            }
        }
    }
    let acc = right as f64 / total as f64;
    assert!(
        acc > 0.85,
        "room-kind probe accuracy {acc:.2} on {total} unseen viewpoints"
    );
}

/// The most probable "ImageNet" class of every view is something the view
/// really shows: its room, or an object or doorway projecting into it.
#[test]
fn logits_put_mass_on_what_is_seen() {
    use vln::synth::objects::Concept;
    use vln::synth::render::project;
    let w = small(10);
    let (fd, ld) = (w.config.feature_dim, w.config.logit_dim);
    let emb = &w.embeddings;
    let mut checked = 0;
    for (h, house) in w.houses.iter().enumerate().take(4) {
        for v in 0..house.n() {
            let f = w.view_features(h, v);
            let vp = &house.viewpoints[v];
            for ix in 0..36 {
                let mut shown = vec![emb.class(Concept::Room(house.rooms[vp.room].kind)).unwrap()];
                for o in house.objects.iter().filter(|o| o.room == vp.room) {
                    if project(vp.pos, ix, o.pos, o.size).is_some() {
                        shown.push(emb.class(Concept::Category(o.category)).unwrap());
                    }
                }
                for d in house.doors.iter().filter(|d| d.rooms.contains(&vp.room)) {
                    if project(vp.pos, ix, d.pos, [0.9, 2.0]).is_some() {
                        shown.push(emb.class(Concept::Door).unwrap());
                        for r in d.rooms {
                            shown.push(emb.class(Concept::Room(house.rooms[r].kind)).unwrap());
                        }
                    }
                }
                let l = &f[ix * (fd + ld) + fd..(ix + 1) * (fd + ld)];
                let arg = (0..ld).max_by(|&a, &b| l[a].total_cmp(&l[b])).unwrap();
                assert!(
                    shown.contains(&arg),
                    "{} view {ix}: top class {arg} not among {shown:?}",
                    vp.id
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 1000);
}
