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

/// ln(w) for w in [1, 2] (Cephes' logf polynomial, about 1 ulp): the
/// mantissa is kept in [sqrt(1/2), sqrt 2] by halving w above sqrt 2.
#[inline(always)]
fn ln_1_2<const FMA: bool>(w: f32) -> f32 {
    let big = w > std::f32::consts::SQRT_2;
    let (m, e) = if big { (w * 0.5, 1.0f32) } else { (w, 0.0) };
    let x = m - 1.0;
    let z = x * x;
    let mut y = 7.037_683_6e-2f32;
    y = fma::<FMA>(y, x, -1.151_461e-1);
    y = fma::<FMA>(y, x, 1.167_699_9e-1);
    y = fma::<FMA>(y, x, -1.242_014_1e-1);
    y = fma::<FMA>(y, x, 1.424_932_3e-1);
    y = fma::<FMA>(y, x, -1.666_805_8e-1);
    y = fma::<FMA>(y, x, 2.000_071_4e-1);
    y = fma::<FMA>(y, x, -2.499_999_4e-1);
    y = fma::<FMA>(y, x, 3.333_333e-1);
    y = y * x * z;
    y = fma::<FMA>(e, LN2_LO, y);
    y = fma::<FMA>(-0.5, z, y);
    fma::<FMA>(e, LN2_HI, x + y)
}

/// ln(1 + u) for u in [0, 1], accurate for tiny u too: ln(w) u / (w - 1)
/// with w = 1 + u rounded (Goldberg's trick cancels w's rounding error).
#[inline(always)]
pub fn log1p_01<const FMA: bool>(u: f32) -> f32 {
    let w = 1.0 + u;
    let d = w - 1.0;
    if d == 0.0 {
        u
    } else {
        ln_1_2::<FMA>(w) * (u / d)
    }
}

#[cfg(test)]
mod tests {
    use crate::testutil::worst;

    #[test]
    fn log1p_matches_f64() {
        let mut errs = Vec::new();
        let mut u = 0f32;
        while u <= 1.0 {
            for v in [u, u * 1e-6, u * 1e-30] {
                let want = (v as f64).ln_1p();
                for got in [super::log1p_01::<false>(v), super::log1p_01::<true>(v)] {
                    let err = (got as f64 - want).abs() / want.max(1e-300);
                    errs.push(if v == 0.0 { got.abs() as f64 } else { err });
                }
            }
            u += 0.000_913;
        }
        let worst = worst(errs);
        assert!(worst < 3e-7, "worst relative error {worst}");
        assert_eq!(super::log1p_01::<true>(1.0), std::f32::consts::LN_2);
    }

    #[test]
    fn matches_std_exp() {
        let mut errs = Vec::new();
        let mut x = -80.0f32;
        while x < 80.0 {
            for got in [super::exp::<false>(x), super::exp::<true>(x)] {
                let want = (x as f64).exp();
                errs.push(((got as f64 - want) / want).abs());
            }
            x += 0.0137;
        }
        let worst = worst(errs);
        assert!(worst < 4e-7, "worst relative error {worst}");
        assert_eq!(super::exp::<false>(0.0), 1.0);
        assert!(super::exp::<true>(-1000.0) < 1e-37);
    }
}
