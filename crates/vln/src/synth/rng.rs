//! Seeded randomness for the generator. Every house, path and viewpoint draws
//! from its own stream derived from (seed, purpose, index), so the output is
//! identical for a seed whatever the thread count or generation order.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// splitmix64 finaliser: decorrelates nearby seeds.
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A stream for `(seed, purpose, index)`.
pub fn stream(seed: u64, purpose: u64, index: u64) -> StdRng {
    StdRng::seed_from_u64(mix(mix(seed ^ mix(purpose)) ^ index))
}

pub fn uniform(rng: &mut StdRng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

pub fn chance(rng: &mut StdRng, p: f64) -> bool {
    rng.random::<f64>() < p
}

pub fn below(rng: &mut StdRng, n: usize) -> usize {
    rng.random_range(0..n)
}

pub fn pick<'a, T>(rng: &mut StdRng, xs: &'a [T]) -> &'a T {
    &xs[below(rng, xs.len())]
}

pub fn shuffle<T>(rng: &mut StdRng, xs: &mut [T]) {
    for i in (1..xs.len()).rev() {
        xs.swap(i, rng.random_range(0..=i));
    }
}

/// Lower-case hex id of `n` digits, like Matterport viewpoint ids.
pub fn hex_id(rng: &mut StdRng, n: usize) -> String {
    const HEX: &[u8] = b"0123456789abcdef";
    (0..n).map(|_| HEX[below(rng, 16)] as char).collect()
}

/// Alphanumeric id of `n` characters, like Matterport scan ids.
pub fn scan_id(rng: &mut StdRng, n: usize) -> String {
    const AL: &[u8] = b"0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz";
    (0..n).map(|_| AL[below(rng, AL.len())] as char).collect()
}
