//! Synthetic worlds: generated houses, panoramic features and grounded
//! instructions, in the real on-disk formats.
//!
//! [`generate`] builds a [`SynthWorld`] in memory (training code can use it
//! in-process); [`write::write_world`] writes it as a dataset folder that the
//! real loaders read unchanged. Everything is deterministic for a seed:
//! every house, episode and viewpoint draws from its own seeded stream.
//!
//! Splits follow R2R: val_seen uses training houses (new paths), val_unseen
//! and test use houses never seen in training. `train_aug` plays the part
//! of PREVALENT's augmented data for pretraining: more paths in the
//! training houses and in houses of its own, present only when
//! `aug_paths > 0`.

pub mod house;
pub mod language;
pub mod objects;
pub mod paths;
pub mod render;
pub mod rng;
pub mod stats;
pub mod write;

use rayon::prelude::*;

pub use house::House;
pub use render::{Embeddings, ObjectRows};

#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    pub seed: u64,
    pub houses: usize,
    /// Width of the "ViT" part of a view feature.
    pub feature_dim: usize,
    /// Width of the "ImageNet logits" part (1000 as in DUET; 0 for none).
    pub logit_dim: usize,
    /// R2R and REVERIE paths per training house (train split).
    pub train_paths: usize,
    /// Paths per training house in val_seen.
    pub val_seen_paths: usize,
    /// Paths per unseen house (val_unseen, test).
    pub unseen_paths: usize,
    pub instructions_per_path: usize,
    /// Fraction of houses held out for val_unseen, and again for test.
    pub unseen_fraction: f64,
    /// Extra houses whose paths go to `train_aug` only, generated after the
    /// `houses` others so that those stay as they are.
    pub aug_houses: usize,
    /// `train_aug` paths per training house and per augmentation house,
    /// drawn after a house's other paths (which stay as they are).
    pub aug_paths: usize,
}

impl Default for SynthConfig {
    /// The demo world: modest enough for a CPU to learn in minutes.
    fn default() -> Self {
        SynthConfig {
            seed: 0,
            houses: 60,
            feature_dim: 768,
            logit_dim: 1000,
            train_paths: 30,
            val_seen_paths: 3,
            unseen_paths: 20,
            instructions_per_path: 3,
            unseen_fraction: 0.15,
            aug_houses: 0,
            aug_paths: 0,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Split {
    Train,
    ValSeen,
    ValUnseen,
    Test,
    /// Augmented training data (pretraining's, as PREVALENT's for DUET).
    TrainAug,
}

pub const SPLITS: [Split; 5] = [
    Split::Train,
    Split::ValSeen,
    Split::ValUnseen,
    Split::Test,
    Split::TrainAug,
];

impl Split {
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::ValSeen => "val_seen",
            Split::ValUnseen => "val_unseen",
            Split::Test => "test",
            Split::TrainAug => "train_aug",
        }
    }
}

/// One generated episode, ready to serialise.
#[derive(Clone, Debug)]
pub struct SynthItem {
    pub split: Split,
    pub house: usize,
    pub path_id: u64,
    /// Viewpoint indices into the house (the ids are `house.viewpoints[i].id`).
    pub path: Vec<usize>,
    pub heading: f64,
    pub distance: f64,
    pub instructions: Vec<String>,
    /// REVERIE: index of the target in `house.objects`.
    pub target: Option<usize>,
}

#[derive(Clone, Debug)]
pub struct SynthWorld {
    pub config: SynthConfig,
    pub houses: Vec<House>,
    /// The split a house belongs to: Train (also used by ValSeen and
    /// TrainAug), ValUnseen, Test, or TrainAug for the augmentation houses.
    pub house_split: Vec<Split>,
    pub r2r: Vec<SynthItem>,
    pub reverie: Vec<SynthItem>,
    pub embeddings: Embeddings,
}

impl SynthWorld {
    pub fn house(&self, scan: &str) -> Option<&House> {
        self.houses.iter().find(|h| h.scan == scan)
    }
    pub fn r2r_split(&self, s: Split) -> impl Iterator<Item = &SynthItem> {
        self.r2r.iter().filter(move |i| i.split == s)
    }
    pub fn reverie_split(&self, s: Split) -> impl Iterator<Item = &SynthItem> {
        self.reverie.iter().filter(move |i| i.split == s)
    }
    /// (36, feature_dim + logit_dim) row-major features of a viewpoint.
    pub fn view_features(&self, house: usize, vp: usize) -> Vec<f32> {
        render::view_features(&self.embeddings, &self.houses[house], vp, self.config.seed)
    }
    pub fn object_features(&self, house: usize, vp: usize) -> ObjectRows {
        render::object_features(&self.embeddings, &self.houses[house], vp, self.config.seed)
    }
}

const HOUSE_STREAM: u64 = 10;
const R2R_STREAM: u64 = 11;
const REVERIE_STREAM: u64 = 12;

/// Which split each house belongs to: the last of the `houses` are held
/// out; the `aug_houses` after them are TrainAug's.
pub fn house_splits(cfg: &SynthConfig) -> Vec<Split> {
    let n = cfg.houses;
    let held = if n >= 3 {
        ((n as f64 * cfg.unseen_fraction).round() as usize).max(1)
    } else {
        0
    };
    (0..n)
        .map(|i| {
            if i + 2 * held < n {
                Split::Train
            } else if i + held < n {
                Split::ValUnseen
            } else {
                Split::Test
            }
        })
        .chain(std::iter::repeat_n(Split::TrainAug, cfg.aug_houses))
        .collect()
}

/// Path ids: unique per dataset, in generation order, train_aug's after all
/// the others (so that those keep the ids of the world without it).
fn number_paths(items: &mut [SynthItem]) {
    let mut next = 1;
    for aug in [false, true] {
        for it in items
            .iter_mut()
            .filter(|i| (i.split == Split::TrainAug) == aug)
        {
            it.path_id = next;
            next += 1;
        }
    }
}

/// Generates a world (houses in parallel; the result does not depend on the
/// thread count).
pub fn generate(cfg: &SynthConfig) -> SynthWorld {
    let splits = house_splits(cfg);
    let per_house: Vec<(House, Vec<SynthItem>, Vec<SynthItem>)> = (0..splits.len())
        .into_par_iter()
        .map(|i| {
            let mut hr = rng::stream(cfg.seed, HOUSE_STREAM, i as u64);
            let scan = rng::scan_id(&mut hr, 11);
            let house = house::generate_house(&mut hr, scan);
            let items = |stream: u64, reverie: bool| {
                let mut r = rng::stream(cfg.seed, stream, i as u64);
                let plan: Vec<(Split, usize)> = match splits[i] {
                    Split::Train => vec![
                        (Split::Train, cfg.train_paths),
                        (Split::ValSeen, cfg.val_seen_paths),
                        (Split::TrainAug, cfg.aug_paths),
                    ],
                    Split::TrainAug => vec![(Split::TrainAug, cfg.aug_paths)],
                    s => vec![(s, cfg.unseen_paths)],
                };
                let mut out = Vec::new();
                for (split, n) in plan {
                    let eps = if reverie {
                        paths::reverie_episodes(&house, n, cfg.instructions_per_path, &mut r)
                    } else {
                        paths::r2r_episodes(&house, n, cfg.instructions_per_path, &mut r)
                    };
                    out.extend(eps.into_iter().map(|e| SynthItem {
                        split,
                        house: i,
                        path_id: 0,
                        path: e.path,
                        heading: e.heading,
                        distance: e.distance,
                        instructions: e.instructions,
                        target: e.target,
                    }));
                }
                out
            };
            let r2r = items(R2R_STREAM, false);
            let rev = items(REVERIE_STREAM, true);
            (house, r2r, rev)
        })
        .collect();
    let mut houses = Vec::with_capacity(splits.len());
    let (mut r2r, mut reverie) = (Vec::new(), Vec::new());
    for (h, a, b) in per_house {
        houses.push(h);
        r2r.extend(a);
        reverie.extend(b);
    }
    number_paths(&mut r2r);
    number_paths(&mut reverie);
    SynthWorld {
        config: cfg.clone(),
        houses,
        house_split: splits,
        r2r,
        reverie,
        embeddings: Embeddings::new(cfg.feature_dim, cfg.logit_dim),
    }
}
