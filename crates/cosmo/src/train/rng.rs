//! Counter-based randomness: every draw of training step `s` comes from a
//! stream keyed by (seed, purpose, s), so the whole data order and every
//! sample are functions of the step number and resuming needs no RNG state
//! beyond the step itself.

/// burn's own random draws (weight initialisation, dropout masks) come from
/// one process-wide generator that `Device::seed` resets. Hold this guard
/// while seeding it and drawing from it, so that runs training side by side
/// in threads (the demo) never re-seed it in the middle of each other's
/// initialisation. Training draws nothing from it when dropout is 0.
pub fn burn_rng_lock() -> std::sync::MutexGuard<'static, ()> {
    static BURN_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());
    BURN_RNG.lock().unwrap_or_else(|e| e.into_inner())
}

/// A model built by `init` whose initial weights do not matter (a
/// checkpoint fills them; a test compares the model with itself): its draws
/// from burn's generator, eager in the state-space blocks and lazy in the
/// rest, are all made now, under [`burn_rng_lock`], so that they never land
/// in the middle of another thread's seeded initialisation and change it.
pub fn init_unseeded<M: burn::module::Module>(init: impl FnOnce() -> M) -> M {
    let _rng = burn_rng_lock();
    let m = init();
    super::schedule::materialize(&m);
    m
}

/// SplitMix64: tiny, fast, and its whole state is one u64.
#[derive(Clone, Debug)]
pub struct Rng {
    state: u64,
}

fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Purposes of the streams (distinct keys keep them independent).
pub mod purpose {
    pub const DATA_ORDER: u64 = 1;
    pub const SAMPLE: u64 = 2;
    pub const MASK: u64 = 3;
    pub const TASK: u64 = 4;
    pub const DROPOUT: u64 = 5;
    pub const INIT: u64 = 6;
    pub const ENDPOINT: u64 = 7;
    /// Seeds of the shares of a data-parallel step (`train::parallel`).
    pub const SHARD: u64 = 8;
}

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng {
            state: mix(seed ^ 0x9E37_79B9_7F4A_7C15),
        }
    }

    /// The stream for (seed, purpose, index).
    pub fn stream(seed: u64, purpose: u64, index: u64) -> Self {
        Rng::new(
            mix(mix(seed).wrapping_add(purpose.wrapping_mul(0xD6E8_FEB8_6659_FD93)))
                .wrapping_add(index),
        )
    }

    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix(self.state)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in 0..n (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.uniform() * n as f64) as usize % n.max(1)
    }

    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i + 1);
            v.swap(i, j);
        }
    }

    /// Index drawn from unnormalised weights, each with probability
    /// proportional to its weight; a weight that is not a positive finite
    /// number is never drawn (a NaN score must not pass for a choice), and
    /// None when no weight is (the caller decides what that means).
    pub fn weighted(&mut self, w: &[f64]) -> Option<usize> {
        let usable = |x: f64| x.is_finite() && x > 0.0;
        let total: f64 = w.iter().copied().filter(|x| usable(*x)).sum();
        let mut x = self.uniform() * total;
        let mut last = None;
        for (i, wi) in w.iter().enumerate() {
            if usable(*wi) {
                last = Some(i);
                if x < *wi {
                    return last;
                }
                x -= wi;
            }
        }
        // Rounding can leave a remainder past the last weight.
        last
    }
}

/// Epoch-shuffled data order as a pure function of (seed, position): the
/// item at global sample position `p` is item `perm_e[p % n]` of epoch
/// `e = p / n`, so a batch is determined by the step alone.
#[derive(Clone, Debug)]
pub struct DataOrder {
    seed: u64,
    n: usize,
    epoch: u64,
    perm: Vec<usize>,
}

impl DataOrder {
    pub fn new(seed: u64, n: usize) -> Self {
        let mut o = DataOrder {
            seed,
            n,
            epoch: u64::MAX,
            perm: Vec::new(),
        };
        o.load_epoch(0);
        o
    }

    fn load_epoch(&mut self, e: u64) {
        if self.epoch != e {
            self.perm = (0..self.n).collect();
            Rng::stream(self.seed, purpose::DATA_ORDER, e).shuffle(&mut self.perm);
            self.epoch = e;
        }
    }

    /// Items of the batch of `size` at training step `step` (0-based).
    pub fn batch(&mut self, step: u64, size: usize) -> Vec<usize> {
        (0..size as u64)
            .map(|k| {
                let p = step * size as u64 + k;
                self.load_epoch(p / self.n as u64);
                self.perm[(p % self.n as u64) as usize]
            })
            .collect()
    }

    /// Epoch of the first sample of step `step`.
    pub fn epoch_of(&self, step: u64, size: usize) -> u64 {
        step * size as u64 / self.n.max(1) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::Rng;

    #[test]
    fn weighted_draws_by_weight_and_never_a_nan_one() {
        let mut rng = Rng::stream(1, 2, 3);
        let mut counts = [0usize; 4];
        let n = 40_000;
        for _ in 0..n {
            counts[rng.weighted(&[0.0, 1.0, f64::NAN, 3.0]).unwrap()] += 1;
        }
        assert_eq!(counts[0] + counts[2], 0, "{counts:?}");
        // 1 : 3 by hand; 4 standard deviations of a binomial(40000, 1/4).
        let sd = (n as f64 * 0.25 * 0.75).sqrt();
        assert!(
            (counts[1] as f64 - n as f64 / 4.0).abs() < 4.0 * sd,
            "{counts:?}"
        );
        for w in [vec![], vec![0.0, -1.0], vec![f64::NAN, f64::INFINITY]] {
            assert_eq!(rng.weighted(&w), None, "{w:?}");
        }
    }
}
