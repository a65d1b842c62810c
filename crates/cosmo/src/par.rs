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
//!
//! The halves are rarely equal (the ghost nodes take half as long as the
//! current node), so the thread that finishes first does not sleep: it
//! spins, taking column blocks of the other half's big projections
//! ([`share_blocks`], offered by `fused::linear`). Every output column is
//! computed by the same gemm call shape either way, so this too leaves the
//! results bit-identical. Spinning also spares the join a wake-up.
//! `cosmo bench`'s batch-1 step, in-process A/B with sharing on and off
//! (medians of 400 alternating steps, three runs): 4.91 vs 5.34, 4.97 vs
//! 5.49, 4.85 vs 5.30 ms; batch 8: 33.8 vs 35.5 ms.

use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

use burn::prelude::Tensor;
use rayon::{ThreadPool, ThreadPoolBuilder};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Side {
    A,
    B,
}

impl Side {
    fn other(self) -> Side {
        match self {
            Side::A => Side::B,
            Side::B => Side::A,
        }
    }

    /// This side's single-thread pool, built on first use; its thread
    /// knows its side (`ON_POOL`).
    fn pool(self) -> &'static ThreadPool {
        static POOLS: [OnceLock<ThreadPool>; 2] = [OnceLock::new(), OnceLock::new()];
        POOLS[self as usize].get_or_init(|| {
            ThreadPoolBuilder::new()
                .num_threads(1)
                .thread_name(move |_| format!("cosmo-par-{}", ["a", "b"][self as usize]))
                .start_handler(move |_| ON_POOL.with(|p| p.set(Some(self))))
                // The model's ops recurse deeply through burn's dispatch.
                .stack_size(16 << 20)
                .build()
                .expect("build a single-thread pool")
        })
    }
}

thread_local! {
    static KEPT: Cell<bool> = const { Cell::new(false) };
    /// Which of the two pools this thread is (None off them).
    static ON_POOL: Cell<Option<Side>> = const { Cell::new(None) };
    /// Inside one half of a [`Par::join`].
    static IN_HALF: Cell<bool> = const { Cell::new(false) };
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
    /// more threads in the caller's pool; not while counting MACs or in a
    /// half [`crate::precision`] scope (the counter and the scope are
    /// thread-local; half types on the CPU are for checking, not speed);
    /// and not on a thread [`keep_to_this_thread`] marked.
    pub fn for_weights<const D: usize>(weight: Tensor<D>) -> Self {
        // Threads side by side pay on the CPU backend only.
        let cpu = crate::device::is_cpu(&weight.device());
        let autodiff = weight.into_dispatch().autodiff != Default::default();
        Self {
            side_by_side: cpu
                && !autodiff
                && rayon::current_num_threads() >= 2
                && !crate::cost::is_measuring()
                && crate::precision::current().half().is_none()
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
        // A join inside a half runs in order: the other thread may be
        // spinning in `help_while`, deaf to new jobs on its pool.
        if !self.side_by_side || IN_HALF.with(Cell::get) {
            let ra = a();
            return (ra, b());
        }
        // `b` goes to pool B's thread; `a` runs on pool A's (inline when the
        // caller is already there); the scope waits for both.
        // Whichever half finishes first helps with the other's shared
        // blocks while that one runs. Not before it starts: it may be queued
        // behind another caller's join on this very thread.
        let (a_state, b_state) = (AtomicU8::new(QUEUED), AtomicU8::new(QUEUED));
        let mut rb = None;
        let ra = Side::B.pool().in_place_scope(|s| {
            s.spawn(|_| {
                rb = Some(half(&b_state, b));
                help_while(Side::B, &a_state);
            });
            Side::A.pool().install(|| {
                let ra = half(&a_state, a);
                help_while(Side::A, &b_state);
                ra
            })
        });
        (ra, rb.expect("the scope waits for its job"))
    }

    /// Runs `f` on one thread (the serial parts between joins are faster
    /// unsplit at these shapes), or as is.
    pub fn serial<R: Send>(self, f: impl FnOnce() -> R + Send) -> R {
        if self.side_by_side && !IN_HALF.with(Cell::get) {
            Side::A.pool().install(f)
        } else {
            f()
        }
    }
}

/// Blocks of work shared with the other pool: both threads take the next
/// block until none is left.
struct Shared {
    /// `f`, with its borrows' lifetime erased (see [`share_blocks`]).
    f: *const (dyn Fn(usize) + Sync),
    count: usize,
    next: AtomicUsize,
    /// Helpers inside `f`; `closed` bars new ones.
    active: AtomicUsize,
    closed: AtomicBool,
    panicked: AtomicBool,
}

// SAFETY: `f` is Sync, and is only called while the owner waits for it.
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

impl Shared {
    /// Enters as a helper (unless the owner has closed the work), drains,
    /// leaves.
    fn help(&self) {
        self.active.fetch_add(1, Ordering::SeqCst);
        if !self.closed.load(Ordering::SeqCst)
            && std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.drain())).is_err()
        {
            self.panicked.store(true, Ordering::SeqCst);
        }
        self.active.fetch_sub(1, Ordering::SeqCst);
    }

    /// Runs blocks until none is left.
    fn drain(&self) {
        loop {
            let i = self.next.fetch_add(1, Ordering::Relaxed);
            if i >= self.count {
                return;
            }
            // SAFETY: see `share_blocks`: `f` is alive while a block runs.
            unsafe { (*self.f)(i) };
        }
    }
}

/// A join half's state.
const QUEUED: u8 = 0;
const RUNNING: u8 = 1;
const FINISHED: u8 = 2;

/// Runs one half of a join with `IN_HALF` set and `state` RUNNING, then
/// sets FINISHED, also when `f` panics.
fn half<R>(state: &AtomicU8, f: impl FnOnce() -> R) -> R {
    struct Finish<'a>(&'a AtomicU8);
    impl Drop for Finish<'_> {
        fn drop(&mut self) {
            IN_HALF.with(|h| h.set(false));
            self.0.store(FINISHED, Ordering::SeqCst);
        }
    }
    IN_HALF.with(|h| h.set(true));
    state.store(RUNNING, Ordering::SeqCst);
    let _finish = Finish(state);
    f()
}

/// Work offered to each side (indexed by `Side as usize`), published by
/// the other side's [`share_blocks`] for a thread in [`help_while`].
static OFFERED: [Mutex<Option<Arc<Shared>>>; 2] = [Mutex::new(None), Mutex::new(None)];
static HAS_OFFER: [AtomicBool; 2] = [AtomicBool::new(false), AtomicBool::new(false)];

/// Helps with blocks offered to `side` while the other half `other` runs
/// (spinning: that half is short, and a sleeping thread wakes too late to
/// help with one linear). A half that runs never waits on this thread:
/// joins and `serial` inside a half run in place.
fn help_while(side: Side, other: &AtomicU8) {
    while other.load(Ordering::SeqCst) == RUNNING {
        if HAS_OFFER[side as usize].load(Ordering::Acquire) {
            let offer = OFFERED[side as usize]
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .clone();
            if let Some(shared) = offer {
                shared.help();
            }
        }
        std::hint::spin_loop();
    }
}

/// Runs `f(0)`, ..., `f(count - 1)`, each once, in any order: here, and on
/// the other pool's thread too when it is free to help (it joins whenever
/// it wakes or finishes what it was doing). Off the pools (side by side is
/// off) all run here in order.
///
/// For the big projections of a step: while one pool's half of the step
/// runs, the other often waits (the ghost nodes take half as long as the
/// current node), and the column blocks of a linear split over two cores
/// read half of the weights on each. The helper may start late (a sleeping
/// thread's wake-up), so the work goes in small blocks, not halves.
pub fn share_blocks(count: usize, f: impl Fn(usize) + Sync) {
    let Some(side) = ON_POOL.with(Cell::get) else {
        (0..count).for_each(f);
        return;
    };
    let f: &(dyn Fn(usize) + Sync) = &f;
    // SAFETY: the helper calls `f` only between entering (`active` + 1
    // while not `closed`) and leaving; this function closes the entry and
    // waits for `active` to reach 0 before `f` goes out of scope. SeqCst on
    // both sides: either the helper sees `closed`, or this thread sees it
    // inside.
    let f: *const (dyn Fn(usize) + Sync + 'static) = unsafe { std::mem::transmute(f) };
    let shared = Arc::new(Shared {
        f,
        count,
        next: AtomicUsize::new(0),
        active: AtomicUsize::new(0),
        closed: AtomicBool::new(false),
        panicked: AtomicBool::new(false),
    });
    // Two ways to reach the other thread: the slot, polled by a thread
    // that finished its half of a join, and a job on its pool, run when
    // it is idle in rayon (woken, or when its current job ends).
    let theirs = side.other() as usize;
    *OFFERED[theirs].lock().unwrap_or_else(|p| p.into_inner()) = Some(Arc::clone(&shared));
    HAS_OFFER[theirs].store(true, Ordering::Release);
    let helper = Arc::clone(&shared);
    side.other().pool().spawn(move || helper.help());
    // Closed and waited for even if a block panics here: the helper must
    // be out of `f` before `f` goes out of scope.
    let close = Close {
        shared: &shared,
        theirs,
    };
    shared.drain();
    drop(close);
    if shared.panicked.load(Ordering::SeqCst) {
        panic!("a block shared with the other pool panicked");
    }
}

/// Withdraws an offer: no new helper enters, and the ones inside finish.
struct Close<'a> {
    shared: &'a Shared,
    theirs: usize,
}

impl Drop for Close<'_> {
    fn drop(&mut self) {
        self.shared.closed.store(true, Ordering::SeqCst);
        HAS_OFFER[self.theirs].store(false, Ordering::Release);
        *OFFERED[self.theirs]
            .lock()
            .unwrap_or_else(|p| p.into_inner()) = None;
        let mut spins = 0u32;
        while self.shared.active.load(Ordering::SeqCst) != 0 {
            spins += 1;
            if spins < 1 << 12 {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::prelude::*;

    /// `f` with side by side on (a caller's pool of two threads).
    fn on_two_threads<R: Send>(f: impl FnOnce(Par) -> R + Send) -> R {
        let two = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        two.install(|| {
            let par = Par::for_weights(Tensor::<1>::zeros([2], &Device::flex()));
            assert!(par.side_by_side());
            f(par)
        })
    }

    /// Every block of a shared run, each exactly once: off the pools, on a
    /// pool with the other thread free, and with it busy.
    #[test]
    fn shared_blocks_run_each_block_once() {
        let count = 200;
        let check = |runs: &[AtomicUsize]| {
            assert!(
                runs.iter().all(|r| r.load(Ordering::SeqCst) == 1),
                "each block once"
            );
        };
        let fresh = || (0..count).map(|_| AtomicUsize::new(0)).collect::<Vec<_>>();
        let runs = fresh();
        share_blocks(count, |i| {
            runs[i].fetch_add(1, Ordering::SeqCst);
        });
        check(&runs);

        on_two_threads(|par| {
            let (free, busy) = (fresh(), fresh());
            let work = |runs: &[AtomicUsize]| {
                share_blocks(count, |i| {
                    std::thread::sleep(std::time::Duration::from_micros(20));
                    runs[i].fetch_add(1, Ordering::SeqCst);
                })
            };
            // Pool B idles (spins in `help_while`) while A shares.
            par.join(|| work(&free), || ());
            // B shares while A is busy, then A helps.
            par.join(
                || std::thread::sleep(std::time::Duration::from_millis(2)),
                || work(&busy),
            );
            check(&free);
            check(&busy);
        });
    }

    /// Several callers joining at once (parallel tests, two models in two
    /// threads) interleave their halves on the two pools; none may wait
    /// for a half queued behind its own thread's spinning.
    #[test]
    fn concurrent_callers_all_finish() {
        const ROUNDS: usize = 2000;
        let (tx, rx) = std::sync::mpsc::channel();
        for caller in 0..3 {
            let tx = tx.clone();
            std::thread::spawn(move || {
                let sum = on_two_threads(|par| {
                    let work = |n: usize| {
                        let total = AtomicUsize::new(0);
                        share_blocks(n, |i| {
                            total.fetch_add(i, Ordering::SeqCst);
                        });
                        total.into_inner()
                    };
                    (0..ROUNDS)
                        .map(|r| {
                            // A step joins from inside `serial` (on pool A),
                            // a text batch from the caller's thread.
                            let join = || par.join(|| work(10 + r % 7), || work(3 + caller));
                            let (a, b) = if (r + caller) % 2 == 0 {
                                par.serial(join)
                            } else {
                                join()
                            };
                            a + b
                        })
                        .sum::<usize>()
                });
                tx.send((caller, sum)).unwrap();
            });
        }
        let tri = |n: usize| n * (n - 1) / 2;
        for _ in 0..3 {
            let (caller, sum) = rx
                .recv_timeout(std::time::Duration::from_secs(60))
                .expect("every caller finishes (no deadlock)");
            let want: usize = (0..ROUNDS).map(|r| tri(10 + r % 7) + tri(3 + caller)).sum();
            assert_eq!(sum, want, "caller {caller}: each block ran once");
        }
    }

    /// A panic in a block reaches the caller (and nothing hangs), from
    /// whichever thread ran the block.
    #[test]
    fn a_panicking_block_panics_the_caller() {
        on_two_threads(|par| {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                par.join(
                    || {
                        share_blocks(64, |i| {
                            std::thread::sleep(std::time::Duration::from_micros(50));
                            assert!(i != 40, "block 40 fails");
                        })
                    },
                    || (),
                )
            }));
            assert!(r.is_err());
            // The pools still work afterwards.
            let (a, b) = par.join(|| 1, || 2);
            assert_eq!((a, b), (1, 2));
        });
    }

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
