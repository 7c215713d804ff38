//! The controllers an audit (and the tracking evaluation) can drive, from
//! what `--controller` names: a trained policy from a run, a checkpoint or
//! an export; the greedy law of a run's value (`greedy:RUN`, and every run
//! trained with `policy.kind = "greedy"`); the linearisation's game
//! controller `u = u_e + K (x - x_e)` (`riccati`), saturated as the
//! experiment's policy would be; a control law written as formulas
//! (`formula:...`). Each becomes a [`Law`] of the closed loop.

use std::path::{Path, PathBuf};

use std::sync::Arc;

use burn::module::Module;
use nalgebra::DMatrix;

use crate::approximator::{Approximator, Policy, Value};
use crate::closed_loop::{GreedyLaw, Law, LinearFeedback};
use crate::compute::{BackendKind, Compute, to_vec};
use crate::error::{Error, Result};
use crate::experiment::{Algorithm, Experiment};
use crate::io::export::read_policy;
use crate::plant::{self, FormulaLaw, PlantConfig, linearise};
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
                let name = crate::io::export::read_experiment_name(path)?;
                Ok(Experiment::load(&name).ok())
            }
            _ => Ok(None),
        }
    }
}

/// A controller to audit, with what its training left beside it.
#[derive(Debug, Clone)]
pub struct Controller {
    /// Its name in tables and figures (`TPI seed0`, `riccati`, ...).
    pub label: String,
    /// `u(x)`.
    pub law: Law,
    /// TPI's trained disturbance `w(x)`, a checkpoint's.
    pub disturbance: Option<Policy>,
    /// The trained value `V(x)`, a checkpoint's.
    pub value: Option<Value>,
    /// The state set's step of the run it came from: a faithful audit
    /// steps no coarser.
    pub trained_step: Option<f64>,
}

/// The linearisation's game controller `K = -R^-1 B'P` at `(x_e, u_e)`.
pub fn riccati_gain(experiment: &Experiment) -> Result<LinearFeedbackParts> {
    let exact = Compute::exact();
    let plant = plant::build(&experiment.plant, &exact);
    let linearisation = linearise(plant.as_ref(), &exact);
    let solution = linearisation.riccati(true).map_err(|e| {
        Error::input(format!(
            "`{}`: the linearisation has no game Riccati controller: {e}",
            experiment.name
        ))
    })?;
    Ok(LinearFeedbackParts {
        gain: solution.theta_star,
        disturbance_gain: solution.eta_star,
        state: linearisation.point.state,
        control: linearisation.point.control,
    })
}

/// `K`, `L`, `x_e`, `u_e` of the linearisation's saddle point.
pub struct LinearFeedbackParts {
    /// `K`, m x n: `u* = u_e + K (x - x_e)`.
    pub gain: DMatrix<f64>,
    /// `L`, q x n: `w* = L (x - x_e)`.
    pub disturbance_gain: DMatrix<f64>,
    /// `x_e`.
    pub state: Vec<f64>,
    /// `u_e`.
    pub control: Vec<f64>,
}

/// Build the controller `spec` names for `experiment`'s plant, in `compute`.
pub fn load(
    spec: &ControllerSpec,
    experiment: &Experiment,
    compute: &Compute,
) -> Result<Controller> {
    let dims = experiment.plant.dims();
    match spec {
        ControllerSpec::Riccati => {
            let parts = riccati_gain(experiment)?;
            Ok(Controller {
                label: "riccati".into(),
                law: Law::Riccati(LinearFeedback::new(
                    parts.gain,
                    &parts.state,
                    parts.control,
                    experiment.policy_bound(),
                    compute,
                )),
                disturbance: None,
                value: None,
                trained_step: None,
            })
        }
        ControllerSpec::Formula(text) => {
            let labels = plant::build(&experiment.plant, &Compute::exact())
                .labels()
                .clone();
            let states: Vec<String> = labels.states.iter().map(|(n, _)| n.clone()).collect();
            let controls: Vec<String> = labels.controls.iter().map(|(n, _)| n.clone()).collect();
            let parameters = match &experiment.plant {
                PlantConfig::Expression(p) => p.parameters.clone(),
                _ => Default::default(),
            };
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
            let loaded = networks::load_checkpoint(path, Weights::Last)?;
            let run = &loaded.state.experiment;
            if run.plant != experiment.plant {
                return Err(Error::input(format!(
                    "{}: trained on another plant than `{}` (audit controllers of one plant together)",
                    path.display(),
                    experiment.name
                )));
            }
            let networks = loaded.networks;
            let law = match networks.policy {
                Some(policy) => Law::Policy(policy.no_grad()),
                None => greedy_law(run, networks.value.clone(), compute)?,
            };
            Ok(Controller {
                label: trained_label(run),
                law,
                disturbance: networks.disturbance.map(Module::no_grad),
                value: Some(networks.value.no_grad()),
                trained_step: Some(run.state_set.dt),
            })
        }
        ControllerSpec::Greedy(path) => {
            let loaded = networks::load_checkpoint(path, Weights::Last)?;
            let run = &loaded.state.experiment;
            if run.plant != experiment.plant {
                return Err(Error::input(format!(
                    "{}: trained on another plant than `{}` (audit controllers of one plant together)",
                    path.display(),
                    experiment.name
                )));
            }
            let networks = loaded.networks;
            Ok(Controller {
                label: format!("greedy {}", trained_label(run)),
                law: greedy_law(run, networks.value.clone(), compute)?,
                disturbance: networks.disturbance.map(Module::no_grad),
                value: Some(networks.value.no_grad()),
                trained_step: Some(run.state_set.dt),
            })
        }
    }
}

/// The greedy law of `value` for `run`'s plant (built in `compute`), with
/// [`Experiment::greedy_config`]; an error for a plant that is not affine
/// in its inputs.
pub fn greedy_law(run: &Experiment, value: Value, compute: &Compute) -> Result<Law> {
    let model: Arc<dyn plant::Plant> = Arc::from(plant::build(&run.plant, compute));
    GreedyLaw::new(model, &run.greedy_config(), value, compute)
        .map(Law::Greedy)
        .ok_or_else(|| {
            Error::input(format!(
                "`{}`: the greedy law needs a plant affine in u and w with a quadratic control cost (F = f(x) + B(x) u + D(x) w); this one is not",
                run.name
            ))
        })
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
    path.file_stem().map_or_else(
        || path.display().to_string(),
        |s| s.to_string_lossy().into_owned(),
    )
}

/// The controller's Jacobian `du/dx` at `x_e`: exact for a linear policy and
/// the Riccati controller, central differences otherwise; `None` where it is
/// not finite.
pub fn jacobian(law: &Law, x_e: &[f64], m: usize, compute: &Compute) -> Option<DMatrix<f64>> {
    let n = x_e.len();
    let k = match law {
        Law::Policy(Policy::Linear(map)) => {
            DMatrix::from_row_slice(m, n, &map.linear_weights().expect("a linear map's gains"))
        }
        Law::Riccati(f) => {
            let mut k = f.gain.clone();
            if let Some(s) = &f.saturation {
                for (i, (s, u)) in s.iter().zip(&f.control).enumerate() {
                    let slope = 1.0 - (u / s).tanh().powi(2);
                    k.row_mut(i).scale_mut(slope);
                }
            }
            k
        }
        _ => {
            let h = 1e-3;
            let rows: Vec<f64> = (0..2 * n)
                .flat_map(|r| {
                    let mut x = x_e.to_vec();
                    x[r / 2] += if r % 2 == 0 { h } else { -h };
                    x
                })
                .collect();
            let u = to_vec(law.control(compute.tensor(rows, 2 * n, n)));
            DMatrix::from_fn(m, n, |i, j| {
                (u[2 * j * m + i] - u[(2 * j + 1) * m + i]) / (2.0 * h)
            })
        }
    };
    k.iter().all(|v| v.is_finite()).then_some(k)
}

/// A compute for audits on the default backend in `experiment`'s precision.
pub fn compute_for(experiment: &Experiment) -> Compute {
    Compute::new(BackendKind::default(), experiment.precision)
}
