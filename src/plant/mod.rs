//! Plants: the controlled systems. A plant evaluates the dynamics `F(x, u, w)`
//! and the utility `l(x, u, w)` on a batch as tensor expressions, so autodiff
//! reaches the policies through them; it never needs an affine split. The
//! vehicle also has them as one fused operation ([`fused`]) for training.

pub mod fused;
mod linear;
mod vehicle;

pub use linear::LinearPlant;
pub use vehicle::{VEHICLE_DIMS, VehiclePlant};

use burn::tensor::Tensor;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Uniform};

use crate::compute::Compute;
use crate::experiment::{Experiment, InitialStates, PlantConfig, StateSetConfig};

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

/// Names and units (empty where unknown) of the states and controls, in
/// order, for metrics, exports and `tpi act`.
#[derive(Debug, Clone, PartialEq)]
pub struct Labels {
    /// `(name, unit)` per state.
    pub states: Vec<(String, String)>,
    /// `(name, unit)` per control.
    pub controls: Vec<(String, String)>,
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
        }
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
    /// The region the agents live in and how they start.
    fn state_space(&self) -> &StateSpace;
    /// Names and units of the states and controls.
    fn labels(&self) -> &Labels;
}

/// Build the plant an experiment describes.
pub fn build(experiment: &Experiment, compute: &Compute) -> Box<dyn Plant> {
    let space = StateSpace::new(&experiment.state_set);
    match &experiment.plant {
        PlantConfig::Linear(config) => Box::new(LinearPlant::new(config, space, compute)),
        PlantConfig::Vehicle(config) => Box::new(VehiclePlant::new(config, space, compute)),
    }
}

/// State bounds and the initial-state distribution.
#[derive(Debug, Clone)]
pub struct StateSpace {
    lower: Vec<f64>,
    upper: Vec<f64>,
    initial: InitialStates,
}

impl StateSpace {
    /// From the (validated) state-set settings.
    pub fn new(config: &StateSetConfig) -> Self {
        Self {
            lower: config.lower.clone(),
            upper: config.upper.clone(),
            initial: config.initial.clone(),
        }
    }

    /// Lower state bounds.
    pub fn lower(&self) -> &[f64] {
        &self.lower
    }

    /// Upper state bounds.
    pub fn upper(&self) -> &[f64] {
        &self.upper
    }

    /// Whether a state lies within the bounds (false for NaN).
    pub fn contains(&self, x: &[f64]) -> bool {
        x.iter()
            .zip(&self.lower)
            .zip(&self.upper)
            .all(|((v, lo), hi)| *v >= *lo && *v <= *hi)
    }

    /// Draw one initial state, redrawn until it lies inside the bounds.
    pub fn sample(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        // Validation puts the mean (or the box) inside the bounds, so a redraw is rare;
        // the cap only guards against a pathological spread.
        for _ in 0..1000 {
            let x = self.draw(rng);
            if self.contains(&x) {
                return x;
            }
        }
        let x = self.draw(rng);
        x.iter()
            .zip(&self.lower)
            .zip(&self.upper)
            .map(|((v, lo), hi)| v.clamp(*lo, *hi))
            .collect()
    }

    fn draw(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        match &self.initial {
            InitialStates::Normal { mean, std } => mean
                .iter()
                .zip(std)
                .map(|(&m, &s)| m + s * Normal::new(0.0, 1.0).expect("unit normal").sample(rng))
                .collect(),
            InitialStates::Uniform { low, high } => low
                .iter()
                .zip(high)
                .map(|(&lo, &hi)| {
                    if hi > lo {
                        Uniform::new(lo, hi).expect("low < high").sample(rng)
                    } else {
                        lo
                    }
                })
                .collect(),
        }
    }

    /// Uniform integer in `[lo, hi]`, for episode lengths.
    pub fn episode_length(rng: &mut ChaCha8Rng, [lo, hi]: [u64; 2]) -> u64 {
        rng.random_range(lo..=hi)
    }
}
