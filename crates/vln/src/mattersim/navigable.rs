//! Upstream's pose rules and navigable-location geometry, operation for
//! operation in upstream's precisions (../shared/MATTERSIM.md, "Geometry"
//! and "Headings, elevations, actions"): glm float32 vectors, double
//! angles, a float32 `atan2f` for the relative heading, and a stable sort on
//! the angular distance. Emulating the float32 steps exactly is what makes
//! the numbers equal upstream's bit for bit; an f64 version gives the same
//! orders but floats up to 7e-4 rad apart.

use std::f64::consts::{FRAC_PI_2, PI};

use super::scans::SimScan;

/// Headings per turn in discretized mode (30 degrees apart).
pub const HEADING_COUNT: i64 = 12;
/// The elevation step in discretized mode (30 degrees).
pub const ELEVATION_INCREMENT: f64 = PI / 6.0;

/// A location as upstream's `ViewPoint`: id, raw JSON index, float32
/// position and the direction and distance from the agent.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewPoint {
    pub viewpoint_id: String,
    pub ix: u32,
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub rel_heading: f64,
    pub rel_elevation: f64,
    pub rel_distance: f64,
}

impl ViewPoint {
    /// The agent's own location: relative values all zero.
    pub fn here(scan: &SimScan, ix: u32) -> Self {
        let [x, y, z] = scan.pos[ix as usize];
        ViewPoint {
            viewpoint_id: scan.ids[ix as usize].clone(),
            ix,
            x,
            y,
            z,
            rel_heading: 0.0,
            rel_elevation: 0.0,
            rel_distance: 0.0,
        }
    }

    /// Upstream's sort key: angular distance from the camera's centre.
    fn angular_key(&self) -> f64 {
        (self.rel_heading * self.rel_heading + self.rel_elevation * self.rel_elevation).sqrt()
    }
}

/// The camera, as far as the geometry needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub vfov: f64,
    /// Keep only neighbours within the horizontal field of view.
    pub restricted: bool,
}

/// A heading, elevation and view index set by upstream's rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub heading: f64,
    pub elevation: f64,
    pub view_index: u32,
}

/// Upstream's `setHeadingElevation`. The heading is wrapped into
/// [0, 2 pi) by `fmod`; discretized, it snaps to the nearest of 12 and the
/// elevation to -30/0/30 degrees (limits ignored) with the matching view
/// index; continuous, the elevation is clamped and the view index kept.
pub fn set_pose(
    heading: f64,
    elevation: f64,
    discretized: bool,
    limits: (f64, f64),
    view_index: u32,
) -> Pose {
    let mut h = heading % (2.0 * PI);
    while h < 0.0 {
        h += 2.0 * PI;
    }
    if !discretized {
        return Pose {
            heading: h,
            elevation: elevation.min(limits.1).max(limits.0),
            view_index,
        };
    }
    let increment = 2.0 * PI / HEADING_COUNT as f64;
    // C's lround: halves away from zero, as f64::round.
    let mut step = (h / increment).round() as i64;
    if step == HEADING_COUNT {
        step = 0;
    }
    let step = step as u32;
    let (elevation, row) = if elevation < -ELEVATION_INCREMENT / 2.0 {
        (-ELEVATION_INCREMENT, 0)
    } else if elevation > ELEVATION_INCREMENT / 2.0 {
        (ELEVATION_INCREMENT, 2)
    } else {
        (0.0, 1)
    };
    Pose {
        heading: step as f64 * increment,
        elevation,
        view_index: step + row * HEADING_COUNT as u32,
    }
}

/// Upstream's `populateNavigable`: the current location first, then the
/// adjacent viewpoints (within the field of view when restricted), sorted
/// stably by angular distance from the camera's centre.
pub fn navigable_locations(
    scan: &SimScan,
    here: &ViewPoint,
    heading: f64,
    elevation: f64,
    camera: Camera,
) -> Vec<ViewPoint> {
    let adjusted = FRAC_PI_2 - heading;
    // glm::vec3 from doubles: each component rounded to float32.
    let cam = [adjusted.cos() as f32, adjusted.sin() as f32];
    let cos_half_hfov = (camera.vfov * camera.width as f64 / camera.height as f64 / 2.0).cos();
    let origin = scan.pos[here.ix as usize];
    let mut out = Vec::with_capacity(scan.adjacent[here.ix as usize].len() + 1);
    out.push(here.clone());
    for &j in &scan.adjacent[here.ix as usize] {
        let p = scan.pos[j as usize];
        let t = [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]];
        let rel_distance = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
        let len_xy = (t[0] * t[0] + t[1] * t[1]).sqrt();
        let rel_elevation = (t[2] as f64).atan2(len_xy as f64) - elevation;
        if camera.restricted {
            // glm::normalize(v) = v * (1 / sqrt(dot(v, v))), all float32; a
            // neighbour straight above has len_xy 0, a NaN angle, and is
            // dropped, as upstream's `>=` on NaN drops it.
            let inv = 1.0f32 / len_xy;
            let cos_angle = (t[0] * inv) * cam[0] + (t[1] * inv) * cam[1];
            if !((cos_angle as f64) >= cos_half_hfov) {
                continue;
            }
        }
        let rel_heading = (t[0] * cam[1] - t[1] * cam[0]).atan2(t[0] * cam[0] + t[1] * cam[1]);
        out.push(ViewPoint {
            viewpoint_id: scan.ids[j as usize].clone(),
            ix: j,
            x: p[0],
            y: p[1],
            z: p[2],
            rel_heading: rel_heading as f64,
            rel_elevation,
            rel_distance: rel_distance as f64,
        });
    }
    // Upstream's std::sort of at most 16 elements is an insertion sort, so
    // ties keep file order; Rust's sort_by is stable as well.
    out.sort_by(|a, b| a.angular_key().total_cmp(&b.angular_key()));
    out
}
