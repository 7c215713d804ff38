//! The `tpi` command line: argument parsing and one module per subcommand.

mod act;
mod audit;
mod bench;
mod eval;
mod export;
mod gare;
mod plot;
mod reproduce;
mod robustness;
mod simulate;
mod sweep;
mod train;

use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Parser, Subcommand};

use crate::foundation::error::Result;

/// Learn robust (H-infinity) controllers by Ternary Policy Iteration.
///
/// TPI trains a value, a control policy and a disturbance policy to the saddle
/// point of the HJI equation's Hamiltonian on a state set of parallel agents.
#[derive(Debug, Parser)]
#[command(name = "tpi", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Train on an experiment and write a run folder (metrics, weights, summary).
    Train(train::TrainArgs),
    /// Solve the game algebraic Riccati equation of a linear experiment (the exact answer).
    Gare(gare::GareArgs),
    /// Export trained networks as safetensors (or JSON) with their description, or as ONNX models (laws too).
    Export(export::ExportArgs),
    /// Print the control a trained policy gives for one state.
    Act(act::ActArgs),
    /// Time the training loop: iterations and phases, and the GFLOP/s achieved.
    Bench(bench::BenchArgs),
    /// Drive a trained vehicle policy along the double lane change on a sloped road.
    Eval(eval::EvalArgs),
    /// Compare a TPI and a DGPI policy over a range of road slopes (paper Fig. 5).
    Robustness(robustness::RobustnessArgs),
    /// Audit controllers against the worst disturbance: worst-case cost from starts, attained L2 gain.
    Audit(audit::AuditArgs),
    /// Simulate closed loops from given states, side by side: a CSV each, a figure, the cost paid.
    Simulate(simulate::SimulateArgs),
    /// Draw a run's learning curves (learning.png in the run folder).
    Plot(plot::PlotArgs),
    /// Reproduce the paper's comparison (`vehicle`: TPI vs DGPI over road slopes; `aircraft`).
    Reproduce(reproduce::ReproduceArgs),
    /// Many runs as one: a sweep file's points, here (`run`), on a cluster (`plan`), gathered (`collect`).
    Sweep(sweep::SweepArgs),
}

/// Set on Ctrl-C: a training finishes its iteration and saves a checkpoint,
/// a sweep starts no new point.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// The Ctrl-C flag, its handler installed (once per process; a second call
/// keeps the first).
fn stop_on_ctrl_c() -> &'static AtomicBool {
    let _ = ctrlc::set_handler(|| INTERRUPTED.store(true, Ordering::SeqCst));
    &INTERRUPTED
}

/// Parse the command line and run it.
pub fn run() -> Result<()> {
    dispatch(Cli::parse().command)
}

/// Run one parsed subcommand.
fn dispatch(command: Command) -> Result<()> {
    match command {
        Command::Train(args) => train::run(args),
        Command::Gare(args) => gare::run(args),
        Command::Export(args) => export::run(args),
        Command::Act(args) => act::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Robustness(args) => robustness::run(args),
        Command::Audit(args) => audit::run(args),
        Command::Simulate(args) => simulate::run(args),
        Command::Plot(args) => plot::run(args),
        Command::Reproduce(args) => reproduce::run(args),
        Command::Sweep(args) => sweep::run(args),
    }
}
