//! `cargo bench`: the training loop's speed, for regressions (the same
//! measurement as `tpi bench`, shorter).

use tpi::app::bench;
use tpi::experiment::Experiment;
use tpi::foundation::compute::Compute;

/// The allocator of the `tpi` binary, so both measure the same thing.
#[global_allocator]
static ALLOCATOR: tpi::foundation::allocator::MiMalloc = tpi::foundation::allocator::MiMalloc;

fn main() {
    tpi::foundation::allocator::keep_freed_memory();
    let vehicle = Experiment::load("vehicle").expect("built-in experiment");
    let compute = Compute::new(vehicle.backend, vehicle.precision);
    let r = bench::iterations(&vehicle, &compute, 3, 15).expect("the vehicle trains");
    println!(
        "vehicle iteration: median {:.2} ms (min {:.2}, max {:.2}); {:.1} GFLOP/s = {:.0}% of a {:?} product",
        r.median_ms,
        r.min_ms,
        r.max_ms,
        r.achieved_gflops,
        100.0 * r.fraction_of_gemm,
        r.gemm_shape
    );
    let aircraft = Experiment::load("aircraft").expect("built-in experiment");
    let r = bench::run(&aircraft).expect("the aircraft trains");
    println!(
        "aircraft: {} iterations in {:.3} s",
        r.iterations, r.run_seconds
    );
}
