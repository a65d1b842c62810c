//! Fault injection for the kill and divergence tests: `COSMO_FAILPOINTS`
//! names points in the training loop, comma-separated, each `NAME`,
//! `NAME@K` (fire on the K-th time the point is reached in this process;
//! default the first) or `NAME@K..` (fire on the K-th time and every time
//! after). Unset, every check is one relaxed atomic load.
//!
//! Points: `checkpoint:<base>:model|optim|manifest`, after that file of
//! checkpoint `<base>` (e.g. `last`) is renamed into place: the process says
//! so on stderr and stalls, for the test to SIGKILL it there; `loss-nan`,
//! a training step whose loss is multiplied by NaN; `f16-overflow`, an f16
//! step whose scaled loss is multiplied by 1e30 as well, so that its f16
//! gradients overflow.

use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};

/// When an armed point fires: from its `first` arrival, once or onward.
#[derive(Clone, Copy)]
struct FireAt {
    first: u64,
    onward: bool,
}

/// The armed points and how often each has been reached.
struct Armed {
    fire_at: HashMap<String, FireAt>,
    reached: Mutex<HashMap<String, u64>>,
}

fn armed() -> Option<&'static Armed> {
    static ARMED: OnceLock<Option<Armed>> = OnceLock::new();
    ARMED
        .get_or_init(|| {
            let spec = std::env::var("COSMO_FAILPOINTS").ok()?;
            let fire_at = spec
                .split(',')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(|s| {
                    let (name, k) = s.rsplit_once('@').unwrap_or((s, "1"));
                    let (k, onward) = match k.strip_suffix("..") {
                        Some(k) => (k, true),
                        None => (k, false),
                    };
                    let first = k.parse().unwrap_or(1);
                    (name.to_string(), FireAt { first, onward })
                })
                .collect();
            Some(Armed {
                fire_at,
                reached: Mutex::new(HashMap::new()),
            })
        })
        .as_ref()
}

/// Counts one arrival at point `name`; true when it is armed to fire now.
pub fn fires(name: &str) -> bool {
    let Some(a) = armed() else { return false };
    let Some(&at) = a.fire_at.get(name) else {
        return false;
    };
    let mut reached = a.reached.lock().unwrap_or_else(|p| p.into_inner());
    let n = reached.entry(name.to_string()).or_insert(0);
    *n += 1;
    *n == at.first || (at.onward && *n > at.first)
}

/// At point `name`, armed: announces it on stderr and waits to be killed.
pub fn stall(name: &str) {
    if fires(name) {
        eprintln!("failpoint {name} reached");
        loop {
            std::thread::sleep(std::time::Duration::from_secs(3600));
        }
    }
}
