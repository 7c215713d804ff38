//! The `tpi` binary: every failure becomes one line on stderr and an exit code.

use std::process::ExitCode;

/// The CPU backends allocate a fresh buffer for every tensor, megabytes per
/// layer at paper scale, and thousands of small ones per iteration: mimalloc
/// reuses freed memory without page faults and serves small blocks faster
/// than glibc (measured: the aircraft run 0.79 -> 0.64 s).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    match tpi::cli::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
