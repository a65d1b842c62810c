//! REVERIE training: multi-endpoint resampling, object tokens, the OG loss
//! learning, and a short run whose predictions the vln evaluator scores.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

mod common;
use common::Tmp;

use cosmo::train::adapter::step_inputs;
use cosmo::train::data::NavData;
use cosmo::train::reverie::finetune_draw;
use cosmo::train::run::{eval_checkpoint, prepare, train, RunOptions};
use cosmo::train::runconfig::{RunConfig, Task};
use vln::env::{EpisodeSpec, NavEnv};
use vln::geometry::NUM_VIEWS;
use vln::metrics::bbox::Obj2Vps;
use vln::metrics::ground_truth::{GroundTruth, Task as GtTask};
use vln::metrics::score::score_predictions;
use vln::synth::{self, SynthConfig};

/// Model init draws from burn's process-wide RNG: training tests run one at
/// a time so that their draws never interleave.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn world(houses: usize, train_paths: usize) -> synth::SynthWorld {
    synth::generate(&SynthConfig {
        seed: 11,
        houses,
        feature_dim: 16,
        logit_dim: 0,
        train_paths,
        val_seen_paths: 1,
        unseen_paths: 2,
        instructions_per_path: 1,
        unseen_fraction: 0.15,
        ..SynthConfig::default()
    })
}

#[test]
fn resampled_endpoints_are_shortest_paths_to_every_goal() {
    let t = Tmp::new("reverie_resample");
    let w = world(4, 8);
    let data = NavData::from_synth_task(&w, &t.0, 40, Task::Reverie).unwrap();
    let train = data.split("train").unwrap();
    let item = train
        .iter()
        .filter(|it| it.target.as_ref().unwrap().goals.len() >= 3)
        .max_by_key(|it| it.target.as_ref().unwrap().goals.len())
        .expect("a target visible from several viewpoints");
    let g = &data.graphs[&item.scan];
    let goals = &item.target.as_ref().unwrap().goals;
    let start = item.path[0];
    let mut drawn = HashSet::new();
    for step in 0..400u64 {
        let d = finetune_draw(&data, &[item], 9, step).remove(0);
        assert_eq!(d.path[0], start);
        let end = *d.path.last().unwrap();
        assert!(goals.contains(&end), "step {step}: end {end} not a goal");
        assert_eq!(d.goals, vec![end], "the expert steers to the drawn end");
        for e in d.path.windows(2) {
            assert!(g.is_edge(e[0], e[1]));
        }
        let len: f64 = d.path.windows(2).map(|e| g.distance(e[0], e[1])).sum();
        assert!((len - g.distance(start, end)).abs() < 1e-9, "not shortest");
        // Targets and instructions are untouched.
        assert_eq!(d.target.as_ref().unwrap().goals, *goals);
        assert_eq!(d.tokens, item.tokens);
        drawn.insert(end);
        // Same step, same path (resume stays exact).
        assert_eq!(finetune_draw(&data, &[item], 9, step)[0].path, d.path);
    }
    let reachable: HashSet<usize> = goals
        .iter()
        .copied()
        .filter(|&v| g.distance(start, v).is_finite())
        .collect();
    assert_eq!(drawn, reachable, "every goal is drawn");
    // R2R items pass unchanged.
    let r2r = NavData::from_synth(&w, &t.0.join("r2r"), 40).unwrap();
    let it = &r2r.split("train").unwrap()[0];
    let d = finetune_draw(&r2r, &[it], 9, 3).remove(0);
    assert_eq!(
        (d.path.clone(), d.goals.clone()),
        (it.path.clone(), it.goals.clone())
    );
}

#[test]
fn object_tokens_follow_the_views() {
    let t = Tmp::new("reverie_tokens");
    let w = world(4, 4);
    let data = NavData::from_synth_task(&w, &t.0, 40, Task::Reverie).unwrap();
    let h = 0;
    let house = &w.houses[h];
    let counts: Vec<usize> = (0..house.n())
        .map(|v| w.object_features(h, v).obj_ids.len())
        .collect();
    // One viewpoint with objects, one with fewer (its row gets padding).
    let a = (0..house.n()).max_by_key(|&v| counts[v]).unwrap();
    let b = (0..house.n()).min_by_key(|&v| counts[v]).unwrap();
    assert!(counts[a] > counts[b]);
    let spec = |vp: usize, heading: f64| EpisodeSpec {
        instr_id: format!("t{vp}"),
        scan: house.scan.clone(),
        start: house.viewpoints[vp].id.clone(),
        heading,
        path: vec![house.viewpoints[vp].id.clone()],
        goals: vec![],
    };
    let env = NavEnv::new(&data.conn, vec![spec(a, 0.7), spec(b, 2.0)]).unwrap();
    let obs = env.observe();
    let mut memory = vec![Default::default(); 2];
    let (inputs, objs) = step_inputs(&data, Default::default(), &obs, &mut memory, 1, 19).unwrap();
    let pano = inputs.pano;
    let (n, f) = (counts[a], data.feat_dim);
    let v = NUM_VIEWS + n;
    assert_eq!(pano.tokens, v);
    pano.validate().unwrap();
    let rows = w.object_features(h, a);
    assert_eq!(&pano.feats[NUM_VIEWS * f..v * f], rows.feats.as_slice());
    assert_eq!(
        objs[0].as_ref().unwrap().obj_ids,
        rows.obj_ids.iter().map(u32::to_string).collect::<Vec<_>>()
    );
    assert!(pano.nav_types[NUM_VIEWS..v].iter().all(|t| *t == 2));
    assert!(pano.mask[..v].iter().all(|m| *m));
    // Row 1: its own objects, then masked padding.
    let nb = counts[b];
    assert!(pano.mask[v..v + NUM_VIEWS + nb].iter().all(|m| *m));
    assert!(pano.mask[v + NUM_VIEWS + nb..2 * v].iter().all(|m| !*m));
    assert!(pano.nav_types[v + NUM_VIEWS + nb..2 * v]
        .iter()
        .all(|t| *t == 0));
    // Object 0's location by hand: angles relative to heading 0.7, elevation 0.
    let ([hd, el], [bw, bh]) = (rows.directions[0], rows.sizes[0]);
    let dh = hd as f64 - 0.7;
    let de = el as f64;
    let want = [
        dh.sin() as f32,
        dh.cos() as f32,
        de.sin() as f32,
        de.cos() as f32,
        bh / 480.0,
        bw / 640.0,
        bh * bw / 307200.0,
    ];
    let got = &pano.loc[NUM_VIEWS * 7..NUM_VIEWS * 7 + 7];
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() < 1e-5, "{got:?} vs {want:?}");
    }
    // R2R data: no object tokens.
    let r2r = NavData::from_synth(&w, &t.0.join("r2r"), 40).unwrap();
    let env = NavEnv::new(&r2r.conn, vec![spec(a, 0.7)]).unwrap();
    let (inputs, objs) = step_inputs(
        &r2r,
        Default::default(),
        &env.observe(),
        &mut memory[..1],
        1,
        19,
    )
    .unwrap();
    let pano = inputs.pano;
    assert_eq!(pano.tokens, NUM_VIEWS);
    assert!(objs[0].is_none());
}

fn config(out: &Path, body: &str) -> RunConfig {
    let text = format!(
        r#"
[run]
out_dir = "{}"
seed = 3
task = "reverie"
[data]
max_instr_len = 40
[model]
preset = "tiny"
feat_dim = 16
max_positions = 48
max_steps = 20
og_head = true
{body}
"#,
        out.display()
    );
    RunConfig::from_toml_str(&text, "reverie.toml").unwrap()
}

/// OG pretraining alone on 6 episodes: the object-grounding accuracy at the
/// final viewpoint climbs from about chance to near 1.
#[test]
fn og_loss_overfits_six_episodes() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let t = Tmp::new("reverie_overfit");
    let cfg = config(
        &t.0,
        r#"
[data.synth]
seed = 5
houses = 3
feature_dim = 16
logit_dim = 0
train_paths = 6
val_seen_paths = 1
unseen_paths = 1
instructions_per_path = 1
[pretrain]
steps = 120
batch = 6
mlm = 0.0
sap = 0.0
mrc = 0.0
og = 1.0
log_every = 1
optim = { lr = 3e-3, warmup = 5, weight_decay = 0.0, grad_clip = 5.0 }
[finetune]
steps = 1
batch = 2
eval_splits = ["val_unseen"]
optim = { lr = 1e-4, warmup = 0, weight_decay = 0.0, grad_clip = 5.0 }
"#,
    );
    let (cfg, data) = prepare(&cfg).unwrap();
    let train_items = data.split("train").unwrap();
    assert_eq!(train_items.len(), 6);
    // Chance: one over the objects listed at each path's end.
    let chance: f64 = train_items
        .iter()
        .map(|it| {
            let n = data
                .objects(&it.scan, *it.path.last().unwrap())
                .unwrap()
                .unwrap()
                .len();
            1.0 / n.max(1) as f64
        })
        .sum::<f64>()
        / 6.0;
    let started = std::time::Instant::now();
    train(&cfg, &data, &RunOptions::scratch()).unwrap();
    eprintln!("overfit took {:?}, chance {chance:.2}", started.elapsed());
    let log = cosmo::train::log::JsonlLog::read(&t.0.join("log.jsonl"));
    let acc: Vec<f64> = log
        .iter()
        .filter(|r| r["phase"] == "pretrain" && r["task"] == "og")
        .filter_map(|r| r["og_acc"].as_f64())
        .collect();
    assert_eq!(acc.len(), 120);
    let first = acc[..10].iter().sum::<f64>() / 10.0;
    let last = acc[acc.len() - 10..].iter().sum::<f64>() / 10.0;
    eprintln!(
        "og_acc first {first:.2} last {last:.2} (step 0: {:.2})",
        acc[0]
    );
    assert!(chance <= 0.6, "chance {chance}");
    assert!(
        last >= 0.95 && last >= chance + 0.35,
        "chance {chance} last {last}"
    );
}

#[test]
fn short_reverie_run_writes_scored_predictions() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let t = Tmp::new("reverie_run");
    let cfg = config(
        &t.0,
        r#"
[data.synth]
seed = 5
houses = 6
feature_dim = 16
logit_dim = 0
train_paths = 4
val_seen_paths = 1
unseen_paths = 2
instructions_per_path = 1
[pretrain]
steps = 2
batch = 2
mlm = 0.0
sap = 0.0
mrc = 0.0
og = 1.0
log_every = 1
optim = { lr = 1e-3, warmup = 1, weight_decay = 0.0, grad_clip = 5.0 }
[finetune]
steps = 3
batch = 2
log_every = 1
eval_splits = ["val_unseen"]
optim = { lr = 1e-3, warmup = 0, weight_decay = 0.0, grad_clip = 5.0 }
"#,
    );
    let (cfg, data) = prepare(&cfg).unwrap();
    let out = train(
        &cfg,
        &data,
        &RunOptions {
            resume: false,
            quiet: true,
            no_checkpoints: false,
            stop_after: None,
            ..RunOptions::scratch()
        },
    )
    .unwrap();
    assert_eq!(out.pretrain.as_ref().unwrap().steps, 2);
    let log = cosmo::train::log::JsonlLog::read(&t.0.join("log.jsonl"));
    assert_eq!(
        log.iter()
            .filter(|r| r["phase"] == "pretrain" && r["task"] == "og")
            .count(),
        2
    );
    assert!(log
        .iter()
        .any(|r| r["phase"] == "finetune" && r.get("og_targets").is_some()));
    let ev = &out.evals[0];
    let m = ev.reverie.expect("REVERIE metrics");
    assert_eq!(ev.episodes, data.split("val_unseen").unwrap().len());
    // Predictions in the official format, with predObjId, scored by vln.
    let file = t.0.join("preds.json");
    vln::preds::write_official(&file, &ev.predictions).unwrap();
    let text = std::fs::read_to_string(&file).unwrap();
    assert!(text.contains("predObjId"), "{text}");
    let world = t.0.join("world");
    let gt = GroundTruth::load(
        GtTask::Reverie,
        &world.join("REVERIE/REVERIE_val_unseen.json"),
    )
    .unwrap();
    let o2v = Obj2Vps::load(&world.join("REVERIE/BBoxes.json"), None).unwrap();
    let preds = vln::preds::read_predictions(&file).unwrap();
    // Every final viewpoint that lists objects yields a prediction.
    assert!(preds.iter().any(|p| p.pred_obj_id.is_some()));
    let report = score_predictions(&gt, &data.conn, Some(&o2v), &preds).unwrap();
    assert!(report.errors.is_empty(), "{:?}", report.errors);
    assert_eq!(report.unpredicted, 0);
    let means = report.means_json();
    for (k, ours) in [
        ("sr", m.sr),
        ("spl", m.spl),
        ("rgs", m.rgs),
        ("rgspl", m.rgspl),
    ] {
        let theirs = means[k].as_f64().unwrap();
        assert!((theirs - ours).abs() < 1e-6, "{k}: {theirs} vs {ours}");
    }
    // `cosmo eval` on the best checkpoint gives the same kind of predictions.
    let r = eval_checkpoint(&cfg, &data, &t.0.join("best"), "val_unseen").unwrap();
    assert!(r.reverie.is_some());
    assert!(r.predictions.iter().any(|p| p.pred_obj_id.is_some()));
    // OG needs REVERIE data and the OG head.
    let mut c = cfg.clone();
    c.run.task = Task::R2r;
    assert_eq!(c.check().unwrap_err().0, "pretrain.og");
    let mut c = cfg.clone();
    c.pretrain.og = 0.0;
    c.pretrain.sap = 1.0;
    c.model.og_head = false;
    assert_eq!(c.check().unwrap_err().0, "model.og_head");
}

/// A REVERIE world written to disk (DUET's layout, BBox/ per viewpoint,
/// objects.hdf5) reads back as the in-process data: same items, targets,
/// goal viewpoints and object rows.
#[test]
fn reverie_folder_reads_back_as_the_in_process_world() {
    let t = Tmp::new("reverie_files");
    let w = synth::generate(&SynthConfig {
        seed: 11,
        houses: 4,
        feature_dim: 768,
        logit_dim: 0,
        train_paths: 3,
        val_seen_paths: 1,
        unseen_paths: 1,
        instructions_per_path: 1,
        unseen_fraction: 0.15,
        ..SynthConfig::default()
    });
    let vocab =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/bert/vocab.txt");
    let tok = vln::tokenizer::InstrTokenizer::from_vocab(&vocab)
        .unwrap()
        .with_max_len(40)
        .unwrap();
    let dir = t.0.join("folder");
    synth::write::write_world(&w, &dir, Some(&tok)).unwrap();
    let mem = NavData::from_synth_task(&w, &t.0.join("mem"), 40, Task::Reverie).unwrap();
    let opts = cosmo::train::data::FilesOptions {
        max_len: 40,
        ..Default::default()
    };
    let disk = NavData::from_files_task(&dir, &opts, Task::Reverie).unwrap();
    assert_eq!(disk.task, Task::Reverie);
    for name in ["train", "val_seen", "val_unseen"] {
        let (a, b) = (mem.split(name).unwrap(), disk.split(name).unwrap());
        assert!(!a.is_empty());
        assert_eq!(a.len(), b.len(), "{name}");
        for (x, y) in a.iter().zip(b) {
            assert_eq!(
                (&x.instr_id, &x.scan, &x.path),
                (&y.instr_id, &y.scan, &y.path)
            );
            let (tx, ty) = (x.target.as_ref().unwrap(), y.target.as_ref().unwrap());
            assert_eq!(tx.obj_id, ty.obj_id, "{}", x.instr_id);
            let mut gy = ty.goals.clone();
            gy.sort();
            let mut gx = tx.goals.clone();
            gx.sort();
            assert_eq!(gx, gy, "{}", x.instr_id);
            let end = *x.path.last().unwrap();
            let (ox, oy) = (
                mem.objects(&x.scan, end).unwrap().unwrap(),
                disk.objects(&y.scan, end).unwrap().unwrap(),
            );
            assert_eq!(ox.obj_ids, oy.obj_ids);
            assert_eq!(ox.sizes, oy.sizes);
            for (p, q) in ox.feats.iter().zip(&oy.feats) {
                assert!((p - q).abs() < 1e-3, "{p} vs {q}");
            }
        }
    }
    // R2R folders keep their R2R reading.
    let r2r = NavData::from_files(&dir, &opts).unwrap();
    assert!(r2r
        .objects(&r2r.split("train").unwrap()[0].scan, 0)
        .unwrap()
        .is_none());
}

fn finetune_losses(dir: &Path) -> Vec<(u64, f64)> {
    cosmo::train::log::JsonlLog::read(&dir.join("log.jsonl"))
        .iter()
        .filter(|r| r["phase"] == "finetune" && r.get("loss").is_some())
        .map(|r| (r["step"].as_u64().unwrap(), r["loss"].as_f64().unwrap()))
        .collect()
}

/// Endpoint draws and the OG loss keep resume exact: a REVERIE run stopped
/// mid-way and resumed logs the same per-step losses as an uninterrupted one.
#[test]
fn reverie_resume_is_exact() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let body = r#"
[data.synth]
seed = 2
houses = 5
feature_dim = 16
logit_dim = 0
train_paths = 4
val_seen_paths = 1
unseen_paths = 1
instructions_per_path = 1
[pretrain]
steps = 0
[finetune]
steps = 6
batch = 2
log_every = 1
checkpoint_every = 3
eval_splits = ["val_unseen"]
optim = { lr = 1e-3, warmup = 2, weight_decay = 0.01, grad_clip = 1.0 }
"#;
    let opts = |resume: bool, stop_after: Option<u64>| RunOptions {
        resume,
        quiet: true,
        no_checkpoints: false,
        stop_after,
        ..RunOptions::scratch()
    };
    let (a, b) = (Tmp::new("reverie_resume_a"), Tmp::new("reverie_resume_b"));
    let (cfg_a, data_a) = prepare(&config(&a.0, body)).unwrap();
    train(&cfg_a, &data_a, &opts(false, None)).unwrap();
    let (cfg_b, data_b) = prepare(&config(&b.0, body)).unwrap();
    train(&cfg_b, &data_b, &opts(false, Some(4))).unwrap();
    let resumed = train(&cfg_b, &data_b, &opts(true, None)).unwrap();
    assert_eq!(resumed.finetune.resumed_from, Some(4));
    let (la, lb) = (finetune_losses(&a.0), finetune_losses(&b.0));
    assert_eq!(la.len(), 6);
    assert_eq!(la.len(), lb.len());
    for ((sa, x), (sb, y)) in la.iter().zip(&lb) {
        assert_eq!(sa, sb);
        assert!((x - y).abs() <= 1e-6, "step {sa}: {x} vs {y}");
    }
}
