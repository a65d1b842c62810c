//! The global allocator: mimalloc, tuned for tensor work.
//!
//! burn allocates and frees buffers of hundreds of kilobytes to megabytes in
//! every op. By default mimalloc 3 hands freed memory back to the OS after
//! a second, so the next step faults fresh pages in and the kernel zeroes them:
//! `perf record` on a fine-tuning run showed 14.5% of all samples in
//! `clear_page_erms`. Keeping freed memory (purge delay -1) and committing
//! arenas eagerly (measured through the environment variables) cut a
//! 32-episode-batch training run from 44 s to 35 s (system time 11 s to 4 s)
//! on the 2-core machine; set from here (see [`tune`]), they took a
//! batch-1 navigation step from 8.8 to 7.2 ms.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

// Indices into mimalloc 3's `mi_option_e` (libmimalloc-sys 0.1.49 builds
// v3 by default); the crate exports no constants for these two.
const ARENA_EAGER_COMMIT: libmimalloc_sys::mi_option_t = 4;
const PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Call first thing in `main`. An option the environment sets
/// (`MIMALLOC_PURGE_DELAY`, `MIMALLOC_ARENA_EAGER_COMMIT`) is left alone.
///
/// `mi_option_set`, not `mi_option_set_default`: mimalloc has read its
/// options by the time `main` runs, and a default set after that is ignored
/// (`cosmo bench --only nav1`: 8.8 ms with set_default, 7.2 ms with set or
/// with the environment variable).
pub fn tune() {
    for (option, value, var) in [
        (PURGE_DELAY, -1, "MIMALLOC_PURGE_DELAY"),
        (ARENA_EAGER_COMMIT, 1, "MIMALLOC_ARENA_EAGER_COMMIT"),
    ] {
        if std::env::var_os(var).is_none() {
            // SAFETY: a plain option setter, called before any other thread exists.
            unsafe { libmimalloc_sys::mi_option_set(option, value) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn option_indices_name_the_options_we_mean() {
        // mimalloc 3's defaults (src/options.c) identify the indices:
        // purge_delay is 1000 (ms) and arena_eager_commit is 2 unless the
        // environment says otherwise.
        if std::env::var_os("MIMALLOC_PURGE_DELAY").is_none()
            && std::env::var_os("MIMALLOC_ARENA_EAGER_COMMIT").is_none()
        {
            let (d, c) = unsafe {
                (
                    libmimalloc_sys::mi_option_get(PURGE_DELAY),
                    libmimalloc_sys::mi_option_get(ARENA_EAGER_COMMIT),
                )
            };
            assert_eq!((d, c), (1000, 2));
        }
        tune();
        let d = unsafe { libmimalloc_sys::mi_option_get(PURGE_DELAY) };
        if std::env::var_os("MIMALLOC_PURGE_DELAY").is_none() {
            assert_eq!(d, -1);
        }
    }
}
