//! The `tpi` binary: every failure becomes one line on stderr and an exit code.

use std::process::ExitCode;

/// The CPU backends allocate a fresh buffer for every tensor, megabytes per
/// layer at paper scale, and thousands of small ones per iteration: mimalloc
/// serves small blocks faster than glibc and, told to, keeps freed memory
/// (see [`tpi::foundation::allocator`]; docs/performance.md, "Measurements
/// behind the code's choices").
#[global_allocator]
static ALLOCATOR: tpi::foundation::allocator::MiMalloc = tpi::foundation::allocator::MiMalloc;

fn main() -> ExitCode {
    // Output piped into `head` ends quietly, as other command-line tools do,
    // instead of a panic on the closed pipe.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of one signal, before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    tpi::foundation::allocator::keep_freed_memory();
    match tpi::cli::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
