//! Side-by-side execution of the independent halves of an inference step.
//!
//! On this project's 2-core target, burn-flex's own parallelism (rayon-split
//! matmuls above ~7 M multiply-adds) loses to one thread at the shapes of a
//! navigation step: the split and wake-ups cost more than the second core
//! gives. Running two independent sub-graphs (the global and local branches,
//! the current node and the ghost nodes, the two branches' text parts, two
//! halves of a text batch) each on its own single-thread pool uses both
//! cores with no splitting. The sub-graphs of a step run op for op as they
//! would in order, so their results are bit-identical to that; a text batch
//! split in halves multiplies fewer rows at a time, equal to rounding.

use std::cell::Cell;
use std::sync::OnceLock;

use burn::prelude::Tensor;
use rayon::{ThreadPool, ThreadPoolBuilder};

fn pool(cell: &'static OnceLock<ThreadPool>, name: &'static str) -> &'static ThreadPool {
    cell.get_or_init(|| {
        ThreadPoolBuilder::new()
            .num_threads(1)
            .thread_name(move |_| name.to_string())
            // The model's ops recurse deeply through burn's dispatch.
            .stack_size(16 << 20)
            .build()
            .expect("build a single-thread pool")
    })
}

static POOL_A: OnceLock<ThreadPool> = OnceLock::new();
static POOL_B: OnceLock<ThreadPool> = OnceLock::new();

thread_local! {
    static KEPT: Cell<bool> = const { Cell::new(false) };
}

/// Keeps this thread's steps on this thread (for callers that already run
/// one model per core, like the demo's side-by-side training): the two
/// pools are shared by the process.
pub fn keep_to_this_thread() {
    KEPT.with(|k| k.set(true));
}

/// How a step runs its halves, decided once on the caller's thread (inside
/// the single-thread pools rayon reports one thread).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Par {
    side_by_side: bool,
}

impl Par {
    /// Everything on the caller's thread, in order.
    pub const OFF: Par = Par {
        side_by_side: false,
    };

    pub fn side_by_side(self) -> bool {
        self.side_by_side
    }

    /// Side by side for inference only: not for a model on an autodiff
    /// backend (its graph is built in op order), judged by one of its
    /// weights, as an autodiff tensor reports the inner device; with two or
    /// more threads in the caller's pool; not while counting MACs (the
    /// counter is thread-local); and not on a thread [`keep_to_this_thread`]
    /// marked.
    pub fn for_weights<const D: usize>(weight: Tensor<D>) -> Self {
        let autodiff = weight.into_dispatch().autodiff != Default::default();
        Self {
            side_by_side: !autodiff
                && rayon::current_num_threads() >= 2
                && !crate::cost::is_measuring()
                && !KEPT.with(Cell::get),
        }
    }

    /// Runs `a` and `b`, side by side on the two single-thread pools, or one
    /// after the other on the caller's thread.
    pub fn join<RA: Send, RB: Send>(
        self,
        a: impl FnOnce() -> RA + Send,
        b: impl FnOnce() -> RB + Send,
    ) -> (RA, RB) {
        if !self.side_by_side {
            let ra = a();
            return (ra, b());
        }
        // `b` goes to pool B's thread; `a` runs on pool A's (inline when the
        // caller is already there); the scope waits for both.
        let mut rb = None;
        let ra = pool(&POOL_B, "cosmo-par-b").in_place_scope(|s| {
            s.spawn(|_| rb = Some(b()));
            pool(&POOL_A, "cosmo-par-a").install(a)
        });
        (ra, rb.expect("the scope waits for its job"))
    }

    /// Runs `f` on one thread (the serial parts between joins are faster
    /// unsplit at these shapes), or as is.
    pub fn serial<R: Send>(self, f: impl FnOnce() -> R + Send) -> R {
        if self.side_by_side {
            pool(&POOL_A, "cosmo-par-a").install(f)
        } else {
            f()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::prelude::*;

    #[test]
    fn only_inference_weights_go_side_by_side() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        pool.install(|| {
            let on =
                |device: &Device| Par::for_weights(Tensor::<1>::zeros([2], device)).side_by_side();
            assert!(on(&Device::flex()));
            assert!(!on(&Device::flex().autodiff()));
            let tracked = Tensor::<1>::zeros([2], &Device::flex().autodiff()).require_grad();
            assert!(!Par::for_weights(tracked).side_by_side());
        });
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        one.install(|| {
            assert!(!Par::for_weights(Tensor::<1>::zeros([2], &Device::flex())).side_by_side())
        });
    }
}
