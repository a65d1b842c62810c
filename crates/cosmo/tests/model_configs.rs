//! Every model preset in configs/ parses; every ablation's stage lists run a
//! full step at tiny widths; bad configs fail naming the file and the key.

use std::path::PathBuf;

use burn::prelude::*;
use cosmo::branch::Stage;
use cosmo::config::NavModelConfig;
use cosmo::device::DeviceSpec;
use cosmo::probe::toy_episode;
use cosmo::train::experiment::Experiment;
use vln::batch::PanoOrder;

fn configs() -> Vec<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("model_")
                && p.extension().is_some_and(|e| e == "toml")
        })
        .collect();
    v.sort();
    v
}

#[test]
fn presets_parse_and_ablations_run() {
    let files = configs();
    assert!(files.len() >= 8, "{files:?}");
    let device = Device::flex();
    for f in files {
        let cfg = NavModelConfig::from_toml_file(&f).unwrap_or_else(|e| panic!("{e}"));
        // The same structure at tiny widths.
        let tiny = NavModelConfig {
            global_stages: cfg.global_stages.clone(),
            local_stages: cfg.local_stages.clone(),
            ghost: cfg.ghost,
            node_pre_ln: cfg.node_pre_ln,
            node_final_ln: cfg.node_final_ln,
            og_head: cfg.og_head,
            ..NavModelConfig::tiny()
        };
        let model = tiny.init(&device);
        let (text, steps) = toy_episode(&tiny, 6, 5, 1, 3);
        let mut st = model.begin_episode(&text, &device).unwrap();
        for (p, m) in &steps {
            let out = model.step(&mut st, p, m).unwrap();
            let v: Vec<f32> = out.fused.into_data().try_to_vec::<f32>().unwrap();
            assert!(
                v.iter().all(|x| x.is_finite()),
                "{}: non-finite scores",
                f.display()
            );
            assert!(v[0] > -1e8, "{}: stop must be selectable", f.display());
        }
    }
}

#[test]
fn presets_have_the_described_structure() {
    let c = NavModelConfig::cosmo();
    assert_eq!(
        c.global_stages,
        vec![
            Stage::SelfAttn,
            Stage::Cs3,
            Stage::SelfAttn,
            Stage::CrossModal
        ]
    );
    assert_eq!(
        c.local_stages,
        vec![Stage::Cs3, Stage::Rss, Stage::CrossModal]
    );
    let d = NavModelConfig::duet();
    assert_eq!(
        (
            d.hidden,
            d.text_layers,
            d.ffn,
            d.global_stages.len(),
            d.local_stages.len()
        ),
        (768, 9, 3072, 4, 4)
    );
    let m = c.clone().replace_stage(Stage::Rss, Stage::Mamba);
    assert_eq!(m.local_stages[1], Stage::Mamba);
}

#[test]
fn bad_configs_name_file_and_key() {
    let e = NavModelConfig::from_toml_str("[model]\nhiden = 3\n", "x.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("x.toml") && e.contains("hiden"), "{e}");
    let e = NavModelConfig::from_toml_str("preset = \"bert\"\n", "y.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("y.toml") && e.contains("preset"), "{e}");
    let e = NavModelConfig::from_toml_str("local_stages = [\"rs\"]\n", "z.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("z.toml") && e.contains("rs"), "{e}");
    let e = NavModelConfig::from_toml_str("hidden = 10\n", "w.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("w.toml") && e.contains("heads"), "{e}");
}

/// The whole error of reading `text` as model file `m.toml`.
fn model_err(text: &str) -> String {
    NavModelConfig::from_toml_str(text, "m.toml")
        .err()
        .unwrap_or_else(|| panic!("accepted: {text}"))
        .to_string()
}

#[test]
fn counts_outside_their_range_are_refused() {
    for (text, want) in [
        (
            "max_steps = 0",
            "m.toml: key `model.max_steps`: 0 is outside [1, 1048576]",
        ),
        (
            "[model]\nheads = 0",
            "m.toml: key `model.heads`: 0 is outside [1, 312]",
        ),
        (
            "vocab = 100000000",
            "m.toml: key `model.vocab`: 100000000 is outside [1, 1048576]",
        ),
        (
            "preset = \"tiny\"\nffn = 0",
            "m.toml: key `model.ffn`: 0 is outside [1, 65536]",
        ),
        (
            "feat_dim = 1000000",
            "m.toml: key `model.feat_dim`: 1000000 is outside [1, 65536]",
        ),
        (
            "ssm_state = 0",
            "m.toml: key `model.ssm_state`: 0 is outside [1, 4096]",
        ),
        (
            "preset = \"tiny\"\ndt_rank = 17",
            "m.toml: key `model.dt_rank`: 17 is outside [0, 16]",
        ),
        (
            "local_stages = []",
            "m.toml: key `model.local_stages`: 0 stages is outside [1, 64]",
        ),
    ] {
        assert_eq!(model_err(text), want, "{text}");
    }
}

#[test]
fn fractions_outside_their_interval_are_refused() {
    for (text, want) in [
        (
            "dropout = 1.5",
            "m.toml: key `model.dropout`: 1.5 is outside [0, 1)",
        ),
        (
            "dropout = 1.0",
            "m.toml: key `model.dropout`: 1 is outside [0, 1)",
        ),
        (
            "dropout = -0.1",
            "m.toml: key `model.dropout`: -0.1 is outside [0, 1)",
        ),
        (
            "ln_eps = nan",
            "m.toml: key `model.ln_eps`: NaN is outside (0, 1]",
        ),
        (
            "ln_eps = 0.0",
            "m.toml: key `model.ln_eps`: 0 is outside (0, 1]",
        ),
    ] {
        assert_eq!(model_err(text), want, "{text}");
    }
}

#[test]
fn heads_must_divide_hidden() {
    assert_eq!(
        model_err("preset = \"tiny\"\nheads = 5"),
        "m.toml: key `model.heads`: 5: expected a divisor of hidden = 16"
    );
}

#[test]
fn the_pano_order_is_a_model_key_left_out_when_default() {
    let cfg = NavModelConfig::from_toml_str("pano_order = \"candidates_first\"", "m.toml").unwrap();
    assert_eq!(cfg.pano_order, PanoOrder::CandidatesFirst);
    assert!(toml::to_string(&cfg)
        .unwrap()
        .contains("pano_order = \"candidates_first\""));
    assert_eq!(
        cfg.init(&Device::flex()).pano_order,
        PanoOrder::CandidatesFirst
    );
    // Configs written before the key existed read, and are written, unchanged.
    let views = NavModelConfig::cosmo();
    assert_eq!(views.pano_order, PanoOrder::Views);
    assert!(!toml::to_string(&views).unwrap().contains("pano_order"));
    let e = model_err("pano_order = \"random\"");
    assert!(
        e.starts_with("m.toml: key `model.pano_order`: unknown variant `random`, expected `views` or `candidates_first`"),
        "{e}"
    );
}

#[test]
fn values_of_the_wrong_type_name_their_key() {
    assert_eq!(
        model_err("heads = -1"),
        "m.toml: key `model.heads`: invalid value: integer `-1`, expected usize"
    );
    assert_eq!(
        model_err("og_head = \"yes\""),
        "m.toml: key `model.og_head`: invalid type: string \"yes\", expected a boolean"
    );
    assert_eq!(
        model_err("preset = 3"),
        "m.toml: key `model.preset`: 3: expected a string"
    );
}

#[test]
fn unknown_model_keys_are_refused_wherever_they_stand() {
    let e = model_err("[model]\nhidden = 64\nheds = 4");
    assert!(
        e.starts_with(
            "m.toml: key `model.heds`: unknown field `heds`, expected one of `hidden`, `heads`,"
        ),
        "{e}"
    );
    // Keys beside a [model] table would be ignored: refused instead.
    assert_eq!(
        model_err("hidden = 64\n[model]\nheads = 4"),
        "m.toml: key `hidden`: unknown key: this file keeps its model keys in [model], so nothing may stand beside it"
    );
}

#[test]
fn every_experiment_file_reads_and_its_variants_differ() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../experiments");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    let names: Vec<_> = files.iter().map(|f| f.file_name().unwrap()).collect();
    assert_eq!(
        names,
        [
            "ablations.toml",
            "data_parallel.toml",
            "pano_order.toml",
            "pretraining.toml",
            "pretraining_aug.toml",
            "pretraining_duet_recipe.toml",
            "pretraining_few_houses.toml",
            "pretraining_parts.toml",
            "pretraining_tasks.toml",
            "pretraining_text.toml"
        ]
    );
    for f in &files {
        let exp = Experiment::from_file(f).unwrap_or_else(|e| panic!("{e}"));
        assert!(
            exp.seeds.len() >= 3,
            "{}: three seeds at least",
            f.display()
        );
        for (i, a) in exp.variants.iter().enumerate() {
            for b in &exp.variants[i + 1..] {
                assert!(
                    a.config != b.config,
                    "{}: variants `{}` and `{}` train the same preset",
                    f.display(),
                    a.name,
                    b.name
                );
            }
        }
    }
    // Every comparison docs/results.md reports, against the plain COSMO cells.
    let grid = Experiment::from_file(&dir.join("ablations.toml")).unwrap();
    let variant = |name: &str| {
        let v = grid.variants.iter().find(|v| v.name == name);
        &v.unwrap_or_else(|| panic!("ablations.toml: no variant `{name}`"))
            .config
    };
    for name in [
        "duet",
        "rss_mamba",
        "rss_bi_mamba",
        "rss_self_attn",
        "cs3_concat_bi_mamba",
        "cs3_cross_attn",
        "order_ssm_last",
    ] {
        assert_ne!(variant(name).model, variant("cosmo").model, "{name}");
    }
    // Pretraining (with SAP's detours or without) or not, at equal
    // fine-tuning steps.
    let pre = Experiment::from_file(&dir.join("pretraining.toml")).unwrap();
    let phases: Vec<(u64, f64, u64)> = pre
        .variants
        .iter()
        .map(|v| {
            let c = &v.config;
            (c.pretrain.steps, c.pretrain.detours, c.finetune.steps)
        })
        .collect();
    assert_eq!(phases, [(0, 0.4, 1700), (400, 0.4, 1700), (400, 0.0, 1700)]);
    // The same augmented world in every cell; which phase draws from it.
    let aug = Experiment::from_file(&dir.join("pretraining_aug.toml")).unwrap();
    let train = vec!["train".to_string()];
    let both = vec!["train".to_string(), "train_aug".to_string()];
    let pools: Vec<(u64, &[String], &[String])> = aug
        .variants
        .iter()
        .map(|v| {
            let c = &v.config;
            assert_eq!((c.data.synth.aug_houses, c.data.synth.aug_paths), (200, 20));
            assert_eq!(c.data.synth, aug.variants[0].config.data.synth);
            (
                c.pretrain.steps,
                &c.pretrain.splits[..],
                &c.finetune.splits[..],
            )
        })
        .collect();
    assert_eq!(
        pools,
        [
            (0, &train[..], &train[..]),
            (400, &both[..], &train[..]),
            (0, &train[..], &both[..])
        ]
    );
    // The same with 40 training houses: 100 houses, 30 + 30 held out.
    let few = Experiment::from_file(&dir.join("pretraining_few_houses.toml")).unwrap();
    let (a, b) = (&few.variants[0].config, &few.variants[1].config);
    let splits = vln::synth::house_splits(&a.data.synth.to_synth());
    let count = |s: vln::synth::Split| splits.iter().filter(|x| **x == s).count();
    use vln::synth::Split::*;
    assert_eq!(
        [Train, ValUnseen, Test, TrainAug].map(count),
        [40, 30, 30, 200]
    );
    assert_eq!((a.pretrain.steps, b.pretrain.steps), (0, 400));
    assert_eq!(b.pretrain.splits, both);
    let mut same = b.clone();
    same.pretrain.steps = 0;
    same.pretrain.splits = train.clone();
    assert_eq!(&same, a);
    // pretrain_aug with one task each: the same cells but for the mix.
    let tasks = Experiment::from_file(&dir.join("pretraining_tasks.toml")).unwrap();
    for (v, mix) in tasks.variants.iter().zip([[0.0, 4.0], [1.0, 0.0]]) {
        let mut same = v.config.clone();
        assert_eq!([same.pretrain.mlm, same.pretrain.sap], mix);
        (same.pretrain.mlm, same.pretrain.sap) = (1.0, 4.0);
        assert_eq!(same, aug.variants[1].config, "{}", v.name);
    }
    // pretrain_aug's cells, fine-tuning from some parts or pretraining at
    // fine-tuning's lr; the first two variants are pretraining_aug's own.
    let parts = Experiment::from_file(&dir.join("pretraining_parts.toml")).unwrap();
    assert_eq!(parts.variants[0].config, aug.variants[0].config);
    assert_eq!(parts.variants[1].config, aug.variants[1].config);
    let kept: Vec<(Vec<String>, f64)> = parts.variants[2..]
        .iter()
        .map(|v| {
            let mut same = v.config.clone();
            let got = (same.finetune.from_pretrain.clone(), same.pretrain.optim.lr);
            same.finetune.from_pretrain = aug.variants[1].config.finetune.from_pretrain.clone();
            same.pretrain.optim.lr = 3e-3;
            assert_eq!(same, aug.variants[1].config, "{}", v.name);
            got
        })
        .collect();
    let names = |p: &[&str]| p.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    assert_eq!(
        kept,
        [
            (names(&["text"]), 3e-3),
            (names(&["text", "panorama"]), 3e-3),
            (names(&["text", "panorama", "graph"]), 3e-3),
            (names(&["text", "graph", "heads"]), 3e-3),
            (names(&["text", "panorama", "graph", "heads"]), 1.5e-3)
        ]
    );
    // Three of them again, at five seeds.
    let text = Experiment::from_file(&dir.join("pretraining_text.toml")).unwrap();
    let same: Vec<_> = text.variants.iter().map(|v| (&v.name, &v.config)).collect();
    let want: Vec<_> = parts.variants[..3]
        .iter()
        .map(|v| (&v.name, &v.config))
        .collect();
    assert_eq!(same, want);
    // pretraining_aug.toml's cells again, and pretraining with fine-tuning on
    // the augmented data too.
    let duet = Experiment::from_file(&dir.join("pretraining_duet_recipe.toml")).unwrap();
    let cells =
        |e: &Experiment| -> Vec<_> { e.variants.iter().map(|v| v.config.clone()).collect() };
    let aug = cells(&Experiment::from_file(&dir.join("pretraining_aug.toml")).unwrap());
    let recipe = cells(&duet);
    assert_eq!(
        recipe[..3],
        [aug[0].clone(), aug[2].clone(), aug[1].clone()]
    );
    let mut both = recipe[2].clone();
    both.finetune.splits = recipe[1].finetune.splits.clone();
    assert_eq!(recipe[3], both);
    let order = Experiment::from_file(&dir.join("pano_order.toml")).unwrap();
    let orders: Vec<PanoOrder> = order
        .variants
        .iter()
        .map(|v| v.config.model.pano_order)
        .collect();
    assert_eq!(orders, [PanoOrder::Views, PanoOrder::CandidatesFirst]);
    // One device against two shares on the host, nothing else changed.
    let dp = Experiment::from_file(&dir.join("data_parallel.toml")).unwrap();
    let (one, two) = (&dp.variants[0].config, &dp.variants[1].config);
    assert!(one.run.devices.is_empty());
    assert_eq!(two.run.devices, [DeviceSpec::Cpu, DeviceSpec::Cpu]);
    let mut same = two.clone();
    same.run.devices.clear();
    assert_eq!(&same, one);
}
