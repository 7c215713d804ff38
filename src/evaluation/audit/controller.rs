//! The controllers an audit (and the tracking evaluation) can drive: a
//! trained policy from a run, a checkpoint or an export; the linearisation's
//! game controller `u = u_e + K (x - x_e)` (`riccati`), saturated as the
//! experiment's policy head would be; a control law written as formulas
//! (`formula:...`). Each is a batch function `x -> u` that autodiff passes
//! through to the disturbance, its own weights fixed.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::tensor::Tensor;
use nalgebra::DMatrix;

use crate::approximator::{Approximator, Head, Policy, PolicyConfig, Value};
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
            ControllerSpec::Trained(path) if !path.is_file() => {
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

/// `u = sat(u_e + K (x - x_e))`, `sat(v) = s tanh(v / s)` per control where
/// the policy's head is a scaled `tanh`.
#[derive(Debug, Clone)]
pub struct LinearFeedback {
    /// `K`, m x n.
    pub gain: DMatrix<f64>,
    /// `u_e`.
    pub control: Vec<f64>,
    /// The saturation levels `s`, where the policy saturates.
    pub saturation: Option<Vec<f64>>,
    k_t: Tensor<2>,
    x_e: Tensor<2>,
    u_e: Tensor<2>,
    scale: Option<Tensor<2>>,
}

impl LinearFeedback {
    /// `u = sat(u_e + K (x - x_e))` on `compute`.
    pub fn new(
        gain: DMatrix<f64>,
        state: &[f64],
        control: Vec<f64>,
        saturation: Option<Vec<f64>>,
        compute: &Compute,
    ) -> Self {
        let (m, n) = gain.shape();
        // nalgebra stores K column by column: that is K' [n, m] row by row.
        let k_t = compute.tensor(gain.as_slice().to_vec(), n, m);
        Self {
            x_e: compute.tensor(state.to_vec(), 1, n),
            u_e: compute.tensor(control.clone(), 1, m),
            scale: saturation.as_ref().map(|s| compute.tensor(s.clone(), 1, m)),
            k_t,
            gain,
            control,
            saturation,
        }
    }

    /// The feedback on a batch `[N, n]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let v = (x - self.x_e.clone()).matmul(self.k_t.clone()) + self.u_e.clone();
        match &self.scale {
            Some(s) => (v / s.clone()).tanh() * s.clone(),
            None => v,
        }
    }
}

/// The control law itself.
// One per audited controller, so the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Law {
    /// A trained policy, its weights fixed.
    Policy(Policy),
    /// The linearisation's game controller.
    Riccati(LinearFeedback),
    /// Formulas.
    Formula(FormulaLaw),
}

impl Law {
    /// The same law for tensors without autodiff (a network's weights moved
    /// off the autodiff device).
    pub fn valid(&self) -> Law {
        match self {
            Law::Policy(p) => Law::Policy(p.valid()),
            other => other.clone(),
        }
    }

    /// `u(x)` on a batch `[N, n]`.
    pub fn control(&self, x: Tensor<2>) -> Tensor<2> {
        match self {
            Law::Policy(p) => p.forward(x),
            Law::Riccati(k) => k.forward(x),
            Law::Formula(f) => f.forward(x),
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
}

/// The saturation levels the experiment's policy has: its `scale` where its
/// head is `tanh` (1 where unscaled), none for a linear policy.
pub fn policy_saturation(experiment: &Experiment) -> Option<Vec<f64>> {
    tanh_scale(&experiment.policy, experiment.plant.dims().m)
}

/// The scale of the experiment's disturbance network (its bound `|w| <= s`
/// with a `tanh` head), where it has one.
pub fn disturbance_bound(experiment: &Experiment) -> Option<Vec<f64>> {
    tanh_scale(&experiment.disturbance, experiment.plant.dims().q)
}

/// The bound `s` of a network `s tanh(z)` with `outputs` outputs.
fn tanh_scale(config: &PolicyConfig, outputs: usize) -> Option<Vec<f64>> {
    match config {
        PolicyConfig::Mlp(mlp) if mlp.head == Head::Tanh => {
            Some(mlp.scale.clone().unwrap_or_else(|| vec![1.0; outputs]))
        }
        _ => None,
    }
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
                    policy_saturation(experiment),
                    compute,
                )),
                disturbance: None,
                value: None,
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
                law: Law::Policy(imported.policy.no_grad()),
                disturbance: None,
                value: None,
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
            Ok(Controller {
                label: trained_label(run),
                law: Law::Policy(networks.policy.no_grad()),
                disturbance: networks.disturbance.map(Module::no_grad),
                value: Some(networks.value.no_grad()),
            })
        }
    }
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
