//! World (metres, z up) to picture (pixels, y down) for a top-down view.

/// An axis-aligned rectangle in picture pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    pub x: f64,
    pub y: f64,
    pub w: f64,
    pub h: f64,
}

/// Top-down projection: world x goes right, world y goes up the picture,
/// one uniform scale so distances and angles are true to the house.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// World x at the picture's left edge of the drawing area.
    pub min_x: f64,
    /// World y at the top edge of the drawing area.
    pub max_y: f64,
    /// Pixels per metre.
    pub scale: f64,
    /// Picture position of (min_x, max_y).
    pub left: f64,
    pub top: f64,
}

impl Projection {
    /// The projection that fits the world box `[min_x, max_x] x [min_y, max_y]`
    /// into `area`, centred, with equal scale on both axes.
    pub fn fit(min_x: f64, max_x: f64, min_y: f64, max_y: f64, area: Rect) -> Self {
        // A degenerate box (one viewpoint, a straight corridor) still gets a
        // finite scale: treat each side as at least one metre.
        let wx = (max_x - min_x).max(1.0);
        let wy = (max_y - min_y).max(1.0);
        let scale = (area.w / wx).min(area.h / wy);
        let left = area.x + (area.w - (max_x - min_x) * scale) / 2.0;
        let top = area.y + (area.h - (max_y - min_y) * scale) / 2.0;
        Projection {
            min_x,
            max_y,
            scale,
            left,
            top,
        }
    }

    /// Picture position of the world point (x, y).
    pub fn project(&self, x: f64, y: f64) -> (f64, f64) {
        (
            self.left + (x - self.min_x) * self.scale,
            self.top + (self.max_y - y) * self.scale,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_centres_and_keeps_aspect() {
        // A 10 m x 5 m box in a 200 x 200 area: 20 px/m, 100 px tall, 50 px down.
        let p = Projection::fit(
            -5.0,
            5.0,
            0.0,
            5.0,
            Rect {
                x: 10.0,
                y: 20.0,
                w: 200.0,
                h: 200.0,
            },
        );
        assert_eq!(p.scale, 20.0);
        assert_eq!(p.project(-5.0, 5.0), (10.0, 70.0));
        assert_eq!(p.project(5.0, 0.0), (210.0, 170.0));
        assert_eq!(p.project(0.0, 2.5), (110.0, 120.0));
    }
}
