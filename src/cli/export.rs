//! `tpi export`: the trained networks of a checkpoint as safetensors (and JSON).

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use crate::compute::Compute;
use crate::error::{Error, Result};
use crate::io::export::{
    self, ExportContext, NetworkExport, greedy_export, policy_export, value_export,
};
use crate::plant;
use crate::trainer::networks::{self, Loaded, Weights};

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
    /// Which weights: the last iterate, the iterate average of a run
    /// that keeps one (`[optimizer.average]`), or the best iterate by the
    /// value check (lowest mean cost from its starts, `w = 0`)
    #[arg(long, value_enum, default_value = "last")]
    weights: Weights,
}

/// Export and say what was written.
pub fn run(args: ExportArgs) -> Result<()> {
    let Loaded {
        folder,
        state,
        networks: loaded,
        weights,
    } = networks::load_checkpoint(&args.checkpoint, args.weights)?;
    let (value, policy, disturbance) = (&loaded.value, &loaded.policy, loaded.disturbance.as_ref());
    let plant = plant::build(&state.experiment.plant, &Compute::exact());
    let controls = plant.labels().controls.clone();
    let disturbances = plant.labels().disturbances(plant.dims().q);
    let mut networks: Vec<NetworkExport> = Vec::new();
    if matches!(args.what, What::Policy | What::All) {
        match policy {
            Some(policy) => networks.push(policy_export("policy", policy, &controls)),
            // The greedy law: its constants and plant, and the value it reads.
            None => networks.push(greedy_export(
                &state.experiment.greedy_config(),
                &state.experiment.plant,
                &plant.operating_point(),
                &controls,
            )),
        }
    }
    let greedy = policy.is_none() && args.what == What::Policy;
    if matches!(args.what, What::Value | What::All) || greedy {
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
