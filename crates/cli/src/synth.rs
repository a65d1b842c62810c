//! `cosmo synth`: writes a synthetic dataset folder (and compares its
//! statistics with the real R2R/REVERIE files).

use std::path::{Path, PathBuf};

use anyhow::bail;
use vln::graph::Connectivity;

use vln::synth::stats::{dataset_stats, table, DataPaths, PathStats, Stats, Summary};
use vln::synth::write::{out_dir_state, write_world, OutDir};
use vln::synth::{generate, SynthConfig};
use vln::tokenizer::InstrTokenizer;

#[derive(clap::Args)]
pub struct Args {
    /// Output dataset folder (DUET layout, ready for --data); one that holds
    /// anything is refused without --force.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Write into a non-empty --out folder (same-named files are replaced,
    /// the others are left as they are).
    #[arg(long)]
    force: bool,
    /// Houses (scans) to generate.
    #[arg(long, default_value_t = 60)]
    houses: usize,
    /// Seed of the generator (the same seed writes the same world).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Width of the view features (files need 768).
    #[arg(long, default_value_t = 768)]
    feature_dim: usize,
    /// Width of the "ImageNet logits" part (1000 or 0).
    #[arg(long, default_value_t = 1000)]
    logit_dim: usize,
    /// Paths per training house (R2R and REVERIE each).
    #[arg(long, default_value_t = 30)]
    train_paths: usize,
    /// Paths per unseen house (val_unseen, test).
    #[arg(long, default_value_t = 20)]
    unseen_paths: usize,
    /// Augmented paths (the `train_aug` split, for `pretrain.splits`) per
    /// training house and per --aug-houses house; 0 writes no train_aug.
    #[arg(long, default_value_t = 0)]
    aug_paths: usize,
    /// Extra houses whose paths go to train_aug only (needs --aug-paths).
    #[arg(long, default_value_t = 0)]
    aug_houses: usize,
    /// Print dataset statistics next to the real data's.
    #[arg(long)]
    stats: bool,
    /// BERT vocabulary for `instr_encodings` (skipped with a note when absent).
    #[arg(
        long,
        value_name = "FILE",
        default_value = "../shared/data/bert/vocab.txt"
    )]
    vocab: PathBuf,
    /// The real data folder compared against by --stats (the project's
    /// shared layout, connectivity under matterport/).
    #[arg(long, value_name = "DIR", default_value = "../shared/data")]
    real: PathBuf,
    #[arg(long, help = crate::args::JSON_HELP)]
    json: bool,
}

/// Refuses an existing file, or a folder with anything in it unless `force`
/// (the rule and wording of the Python `cosmo.synth`).
fn check_out(out: &Path, force: bool) -> anyhow::Result<()> {
    match out_dir_state(out) {
        OutDir::NotAFolder => bail!("{}: exists and is not a folder", out.display()),
        OutDir::Used if !force => bail!(
            "{}: folder is not empty; pass --force to write into it",
            out.display()
        ),
        _ => Ok(()),
    }
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if a.aug_houses > 0 && a.aug_paths == 0 {
        bail!(
            "--aug-houses {} needs --aug-paths > 0: its houses would hold no paths",
            a.aug_houses
        );
    }
    check_out(&a.out, a.force)?;
    let cfg = SynthConfig {
        seed: a.seed,
        houses: a.houses,
        feature_dim: a.feature_dim,
        logit_dim: a.logit_dim,
        train_paths: a.train_paths,
        unseen_paths: a.unseen_paths,
        aug_houses: a.aug_houses,
        aug_paths: a.aug_paths,
        ..SynthConfig::default()
    };
    let t = std::time::Instant::now();
    let world = generate(&cfg);
    let tok = if a.vocab.is_file() {
        Some(InstrTokenizer::from_vocab(&a.vocab)?)
    } else {
        eprintln!(
            "note: {} not found; writing instructions without instr_encodings",
            a.vocab.display()
        );
        None
    };
    let s = write_world(&world, &a.out, tok.as_ref())?;
    let seconds = t.elapsed().as_secs_f64();
    let (r2r, reverie) = (
        s.r2r.iter().map(|x| x.1).sum::<usize>(),
        s.reverie.iter().map(|x| x.1).sum::<usize>(),
    );
    let mut json = serde_json::json!({
        "out": a.out, "scans": s.scans, "viewpoints": s.viewpoints,
        "r2r_paths": r2r, "reverie_paths": reverie, "seconds": seconds,
    });
    if !a.json {
        println!(
            "wrote {} ({} scans, {} viewpoints, {r2r} R2R + {reverie} REVERIE paths) in {seconds:.1}s",
            a.out.display(),
            s.scans,
            s.viewpoints,
        );
    }
    if a.stats {
        let mine = dataset_stats(&DataPaths::folder(&a.out))?;
        let held = Connectivity::new(a.out.join("connectivity"))?
            .scans()?
            .len();
        if held != s.scans {
            eprintln!(
                "note: {} holds {held} scans, {} of them written now (--force kept an earlier world's files); the statistics count them all",
                a.out.join("connectivity").display(),
                s.scans
            );
        }
        let mut cols = vec![("synthetic", mine)];
        if a.real.join("matterport").is_dir() {
            cols.push(("real", dataset_stats(&DataPaths::shared(&a.real))?));
        } else {
            eprintln!(
                "note: {} not found; showing the synthetic statistics only",
                a.real.display()
            );
        }
        if a.json {
            json["stats"] = cols
                .iter()
                .map(|(name, st)| (name.to_string(), stats_json(st)))
                .collect::<serde_json::Map<_, _>>()
                .into();
        } else {
            let refs: Vec<(&str, &Stats)> = cols.iter().map(|(n, st)| (*n, st)).collect();
            print!("{}", table(&refs));
        }
    }
    if a.json {
        println!("{json}");
    }
    Ok(())
}

/// The figures of `table`, as numbers.
fn stats_json(s: &Stats) -> serde_json::Value {
    let summary = |x: &Summary| serde_json::json!({"mean": x.mean, "min": x.min, "max": x.max});
    let paths = |p: &PathStats| {
        serde_json::json!({
            "paths": p.paths, "edges": summary(&p.edges),
            "metres": summary(&p.metres), "words": summary(&p.words),
        })
    };
    serde_json::json!({
        "scans": s.scans, "viewpoints_per_scan": s.viewpoints_per_scan,
        "degree": s.degree, "edge_m": s.edge_m,
        "r2r": paths(&s.r2r), "reverie": paths(&s.reverie),
    })
}
