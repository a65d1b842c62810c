//! Branch-free exp for lanes of f32 that LLVM vectorises (one AVX-512
//! register per 16 lanes). Cephes' expf polynomial: about 1 ulp on the
//! range used, against a libm call per element otherwise.

const LOG2E: f32 = std::f32::consts::LOG2_E;
// ln 2 split in two so that x - n ln2 is exact for the n that occur.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
// 1.5 * 2^23: adding it rounds to the nearest integer, kept in the low mantissa bits.
const ROUND: f32 = 12_582_912.0;

/// a * b + c, fused where the caller's instruction set has FMA (a libm
/// call otherwise, so `FMA` is false there).
#[inline(always)]
pub fn fma<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// exp(x), inputs clamped to [-87.3, 88.3] (below: about 1e-38 instead of a denormal or 0).
#[inline(always)]
pub fn exp<const FMA: bool>(x: f32) -> f32 {
    let x = x.clamp(-87.3, 88.3);
    let r = fma::<FMA>(x, LOG2E, ROUND);
    let n = r - ROUND;
    let k = r.to_bits().wrapping_sub(ROUND.to_bits()) as i32; // the integer n
    let f = fma::<FMA>(-n, LN2_LO, fma::<FMA>(-n, LN2_HI, x));
    let mut p = 1.987_569_1e-4f32;
    p = fma::<FMA>(p, f, 1.398_2e-3);
    p = fma::<FMA>(p, f, 8.333_452e-3);
    p = fma::<FMA>(p, f, 4.166_579_6e-2);
    p = fma::<FMA>(p, f, 1.666_666_5e-1);
    p = fma::<FMA>(p, f, 0.5);
    let e = fma::<FMA>(p, f * f, f + 1.0);
    let scale = f32::from_bits(((k + 127) as u32) << 23);
    e * scale
}

#[cfg(test)]
mod tests {
    #[test]
    fn matches_std_exp() {
        let mut worst = 0f32;
        let mut x = -80.0f32;
        while x < 80.0 {
            for got in [super::exp::<false>(x), super::exp::<true>(x)] {
                let want = (x as f64).exp();
                worst = worst.max(((got as f64 - want) / want).abs() as f32);
            }
            x += 0.0137;
        }
        assert!(worst < 4e-7, "worst relative error {worst}");
        assert_eq!(super::exp::<false>(0.0), 1.0);
        assert!(super::exp::<true>(-1000.0) < 1e-37);
    }
}
