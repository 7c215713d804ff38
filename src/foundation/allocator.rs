//! The allocator of the `tpi` binary and the benchmark: mimalloc, told to
//! keep the memory it frees.
//!
//! A paper-scale iteration allocates and frees tens of megabytes of layer
//! buffers. By default mimalloc hands freed memory back to the system
//! (its `purge_delay` option, 1000 ms by default in this version), and
//! later iterations fault it in again, the kernel zeroing each
//! 2 MiB page, a large share of an iteration's time (docs/performance.md,
//! "Measurements behind the code's choices"). Kept, the memory is reused as
//! it is; a run's footprint stays at its peak.

use std::os::raw::c_int;

pub use mimalloc::MiMalloc;

/// mimalloc's `mi_option_purge_delay` (its position in `mi_option_t`; the
/// sys crate names only the stable options).
const PURGE_DELAY: c_int = 15;

/// Never hand freed memory back to the system. Call first thing in `main`,
/// before any thread starts (mimalloc's options are not thread safe).
pub fn keep_freed_memory() {
    // SAFETY: setting an option is a plain store, done before other threads exist.
    unsafe { libmimalloc_sys::mi_option_set(PURGE_DELAY, -1) }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The option index is the purge delay: its default in mimalloc 3's
    /// `options.c` is 1000 ms (no other option defaults to 1000).
    #[test]
    fn purge_delay_is_the_option_set() {
        // SAFETY: reads an option.
        assert_eq!(unsafe { libmimalloc_sys::mi_option_get(PURGE_DELAY) }, 1000);
    }
}
