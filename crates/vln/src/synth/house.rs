//! House layout: rooms along a hallway on one or two floors, viewpoints on a
//! jittered ~2 m grid inside each room, doors joining rooms, objects along the
//! walls. Coordinates are metres, z up; heading is measured from +y toward +x.

use rand::rngs::StdRng;

use super::objects::{categories_for, Attributes, RoomKind, CATEGORIES, COLOURS};
use super::rng::{below, chance, hex_id, pick, shuffle, uniform};

/// Height of one storey (m).
pub const STOREY: f64 = 3.0;
/// Grid step for viewpoints inside rooms (m).
const STEP: f64 = 2.0;

#[derive(Clone, Debug)]
pub struct Room {
    pub kind: RoomKind,
    /// Floor of the room (the bottom floor for the stairs).
    pub floor: u8,
    pub min: [f64; 2],
    pub max: [f64; 2],
    pub vps: Vec<usize>,
}

impl Room {
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.min[0] && x <= self.max[0] && y >= self.min[1] && y <= self.max[1]
    }
}

#[derive(Clone, Debug)]
pub struct Viewpoint {
    pub id: String,
    pub room: usize,
    pub floor: u8,
    /// Camera position (floor height + camera height).
    pub pos: [f64; 3],
    /// Camera height above the floor.
    pub height: f64,
}

/// A doorway between two rooms, crossed by the edge `vps`.
#[derive(Clone, Debug)]
pub struct Door {
    pub rooms: [usize; 2],
    pub vps: [usize; 2],
    /// Centre of the opening (1 m above its floor).
    pub pos: [f64; 3],
}

#[derive(Clone, Debug)]
pub struct Object {
    /// Id, unique within the house (REVERIE objId).
    pub id: u32,
    pub category: usize,
    pub attrs: Attributes,
    pub room: usize,
    /// Centre position.
    pub pos: [f64; 3],
    /// Width and height (m).
    pub size: [f64; 2],
}

#[derive(Clone, Debug)]
pub struct House {
    pub scan: String,
    pub rooms: Vec<Room>,
    pub viewpoints: Vec<Viewpoint>,
    /// Sorted neighbour lists; the graph is undirected and connected.
    pub adj: Vec<Vec<usize>>,
    pub doors: Vec<Door>,
    pub objects: Vec<Object>,
}

pub fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Heading of the horizontal direction a -> b (from +y toward +x), radians.
pub fn heading_to(a: [f64; 3], b: [f64; 3]) -> f64 {
    (b[0] - a[0]).atan2(b[1] - a[1])
}

impl House {
    pub fn n(&self) -> usize {
        self.viewpoints.len()
    }
    pub fn edge_len(&self, a: usize, b: usize) -> f64 {
        dist(self.viewpoints[a].pos, self.viewpoints[b].pos)
    }
    pub fn room_of(&self, vp: usize) -> &Room {
        &self.rooms[self.viewpoints[vp].room]
    }
    /// Viewpoints in line of sight of `vp`: its room and its graph neighbours.
    pub fn visible(&self, vp: usize, other: usize) -> bool {
        vp != other
            && (self.viewpoints[vp].room == self.viewpoints[other].room
                || self.adj[vp].contains(&other))
    }
    /// Viewpoint of the object's room closest to it (where an R2R path that
    /// stops "next to" it ends).
    pub fn nearest_vp(&self, obj: usize) -> usize {
        let o = &self.objects[obj];
        *self.rooms[o.room]
            .vps
            .iter()
            .min_by(|&&a, &&b| {
                hdist(self.viewpoints[a].pos, o.pos)
                    .total_cmp(&hdist(self.viewpoints[b].pos, o.pos))
            })
            .expect("rooms have viewpoints")
    }
}

/// Horizontal distance.
pub fn hdist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

struct Builder<'r> {
    rng: &'r mut StdRng,
    house: House,
    next_obj: u32,
}

/// Generates one house from its own random stream.
pub fn generate_house(rng: &mut StdRng, scan: String) -> House {
    let house = House {
        scan,
        rooms: vec![],
        viewpoints: vec![],
        adj: vec![],
        doors: vec![],
        objects: vec![],
    };
    let next_obj = 1 + below(rng, 50) as u32;
    let mut b = Builder {
        rng,
        house,
        next_obj,
    };
    let floors = if chance(b.rng, 0.4) { 2 } else { 1 };
    let mut hall_first = Vec::new();
    let mut hall_width = 0.0;
    for f in 0..floors {
        let kinds = floor_kinds(b.rng, floors, f);
        let w = uniform(b.rng, 1.9, 2.5);
        if f == 0 {
            hall_width = w;
        }
        hall_first.push(b.floor(f, kinds, if floors == 2 { hall_width } else { w }));
    }
    if floors == 2 {
        b.stairs(hall_width, &hall_first);
    }
    for r in 0..b.house.rooms.len() {
        b.furnish(r);
    }
    for a in &mut b.house.adj {
        a.sort_unstable();
        a.dedup();
    }
    b.house
}

fn floor_kinds(rng: &mut StdRng, floors: u8, f: u8) -> Vec<RoomKind> {
    use RoomKind::*;
    let (mut must, fill): (Vec<RoomKind>, &[RoomKind]) = match (floors, f) {
        (1, _) => (
            vec![LivingRoom, Kitchen, Bedroom, Bathroom],
            &[
                Bedroom, Bathroom, DiningRoom, Office, Laundry, Entryway, Bedroom,
            ],
        ),
        (_, 0) => (
            vec![LivingRoom, Kitchen],
            &[DiningRoom, Office, Bathroom, Laundry, Entryway],
        ),
        _ => (
            vec![Bedroom, Bathroom],
            &[Bedroom, Bedroom, Bathroom, Office, Laundry],
        ),
    };
    let extra = 1 + below(rng, if floors == 1 { 4 } else { 4 });
    for _ in 0..extra {
        must.push(*pick(rng, fill));
    }
    shuffle(rng, &mut must);
    must
}

impl Builder<'_> {
    fn add_room(&mut self, kind: RoomKind, floor: u8, min: [f64; 2], max: [f64; 2]) -> usize {
        self.house.rooms.push(Room {
            kind,
            floor,
            min,
            max,
            vps: vec![],
        });
        self.house.rooms.len() - 1
    }

    fn add_vp(&mut self, room: usize, floor: u8, x: f64, y: f64, z_floor: f64) -> usize {
        let height = uniform(self.rng, 1.45, 1.6);
        let id = hex_id(self.rng, 32);
        self.house.viewpoints.push(Viewpoint {
            id,
            room,
            floor,
            pos: [x, y, z_floor + height],
            height,
        });
        self.house.adj.push(vec![]);
        let v = self.house.viewpoints.len() - 1;
        self.house.rooms[room].vps.push(v);
        v
    }

    fn edge(&mut self, a: usize, b: usize) {
        self.house.adj[a].push(b);
        self.house.adj[b].push(a);
    }

    /// Lays out one floor; returns the hallway's first (west-most) viewpoint.
    fn floor(&mut self, f: u8, kinds: Vec<RoomKind>, hall_w: f64) -> usize {
        let z = f as f64 * STOREY;
        let n_north = kinds.len().div_ceil(2);
        let mut sides: [Vec<(RoomKind, f64, f64)>; 2] = [vec![], vec![]];
        for (i, &k) in kinds.iter().enumerate() {
            let big = matches!(
                k,
                RoomKind::LivingRoom | RoomKind::DiningRoom | RoomKind::Kitchen
            );
            let (w, d) = if big {
                (uniform(self.rng, 4.4, 7.0), uniform(self.rng, 4.2, 6.4))
            } else {
                (uniform(self.rng, 3.4, 5.2), uniform(self.rng, 3.4, 5.0))
            };
            sides[usize::from(i >= n_north)].push((k, w, d));
        }
        let len = sides
            .iter()
            .map(|s| s.iter().map(|r| r.1).sum::<f64>())
            .fold(0.0, f64::max);
        let hall = self.add_room(RoomKind::Hallway, f, [0.0, 0.0], [len, hall_w]);
        let nh = ((len / STEP).round() as usize).max(2);
        let hall_vps: Vec<usize> = (0..nh)
            .map(|i| {
                let x = (i as f64 + 0.5) * len / nh as f64 + uniform(self.rng, -0.2, 0.2);
                let y = hall_w / 2.0 + uniform(self.rng, -0.15, 0.15);
                self.add_vp(hall, f, x, y, z)
            })
            .collect();
        for w in hall_vps.windows(2) {
            self.edge(w[0], w[1]);
        }
        for (s, side) in sides.iter().enumerate() {
            let mut x0 = 0.0;
            let mut prev: Option<(usize, Vec<Vec<usize>>)> = None;
            for &(kind, w, d) in side {
                let (y0, y1) = if s == 0 {
                    (hall_w, hall_w + d)
                } else {
                    (-d, 0.0)
                };
                let r = self.add_room(kind, f, [x0, y0], [x0 + w, y1]);
                let grid = self.grid(r, f, z);
                // Door to the hallway from the row facing it.
                let row = if s == 0 { 0 } else { grid[0].len() - 1 };
                let col = below(self.rng, grid.len());
                let rv = grid[col][row];
                let rx = self.house.viewpoints[rv].pos[0];
                let hv = *hall_vps
                    .iter()
                    .min_by(|&&a, &&b| {
                        (self.house.viewpoints[a].pos[0] - rx)
                            .abs()
                            .total_cmp(&(self.house.viewpoints[b].pos[0] - rx).abs())
                    })
                    .expect("hallway has viewpoints");
                let wall_y = if s == 0 { y0 } else { y1 };
                self.door(r, hall, rv, hv, [rx, wall_y, z + 1.0]);
                // Doors between side-by-side rooms: always for open-plan pairs.
                if let Some((pr, pgrid)) = prev.take() {
                    let pk = self.house.rooms[pr].kind;
                    let open = matches!(
                        (pk, kind),
                        (RoomKind::LivingRoom, RoomKind::DiningRoom)
                            | (RoomKind::DiningRoom, RoomKind::LivingRoom)
                            | (RoomKind::Kitchen, RoomKind::DiningRoom)
                            | (RoomKind::DiningRoom, RoomKind::Kitchen)
                    );
                    if open || chance(self.rng, 0.3) {
                        let left = pgrid.last().expect("columns");
                        let a = left[below(self.rng, left.len())];
                        let ay = self.house.viewpoints[a].pos[1];
                        let b = *grid[0]
                            .iter()
                            .min_by(|&&p, &&q| {
                                (self.house.viewpoints[p].pos[1] - ay)
                                    .abs()
                                    .total_cmp(&(self.house.viewpoints[q].pos[1] - ay).abs())
                            })
                            .expect("rows");
                        let by = self.house.viewpoints[b].pos[1];
                        self.door(pr, r, a, b, [x0, (ay + by) / 2.0, z + 1.0]);
                    }
                }
                prev = Some((r, grid));
                x0 += w;
            }
        }
        hall_vps[0]
    }

    /// Viewpoints on a jittered grid; returns them as grid[col][row].
    fn grid(&mut self, r: usize, f: u8, z: f64) -> Vec<Vec<usize>> {
        let Room { min, max, .. } = self.house.rooms[r].clone();
        let (w, d) = (max[0] - min[0], max[1] - min[1]);
        let nx = ((w / STEP).round() as usize).max(1);
        let ny = ((d / STEP).round() as usize).max(1);
        let (cx, cy) = (w / nx as f64, d / ny as f64);
        let mut grid = vec![vec![0; ny]; nx];
        for (i, col) in grid.iter_mut().enumerate() {
            for (j, cell) in col.iter_mut().enumerate() {
                let x = min[0] + (i as f64 + 0.5) * cx + uniform(self.rng, -0.25, 0.25);
                let y = min[1] + (j as f64 + 0.5) * cy + uniform(self.rng, -0.25, 0.25);
                *cell = self.add_vp(r, f, x, y, z);
            }
        }
        for i in 0..nx {
            for j in 0..ny {
                if i + 1 < nx {
                    self.edge(grid[i][j], grid[i + 1][j]);
                }
                if j + 1 < ny {
                    self.edge(grid[i][j], grid[i][j + 1]);
                }
                if i + 1 < nx && j + 1 < ny {
                    if chance(self.rng, 0.85) {
                        self.edge(grid[i][j], grid[i + 1][j + 1]);
                    }
                    if chance(self.rng, 0.85) {
                        self.edge(grid[i + 1][j], grid[i][j + 1]);
                    }
                }
            }
        }
        grid
    }

    fn door(&mut self, ra: usize, rb: usize, a: usize, b: usize, pos: [f64; 3]) {
        self.edge(a, b);
        // Wide openings: viewpoints on either side near the door also see
        // each other, as in real scans where doorways join several nodes.
        let near = |h: &House, r: usize, f: u8, p: [f64; 3]| -> Vec<usize> {
            h.rooms[r]
                .vps
                .iter()
                .copied()
                .filter(|&v| h.viewpoints[v].floor == f && hdist(h.viewpoints[v].pos, p) < 2.6)
                .collect()
        };
        let (fa, fb) = (
            self.house.viewpoints[a].floor,
            self.house.viewpoints[b].floor,
        );
        for x in near(&self.house, ra, fa, pos) {
            for y in near(&self.house, rb, fb, pos) {
                let d = dist(self.house.viewpoints[x].pos, self.house.viewpoints[y].pos);
                if (x, y) != (a, b) && d < 3.2 && chance(self.rng, 0.7) {
                    self.edge(x, y);
                }
            }
        }
        self.house.doors.push(Door {
            rooms: [ra, rb],
            vps: [a, b],
            pos,
        });
    }

    /// A staircase west of both hallways: bottom, landing, top.
    fn stairs(&mut self, hall_w: f64, hall_first: &[usize]) {
        let r = self.add_room(RoomKind::Stairs, 0, [-2.8, 0.0], [0.0, hall_w]);
        let y = hall_w / 2.0;
        let bottom = self.add_vp(r, 0, -0.8, y, 0.0);
        let landing = self.add_vp(r, 0, -2.1, y, STOREY / 2.0);
        let top = self.add_vp(r, 1, -0.8, y, STOREY);
        self.edge(bottom, landing);
        self.edge(landing, top);
        let h0 = self
            .house
            .rooms
            .iter()
            .position(|r| r.kind == RoomKind::Hallway && r.floor == 0)
            .expect("hall 0");
        let h1 = self
            .house
            .rooms
            .iter()
            .position(|r| r.kind == RoomKind::Hallway && r.floor == 1)
            .expect("hall 1");
        self.door(r, h0, bottom, hall_first[0], [0.0, y, 1.0]);
        self.door(r, h1, top, hall_first[1], [0.0, y, STOREY + 1.0]);
    }

    /// Objects along the room's walls, away from its doors.
    fn furnish(&mut self, r: usize) {
        let room = self.house.rooms[r].clone();
        let cats = categories_for(room.kind);
        let n = match room.kind {
            RoomKind::Stairs => 1 + below(self.rng, 2),
            RoomKind::Hallway => 2 + below(self.rng, 2),
            _ => 3 + below(self.rng, 3),
        };
        let mut pool = cats.clone();
        shuffle(self.rng, &mut pool);
        let z_floor = room.floor as f64 * STOREY;
        for k in 0..n {
            // Mostly distinct categories; sometimes a look-alike duplicate.
            let category = if k < pool.len() && !chance(self.rng, 0.15) {
                pool[k]
            } else {
                *pick(self.rng, &cats)
            };
            let cat = &CATEGORIES[category];
            let size = if chance(self.rng, 0.2) {
                Some(0)
            } else if chance(self.rng, 0.25) {
                Some(1)
            } else {
                None
            };
            let scale: f64 = match size {
                Some(0) => 0.7,
                Some(_) => 1.4,
                None => 1.0,
            };
            let material = if !cat.materials.is_empty() && chance(self.rng, 0.8) {
                Some(*pick(self.rng, cat.materials))
            } else {
                None
            };
            let attrs = Attributes {
                colour: below(self.rng, COLOURS.len()),
                material,
                size,
            };
            let (x, y) = self.wall_spot(&room);
            let id = self.next_obj;
            self.next_obj += 1 + below(self.rng, 3) as u32;
            self.house.objects.push(Object {
                id,
                category,
                attrs,
                room: r,
                pos: [x, y, z_floor + cat.z * scale.min(1.2)],
                size: [cat.size[0] * scale, cat.size[1] * scale],
            });
        }
    }

    fn wall_spot(&mut self, room: &Room) -> (f64, f64) {
        let inset = 0.35;
        let (x0, y0, x1, y1) = (
            room.min[0] + inset,
            room.min[1] + inset,
            room.max[0] - inset,
            room.max[1] - inset,
        );
        match below(self.rng, 4) {
            0 => (uniform(self.rng, x0, x1), y0),
            1 => (uniform(self.rng, x0, x1), y1),
            2 => (x0, uniform(self.rng, y0, y1)),
            _ => (x1, uniform(self.rng, y0, y1)),
        }
    }
}
