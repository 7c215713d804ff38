//! The experiment file: every setting of a run in one TOML document, read with
//! serde and then checked as a whole, so a mistake is reported once, in one
//! line, with the file and the field, before any tensor is made.
//!
//! Built-in experiments are the files in `experiments/`, compiled into the
//! binary so `--experiment aircraft` works from any directory.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::compute::{BackendKind, Precision};
use crate::error::{Error, Result};
use crate::gare::dmatrix;
use crate::plant::Dims;

/// Built-in experiments: name and file text.
pub const BUILTIN: &[(&str, &str)] = &[
    ("aircraft", include_str!("../experiments/aircraft.toml")),
    (
        "aircraft-decay",
        include_str!("../experiments/aircraft-decay.toml"),
    ),
    ("vehicle", include_str!("../experiments/vehicle.toml")),
    (
        "vehicle-paper",
        include_str!("../experiments/vehicle-paper.toml"),
    ),
    (
        "nonlinear-exact",
        include_str!("../experiments/nonlinear-exact.toml"),
    ),
];

/// A whole run: plant, state set, approximators, optimiser and run settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// Name used for the run folder.
    pub name: String,
    /// Seed of every random draw (initial states, episode lengths, resets, initial network weights).
    pub seed: u64,
    /// Number of iterations.
    pub iterations: usize,
    /// TPI (the paper's algorithm) or DGPI (its baseline without disturbance).
    #[serde(default)]
    pub algorithm: Algorithm,
    /// Iterations between checkpoints (one is also written at the end).
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: usize,
    /// Checkpoints kept in the run folder (the newest).
    #[serde(default = "default_keep_checkpoints")]
    pub keep_checkpoints: usize,
    /// Tensor backend.
    #[serde(default)]
    pub backend: BackendKind,
    /// Float precision.
    #[serde(default)]
    pub precision: Precision,
    /// The controlled system and its utility.
    pub plant: PlantConfig,
    /// The parallel agents that generate the state set.
    pub state_set: StateSetConfig,
    /// Value approximator `V(x; omega)`.
    pub value: ValueConfig,
    /// Control policy `u(x; theta)`.
    pub policy: PolicyConfig,
    /// Disturbance policy `w(x; eta)` (unused by DGPI).
    pub disturbance: PolicyConfig,
    /// Optimiser of the three approximators.
    pub optimizer: OptimizerConfig,
    /// A mirror symmetry of the plant that the networks are built to keep
    /// (default: `x -> -x, u -> -u, w -> -w` for a linear plant, none otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub symmetry: Option<SymmetryConfig>,
}

/// A mirror `x -> R x`, `u -> S_u u`, `w -> S_w w` (diagonal signs) under which
/// the plant and the utility are invariant: `F(Rx, S_u u, S_w w) = R F(x, u, w)`
/// and `l(Rx, S_u u, S_w w) = l(x, u, w)`. The networks then satisfy
/// `V(Rx) = V(x)`, `u(Rx) = S_u u(x)`, `w(Rx) = S_w w(x)` exactly, so a
/// control component whose sign flips is zero wherever `Rx = x` (docs/design.md
/// section 7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum SymmetryConfig {
    /// No symmetry: the networks are used as they are.
    None,
    /// A mirror with the given signs (each 1 or -1).
    Mirror {
        /// `R`, one sign per state.
        states: Vec<f64>,
        /// `S_u`, one sign per control.
        controls: Vec<f64>,
        /// `S_w`, one sign per disturbance.
        disturbances: Vec<f64>,
    },
}

/// The mirror's signs, resolved from the experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct MirrorSigns {
    /// `R`.
    pub states: Vec<f64>,
    /// `S_u`.
    pub controls: Vec<f64>,
    /// `S_w`.
    pub disturbances: Vec<f64>,
}

fn default_checkpoint_every() -> usize {
    500
}

fn default_keep_checkpoints() -> usize {
    3
}

/// Which game is solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Algorithm {
    /// Ternary policy iteration: value, policy and disturbance.
    #[default]
    Tpi,
    /// The paper's baseline: no disturbance network, `w = 0` everywhere.
    Dgpi,
}

/// The plant, by kind.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum PlantConfig {
    /// `xdot = A x + B u + D w`, utility `x'Qx + u'Ru - gamma^2 |w|^2`.
    Linear(LinearPlantConfig),
    /// Single-track vehicle with a road-slope disturbance (paper eq. 31).
    Vehicle(VehiclePlantConfig),
    /// A nonlinear game with a known solution (converse HJI construction).
    NonlinearExact(NonlinearExactConfig),
}

/// `x1' = -x1 + x2`, `x2' = -x1/2 - (x2/2)(1 + gamma^-2 - c^2) + c u + w`,
/// `c = cos(2 x1) + 2`, utility `x1^2 + x2^2 + u^2 - gamma^2 w^2`: its exact
/// solution is `V* = x1^2/2 + x2^2`, `u* = -c x2`, `w* = x2 / gamma^2`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NonlinearExactConfig {
    /// Disturbance attenuation level (the construction holds for any gamma > 0).
    pub gamma: f64,
}

/// The vehicle of docs/design.md section 5: parameters, model variant, utility.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehiclePlantConfig {
    /// `small-angle` (the paper's training model) or `full` (eq. 31 as written).
    #[serde(default)]
    pub model: VehicleModel,
    /// Mass (kg).
    pub m: f64,
    /// Yaw moment of inertia (kg m^2).
    #[serde(rename = "I_zz")]
    pub i_zz: f64,
    /// Distance from the centre of gravity to the front axle (m).
    pub a: f64,
    /// Distance from the centre of gravity to the rear axle (m).
    pub b: f64,
    /// Front cornering stiffness (N/rad) (negative in the paper's convention).
    pub k_f: f64,
    /// Rear cornering stiffness (N/rad).
    pub k_r: f64,
    /// Gravity (m/s^2).
    pub g: f64,
    /// Weights of the utility.
    pub utility: VehicleUtility,
}

/// Vehicle model variants.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum VehicleModel {
    /// `sin delta ~ delta`, `cos delta ~ 1`, the `delta^2 / m` term dropped (input-affine).
    #[default]
    SmallAngle,
    /// Eq. 31 as written (non-affine in `delta`).
    Full,
}

/// `w_vx (v_x - v_ref)^2 + w_omega omega_r^2 + w_phi phi^2 + w_y y^2
/// + w_delta delta^2 + w_ax a_x^2 - gamma^2 w^2`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleUtility {
    /// Desired longitudinal speed (m/s).
    pub v_ref: f64,
    /// Weight of `(v_x - v_ref)^2`.
    pub w_vx: f64,
    /// Weight of `omega_r^2`.
    pub w_omega: f64,
    /// Weight of `phi^2`.
    pub w_phi: f64,
    /// Weight of `y^2`.
    pub w_y: f64,
    /// Weight of `delta^2`.
    pub w_delta: f64,
    /// Weight of `a_x^2`.
    pub w_ax: f64,
    /// Disturbance attenuation: the utility charges `gamma^2 w^2`.
    pub gamma: f64,
}

/// Matrices of a linear plant and its quadratic utility, as rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearPlantConfig {
    /// State matrix, n x n.
    #[serde(rename = "A")]
    pub a: Vec<Vec<f64>>,
    /// Control input matrix, n x m.
    #[serde(rename = "B")]
    pub b: Vec<Vec<f64>>,
    /// Disturbance input matrix, n x q.
    #[serde(rename = "D")]
    pub d: Vec<Vec<f64>>,
    /// State weight, n x n.
    #[serde(rename = "Q")]
    pub q: Vec<Vec<f64>>,
    /// Control weight, m x m.
    #[serde(rename = "R")]
    pub r: Vec<Vec<f64>>,
    /// Disturbance attenuation level: the utility charges `gamma^2 |w|^2`.
    pub gamma: f64,
    /// State names, for outputs (default `x1..xn`).
    #[serde(default)]
    pub state_names: Vec<String>,
    /// Control names, for outputs (default `u1..um`).
    #[serde(default)]
    pub control_names: Vec<String>,
    /// State units, for outputs (default unknown).
    #[serde(default)]
    pub state_units: Vec<String>,
    /// Control units, for outputs (default unknown).
    #[serde(default)]
    pub control_units: Vec<String>,
}

/// How the agents of the state set are started, stepped and reset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateSetConfig {
    /// Number of parallel agents N.
    pub agents: usize,
    /// Explicit Euler step in seconds.
    pub dt: f64,
    /// Episode lengths are drawn uniformly from `[min, max]` steps (inclusive).
    pub episode_length: [u64; 2],
    /// An agent is reset when any state leaves `[lower, upper]`.
    pub lower: Vec<f64>,
    /// Upper state bounds.
    pub upper: Vec<f64>,
    /// Distribution of initial (and re-sampled) states.
    pub initial: InitialStates,
}

/// Distribution of initial states, drawn independently per state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "distribution", rename_all = "kebab-case", deny_unknown_fields)]
pub enum InitialStates {
    /// Normal with the given means and standard deviations (redrawn if outside the bounds).
    Normal {
        /// Means.
        mean: Vec<f64>,
        /// Standard deviations.
        std: Vec<f64>,
    },
    /// Uniform in `[low, high]`.
    Uniform {
        /// Lower ends.
        low: Vec<f64>,
        /// Upper ends.
        high: Vec<f64>,
    },
}

/// Value approximator kinds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ValueConfig {
    /// `V = omega' sigma(x)`, sigma the degree-2 monomials (paper eq. 30).
    Quadratic,
    /// A fully connected network.
    Mlp(MlpConfig),
}

/// Policy (control or disturbance) approximator kinds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum PolicyConfig {
    /// `u = theta' x`.
    Linear,
    /// A fully connected network.
    Mlp(MlpConfig),
}

/// A fully connected network: hidden layers, their activation, an output head
/// and a fixed per-output scale after it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlpConfig {
    /// Widths of the hidden layers (paper: `[256, 256, 256]`).
    pub hidden: Vec<usize>,
    /// Activation of every hidden layer.
    #[serde(default)]
    pub activation: Activation,
    /// Output head.
    pub head: Head,
    /// Per-output scale after the head (default 1 for every output).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<Vec<f64>>,
    /// The value's Riccati prior (value networks only; default `riccati`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior: Option<PriorConfig>,
}

/// A value network's prior: `V = q(x) (offset + s(x))` with
/// `q = (x - x_e)' P (x - x_e)` around the plant's operating point `x_e` and
/// `s` the network (docs/design.md section 6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum PriorConfig {
    /// `V = s(x)`, the paper's plain network.
    None,
    /// `P` from the game Riccati equation of the plant linearised at its
    /// operating point (the plain Riccati equation for DGPI), or given.
    Riccati {
        /// How the network scales `q`.
        #[serde(default)]
        form: PriorForm,
        /// `P` itself, n x n symmetric (default: solved from the linearisation).
        #[serde(rename = "P", default, skip_serializing_if = "Option::is_none")]
        p: Option<Vec<Vec<f64>>>,
    },
}

/// How the value network scales the prior's quadratic `q`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PriorForm {
    /// `V = q (1 + softplus(z))`: `V >= q`, `V = 1.69 q` at zero initialisation.
    #[default]
    OnePlus,
    /// `V = q softplus(z + ln(e - 1))`: `V = q` at zero initialisation.
    Unit,
}

impl PriorForm {
    /// `(offset, shift)` of `V = q (offset + softplus(z + shift))`.
    pub fn constants(self) -> (f64, f64) {
        match self {
            PriorForm::OnePlus => (1.0, 0.0),
            PriorForm::Unit => (0.0, (std::f64::consts::E - 1.0).ln()),
        }
    }
}

/// Hidden-layer activations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Activation {
    /// Scaled exponential linear unit (the paper's choice).
    #[default]
    Selu,
    /// Hyperbolic tangent.
    Tanh,
}

/// Output heads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Head {
    /// `log(1 + e^z)`: a positive value (the paper's value head).
    Softplus,
    /// `tanh(z)`: a bounded output (the paper's policy and disturbance heads).
    Tanh,
    /// `z` itself.
    Linear,
}

/// Optimiser settings, one learning rate per network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimizerConfig {
    /// Optimiser kind.
    pub kind: OptimizerKind,
    /// Adam's `beta_1`, `beta_2`.
    #[serde(default = "default_betas")]
    pub betas: [f64; 2],
    /// Adam's epsilon.
    #[serde(default = "default_epsilon")]
    pub epsilon: f64,
    /// Learning rate of the value network.
    pub lr_value: f64,
    /// Learning rate of the policy network.
    pub lr_policy: f64,
    /// Learning rate of the disturbance network.
    pub lr_disturbance: f64,
    /// Optional learning-rate schedule (constant when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub schedule: Option<Schedule>,
    /// Optional iterate averaging: an averaged copy of every network, kept
    /// beside the trained one and never fed back into training.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub average: Option<Average>,
}

/// Iterate averaging (docs/design.md section 13): with constant rates the
/// iterate jitters around the answer; the mean of the last iterates sits
/// closer to it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Average {
    /// The mean of the iterates of the last `last` iterations (from
    /// iteration `iterations - last + 1` on, or all of them).
    Tail {
        /// Iterations averaged, at least 1.
        last: usize,
    },
    /// The exponential moving average with weight `decay` on the past,
    /// bias-corrected so that it is a weighted mean of the iterates.
    Ema {
        /// Weight of the past per iteration, in (0, 1).
        decay: f64,
    },
}

impl Average {
    /// The kind's name in experiment files.
    pub fn name(&self) -> &'static str {
        match self {
            Average::Tail { .. } => "tail",
            Average::Ema { .. } => "ema",
        }
    }

    /// First (1-based) iteration whose iterate enters the average, of a run
    /// of `iterations`.
    pub fn first(&self, iterations: usize) -> usize {
        match self {
            Average::Tail { last } => iterations.saturating_sub(*last) + 1,
            Average::Ema { .. } => 1,
        }
    }

    /// Weight of the `count`-th iterate (1-based) entering the average:
    /// `average += weight * (iterate - average)`.
    pub fn weight(&self, count: u64) -> f64 {
        match self {
            Average::Tail { .. } => 1.0 / count as f64,
            Average::Ema { decay } => (1.0 - decay) / (1.0 - decay.powf(count as f64)),
        }
    }
}

fn default_betas() -> [f64; 2] {
    [0.9, 0.999]
}

fn default_epsilon() -> f64 {
    1e-8
}

/// Optimiser kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OptimizerKind {
    /// Plain gradient descent (burn's SGD without momentum).
    Gd,
    /// Adam (burn's), with `betas` and `epsilon`.
    Adam,
}

/// The three approximators, by role.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Network {
    /// `V(x; omega)`.
    Value,
    /// `u(x; theta)`.
    Policy,
    /// `w(x; eta)`.
    Disturbance,
}

fn all_networks() -> Vec<Network> {
    vec![Network::Value, Network::Policy, Network::Disturbance]
}

/// Learning-rate schedule: a factor on the rates of some networks (default all
/// three) at iteration k.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Schedule {
    /// `decay^(k - start)` after iteration `start`, 1 before.
    Exponential {
        /// Per-iteration factor in (0, 1].
        decay: f64,
        /// First iteration that decays.
        #[serde(default)]
        start: usize,
        /// Networks whose rate decays.
        #[serde(default = "all_networks")]
        networks: Vec<Network>,
    },
    /// `factor^floor(k / every)`.
    Step {
        /// Iterations between steps.
        every: usize,
        /// Factor per step in (0, 1].
        factor: f64,
        /// Networks whose rate decays.
        #[serde(default = "all_networks")]
        networks: Vec<Network>,
    },
}

impl Schedule {
    /// The learning-rate factor of `network` at (0-based) iteration `k`.
    pub fn factor(&self, network: Network, k: usize) -> f64 {
        match self {
            Schedule::Exponential { networks, .. } | Schedule::Step { networks, .. }
                if !networks.contains(&network) =>
            {
                1.0
            }
            Schedule::Exponential { decay, start, .. } => {
                decay.powf(k.saturating_sub(*start) as f64)
            }
            Schedule::Step { every, factor, .. } => factor.powf((k / every) as f64),
        }
    }
}

impl Experiment {
    /// Load a built-in experiment by name, or a TOML file by path, and check it.
    pub fn load(name_or_path: &str) -> Result<Self> {
        let (source, text) = read_source(name_or_path)?;
        Self::from_toml(&text, &source)
    }

    /// Parse and check experiment text; `source` names it in errors.
    pub fn from_toml(text: &str, source: &str) -> Result<Self> {
        if text.trim().is_empty() {
            return Err(Error::input(format!(
                "{source}: the file is empty; expected an experiment (start from one of {})",
                builtin_names()
                    .iter()
                    .map(|n| format!("experiments/{n}.toml"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        let deserializer = toml::de::Deserializer::parse(text)
            .map_err(|e| Error::input(format!("{source}: {}", toml_message(&e, text))))?;
        let experiment: Experiment =
            serde_path_to_error::deserialize(deserializer).map_err(|e| {
                let path = full_path(e.path().to_string(), e.inner(), text);
                let message = toml_message(e.inner(), text);
                if path.is_empty() || path == "." {
                    Error::input(format!("{source}: {message}"))
                } else {
                    Error::input(format!("{source}: field `{path}`: {message}"))
                }
            })?;
        experiment.check(source)?;
        Ok(experiment)
    }

    /// Check every field (again, after command-line overrides); `source` names it in errors.
    pub fn check(&self, source: &str) -> Result<()> {
        self.validate()
            .map_err(|(field, what)| Error::input(format!("{source}: field `{field}`: {what}")))
    }

    /// The first setting that defines the problem (what a checkpoint's networks
    /// and agents mean) and differs from `other`'s, or `None`.
    pub fn problem_difference(&self, other: &Experiment) -> Option<&'static str> {
        [
            ("plant", self.plant != other.plant),
            ("state_set", self.state_set != other.state_set),
            ("value", self.value != other.value),
            ("policy", self.policy != other.policy),
            ("disturbance", self.disturbance != other.disturbance),
            ("algorithm", self.algorithm != other.algorithm),
            ("precision", self.precision != other.precision),
            ("symmetry", self.symmetry != other.symmetry),
            (
                "optimizer.average",
                self.optimizer.average != other.optimizer.average,
            ),
        ]
        .into_iter()
        .find_map(|(field, differs)| differs.then_some(field))
    }

    /// The experiment as TOML (the resolved copy written into each run folder).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("an experiment always serialises")
    }

    /// Plant dimensions (valid after `validate`).
    pub fn dims(&self) -> Dims {
        match &self.plant {
            PlantConfig::Linear(p) => Dims {
                n: p.a.len(),
                m: p.b.first().map_or(0, Vec::len),
                q: p.d.first().map_or(0, Vec::len),
            },
            PlantConfig::Vehicle(_) => crate::plant::VEHICLE_DIMS,
            PlantConfig::NonlinearExact(_) => crate::plant::NONLINEAR_EXACT_DIMS,
        }
    }

    /// Set the plant's disturbance attenuation level `gamma`.
    pub fn set_gamma(&mut self, gamma: f64) {
        match &mut self.plant {
            PlantConfig::Linear(p) => p.gamma = gamma,
            PlantConfig::Vehicle(p) => p.utility.gamma = gamma,
            PlantConfig::NonlinearExact(p) => p.gamma = gamma,
        }
    }

    /// The value's prior as the run uses it (`None`: no prior): an MLP value
    /// has the Riccati prior unless its file says `kind = "none"`.
    pub fn value_prior(&self) -> Option<(PriorForm, Option<&Vec<Vec<f64>>>)> {
        match &self.value {
            ValueConfig::Mlp(mlp) => match &mlp.prior {
                Some(PriorConfig::None) => None,
                Some(PriorConfig::Riccati { form, p }) => Some((*form, p.as_ref())),
                None => Some((PriorForm::default(), None)),
            },
            ValueConfig::Quadratic => None,
        }
    }

    /// The mirror as the run uses it: the file's, else `x -> -x`, `u -> -u`,
    /// `w -> -w` for a linear plant (whose utility is quadratic).
    pub fn mirror(&self) -> Option<MirrorSigns> {
        match (&self.symmetry, &self.plant) {
            (
                Some(SymmetryConfig::Mirror {
                    states,
                    controls,
                    disturbances,
                }),
                _,
            ) => Some(MirrorSigns {
                states: states.clone(),
                controls: controls.clone(),
                disturbances: disturbances.clone(),
            }),
            (None, PlantConfig::Linear(_)) => {
                let d = self.dims();
                Some(MirrorSigns {
                    states: vec![-1.0; d.n],
                    controls: vec![-1.0; d.m],
                    disturbances: vec![-1.0; d.q],
                })
            }
            _ => None,
        }
    }

    /// Check every field and their consistency; on failure, the field and what is expected.
    fn validate(&self) -> std::result::Result<(), (String, String)> {
        let err = |field: &str, what: String| Err((field.to_string(), what));
        if self.name.trim().is_empty() {
            return err("name", "expected a non-empty name".into());
        }
        if self.iterations == 0 {
            return err("iterations", "expected at least 1 iteration".into());
        }
        if self.checkpoint_every == 0 {
            return err("checkpoint_every", "expected at least 1 iteration".into());
        }
        if self.keep_checkpoints == 0 {
            return err("keep_checkpoints", "expected at least 1".into());
        }
        let dims = match &self.plant {
            PlantConfig::Linear(p) => validate_linear(p)?,
            PlantConfig::Vehicle(p) => validate_vehicle(p)?,
            PlantConfig::NonlinearExact(p) => {
                positive("plant.gamma", p.gamma)?;
                crate::plant::NONLINEAR_EXACT_DIMS
            }
        };
        validate_state_set(&self.state_set, dims.n)?;
        if let ValueConfig::Mlp(mlp) = &self.value {
            validate_mlp("value", mlp, 1, "the value")?;
            if let Some(PriorConfig::Riccati { p: Some(p), .. }) = &mlp.prior {
                matrix("value.prior.P", p, dims.n, Some(dims.n), "n x n")?;
            }
        }
        for (role, config, outputs, what) in [
            ("policy", &self.policy, dims.m, "one per control"),
            (
                "disturbance",
                &self.disturbance,
                dims.q,
                "one per disturbance",
            ),
        ] {
            if let PolicyConfig::Mlp(mlp) = config {
                validate_mlp(role, mlp, outputs, what)?;
                if mlp.prior.is_some() {
                    return err(
                        &format!("{role}.prior"),
                        "expected no prior: a prior belongs to the value".into(),
                    );
                }
            }
        }
        if let Some(SymmetryConfig::Mirror {
            states,
            controls,
            disturbances,
        }) = &self.symmetry
        {
            for (field, signs, len) in [
                ("symmetry.states", states, dims.n),
                ("symmetry.controls", controls, dims.m),
                ("symmetry.disturbances", disturbances, dims.q),
            ] {
                if signs.len() != len || signs.iter().any(|s| *s != 1.0 && *s != -1.0) {
                    return err(
                        field,
                        format!("expected {len} signs, each 1 or -1, got {signs:?}"),
                    );
                }
            }
        }
        let o = &self.optimizer;
        let [beta_1, beta_2] = o.betas;
        if !(0.0..1.0).contains(&beta_1) || !(0.0..1.0).contains(&beta_2) {
            return err(
                "optimizer.betas",
                format!("expected two numbers in [0, 1), got [{beta_1}, {beta_2}]"),
            );
        }
        positive("optimizer.epsilon", o.epsilon)?;
        for (field, lr) in [
            ("optimizer.lr_value", o.lr_value),
            ("optimizer.lr_policy", o.lr_policy),
            ("optimizer.lr_disturbance", o.lr_disturbance),
        ] {
            positive(field, lr)?;
        }
        match o.schedule {
            Some(Schedule::Exponential { decay, .. }) if !(decay > 0.0 && decay <= 1.0) => {
                return err(
                    "optimizer.schedule.decay",
                    format!("expected a factor in (0, 1], got {decay}"),
                );
            }
            Some(Schedule::Step { every: 0, .. }) => {
                return err(
                    "optimizer.schedule.every",
                    "expected at least 1 iteration".into(),
                );
            }
            Some(Schedule::Step { factor, .. }) if !(factor > 0.0 && factor <= 1.0) => {
                return err(
                    "optimizer.schedule.factor",
                    format!("expected a factor in (0, 1], got {factor}"),
                );
            }
            _ => {}
        }
        match o.average {
            Some(Average::Tail { last: 0 }) => {
                return err(
                    "optimizer.average.last",
                    "expected at least 1 iteration".into(),
                );
            }
            Some(Average::Ema { decay }) if !(decay > 0.0 && decay < 1.0) => {
                return err(
                    "optimizer.average.decay",
                    format!("expected a weight in (0, 1), got {decay}"),
                );
            }
            _ => {}
        }
        Ok(())
    }
}

/// Names of the built-in experiments, for messages.
pub fn builtin_names() -> Vec<&'static str> {
    BUILTIN.iter().map(|(name, _)| *name).collect()
}

/// Resolve `--experiment`: a path if it looks like one, else a built-in name.
fn read_source(name_or_path: &str) -> Result<(String, String)> {
    let looks_like_path = name_or_path.ends_with(".toml") || name_or_path.contains(['/', '\\']);
    if looks_like_path {
        let path = PathBuf::from(name_or_path);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            Error::input(format!(
                "cannot read experiment file {}: {e}",
                path.display()
            ))
        })?;
        return Ok((path.display().to_string(), text));
    }
    BUILTIN
        .iter()
        .find(|(name, _)| *name == name_or_path)
        .map(|(name, text)| (format!("experiments/{name}.toml"), text.to_string()))
        .ok_or_else(|| {
            Error::input(format!(
                "unknown experiment `{name_or_path}`: expected one of {} or a path to a .toml file",
                builtin_names().join(", ")
            ))
        })
}

/// A toml error as one line: the message and, where known, the line it points at.
fn toml_message(e: &toml::de::Error, text: &str) -> String {
    let message = e.message().trim().replace('\n', "; ");
    match e.span() {
        Some(span) => {
            let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
            format!("{message} (line {line})")
        }
        None => message,
    }
}

/// The field path of an error. Inside a table with a `kind` tag serde only
/// knows the table and toml points at the table's header, so the key is
/// found as the line of that table holding the value the message quotes.
fn full_path(path: String, e: &toml::de::Error, text: &str) -> String {
    let key = e.span().and_then(|span| {
        let start = text[..span.start.min(text.len())]
            .rfind('\n')
            .map_or(0, |i| i + 1);
        let table = &text[start..];
        let end = table
            .get(1..)
            .and_then(|rest| rest.find("\n["))
            .map_or(table.len(), |i| i + 1);
        let table = &table[..end];
        let quoted = e.message().split('`').nth(1)?;
        let line = table
            .lines()
            .find(|l| l.split_once('=').is_some_and(|(_, v)| v.contains(quoted)))?;
        Some(line.split_once('=')?.0.trim().to_string())
    });
    match key {
        Some(key) if !path.is_empty() && path != "." && !path.ends_with(&key) => {
            format!("{path}.{key}")
        }
        _ => path,
    }
}

type Check = std::result::Result<(), (String, String)>;

fn positive(field: &str, value: f64) -> Check {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err((
            field.to_string(),
            format!("expected a positive number, got {value}"),
        ))
    }
}

/// Check a matrix is `rows x cols` (cols `None`: any common width >= 1) with finite entries.
fn matrix(
    field: &str,
    m: &[Vec<f64>],
    rows: usize,
    cols: Option<usize>,
    what: &str,
) -> std::result::Result<usize, (String, String)> {
    let width = cols.unwrap_or_else(|| m.first().map_or(0, Vec::len));
    let shape_ok = m.len() == rows && width >= 1 && m.iter().all(|r| r.len() == width);
    if !shape_ok {
        let got_cols = m.first().map_or(0, Vec::len);
        let ragged = if m.iter().any(|r| r.len() != got_cols) {
            " (rows of unequal length)"
        } else {
            ""
        };
        let want_cols = cols.map_or("k (k >= 1)".to_string(), |c| c.to_string());
        return Err((
            field.to_string(),
            format!(
                "expected a {rows} x {want_cols} matrix ({what}), got {} x {got_cols}{ragged}",
                m.len()
            ),
        ));
    }
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return Err((field.to_string(), "expected finite entries".to_string()));
    }
    Ok(width)
}

fn validate_linear(p: &LinearPlantConfig) -> std::result::Result<Dims, (String, String)> {
    let n = p.a.len();
    if n == 0 {
        return Err((
            "plant.A".into(),
            "expected an n x n matrix with n >= 1, got an empty matrix".into(),
        ));
    }
    matrix("plant.A", &p.a, n, Some(n), "n x n, n = its row count")?;
    let m = matrix(
        "plant.B",
        &p.b,
        n,
        None,
        &format!("n x m, n = {n} rows as A"),
    )?;
    let q = matrix(
        "plant.D",
        &p.d,
        n,
        None,
        &format!("n x q, n = {n} rows as A"),
    )?;
    matrix("plant.Q", &p.q, n, Some(n), "n x n")?;
    matrix(
        "plant.R",
        &p.r,
        m,
        Some(m),
        &format!("m x m, m = {m} columns of B"),
    )?;
    positive("plant.gamma", p.gamma)?;
    cost_weights(&p.q, &p.r)?;
    for (field, names, len) in [
        ("plant.state_names", &p.state_names, n),
        ("plant.control_names", &p.control_names, m),
        ("plant.state_units", &p.state_units, n),
        ("plant.control_units", &p.control_units, m),
    ] {
        if !names.is_empty() && names.len() != len {
            return Err((
                field.into(),
                format!("expected {len} names, got {}", names.len()),
            ));
        }
    }
    Ok(Dims { n, m, q })
}

/// `Q` symmetric positive semidefinite and `R` symmetric positive definite,
/// so that the utility is a cost (checked to a relative 1e-10).
fn cost_weights(q: &[Vec<f64>], r: &[Vec<f64>]) -> Check {
    for (field, m, definite) in [
        ("plant.Q", dmatrix(q), false),
        ("plant.R", dmatrix(r), true),
    ] {
        let scale = m.norm().max(f64::MIN_POSITIVE);
        if (&m - m.transpose()).norm() > 1e-10 * scale {
            return Err((field.into(), "expected a symmetric matrix".into()));
        }
        let smallest = m
            .symmetric_eigenvalues()
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        let (ok, what) = if definite {
            (smallest > 1e-10 * scale, "positive definite")
        } else {
            (smallest >= -1e-10 * scale, "positive semidefinite")
        };
        if !ok {
            return Err((
                field.into(),
                format!(
                    "expected a {what} matrix (the utility must be a cost), its smallest eigenvalue is {smallest:.3e}"
                ),
            ));
        }
    }
    Ok(())
}

fn validate_vehicle(p: &VehiclePlantConfig) -> std::result::Result<Dims, (String, String)> {
    for (field, value) in [
        ("plant.m", p.m),
        ("plant.I_zz", p.i_zz),
        ("plant.a", p.a),
        ("plant.b", p.b),
        ("plant.g", p.g),
    ] {
        positive(field, value)?;
    }
    for (field, value) in [("plant.k_f", p.k_f), ("plant.k_r", p.k_r)] {
        if !(value.is_finite() && value != 0.0) {
            return Err((
                field.into(),
                format!("expected a finite non-zero stiffness, got {value}"),
            ));
        }
    }
    let u = &p.utility;
    if !u.v_ref.is_finite() {
        return Err((
            "plant.utility.v_ref".into(),
            format!("expected a finite speed, got {}", u.v_ref),
        ));
    }
    for (field, value) in [
        ("plant.utility.w_vx", u.w_vx),
        ("plant.utility.w_omega", u.w_omega),
        ("plant.utility.w_phi", u.w_phi),
        ("plant.utility.w_y", u.w_y),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            return Err((
                field.into(),
                format!("expected a non-negative weight, got {value}"),
            ));
        }
    }
    for (field, value) in [
        ("plant.utility.w_delta", u.w_delta),
        ("plant.utility.w_ax", u.w_ax),
        ("plant.utility.gamma", u.gamma),
    ] {
        positive(field, value)?;
    }
    Ok(crate::plant::VEHICLE_DIMS)
}

fn validate_mlp(role: &str, mlp: &MlpConfig, outputs: usize, what: &str) -> Check {
    if mlp.hidden.is_empty() || mlp.hidden.contains(&0) {
        return Err((
            format!("{role}.hidden"),
            format!(
                "expected one or more positive layer widths, got {:?}",
                mlp.hidden
            ),
        ));
    }
    if let Some(scale) = &mlp.scale {
        if scale.len() != outputs {
            return Err((
                format!("{role}.scale"),
                format!("expected {outputs} values ({what}), got {}", scale.len()),
            ));
        }
        if scale.iter().any(|s| !s.is_finite() || *s == 0.0) {
            return Err((
                format!("{role}.scale"),
                "expected finite non-zero scales".into(),
            ));
        }
    }
    Ok(())
}

fn vector(field: &str, v: &[f64], n: usize) -> Check {
    if v.len() != n {
        return Err((
            field.into(),
            format!("expected {n} values (one per state), got {}", v.len()),
        ));
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err((field.into(), "expected finite values".into()));
    }
    Ok(())
}

fn validate_state_set(s: &StateSetConfig, n: usize) -> Check {
    if s.agents == 0 {
        return Err((
            "state_set.agents".into(),
            "expected at least 1 agent, got 0".into(),
        ));
    }
    positive("state_set.dt", s.dt)?;
    let [lo, hi] = s.episode_length;
    if lo == 0 || lo > hi {
        return Err((
            "state_set.episode_length".into(),
            format!("expected [min, max] steps with 1 <= min <= max, got [{lo}, {hi}]"),
        ));
    }
    vector("state_set.lower", &s.lower, n)?;
    vector("state_set.upper", &s.upper, n)?;
    if let Some(i) = (0..n).find(|&i| s.lower[i] >= s.upper[i]) {
        return Err((
            "state_set.upper".into(),
            format!(
                "expected upper > lower for every state, not for state {}",
                i + 1
            ),
        ));
    }
    let inside = |v: &[f64]| (0..n).all(|i| v[i] >= s.lower[i] && v[i] <= s.upper[i]);
    match &s.initial {
        InitialStates::Normal { mean, std } => {
            vector("state_set.initial.mean", mean, n)?;
            vector("state_set.initial.std", std, n)?;
            if std.iter().any(|&x| x < 0.0) {
                return Err((
                    "state_set.initial.std".into(),
                    "expected non-negative standard deviations".into(),
                ));
            }
            if !inside(mean) {
                return Err((
                    "state_set.initial.mean".into(),
                    "expected a mean inside [lower, upper]".into(),
                ));
            }
        }
        InitialStates::Uniform { low, high } => {
            vector("state_set.initial.low", low, n)?;
            vector("state_set.initial.high", high, n)?;
            if (0..n).any(|i| low[i] > high[i]) {
                return Err((
                    "state_set.initial.high".into(),
                    "expected high >= low for every state".into(),
                ));
            }
            if !inside(low) || !inside(high) {
                return Err((
                    "state_set.initial".into(),
                    "expected [low, high] inside [lower, upper]".into(),
                ));
            }
        }
    }
    Ok(())
}
