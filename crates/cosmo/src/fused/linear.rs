//! y = x W + b on f32 rows for inference: no weight repacking, and the
//! column blocks of a big product shared with the other core.
//!
//! gemm-common (which burn-flex calls) computes a row-major product
//! column-major, with the output width as its vector dimension. When that
//! width is not a multiple of 16 (every 312-wide projection of the
//! paper-sized model), it copies ("prepacks") the whole weight matrix on
//! every call: `perf` put 17.7% of a batch-1 step's samples in gemm's
//! packing loop, against 42% in its microkernels.
//!
//! Splitting the columns into a multiple-of-16 block and a narrow tail lets
//! gemm read the wide block in place (the tail's copy is k x (n mod 16)).
//! Up to 48 rows (gemm's own threshold for packing the weight per block,
//! 8 x its 6-column kernel) nothing of the weight is copied; above that
//! gemm packs per block, and burn's one prepack is as cheap.
//!
//! On one core that alone is a small gain (`cargo bench -p cosmo --bench
//! linear`, rows x k x n, this vs burn's: 10x312x312 1.32x, 37x312x312
//! 1.08x, 37x312x1200 1.06x, 37x1200x312 0.98x, 200x312x1200 1.08x; the
//! unpacked weight rows stride through memory, which a long k pays for).
//! What it buys is the split: on the side-by-side pools a product of 2 M
//! multiply-adds or more goes out in 64-column blocks that the other core
//! takes while it would otherwise wait ([`par::share_blocks`]).

use crate::par;

/// Output columns gemm reads in place: its f32 vector width on AVX-512.
const LANES: usize = 16;

/// burn-flex's threshold for handing a matmul to rayon; below it, one thread.
const PARALLEL_MACS: usize = 192 * 192 * 192;

/// Whether [`linear_rows`] beats burn's linear: always when gemm reads the
/// whole weight in place (n a multiple of 16: it also folds the bias add
/// in), else up to gemm's 48-row packing threshold.
pub fn unpacked_pays(rows: usize, n: usize) -> bool {
    n.is_multiple_of(LANES) || rows <= 48
}

/// `x` `[rows, k]` row-major, `w` `[k, n]` row-major, `b` `[n]`: x w + b, `[rows, n]`.
pub fn linear_rows(x: &[f32], rows: usize, w: &[f32], k: usize, n: usize, b: &[f32]) -> Vec<f32> {
    assert_eq!(x.len(), rows * k, "linear: x must be [rows, k]");
    assert_eq!(w.len(), k * n, "linear: weight must be [k, n]");
    assert_eq!(b.len(), n, "linear: bias must be [n]");
    let mut y = Vec::with_capacity(rows * n);
    for _ in 0..rows {
        y.extend_from_slice(b);
    }
    if rows == 0 || n == 0 {
        return y;
    }
    let parallelism = if rows * k * n >= PARALLEL_MACS {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    };
    let wide = n / LANES * LANES;
    let out = Out(y.as_mut_ptr());
    // SAFETY (every call): the column ranges are disjoint and in bounds.
    let block =
        |c0: usize, c1: usize| unsafe { columns(x, rows, w, k, n, out, c0, c1, parallelism) };
    if rows * k * n >= SHARE_MACS && wide >= 2 * BLOCK {
        // Column blocks for the two cores; the tail goes with the last.
        let blocks = wide / BLOCK;
        par::share_blocks(blocks, |i| {
            let c1 = if i + 1 == blocks { n } else { (i + 1) * BLOCK };
            block(i * BLOCK, c1)
        });
    } else {
        block(0, n);
    }
    y
}

/// Products at least this big are shared with the other pool, in blocks of
/// this many columns (gemm's 64-row kernel in its transposed terms).
const SHARE_MACS: usize = 1 << 21;
const BLOCK: usize = 64;

/// y's base pointer, shared by the column blocks (they write disjoint columns).
#[derive(Clone, Copy)]
struct Out(*mut f32);
unsafe impl Send for Out {}
unsafe impl Sync for Out {}

/// y[:, c0..c1] += x w[:, c0..c1], in the column split described above
/// (a multiple-of-16 block and a narrow tail).
///
/// SAFETY: `out` points at y [rows, n]; no other writer touches y's columns
/// c0..c1 meanwhile.
#[allow(clippy::too_many_arguments)]
unsafe fn columns(
    x: &[f32],
    rows: usize,
    w: &[f32],
    k: usize,
    n: usize,
    out: Out,
    c0: usize,
    c1: usize,
    parallelism: gemm::Parallelism,
) {
    let split = c0 + (c1 - c0) / LANES * LANES;
    for (a, b) in [(c0, split), (split, c1)] {
        if b == a {
            continue;
        }
        // SAFETY: x [rows, k], w's column block a..b and y's, all in bounds
        // (lengths asserted by the caller); y is aliased by neither x nor w.
        unsafe {
            gemm::gemm(
                rows,
                b - a,
                k,
                out.0.add(a),
                1,
                n as isize,
                true,
                x.as_ptr(),
                1,
                k as isize,
                w.as_ptr().add(a),
                1,
                n as isize,
                1.0,
                1.0,
                false,
                false,
                false,
                parallelism,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::worst;

    /// Naive triple loop in f64.
    fn naive(x: &[f32], rows: usize, w: &[f32], k: usize, n: usize, b: &[f32]) -> Vec<f32> {
        let mut y = vec![0f32; rows * n];
        for r in 0..rows {
            for j in 0..n {
                let mut s = b[j] as f64;
                for i in 0..k {
                    s += x[r * k + i] as f64 * w[i * n + j] as f64;
                }
                y[r * n + j] = s as f32;
            }
        }
        y
    }

    fn values(len: usize, seed: u32) -> Vec<f32> {
        (0..len)
            .map(|i| {
                ((i as u32).wrapping_mul(2654435761).wrapping_add(seed) % 1000) as f32 / 500.0 - 1.0
            })
            .collect()
    }

    #[test]
    fn matches_a_naive_product_across_widths_and_row_counts() {
        // Widths below, at and off the 16-column split, rows on both sides
        // of the 48-row packing threshold, depths across gemm's k blocking.
        for &(rows, k, n) in &[
            (1, 7, 3),
            (3, 312, 312),
            (37, 312, 312),
            (37, 312, 16),
            (10, 1200, 312),
            (49, 20, 624),
            (80, 624, 36),
            (296, 312, 1200),
        ] {
            let (x, w, b) = (values(rows * k, 1), values(k * n, 2), values(n, 3));
            let got = linear_rows(&x, rows, &w, k, n, &b);
            let want = naive(&x, rows, &w, k, n, &b);
            let worst = worst(got.iter().zip(&want).map(|(g, w)| (g - w).abs()));
            assert!(
                worst < 1e-3 * (k as f64).sqrt(),
                "{rows}x{k}x{n}: off by {worst}"
            );
        }
    }

    #[test]
    fn no_rows_give_an_empty_output() {
        assert!(linear_rows(&[], 0, &values(12, 1), 3, 4, &values(4, 2)).is_empty());
    }
}
