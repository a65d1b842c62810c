//! Run presets, the schedule and the data order against hand-computed values.

use cosmo::train::rng::DataOrder;
use cosmo::train::runconfig::{OptimSection, RunConfig};
use cosmo::train::schedule::lr_at;

#[test]
fn shipped_presets_parse() {
    for f in [
        "run_demo_cosmo.toml",
        "run_demo_duet.toml",
        "run_demo_reverie.toml",
        "run_r2r_paper.toml",
        "run_reverie_paper.toml",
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
