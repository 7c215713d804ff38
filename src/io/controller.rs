//! Turning what `--controller` names into a controller (input, not
//! computation: `crate::evaluation` takes the laws): a trained policy from a
//! run, a checkpoint or an export; the greedy law of a run's value
//! (`greedy:RUN`, and every run trained with `policy.kind = "greedy"`); the
//! linearisation's game controller (`riccati`, computed by the evaluation);
//! a control law written as formulas (`formula:...`). Each becomes a
//! [`Controller`] around a [`Law`] of the closed loop.

use std::path::{Path, PathBuf};

use burn::module::Module;

use crate::evaluation::audit::controller::{self, Controller, compute_for};
use crate::evaluation::audit::{AuditSettings, Audits, Progress, audit_all};
use crate::evaluation::law::{greedy_law, run_law};
use crate::evaluation::tracking;
use crate::experiment::{Algorithm, Experiment};
use crate::foundation::compute::{BackendKind, Compute};
use crate::foundation::error::{Error, Result};
use crate::io::export::{read_experiment_name, read_policy};
use crate::iteration::closed_loop::Law;
use crate::problem::plant::{self, FormulaLaw};
use crate::trainer::checkpoint;
use crate::trainer::networks::{self, Weights};

/// What `--controller` names.
#[derive(Debug, Clone, PartialEq)]
pub enum ControllerSpec {
    /// A run folder, checkpoint folder or export file.
    Trained(PathBuf),
    /// The linearisation's game controller.
    Riccati,
    /// `formula:EXPR[;EXPR...]`, one formula per control.
    Formula(String),
    /// `greedy:RUN`: the greedy law of a run's (or checkpoint's) value.
    Greedy(PathBuf),
}

impl ControllerSpec {
    /// `riccati`, `formula:...` or a path.
    pub fn parse(text: &str) -> Result<Self> {
        if text == "riccati" {
            return Ok(ControllerSpec::Riccati);
        }
        if let Some(formula) = text.strip_prefix("formula:") {
            return Ok(ControllerSpec::Formula(formula.to_string()));
        }
        if let Some(run) = text.strip_prefix("greedy:") {
            let path = PathBuf::from(run);
            if path.is_dir() {
                return Ok(ControllerSpec::Greedy(path));
            }
            return Err(Error::input(format!(
                "--controller `{text}`: expected `greedy:RUN`, RUN a run or checkpoint folder (no such folder)"
            )));
        }
        let path = PathBuf::from(text);
        if path.exists() {
            Ok(ControllerSpec::Trained(path))
        } else {
            Err(Error::input(format!(
                "--controller `{text}`: expected `riccati`, `formula:EXPR` (one formula per control, separated by `;`) or a run folder, checkpoint or export file (no such path)"
            )))
        }
    }

    /// The experiment a trained controller carries (a checkpoint's), if any.
    pub fn experiment(&self) -> Result<Option<Experiment>> {
        match self {
            ControllerSpec::Trained(path) | ControllerSpec::Greedy(path) if !path.is_file() => {
                let folder = checkpoint::resolve(path)?;
                Ok(Some(checkpoint::read_state(&folder)?.experiment))
            }
            ControllerSpec::Trained(path) => {
                // An export names its experiment; a built-in one can be loaded.
                let name = read_experiment_name(path)?;
                Ok(Experiment::load(&name).ok())
            }
            _ => Ok(None),
        }
    }
}

/// Build the controller `spec` names for `experiment`'s plant, in `compute`.
pub fn load(
    spec: &ControllerSpec,
    experiment: &Experiment,
    compute: &Compute,
) -> Result<Controller> {
    let dims = experiment.plant.dims();
    match spec {
        ControllerSpec::Riccati => controller::riccati(experiment, compute),
        ControllerSpec::Formula(text) => {
            let labels = plant::build(&experiment.plant, &Compute::exact())
                .labels()
                .clone();
            let states: Vec<String> = labels.states.iter().map(|(n, _)| n.clone()).collect();
            let controls: Vec<String> = labels.controls.iter().map(|(n, _)| n.clone()).collect();
            let parameters = experiment.plant.parameters();
            let law = FormulaLaw::compile(text, &states, &parameters, &controls)
                .map_err(|e| Error::input(format!("--controller formula:{text}: {e}")))?;
            Ok(Controller {
                label: "formula".into(),
                law: Law::Formula(law),
                disturbance: None,
                value: None,
                trained_step: None,
            })
        }
        ControllerSpec::Trained(path) if path.is_file() => {
            let imported = read_policy(path, |_| compute.clone())?;
            if imported.inputs.len() != dims.n || imported.outputs.len() != dims.m {
                return Err(Error::input(format!(
                    "{}: the policy maps {} states to {} controls, `{}` has {} and {}",
                    path.display(),
                    imported.inputs.len(),
                    imported.outputs.len(),
                    experiment.name,
                    dims.n,
                    dims.m
                )));
            }
            Ok(Controller {
                label: file_label(path),
                law: imported.law.no_grad(),
                disturbance: None,
                value: None,
                trained_step: Some(experiment.state_set.dt),
            })
        }
        ControllerSpec::Trained(path) => {
            let loaded = networks::load_checkpoint_in(path, Weights::Last, Some(compute))?;
            let run = &loaded.state.experiment;
            same_plant(path, run, experiment)?;
            let networks = loaded.networks;
            let law = run_law(run, networks.policy, networks.value.clone(), compute)?;
            Ok(Controller {
                label: trained_label(run),
                law: law.no_grad(),
                disturbance: networks.disturbance.map(Module::no_grad),
                value: Some(networks.value.no_grad()),
                trained_step: Some(run.state_set.dt),
            })
        }
        ControllerSpec::Greedy(path) => {
            let loaded = networks::load_checkpoint_in(path, Weights::Last, Some(compute))?;
            let run = &loaded.state.experiment;
            same_plant(path, run, experiment)?;
            let networks = loaded.networks;
            Ok(Controller {
                label: format!("greedy {}", trained_label(run)),
                law: greedy_law(run, networks.value.clone(), compute).map_err(|e| {
                    e.from_source(&format!("--controller `greedy:{}`", path.display()))
                })?,
                disturbance: networks.disturbance.map(Module::no_grad),
                value: Some(networks.value.no_grad()),
                trained_step: Some(run.state_set.dt),
            })
        }
    }
}

/// Every controller `specs` names, in order, for `experiment`'s plant. Two
/// runs of one algorithm and seed would share a label (and a figure's
/// file), so a label that repeats takes its folder's name too.
pub fn load_all(
    specs: &[ControllerSpec],
    experiment: &Experiment,
    compute: &Compute,
) -> Result<Vec<Controller>> {
    let mut controllers = specs
        .iter()
        .map(|s| load(s, experiment, compute))
        .collect::<Result<Vec<_>>>()?;
    let labels: Vec<String> = controllers.iter().map(|c| c.label.clone()).collect();
    for (controller, spec) in controllers.iter_mut().zip(specs) {
        let repeated = labels.iter().filter(|l| **l == controller.label).count() > 1;
        if let (true, ControllerSpec::Trained(path) | ControllerSpec::Greedy(path)) =
            (repeated, spec)
        {
            controller.label = format!("{} ({})", controller.label, file_label(path));
        }
    }
    Ok(controllers)
}

/// Audit the controllers `specs` names on `experiment`'s plant, each in
/// the compute its plant asks for: `tpi audit`, a sweep's `[after] audit`
/// and `tpi reproduce` load and audit through this one door.
pub fn audit_specs(
    specs: &[ControllerSpec],
    experiment: Experiment,
    settings: &AuditSettings,
    progress: &mut Progress,
) -> Result<Audits> {
    let compute = compute_for(&experiment);
    let controllers = load_all(specs, &experiment, &compute)?;
    audit_all(experiment, controllers, compute, settings, progress)
}

/// The controller `spec` names for the tracking evaluation of the vehicle
/// `experiment`: an experiment that is not a vehicle is refused first.
pub fn load_for_tracking(spec: &ControllerSpec, experiment: &Experiment) -> Result<Controller> {
    tracking::full_model(experiment, &experiment.name)?;
    let compute = Compute::new(BackendKind::default(), experiment.precision);
    load(spec, experiment, &compute)
}

/// A vehicle checkpoint (or run folder, its newest checkpoint) for the
/// tracking evaluation: the run's experiment, its iteration and its
/// controller (its policy, or the greedy law of its value, which reads the
/// training's model). A run that is not a vehicle's is refused before its
/// networks are read.
pub fn vehicle_run(path: &Path) -> Result<(Experiment, usize, Law)> {
    let folder = checkpoint::resolve(path)?;
    let state = checkpoint::read_state(&folder)?;
    tracking::full_model(&state.experiment, &folder.display().to_string())?;
    let compute = Compute::new(BackendKind::default(), state.experiment.precision);
    let loaded = networks::load_checkpoint_in(&folder, Weights::Last, Some(&compute))?;
    let run = loaded.state.experiment;
    let law = run_law(
        &run,
        loaded.networks.policy,
        loaded.networks.value,
        &compute,
    )?;
    Ok((run, loaded.state.iteration, law))
}

/// A run's controller is audited with `experiment`'s: one plant for all.
fn same_plant(path: &Path, run: &Experiment, experiment: &Experiment) -> Result<()> {
    if run.plant == experiment.plant {
        return Ok(());
    }
    Err(Error::input(format!(
        "{}: trained on another plant than `{}` (audit controllers of one plant together)",
        path.display(),
        experiment.name
    )))
}

/// A trained controller's name: `TPI seed 0`, `DGPI seed 3`.
pub fn trained_label(run: &Experiment) -> String {
    let algorithm = match run.algorithm {
        Algorithm::Tpi => "TPI",
        Algorithm::Dgpi => "DGPI",
    };
    format!("{algorithm} seed {}", run.seed)
}

fn file_label(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |s| s.to_string_lossy().into_owned(),
    )
}
