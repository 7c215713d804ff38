//! `tpi bench`: how fast the training loop runs on this machine.

use clap::Args;

use crate::app::bench;
use crate::experiment::Experiment;
use crate::foundation::compute::{BackendKind, Compute, Precision};
use crate::foundation::error::Result;

/// Arguments of `tpi bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Experiment: with networks (e.g. `vehicle`) iterations are timed; otherwise (e.g. `aircraft`) the whole run.
    #[arg(long, short)]
    experiment: String,
    /// Timed iterations (networks).
    #[arg(long, default_value_t = 50)]
    iterations: usize,
    /// Untimed iterations first (networks).
    #[arg(long, default_value_t = 10)]
    warmup: usize,
    /// Tensor backend.
    #[arg(long, value_enum)]
    backend: Option<BackendKind>,
    /// Float precision.
    #[arg(long, value_enum)]
    precision: Option<Precision>,
    /// Time the plain tensor-op path on burn-flex instead of tpi's fused
    /// operations (the same numbers to rounding), to see what the fusion buys.
    #[arg(long)]
    plain: bool,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Run the benchmark and print it.
pub fn run(args: BenchArgs) -> Result<()> {
    let mut experiment = Experiment::load(&args.experiment)?;
    if let Some(b) = args.backend {
        experiment.backend = b;
    }
    if let Some(p) = args.precision {
        experiment.precision = p;
    }
    if !bench::has_networks(&experiment) {
        let r = bench::run(&experiment).map_err(|e| e.from_source(&args.experiment))?;
        if args.json {
            println!("{}", serde_json::to_string(&r).expect("serialises"));
        } else {
            println!(
                "{}: {} iterations in {:.3} s (median {:.4} ms/iteration), {:?}/{:?}",
                r.experiment,
                r.iterations,
                r.run_seconds,
                r.median_ms,
                experiment.backend,
                experiment.precision
            );
        }
        return Ok(());
    }
    if !args.json {
        eprintln!(
            "{} warm-up and {} timed iterations of `{}` ...",
            args.warmup, args.iterations, experiment.name
        );
    }
    let compute = Compute::new(experiment.backend, experiment.precision);
    let compute = if args.plain {
        compute.plain_ops()
    } else {
        compute
    };
    let r = bench::iterations(&experiment, &compute, args.warmup, args.iterations.max(1))
        .map_err(|e| e.from_source(&args.experiment))?;
    if args.json {
        println!("{}", serde_json::to_string(&r).expect("serialises"));
        return Ok(());
    }
    println!(
        "{} ({} agents, {}/{}), {} timed iterations after {} warm-up:",
        r.experiment, experiment.state_set.agents, r.backend, r.precision, r.iterations, r.warmup
    );
    println!(
        "  median {:.2} ms per iteration (min {:.2}, max {:.2})",
        r.median_ms, r.min_ms, r.max_ms
    );
    let [step, value, policy] = r.phase_median_ms;
    println!(
        "  phases (medians): agents' step {step:.2} ms, value phase {value:.2} ms, policy phase {policy:.2} ms"
    );
    println!(
        "  matrix products {:.2} GFLOP per iteration -> {:.1} GFLOP/s; a {}x{}x{} product alone runs at up to {:.1} GFLOP/s: {:.0}%",
        r.model_gflop,
        r.achieved_gflops,
        r.gemm_shape[0],
        r.gemm_shape[1],
        r.gemm_shape[2],
        r.gemm_gflops,
        100.0 * r.fraction_of_gemm
    );
    println!(
        "  the plant's F and l: {:.2} ms per forward and backward on the {} rows ({:.0}% of an iteration; the agents' step and the value phase run one more forward each)",
        r.plant_ms,
        experiment.rows(),
        100.0 * r.plant_ms / r.median_ms
    );
    Ok(())
}
