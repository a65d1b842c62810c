//! Paper-sized COSMO on this machine, medians over repeats (the measuring
//! code lives in `cosmo::bench`, shared with `cosmo bench`): text encoding
//! (40 tokens), one navigation step on the paper's probe (text already
//! encoded, a fresh episode state per repeat), and one teacher-forced
//! training step on a 6-step episode at batch 8 (forward, backward, AdamW).
//! Run: cargo bench -p cosmo --bench model

use cosmo::bench::{self, Repeats};

fn main() {
    let r = bench::run(Repeats::default(), Default::default(), Default::default())
        .expect("the CPU device opens");
    println!(
        "COSMO, {} backend, {} threads, medians (ms)",
        r.backend, r.threads
    );
    println!(
        "text encoding: batch 1 {:.1}, batch 8 {:.1}",
        r.text_encode_ms_b1, r.text_encode_ms_b8
    );
    println!(
        "navigation step: batch 1 {:.1}, batch 8 {:.1}",
        r.nav_step_ms_b1, r.nav_step_ms_b8
    );
    println!(
        "training step (6-step episode, batch 8): {:.0}",
        r.train_step_ms_b8
    );
}
