//! Tokenising every instruction of every real split: one-by-one on one
//! thread, and batched on the rayon pool. Prints the median of 5 runs per
//! split. `COSMO_DATA` (default ../shared/data) holds the real files.
//!
//!     COSMO_DATA=../shared/data cargo bench -p vln --bench tokenize

use std::path::PathBuf;
use std::time::Instant;

use vln::annotations::{annotation_file, load_episodes, Task, SPLITS};
use vln::tokenizer::InstrTokenizer;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let data =
        PathBuf::from(std::env::var("COSMO_DATA").unwrap_or_else(|_| "../shared/data".into()));
    let data = if data.is_relative() {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(data)
    } else {
        data
    };
    let tok = InstrTokenizer::from_vocab(data.join("bert/vocab.txt")).expect("vocab.txt");
    println!("rayon threads: {}", rayon::current_num_threads());
    println!(
        "{:<20} {:>8} {:>12} {:>12} {:>8}",
        "split", "instrs", "seq ms", "batch ms", "ratio"
    );
    for (task, name) in [(Task::R2r, "R2R"), (Task::Reverie, "REVERIE")] {
        for split in SPLITS {
            let file = annotation_file(&data, task, split).expect("annotation file");
            let eps = load_episodes(task, &file).expect("episodes");
            let texts: Vec<&str> = eps
                .iter()
                .flat_map(|e| e.instructions.iter().map(String::as_str))
                .collect();
            let (mut seq, mut par) = (Vec::new(), Vec::new());
            for _ in 0..5 {
                let t = Instant::now();
                let n: usize = texts.iter().map(|s| tok.encode(s).unwrap().len()).sum();
                seq.push(t.elapsed().as_secs_f64() * 1e3);
                let t = Instant::now();
                let m: usize = tok.encode_batch(&texts).unwrap().iter().map(Vec::len).sum();
                par.push(t.elapsed().as_secs_f64() * 1e3);
                assert_eq!(n, m);
            }
            let (s, p) = (median(seq), median(par));
            println!(
                "{:<20} {:>8} {:>12.1} {:>12.1} {:>8.2}",
                format!("{name}_{split}"),
                texts.len(),
                s,
                p,
                s / p
            );
        }
    }
}
