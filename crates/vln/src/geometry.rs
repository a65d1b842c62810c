//! Panorama geometry (DESIGN §3): the 36 discretized views, the candidate
//! rule that assigns each navigable neighbour to one view, and angle features
//! relative to an arbitrary heading/elevation.
//!
//! Heading is measured from +y toward +x (turning right is positive),
//! elevation is positive up; all angles are radians.

use std::f64::consts::{PI, TAU};

use serde::Serialize;

/// Views per panorama: 12 headings x 3 elevations.
pub const NUM_VIEWS: usize = 36;
/// Headings per elevation row.
pub const VIEWS_PER_ROW: usize = 12;
/// 30 degrees, the spacing of headings and elevations.
pub const VIEW_STEP: f64 = PI / 6.0;
/// Half the horizontal field of view: 640x480 camera, vertical FOV 60 deg.
pub const HALF_HFOV: f64 = 40.0 * PI / 180.0;

/// Heading of view `ix`: (ix % 12) * 30 deg.
#[inline]
pub fn view_heading(ix: usize) -> f64 {
    (ix % VIEWS_PER_ROW) as f64 * VIEW_STEP
}

/// Elevation of view `ix`: (ix / 12 - 1) * 30 deg (row 0 looks down).
#[inline]
pub fn view_elevation(ix: usize) -> f64 {
    ((ix / VIEWS_PER_ROW) as f64 - 1.0) * VIEW_STEP
}

/// Wraps an angle into [0, 2 pi).
#[inline]
pub fn wrap_2pi(a: f64) -> f64 {
    let r = a.rem_euclid(TAU);
    if r >= TAU {
        0.0
    } else {
        r
    }
}

/// Wraps an angle into (-pi, pi].
#[inline]
pub fn wrap_pi(a: f64) -> f64 {
    let r = wrap_2pi(a);
    if r > PI {
        r - TAU
    } else {
        r
    }
}

/// Absolute heading of a displacement (dx, dy), in [0, 2 pi).
#[inline]
pub fn heading_of(dx: f64, dy: f64) -> f64 {
    wrap_2pi(dx.atan2(dy))
}

/// Elevation of a displacement: atan2(dz, |dxy|).
#[inline]
pub fn elevation_of(dx: f64, dy: f64, dz: f64) -> f64 {
    dz.atan2(dx.hypot(dy))
}

/// Heading and elevation of the direction from position `a` to `b` (for two
/// viewpoints of a graph: [`ScanGraph::direction`](crate::graph::ScanGraph::direction)).
pub fn direction(a: [f64; 3], b: [f64; 3]) -> (f64, f64) {
    let (dx, dy, dz) = (b[0] - a[0], b[1] - a[1], b[2] - a[2]);
    (heading_of(dx, dy), elevation_of(dx, dy, dz))
}

/// The 4-d angle feature [sin h, cos h, sin e, cos e].
#[inline]
pub fn angle_feature(heading: f64, elevation: f64) -> [f32; 4] {
    [
        heading.sin() as f32,
        heading.cos() as f32,
        elevation.sin() as f32,
        elevation.cos() as f32,
    ]
}

/// Angle feature of (heading, elevation) relative to a base direction.
#[inline]
pub fn relative_angle_feature(
    heading: f64,
    elevation: f64,
    base_heading: f64,
    base_elevation: f64,
) -> [f32; 4] {
    angle_feature(heading - base_heading, elevation - base_elevation)
}

/// Angle features of the 36 views relative to a base direction (the first
/// four entries of DESIGN §5's 7-d view location feature).
pub fn view_angle_features(base_heading: f64, base_elevation: f64) -> [[f32; 4]; NUM_VIEWS] {
    std::array::from_fn(|ix| {
        relative_angle_feature(
            view_heading(ix),
            view_elevation(ix),
            base_heading,
            base_elevation,
        )
    })
}

/// Index of the view closest to a heading at elevation 0 (the middle row),
/// i.e. the view the agent faces after turning to `heading`.
pub fn view_index_facing(heading: f64) -> usize {
    VIEWS_PER_ROW + ((wrap_2pi(heading) / VIEW_STEP).round() as usize % VIEWS_PER_ROW)
}

/// A navigable neighbour as seen from a panorama.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Candidate {
    /// Graph index of the neighbour.
    pub viewpoint: usize,
    /// The view (0..36) the neighbour is assigned to.
    pub view_index: usize,
    /// Absolute heading of the direction to it, [0, 2 pi).
    pub heading: f64,
    /// Absolute elevation of the direction to it.
    pub elevation: f64,
    /// Euclidean distance (metres).
    pub distance: f64,
}

/// Candidates of the viewpoint at position `p`, one per neighbour
/// `(graph index, position)` in the order given: among the views whose
/// horizontal field of view contains the neighbour, the one with the
/// smallest angular offset, first index on ties.
pub fn compute_candidates(
    p: [f64; 3],
    neighbours: impl IntoIterator<Item = (usize, [f64; 3])>,
) -> Vec<Candidate> {
    let cos_half = HALF_HFOV.cos();
    neighbours
        .into_iter()
        .map(|(j, q)| {
            let (dx, dy, dz) = (q[0] - p[0], q[1] - p[1], q[2] - p[2]);
            let hyp = dx.hypot(dy);
            let (tx, ty) = if hyp > 0.0 {
                (dx / hyp, dy / hyp)
            } else {
                (0.0, 1.0)
            };
            let elevation = dz.atan2(hyp);
            let mut best = (f64::INFINITY, 0usize);
            for ix in 0..NUM_VIEWS {
                let h = view_heading(ix);
                let (cx, cy) = (h.sin(), h.cos());
                let dot = cx * tx + cy * ty;
                if dot < cos_half {
                    continue;
                }
                // Positive when the target is to the camera's right.
                let rel_h = (tx * cy - ty * cx).atan2(dot);
                let rel_e = elevation - view_elevation(ix);
                let off = (rel_h * rel_h + rel_e * rel_e).sqrt();
                if off < best.0 {
                    best = (off, ix);
                }
            }
            Candidate {
                viewpoint: j,
                view_index: best.1,
                heading: heading_of(dx, dy),
                elevation,
                distance: (dx * dx + dy * dy + dz * dz).sqrt(),
            }
        })
        .collect()
}
