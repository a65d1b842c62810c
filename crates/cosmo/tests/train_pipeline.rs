//! End-to-end training on a tiny synthetic world: the loop runs, the
//! validation numbers are those of the agent's trajectories, and with
//! teacher forcing on a fixed batch the loss falls.

use cosmo::burn::module::Module;
use cosmo::burn::prelude::Device;
use cosmo::train::checkpoint::load_nav;
use cosmo::train::evaluate::EvalResult;
use cosmo::train::run::{eval_checkpoint, prepare, pretrain_run, train, RunOptions};
use cosmo::train::runconfig::RunConfig;

mod common;
use common::{assert_r2r_means_recounted, Tmp};

fn tiny(out: &std::path::Path, pre: u64, ft: u64) -> RunConfig {
    let text = format!(
        r#"
[run]
out_dir = "{}"
seed = 3
[data]
max_instr_len = 40
[data.synth]
seed = 5
houses = 6
feature_dim = 16
logit_dim = 0
train_paths = 4
val_seen_paths = 1
unseen_paths = 2
instructions_per_path = 1
[model]
preset = "tiny"
feat_dim = 16
max_positions = 48
max_steps = 20
[pretrain]
steps = {pre}
batch = 2
log_every = 1
optim = {{ lr = 1e-3, warmup = 2, weight_decay = 0.0, grad_clip = 5.0 }}
mrc = 0.0
[finetune]
steps = {ft}
batch = 2
log_every = 1
eval_splits = ["val_unseen"]
optim = {{ lr = 1e-3, warmup = 0, weight_decay = 0.0, grad_clip = 5.0 }}
"#,
        out.display()
    );
    RunConfig::from_toml_str(&text, "tiny.toml").unwrap()
}

#[test]
fn tiny_run_trains_and_evaluates() {
    let dir = std::env::temp_dir().join(format!("cosmo_train_pipeline_{}", std::process::id()));
    let cfg = tiny(&dir, 3, 4);
    let (cfg, data) = prepare(&cfg).unwrap();
    let t = std::time::Instant::now();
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
    eprintln!(
        "took {:?}; ft {:.2} samples/s",
        t.elapsed(),
        out.finetune.samples_per_s()
    );
    assert_eq!(out.finetune.losses.len(), 4);
    assert!(out
        .finetune
        .losses
        .iter()
        .all(|(_, l)| l.is_finite() && *l > 0.0));
    let ev = &out.evals[0];
    assert_eq!(ev.episodes, data.split("val_unseen").unwrap().len());
    assert_r2r_means_recounted(&data, ev);
    assert!(dir.join("last.json").exists());
    assert!(cosmo::train::checkpoint::weights_path(&dir.join("best"))
        .unwrap()
        .exists());
    let log = cosmo::train::log::JsonlLog::read(&dir.join("log.jsonl"));
    let steps: Vec<_> = log
        .iter()
        .filter(|r| r["phase"] == "finetune" && r.get("loss").is_some())
        .collect();
    assert_eq!(steps.len(), 4);
    // Each rollout's diagnostics: teacher forcing takes the expert's every
    // action; a sampled rollout leaves it at some share of its steps; a
    // policy's entropy is positive until it is certain.
    for r in &steps {
        let f = |k: &str| r[k].as_f64().unwrap_or_else(|| panic!("{k} in {r}"));
        assert_eq!(f("tf_off_expert"), 0.0, "{r}");
        assert!((0.0..=1.0).contains(&f("sample_off_expert")), "{r}");
        for k in ["tf_entropy", "sample_entropy"] {
            assert!(f(k) > 0.0 && f(k).is_finite(), "{r}");
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Teacher forcing on a fixed batch (all four training episodes at every
/// step) learns: the mean of the last 5 of 20 logged losses is under 3/4 of
/// the mean of the first 5. With a fixed batch and no dropout a loop that
/// does not learn repeats one loss (ratio 1); this recipe gives about 0.52.
/// (The default recipe's loss, as in the run above, is no learning signal
/// over a few steps: its batches change and its sampled rollouts sum a loss
/// over however many actions the agent takes; it rose over the 4 steps.)
#[test]
fn teacher_forced_loss_falls_on_a_fixed_batch() {
    let t = Tmp::new("train_falls");
    let mut cfg = tiny(&t.0, 0, 20);
    cfg.data.synth.train_paths = 1; // per training house: 4 episodes
    cfg.finetune.batch = 4;
    cfg.finetune.teacher_weight = 1.0;
    cfg.finetune.sample_weight = 0.0;
    cfg.finetune.optim.lr = 3e-3;
    let (cfg, data) = prepare(&cfg).unwrap();
    assert_eq!(data.split("train").unwrap().len(), cfg.finetune.batch);
    let out = train(&cfg, &data, &RunOptions::scratch()).unwrap();
    let loss: Vec<f64> = out.finetune.losses.iter().map(|(_, l)| *l).collect();
    assert_eq!(loss.len(), 20);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (first, last) = (mean(&loss[..5]), mean(&loss[15..]));
    eprintln!("teacher-forced loss {first:.3} -> {last:.3}");
    assert!(last < 0.75 * first, "losses {loss:?}");
}

/// The recount passes the means of a perfect agent (each ground-truth path
/// as its trajectory: SR and SPL 100, NE 0) and fails them with one number
/// off or NaN.
#[test]
fn recount_fails_wrong_or_nan_means() {
    use std::panic::{catch_unwind, AssertUnwindSafe};
    use vln::metrics::{r2r_item, R2rMeans};
    use vln::preds::{Prediction, TrajPoint};
    let t = Tmp::new("recount");
    let (_, data) = prepare(&tiny(&t.0, 0, 1)).unwrap();
    let items = data.split("val_unseen").unwrap();
    let predictions: Vec<Prediction> = items
        .iter()
        .map(|it| Prediction {
            instr_id: it.instr_id.clone(),
            trajectory: it
                .path
                .iter()
                .map(|&v| TrajPoint {
                    viewpoint: data.graphs[&it.scan].id(v).to_string(),
                    heading: None,
                    elevation: None,
                })
                .collect(),
            pred_obj_id: None,
        })
        .collect();
    let scores: Vec<_> = items
        .iter()
        .map(|it| r2r_item(&data.graphs[&it.scan], &it.path, &it.path))
        .collect();
    let perfect = R2rMeans::of(&scores);
    assert_eq!((perfect.sr, perfect.spl, perfect.ne), (100.0, 100.0, 0.0));
    let ev = |means| EvalResult {
        split: "val_unseen".into(),
        means,
        reverie: None,
        predictions: predictions.clone(),
        episodes: items.len(),
        seconds: 0.0,
    };
    assert_r2r_means_recounted(&data, &ev(perfect));
    for bad in [
        R2rMeans {
            sr: 50.0,
            ..perfect
        },
        R2rMeans {
            tl: perfect.tl + 0.5,
            ..perfect
        },
        R2rMeans {
            ne: f64::NAN,
            ..perfect
        },
    ] {
        let r = catch_unwind(AssertUnwindSafe(|| {
            assert_r2r_means_recounted(&data, &ev(bad))
        }));
        assert!(r.is_err(), "{bad:?} passed");
    }
}

/// Every float parameter of a module, in visiting order.
fn floats<M: Module>(m: &M) -> Vec<f32> {
    use cosmo::burn::module::{ModuleVisitor, Param};
    use cosmo::burn::prelude::Tensor;
    struct All(Vec<f32>);
    impl ModuleVisitor for All {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            let d = p.val().into_data().convert::<f32>();
            self.0.extend(d.as_slice::<f32>().unwrap());
        }
    }
    let mut v = All(Vec::new());
    m.visit(&mut v);
    v.0
}

/// `cosmo eval` on a pretraining checkpoint (navigation weights stored under
/// `nav.` beside the pretraining heads) loads exactly the weights
/// pretraining returned, and evaluates.
#[test]
fn pretraining_checkpoint_evaluates_as_the_pretrained_model() {
    let dir = std::env::temp_dir().join(format!("cosmo_pretrain_eval_{}", std::process::id()));
    let cfg = tiny(&dir, 6, 1);
    let (cfg, data) = prepare(&cfg).unwrap();
    let opts = RunOptions {
        no_checkpoints: false,
        ..RunOptions::scratch()
    };
    let (model, _, _) = pretrain_run(&cfg, &data, &opts).unwrap();
    let base = dir.join("pretrain_last");
    let loaded = load_nav(&base, Some(&cfg.model), &Device::default()).unwrap();
    let (a, b) = (floats(&model.valid()), floats(&loaded));
    assert!(!a.is_empty());
    assert_eq!(a.len(), b.len());
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    let ev = eval_checkpoint(&cfg, &data, &base, "val_unseen").unwrap();
    assert_eq!(ev.episodes, data.split("val_unseen").unwrap().len());
    std::fs::remove_dir_all(&dir).ok();
}

/// SAP's detours: a teacher-forced walk with a detour passes through the
/// drawn off-path viewpoint (unless it meets the goal first, where the
/// expert stops) and then walks back to the goal and stops there when its
/// actions last, while one without a detour walks exactly the ground-truth
/// path; a share of 0 draws nothing from the generator (runs without
/// detours are unchanged).
#[test]
fn a_detoured_teacher_walk_visits_its_detour_then_reaches_the_goal() {
    use cosmo::train::pretrain::with_detour;
    use cosmo::train::rng::Rng;
    use cosmo::train::rollout::{rollout, Feedback};
    use vln::env::Status;
    let t = Tmp::new("detours");
    let (cfg, data) = prepare(&tiny(&t.0, 0, 1)).unwrap();
    let device = Device::default();
    let model = cosmo::train::rng::init_unseeded(|| cfg.model.init(&device));
    let mut rng = Rng::new(11);
    let mut untouched = rng.clone();
    let train = data.split("train").unwrap();
    assert_eq!(with_detour(&data, &train[0], 0.0, &mut rng).detour, None);
    assert_eq!(rng.next_u64(), untouched.next_u64());
    let (mut there_and_back, mut met_goal) = (0, 0);
    for item in train {
        let d = with_detour(&data, item, 1.0, &mut rng);
        let v = d.detour.expect("every house has viewpoints off a path");
        assert!(!item.path.contains(&v));
        let goal = *item.path.last().unwrap();
        for it in [item, &d] {
            let r = rollout(
                &model,
                &data,
                &[it],
                Feedback::Teacher,
                15,
                &mut rng,
                &device,
            )
            .unwrap();
            assert!(r.loss.unwrap().into_scalar::<f32>().is_finite());
            let e = r.env.episode(0);
            let vps: Vec<usize> = e.trajectory().iter().map(|s| s.0).collect();
            let at_goal = e.map().current_viewpoint() == goal;
            if it.detour.is_none() {
                assert_eq!(vps, item.path);
                assert!(at_goal && e.status() == Status::Stopped);
                continue;
            }
            if e.status() == Status::Stopped {
                assert!(at_goal, "{vps:?} stopped off the goal {goal}");
            }
            match vps.iter().position(|&x| x == v) {
                Some(k) => {
                    assert!(
                        !vps[..k].contains(&goal),
                        "{vps:?} walked past the goal {goal}"
                    );
                    there_and_back += at_goal as usize;
                }
                None => {
                    assert!(
                        at_goal && e.status() == Status::Stopped,
                        "{vps:?} misses {v}"
                    );
                    met_goal += 1;
                }
            }
        }
    }
    eprintln!("{there_and_back} detours walked there and back, {met_goal} met the goal first");
    assert!(there_and_back > 0);
}

/// `pretrain.splits` is the pool pretraining draws from: from the same
/// weights, pretraining on train_aug alone logs other losses than on train
/// (and the same splits log the same losses again).
#[test]
fn pretraining_draws_its_batches_from_its_splits() {
    let t = Tmp::new("pretrain_splits");
    let losses_on = |name: &str, splits: &[&str]| {
        let mut cfg = tiny(&t.0.join(name), 3, 0);
        cfg.data.synth.aug_houses = 1;
        cfg.data.synth.aug_paths = 3;
        cfg.pretrain.splits = splits.iter().map(|s| s.to_string()).collect();
        let (cfg, data) = prepare(&cfg).unwrap();
        pretrain_run(&cfg, &data, &RunOptions::scratch()).unwrap();
        common::losses(&cfg.run.out_dir)
    };
    let train = losses_on("a", &["train"]);
    assert_eq!(train.len(), 3);
    assert_eq!(losses_on("b", &["train"]), train);
    let aug = losses_on("c", &["train_aug"]);
    assert_eq!(aug.len(), 3);
    assert_ne!(aug, train);
}

/// `finetune.from_pretrain` picks the parts fine-tuning takes from
/// pretraining; the rest start from the weights of fine-tuning alone. MLM
/// trains only the text encoder, so after MLM-only pretraining carrying the
/// text alone fine-tunes exactly as carrying everything, carrying all but
/// the text exactly as no pretraining at all, and the default as carrying
/// all four parts named.
#[test]
fn fine_tuning_takes_the_pretrained_parts_it_names() {
    let t = Tmp::new("from_pretrain");
    let finetune_losses = |name: &str, pre: u64, parts: &[&str]| {
        let mut cfg = tiny(&t.0.join(name), pre, 3);
        cfg.pretrain.sap = 0.0;
        if !parts.is_empty() {
            cfg.finetune.from_pretrain = parts.iter().map(|s| s.to_string()).collect();
        }
        let (cfg, data) = prepare(&cfg).unwrap();
        train(&cfg, &data, &RunOptions::scratch()).unwrap();
        let losses: Vec<f64> = common::losses(&cfg.run.out_dir)
            .into_iter()
            .filter(|(phase, _, _)| phase == "finetune")
            .map(|(_, _, loss)| loss)
            .collect();
        assert_eq!(losses.len(), 3, "{name}");
        losses
    };
    let scratch = finetune_losses("scratch", 0, &[]);
    let all = finetune_losses("all", 3, &[]);
    assert_ne!(all, scratch, "MLM pretraining changes the text encoder");
    assert_eq!(
        finetune_losses("named", 3, &["heads", "graph", "panorama", "text"]),
        all
    );
    assert_eq!(finetune_losses("text", 3, &["text"]), all);
    assert_eq!(
        finetune_losses("rest", 3, &["panorama", "graph", "heads"]),
        scratch
    );
}
