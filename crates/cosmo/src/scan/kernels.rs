//! CPU kernels of the fused selective scan, on plain slices.
//!
//! Channels are processed in blocks of `W = 16` lanes (one AVX-512 register):
//! u, delta and y are contiguous along E, so a block loads them directly and
//! the state of a block is N registers' worth; no horizontal sums in the
//! forward pass. Work is split over (batch item, channel chunk) with rayon.
//! The backward pass recomputes a block's states (cheaper than storing
//! [batch, T, E, N] in the forward pass), then runs the reverse recurrence.

// Lane loops index several arrays at once; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

use crate::simd::dispatch;
use crate::simd::exp::{exp, fma};
use rayon::prelude::*;

/// Lanes per channel block.
pub const W: usize = 16;
type Lanes = [f32; W];
const ZERO: Lanes = [0.0; W];

/// A [batch, T, X] view with unit stride on X (Flex views such as narrowed
/// columns need no copy).
#[derive(Clone, Copy)]
pub struct Seq<'a> {
    pub data: &'a [f32],
    pub offset: usize,
    pub batch_stride: usize,
    pub t_stride: usize,
}

impl<'a> Seq<'a> {
    /// A contiguous [batch, t, x] buffer.
    pub fn contiguous(data: &'a [f32], t: usize, x: usize) -> Self {
        Seq {
            data,
            offset: 0,
            batch_stride: t * x,
            t_stride: x,
        }
    }
    #[inline(always)]
    fn row(&self, bi: usize, t: usize) -> usize {
        self.offset + bi * self.batch_stride + t * self.t_stride
    }
    /// Lanes x0..x0+w of row (bi, t), zero beyond w.
    #[inline(always)]
    fn lanes(&self, bi: usize, t: usize, x0: usize, w: usize) -> Lanes {
        let s = self.row(bi, t) + x0;
        if w == W {
            // fixed-size copy: a register load, not a memcpy call
            return self.data[s..s + W].try_into().unwrap();
        }
        let mut out = ZERO;
        out[..w].copy_from_slice(&self.data[s..s + w]);
        out
    }
}

/// Problem sizes and inputs shared by all kernels. `a` is [E, N] row-major,
/// `d` is `[E]` (only used by the full scan).
#[derive(Clone, Copy)]
pub struct ScanInputs<'a> {
    pub batch: usize,
    pub steps: usize,
    pub channels: usize,
    pub state: usize,
    pub u: Seq<'a>,
    pub delta: Seq<'a>,
    pub a: &'a [f32],
    pub b: Seq<'a>,
}

/// Output pointer shared by tasks that write disjoint elements.
#[derive(Clone, Copy)]
struct Out(*mut f32);
unsafe impl Send for Out {}
unsafe impl Sync for Out {}
impl Out {
    /// Safety: `i` in bounds, and no other task writes element `i`.
    #[inline(always)]
    unsafe fn write(self, i: usize, v: f32) {
        unsafe { *self.0.add(i) = v }
    }
    /// The first `w` lanes at i.. (one vector store when w = W). `v` by
    /// value: a reference would pin the caller's accumulator to the stack.
    /// Safety: as `write`, for i..i + w.
    #[inline(always)]
    unsafe fn write_lanes(self, i: usize, v: Lanes, w: usize) {
        unsafe {
            if w == W {
                std::ptr::copy_nonoverlapping(v.as_ptr(), self.0.add(i), W);
            } else {
                for (j, x) in v.iter().take(w).enumerate() {
                    *self.0.add(i + j) = *x;
                }
            }
        }
    }
}

fn blocks(channels: usize) -> usize {
    channels.div_ceil(W)
}

/// a[e0 .. e0+w, k] laid out as N rows of lanes (zero lanes beyond w:
/// exp(0) = 1 and zero inputs keep padded lanes at h = 0).
fn a_block(inp: &ScanInputs, e0: usize, w: usize, al: &mut [Lanes]) {
    let n = inp.state;
    for (k, row) in al.iter_mut().enumerate() {
        *row = ZERO;
        for j in 0..w {
            row[j] = inp.a[(e0 + j) * n + k];
        }
    }
}

/// One step of the recurrence for one state row: h = exp(dl a) h + du b_k.
/// Returns exp(dl a) for the backward pass.
#[inline(always)]
fn advance<const F: bool>(h: &mut Lanes, ak: &Lanes, dl: &Lanes, du: &Lanes, bk: f32) -> Lanes {
    let mut e = ZERO;
    for j in 0..W {
        e[j] = flush(exp::<F>(dl[j] * ak[j]));
        h[j] = flush(fma::<F>(e[j], h[j], du[j] * bk));
    }
    e
}

/// Zero below 1e-30: a state that decays over many steps would otherwise
/// reach denormals, which cost ~100 cycles per operation on x86.
#[inline(always)]
fn flush(x: f32) -> f32 {
    if x.abs() < 1e-30 {
        0.0
    } else {
        x
    }
}

/// acc + s x
#[inline(always)]
fn add_scaled<const F: bool>(mut acc: Lanes, x: &Lanes, s: f32) -> Lanes {
    for j in 0..W {
        acc[j] = fma::<F>(s, x[j], acc[j]);
    }
    acc
}

#[inline(always)]
fn mul(x: &Lanes, y: &Lanes) -> Lanes {
    let mut o = ZERO;
    for j in 0..W {
        o[j] = x[j] * y[j];
    }
    o
}

/// Forward pass of one channel block: writes y (if `c`, `d` given) or the
/// final state h_T (into `h`).
#[inline(always)]
fn forward_block<const F: bool>(
    inp: &ScanInputs,
    cd: Option<(Seq, &[f32])>,
    bi: usize,
    blk: usize,
    h: &mut [Lanes],
    al: &mut [Lanes],
    y: Out,
) {
    let (n, e_all) = (inp.state, inp.channels);
    let e0 = blk * W;
    let w = W.min(e_all - e0);
    a_block(inp, e0, w, al);
    let (h, al) = (&mut h[..n], &al[..n]);
    h.iter_mut().for_each(|r| *r = ZERO);
    let mut dv = ZERO;
    if let Some((_, d)) = cd {
        dv[..w].copy_from_slice(&d[e0..e0 + w]);
    }
    for t in 0..inp.steps {
        let dl = inp.delta.lanes(bi, t, e0, w);
        let uu = inp.u.lanes(bi, t, e0, w);
        let du = mul(&dl, &uu);
        let brow = &inp.b.data[inp.b.row(bi, t)..][..n];
        match cd {
            Some((c, _)) => {
                let crow = &c.data[c.row(bi, t)..][..n];
                let mut acc = mul(&dv, &uu);
                for k in 0..n {
                    advance::<F>(&mut h[k], &al[k], &dl, &du, brow[k]);
                    acc = add_scaled::<F>(acc, &h[k], crow[k]);
                }
                unsafe { y.write_lanes((bi * inp.steps + t) * e_all + e0, acc, w) };
            }
            None => {
                for k in 0..n {
                    advance::<F>(&mut h[k], &al[k], &dl, &du, brow[k]);
                }
            }
        }
    }
    if cd.is_none() {
        // h_T into [batch, E, N]
        for j in 0..w {
            for k in 0..n {
                unsafe { y.write((bi * e_all + e0 + j) * n + k, h[k][j]) };
            }
        }
    }
}

fn forward_impl(inp: &ScanInputs, cd: Option<(Seq, &[f32])>, out: &mut [f32]) {
    let nb = blocks(inp.channels);
    let ptr = Out(out.as_mut_ptr());
    (0..inp.batch * nb).into_par_iter().for_each_init(
        || (vec![ZERO; inp.state], vec![ZERO; inp.state]),
        |(h, al), task| {
            let (bi, blk) = (task / nb, task % nb);
            dispatch!(FMA => forward_block::<FMA>(inp, cd, bi, blk, h, al, ptr));
        },
    );
}

/// y [batch, T, E] of the full scan.
pub fn forward(inp: &ScanInputs, c: Seq, d: &[f32]) -> Vec<f32> {
    let mut y = vec![0f32; inp.batch * inp.steps * inp.channels];
    forward_impl(inp, Some((c, d)), &mut y);
    y
}

/// h_T [batch, E, N].
pub fn forward_final_state(inp: &ScanInputs) -> Vec<f32> {
    let mut h = vec![0f32; inp.batch * inp.channels * inp.state];
    forward_impl(inp, None, &mut h);
    h
}

/// Gradients of a scan. `gc`, `gd` are empty for the final-state variant.
pub struct ScanGrads {
    pub gu: Vec<f32>,
    pub gdelta: Vec<f32>,
    pub ga: Vec<f32>,
    pub gb: Vec<f32>,
    pub gc: Vec<f32>,
    pub gd: Vec<f32>,
}

/// Upstream gradient: dL/dy ([batch, T, E]) with c and d, or dL/dh_T
/// ([batch, E, N] contiguous).
#[derive(Clone, Copy)]
pub enum Upstream<'a> {
    Output {
        gy: Seq<'a>,
        c: Seq<'a>,
        d: &'a [f32],
    },
    FinalState {
        gh: &'a [f32],
    },
}

/// Per-task scratch of the backward pass, reused across its blocks.
struct Scratch {
    al: Vec<Lanes>,    // [N]
    hs: Vec<Lanes>,    // [(T + 1) * N] states h_0..h_T
    decay: Vec<Lanes>, // [T * N] exp(delta_t a)
    gh: Vec<Lanes>,    // [N] dL/dh carried backwards
    ga: Vec<Lanes>,    // [N] per block
    gb: Vec<Lanes>,    // [T * N] lane partial sums over the chunk's blocks
    gc: Vec<Lanes>,    // [T * N]
}

/// Disjoint outputs of the backward tasks.
#[derive(Clone, Copy)]
struct BwdOut {
    gu: Out,
    gdelta: Out,
    ga_part: Out, // [batch, E, N]
    gd_part: Out, // [batch, E]
    gb_part: Out, // [batch, chunks, T, N]
    gc_part: Out, // [batch, chunks, T, N]
}

/// dL/dy_t's share of row k: dL/dc_t[k] (lane partial sums) and dL/dh_t.
/// Lanes go through parameters so LLVM knows they do not alias.
#[inline(always)]
fn output_step<const F: bool>(gc: &mut Lanes, gh: &mut Lanes, g: &Lanes, ht: &Lanes, ck: f32) {
    for j in 0..W {
        gc[j] = fma::<F>(g[j], ht[j], gc[j]);
        gh[j] = fma::<F>(g[j], ck, gh[j]);
    }
}

/// One reverse step of state row k, given gh = dL/dh_t[k]: accumulates
/// dL/da, dL/db (lane partials), the decay's dL/ddelta and sum_k gh b_k,
/// and moves gh to dL/dh_{t-1}[k].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn reverse_step<const F: bool>(
    gh: &mut Lanes,
    ga: &mut Lanes,
    gb: &mut Lanes,
    mut gdl: Lanes,
    mut sb: Lanes,
    hp: &Lanes,
    e: &Lanes,
    a: &Lanes,
    dl: &Lanes,
    du: &Lanes,
    bk: f32,
) -> (Lanes, Lanes) {
    for j in 0..W {
        let gde = gh[j] * hp[j] * e[j]; // dL/d(delta a)
        gdl[j] = fma::<F>(gde, a[j], gdl[j]);
        ga[j] = fma::<F>(gde, dl[j], ga[j]);
        gb[j] = fma::<F>(gh[j], du[j], gb[j]);
        sb[j] = fma::<F>(gh[j], bk, sb[j]);
        gh[j] = flush(gh[j] * e[j]);
    }
    (gdl, sb)
}

#[inline(always)]
fn backward_block<const F: bool>(
    inp: &ScanInputs,
    up: Upstream,
    bi: usize,
    blk: usize,
    s: &mut Scratch,
    o: BwdOut,
) {
    let (n, t_all, e_all) = (inp.state, inp.steps, inp.channels);
    let e0 = blk * W;
    let w = W.min(e_all - e0);
    a_block(inp, e0, w, &mut s.al);
    let al = &s.al[..n];
    // Recompute and keep the states and decays of this block.
    s.hs[..n].iter_mut().for_each(|r| *r = ZERO);
    for t in 0..t_all {
        let dl = inp.delta.lanes(bi, t, e0, w);
        let du = mul(&dl, &inp.u.lanes(bi, t, e0, w));
        let brow = &inp.b.data[inp.b.row(bi, t)..][..n];
        let (prev, next) = s.hs[t * n..(t + 2) * n].split_at_mut(n);
        let decay = &mut s.decay[t * n..][..n];
        for k in 0..n {
            next[k] = prev[k];
            decay[k] = advance::<F>(&mut next[k], &al[k], &dl, &du, brow[k]);
        }
    }
    // Reverse pass.
    let (ga, gh) = (&mut s.ga[..n], &mut s.gh[..n]);
    ga.iter_mut().for_each(|r| *r = ZERO);
    let mut dv = ZERO;
    match up {
        Upstream::Output { d, .. } => {
            gh.iter_mut().for_each(|r| *r = ZERO);
            dv[..w].copy_from_slice(&d[e0..e0 + w]);
        }
        Upstream::FinalState { gh: g } => {
            for (k, row) in gh.iter_mut().enumerate() {
                *row = ZERO;
                for j in 0..w {
                    row[j] = g[(bi * e_all + e0 + j) * n + k];
                }
            }
        }
    }
    let mut gd_acc = ZERO;
    for t in (0..t_all).rev() {
        let dl = inp.delta.lanes(bi, t, e0, w);
        let uu = inp.u.lanes(bi, t, e0, w);
        let du = mul(&dl, &uu);
        let brow = &inp.b.data[inp.b.row(bi, t)..][..n];
        let (hp, ht) = s.hs[t * n..(t + 2) * n].split_at(n);
        let decay = &s.decay[t * n..][..n];
        let gb = &mut s.gb[t * n..][..n];
        let mut gdl = ZERO; // dL/ddelta through the decay
        let mut sb = ZERO; // sum_k dL/dh_k * b_k: shared by dL/ddelta and dL/du
        let mut gul = ZERO;
        match up {
            Upstream::Output { gy, c, .. } => {
                // y_t = c_t . h_t + d u_t feeds dL/dh_t, dL/dc_t, dL/dd and dL/du.
                let g = gy.lanes(bi, t, e0, w);
                let crow = &c.data[c.row(bi, t)..][..n];
                let gc = &mut s.gc[t * n..][..n];
                gul = mul(&g, &dv);
                for j in 0..W {
                    gd_acc[j] = fma::<F>(g[j], uu[j], gd_acc[j]);
                }
                for k in 0..n {
                    output_step::<F>(&mut gc[k], &mut gh[k], &g, &ht[k], crow[k]);
                    (gdl, sb) = reverse_step::<F>(
                        &mut gh[k], &mut ga[k], &mut gb[k], gdl, sb, &hp[k], &decay[k], &al[k],
                        &dl, &du, brow[k],
                    );
                }
            }
            Upstream::FinalState { .. } => {
                for k in 0..n {
                    (gdl, sb) = reverse_step::<F>(
                        &mut gh[k], &mut ga[k], &mut gb[k], gdl, sb, &hp[k], &decay[k], &al[k],
                        &dl, &du, brow[k],
                    );
                }
            }
        }
        for j in 0..W {
            gdl[j] = fma::<F>(sb[j], uu[j], gdl[j]);
            gul[j] = fma::<F>(sb[j], dl[j], gul[j]);
        }
        let row = (bi * t_all + t) * e_all + e0;
        unsafe {
            o.gdelta.write_lanes(row, gdl, w);
            o.gu.write_lanes(row, gul, w);
        }
    }
    unsafe { o.gd_part.write_lanes(bi * e_all + e0, gd_acc, w) };
    for j in 0..w {
        for k in 0..n {
            unsafe { o.ga_part.write((bi * e_all + e0 + j) * n + k, ga[k][j]) };
        }
    }
}

/// Backward of either scan variant.
pub fn backward(inp: &ScanInputs, up: Upstream) -> ScanGrads {
    let (bs, t_all, e_all, n) = (inp.batch, inp.steps, inp.channels, inp.state);
    let nb = blocks(e_all);
    // Enough tasks to balance the pool, few enough that the per-chunk partial
    // sums of gb/gc stay small.
    let chunks = (4 * rayon::current_num_threads())
        .div_ceil(bs.max(1))
        .clamp(1, nb.max(1));
    let per_chunk = nb.div_ceil(chunks);
    let chunks = nb.div_ceil(per_chunk.max(1)).max(1);
    let bte = bs * t_all * e_all;
    let (mut gu, mut gdelta) = (vec![0f32; bte], vec![0f32; bte]);
    let mut ga_part = vec![0f32; bs * e_all * n];
    let mut gd_part = vec![0f32; bs * e_all];
    let tn = t_all * n;
    let mut gb_part = vec![0f32; bs * chunks * tn];
    let mut gc_part = vec![0f32; bs * chunks * tn];
    let o = BwdOut {
        gu: Out(gu.as_mut_ptr()),
        gdelta: Out(gdelta.as_mut_ptr()),
        ga_part: Out(ga_part.as_mut_ptr()),
        gd_part: Out(gd_part.as_mut_ptr()),
        gb_part: Out(gb_part.as_mut_ptr()),
        gc_part: Out(gc_part.as_mut_ptr()),
    };
    let full = matches!(up, Upstream::Output { .. });
    (0..bs * chunks).into_par_iter().for_each(|task| {
        let (bi, ch) = (task / chunks, task % chunks);
        let mut s = Scratch {
            al: vec![ZERO; n],
            hs: vec![ZERO; (t_all + 1) * n],
            decay: vec![ZERO; tn],
            gh: vec![ZERO; n],
            ga: vec![ZERO; n],
            gb: vec![ZERO; tn],
            gc: vec![ZERO; if full { tn } else { 0 }],
        };
        let blk_range = ch * per_chunk..((ch + 1) * per_chunk).min(nb);
        dispatch!(FMA => {
            for blk in blk_range.clone() {
                backward_block::<FMA>(inp, up, bi, blk, &mut s, o);
            }
        });
        // Lane sums of this chunk's gb/gc into its partial slot.
        let base = (bi * chunks + ch) * tn;
        for i in 0..tn {
            unsafe {
                o.gb_part.write(base + i, s.gb[i].iter().sum());
                if full {
                    o.gc_part.write(base + i, s.gc[i].iter().sum());
                }
            }
        }
    });
    // Reduce the partials (small: batch * chunks * T * N and batch * E * N).
    let reduce_chunks = |part: &[f32]| -> Vec<f32> {
        let mut out = vec![0f32; bs * tn];
        for bi in 0..bs {
            for ch in 0..chunks {
                let src = &part[(bi * chunks + ch) * tn..][..tn];
                out[bi * tn..][..tn]
                    .iter_mut()
                    .zip(src)
                    .for_each(|(o, s)| *o += s);
            }
        }
        out
    };
    let reduce_batch = |part: &[f32], len: usize| -> Vec<f32> {
        let mut out = vec![0f32; len];
        for src in part.chunks_exact(len) {
            out.iter_mut().zip(src).for_each(|(o, s)| *o += s);
        }
        out
    };
    ScanGrads {
        gu,
        gdelta,
        ga: reduce_batch(&ga_part, e_all * n),
        gb: reduce_chunks(&gb_part),
        gc: if full {
            reduce_chunks(&gc_part)
        } else {
            Vec::new()
        },
        gd: if full {
            reduce_batch(&gd_part, e_all)
        } else {
            Vec::new()
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::worst;

    /// The portable path (no FMA, baseline ISA) agrees with the dispatched one.
    #[test]
    fn portable_path_matches_dispatched() {
        let (bs, t, e, n) = (2, 6, 21, 3);
        let val = |i: usize| ((i * 7919 % 101) as f32 / 50.0) - 1.0;
        let u: Vec<f32> = (0..bs * t * e).map(val).collect();
        let delta: Vec<f32> = (0..bs * t * e).map(|i| val(i + 3).abs() + 0.1).collect();
        let a: Vec<f32> = (0..e * n).map(|i| -val(i + 5).abs() - 0.2).collect();
        let b: Vec<f32> = (0..bs * t * n).map(|i| val(i + 11)).collect();
        let c: Vec<f32> = (0..bs * t * n).map(|i| val(i + 13)).collect();
        let d: Vec<f32> = (0..e).map(|i| val(i + 17)).collect();
        let inp = ScanInputs {
            batch: bs,
            steps: t,
            channels: e,
            state: n,
            u: Seq::contiguous(&u, t, e),
            delta: Seq::contiguous(&delta, t, e),
            a: &a,
            b: Seq::contiguous(&b, t, n),
        };
        let cs = Seq::contiguous(&c, t, n);
        let want = forward(&inp, cs, &d);
        let mut got = vec![0f32; want.len()];
        let (mut h, mut al) = (vec![ZERO; n], vec![ZERO; n]);
        for bi in 0..bs {
            for blk in 0..blocks(e) {
                forward_block::<false>(
                    &inp,
                    Some((cs, &d)),
                    bi,
                    blk,
                    &mut h,
                    &mut al,
                    Out(got.as_mut_ptr()),
                );
            }
        }
        let worst = worst(got.iter().zip(&want).map(|(g, w)| (g - w).abs()));
        assert!(worst < 1e-5, "portable forward differs by {worst}");
    }
}
