//! Splitting a house's viewpoints into floors by the height of the floor
//! under each camera (camera z minus camera height above the floor).
//!
//! Matterport floors sit ~3 m apart, a split level ~0.5 m above its floor, and
//! staircases put single viewpoints at every height in between, so a plain
//! gap rule would chain floors together through the stairs. Instead: find
//! dense levels (many viewpoints at nearly one height), merge levels closer
//! than a storey, and give every other viewpoint (stairs) to the nearest floor.

/// Viewpoints within this many metres of each other in floor height form one level.
const LEVEL_GAP_M: f64 = 0.25;
/// Levels closer than this are one storey (split levels, sunken rooms).
const STOREY_M: f64 = 1.5;

/// The floors of one house, lowest first.
#[derive(Debug, Clone, PartialEq)]
pub struct Floors {
    /// Floor index (0 = lowest) of each viewpoint, in input order.
    pub of_node: Vec<usize>,
    /// Mean floor height (m) of the viewpoints that defined each floor.
    pub height: Vec<f64>,
}

impl Floors {
    pub fn count(&self) -> usize {
        self.height.len()
    }
}

/// Assigns each viewpoint (given by its floor height in metres) to a floor.
pub fn assign_floors(floor_z: &[f64]) -> Floors {
    if floor_z.is_empty() {
        return Floors {
            of_node: vec![],
            height: vec![],
        };
    }
    let mut sorted: Vec<f64> = floor_z.to_vec();
    sorted.sort_by(f64::total_cmp);

    // Dense levels: runs of sorted heights with small gaps.
    let mut levels: Vec<Vec<f64>> = vec![vec![sorted[0]]];
    for w in sorted.windows(2) {
        if w[1] - w[0] > LEVEL_GAP_M {
            levels.push(vec![]);
        }
        levels.last_mut().unwrap().push(w[1]);
    }
    let min_size = 3.max(floor_z.len() / 25);
    let mut major: Vec<(f64, usize)> = levels
        .iter()
        .filter(|l| l.len() >= min_size)
        .map(|l| (mean(l), l.len()))
        .collect();
    if major.is_empty() {
        // No dense level at all (tiny graph): the largest run stands for one floor.
        let l = levels.iter().max_by_key(|l| l.len()).unwrap();
        major.push((mean(l), l.len()));
    }

    // Merge neighbouring levels less than a storey apart (weighted means).
    let mut floors: Vec<(f64, usize)> = vec![major[0]];
    for &(z, n) in &major[1..] {
        let last = floors.last_mut().unwrap();
        if z - last.0 < STOREY_M {
            let total = last.1 + n;
            last.0 = (last.0 * last.1 as f64 + z * n as f64) / total as f64;
            last.1 = total;
        } else {
            floors.push((z, n));
        }
    }
    let height: Vec<f64> = floors.iter().map(|f| f.0).collect();
    let of_node = floor_z.iter().map(|&z| nearest(&height, z)).collect();
    Floors { of_node, height }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn nearest(heights: &[f64], z: f64) -> usize {
    let mut best = 0;
    for (i, h) in heights.iter().enumerate() {
        if (h - z).abs() < (heights[best] - z).abs() {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_storeys_with_stairs_and_a_split_level() {
        // 10 at ground, 5 on a split level 0.5 m up, 4 stair steps, 8 upstairs.
        let mut z = vec![0.0; 10];
        z.extend([0.5; 5]);
        z.extend([1.0, 1.6, 2.2, 2.8]);
        z.extend([3.3; 8]);
        let f = assign_floors(&z);
        assert_eq!(f.count(), 2);
        assert!((f.height[0] - 2.5 / 15.0).abs() < 1e-9, "{:?}", f.height);
        assert!((f.height[1] - 3.3).abs() < 1e-9);
        // Stair steps go to the nearer floor: 1.0, 1.6 down; 2.2, 2.8 up.
        assert_eq!(&f.of_node[15..19], &[0, 0, 1, 1]);
        assert!(f.of_node[..15].iter().all(|&i| i == 0));
        assert!(f.of_node[19..].iter().all(|&i| i == 1));
    }

    #[test]
    fn single_floor_and_tiny_graphs() {
        assert_eq!(assign_floors(&[0.0, 0.1, -0.05]).count(), 1);
        assert_eq!(assign_floors(&[0.0]).of_node, vec![0]);
        assert_eq!(assign_floors(&[]).count(), 0);
    }
}
