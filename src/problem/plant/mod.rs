//! Plants: the controlled systems. A plant evaluates the dynamics `F(x, u, w)`
//! and the utility `l(x, u, w)` on a batch as tensor expressions, so autodiff
//! reaches the policies through them; it never needs an affine split. The
//! vehicle also has them as one fused operation ([`fused`]) for training.

mod exact;
mod expression;
pub mod fused;
mod library;
mod linear;
mod linearise;
mod nonlinear_exact;
mod symmetry;
mod vehicle;

pub use exact::{Answer, Exact};
pub use expression::{
    Binary, ExpressionPlant, ExpressionPlantConfig, FormulaLaw, Function, OperatingPointConfig,
    Solution, SolutionConfig, Step, Symbol, Tape, product_power,
};
pub use library::{BuildPlant, LibraryPlantConfig};
pub use linear::{LinearPlant, LinearPlantConfig};
pub use linearise::{Linearisation, OperatingPoint, linearise};
pub use nonlinear_exact::{NONLINEAR_EXACT_DIMS, NonlinearExactConfig, NonlinearExactPlant};
pub use symmetry::{MirrorSigns, SymmetryConfig, check_mirror};
pub use vehicle::{VEHICLE_DIMS, VehicleModel, VehiclePlant, VehiclePlantConfig, VehicleUtility};

use std::borrow::Cow;

use burn::tensor::Tensor;

use crate::foundation::compute::Compute;
use serde::{Deserialize, Serialize};

use crate::foundation::validate::Check;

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
    /// Dynamics and cost written as formulas in the file.
    Expression(ExpressionPlantConfig),
    /// A plant implemented in Rust, attached in code ([`LibraryPlantConfig::new`]).
    Library(LibraryPlantConfig),
}

impl PlantConfig {
    /// Check the settings; the plant's dimensions.
    pub fn validate(&self) -> Check<Dims> {
        match self {
            PlantConfig::Linear(p) => linear::validate(p),
            PlantConfig::Vehicle(p) => vehicle::validate(p),
            PlantConfig::NonlinearExact(p) => nonlinear_exact::validate(p),
            PlantConfig::Expression(p) => expression::validate(p),
            PlantConfig::Library(p) => library::validate(p),
        }
    }

    /// The plant's dimensions (valid after [`validate`](Self::validate)).
    pub fn dims(&self) -> Dims {
        match self {
            PlantConfig::Linear(p) => Dims {
                n: p.a.len(),
                m: p.b.first().map_or(0, Vec::len),
                q: p.d.first().map_or(0, Vec::len),
            },
            PlantConfig::Vehicle(_) => VEHICLE_DIMS,
            PlantConfig::NonlinearExact(_) => NONLINEAR_EXACT_DIMS,
            PlantConfig::Expression(p) => p.dims(),
            PlantConfig::Library(p) => p.dims(),
        }
    }

    /// The named parameters a formula may use: a formula plant's, else none.
    pub fn parameters(&self) -> std::collections::BTreeMap<String, f64> {
        match self {
            PlantConfig::Expression(p) => p.parameters.clone(),
            _ => Default::default(),
        }
    }

    /// Set the disturbance attenuation level `gamma` (a library plant's is
    /// its code's: unchanged).
    pub fn set_gamma(&mut self, gamma: f64) {
        match self {
            PlantConfig::Linear(p) => p.gamma = gamma,
            PlantConfig::Vehicle(p) => p.utility.gamma = gamma,
            PlantConfig::NonlinearExact(p) => p.gamma = gamma,
            PlantConfig::Expression(p) => p.gamma = gamma,
            PlantConfig::Library(_) => {}
        }
    }

    /// The plant as matrices when it is linear with a quadratic cost (a
    /// linear plant, or formulas that are), so that the game Riccati
    /// equation is its exact answer.
    pub fn as_linear(&self) -> Option<Cow<'_, LinearPlantConfig>> {
        match self {
            PlantConfig::Linear(p) => Some(Cow::Borrowed(p)),
            PlantConfig::Expression(p) => p.as_linear().map(Cow::Owned),
            PlantConfig::Vehicle(_) | PlantConfig::NonlinearExact(_) | PlantConfig::Library(_) => {
                None
            }
        }
    }
}

/// Dimensions of a plant: states n, controls m, disturbances q.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// States.
    pub n: usize,
    /// Controls.
    pub m: usize,
    /// Disturbances.
    pub q: usize,
}

/// Names and units (empty where unknown) of the states, controls and
/// disturbances, in order, for metrics, exports and `tpi act`.
#[derive(Debug, Clone, PartialEq)]
pub struct Labels {
    /// `(name, unit)` per state.
    pub states: Vec<(String, String)>,
    /// `(name, unit)` per control.
    pub controls: Vec<(String, String)>,
    /// `(name, unit)` per disturbance; empty where the plant names none.
    disturbances: Vec<(String, String)>,
}

impl Labels {
    /// Pair names with units.
    pub fn new(
        state_names: &[String],
        state_units: &[String],
        control_names: &[String],
        control_units: &[String],
    ) -> Self {
        let pair = |n: &[String], u: &[String]| n.iter().cloned().zip(u.iter().cloned()).collect();
        Self {
            states: pair(state_names, state_units),
            controls: pair(control_names, control_units),
            disturbances: Vec::new(),
        }
    }

    /// The same with the disturbances named.
    pub fn with_disturbances(mut self, names: &[String], units: &[String]) -> Self {
        self.disturbances = names.iter().cloned().zip(units.iter().cloned()).collect();
        self
    }

    /// `(name, unit)` per disturbance, `w1..wq` where the plant names none.
    pub fn disturbances(&self, q: usize) -> Vec<(String, String)> {
        if self.disturbances.len() == q {
            return self.disturbances.clone();
        }
        (1..=q).map(|i| (format!("w{i}"), String::new())).collect()
    }

    /// The state names alone.
    pub fn state_names(&self) -> Vec<&str> {
        self.states.iter().map(|(n, _)| n.as_str()).collect()
    }
}

/// A controlled system with a bounded disturbance, evaluated on batches.
pub trait Plant: Send + Sync {
    /// States, controls, disturbances.
    fn dims(&self) -> Dims;
    /// `xdot = F(x, u, w)`: `x` `[N, n]`, `u` `[N, m]`, `w` `[N, q]` to `[N, n]`.
    fn dynamics(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> Tensor<2>;
    /// `l(x, u, w)` as `[N, 1]`.
    fn utility(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> Tensor<2>;
    /// `(F(x, u, w), l(x, u, w))`, the values of [`dynamics`](Self::dynamics)
    /// and [`utility`](Self::utility), for the callers that need both (the
    /// Hamiltonian): a plant may compute them in one fused operation.
    fn terms(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        (
            self.dynamics(x.clone(), u.clone(), w.clone()),
            self.utility(x, u, w),
        )
    }
    /// The operating point `(x_e, u_e)` that [`linearise`] and the value
    /// prior work around, with the utility's quadratic weights there.
    fn operating_point(&self) -> OperatingPoint;
    /// Names and units of the states and controls.
    fn labels(&self) -> &Labels;
    /// Whether the plant is affine in its inputs with a quadratic control
    /// cost: `F = f(x) + B(x) u + D(x) w` and `l = c(x) + (u - u_e)' R (u -
    /// u_e) - gamma^2 |w|^2`, with the operating point's `u_e` and `R`. Then
    /// the greedy law of a value is explicit ([`crate::approximator::Greedy`]).
    /// A plant that does not say is taken not to be.
    fn input_affine(&self) -> bool {
        false
    }
}

/// Build the plant a validated configuration describes.
pub fn build(config: &PlantConfig, compute: &Compute) -> Box<dyn Plant> {
    match config {
        PlantConfig::Linear(config) => Box::new(LinearPlant::new(config, compute)),
        PlantConfig::Vehicle(config) => Box::new(VehiclePlant::new(config, compute)),
        PlantConfig::NonlinearExact(config) => Box::new(NonlinearExactPlant::new(config)),
        PlantConfig::Expression(config) => Box::new(ExpressionPlant::new(config, compute)),
        PlantConfig::Library(config) => config.build(compute),
    }
}
