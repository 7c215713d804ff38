//! `tpi act`: the control a trained policy gives for one state, from an export
//! file or a checkpoint (both evaluate the same burn network, bit for bit).

use std::path::PathBuf;

use clap::Args;
use serde_json::json;

use crate::evaluation::law::run_law;
use crate::foundation::compute::{BackendKind, Compute, to_vec};
use crate::foundation::error::{Error, Result};
use crate::io::export::read_policy;
use crate::io::significant;
use crate::problem::plant;
use crate::trainer::networks::{self, Weights};

/// Arguments of `tpi act`.
#[derive(Debug, Args)]
pub struct ActArgs {
    /// An export file (`tpi export`), a checkpoint folder or a run folder.
    #[arg(long)]
    policy: PathBuf,
    /// The state, comma-separated in the plant's order, e.g. "10,0,0,0.05,0.5".
    #[arg(long, allow_hyphen_values = true)]
    state: String,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Evaluate and print `u(x)`.
pub fn run(args: ActArgs) -> Result<()> {
    let (law, compute, inputs, outputs) = if args.policy.is_file() {
        let imported = read_policy(&args.policy, |p| Compute::new(BackendKind::default(), p))?;
        let compute = Compute::new(BackendKind::default(), imported.precision);
        let law = imported.law;
        (law, compute, imported.inputs, imported.outputs)
    } else {
        let loaded = networks::load_checkpoint(&args.policy, Weights::Last)?;
        let experiment = &loaded.state.experiment;
        let labels = plant::build(&experiment.plant, &Compute::exact())
            .labels()
            .clone();
        let (inputs, outputs) = (labels.states, labels.controls);
        let compute = Compute::new(BackendKind::default(), experiment.precision);
        let law = run_law(
            experiment,
            loaded.networks.policy,
            loaded.networks.value,
            &compute,
        )?;
        (law, compute, inputs, outputs)
    };
    let x = parse_state(&args.state, &inputs)?;
    let u = to_vec(law.valid().control(compute.tensor(x.clone(), 1, x.len())));
    if args.json {
        let names: Vec<&str> = outputs.iter().map(|(n, _)| n.as_str()).collect();
        let units: Vec<&str> = outputs.iter().map(|(_, u)| u.as_str()).collect();
        println!(
            "{}",
            json!({ "state": x, "control": u, "names": names, "units": units })
        );
    } else {
        for ((name, unit), value) in outputs.iter().zip(&u) {
            println!("{name} = {} {unit}", significant(*value, 7));
        }
    }
    Ok(())
}

/// Parse `--state` against the policy's inputs.
pub(super) fn parse_state(text: &str, inputs: &[(String, String)]) -> Result<Vec<f64>> {
    let values = text
        .split(',')
        .map(|v| {
            let v = v.trim();
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| Error::input(format!("--state: `{v}` is not a finite number")))
        })
        .collect::<Result<Vec<f64>>>()?;
    if values.len() != inputs.len() {
        let names: Vec<&str> = inputs.iter().map(|(n, _)| n.as_str()).collect();
        return Err(Error::input(format!(
            "--state: got {} values, the plant has {} states ({})",
            values.len(),
            inputs.len(),
            names.join(", ")
        )));
    }
    Ok(values)
}
