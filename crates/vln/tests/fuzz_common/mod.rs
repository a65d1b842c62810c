//! Input generators shared by the property-test fuzzers of both crates
//! (`crates/vln/tests/fuzz_parsers.rs`, `crates/cosmo/tests/fuzz_inputs.rs`,
//! which includes this file by path): the case budget, structure-aware
//! edits of a valid document tree ([`Doc`], implemented here for JSON) and
//! byte-level edits of its text (truncation, flips, splices).
#![allow(dead_code)]

use proptest::prelude::*;
use proptest::test_runner::{Config, FileFailurePersistence};
use serde_json::Value;

/// Cases per property: `PROPTEST_CASES` when set (to fuzz longer), else
/// `default` (sized so each test file runs in well under a minute in a
/// debug build). Failures are saved beside the test file
/// (`source`, the test file's `file!()`, with the extension
/// `.proptest-regressions`) and replayed first on every later run.
pub fn config(default: u32, source: &'static str) -> Config {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default);
    Config {
        cases,
        source_file: Some(source),
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource(
            "proptest-regressions",
        ))),
        ..Config::default()
    }
}

/// Runs `test` on `default` cases (or `PROPTEST_CASES`) of `strategy`,
/// counting the outcome labels it returns; prints the counts and the time
/// (shown with `--nocapture`) and fails with the shrunk input on a panic.
/// `source` is the calling test file's `file!()` (see [`config`]).
pub fn fuzz<S>(
    source: &'static str,
    name: &str,
    default: u32,
    strategy: S,
    test: impl Fn(&S::Value) -> &'static str,
) where
    S: Strategy,
    S::Value: std::fmt::Debug,
{
    let counts = std::cell::RefCell::new(std::collections::BTreeMap::<&'static str, u64>::new());
    let start = std::time::Instant::now();
    let mut runner = proptest::test_runner::TestRunner::new(config(default, source));
    let result = runner.run(&strategy, |v| {
        let label = test(&v);
        *counts.borrow_mut().entry(label).or_default() += 1;
        Ok(())
    });
    let counts = counts.into_inner();
    eprintln!(
        "fuzz {name}: {} cases in {:.1?}: {counts:?}",
        counts.values().sum::<u64>(),
        start.elapsed()
    );
    if let Err(e) = result {
        panic!("fuzz {name}: {e}");
    }
}

/// What a structure-aware edit does at the node it reaches.
#[derive(Debug, Clone, Copy)]
pub enum EditKind {
    /// Remove a field or an element.
    Delete,
    /// Array: repeat an element; object: copy one field's value onto another.
    Duplicate,
    /// Replace a child with a value from the palette (retyping it, or a number
    /// made NaN, negative, huge, ...).
    Replace,
    /// Replace a child with an empty array / object / string of its kind.
    Empty,
    /// Replace a child with a string found elsewhere in the document (a
    /// viewpoint id where an instr_id was, a wrong scan, ...).
    Steal,
    /// Add an unknown field (object) or a palette element (array).
    Add,
    /// Swap two children.
    Swap,
    /// Replace leaf `pick` of the whole tree (a scalar or an empty
    /// container, in depth-first order; the path is ignored) with a palette
    /// value: reaches deep numbers such as one coordinate of a pose.
    Leaf,
}

/// One edit: walk `path` (each step picks child `step % len`, stopping at
/// the last container on the way), then apply `kind` to child `pick` of the
/// node reached, with `alt` choosing the second child or the palette entry.
#[derive(Debug, Clone)]
pub struct Edit {
    pub path: Vec<u16>,
    pub kind: EditKind,
    pub pick: u16,
    pub alt: u16,
}

pub fn edit() -> impl Strategy<Value = Edit> {
    let kind = prop_oneof![
        1 => Just(EditKind::Delete),
        1 => Just(EditKind::Duplicate),
        1 => Just(EditKind::Replace),
        1 => Just(EditKind::Empty),
        1 => Just(EditKind::Steal),
        1 => Just(EditKind::Add),
        1 => Just(EditKind::Swap),
        3 => Just(EditKind::Leaf),
    ];
    (
        prop::collection::vec(any::<u16>(), 0..6),
        kind,
        any::<u16>(),
        any::<u16>(),
    )
        .prop_map(|(path, kind, pick, alt)| Edit {
            path,
            kind,
            pick,
            alt,
        })
}

pub fn edits() -> impl Strategy<Value = Vec<Edit>> {
    prop::collection::vec(edit(), 1..4)
}

/// A document tree the edits apply to (JSON here, TOML in cosmo's fuzzer).
pub trait Doc: Clone {
    /// Children of a container (empty for a scalar).
    fn len(&self) -> usize;
    fn child(&self, i: usize) -> Option<&Self>;
    fn child_mut(&mut self, i: usize) -> Option<&mut Self>;
    fn remove(&mut self, i: usize);
    /// Array: insert a clone of element i after it; object: set field
    /// `(i + 1) % len` to a clone of field i.
    fn duplicate(&mut self, i: usize);
    fn set(&mut self, i: usize, v: Self);
    fn swap(&mut self, i: usize, j: usize);
    /// Adds `v` as a new element / under an unknown key.
    fn add(&mut self, v: Self);
    /// The empty value of `self`'s kind.
    fn emptied(&self) -> Self;
    fn string(s: String) -> Self;
    /// Every string (and object key) in the tree.
    fn strings(&self, out: &mut Vec<String>);
    /// Values to put in place of a child: every type, edge-case numbers.
    fn palette() -> Vec<Self>;
}

fn leaves<D: Doc>(d: &D) -> usize {
    match d.len() {
        0 => 1,
        n => (0..n).map(|i| leaves(d.child(i).unwrap())).sum(),
    }
}

/// Leaf `k` (depth-first) of `d`, for `k < leaves(d)`.
fn leaf_mut<D: Doc>(mut d: &mut D, mut k: usize) -> &mut D {
    while d.len() > 0 {
        let mut i = 0;
        loop {
            let n = leaves(d.child(i).unwrap());
            if k < n {
                break;
            }
            k -= n;
            i += 1;
        }
        d = d.child_mut(i).unwrap();
    }
    d
}

/// Applies `edits` in order; edits that reach no container do nothing.
pub fn apply<D: Doc>(doc: &mut D, edits: &[Edit]) {
    let palette = D::palette();
    for e in edits {
        if let EditKind::Leaf = e.kind {
            let k = e.pick as usize % leaves(doc);
            *leaf_mut(doc, k) = palette[e.alt as usize % palette.len()].clone();
            continue;
        }
        let mut strings = Vec::new();
        doc.strings(&mut strings);
        let mut node = &mut *doc;
        for &step in &e.path {
            let n = node.len();
            if n == 0 {
                break;
            }
            let i = step as usize % n;
            if node.child_mut(i).is_some_and(|c| c.len() > 0) {
                node = node.child_mut(i).unwrap();
            } else {
                break;
            }
        }
        let n = node.len();
        if n == 0 {
            if let EditKind::Add = e.kind {
                node.add(palette[e.alt as usize % palette.len()].clone());
            }
            continue;
        }
        let i = e.pick as usize % n;
        match e.kind {
            EditKind::Delete => node.remove(i),
            EditKind::Duplicate => node.duplicate(i),
            EditKind::Replace => node.set(i, palette[e.alt as usize % palette.len()].clone()),
            EditKind::Empty => {
                let empty = node.child_mut(i).map(|c| c.emptied());
                if let Some(v) = empty {
                    node.set(i, v);
                }
            }
            EditKind::Steal => {
                let s = if strings.is_empty() {
                    String::new()
                } else {
                    strings[e.alt as usize % strings.len()].clone()
                };
                node.set(i, D::string(s));
            }
            EditKind::Add => node.add(palette[e.alt as usize % palette.len()].clone()),
            EditKind::Swap => node.swap(i, e.alt as usize % n),
            EditKind::Leaf => unreachable!("handled above"),
        }
    }
}

/// Marks a raw token to splice into JSON text in place of a string
/// (`NaN`, `1e999`, ...: numbers serde_json's `Value` cannot hold).
const RAW: &str = "\u{1}RAW:";
const RAW_TOKENS: [&str; 8] = [
    "NaN",
    "Infinity",
    "-Infinity",
    "1e999",
    "-1e999",
    "18446744073709551616",
    "-0",
    "1e-400",
];

impl Doc for Value {
    fn len(&self) -> usize {
        match self {
            Value::Array(a) => a.len(),
            Value::Object(o) => o.len(),
            _ => 0,
        }
    }
    fn child(&self, i: usize) -> Option<&Self> {
        match self {
            Value::Array(a) => a.get(i),
            Value::Object(o) => o.values().nth(i),
            _ => None,
        }
    }
    fn child_mut(&mut self, i: usize) -> Option<&mut Self> {
        match self {
            Value::Array(a) => a.get_mut(i),
            Value::Object(o) => o.values_mut().nth(i),
            _ => None,
        }
    }
    fn remove(&mut self, i: usize) {
        match self {
            Value::Array(a) => {
                a.remove(i);
            }
            Value::Object(o) => {
                let k = o.keys().nth(i).cloned().unwrap();
                o.remove(&k);
            }
            _ => {}
        }
    }
    fn duplicate(&mut self, i: usize) {
        match self {
            Value::Array(a) => {
                let v = a[i].clone();
                a.insert(i + 1, v);
            }
            Value::Object(o) => {
                let n = o.len();
                let v = o.values().nth(i).cloned().unwrap();
                *o.values_mut().nth((i + 1) % n).unwrap() = v;
            }
            _ => {}
        }
    }
    fn set(&mut self, i: usize, v: Self) {
        if let Some(c) = self.child_mut(i) {
            *c = v;
        }
    }
    fn swap(&mut self, i: usize, j: usize) {
        match self {
            Value::Array(a) => a.swap(i, j),
            Value::Object(o) => {
                let a = o.values().nth(i).cloned().unwrap();
                let b = o.values().nth(j).cloned().unwrap();
                *o.values_mut().nth(i).unwrap() = b;
                *o.values_mut().nth(j).unwrap() = a;
            }
            _ => {}
        }
    }
    fn add(&mut self, v: Self) {
        match self {
            Value::Array(a) => a.push(v),
            Value::Object(o) => {
                o.insert(format!("fuzz_unknown_{}", o.len()), v);
            }
            _ => {}
        }
    }
    fn emptied(&self) -> Self {
        match self {
            Value::Array(_) => Value::Array(Vec::new()),
            Value::Object(_) => Value::Object(Default::default()),
            Value::String(_) => Value::String(String::new()),
            Value::Number(_) => Value::from(0),
            Value::Bool(_) => Value::Bool(false),
            Value::Null => Value::Null,
        }
    }
    fn string(s: String) -> Self {
        Value::String(s)
    }
    fn strings(&self, out: &mut Vec<String>) {
        match self {
            Value::String(s) => out.push(s.clone()),
            Value::Array(a) => a.iter().for_each(|v| v.strings(out)),
            Value::Object(o) => o.iter().for_each(|(k, v)| {
                out.push(k.clone());
                v.strings(out);
            }),
            _ => {}
        }
    }
    fn palette() -> Vec<Self> {
        use serde_json::json;
        let mut p = vec![
            json!(null),
            json!(true),
            json!(0),
            json!(-1),
            json!(1.5),
            json!(-1e300),
            json!(1e300),
            json!(u64::MAX),
            json!(i64::MIN),
            json!(4_294_967_296u64),
            json!(""),
            json!("x"),
            json!("NaN"),
            json!([]),
            json!({}),
            json!([null]),
            json!([[]]),
            json!({"": null}),
        ];
        p.extend(
            RAW_TOKENS
                .iter()
                .map(|t| Value::String(format!("{RAW}{t}"))),
        );
        p
    }
}

/// JSON text of `v`, with palette markers replaced by their raw tokens.
pub fn json_text(v: &Value) -> String {
    let mut s = serde_json::to_string(v).unwrap();
    for t in RAW_TOKENS {
        s = s.replace(&format!("\"\\u0001RAW:{t}\""), t);
    }
    s
}

/// A byte-level edit of a document's text; positions wrap at its length.
#[derive(Debug, Clone)]
pub enum ByteEdit {
    Truncate(u32),
    Flip(u32, u8),
    Insert(u32, Vec<u8>),
    Delete(u32, u16),
    /// Copy `len` bytes from `from` to `to` (overwriting).
    Splice {
        from: u32,
        len: u16,
        to: u32,
    },
}

pub fn byte_edit() -> impl Strategy<Value = ByteEdit> {
    prop_oneof![
        any::<u32>().prop_map(ByteEdit::Truncate),
        (any::<u32>(), 1..=255u8).prop_map(|(p, x)| ByteEdit::Flip(p, x)),
        (any::<u32>(), prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(p, b)| ByteEdit::Insert(p, b)),
        (any::<u32>(), 1..64u16).prop_map(|(p, n)| ByteEdit::Delete(p, n)),
        (any::<u32>(), 1..512u16, any::<u32>()).prop_map(|(from, len, to)| ByteEdit::Splice {
            from,
            len,
            to
        }),
    ]
}

/// Mostly none (three cases in four), else 1..=max (none when max is 0):
/// text edits nearly always make a document unparsable, tree edits mostly
/// keep it parsable.
pub fn byte_edits(max: usize) -> BoxedStrategy<Vec<ByteEdit>> {
    if max == 0 {
        return Just(Vec::new()).boxed();
    }
    prop_oneof![
        3 => Just(Vec::new()),
        1 => prop::collection::vec(byte_edit(), 1..=max),
    ]
    .boxed()
}

pub fn apply_bytes(bytes: &mut Vec<u8>, edits: &[ByteEdit]) {
    for e in edits {
        let n = bytes.len();
        if n == 0 {
            if let ByteEdit::Insert(_, b) = e {
                bytes.extend_from_slice(b);
            }
            continue;
        }
        let at = |p: u32| p as usize % n;
        match e {
            ByteEdit::Truncate(p) => bytes.truncate(at(*p)),
            ByteEdit::Flip(p, x) => bytes[at(*p)] ^= x,
            ByteEdit::Insert(p, b) => {
                let i = at(*p);
                bytes.splice(i..i, b.iter().copied());
            }
            ByteEdit::Delete(p, len) => {
                let i = at(*p);
                bytes.drain(i..(i + *len as usize).min(n));
            }
            ByteEdit::Splice { from, len, to } => {
                let (f, t) = (at(*from), at(*to));
                let len = (*len as usize).min(n - f).min(n - t);
                let chunk = bytes[f..f + len].to_vec();
                bytes[t..t + len].copy_from_slice(&chunk);
            }
        }
    }
}

/// Text mutated at the byte level; invalid UTF-8 becomes U+FFFD (the
/// parsers take `&str`; the file readers refuse such bytes up front).
pub fn mutate_text(text: &str, edits: &[ByteEdit]) -> String {
    let mut b = text.as_bytes().to_vec();
    apply_bytes(&mut b, edits);
    String::from_utf8_lossy(&b).into_owned()
}

/// Strings of JSON/TOML punctuation, digits and words: random text that gets
/// further into a parser than arbitrary Unicode does.
pub fn syntaxish() -> impl Strategy<Value = String> {
    "[\\[\\]{}\":,=.0-9a-z_ \n+-]{0,200}"
}

/// Arbitrary Unicode text.
pub fn any_text() -> impl Strategy<Value = String> {
    "\\PC{0,300}"
}
