//! Panoramic features of a synthetic viewpoint.
//!
//! A view's feature is a weighted sum of fixed per-concept embeddings for
//! what the camera sees (its room, each object and doorway in the frame
//! weighted by the fraction of the image it covers, the room behind a doorway,
//! floor or ceiling), a smooth per-room "wall" term that varies with heading,
//! and noise shared by the viewpoint plus per-view noise. Overlapping frames
//! of neighbouring views see the same objects, so they correlate the way real
//! panoramas do. The "logits" part puts mass on the class of every visible
//! concept, so softmax(logits) is a meaningful MRC target.
//!
//! Camera: 640x480, vertical FOV 60 deg (focal 415.7 px), 36 views with
//! heading (ix % 12) * 30 deg (from +y toward +x) and elevation
//! (ix / 12 - 1) * 30 deg.

use rand::Rng;

use super::house::{hdist, heading_to, House};
use super::objects::{Concept, N_CONCEPTS};
use super::rng::{mix, stream};

pub const VIEWS: usize = 36;
pub const IMG_W: f64 = 640.0;
pub const IMG_H: f64 = 480.0;
/// Focal length in pixels for a 60 deg vertical field of view.
pub fn focal() -> f64 {
    (IMG_H / 2.0) / (30f64.to_radians()).tan()
}
/// Objects at most this far (horizontally, same room) count as visible in
/// the REVERIE boxes, as in REVERIE's 3 m rule.
pub const BBOX_RADIUS: f64 = 3.0;
/// Objects listed per viewpoint in the object features.
pub const MAX_OBJECTS: usize = 20;

/// Fixed seed of the concept embeddings: shared by every synthetic world, the
/// way a real dataset's backbone is shared by all its scans.
const EMBED_SEED: u64 = 0x5EED_C05E;
const NOISE: f32 = 0.45;

pub fn view_angles(ix: usize) -> (f64, f64) {
    (
        ((ix % 12) as f64 * 30.0).to_radians(),
        ((ix / 12) as f64 - 1.0) * 30f64.to_radians(),
    )
}

/// Wraps an angle to (-pi, pi].
pub fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let mut x = a.rem_euclid(t);
    if x > std::f64::consts::PI {
        x -= t;
    }
    x
}

/// Concept embedding table and class assignment.
#[derive(Clone, Debug)]
pub struct Embeddings {
    pub feature_dim: usize,
    pub logit_dim: usize,
    table: Vec<f32>,
}

impl Embeddings {
    pub fn new(feature_dim: usize, logit_dim: usize) -> Self {
        let mut rng = stream(EMBED_SEED, 1, feature_dim as u64);
        let mut table = vec![0f32; N_CONCEPTS * feature_dim];
        for row in table.chunks_mut(feature_dim.max(1)) {
            for x in row.iter_mut() {
                *x = rng.random::<f32>() * 2.0 - 1.0;
            }
            let norm = row.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-6);
            row.iter_mut().for_each(|x| *x /= norm);
        }
        Embeddings {
            feature_dim,
            logit_dim,
            table,
        }
    }
    pub fn row_dim(&self) -> usize {
        self.feature_dim + self.logit_dim
    }
    pub fn concept(&self, c: Concept) -> &[f32] {
        let i = c.index();
        &self.table[i * self.feature_dim..(i + 1) * self.feature_dim]
    }
    /// The "ImageNet" class of a concept (distinct for every concept).
    pub fn class(&self, c: Concept) -> Option<usize> {
        (self.logit_dim > 0).then(|| (c.index() * 37 + 11) % self.logit_dim)
    }
}

/// Pixel box [x, y, w, h] of an axis-aligned billboard of `size` (w, h metres)
/// centred at `p`, seen from `cam` with view `ix`; None when off-frame.
pub fn project(cam: [f64; 3], ix: usize, p: [f64; 3], size: [f64; 2]) -> Option<[f64; 4]> {
    let (h, e) = view_angles(ix);
    let d = hdist(cam, p).max(0.2);
    let rh = wrap(heading_to(cam, p) - h);
    let re = (p[2] - cam[2]).atan2(d) - e;
    let aw = (size[0] / 2.0).atan2(d);
    let ah = (size[1] / 2.0).atan2(d);
    let lim = 80f64.to_radians();
    if (rh - aw).abs() > lim && (rh + aw).abs() > lim && rh.abs() > lim {
        return None;
    }
    let f = focal();
    let clampa = |a: f64| a.clamp(-lim, lim);
    let x0 = (IMG_W / 2.0 + f * clampa(rh - aw).tan()).clamp(0.0, IMG_W);
    let x1 = (IMG_W / 2.0 + f * clampa(rh + aw).tan()).clamp(0.0, IMG_W);
    let y0 = (IMG_H / 2.0 - f * clampa(re + ah).tan()).clamp(0.0, IMG_H);
    let y1 = (IMG_H / 2.0 - f * clampa(re - ah).tan()).clamp(0.0, IMG_H);
    (x1 - x0 >= 2.0 && y1 - y0 >= 2.0)
        .then(|| [x0.round(), y0.round(), (x1 - x0).round(), (y1 - y0).round()])
}

fn coverage(b: &[f64; 4]) -> f32 {
    // sqrt of the area fraction: a half-frame object weighs ~0.7.
    ((b[2] * b[3]) / (IMG_W * IMG_H)).sqrt().min(1.0) as f32
}

/// An object as it appears from one viewpoint (REVERIE BBox entry).
#[derive(Clone, Debug)]
pub struct SeenObject {
    pub obj: usize,
    /// (view index, [x, y, w, h]) for every view it appears in.
    pub views: Vec<(usize, [f64; 4])>,
}

/// Objects of the viewpoint's room within BBOX_RADIUS, nearest first, with
/// the views they appear in.
pub fn seen_objects(house: &House, vp: usize) -> Vec<SeenObject> {
    let v = &house.viewpoints[vp];
    let mut out: Vec<(f64, SeenObject)> = house
        .objects
        .iter()
        .enumerate()
        .filter(|(_, o)| o.room == v.room && hdist(o.pos, v.pos) <= BBOX_RADIUS)
        .filter_map(|(i, o)| {
            let views: Vec<_> = (0..VIEWS)
                .filter_map(|ix| project(v.pos, ix, o.pos, o.size).map(|b| (ix, b)))
                .collect();
            (!views.is_empty()).then(|| (hdist(o.pos, v.pos), SeenObject { obj: i, views }))
        })
        .collect();
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    out.into_iter().map(|x| x.1).collect()
}

fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    y.iter_mut().zip(x).for_each(|(y, x)| *y += a * x);
}

/// The embedding of an object: its category plus its attributes.
pub fn object_embedding(emb: &Embeddings, house: &House, obj: usize, out: &mut [f32], w: f32) {
    let o = &house.objects[obj];
    axpy(out, w, emb.concept(Concept::Category(o.category)));
    axpy(out, 0.6 * w, emb.concept(Concept::Colour(o.attrs.colour)));
    if let Some(m) = o.attrs.material {
        axpy(out, 0.4 * w, emb.concept(Concept::Material(m)));
    }
    if let Some(s) = o.attrs.size {
        axpy(out, 0.4 * w, emb.concept(Concept::Size(s)));
    }
}

fn add_noise(rng: &mut impl Rng, out: &mut [f32], scale: f32) {
    // Uniform with unit variance, scaled so the vector's norm is ~scale.
    let s = scale * 3f32.sqrt() / (out.len().max(1) as f32).sqrt();
    out.iter_mut()
        .for_each(|x| *x += s * (rng.random::<f32>() * 2.0 - 1.0));
}

fn add_logit(emb: &Embeddings, logits: &mut [f32], c: Concept, w: f32) {
    if let Some(k) = emb.class(c) {
        logits[k] += 6.0 * w;
    }
}

/// The (36, feature_dim + logit_dim) row-major feature block of a viewpoint.
/// `seed` is the world seed; the result depends only on (seed, house, vp).
pub fn view_features(emb: &Embeddings, house: &House, vp: usize, seed: u64) -> Vec<f32> {
    let (fd, row) = (emb.feature_dim, emb.row_dim());
    let v = &house.viewpoints[vp];
    let room = &house.rooms[v.room];
    let house_key = mix(house.scan.bytes().fold(0u64, |h, b| mix(h ^ b as u64)));
    let mut rng = stream(seed ^ house_key, 2, vp as u64);
    // Per-room smooth wall term: a cos(h) + b sin(h).
    let mut style_rng = stream(seed ^ house_key, 3, v.room as u64);
    let mut wall = vec![0f32; 2 * fd];
    add_noise(&mut style_rng, &mut wall[..fd], 0.3);
    add_noise(&mut style_rng, &mut wall[fd..], 0.3);
    let mut shared = vec![0f32; fd];
    add_noise(&mut rng, &mut shared, NOISE * 0.6);

    let objects: Vec<usize> = (0..house.objects.len())
        .filter(|&i| house.objects[i].room == v.room)
        .collect();
    let doors: Vec<(usize, usize)> = house
        .doors
        .iter()
        .enumerate()
        .filter_map(|(i, d)| {
            if d.rooms[0] == v.room {
                Some((i, d.rooms[1]))
            } else if d.rooms[1] == v.room {
                Some((i, d.rooms[0]))
            } else {
                None
            }
        })
        .collect();

    let mut out = vec![0f32; VIEWS * row];
    for ix in 0..VIEWS {
        let h = view_angles(ix).0;
        let (f, logits) = out[ix * row..(ix + 1) * row].split_at_mut(fd);
        axpy(f, 1.0, emb.concept(Concept::Room(room.kind)));
        add_logit(emb, logits, Concept::Room(room.kind), 0.8);
        let (fl, ce) = match ix / 12 {
            0 => (0.6, 0.05),
            1 => (0.15, 0.15),
            _ => (0.05, 0.6),
        };
        axpy(f, fl, emb.concept(Concept::Floor));
        axpy(f, ce, emb.concept(Concept::Ceiling));
        axpy(f, h.cos() as f32, &wall[..fd]);
        axpy(f, h.sin() as f32, &wall[fd..]);
        for &o in &objects {
            let ob = &house.objects[o];
            if let Some(b) = project(v.pos, ix, ob.pos, ob.size) {
                let w = 1.6 * coverage(&b);
                object_embedding(emb, house, o, f, w);
                add_logit(emb, logits, Concept::Category(ob.category), w);
            }
        }
        for &(d, behind) in &doors {
            let door = &house.doors[d];
            if let Some(b) = project(v.pos, ix, door.pos, [0.9, 2.0]) {
                let w = 1.6 * coverage(&b);
                axpy(f, w, emb.concept(Concept::Door));
                let bk = house.rooms[behind].kind;
                axpy(f, 0.8 * w, emb.concept(Concept::Room(bk)));
                add_logit(emb, logits, Concept::Door, w);
                add_logit(emb, logits, Concept::Room(bk), 0.5 * w);
            }
        }
        axpy(f, 1.0, &shared);
        add_noise(&mut rng, f, NOISE * 0.8);
        if !logits.is_empty() {
            add_noise(&mut rng, logits, 0.3 * (logits.len() as f32).sqrt());
        }
    }
    out
}

/// Object features of a viewpoint (REVERIE layout), at most MAX_OBJECTS.
#[derive(Clone, Debug, Default)]
pub struct ObjectRows {
    /// (n, feature_dim + logit_dim) row-major.
    pub feats: Vec<f32>,
    /// (n, 2): absolute heading and elevation (radians) of the object centre.
    pub directions: Vec<[f32; 2]>,
    /// (n, 2): width and height in pixels of its box in its best view.
    pub sizes: Vec<[f32; 2]>,
    /// (n, 4): [x, y, w, h] of that box.
    pub bboxes: Vec<[f32; 4]>,
    pub obj_ids: Vec<u32>,
}

pub fn object_features(emb: &Embeddings, house: &House, vp: usize, seed: u64) -> ObjectRows {
    let row = emb.row_dim();
    let v = &house.viewpoints[vp];
    let house_key = mix(house.scan.bytes().fold(0u64, |h, b| mix(h ^ b as u64)));
    let mut rng = stream(seed ^ house_key, 4, vp as u64);
    let mut out = ObjectRows::default();
    for seen in seen_objects(house, vp).into_iter().take(MAX_OBJECTS) {
        let o = &house.objects[seen.obj];
        let best = seen
            .views
            .iter()
            .max_by(|a, b| (a.1[2] * a.1[3]).total_cmp(&(b.1[2] * b.1[3])))
            .expect("non-empty");
        let mut r = vec![0f32; row];
        let (f, logits) = r.split_at_mut(emb.feature_dim);
        object_embedding(emb, house, seen.obj, f, 1.0);
        add_noise(&mut rng, f, NOISE);
        add_logit(emb, logits, Concept::Category(o.category), 1.0);
        if !logits.is_empty() {
            add_noise(&mut rng, logits, 0.3 * (logits.len() as f32).sqrt());
        }
        out.feats.extend_from_slice(&r);
        let d = hdist(v.pos, o.pos).max(0.2);
        out.directions.push([
            heading_to(v.pos, o.pos).rem_euclid(std::f64::consts::TAU) as f32,
            (o.pos[2] - v.pos[2]).atan2(d) as f32,
        ]);
        out.sizes.push([best.1[2] as f32, best.1[3] as f32]);
        out.bboxes.push(best.1.map(|x| x as f32));
        out.obj_ids.push(o.id);
    }
    out
}
