//! Every model preset in configs/ parses; every ablation's stage lists run a
//! full step at tiny widths; bad configs fail naming the file and the key.

use std::path::PathBuf;

use burn::prelude::*;
use cosmo::branch::Stage;
use cosmo::config::NavModelConfig;
use cosmo::probe::toy_episode;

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
