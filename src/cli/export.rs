//! `tpi export`: the trained networks of a checkpoint as safetensors (and JSON).

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use crate::error::{Error, Result};
use crate::io::checkpoint;
use crate::io::export::{self, ExportContext, NetworkExport, policy_export, value_export};
use crate::trainer::Trainer;

/// Which networks to export.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum What {
    /// The control policy `u(x)`.
    Policy,
    /// The value `V(x)`.
    Value,
    /// The disturbance policy `w(x)` (TPI runs only).
    Disturbance,
    /// All of them in one file.
    All,
}

/// File formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// safetensors with the description in its header.
    Safetensors,
    /// safetensors, and the same as plain JSON beside it (`<stem>.json`).
    Json,
}

/// Which weights of the networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Weights {
    /// The trained iterate, as the run ended.
    Last,
    /// The iterate average (`[optimizer.average]`; runs that keep one).
    Average,
}

/// Arguments of `tpi export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// A checkpoint folder, or a run folder (its newest checkpoint).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Output file, e.g. `policy.safetensors`.
    #[arg(long)]
    out: PathBuf,
    /// Which networks.
    #[arg(long, value_enum, default_value = "policy")]
    what: What,
    /// File format.
    #[arg(long, value_enum, default_value = "safetensors")]
    format: Format,
    /// Which weights: the last iterate, or the iterate average of a run
    /// with `[optimizer.average]`.
    #[arg(long, value_enum, default_value = "last")]
    weights: Weights,
}

/// Export and say what was written.
pub fn run(args: ExportArgs) -> Result<()> {
    let folder = checkpoint::resolve(&args.checkpoint)?;
    let state = checkpoint::read_state(&folder)?;
    let trainer = Trainer::resume(&folder, state.clone(), &state.experiment)?;
    let (value, policy, disturbance, weights) = match (args.weights, trainer.averages()) {
        (Weights::Last, _) => (
            trainer.value(),
            trainer.policy(),
            trainer.disturbance(),
            "last".to_string(),
        ),
        (Weights::Average, Some(a)) if a.first.is_some() => (
            &a.value,
            &a.policy,
            a.disturbance.as_ref(),
            format!(
                "average of iterations {}..{} ({})",
                a.first.unwrap_or_default(),
                state.iteration,
                a.kind.name()
            ),
        ),
        (Weights::Average, average) => {
            return Err(Error::input(format!(
                "{}: {}; export --weights last",
                folder.display(),
                match average {
                    None =>
                        "this run keeps no iterate average (set [optimizer.average] to keep one)",
                    Some(_) => "the iterate average's window has not begun at this checkpoint",
                }
            )));
        }
    };
    let plant = trainer.plant();
    let controls = plant.labels().controls.clone();
    let disturbances: Vec<(String, String)> = (1..=plant.dims().q)
        .map(|i| (format!("w{i}"), String::new()))
        .collect();
    let mut networks: Vec<NetworkExport> = Vec::new();
    if matches!(args.what, What::Policy | What::All) {
        networks.push(policy_export("policy", policy, &controls));
    }
    if matches!(args.what, What::Value | What::All) {
        networks.push(value_export(value));
    }
    if matches!(args.what, What::Disturbance | What::All) {
        match disturbance {
            Some(d) => networks.push(policy_export("disturbance", d, &disturbances)),
            None if args.what == What::Disturbance => {
                return Err(Error::input(format!(
                    "{}: a DGPI run has no disturbance network",
                    folder.display()
                )));
            }
            None => {}
        }
    }
    let context = ExportContext {
        experiment: state.experiment.name.clone(),
        iteration: state.iteration,
        tpi_version: env!("CARGO_PKG_VERSION").to_string(),
        precision: state.experiment.precision,
        inputs: plant.labels().states.clone(),
        weights,
    };
    export::write(&args.out, &context, &networks, args.format == Format::Json)?;
    let roles: Vec<&str> = networks.iter().map(|n| n.role.as_str()).collect();
    println!(
        "exported {} of `{}` at iteration {} (weights: {}) to {}",
        roles.join(", "),
        context.experiment,
        context.iteration,
        context.weights,
        args.out.display()
    );
    if args.format == Format::Json {
        println!(
            "and as JSON to {}",
            args.out.with_extension("json").display()
        );
    }
    Ok(())
}
