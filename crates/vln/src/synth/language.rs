//! Instructions for synthetic paths, and the parser that reads them back.
//!
//! R2R-style instructions describe the route clause by clause: the turn at
//! the start of each clause (measured against the agent's heading, so "left"
//! is a real left), the rooms left and entered, stairs, landmarks passed near
//! the path, and finally the object to stop next to. REVERIE-style ones name
//! the goal room and a target object present there, sometimes with a
//! reference object. Every instruction is checked by parsing it back
//! ([`resolve_r2r`] / [`resolve_reverie`]): it is emitted only if its stop
//! or target phrase picks out exactly the generator's goal, which is what
//! makes the oracle baseline succeed and the task solvable from language.

use rand::rngs::StdRng;

use super::house::{hdist, heading_to, House};
use super::objects::{Attributes, RoomKind, CATEGORIES, COLOURS, MATERIALS, ROOM_KINDS, SIZES};
use super::render::{seen_objects, wrap};
use super::rng::{below, chance, pick};

/// A phrase the parser recognised.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Mention {
    Room(RoomKind),
    Object {
        category: usize,
        colour: Option<usize>,
        material: Option<usize>,
        size: Option<usize>,
    },
}

fn words(text: &str) -> Vec<String> {
    text.to_lowercase()
        .split(|c: char| !c.is_ascii_alphanumeric() && c != '-')
        .filter(|w| !w.is_empty())
        .map(str::to_string)
        .collect()
}

/// Room and object mentions in reading order. Attribute words attach to the
/// category word they precede.
pub fn mentions(text: &str) -> Vec<Mention> {
    let ws = words(text);
    let mut out = Vec::new();
    let (mut colour, mut material, mut size) = (None, None, None);
    let mut i = 0;
    'outer: while i < ws.len() {
        // Longest room name first (names are one or two words).
        for &k in &ROOM_KINDS {
            for name in k.names() {
                let parts: Vec<&str> = name.split(' ').collect();
                if ws.len() >= i + parts.len()
                    && parts.iter().zip(&ws[i..]).all(|(p, w)| p == w)
                    && parts.len() == 2
                {
                    out.push(Mention::Room(k));
                    i += 2;
                    (colour, material, size) = (None, None, None);
                    continue 'outer;
                }
            }
        }
        let w = ws[i].as_str();
        if let Some(k) = ROOM_KINDS
            .iter()
            .find(|k| k.names().iter().any(|n| *n == w))
        {
            out.push(Mention::Room(*k));
            (colour, material, size) = (None, None, None);
        } else if let Some(c) = CATEGORIES.iter().position(|c| c.name == w) {
            out.push(Mention::Object {
                category: c,
                colour,
                material,
                size,
            });
            (colour, material, size) = (None, None, None);
        } else if let Some(c) = COLOURS.iter().position(|&c| c == w) {
            colour = Some(c);
        } else if let Some(m) = MATERIALS.iter().position(|&m| m == w) {
            material = Some(m);
        } else if let Some(s) = SIZES.iter().position(|&s| s == w) {
            size = Some(s);
        } else if w != "and" && w != "," {
            (colour, material, size) = (None, None, None);
        }
        i += 1;
    }
    out
}

/// Objects of the house that fit an object mention (and room kind, if any).
pub fn matching(house: &House, m: &Mention, room: Option<RoomKind>) -> Vec<usize> {
    let Mention::Object {
        category,
        colour,
        material,
        size,
    } = m
    else {
        return vec![];
    };
    (0..house.objects.len())
        .filter(|&i| {
            let o = &house.objects[i];
            o.category == *category
                && colour.is_none_or(|c| o.attrs.colour == c)
                && material.is_none_or(|c| o.attrs.material == Some(c))
                && size.is_none_or(|c| o.attrs.size == Some(c))
                && room.is_none_or(|k| house.rooms[o.room].kind == k)
        })
        .collect()
}

/// The object an R2R instruction says to stop at: its last object mention,
/// narrowed by a room named right after it ("... the red lamp in the office").
pub fn r2r_target(house: &House, text: &str) -> Vec<usize> {
    let ms = mentions(text);
    let Some(last) = ms.iter().rposition(|m| matches!(m, Mention::Object { .. })) else {
        return vec![];
    };
    let room = match ms.get(last + 1) {
        Some(Mention::Room(k)) => Some(*k),
        _ => None,
    };
    matching(house, &ms[last], room)
}

/// The viewpoint an R2R instruction leads to: next to its stop object.
pub fn resolve_r2r(house: &House, text: &str) -> Option<usize> {
    match r2r_target(house, text).as_slice() {
        [o] => Some(house.nearest_vp(*o)),
        _ => None,
    }
}

/// The object a REVERIE instruction refers to: its first object mention, in
/// the first room it names.
pub fn resolve_reverie(house: &House, text: &str) -> Option<usize> {
    let ms = mentions(text);
    let target = ms.iter().find(|m| matches!(m, Mention::Object { .. }))?;
    let room = ms.iter().find_map(|m| match m {
        Mention::Room(k) => Some(*k),
        _ => None,
    });
    match matching(house, target, room).as_slice() {
        [o] => Some(*o),
        _ => None,
    }
}

/// "the large red wooden sofa" with the chosen attributes.
pub fn describe(
    a: &Attributes,
    category: usize,
    use_size: bool,
    use_colour: bool,
    use_material: bool,
) -> String {
    let mut s = String::new();
    if use_size {
        if let Some(z) = a.size {
            s += SIZES[z];
            s.push(' ');
        }
    }
    if use_colour {
        s += COLOURS[a.colour];
        s.push(' ');
    }
    if use_material {
        if let Some(m) = a.material {
            s += MATERIALS[m];
            s.push(' ');
        }
    }
    s + CATEGORIES[category].name
}

/// Attribute choices from plain to detailed: (size, colour, material).
const ATTR_ORDERS: [(bool, bool, bool); 7] = [
    (false, false, false),
    (false, true, false),
    (true, false, false),
    (false, false, true),
    (false, true, true),
    (true, true, false),
    (true, true, true),
];

fn word(rng: &mut StdRng, xs: &[&'static str]) -> &'static str {
    xs[below(rng, xs.len())]
}

fn room_name(rng: &mut StdRng, k: RoomKind) -> &'static str {
    // Canonical name most of the time, synonyms for variety.
    if chance(rng, 0.7) {
        k.name()
    } else {
        word(rng, k.names())
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Turn {
    Straight,
    SlightLeft,
    SlightRight,
    Left,
    Right,
    Around,
}

/// Turn class of a relative heading (positive = right, radians).
pub fn turn_of(rel: f64) -> Turn {
    let d = rel.to_degrees();
    match d.abs() {
        a if a < 35.0 => Turn::Straight,
        a if a < 75.0 => {
            if d < 0.0 {
                Turn::SlightLeft
            } else {
                Turn::SlightRight
            }
        }
        a if a < 145.0 => {
            if d < 0.0 {
                Turn::Left
            } else {
                Turn::Right
            }
        }
        _ => Turn::Around,
    }
}

fn turn_words(rng: &mut StdRng, t: Turn, first: bool) -> &'static str {
    match t {
        Turn::Straight if first => word(
            rng,
            &[
                "walk forward",
                "go straight",
                "head straight ahead",
                "move forward",
                "walk straight",
            ],
        ),
        Turn::Straight => word(
            rng,
            &[
                "continue straight",
                "keep going straight",
                "go straight ahead",
                "carry on forward",
                "walk straight",
            ],
        ),
        Turn::SlightLeft => word(
            rng,
            &[
                "bear left",
                "veer left",
                "go slightly left",
                "turn slightly left",
            ],
        ),
        Turn::SlightRight => word(
            rng,
            &[
                "bear right",
                "veer right",
                "go slightly right",
                "turn slightly right",
            ],
        ),
        Turn::Left => word(
            rng,
            &[
                "turn left",
                "make a left",
                "take a left",
                "go left",
                "hang a left",
            ],
        ),
        Turn::Right => word(
            rng,
            &[
                "turn right",
                "make a right",
                "take a right",
                "go right",
                "hang a right",
            ],
        ),
        Turn::Around => word(
            rng,
            &["turn around", "turn back around", "turn all the way around"],
        ),
    }
}

/// One clause of a route: moves path[k]->path[k+1] for k in `moves`.
#[derive(Clone, Debug)]
struct Clause {
    turn: Turn,
    moves: Vec<usize>,
    from_room: usize,
    to_room: usize,
    /// +1 up the stairs, -1 down, 0 level.
    climb: i32,
}

fn clauses(house: &House, path: &[usize], heading: f64) -> Vec<Clause> {
    let mut out: Vec<Clause> = Vec::new();
    let mut cur = heading;
    for k in 0..path.len() - 1 {
        let (a, b) = (&house.viewpoints[path[k]], &house.viewpoints[path[k + 1]]);
        let h = heading_to(a.pos, b.pos);
        let turn = turn_of(wrap(h - cur));
        cur = h;
        let climb = match b.pos[2] - a.pos[2] {
            d if d > 0.7 => 1,
            d if d < -0.7 => -1,
            _ => 0,
        };
        let room_change = a.room != b.room;
        match out.last_mut() {
            Some(c)
                if turn == Turn::Straight && !room_change && (climb == 0 || climb == c.climb) =>
            {
                c.moves.push(k);
                c.to_room = b.room;
            }
            // Continuing up or down the same flight is still one clause.
            Some(c) if climb != 0 && climb == c.climb => {
                c.moves.push(k);
                c.to_room = b.room;
            }
            _ => out.push(Clause {
                turn,
                moves: vec![k],
                from_room: a.room,
                to_room: b.room,
                climb,
            }),
        }
    }
    out
}

/// A landmark near the clause's end that is not the stop object: an object of
/// the clause's destination room visible (by the BBox rule) from a node of it.
fn landmark(
    house: &House,
    path: &[usize],
    c: &Clause,
    avoid: usize,
    rng: &mut StdRng,
) -> Option<usize> {
    let mut cands: Vec<usize> = Vec::new();
    for &k in &c.moves {
        for s in seen_objects(house, path[k + 1]) {
            if s.obj != avoid && house.objects[s.obj].room == c.to_room && !cands.contains(&s.obj) {
                cands.push(s.obj);
            }
        }
    }
    (!cands.is_empty()).then(|| *pick(rng, &cands))
}

fn short_desc(house: &House, o: usize, rng: &mut StdRng) -> String {
    let ob = &house.objects[o];
    let (s, c, m) = *pick(rng, &ATTR_ORDERS[..5]);
    describe(&ob.attrs, ob.category, s, c, m)
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_uppercase().collect::<String>() + c.as_str(),
        None => String::new(),
    }
}

/// Joins clauses into sentences with varied connectives.
fn join(parts: &[String], rng: &mut StdRng) -> String {
    let mut out = String::new();
    for (i, p) in parts.iter().enumerate() {
        if i == 0 {
            out += &capitalise(p);
            continue;
        }
        match word(rng, &[". ", ", then ", " and ", ", ", ". Then "]) {
            ". " => {
                out += ". ";
                out += &capitalise(p);
            }
            sep => {
                out += sep;
                out += p;
            }
        }
    }
    out + "."
}

fn stop_phrase(
    house: &House,
    goal_obj: usize,
    rng: &mut StdRng,
    with_room: bool,
    attrs: (bool, bool, bool),
) -> String {
    let o = &house.objects[goal_obj];
    let d = describe(&o.attrs, o.category, attrs.0, attrs.1, attrs.2);
    let verb = *pick(
        rng,
        &[
            "stop next to the",
            "stop by the",
            "wait near the",
            "stop in front of the",
            "stand beside the",
            "halt by the",
            "stop when you reach the",
            "wait next to the",
        ],
    );
    let mut s = format!("{verb} {d}");
    if with_room {
        s += " in the ";
        s += room_name(rng, house.rooms[o.room].kind);
    }
    if chance(rng, 0.2) {
        s += word(
            rng,
            &[
                " and wait there",
                " and stay there",
                ", that is your goal",
                " and you are done",
            ],
        );
    }
    s
}

/// Stop phrases (attribute choice, with room) that resolve to exactly `goal_obj`.
fn unique_stops(house: &House, goal_obj: usize) -> Vec<((bool, bool, bool), bool)> {
    let o = &house.objects[goal_obj];
    let mut out = Vec::new();
    for &attrs in &ATTR_ORDERS {
        if (attrs.0 && o.attrs.size.is_none()) || (attrs.2 && o.attrs.material.is_none()) {
            continue;
        }
        for with_room in [false, true] {
            let m = Mention::Object {
                category: o.category,
                colour: attrs.1.then_some(o.attrs.colour),
                material: if attrs.2 { o.attrs.material } else { None },
                size: if attrs.0 { o.attrs.size } else { None },
            };
            let room = with_room.then_some(house.rooms[o.room].kind);
            if matching(house, &m, room) == [goal_obj] {
                out.push((attrs, with_room));
            }
        }
    }
    out
}

/// Objects that mark `vp` as a stop: closest viewpoint to them, uniquely
/// describable in the house.
pub fn stop_objects(house: &House, vp: usize) -> Vec<usize> {
    (0..house.objects.len())
        .filter(|&o| {
            house.objects[o].room == house.viewpoints[vp].room && house.nearest_vp(o) == vp
        })
        .filter(|&o| seen_objects(house, vp).iter().any(|s| s.obj == o))
        .filter(|&o| !unique_stops(house, o).is_empty())
        .collect()
}

/// Word count as the real sets count it (whitespace-separated).
pub fn word_count(s: &str) -> usize {
    s.split_whitespace().count()
}

/// An R2R instruction for `path` (viewpoint indices) starting at `heading`,
/// stopping next to `goal_obj`. Style varies: detailed step by step, rooms
/// only, or goal only. The result always resolves to the path's end.
pub fn r2r_instruction(
    house: &House,
    path: &[usize],
    heading: f64,
    goal_obj: usize,
    rng: &mut StdRng,
) -> Option<String> {
    let stops = unique_stops(house, goal_obj);
    let cl = clauses(house, path, heading);
    let goal = *path.last()?;
    for _attempt in 0..8 {
        let (attrs, with_room) = *pick(rng, &stops[..stops.len().min(3)]);
        let style = *pick(rng, &[0, 0, 0, 1, 1, 2]);
        let mut parts: Vec<String> = Vec::new();
        let opener = if chance(rng, 0.1) {
            word(rng, &["from where you are, ", "starting here, ", "okay, "])
        } else {
            ""
        };
        match style {
            2 => {
                let k = house.rooms[house.objects[goal_obj].room].kind;
                let go = word(
                    rng,
                    &[
                        "go to the",
                        "head to the",
                        "walk to the",
                        "find the",
                        "make your way to the",
                    ],
                );
                parts.push(format!("{go} {}", room_name(rng, k)));
            }
            _ => {
                for (i, c) in cl.iter().enumerate() {
                    let changes = c.from_room != c.to_room || c.climb != 0;
                    if style == 1 && i > 0 && !changes {
                        continue;
                    }
                    let turn = if style == 1 && i > 0 {
                        None
                    } else {
                        Some(turn_words(rng, c.turn, i == 0))
                    };
                    let from = house.rooms[c.from_room].kind;
                    let to = house.rooms[c.to_room].kind;
                    let mut s = String::new();
                    let motion = if c.climb > 0 {
                        word(
                            rng,
                            &[
                                "go up the stairs",
                                "climb the stairs",
                                "walk up the staircase",
                                "take the stairs up",
                            ],
                        )
                        .to_string()
                    } else if c.climb < 0 {
                        word(
                            rng,
                            &[
                                "go down the stairs",
                                "walk down the staircase",
                                "take the stairs down",
                                "head downstairs",
                            ],
                        )
                        .to_string()
                    } else if from != to || c.from_room != c.to_room {
                        let tn = room_name(rng, to);
                        match *pick(rng, &[0, 1, 2, 3, 4]) {
                            _ if to == RoomKind::Stairs => format!(
                                "{} {tn}",
                                word(rng, &["go to the", "head for the", "walk over to the"])
                            ),
                            0 => format!("walk into the {tn}"),
                            1 => format!("exit the {} and enter the {tn}", room_name(rng, from)),
                            2 => format!("go through the door into the {tn}"),
                            3 if to == RoomKind::Hallway => format!("go out into the {tn}"),
                            _ => format!("enter the {tn}"),
                        }
                    } else if from == RoomKind::Hallway && chance(rng, 0.5) {
                        format!("go down the {}", room_name(rng, from))
                    } else if c.moves.len() > 1 && chance(rng, 0.4) {
                        format!("walk across the {}", room_name(rng, from))
                    } else {
                        String::new()
                    };
                    match (turn, motion.is_empty()) {
                        (Some(t), true) => s += t,
                        (Some(t), false) => s += &format!("{t} and {motion}"),
                        (None, false) => s += &motion,
                        (None, true) => continue,
                    }
                    if style == 0 && chance(rng, 0.55) {
                        if let Some(l) = landmark(house, path, c, goal_obj, rng) {
                            let how = word(
                                rng,
                                &["past the", "passing the", "by the", "going past the"],
                            );
                            s += &format!(" {how} {}", short_desc(house, l, rng));
                        }
                    }
                    parts.push(s);
                }
            }
        }
        parts.push(stop_phrase(house, goal_obj, rng, with_room, attrs));
        let text = capitalise(&format!("{opener}{}", join(&parts, rng)));
        let n = word_count(&text);
        if (10..=60).contains(&n) && resolve_r2r(house, &text) == Some(goal) {
            return Some(text);
        }
    }
    None
}

/// Targets that a REVERIE instruction can name uniquely (room + description).
pub fn reverie_descriptions(house: &House, obj: usize) -> Vec<(bool, bool, bool)> {
    let o = &house.objects[obj];
    ATTR_ORDERS
        .iter()
        .copied()
        .filter(|a| !(a.0 && o.attrs.size.is_none()) && !(a.2 && o.attrs.material.is_none()))
        .filter(|a| {
            let m = Mention::Object {
                category: o.category,
                colour: a.1.then_some(o.attrs.colour),
                material: if a.2 { o.attrs.material } else { None },
                size: if a.0 { o.attrs.size } else { None },
            };
            matching(house, &m, Some(house.rooms[o.room].kind)) == [obj]
        })
        .collect()
}

/// A REVERIE goal description naming the room and the target object.
pub fn reverie_instruction(house: &House, obj: usize, rng: &mut StdRng) -> Option<String> {
    let descs = reverie_descriptions(house, obj);
    if descs.is_empty() {
        return None;
    }
    let o = &house.objects[obj];
    let room = &house.rooms[o.room];
    let two_floors = house.rooms.iter().any(|r| r.floor == 1);
    for _attempt in 0..8 {
        let a = *pick(rng, &descs[..descs.len().min(3)]);
        let d = describe(&o.attrs, o.category, a.0, a.1, a.2);
        let rn = room_name(rng, room.kind);
        let floor = if two_floors && chance(rng, 0.6) {
            if room.floor == 0 {
                word(
                    rng,
                    &[
                        " on the first floor",
                        " downstairs",
                        " on the ground floor",
                        " on level 1",
                    ],
                )
                .to_string()
            } else {
                word(
                    rng,
                    &[
                        " on the second floor",
                        " upstairs",
                        " on level 2",
                        " on the upper floor",
                    ],
                )
                .to_string()
            }
        } else {
            String::new()
        };
        let verb = *pick(
            rng,
            &[
                "bring me the",
                "clean the",
                "touch the",
                "pick up the",
                "check the",
                "wipe down the",
                "look at the",
                "find the",
                "move the",
                "dust the",
            ],
        );
        // A reference object in the same room, mentioned after the target.
        let rel = house
            .objects
            .iter()
            .enumerate()
            .filter(|(i, r)| *i != obj && r.room == o.room && r.category != o.category)
            .min_by(|a, b| hdist(a.1.pos, o.pos).total_cmp(&hdist(b.1.pos, o.pos)))
            .filter(|_| chance(rng, 0.45))
            .map(|(_, r)| {
                let rd = describe(&r.attrs, r.category, false, chance(rng, 0.5), false);
                let how = if r.pos[2] + 0.5 < o.pos[2] {
                    word(rng, &["above the", "over the"])
                } else if hdist(r.pos, o.pos) < 1.5 {
                    word(rng, &["next to the", "beside the", "near the"])
                } else {
                    word(
                        rng,
                        &[
                            "across from the",
                            "in the same room as the",
                            "not far from the",
                        ],
                    )
                };
                format!(" {how} {rd}")
            })
            .unwrap_or_default();
        let text = match *pick(rng, &[0, 1, 2, 3, 4]) {
            0 => format!("Go to the {rn}{floor} and {verb} {d}{rel}"),
            1 => format!("{} {d}{rel} in the {rn}{floor}", capitalise(verb)),
            2 => format!("In the {rn}{floor}, {verb} {d}{rel}"),
            3 => format!(
                "{} the {rn}{floor}, {verb} {d}{rel}, please",
                word(
                    rng,
                    &["Walk into", "Head over to", "Enter", "Please go into"]
                )
            ),
            _ => format!(
                "There is a {d} in the {rn}{floor}{rel}; {}",
                word(
                    rng,
                    &[
                        "bring it to me",
                        "clean it",
                        "please touch it",
                        "go and check it"
                    ]
                )
            ),
        };
        let n = word_count(&text);
        if (4..=60).contains(&n) && resolve_reverie(house, &text) == Some(obj) {
            return Some(text);
        }
    }
    None
}
