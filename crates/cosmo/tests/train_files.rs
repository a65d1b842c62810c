//! Training data read from a dataset folder (`[data] source = "files"`):
//! a synthetic world written to disk in DUET's layout reads back as the
//! same episodes and bit-identical features as the in-process world; a
//! short run trains on the folder and `cosmo eval`'s function scores it;
//! missing pieces and width mismatches are errors naming the path and key.

use std::path::{Path, PathBuf};

mod common;
use common::{assert_r2r_means_recounted, Tmp};

use cosmo::train::data::{FilesOptions, NavData};
use cosmo::train::run::{eval_checkpoint, prepare, train, RunOptions};
use cosmo::train::runconfig::RunConfig;
use cosmo::train::vocab::Specials;
use vln::synth::write::write_world;
use vln::synth::{generate, Split, SynthConfig, SynthWorld};
use vln::tokenizer::InstrTokenizer;

const MAX_LEN: usize = 40;

fn vocab_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/bert/vocab.txt")
}

fn world() -> SynthWorld {
    generate(&SynthConfig {
        seed: 7,
        houses: 6,
        feature_dim: 768,
        logit_dim: 0,
        train_paths: 3,
        val_seen_paths: 1,
        unseen_paths: 2,
        instructions_per_path: 2,
        unseen_fraction: 0.2,
        ..SynthConfig::default()
    })
}

fn tokenizer() -> InstrTokenizer {
    InstrTokenizer::from_vocab(vocab_path())
        .unwrap()
        .with_max_len(MAX_LEN)
        .unwrap()
}

fn opts(vocab: bool) -> FilesOptions {
    FilesOptions {
        max_len: MAX_LEN,
        vocab: vocab.then(vocab_path),
        ..Default::default()
    }
}

#[test]
fn folder_reads_back_as_the_in_process_world() {
    let tmp = Tmp::new("files_oracle");
    let w = world();
    let tok = tokenizer();
    // DUET's preprocessed layout (instr_encodings) and raw R2R (text only).
    let enc_dir = tmp.0.join("enc");
    let raw_dir = tmp.0.join("raw");
    write_world(&w, &enc_dir, Some(&tok)).unwrap();
    write_world(&w, &raw_dir, None).unwrap();
    let synth = NavData::from_synth(&w, &tmp.0.join("synth"), MAX_LEN).unwrap();
    let enc = NavData::from_files(&enc_dir, &opts(false)).unwrap();
    let raw = NavData::from_files(&raw_dir, &opts(true)).unwrap();
    // No cache: every read decodes the file again, to the same bits.
    let uncached = NavData::from_files(
        &enc_dir,
        &FilesOptions {
            feature_cache: Some(0),
            ..opts(false)
        },
    )
    .unwrap();

    assert_eq!(enc.feat_dim, 768);
    assert_eq!(enc.vocab.len(), 30522);
    assert_eq!(raw.vocab.len(), 30522);
    assert_eq!(enc.specials, Specials::BERT);
    assert_eq!(raw.specials, Specials::BERT);
    assert_eq!(synth.specials, Specials::WORDS);
    let names: Vec<&String> = synth.splits.keys().collect();
    assert_eq!(enc.splits.keys().collect::<Vec<_>>(), names);
    assert_eq!(raw.splits.keys().collect::<Vec<_>>(), names);

    let mut total = 0;
    for (split, name) in [
        (Split::Train, "train"),
        (Split::ValSeen, "val_seen"),
        (Split::ValUnseen, "val_unseen"),
    ] {
        let texts: Vec<&str> = w
            .r2r_split(split)
            .flat_map(|it| it.instructions.iter().map(String::as_str))
            .collect();
        let (s, e, r) = (
            synth.split(name).unwrap(),
            enc.split(name).unwrap(),
            raw.split(name).unwrap(),
        );
        assert!(!s.is_empty(), "{name} is empty");
        assert_eq!(s.len(), e.len(), "{name}");
        assert_eq!(s.len(), r.len(), "{name}");
        assert_eq!(s.len(), texts.len(), "{name}");
        for (((a, b), c), text) in s.iter().zip(e).zip(r).zip(&texts) {
            for x in [b, c] {
                assert_eq!(a.instr_id, x.instr_id);
                assert_eq!(a.scan, x.scan);
                assert_eq!(a.path, x.path, "{}", a.instr_id);
                assert_eq!(a.goals, x.goals, "{}", a.instr_id);
                assert!((a.heading - x.heading).abs() < 1e-12, "{}", a.instr_id);
            }
            // BERT ids: stored encodings == tokenised text == the tokenizer's.
            let want = tok.encode(text).unwrap();
            assert_eq!(b.tokens, want, "{}", a.instr_id);
            assert_eq!(c.tokens, want, "{}", a.instr_id);
            assert!(b.tokens.len() <= MAX_LEN);
            assert_eq!(b.tokens.first(), Some(&101));
            assert_eq!(b.tokens.last(), Some(&102));
            total += 1;
        }
    }
    assert!(total > 10, "{total} episodes");

    // Bit-identical features for every viewpoint of three scans.
    let mut scans: Vec<&String> = enc.graphs.keys().collect();
    scans.sort();
    let mut checked = 0;
    for scan in scans.into_iter().take(3) {
        for vp in 0..enc.graphs[scan].len() {
            let a = synth.view_features(scan, vp).unwrap();
            let b = enc.view_features(scan, vp).unwrap();
            let c = uncached.view_features(scan, vp).unwrap();
            assert_eq!(a.len(), 36 * 768);
            for x in [&b, &c] {
                assert_eq!(a.len(), x.len());
                assert!(
                    a.iter()
                        .zip(x.iter())
                        .all(|(p, q)| p.to_bits() == q.to_bits()),
                    "{scan} #{vp}"
                );
            }
            checked += 1;
        }
    }
    assert!(checked > 10, "{checked} viewpoints");

    // A narrower data.feature_dim takes the first columns of each view.
    let narrow = NavData::from_files(
        &enc_dir,
        &FilesOptions {
            feature_dim: Some(100),
            ..opts(false)
        },
    )
    .unwrap();
    assert_eq!(narrow.feat_dim, 100);
    let scan = &enc.split("train").unwrap()[0].scan;
    let full = enc.view_features(scan, 0).unwrap();
    let cut = narrow.view_features(scan, 0).unwrap();
    assert_eq!(cut.len(), 36 * 100);
    for v in 0..36 {
        assert_eq!(&cut[v * 100..(v + 1) * 100], &full[v * 768..v * 768 + 100]);
    }
}

/// A folder with augmented paths: `cosmo synth --aug-paths` writes
/// R2R_train_aug.json, a run reads it only when a phase trains on it, as
/// the in-process world holds it, and a phase's pool is its splits in order.
#[test]
fn train_aug_is_read_when_a_phase_names_it() {
    let tmp = Tmp::new("files_aug");
    let w = generate(&SynthConfig {
        aug_houses: 1,
        aug_paths: 2,
        ..world().config
    });
    let dir = tmp.0.join("data");
    write_world(&w, &dir, Some(&tokenizer())).unwrap();
    assert_eq!(vln::synth::write::read_config(&dir).unwrap(), w.config);
    let synth = NavData::from_synth(&w, &tmp.0.join("synth"), MAX_LEN).unwrap();
    let aug = synth.split("train_aug").unwrap();
    let texts = w
        .r2r_split(Split::TrainAug)
        .map(|it| it.instructions.len())
        .sum::<usize>();
    assert_eq!(aug.len(), texts);
    let aug_scan = &w.houses[w.houses.len() - 1].scan;
    assert!(aug.iter().any(|it| &it.scan == aug_scan));

    let plain = NavData::from_files(&dir, &opts(false)).unwrap();
    assert!(
        plain.split("train_aug").is_err(),
        "read without being asked for"
    );
    let named = NavData::from_files(
        &dir,
        &FilesOptions {
            extra_splits: vec!["train_aug".into()],
            ..opts(false)
        },
    )
    .unwrap();
    let disk = named.split("train_aug").unwrap();
    assert_eq!(disk.len(), aug.len());
    for (a, b) in aug.iter().zip(disk) {
        assert_eq!(
            (&a.instr_id, &a.scan, &a.path, &a.goals),
            (&b.instr_id, &b.scan, &b.path, &b.goals)
        );
    }
    let train = named.split("train").unwrap();
    let names = ["train".to_string(), "train_aug".to_string()];
    let pool = named.train_pool(&names, "pretrain.splits").unwrap();
    assert_eq!(pool.len(), train.len() + disk.len());
    assert_eq!(pool[0].instr_id, train[0].instr_id);
    assert_eq!(pool[train.len()].instr_id, disk[0].instr_id);
    let e = plain
        .train_pool(&names, "pretrain.splits")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("pretrain.splits") && e.contains("`train_aug` is not in the data"),
        "{e}"
    );

    // A folder without the file: the error names the file looked for.
    let bare = tmp.0.join("bare");
    write_world(&world(), &bare, Some(&tokenizer())).unwrap();
    let Err(e) = NavData::from_files(
        &bare,
        &FilesOptions {
            extra_splits: vec!["train_aug".into()],
            ..opts(false)
        },
    ) else {
        panic!("a missing train_aug file was accepted");
    };
    let e = e.to_string();
    assert!(
        e.contains("R2R_train_aug.json") && e.contains("R2R_train_aug_enc.json"),
        "{e}"
    );
}

/// Truncation keeps [SEP] last.
#[test]
fn long_instructions_are_cut_keeping_sep() {
    let tmp = Tmp::new("files_trunc");
    let w = world();
    write_world(&w, &tmp.0, Some(&tokenizer())).unwrap();
    let d = NavData::from_files(
        &tmp.0,
        &FilesOptions {
            max_len: 6,
            ..opts(false)
        },
    )
    .unwrap();
    let items = d.split("train").unwrap();
    assert!(items.iter().all(|it| it.tokens.len() <= 6));
    assert!(items.iter().any(|it| it.tokens.len() == 6));
    assert!(items
        .iter()
        .all(|it| it.tokens[0] == 101 && *it.tokens.last().unwrap() == 102));
}

fn files_config(dir: &Path, out: &Path, extra_data: &str, feat_dim: usize) -> String {
    format!(
        r#"
[run]
out_dir = "{}"
seed = 4
[data]
source = "files"
dir = "{}"
max_instr_len = {MAX_LEN}
{extra_data}
[model]
preset = "tiny"
hidden = 32
heads = 2
ffn = 64
text_layers = 1
feat_dim = {feat_dim}
max_positions = 48
max_steps = 20
[pretrain]
steps = 2
batch = 2
log_every = 1
mlm = 1.0
sap = 1.0
mrc = 0.0
optim = {{ lr = 1e-3, warmup = 1, weight_decay = 0.0, grad_clip = 5.0 }}
[finetune]
steps = 3
batch = 2
log_every = 1
max_actions = 8
eval_splits = ["val_unseen"]
optim = {{ lr = 1e-3, warmup = 0, weight_decay = 0.0, grad_clip = 5.0 }}
"#,
        out.display(),
        dir.display()
    )
}

#[test]
fn short_run_on_a_folder_trains_and_evaluates() {
    let tmp = Tmp::new("files_run");
    let w = world();
    let data_dir = tmp.0.join("data");
    // Raw R2R text: tokenised with data.vocab.
    write_world(&w, &data_dir, None).unwrap();
    let out = tmp.0.join("out");
    let text = files_config(
        &data_dir,
        &out,
        &format!("vocab = \"{}\"", vocab_path().display()),
        768,
    );
    let cfg = RunConfig::from_toml_str(&text, "files.toml").unwrap();
    let (cfg, data) = prepare(&cfg).unwrap();
    assert_eq!(cfg.model.vocab, 30522);
    assert!(!out.join("world").exists(), "files runs write no world/");
    let r = train(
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
    let pre = r.pretrain.as_ref().unwrap();
    assert_eq!(pre.losses.len(), 2);
    assert!(pre.losses.iter().all(|(_, l)| l.is_finite()));
    assert_eq!(r.finetune.losses.len(), 3);
    assert!(r.finetune.losses.iter().all(|(_, l)| l.is_finite()));
    assert!(out.join("last.json").exists());
    assert!(cosmo::train::checkpoint::weights_path(&out.join("best"))
        .unwrap()
        .exists());
    let n = data.split("val_unseen").unwrap().len();
    assert_eq!(r.evals[0].episodes, n);

    // `cosmo eval`'s path: re-read the config and the folder, load the checkpoint.
    let cfg2 = RunConfig::from_toml_str(&text, "files.toml").unwrap();
    let (cfg2, data2) = prepare(&cfg2).unwrap();
    let ev = eval_checkpoint(&cfg2, &data2, &out.join("best"), "val_unseen").unwrap();
    assert_eq!(ev.episodes, n);
    assert_eq!(ev.predictions.len(), n);
    assert_r2r_means_recounted(&data2, &ev);
}

fn err_text<T>(r: Result<T, cosmo::error::CosmoError>) -> String {
    match r {
        Ok(_) => panic!("expected an error"),
        Err(e) => {
            eprintln!("error: {e}");
            e.to_string()
        }
    }
}

#[test]
fn missing_pieces_and_mismatches_are_named() {
    let tmp = Tmp::new("files_errors");
    // source = "files" without dir: the config parser and prepare both refuse.
    let e = RunConfig::from_toml_str("[data]\nsource = \"files\"\n", "nodir.toml").unwrap_err();
    let e = e.to_string();
    assert!(e.contains("nodir.toml") && e.contains("data.dir"), "{e}");
    let mut cfg = RunConfig::from_toml_str("", "x.toml").unwrap();
    cfg.data.source = "files".into();
    let e = err_text(prepare(&cfg));
    assert!(e.contains("data.dir"), "{e}");

    // A folder that does not exist.
    let gone = tmp.0.join("no_such_folder");
    let e = err_text(NavData::from_files(&gone, &opts(false)));
    assert!(e.contains("no_such_folder"), "{e}");

    // A folder without connectivity/.
    let empty = tmp.0.join("empty");
    std::fs::create_dir_all(empty.join("R2R")).unwrap();
    let e = err_text(NavData::from_files(&empty, &opts(false)));
    assert!(
        e.contains(&empty.join("connectivity").display().to_string()),
        "{e}"
    );
    assert!(e.contains("connectivity.json"), "{e}");

    let w = world();
    let dir = tmp.0.join("data");
    write_world(&w, &dir, Some(&tokenizer())).unwrap();

    // Feature width: the model's feat_dim against the file's 768 columns.
    let out = tmp.0.join("out");
    let cfg = RunConfig::from_toml_str(&files_config(&dir, &out, "", 512), "w.toml").unwrap();
    let e = err_text(prepare(&cfg));
    assert!(
        e.contains("views.hdf5")
            && e.contains("model.feat_dim")
            && e.contains("512")
            && e.contains("768"),
        "{e}"
    );
    // data.feature_dim wider than the file's features (logits are not features).
    let e = err_text(NavData::from_files(
        &dir,
        &FilesOptions {
            feature_dim: Some(1768),
            ..opts(false)
        },
    ));
    assert!(
        e.contains("views.hdf5") && e.contains("data.feature_dim") && e.contains("1768"),
        "{e}"
    );
    // A named feature file that is not there.
    let e = err_text(NavData::from_files(
        &dir,
        &FilesOptions {
            view_features: Some("features/other.hdf5".into()),
            ..opts(false)
        },
    ));
    assert!(
        e.contains("other.hdf5") && e.contains("data.view_features"),
        "{e}"
    );

    // Raw text without data.vocab: names the annotation file and the key.
    let raw = tmp.0.join("raw");
    write_world(&w, &raw, None).unwrap();
    let e = err_text(NavData::from_files(&raw, &opts(false)));
    assert!(
        e.contains("R2R_train.json") && e.contains("data.vocab"),
        "{e}"
    );

    // No train split.
    std::fs::remove_file(dir.join("R2R/R2R_train.json")).unwrap();
    let e = err_text(NavData::from_files(&dir, &opts(false)));
    assert!(e.contains("R2R_train.json") && e.contains("train"), "{e}");
}

/// DUET's (36, 768 + 1000) files: the logits after the 768 features are
/// never features; `data.feature_dim = 768` takes the first 768 columns.
#[test]
fn logit_columns_are_not_features() {
    let tmp = Tmp::new("files_logits");
    let w = world();
    write_world(&w, &tmp.0, Some(&tokenizer())).unwrap();
    let synth = NavData::from_synth(&w, &tmp.0.join("synth"), MAX_LEN).unwrap();
    // Rewrite the feature file with 1000 made-up logits after each view's 768.
    let rows: Vec<(String, Vec<f32>)> = w
        .houses
        .iter()
        .enumerate()
        .flat_map(|(h, house)| {
            let w = &w;
            (0..house.n()).map(move |v| {
                let f = w.view_features(h, v);
                let wide: Vec<f32> = f
                    .chunks(768)
                    .enumerate()
                    .flat_map(|(r, row)| {
                        row.iter()
                            .copied()
                            .chain((0..1000).map(move |k| (r * 1000 + k) as f32))
                    })
                    .collect();
                (
                    vln::features::feature_key(&house.scan, &house.viewpoints[v].id),
                    wide,
                )
            })
        })
        .collect();
    let file = tmp.0.join("features").join("wide.hdf5");
    vln::features::write_view_features(&file, 1768, rows.iter().map(|(k, v)| (k, v))).unwrap();
    let d = NavData::from_files(
        &tmp.0,
        &FilesOptions {
            view_features: Some("features/wide.hdf5".into()),
            feature_dim: Some(768),
            model_feat_dim: Some(768),
            ..opts(false)
        },
    )
    .unwrap();
    assert_eq!(d.feat_dim, 768);
    let scan = &d.split("train").unwrap()[0].scan;
    for vp in 0..d.graphs[scan].len() {
        let a = synth.view_features(scan, vp).unwrap();
        let b = d.view_features(scan, vp).unwrap();
        assert_eq!(a.len(), b.len());
        assert!(a
            .iter()
            .zip(b.iter())
            .all(|(x, y)| x.to_bits() == y.to_bits()));
    }
    // The mismatch message states the file's layout.
    let e = err_text(NavData::from_files(
        &tmp.0,
        &FilesOptions {
            view_features: Some("features/wide.hdf5".into()),
            model_feat_dim: Some(1768),
            ..opts(false)
        },
    ));
    assert!(
        e.contains("wide.hdf5")
            && e.contains("model.feat_dim")
            && e.contains("1768")
            && e.contains("1000 ImageNet logits"),
        "{e}"
    );
}

#[test]
fn files_preset_parses() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/run_synth_files.toml");
    let cfg = RunConfig::from_toml_file(&path).unwrap();
    assert_eq!(cfg.data.source, "files");
    assert_eq!(cfg.data.dir.as_deref(), Some(Path::new("runs/synth_world")));
    assert_eq!((cfg.data.feature_dim, cfg.model.feat_dim), (Some(768), 768));
    assert!(cfg.data.vocab.is_some() && cfg.finetune.steps > 0);
    // The new keys round-trip through the stored config.toml.
    let back = RunConfig::from_toml_str(&cfg.to_toml(), "config.toml").unwrap();
    assert_eq!(back.data, cfg.data);
}

#[test]
fn swapped_instructions_move_between_episodes_only() {
    let t = Tmp::new("files_swap");
    let mut data = NavData::from_synth(&world(), &t.0, 60).unwrap();
    let before = data.split("val_unseen").unwrap().to_vec();
    data.swap_instructions("val_unseen").unwrap();
    let after = data.split("val_unseen").unwrap();
    let n = before.len();
    assert!(n >= 4);
    for (k, (b, a)) in before.iter().zip(after).enumerate() {
        assert_eq!(
            (&a.instr_id, &a.path, &a.goals),
            (&b.instr_id, &b.path, &b.goals)
        );
        assert_eq!(a.tokens, before[(k + n / 2) % n].tokens);
    }
    let moved = before
        .iter()
        .zip(after)
        .filter(|(b, a)| a.tokens != b.tokens)
        .count();
    assert!(
        moved * 10 >= n * 9,
        "{moved} of {n} episodes got another instruction"
    );
    assert!(data.swap_instructions("nope").is_err());
}

#[test]
fn empty_splits_are_refused_when_the_data_is_read() {
    let tmp = Tmp::new("files_empty");
    let w = world();
    let dir = tmp.0.join("data");
    write_world(&w, &dir, Some(&tokenizer())).unwrap();
    let ann = |s: &str| dir.join(format!("R2R/R2R_{s}.json"));
    // An empty validation split loads; validating on it is refused, and so
    // is a split the folder does not have.
    std::fs::write(ann("val_seen"), "[]").unwrap();
    std::fs::remove_file(ann("val_unseen")).unwrap();
    let data = NavData::from_files(&dir, &opts(false)).unwrap();
    assert_eq!(
        err_text(data.check_eval_splits(&["val_seen".into()])),
        format!(
            "{}: key `finetune.eval_splits`: the val_seen split holds no episodes: nothing to validate on",
            ann("val_seen").display()
        )
    );
    assert_eq!(
        err_text(data.check_eval_splits(&["val_unseen".into()])),
        r#"<run config>: key `finetune.eval_splits`: `val_unseen` is not in the data (have ["train", "val_seen"])"#
    );
    // Evaluating it directly (`cosmo eval --split`) is refused too, not NaN.
    let device = cosmo::burn::prelude::Device::default();
    let model =
        cosmo::train::rng::init_unseeded(|| cosmo::config::NavModelConfig::tiny().init(&device));
    assert_eq!(
        err_text(cosmo::train::evaluate::evaluate(
            &model, &data, "val_seen", 4, 0, 5, &device
        )),
        format!(
            "{}: key `split`: the val_seen split holds no episodes: nothing to validate on",
            ann("val_seen").display()
        )
    );
    // An empty train split: refused when the folder is read.
    std::fs::write(ann("train"), "[]").unwrap();
    assert_eq!(
        err_text(NavData::from_files(&dir, &opts(false))),
        format!(
            "{}: key `train`: the train split holds no episodes: training draws its batches from it",
            ann("train").display()
        )
    );
    // A synthetic world without training episodes: the same.
    let mut c = w.config.clone();
    c.train_paths = 0;
    let synth = tmp.0.join("synth");
    assert_eq!(
        err_text(NavData::from_synth(&generate(&c), &synth, MAX_LEN)),
        format!(
            "{}: key `train`: the train split holds no episodes: training draws its batches from it",
            synth.join("R2R/R2R_train.json").display()
        )
    );
}
