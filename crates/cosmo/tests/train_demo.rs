//! The demo job at its smoke size: COSMO and DUET trained side by side
//! (two threads) end exactly where they end trained one after the other,
//! and the report carries every agent the JSON line of docs/training.md promises.

mod common;
use common::Tmp;

use cosmo::train::demo::{run_demo, DemoOptions};

#[test]
fn side_by_side_training_gives_the_sequential_results() {
    let a = Tmp::new("demo_side_by_side");
    let b = Tmp::new("demo_sequential");
    let run = |dir: &std::path::Path, sequential: bool| {
        run_demo(&DemoOptions {
            out_dir: dir.to_path_buf(),
            quick: true,
            quiet: true,
            sequential,
            force: false,
            device: Default::default(),
        })
        .unwrap()
    };
    let together = run(&a.0, false);
    let apart = run(&b.0, true);
    let (j, k) = (together.json(), apart.json());
    for key in ["cosmo", "duet", "baselines"] {
        assert_eq!(j[key], k[key], "{key}");
    }
    for name in ["random", "forward", "shortest-to-random"] {
        assert!(j["baselines"][name]["sr"].is_f64(), "{name}");
    }
    // Same training losses step by step, not only the same end metrics.
    for (x, y) in [
        (&together.cosmo, &apart.cosmo),
        (&together.duet, &apart.duet),
    ] {
        assert!(!x.outcome.finetune.losses.is_empty());
        assert_eq!(x.outcome.finetune.losses, y.outcome.finetune.losses);
    }
}
