//! Multiply-accumulate accounting from the shapes actually executed.
//!
//! The linear, attention, convolution and scan wrappers call [`add`] with the
//! MACs of the op they just ran; [`scope`] guards name the module path. The
//! counter lives in a thread-local and is off unless [`measure`] is running,
//! so the hot path pays one thread-local read per op. Elementwise work
//! (activations, LayerNorm, softmax) is not counted, as fvcore's matmul-only
//! convention used by the paper.

use std::cell::RefCell;
use std::collections::BTreeMap;

#[derive(Default)]
struct Counter {
    stack: Vec<&'static str>,
    totals: BTreeMap<String, u64>,
}

thread_local! {
    static COUNTER: RefCell<Option<Counter>> = const { RefCell::new(None) };
}

/// MACs per module path ("global/cs3", "text", ...), as counted by [`measure`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MacReport {
    pub by_module: BTreeMap<String, u64>,
}

impl MacReport {
    pub fn total(&self) -> u64 {
        self.by_module.values().sum()
    }

    /// Sum over paths whose first component is `top` (e.g. "text").
    pub fn top_level(&self) -> BTreeMap<String, u64> {
        let mut out = BTreeMap::new();
        for (k, v) in &self.by_module {
            let top = k.split('/').next().unwrap_or("").to_string();
            *out.entry(top).or_insert(0) += v;
        }
        out
    }
}

/// Runs `f` with counting on and returns what it counted.
pub fn measure<R>(f: impl FnOnce() -> R) -> (R, MacReport) {
    COUNTER.with(|c| *c.borrow_mut() = Some(Counter::default()));
    let out = f();
    let counter = COUNTER.with(|c| c.borrow_mut().take()).unwrap_or_default();
    (
        out,
        MacReport {
            by_module: counter.totals,
        },
    )
}

/// Whether [`measure`] is counting on this thread (work moved to another
/// thread would escape the count).
pub fn is_measuring() -> bool {
    COUNTER.with(|c| c.borrow().is_some())
}

/// Adds `macs` to the current module path (no-op when not measuring).
pub fn add(macs: u64) {
    COUNTER.with(|c| {
        if let Some(counter) = c.borrow_mut().as_mut() {
            let key = if counter.stack.is_empty() {
                "other".to_string()
            } else {
                counter.stack.join("/")
            };
            *counter.totals.entry(key).or_insert(0) += macs;
        }
    });
}

/// Pushes a module name for the lifetime of the returned guard.
pub fn scope(name: &'static str) -> ScopeGuard {
    let active = COUNTER.with(|c| {
        if let Some(counter) = c.borrow_mut().as_mut() {
            counter.stack.push(name);
            true
        } else {
            false
        }
    });
    ScopeGuard { active }
}

pub struct ScopeGuard {
    active: bool,
}

impl Drop for ScopeGuard {
    fn drop(&mut self) {
        if self.active {
            COUNTER.with(|c| {
                if let Some(counter) = c.borrow_mut().as_mut() {
                    counter.stack.pop();
                }
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scopes_nest_and_counting_is_off_outside_measure() {
        add(5);
        let ((), report) = measure(|| {
            let _a = scope("a");
            add(2);
            {
                let _b = scope("b");
                add(3);
            }
            add(1);
        });
        assert_eq!(report.by_module.get("a"), Some(&3));
        assert_eq!(report.by_module.get("a/b"), Some(&3));
        assert_eq!(report.total(), 6);
        assert_eq!(report.top_level().get("a"), Some(&6));
    }
}
