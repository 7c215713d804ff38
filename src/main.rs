//! The `tpi` binary: every failure becomes one line on stderr and an exit code.

use std::process::ExitCode;

/// The CPU backends allocate a fresh buffer for every tensor, megabytes per
/// layer at paper scale, and thousands of small ones per iteration: mimalloc
/// serves small blocks faster than glibc (measured: the aircraft run 0.79 ->
/// 0.64 s) and, told to, keeps freed memory (see [`tpi::allocator`]).
#[global_allocator]
static ALLOCATOR: tpi::allocator::MiMalloc = tpi::allocator::MiMalloc;

fn main() -> ExitCode {
    tpi::allocator::keep_freed_memory();
    match tpi::cli::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
