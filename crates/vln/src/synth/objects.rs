//! The synthetic world's vocabulary: room kinds, object categories and
//! attributes, and the "concepts" that views are composed from.
//!
//! The vocabulary is deliberately moderate (10 room kinds, 30 categories,
//! 8 colours, 6 materials) so that a small network can learn to ground every
//! word on a CPU in minutes, while houses still hold look-alike distractors.

/// Room kinds. `names()[0]` is the canonical name; the rest are synonyms the
/// instructions may use (and the oracle parser accepts).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RoomKind {
    Bedroom,
    Bathroom,
    Kitchen,
    Hallway,
    LivingRoom,
    DiningRoom,
    Office,
    Laundry,
    Stairs,
    Entryway,
}

pub const ROOM_KINDS: [RoomKind; 10] = [
    RoomKind::Bedroom,
    RoomKind::Bathroom,
    RoomKind::Kitchen,
    RoomKind::Hallway,
    RoomKind::LivingRoom,
    RoomKind::DiningRoom,
    RoomKind::Office,
    RoomKind::Laundry,
    RoomKind::Stairs,
    RoomKind::Entryway,
];

impl RoomKind {
    pub fn index(self) -> usize {
        ROOM_KINDS.iter().position(|&k| k == self).expect("listed")
    }
    pub fn name(self) -> &'static str {
        self.names()[0]
    }
    pub fn names(self) -> &'static [&'static str] {
        match self {
            RoomKind::Bedroom => &["bedroom"],
            RoomKind::Bathroom => &["bathroom", "restroom", "washroom"],
            RoomKind::Kitchen => &["kitchen"],
            RoomKind::Hallway => &["hallway", "hall", "corridor"],
            RoomKind::LivingRoom => &["living room", "lounge", "family room"],
            RoomKind::DiningRoom => &["dining room", "dining area"],
            RoomKind::Office => &["office", "study"],
            RoomKind::Laundry => &["laundry room", "laundry", "utility room"],
            RoomKind::Stairs => &["stairs", "staircase", "stairway"],
            RoomKind::Entryway => &["entryway", "foyer", "entrance"],
        }
    }
}

pub const COLOURS: [&str; 8] = [
    "red", "blue", "green", "white", "black", "brown", "yellow", "grey",
];
pub const MATERIALS: [&str; 6] = ["wooden", "metal", "glass", "leather", "marble", "plastic"];
/// Size words: index 0 small, 1 large (medium objects carry no size word).
pub const SIZES: [&str; 2] = ["small", "large"];

/// An object category: where it occurs, how big it is and how high it sits.
#[derive(Clone, Copy, Debug)]
pub struct Category {
    pub name: &'static str,
    pub rooms: &'static [RoomKind],
    /// Width and height in metres of a medium instance.
    pub size: [f64; 2],
    /// Height of its centre above the floor (m).
    pub z: f64,
    /// Materials it can be made of (indices into MATERIALS).
    pub materials: &'static [usize],
}

use RoomKind::*;

pub const CATEGORIES: [Category; 30] = [
    Category {
        name: "bed",
        rooms: &[Bedroom],
        size: [2.0, 0.6],
        z: 0.3,
        materials: &[0, 1],
    },
    Category {
        name: "nightstand",
        rooms: &[Bedroom],
        size: [0.5, 0.6],
        z: 0.3,
        materials: &[0, 4],
    },
    Category {
        name: "wardrobe",
        rooms: &[Bedroom, Entryway],
        size: [1.2, 2.0],
        z: 1.0,
        materials: &[0, 1],
    },
    Category {
        name: "dresser",
        rooms: &[Bedroom],
        size: [1.2, 0.9],
        z: 0.45,
        materials: &[0, 4],
    },
    Category {
        name: "lamp",
        rooms: &[Bedroom, LivingRoom, Office],
        size: [0.4, 0.6],
        z: 1.0,
        materials: &[1, 2],
    },
    Category {
        name: "mirror",
        rooms: &[Bathroom, Bedroom, Entryway, Hallway],
        size: [0.8, 1.0],
        z: 1.5,
        materials: &[2],
    },
    Category {
        name: "bathtub",
        rooms: &[Bathroom],
        size: [1.7, 0.6],
        z: 0.3,
        materials: &[4, 5],
    },
    Category {
        name: "toilet",
        rooms: &[Bathroom],
        size: [0.5, 0.8],
        z: 0.4,
        materials: &[4, 5],
    },
    Category {
        name: "sink",
        rooms: &[Bathroom, Kitchen, Laundry],
        size: [0.7, 0.3],
        z: 0.9,
        materials: &[1, 4],
    },
    Category {
        name: "towel",
        rooms: &[Bathroom],
        size: [0.5, 0.8],
        z: 1.2,
        materials: &[],
    },
    Category {
        name: "shower",
        rooms: &[Bathroom],
        size: [1.0, 2.0],
        z: 1.0,
        materials: &[2, 4],
    },
    Category {
        name: "fridge",
        rooms: &[Kitchen],
        size: [0.8, 1.8],
        z: 0.9,
        materials: &[1, 5],
    },
    Category {
        name: "stove",
        rooms: &[Kitchen],
        size: [0.7, 0.9],
        z: 0.45,
        materials: &[1],
    },
    Category {
        name: "microwave",
        rooms: &[Kitchen],
        size: [0.5, 0.3],
        z: 1.1,
        materials: &[1, 5],
    },
    Category {
        name: "cabinet",
        rooms: &[Kitchen, DiningRoom, Laundry, Hallway],
        size: [1.0, 1.0],
        z: 0.5,
        materials: &[0, 1, 2],
    },
    Category {
        name: "table",
        rooms: &[Kitchen, DiningRoom, LivingRoom],
        size: [1.6, 0.75],
        z: 0.4,
        materials: &[0, 2, 4],
    },
    Category {
        name: "chair",
        rooms: &[DiningRoom, Office, Kitchen, Bedroom],
        size: [0.5, 0.9],
        z: 0.45,
        materials: &[0, 1, 3, 5],
    },
    Category {
        name: "sofa",
        rooms: &[LivingRoom, Office],
        size: [2.0, 0.8],
        z: 0.4,
        materials: &[3],
    },
    Category {
        name: "armchair",
        rooms: &[LivingRoom, Bedroom],
        size: [0.9, 0.9],
        z: 0.45,
        materials: &[3],
    },
    Category {
        name: "television",
        rooms: &[LivingRoom, Bedroom],
        size: [1.2, 0.7],
        z: 1.2,
        materials: &[],
    },
    Category {
        name: "fireplace",
        rooms: &[LivingRoom, DiningRoom],
        size: [1.5, 1.2],
        z: 0.6,
        materials: &[4],
    },
    Category {
        name: "plant",
        rooms: &[LivingRoom, Hallway, Entryway, Office, DiningRoom, Stairs],
        size: [0.6, 1.2],
        z: 0.6,
        materials: &[],
    },
    Category {
        name: "painting",
        rooms: &[LivingRoom, Hallway, DiningRoom, Bedroom, Stairs, Entryway],
        size: [1.0, 0.8],
        z: 1.6,
        materials: &[],
    },
    Category {
        name: "rug",
        rooms: &[LivingRoom, Bedroom, Hallway, Entryway],
        size: [2.0, 0.3],
        z: 0.05,
        materials: &[],
    },
    Category {
        name: "desk",
        rooms: &[Office, Bedroom],
        size: [1.4, 0.75],
        z: 0.4,
        materials: &[0, 2, 1],
    },
    Category {
        name: "bookshelf",
        rooms: &[Office, LivingRoom],
        size: [1.0, 2.0],
        z: 1.0,
        materials: &[0, 1],
    },
    Category {
        name: "computer",
        rooms: &[Office],
        size: [0.5, 0.4],
        z: 1.0,
        materials: &[5],
    },
    Category {
        name: "washer",
        rooms: &[Laundry],
        size: [0.6, 0.9],
        z: 0.45,
        materials: &[1, 5],
    },
    Category {
        name: "basket",
        rooms: &[Laundry, Bathroom],
        size: [0.5, 0.5],
        z: 0.25,
        materials: &[5],
    },
    Category {
        name: "bench",
        rooms: &[Entryway, Hallway, Stairs],
        size: [1.2, 0.5],
        z: 0.25,
        materials: &[0, 1],
    },
];

/// An object's attributes: colour always, material and size when it has one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Attributes {
    pub colour: usize,
    pub material: Option<usize>,
    /// 0 small, 1 large, None medium.
    pub size: Option<usize>,
}

/// The visual concepts a view is composed from; each has a fixed embedding
/// and a fixed "ImageNet" class.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Concept {
    Room(RoomKind),
    Category(usize),
    Colour(usize),
    Material(usize),
    Size(usize),
    Door,
    Floor,
    Ceiling,
}

/// Number of distinct concepts (size of the embedding table).
pub const N_CONCEPTS: usize =
    ROOM_KINDS.len() + CATEGORIES.len() + COLOURS.len() + MATERIALS.len() + SIZES.len() + 3;

impl Concept {
    pub fn index(self) -> usize {
        let r = ROOM_KINDS.len();
        let c = r + CATEGORIES.len();
        let col = c + COLOURS.len();
        let m = col + MATERIALS.len();
        let s = m + SIZES.len();
        match self {
            Concept::Room(k) => k.index(),
            Concept::Category(i) => r + i,
            Concept::Colour(i) => c + i,
            Concept::Material(i) => col + i,
            Concept::Size(i) => m + i,
            Concept::Door => s,
            Concept::Floor => s + 1,
            Concept::Ceiling => s + 2,
        }
    }
}

/// Category index by name (exact canonical name).
pub fn category_index(name: &str) -> Option<usize> {
    CATEGORIES.iter().position(|c| c.name == name)
}

/// Categories that can appear in a room of this kind.
pub fn categories_for(kind: RoomKind) -> Vec<usize> {
    (0..CATEGORIES.len())
        .filter(|&i| CATEGORIES[i].rooms.contains(&kind))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn concept_indices_are_a_bijection() {
        let mut all = Vec::new();
        all.extend(ROOM_KINDS.iter().map(|&k| Concept::Room(k)));
        all.extend((0..CATEGORIES.len()).map(Concept::Category));
        all.extend((0..COLOURS.len()).map(Concept::Colour));
        all.extend((0..MATERIALS.len()).map(Concept::Material));
        all.extend((0..SIZES.len()).map(Concept::Size));
        all.extend([Concept::Door, Concept::Floor, Concept::Ceiling]);
        let mut ix: Vec<usize> = all.iter().map(|c| c.index()).collect();
        ix.sort();
        assert_eq!(ix, (0..N_CONCEPTS).collect::<Vec<_>>());
    }

    #[test]
    fn every_room_kind_but_stairs_has_objects() {
        for k in ROOM_KINDS {
            assert!(categories_for(k).len() >= 2, "{k:?}");
        }
    }
}
