//! Run presets, the schedule and the data order against hand-computed values.

use cosmo::burn::prelude::Device;
use cosmo::config::NavModelConfig;
use cosmo::train::checkpoint;
use cosmo::train::rng::DataOrder;
use cosmo::train::runconfig::{OptimSection, RunConfig};
use cosmo::train::schedule::lr_at;
use serde_json::{json, Value};

mod common;
use common::Tmp;

#[test]
fn shipped_presets_parse() {
    for f in [
        "run_demo_cosmo.toml",
        "run_demo_duet.toml",
        "run_demo_reverie.toml",
        "run_r2r_paper.toml",
        "run_reverie_paper.toml",
        "bench_paper_synth.toml",
    ] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../configs")
            .join(f);
        let cfg = RunConfig::from_toml_file(&path).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(cfg.finetune.steps > 0, "{f}");
    }
    let paper = RunConfig::from_toml_file(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/run_r2r_paper.toml"),
    )
    .unwrap();
    assert_eq!(
        (
            paper.model.hidden,
            paper.finetune.optim.lr,
            paper.finetune.batch
        ),
        (312, 1e-5, 8)
    );
    assert_eq!(
        (paper.finetune.teacher_weight, paper.finetune.sample_weight),
        (0.2, 1.0)
    );
}

#[test]
fn bad_keys_name_the_file_and_the_key() {
    let e = RunConfig::from_toml_str("[finetune]\nstepz = 3\n", "x.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("x.toml") && e.contains("finetune") && e.contains("stepz"),
        "{e}"
    );
    let e = RunConfig::from_toml_str("[trian]\n", "y.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("y.toml") && e.contains("trian"), "{e}");
    let e = RunConfig::from_toml_str("[data]\nsource = \"disk\"\n", "z.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("data.source") && e.contains("synthetic"), "{e}");
    let e = RunConfig::from_toml_str(
        "[model]\npreset = \"tiny\"\nfeat_dim = 8\n[data.synth]\nfeature_dim = 16\n",
        "w.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("model.feat_dim") && e.contains("16"), "{e}");
    let e = RunConfig::from_toml_str(
        "[finetune]\nsteps = 5\nteacher_weight = 0.0\nsample_weight = 0.0\n",
        "v.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("v.toml") && e.contains("sample_weight"), "{e}");
}

#[test]
fn warmup_then_linear_decay() {
    let o = OptimSection {
        lr: 1.0,
        warmup: 4,
        weight_decay: 0.0,
        grad_clip: 0.0,
    };
    let got: Vec<f64> = (0..12).map(|s| lr_at(&o, s, 12)).collect();
    // Warmup (s+1)/4, then 1 - (s-4)/8 down to 1/8 at the last step.
    let want = [
        0.25, 0.5, 0.75, 1.0, 1.0, 0.875, 0.75, 0.625, 0.5, 0.375, 0.25, 0.125,
    ];
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() < 1e-12, "{got:?}");
    }
}

#[test]
fn data_order_is_a_function_of_the_step() {
    let mut a = DataOrder::new(9, 10);
    let mut b = DataOrder::new(9, 10);
    let seq: Vec<usize> = (0..5).flat_map(|s| a.batch(s, 4)).collect();
    // Every epoch of 10 samples is a permutation.
    for e in seq.chunks(10) {
        let mut s = e.to_vec();
        s.sort();
        assert_eq!(s, (0..10).collect::<Vec<_>>());
    }
    // Asking for step 3 directly (as a resumed run does) gives the same batch.
    assert_eq!(b.batch(3, 4), seq[12..16].to_vec());
    assert_ne!(seq[..10], seq[10..20], "epochs are reshuffled");
}

/// The whole error of reading `text` as run config `r.toml`.
fn run_err(text: &str) -> String {
    RunConfig::from_toml_str(text, "r.toml")
        .err()
        .unwrap_or_else(|| panic!("accepted: {text}"))
        .to_string()
}

#[test]
fn the_first_of_run_devices_is_the_run_device_and_survives_a_round_trip() {
    use cosmo::device::{Adapter, DeviceSpec};
    let cfg = RunConfig::from_toml_str("[run]\ndevices = [\"vulkan:0\", \"vulkan:1\"]", "r.toml")
        .unwrap();
    let want = vec![
        DeviceSpec::Vulkan(Adapter::Discrete(0)),
        DeviceSpec::Vulkan(Adapter::Discrete(1)),
    ];
    assert_eq!((cfg.run.device, &cfg.run.devices), (want[0], &want));
    // A run folder's config.toml reads back as the same config (--resume).
    let again = RunConfig::from_toml_str(&cfg.to_toml(), "config.toml").unwrap();
    assert_eq!(again, cfg);
    // Without the key nothing is written for it.
    let plain = RunConfig::from_toml_str("", "r.toml").unwrap();
    assert!(plain.run.devices.is_empty());
    assert!(!plain.to_toml().contains("devices"));
}

#[test]
fn run_precision_reads_back_and_is_left_out_at_f32() {
    use cosmo::precision::Precision;
    let cfg = RunConfig::from_toml_str("[run]\nprecision = \"bf16\"", "r.toml").unwrap();
    assert_eq!(cfg.run.precision, Precision::Bf16);
    let again = RunConfig::from_toml_str(&cfg.to_toml(), "config.toml").unwrap();
    assert_eq!(again, cfg);
    let plain = RunConfig::from_toml_str("", "r.toml").unwrap();
    assert_eq!(plain.run.precision, Precision::F32);
    assert!(!plain.to_toml().contains("precision"));
}

#[test]
fn run_counts_outside_their_range_are_refused() {
    for (text, want) in [
        (
            "[finetune]\nmax_actions = 0",
            "r.toml: key `finetune.max_actions`: 0 is outside [1, 1000]",
        ),
        (
            "[pretrain]\nbatch = 0",
            "r.toml: key `pretrain.batch`: 0 is outside [1, 65536]",
        ),
        (
            "[data]\nmax_instr_len = 600",
            "r.toml: key `data.max_instr_len`: 600 is outside [3, 512] (at least [CLS] word [SEP], at most model.max_positions)",
        ),
        (
            "[data]\nsource = \"files\"\ndir = \"d\"\nfeature_dim = 0",
            "r.toml: key `data.feature_dim`: 0 is outside [1, 768]",
        ),
        (
            "[data.synth]\ntrain_paths = 0",
            "r.toml: key `data.synth.train_paths`: 0 is outside [1, 100000]",
        ),
        (
            "[data.synth]\ninstructions_per_path = 0",
            "r.toml: key `data.synth.instructions_per_path`: 0 is outside [1, 100]",
        ),
        (
            "[model]\nmax_steps = 0",
            "r.toml: key `model.max_steps`: 0 is outside [1, 1048576]",
        ),
        (
            "[model]\nheads = 0",
            "r.toml: key `model.heads`: 0 is outside [1, 312]",
        ),
        (
            "[run]\nout_dir = \"\"",
            "r.toml: key `run.out_dir`: \"\": expected a folder path",
        ),
        (
            "[run]\ndevices = [\"cpu\", \"cpu\", \"cpu\"]\n[finetune]\nsteps = 1\nbatch = 2",
            "r.toml: key `finetune.batch`: 2: expected at least one row per device of run.devices (3)",
        ),
        (
            "[run]\ndevice = \"vulkan\"\ndevices = [\"cpu\", \"vulkan\"]",
            "r.toml: key `run.device`: \"vulkan\" but run.devices starts with \"cpu\": the run's device is the first of run.devices (leave run.device out)",
        ),
        (
            "[run]\ndevices = [\"cpu\", \"gpu\"]",
            "r.toml: key `run.devices`: unknown device `gpu`: expected cpu, vulkan, vulkan:N, vulkan:cpu, wgpu, wgpu:N, wgpu:cpu, torch, torch:cuda or torch:cuda:N",
        ),
        (
            "[run]\nprecision = \"fp16\"",
            "r.toml: key `run.precision`: unknown precision `fp16`: expected f32, f16 or bf16",
        ),
    ] {
        assert_eq!(run_err(text), want, "{text}");
    }
}

#[test]
fn run_rates_and_weights_outside_their_interval_are_refused() {
    let optim = |phase: &str, o: &str| format!("[{phase}]\noptim = {{ {o} }}");
    for (text, want) in [
        (
            optim(
                "finetune",
                "lr = 0.0, warmup = 0, weight_decay = 0.01, grad_clip = 40.0",
            ),
            "r.toml: key `finetune.optim.lr`: 0 is outside (0, 1]",
        ),
        (
            optim(
                "pretrain",
                "lr = 5.0, warmup = 0, weight_decay = 0.01, grad_clip = 40.0",
            ),
            "r.toml: key `pretrain.optim.lr`: 5 is outside (0, 1]",
        ),
        (
            optim(
                "pretrain",
                "lr = 1e-4, warmup = 0, weight_decay = nan, grad_clip = 40.0",
            ),
            "r.toml: key `pretrain.optim.weight_decay`: NaN is outside [0, 1]",
        ),
        (
            optim(
                "finetune",
                "lr = 1e-4, warmup = 0, weight_decay = 0.0, grad_clip = -1.0",
            ),
            "r.toml: key `finetune.optim.grad_clip`: -1 is outside [0, inf)",
        ),
        (
            "[pretrain]\nmlm = -1.0".into(),
            "r.toml: key `pretrain.mlm`: -1 is outside [0, inf)",
        ),
        (
            "[pretrain]\ndetours = 1.5".into(),
            "r.toml: key `pretrain.detours`: 1.5 is outside [0, 1]",
        ),
        (
            "[finetune]\nog_weight = inf".into(),
            "r.toml: key `finetune.og_weight`: inf is outside [0, inf)",
        ),
        (
            "[data.synth]\nunseen_fraction = 1.0".into(),
            "r.toml: key `data.synth.unseen_fraction`: 1 is outside [0, 1)",
        ),
        (
            "[model]\ndropout = 1.5".into(),
            "r.toml: key `model.dropout`: 1.5 is outside [0, 1)",
        ),
    ] {
        assert_eq!(run_err(&text), want, "{text}");
    }
}

#[test]
fn eval_splits_are_splits_with_ground_truth() {
    let allowed = r#"["val_seen", "val_unseen", "train"]"#;
    for (splits, want) in [
        (
            r#"["test"]"#,
            format!("r.toml: key `finetune.eval_splits`: unknown split `test` (expected one of {allowed}: splits with ground truth)"),
        ),
        (
            "[]",
            format!("r.toml: key `finetune.eval_splits`: []: expected at least one of {allowed} (the first selects best.*)"),
        ),
        (
            r#"["val_seen", "val_seen"]"#,
            "r.toml: key `finetune.eval_splits`: `val_seen` is listed twice".into(),
        ),
    ] {
        assert_eq!(
            run_err(&format!("[finetune]\neval_splits = {splits}")),
            want
        );
    }
}

#[test]
fn training_splits_are_named_splits_the_world_has() {
    for (phase, splits, want) in [
        ("pretrain", "[]", "[]: expected at least one split to draw batches from, e.g. [\"train\"]"),
        ("finetune", r#"["train", "train"]"#, "`train` is listed twice"),
        ("finetune", r#"["test"]"#, "`test` has no ground-truth paths to train on"),
        (
            "pretrain",
            r#"["../x"]"#,
            "`../x`: expected a split name (letters, digits, `_`, `-`), as in R2R_<split>.json",
        ),
        (
            "pretrain",
            r#"["train", "train_aug"]"#,
            "`train_aug` is empty in this world: set data.synth.aug_paths > 0 (and data.synth.aug_houses for houses of its own)",
        ),
    ] {
        assert_eq!(
            run_err(&format!("[{phase}]\nsteps = 1\nsplits = {splits}")),
            format!("r.toml: key `{phase}.splits`: {want}"),
        );
    }
    assert_eq!(
        run_err("[data.synth]\naug_houses = 3"),
        "r.toml: key `data.synth.aug_houses`: 3: its houses would hold no paths with data.synth.aug_paths = 0"
    );
    // train_aug is only looked for by a phase that runs, and is there once
    // the world has augmented paths.
    RunConfig::from_toml_str("[pretrain]\nsplits = [\"train_aug\"]", "r.toml").unwrap();
    let cfg = RunConfig::from_toml_str(
        "[data.synth]\naug_paths = 2\n[pretrain]\nsteps = 1\nsplits = [\"train\", \"train_aug\"]",
        "r.toml",
    )
    .unwrap();
    assert_eq!(cfg.training_splits(), ["train_aug"]);
    // The defaults stay out of the stored config, as in older run folders.
    let text = RunConfig::from_toml_str("", "r.toml").unwrap().to_toml();
    assert!(
        !text.contains("splits = [\"train\"]") && !text.contains("aug_"),
        "{text}"
    );
    assert_eq!(
        RunConfig::from_toml_str(&text, "r.toml")
            .unwrap()
            .pretrain
            .splits,
        ["train"]
    );
}

#[test]
fn fine_tuning_takes_named_parts_of_the_pretrained_model() {
    for (parts, want) in [
        (
            "[]",
            "[]: expected at least one of [\"text\", \"panorama\", \"graph\", \"heads\"] (pretrain.steps = 0 fine-tunes from fresh weights)",
        ),
        (
            r#"["text", "encoder"]"#,
            "unknown part `encoder` (expected some of [\"text\", \"panorama\", \"graph\", \"heads\"])",
        ),
        (r#"["heads", "heads"]"#, "`heads` is listed twice"),
    ] {
        assert_eq!(
            run_err(&format!("[finetune]\nfrom_pretrain = {parts}")),
            format!("r.toml: key `finetune.from_pretrain`: {want}"),
        );
    }
    let cfg = RunConfig::from_toml_str("[finetune]\nfrom_pretrain = [\"text\"]", "r.toml").unwrap();
    let text = cfg.to_toml();
    assert!(text.contains("from_pretrain = [\"text\"]"), "{text}");
    // All parts, the default, stay out of the stored config.
    let text = RunConfig::from_toml_str("", "r.toml").unwrap().to_toml();
    assert!(!text.contains("from_pretrain"), "{text}");
    assert_eq!(
        RunConfig::from_toml_str(&text, "r.toml")
            .unwrap()
            .finetune
            .from_pretrain,
        ["text", "panorama", "graph", "heads"]
    );
}

#[test]
fn synthetic_worlds_without_training_or_validation_episodes_are_refused() {
    assert_eq!(
        run_err("[data.synth]\nhouses = 4\nunseen_fraction = 0.4"),
        "r.toml: key `data.synth.unseen_fraction`: 0.4 holds out 2 + 2 of the 4 houses for val_unseen and test, leaving none for training"
    );
    assert_eq!(
        run_err("[data.synth]\nval_seen_paths = 0\n[finetune]\neval_splits = [\"val_seen\"]"),
        "r.toml: key `finetune.eval_splits`: the synthetic world's val_seen split would be empty: data.synth.val_seen_paths = 0"
    );
    assert_eq!(
        run_err("[data.synth]\nhouses = 2"),
        "r.toml: key `finetune.eval_splits`: the synthetic world's val_unseen split would be empty: no house is held out for it (data.synth.houses < 3)"
    );
    // The same world is fine when nothing validates on the empty split.
    RunConfig::from_toml_str(
        "[data.synth]\nval_seen_paths = 0\n[finetune]\neval_splits = [\"val_unseen\"]",
        "r.toml",
    )
    .unwrap();
}

#[test]
fn unknown_keys_anywhere_are_refused() {
    for (text, want) in [
        (
            "[trian]",
            r#"r.toml: key `trian`: unknown section (expected one of ["run", "data", "model", "pretrain", "finetune"])"#,
        ),
        (
            "[run]\nnmae = \"x\"",
            "r.toml: key `run.nmae`: unknown field `nmae`, expected one of `name`, `out_dir`, `seed`, `task`, `device`, `devices`, `precision`",
        ),
        (
            "[pretrain.optim]\nlrr = 1.0",
            "r.toml: key `pretrain.optim`: unknown field `lrr`, expected one of `lr`, `warmup`, `weight_decay`, `grad_clip`",
        ),
        (
            "[finetune]\noptim = { lr = 1e-4, warmup = 0, weight_decay = 0.0, grad_clip = 1.0, clip = 2.0 }",
            "r.toml: key `finetune.optim`: unknown field `clip`, expected one of `lr`, `warmup`, `weight_decay`, `grad_clip`",
        ),
    ] {
        assert_eq!(run_err(text), want, "{text}");
    }
    for (text, start) in [
        (
            "[data]\nsorce = \"files\"",
            "r.toml: key `data.sorce`: unknown field `sorce`, expected one of `source`,",
        ),
        (
            "[data.synth]\nhousez = 3",
            "r.toml: key `data.synth`: unknown field `housez`, expected one of `seed`, `houses`,",
        ),
        (
            "[model]\nhiden = 3",
            "r.toml: key `model.hiden`: unknown field `hiden`, expected one of `hidden`,",
        ),
        (
            "[pretrain]\nmlmm = 1.0",
            "r.toml: key `pretrain.mlmm`: unknown field `mlmm`, expected one of `steps`,",
        ),
        (
            "[finetune]\nstepz = 3",
            "r.toml: key `finetune.stepz`: unknown field `stepz`, expected one of `steps`,",
        ),
    ] {
        let e = run_err(text);
        assert!(e.starts_with(start), "{text}: {e}");
    }
}

#[test]
fn run_values_of_the_wrong_type_name_their_key() {
    assert_eq!(
        run_err("[finetune]\nbatch = \"8\""),
        "r.toml: key `finetune.batch`: invalid type: string \"8\", expected usize"
    );
    assert_eq!(
        run_err("model = 3"),
        "r.toml: key `model`: 3: expected a table"
    );
    assert_eq!(
        run_err("[run]\ntask = \"r3r\""),
        "r.toml: key `run.task`: unknown variant `r3r`, expected `r2r` or `reverie`"
    );
}

/// A tiny model's checkpoint under `dir`, and a way to rewrite its manifest.
fn tiny_checkpoint(dir: &std::path::Path) -> std::path::PathBuf {
    let base = dir.join("last");
    let cfg = NavModelConfig::tiny();
    let model = cfg.init(&Device::default());
    let state = json!({"phase": "finetune", "step": 0, "extra": null});
    checkpoint::save(&base, &model, &cfg, None, state).unwrap();
    base
}

fn edit_manifest(base: &std::path::Path, edit: impl FnOnce(&mut Value)) {
    let path = checkpoint::manifest_path(base);
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(&path, v.to_string()).unwrap();
}

#[test]
fn manifest_model_configs_are_checked_before_any_model_is_built() {
    let tmp = Tmp::new("manifest_ranges");
    let base = tiny_checkpoint(&tmp.0);
    let device = Device::default();
    let manifest = checkpoint::manifest_path(&base).display().to_string();
    let tiny = NavModelConfig::tiny();
    assert!(checkpoint::load_nav(&base, Some(&tiny), &device).is_ok());
    let load = |edit: &dyn Fn(&mut Value)| {
        let base = tiny_checkpoint(&tmp.0);
        edit_manifest(&base, edit);
        checkpoint::load_nav(&base, None, &device)
            .err()
            .expect("refused")
            .to_string()
    };
    // Building this model would divide by zero heads.
    assert_eq!(
        load(&|v| v["model_config"]["heads"] = json!(0)),
        format!("{manifest}: key `model_config.heads`: 0 is outside [1, 16]")
    );
    assert_eq!(
        load(&|v| v["model_config"]["dropout"] = json!(1.5)),
        format!("{manifest}: key `model_config.dropout`: 1.5 is outside [0, 1)")
    );
    assert_eq!(
        load(&|v| v["model_config"]["max_steps"] = json!(0)),
        format!("{manifest}: key `model_config.max_steps`: 0 is outside [1, 1048576]")
    );
    assert_eq!(
        load(&|v| v["model"]["name"] = json!("../elsewhere.safetensors")),
        format!("{manifest}: key `model.name`: \"../elsewhere.safetensors\": expected a file name beside the manifest")
    );
    // A foreign (valid) config is named before it is built.
    let base = tiny_checkpoint(&tmp.0);
    edit_manifest(&base, |v| v["model_config"]["hidden"] = json!(32));
    assert_eq!(
        checkpoint::load_nav(&base, Some(&tiny), &device)
            .err()
            .expect("foreign refused")
            .to_string(),
        format!("{manifest}: key `model_config`: checkpoint of a different model: hidden (run: 16, checkpoint: 32)")
    );
}

#[test]
fn unknown_manifest_keys_are_refused() {
    let tmp = Tmp::new("manifest_keys");
    let device = Device::default();
    let base = tiny_checkpoint(&tmp.0);
    let manifest = checkpoint::manifest_path(&base).display().to_string();
    edit_manifest(&base, |v| v["notes"] = json!("x"));
    assert_eq!(
        checkpoint::load_nav(&base, None, &device).err().expect("refused").to_string(),
        format!("{manifest}: key `notes`: malformed manifest: unknown field `notes`, expected one of `format`, `version`, `model_config`, `param_ids`, `model`, `optimizer`, `state`")
    );
    for (edit, start) in [
        (
            (|v: &mut Value| v["model_config"]["hiden"] = json!(3)) as fn(&mut Value),
            "key `model_config.hiden`: malformed manifest: unknown field `hiden`, expected one of `hidden`,",
        ),
        (
            |v: &mut Value| v["model"]["size"] = json!(3),
            "key `model.size`: malformed manifest: unknown field `size`, expected one of `name`, `bytes`, `fnv1a`",
        ),
        // A wrong type or a missing field names its key too.
        (
            |v: &mut Value| v["model"]["bytes"] = json!("many"),
            "key `model.bytes`: malformed manifest: invalid type: string \"many\", expected u64",
        ),
        (
            |v: &mut Value| {
                v.as_object_mut().unwrap().remove("param_ids");
            },
            "key `(top level)`: malformed manifest: missing field `param_ids`",
        ),
    ] {
        let base = tiny_checkpoint(&tmp.0);
        edit_manifest(&base, edit);
        let e = checkpoint::load_nav(&base, None, &device)
            .err()
            .expect("refused")
            .to_string();
        assert!(e.starts_with(&format!("{manifest}: {start}")), "{e}");
    }
}
