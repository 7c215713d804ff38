//! `tpi export`: the trained networks of a checkpoint as safetensors (and
//! JSON) or ONNX models, and the laws that are not networks (`riccati`,
//! `formula:`) as ONNX models.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use crate::experiment::Experiment;
use crate::foundation::compute::Compute;
use crate::foundation::error::{Error, Result};
use crate::io::controller::{self, ControllerSpec};
use crate::io::export::{
    self, ExportContext, NetworkExport, greedy_export, policy_export, value_export,
};
use crate::io::onnx::{self, Source};
use crate::iteration::closed_loop::Law;
use crate::iteration::optimizer::Network as Role;
use crate::problem::plant;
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
    /// All of them (in one file; as ONNX one model each).
    All,
}

/// File formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// safetensors with the description in its header.
    Safetensors,
    /// safetensors, and the same as plain JSON beside it (`<stem>.json`).
    Json,
    /// ONNX models (opset 13, float32), one per network, each a complete function of
    /// the state (`x` [batch, n] -> `u`, `V` or `w`): `--out` for one, `<stem>.<role>.onnx`
    /// beside it for several.
    Onnx,
}

/// Arguments of `tpi export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// A checkpoint folder, or a run folder (its newest checkpoint).
    #[arg(
        long,
        required_unless_present = "controller",
        conflicts_with = "controller"
    )]
    checkpoint: Option<PathBuf>,
    /// A law that is not a network, exported as ONNX (with --experiment): `riccati`
    /// (the linearisation's game controller, saturated as the experiment's policy) or
    /// `formula:EXPR` (one formula per control in the state names, separated by `;`).
    #[arg(long, allow_hyphen_values = true, requires = "experiment")]
    controller: Option<String>,
    /// The experiment of --controller (built-in name or TOML file).
    #[arg(long, short)]
    experiment: Option<String>,
    /// Output file, e.g. `policy.safetensors` or `policy.onnx`. As ONNX, several
    /// networks (`--what all`) go to `<stem>.<role>.onnx` beside it (`run.onnx`:
    /// `run.policy.onnx`, `run.value.onnx`, `run.disturbance.onnx`).
    #[arg(long)]
    out: PathBuf,
    /// Which networks.
    #[arg(long, value_enum, default_value = "policy")]
    what: What,
    /// File format (default: by the extension of --out: `.safetensors`, `.onnx`, `.json`
    /// (the safetensors file and its JSON); refused where the two disagree).
    #[arg(long, value_enum)]
    format: Option<Format>,
    /// Which weights: the last iterate, the iterate average of a run
    /// that keeps one (`[optimizer.average]`), or the best iterate by the
    /// value check (lowest mean cost from its starts, `w = 0`)
    #[arg(long, value_enum, default_value = "last")]
    weights: Weights,
}

impl Format {
    /// The format an extension names.
    fn of_extension(path: &std::path::Path) -> Option<Format> {
        match path.extension()?.to_str()? {
            "safetensors" => Some(Format::Safetensors),
            "onnx" => Some(Format::Onnx),
            "json" => Some(Format::Json),
            _ => None,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Format::Safetensors => "safetensors",
            Format::Json => "json",
            Format::Onnx => "onnx",
        }
    }
}

impl ExportArgs {
    /// The format `--format` gives, or the extension of `--out`; refused
    /// where both are given and disagree, or neither is.
    fn format(&self) -> Result<Format> {
        let by_name = Format::of_extension(&self.out);
        match (self.format, by_name) {
            // `json` writes the safetensors file too: either may be named.
            (Some(Format::Json), Some(Format::Safetensors)) => Ok(Format::Json),
            (Some(given), Some(named)) if given != named => Err(Error::input(format!(
                "--out {}: the extension says {}, --format says {}; make them agree",
                self.out.display(),
                named.name(),
                given.name()
            ))),
            (Some(format), _) | (None, Some(format)) => Ok(format),
            (None, None) => Err(Error::input(format!(
                "--out {}: name the format by the extension (.safetensors, .onnx or .json) or by --format",
                self.out.display()
            ))),
        }
    }
}

/// Export and say what was written.
pub fn run(args: ExportArgs) -> Result<()> {
    let format = args.format()?;
    if let Some(text) = &args.controller {
        return export_controller(&args, format, text);
    }
    let checkpoint = args
        .checkpoint
        .as_ref()
        .expect("clap asks for --checkpoint without --controller");
    let loaded = networks::load_checkpoint(checkpoint, args.weights)?;
    if format == Format::Onnx {
        return export_onnx(&args, loaded);
    }
    let Loaded {
        folder,
        state,
        networks: loaded,
        weights,
    } = loaded;
    let (value, policy, disturbance) = (&loaded.value, &loaded.policy, loaded.disturbance.as_ref());
    let plant = plant::build(&state.experiment.plant, &Compute::exact());
    let controls = plant.labels().controls.clone();
    let disturbances = plant.labels().disturbances(plant.dims().q);
    let mut networks: Vec<NetworkExport> = Vec::new();
    if matches!(args.what, What::Policy | What::All) {
        match policy {
            Some(policy) => networks.push(policy_export(Role::Policy, policy, &controls)),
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
            Some(d) => networks.push(policy_export(Role::Disturbance, d, &disturbances)),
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
    // JSON goes beside the safetensors file: `--out x.json` names the JSON.
    let tensors = match format {
        Format::Json if Format::of_extension(&args.out) == Some(Format::Json) => {
            args.out.with_extension("safetensors")
        }
        _ => args.out.clone(),
    };
    export::write(&tensors, &context, &networks, format == Format::Json)?;
    let roles: Vec<&str> = networks.iter().map(|n| n.role.name()).collect();
    println!(
        "exported {} of `{}` at iteration {} (weights: {}) to {}",
        roles.join(", "),
        context.experiment,
        context.iteration,
        context.weights,
        tensors.display()
    );
    if format == Format::Json {
        println!(
            "and as JSON to {}",
            tensors.with_extension("json").display()
        );
    }
    Ok(())
}

/// The networks of a checkpoint as ONNX models, one file each; a greedy
/// run's policy is its law, the value folded in.
fn export_onnx(args: &ExportArgs, loaded: Loaded) -> Result<()> {
    let Loaded {
        folder,
        state,
        networks: loaded,
        weights,
    } = loaded;
    let experiment = &state.experiment;
    let plant = plant::build(&experiment.plant, &Compute::exact());
    let controls = plant.labels().controls.clone();
    let source = Source {
        experiment: experiment.name.clone(),
        trained: Some((state.iteration, weights.clone())),
        precision: experiment.precision,
        states: plant.labels().states.clone(),
        point: plant.operating_point(),
    };
    let mut models = Vec::new();
    if matches!(args.what, What::Policy | What::All) {
        models.push(match &loaded.policy {
            Some(policy) => onnx::policy(&source, Role::Policy, policy, &controls),
            None => onnx::greedy(
                &source,
                &experiment.greedy_config(),
                &experiment.plant,
                &loaded.value,
                &controls,
            )
            .map_err(|e| {
                e.from_source(&format!(
                    "`{}`: --format onnx of the greedy law",
                    experiment.name
                ))
            })?,
        });
    }
    if matches!(args.what, What::Value | What::All) {
        models.push(onnx::value(&source, &loaded.value));
    }
    if matches!(args.what, What::Disturbance | What::All) {
        match &loaded.disturbance {
            Some(d) => {
                let disturbances = plant.labels().disturbances(plant.dims().q);
                models.push(onnx::policy(&source, Role::Disturbance, d, &disturbances));
            }
            None if args.what == What::Disturbance => {
                return Err(Error::input(format!(
                    "{}: a DGPI run has no disturbance network",
                    folder.display()
                )));
            }
            None => {}
        }
    }
    let roles: Vec<&str> = models.iter().map(|m| m.role.name()).collect();
    let paths = onnx::paths(&args.out, &roles);
    for (model, path) in models.iter().zip(&paths) {
        model.write(path)?;
    }
    println!(
        "exported {} of `{}` at iteration {} (weights: {}) as ONNX to {}",
        roles.join(", "),
        experiment.name,
        state.iteration,
        weights,
        paths
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

/// `--controller riccati` or `formula:...` of `--experiment` as one ONNX model.
fn export_controller(args: &ExportArgs, format: Format, text: &str) -> Result<()> {
    if format != Format::Onnx {
        return Err(Error::input(format!(
            "--controller `{text}`: a law that is not a network exports as ONNX only (`--out FILE.onnx`)"
        )));
    }
    if args.what != What::Policy {
        return Err(Error::input(format!(
            "--controller `{text}`: the law is a control policy (`--what policy`, the default)"
        )));
    }
    let spec = match ControllerSpec::parse(text) {
        Ok(spec @ (ControllerSpec::Riccati | ControllerSpec::Formula(_))) => spec,
        _ => {
            return Err(Error::input(format!(
                "--controller `{text}`: expected `riccati` or `formula:EXPR` (a trained controller exports with --checkpoint)"
            )));
        }
    };
    let name = args
        .experiment
        .as_ref()
        .expect("clap asks for --experiment with --controller");
    let experiment = Experiment::load(name)?;
    let compute = Compute::exact();
    let built = controller::load(&spec, &experiment, &compute)?;
    let plant = plant::build(&experiment.plant, &compute);
    let controls = plant.labels().controls.clone();
    let source = Source {
        experiment: experiment.name.clone(),
        trained: None,
        precision: experiment.precision,
        states: plant.labels().states.clone(),
        point: plant.operating_point(),
    };
    let model = match (&built.law, &spec) {
        (Law::Riccati(feedback), _) => onnx::riccati(&source, feedback, &controls),
        (Law::Formula(law), ControllerSpec::Formula(formulas)) => {
            let parameters = experiment.plant.parameters();
            onnx::formula(&source, law, (formulas, &parameters), &controls)
        }
        _ => unreachable!("only `riccati` and `formula:` pass the check above"),
    };
    model.write(&args.out)?;
    println!(
        "exported the {} controller of `{}` as ONNX to {}",
        built.label,
        experiment.name,
        args.out.display()
    );
    Ok(())
}
