//! Helpers of the unit tests.

/// The largest of `errs` (0 if there are none), or NaN if any is NaN:
/// folding with `f32::max` skips NaN, so a NaN output would pass.
pub fn worst(errs: impl IntoIterator<Item = impl Into<f64>>) -> f64 {
    errs.into_iter().map(Into::into).fold(0.0, |m: f64, e| {
        if m.is_nan() || e.is_nan() {
            f64::NAN
        } else {
            m.max(e)
        }
    })
}

#[test]
fn worst_is_the_largest_error() {
    assert_eq!(worst([0.5f32, 2.0, 1.0]), 2.0);
    assert_eq!(worst([3e-7f64, 1e-7]), 3e-7);
    assert_eq!(worst(Vec::<f32>::new()), 0.0);
}

#[test]
fn a_nan_error_anywhere_makes_the_worst_nan() {
    for errs in [
        [f32::NAN, 0.0, 0.0],
        [0.0, f32::NAN, 0.0],
        [0.0, 0.0, f32::NAN],
    ] {
        // (`fold(0.0, f32::max)`, which this replaces, gives 0 for each.)
        assert!(worst(errs).is_nan(), "{errs:?}");
    }
}

#[test]
#[should_panic(expected = "off by NaN")]
fn a_nan_error_fails_a_tolerance() {
    let w = worst([1e-7f32, f32::NAN, 2e-7]);
    assert!(w < 1e-5, "off by {w}");
}
