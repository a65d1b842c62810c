//! Feature files written by h5py (tests/fixtures/features, made by
//! tests/fixtures/make_h5_fixtures.py) and by our own writer.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use vln::features::{
    feature_key, write_object_features, write_view_features, ObjectFeatureStore, ObjectFeatures,
    ViewFeatureStore, FEAT_DIM, LOGIT_DIM, MAX_OBJECTS, NUM_VIEWS,
};
use vln::Error;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/features")
        .join(name)
}

/// The generator's closed form (make_h5_fixtures.py, `view_value`).
fn pattern(k: i64, rows: usize, cols: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows * cols);
    for i in 0..rows as i64 {
        for j in 0..cols as i64 {
            out.push(((((i * cols as i64 + j) * 37 + k * 101) % 1024 - 512) as f64 / 64.0) as f32);
        }
    }
    out
}

const KEYS: [&str; 2] = [
    "8194nk5LbLH_c9e8dc09263e4d0da77d16de0ecddd39",
    "8194nk5LbLH_0a8a3b7e2d7a4e8ab3b6f0e0f6b0c4d1",
];

/// Bit-exact comparison that reports the first difference, not both vectors.
#[track_caller]
fn assert_same(got: &[f32], want: &[f32], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    if let Some(i) = (0..got.len()).find(|&i| got[i].to_bits() != want[i].to_bits()) {
        panic!("{what}: first difference at {i}: {} vs {}", got[i], want[i]);
    }
}

/// A view table back in its stored row layout (features then logits per row).
fn stored_rows(f: &vln::features::ViewFeatures) -> Vec<f32> {
    match &f.logits {
        None => f.feats.clone(),
        Some(l) => f
            .feats
            .chunks(FEAT_DIM)
            .zip(l.chunks(LOGIT_DIM))
            .flat_map(|(a, b)| a.iter().chain(b).copied())
            .collect(),
    }
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vln-data-features-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn h5py_float64_gzip_1768_reads_bit_identically() {
    let store = ViewFeatureStore::open(fixture("views_f64_gzip.h5")).unwrap();
    assert_eq!(store.len(), 2);
    let probe: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture("h5py_probe.json")).unwrap())
            .unwrap();
    for (k, key) in KEYS.iter().enumerate() {
        let (scan, vp) = key.split_once('_').unwrap();
        let f = store.get(scan, vp).unwrap();
        let full = pattern(k as i64, NUM_VIEWS, FEAT_DIM + LOGIT_DIM);
        let want_feats: Vec<f32> = full.chunks(1768).flat_map(|r| r[..768].to_vec()).collect();
        let want_logits: Vec<f32> = full.chunks(1768).flat_map(|r| r[768..].to_vec()).collect();
        assert_same(&f.feats, &want_feats, key);
        assert_same(f.logits.as_ref().unwrap(), &want_logits, key);
        assert_same(&stored_rows(&f), &full, key);
        // h5py's own reading of the same file.
        let p = &probe[*key];
        assert_eq!(f.view(5)[700] as f64, p["r5c700"].as_f64().unwrap());
        assert_eq!(
            f.view_logits(35).unwrap()[999] as f64,
            p["r35c1767"].as_f64().unwrap()
        );
        let sum: f64 = f
            .feats
            .iter()
            .chain(f.logits.as_ref().unwrap())
            .map(|v| *v as f64)
            .sum();
        assert_eq!(sum, p["sum"].as_f64().unwrap());
    }
}

#[test]
fn float32_768_without_logits_contiguous_and_gzip() {
    let store = ViewFeatureStore::open(fixture("views_f32.h5")).unwrap();
    for (k, key) in KEYS.iter().chain(&["scanB_vp0"]).enumerate() {
        let f = store.get_key(key).unwrap();
        assert!(f.logits.is_none());
        assert_same(&f.feats, &pattern(k as i64, 36, 768), key);
    }
}

#[test]
fn cache_returns_the_same_rows_and_stays_bounded() {
    let store = ViewFeatureStore::open_with_cache(fixture("views_f32.h5"), 2).unwrap();
    let a = store.get_key(KEYS[0]).unwrap();
    assert!(Arc::ptr_eq(&a, &store.get_key(KEYS[0]).unwrap()));
    store.get_key(KEYS[1]).unwrap();
    store.get_key("scanB_vp0").unwrap();
    assert_eq!(store.cached(), 2);
    // Evicted and re-read: equal content, new allocation.
    let again = store.get_key(KEYS[0]).unwrap();
    assert_eq!(*a, *again);
}

#[test]
fn shared_between_threads() {
    let store =
        Arc::new(ViewFeatureStore::open_with_cache(fixture("views_f64_gzip.h5"), 1).unwrap());
    let handles: Vec<_> = (0..4)
        .map(|t| {
            let store = store.clone();
            std::thread::spawn(move || {
                for i in 0..6 {
                    let k = (t + i) % 2;
                    let f = store.get_key(KEYS[k]).unwrap();
                    assert_eq!(f.view(0)[1], pattern(k as i64, 1, 1768)[1]);
                }
            })
        })
        .collect();
    for h in handles {
        h.join().unwrap();
    }
}

fn invalid_parts(e: Error) -> (PathBuf, String, String) {
    match e {
        Error::Invalid { path, key, msg } => (path, key, msg),
        other => panic!("expected Error::Invalid, got {other:?}"),
    }
}

#[test]
fn missing_key_wrong_shape_and_dtype_name_file_and_key() {
    let store = ViewFeatureStore::open(fixture("views_f32.h5")).unwrap();
    let (path, key, msg) = invalid_parts(store.get("noscan", "novp").unwrap_err());
    assert!(path.ends_with("views_f32.h5"));
    assert_eq!(key, "noscan_novp");
    assert!(msg.contains("missing"), "{msg}");

    let bad = ViewFeatureStore::open(fixture("views_bad.h5")).unwrap();
    let (_, key, msg) = invalid_parts(bad.get_key("scan_short").unwrap_err());
    assert_eq!(key, "scan_short");
    assert!(
        msg.contains("(35, 768)") && msg.contains("(36, 768)"),
        "{msg}"
    );
    let (_, key, msg) = invalid_parts(bad.get_key("scan_int").unwrap_err());
    assert_eq!(key, "scan_int");
    assert!(msg.contains("dtype") && msg.contains("float32"), "{msg}");
}

#[test]
fn not_an_hdf5_file_is_an_error() {
    let p = scratch("not.h5");
    std::fs::write(&p, b"{\"json\": true}").unwrap();
    let (path, key, msg) = invalid_parts(ViewFeatureStore::open(&p).err().unwrap());
    assert_eq!((path, key.as_str()), (p, "superblock"));
    assert!(msg.contains("not an HDF5 file"));
    assert!(matches!(
        ViewFeatureStore::open(scratch("absent.h5")),
        Err(Error::Io { .. })
    ));
}

/// Opening and reading every key of a damaged copy must give an error or the
/// original values: never a panic, never different numbers.
fn read_all_or_error(p: &Path, want: &[(String, Vec<f32>)]) -> bool {
    let Ok(store) = ViewFeatureStore::open_with_cache(p, 0) else {
        return true;
    };
    let mut failed = false;
    for (key, w) in want {
        match store.get_key(key) {
            Ok(f) => assert_same(&stored_rows(&f), w, &format!("{}: {key}", p.display())),
            Err(_) => failed = true,
        }
    }
    failed
}

fn originals() -> Vec<(String, Vec<f32>)> {
    let store = ViewFeatureStore::open(fixture("views_f64_gzip.h5")).unwrap();
    KEYS.iter()
        .map(|k| (k.to_string(), stored_rows(&store.get_key(k).unwrap())))
        .collect()
}

#[test]
fn truncated_file_gives_error_not_crash() {
    let bytes = std::fs::read(fixture("views_f64_gzip.h5")).unwrap();
    let want = originals();
    let p = scratch("truncated.h5");
    for len in [
        0,
        7,
        100,
        500,
        1500,
        4000,
        bytes.len() / 2,
        bytes.len() - 2000,
        bytes.len() - 1,
    ] {
        std::fs::write(&p, &bytes[..len]).unwrap();
        assert!(
            read_all_or_error(&p, &want),
            "truncation to {len} bytes went unnoticed"
        );
    }
}

#[test]
fn corrupted_file_gives_error_or_original_values() {
    let bytes = std::fs::read(fixture("views_f64_gzip.h5")).unwrap();
    let want = originals();
    let p = scratch("corrupt.h5");
    let mut detected = 0;
    let step = bytes.len() / 97;
    for at in (0..bytes.len()).step_by(step) {
        let mut b = bytes.clone();
        for x in &mut b[at..(at + 16).min(bytes.len())] {
            *x ^= 0x5a;
        }
        std::fs::write(&p, &b).unwrap();
        detected += read_all_or_error(&p, &want) as usize;
    }
    // Most of the file is compressed data, whose damage the checksums catch.
    assert!(detected > 50, "only {detected} of ~97 corruptions detected");
}

fn objects(n: usize, logits: bool, ids: impl Fn(usize) -> String) -> ObjectFeatures {
    ObjectFeatures {
        feats: (0..n * FEAT_DIM).map(|i| i as f32 * 0.5).collect(),
        logits: logits.then(|| (0..n * LOGIT_DIM).map(|i| -(i as f32)).collect()),
        directions: (0..n).map(|i| [i as f32 * 0.1, -0.2]).collect(),
        sizes: (0..n).map(|i| [10.0 + i as f32, 20.0]).collect(),
        bboxes: (0..n)
            .map(|i| [i as f32, 1.0, 10.0 + i as f32, 20.0])
            .collect(),
        obj_ids: (0..n).map(ids).collect(),
    }
}

#[test]
fn h5py_object_features_with_attributes() {
    let store = ObjectFeatureStore::open(fixture("objects.h5")).unwrap();
    let a = store.get("scanA", "vp0").unwrap();
    assert_eq!(a.obj_ids, ["100", "107", "114"]);
    assert_eq!(a.directions, [[-1.0, 0.0], [-0.75, -0.125], [-0.5, -0.25]]);
    assert_eq!(a.sizes, [[5.0, 3.0], [15.0, 7.0], [25.0, 11.0]]);
    assert_eq!(a.bboxes[2], [2.0, 3.0, 25.0, 11.0]);
    let full = pattern(0, 3, 1768);
    assert_same(a.object(2), &full[2 * 1768..2 * 1768 + 768], "object 2");
    assert_eq!(a.logits.as_ref().unwrap().len(), 3 * LOGIT_DIM);
    // 25 objects stored, DUET keeps the first 20.
    let b = store.get("scanA", "vp1").unwrap();
    assert_eq!(b.len(), MAX_OBJECTS);
    assert_eq!(b.obj_ids.last().unwrap(), &(100 + 7 * 19).to_string());
    assert_same(
        b.object(19),
        &pattern(1, 20, 1768)[19 * 1768..19 * 1768 + 768],
        "object 19",
    );
    // A (0, 1768) dataset and an absent key both mean "no objects".
    assert!(store.get("scanA", "vp2").unwrap().is_empty());
    assert!(store.get("scanA", "nothing").unwrap().is_empty());
}

#[test]
fn writer_round_trips_views() {
    let p = scratch("written_views.h5");
    let items: Vec<(String, Vec<f32>)> = (0..3)
        .map(|k| {
            (
                feature_key("synthScan", &format!("vp{k}")),
                pattern(k, 36, 1768),
            )
        })
        .collect();
    assert_eq!(
        write_view_features(&p, 1768, items.iter().map(|(k, v)| (k, v))).unwrap(),
        3
    );
    let store = ViewFeatureStore::open(&p).unwrap();
    for (k, (key, v)) in items.iter().enumerate() {
        let f = store.get_key(key).unwrap();
        assert_same(&stored_rows(&f), v, &format!("vp{k}"));
    }
    // 768-wide, no logits.
    write_view_features(&p, 768, [("s_v", pattern(9, 36, 768))]).unwrap();
    let f = ViewFeatureStore::open(&p).unwrap().get("s", "v").unwrap();
    assert!(f.logits.is_none());
    assert_same(&f.feats, &pattern(9, 36, 768), "s_v");
}

#[test]
fn writer_rejects_bad_rows_and_duplicates() {
    let p = scratch("rejected.h5");
    let (_, key, msg) =
        invalid_parts(write_view_features(&p, 768, [("a_b", vec![0.0; 35 * 768])]).unwrap_err());
    assert_eq!(key, "a_b");
    assert!(msg.contains("36 x 768"), "{msg}");
    let rows = vec![0.0f32; 36 * 768];
    let (_, key, msg) =
        invalid_parts(write_view_features(&p, 768, [("a_b", &rows), ("a_b", &rows)]).unwrap_err());
    assert_eq!((key.as_str(), msg.as_str()), ("a_b", "duplicate key"));
    assert!(write_view_features(&p, 512, [("a_b", &rows)]).is_err());
    assert!(!p.exists(), "a failed write must leave nothing behind");
}

#[test]
fn writer_round_trips_objects() {
    let p = scratch("written_objects.h5");
    let with_logits = objects(3, true, |i| (200 + i).to_string());
    let plain = objects(2, false, |i| format!("obj-{i}"));
    let empty = ObjectFeatures::default();
    let n = write_object_features(
        &p,
        [("s_a", &with_logits), ("s_b", &plain), ("s_c", &empty)],
    )
    .unwrap();
    assert_eq!(n, 3);
    let store = ObjectFeatureStore::open(&p).unwrap();
    assert_eq!(*store.get("s", "a").unwrap(), with_logits);
    assert_eq!(*store.get("s", "b").unwrap(), plain);
    assert!(store.get("s", "c").unwrap().is_empty());
    assert!(!store.contains("s", "c"));

    let mut broken = objects(2, false, |i| i.to_string());
    broken.sizes.pop();
    let (_, key, msg) = invalid_parts(write_object_features(&p, [("s_x", &broken)]).unwrap_err());
    assert_eq!(key, "s_x");
    assert!(msg.contains("sizes"), "{msg}");
}
