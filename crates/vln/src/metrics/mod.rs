//! The standard VLN evaluator (DESIGN §4): per-item R2R and REVERIE metrics
//! on graph indices, means, and the file-level scoring pipeline in [`score`].
//!
//! Conventions (those of the reference evaluators): distances are graph
//! shortest-path distances; success radius 3 m; P is the flattened
//! trajectory with consecutive repeats (turns in place) collapsed, so both
//! prediction formats give the same P; `steps` counts the moves in P.

pub mod bbox;
pub mod ground_truth;
pub mod score;

use serde::Serialize;

use crate::graph::ScanGraph;

/// Success radius of R2R (metres).
pub const SUCCESS_RADIUS: f64 = 3.0;

/// Per-item R2R metrics, as fractions (success 0/1, spl in [0, 1], metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct R2rScores {
    pub ne: f64,
    pub oe: f64,
    pub sr: f64,
    pub osr: f64,
    pub spl: f64,
    pub ndtw: f64,
    pub sdtw: f64,
    pub cls: f64,
    pub tl: f64,
    pub steps: f64,
}

/// Per-item REVERIE metrics, as fractions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReverieScores {
    pub sr: f64,
    pub osr: f64,
    pub spl: f64,
    pub rgs: f64,
    pub rgspl: f64,
    pub tl: f64,
    pub steps: f64,
}

/// Sum of shortest-path distances between consecutive viewpoints.
pub fn path_length(g: &ScanGraph, p: &[usize]) -> f64 {
    p.windows(2).map(|w| g.distance(w[0], w[1])).sum()
}

/// Dynamic time warping cost between P and R with cost d.
pub fn dtw(g: &ScanGraph, p: &[usize], r: &[usize]) -> f64 {
    // One rolling row of the (|P|+1) x (|R|+1) table.
    let m = r.len();
    let mut prev = vec![f64::INFINITY; m + 1];
    let mut cur = vec![f64::INFINITY; m + 1];
    prev[0] = 0.0;
    for &pi in p {
        cur[0] = f64::INFINITY;
        for j in 1..=m {
            let best = prev[j].min(cur[j - 1]).min(prev[j - 1]);
            cur[j] = g.distance(pi, r[j - 1]) + best;
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[m]
}

/// Normalised DTW: exp(-DTW / (3 |R|)).
pub fn ndtw(g: &ScanGraph, p: &[usize], r: &[usize]) -> f64 {
    (-dtw(g, p, r) / (SUCCESS_RADIUS * r.len() as f64)).exp()
}

/// Coverage weighted by length score (Jain et al. 2019).
pub fn cls(g: &ScanGraph, p: &[usize], r: &[usize]) -> f64 {
    let pc = r
        .iter()
        .map(|&ri| {
            let near = p
                .iter()
                .map(|&pi| g.distance(ri, pi))
                .fold(f64::INFINITY, f64::min);
            (-near / SUCCESS_RADIUS).exp()
        })
        .sum::<f64>()
        / r.len() as f64;
    let epl = pc * path_length(g, r);
    let tl = path_length(g, p);
    let denom = epl + (epl - tl).abs();
    // 0/0 only when both lengths are 0 (start == goal, no move): a perfect match.
    let ls = if denom > 0.0 { epl / denom } else { 1.0 };
    pc * ls
}

fn spl_like(hit: f64, l_r: f64, tl: f64) -> f64 {
    hit * l_r / tl.max(l_r).max(0.01)
}

/// R2R metrics of trajectory `p` against ground-truth path `r` (both
/// non-empty graph-index paths).
pub fn r2r_item(g: &ScanGraph, p: &[usize], r: &[usize]) -> R2rScores {
    let goal = *r.last().expect("non-empty reference path");
    let ne = g.distance(*p.last().expect("non-empty trajectory"), goal);
    let oe = p
        .iter()
        .map(|&x| g.distance(x, goal))
        .fold(f64::INFINITY, f64::min);
    let sr = f64::from(ne < SUCCESS_RADIUS);
    let tl = path_length(g, p);
    let l_r = path_length(g, r);
    let nd = ndtw(g, p, r);
    R2rScores {
        ne,
        oe,
        sr,
        osr: f64::from(oe < SUCCESS_RADIUS),
        spl: spl_like(sr, l_r, tl),
        ndtw: nd,
        sdtw: sr * nd,
        cls: cls(g, p, r),
        tl,
        steps: (p.len() - 1) as f64,
    }
}

/// REVERIE metrics: success is ending on a goal viewpoint of the target
/// object, grounding success is predicting its id.
pub fn reverie_item(
    g: &ScanGraph,
    p: &[usize],
    r: &[usize],
    goals: &[usize],
    object_hit: bool,
) -> ReverieScores {
    let last = *p.last().expect("non-empty trajectory");
    let sr = f64::from(goals.contains(&last));
    let osr = f64::from(p.iter().any(|x| goals.contains(x)));
    let tl = path_length(g, p);
    let l_r = path_length(g, r);
    let rgs = f64::from(object_hit);
    ReverieScores {
        sr,
        osr,
        spl: spl_like(sr, l_r, tl),
        rgs,
        rgspl: spl_like(rgs, l_r, tl),
        tl,
        steps: (p.len() - 1) as f64,
    }
}

/// R2R means: rates x100, distances in metres, steps per episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct R2rMeans {
    pub ne: f64,
    pub oe: f64,
    pub sr: f64,
    pub osr: f64,
    pub spl: f64,
    pub ndtw: f64,
    pub sdtw: f64,
    pub cls: f64,
    pub tl: f64,
    pub steps: f64,
}

/// REVERIE means: rates x100, distances in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReverieMeans {
    pub sr: f64,
    pub osr: f64,
    pub spl: f64,
    pub rgs: f64,
    pub rgspl: f64,
    pub tl: f64,
    pub steps: f64,
}

fn mean<T>(xs: &[T], f: impl Fn(&T) -> f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    xs.iter().map(f).sum::<f64>() / xs.len() as f64
}

impl R2rMeans {
    pub fn of(items: &[R2rScores]) -> Self {
        R2rMeans {
            ne: mean(items, |s| s.ne),
            oe: mean(items, |s| s.oe),
            sr: 100.0 * mean(items, |s| s.sr),
            osr: 100.0 * mean(items, |s| s.osr),
            spl: 100.0 * mean(items, |s| s.spl),
            ndtw: 100.0 * mean(items, |s| s.ndtw),
            sdtw: 100.0 * mean(items, |s| s.sdtw),
            cls: 100.0 * mean(items, |s| s.cls),
            tl: mean(items, |s| s.tl),
            steps: mean(items, |s| s.steps),
        }
    }
}

impl ReverieMeans {
    pub fn of(items: &[ReverieScores]) -> Self {
        ReverieMeans {
            sr: 100.0 * mean(items, |s| s.sr),
            osr: 100.0 * mean(items, |s| s.osr),
            spl: 100.0 * mean(items, |s| s.spl),
            rgs: 100.0 * mean(items, |s| s.rgs),
            rgspl: 100.0 * mean(items, |s| s.rgspl),
            tl: mean(items, |s| s.tl),
            steps: mean(items, |s| s.steps),
        }
    }
}
