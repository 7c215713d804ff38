//! The value check (docs/design.md, "What a run shows: diagnostics and the
//! value check"): every few hundred iterations, the current policy is rolled
//! out from fixed starts drawn from the initial distribution (`w = 0`, and
//! under the trained disturbance for TPI), and the cost it pays is held against
//! `V` at the start. `J / V` near 1 says the value is the cost-to-go; a value
//! that sits below what the policy pays (the vehicle's, before the calibrated
//! prior) shows as a ratio of several. The rollouts are Euler steps at the
//! state set's `dt`, the discretisation the agents move by, without autodiff.
//!
//! It needs only the closed loop and the approximators, so it sits below
//! `experiment`, which gathers its settings, and the trainer, which runs it.

use burn::tensor::Tensor;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::approximator::{Approximator, Policy, Value};
use crate::foundation::compute::{Compute, to_vec};
use crate::foundation::json::nan_if_null;
use crate::foundation::validate::{Check, invalid, positive};
use crate::iteration::closed_loop::{
    Disturbance, Horizon, Integrator, Law, LinearFeedback, rollout,
};
use crate::iteration::state_set::StateSpace;
use crate::problem::plant::Plant;

/// How often and how the value check runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ValueCheckConfig {
    /// Iterations between checks (0: never); the end of a run checks too,
    /// for its summary.
    pub every: usize,
    /// Starts, drawn from the initial distribution with the run's seed.
    pub starts: usize,
    /// Seconds rolled out.
    pub horizon: f64,
}

impl Default for ValueCheckConfig {
    fn default() -> Self {
        Self {
            every: 500,
            starts: 64,
            horizon: 10.0,
        }
    }
}

impl ValueCheckConfig {
    /// Check the settings.
    pub fn validate(&self) -> Check {
        if self.starts == 0 {
            return invalid("value_check.starts", "expected at least 1 start");
        }
        positive("value_check.horizon", self.horizon)
    }

    /// The rollout's horizon at the state set's step `dt`.
    pub fn rollout_horizon(&self, dt: f64) -> Horizon {
        Horizon {
            dt,
            steps: (self.horizon / dt).round().max(1.0) as usize,
            integrator: Integrator::Euler,
        }
    }
}

/// What one value check measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ValueCheck {
    /// Median of `J / V(x0)` over the starts (`J` under the trained
    /// disturbance for TPI, with `w = 0` for DGPI).
    #[serde(deserialize_with = "nan_if_null")]
    pub median_ratio: f64,
    /// Its lower and upper quartiles.
    #[serde(deserialize_with = "nan_if_null")]
    pub quartiles: [f64; 2],
    /// Mean cost paid with `w = 0`.
    #[serde(deserialize_with = "nan_if_null")]
    pub mean_cost: f64,
    /// Mean cost paid under the trained disturbance (TPI).
    pub mean_cost_disturbed: Option<f64>,
    /// Mean `V(x0)`.
    #[serde(deserialize_with = "nan_if_null")]
    pub mean_value: f64,
    /// A cheap worst-case estimate: the mean over the starts of the
    /// larger `J` under `w = 0` and under the linearisation's worst
    /// disturbance `L (x - x_e)`, bounded as the disturbance network is;
    /// neither depends on the run, so iterates compare fairly (the trained
    /// disturbance starts at zero). The best iterate is the one it finds
    /// cheapest (docs/design.md, "The best iterate and the start").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub worst_estimate: Option<f64>,
}

/// `count` states drawn from the initial distribution of `space` with their
/// own generator (the run's random streams never move).
pub fn starts(space: &StateSpace, count: usize, seed: u64, compute: &Compute) -> Tensor<2> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(VALUE_CHECK_STREAM);
    let n = space.lower().len();
    let rows: Vec<f64> = (0..count).flat_map(|_| space.sample(&mut rng)).collect();
    compute.tensor(rows, count, n)
}

/// The stream of the check's starts.
const VALUE_CHECK_STREAM: u64 = 4;

/// `J = int l dt` per start `[B]` of `law` against `w`.
pub fn paid(
    plant: &dyn Plant,
    law: &Law,
    w: &Disturbance,
    x0: Tensor<2>,
    horizon: Horizon,
) -> Vec<f64> {
    to_vec(rollout(plant, law, x0, w, horizon).j)
}

/// The check of `value` for the control law and the disturbance
/// (inner-backend modules). With a disturbance, both rollouts run as one
/// batch `[x0; x0]`, `w = 0` on the first half (a rollout's step costs about
/// the same for 64 rows or 128).
pub fn run(
    plant: &dyn Plant,
    value: &Value,
    law: &Law,
    disturbance: Option<&Policy>,
    worst: Option<&LinearFeedback>,
    x0: Tensor<2>,
    horizon: Horizon,
) -> ValueCheck {
    let law = law.clone();
    let v = to_vec(value.forward(x0.clone()));
    let b = v.len();
    let (cost, disturbed) = match disturbance {
        None => (
            paid(plant, &law, &Disturbance::Zero, x0.clone(), horizon),
            None,
        ),
        Some(d) => {
            let rows: Vec<f64> = (0..2 * b).map(|i| f64::from(u8::from(i >= b))).collect();
            let mask = Tensor::from_data(
                burn::tensor::TensorData::new(rows, [2 * b, 1]),
                (&x0.device(), x0.dtype()),
            );
            let both = Tensor::cat(vec![x0.clone(), x0.clone()], 0);
            let mut j = paid(plant, &law, &Disturbance::Masked(d, &mask), both, horizon);
            let disturbed = j.split_off(b);
            (j, Some(disturbed))
        }
    };
    let linear = worst.map(|l| paid(plant, &law, &Disturbance::Linear(l), x0.clone(), horizon));
    let worst_estimate = linear.as_ref().map(|linear| {
        let per_start = (0..b).map(|i| cost[i].max(linear[i]));
        per_start.sum::<f64>() / b as f64
    });
    let reference = disturbed.as_ref().unwrap_or(&cost);
    let mut ratios: Vec<f64> = reference.iter().zip(&v).map(|(j, v)| j / v).collect();
    ratios.sort_by(f64::total_cmp);
    let mean = |a: &[f64]| a.iter().sum::<f64>() / a.len() as f64;
    ValueCheck {
        median_ratio: quantile(&ratios, 0.5),
        quartiles: [quantile(&ratios, 0.25), quantile(&ratios, 0.75)],
        mean_cost: mean(&cost),
        mean_cost_disturbed: disturbed.as_deref().map(mean),
        mean_value: mean(&v),
        worst_estimate,
    }
}

/// The `p`-quantile of sorted values, interpolated linearly.
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    let at = p * (sorted.len() - 1) as f64;
    let (i, f) = (at.floor() as usize, at.fract());
    match sorted.get(i + 1) {
        Some(next) => sorted[i] + f * (next - sorted[i]),
        None => sorted[i],
    }
}
