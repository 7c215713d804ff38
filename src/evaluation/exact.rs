//! The trained networks against a known nonlinear answer
//! ([`PlantConfig::exact`]: `nonlinear-exact`, or a formula plant's
//! `[plant.solution]`): relative RMS errors of `u`, `w` and `V` on a grid,
//! the way the aircraft's gains are held against the Riccati solution.
//!
//! [`PlantConfig::exact`]: crate::problem::plant::PlantConfig::exact

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::foundation::json::nan_if_null;

use crate::approximator::{Approximator, Policy, PolicyConfig, Saturation, Value};
use crate::evaluation::audit::controller::riccati_gain;
use crate::experiment::Experiment;
use crate::foundation::compute::{Compute, to_vec};
use crate::iteration::closed_loop::Law;
use crate::iteration::state_set::StateSpace;
use crate::problem::plant::Exact;

/// Points per axis of a grid (two states); more states are sampled.
pub const GRID: usize = 41;

/// States drawn where a plant has more than two.
pub const SAMPLES: usize = 2000;

/// Relative RMS errors `sqrt(sum (a - a*)^2 / sum a*^2)` over the points.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExactComparison {
    /// Where: a grid over a box, or states drawn from the initial distribution.
    pub over: String,
    /// Of the control against `u*`.
    #[serde(deserialize_with = "nan_if_null")]
    pub u_relative_rms: f64,
    /// Of each control against its own `u*_i`: a small control's error is
    /// otherwise hidden under a larger one's scale.
    #[serde(deserialize_with = "nan_if_null")]
    pub u_each_relative_rms: Vec<f64>,
    /// Of the value against `V*`.
    #[serde(deserialize_with = "nan_if_null")]
    pub v_relative_rms: f64,
    /// Of the disturbance against `w*` (TPI only).
    pub w_relative_rms: Option<f64>,
    /// The same errors of what the linearisation alone gives, where it has
    /// a game Riccati solution: what training must improve on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub linearised: Option<Linearised>,
}

/// The linearisation's answer on the same points: its Riccati controller,
/// saturated as the policy is, against `u*`, and its quadratic `q = (x -
/// x_e)' P (x - x_e)` against `V*`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Linearised {
    /// Of the saturated Riccati controller against `u*`.
    #[serde(deserialize_with = "nan_if_null")]
    pub u_relative_rms: f64,
    /// Of each of its controls.
    #[serde(deserialize_with = "nan_if_null")]
    pub u_each_relative_rms: Vec<f64>,
    /// Of `q` against `V*`.
    #[serde(deserialize_with = "nan_if_null")]
    pub v_relative_rms: f64,
}

/// What the linearisation gives about `x_e`: its Riccati controller
/// `u = sat(u_e + K (x - x_e))`, saturated as the run's policy is (a greedy
/// law's clip or tanh, a network's tanh), and `P`.
pub struct LinearisedLaw {
    /// `K`, m x n, row-major.
    pub gain: Vec<f64>,
    /// `u_e`.
    pub control: Vec<f64>,
    /// The bound `s`, where the policy has one.
    pub bound: Option<Vec<f64>>,
    /// How it is met.
    pub saturation: Saturation,
    /// `P`, n x n, row-major.
    pub p: Vec<f64>,
    /// `x_e`.
    pub state: Vec<f64>,
}

impl LinearisedLaw {
    /// What `experiment`'s linearisation gives, where it has a game Riccati
    /// solution.
    pub fn of(experiment: &Experiment) -> Option<Self> {
        let parts = riccati_gain(experiment).ok()?;
        Some(Self {
            gain: parts.gain.transpose().as_slice().to_vec(),
            control: parts.control,
            bound: experiment.policy_bound(),
            saturation: match &experiment.policy {
                PolicyConfig::Greedy(greedy) => greedy.saturation,
                _ => Saturation::Tanh,
            },
            p: parts.p.transpose().as_slice().to_vec(),
            state: parts.state,
        })
    }

    /// `u` and `q` at `x`.
    fn at(&self, x: &[f64]) -> (Vec<f64>, f64) {
        let n = x.len();
        let e: Vec<f64> = x.iter().zip(&self.state).map(|(a, b)| a - b).collect();
        let q = (0..n * n).map(|k| e[k / n] * self.p[k] * e[k % n]).sum();
        let u = self
            .control
            .iter()
            .enumerate()
            .map(|(i, u_e)| {
                let v = u_e + (0..n).map(|j| self.gain[i * n + j] * e[j]).sum::<f64>();
                match (&self.bound, self.saturation) {
                    (None, _) => v,
                    (Some(s), Saturation::Clip) => v.clamp(-s[i], s[i]),
                    (Some(s), Saturation::Tanh) => s[i] * (v / s[i]).tanh(),
                }
            })
            .collect();
        (u, q)
    }
}

fn relative_rms(a: &[f64], exact: &[f64]) -> f64 {
    let error: f64 = a.iter().zip(exact).map(|(x, y)| (x - y) * (x - y)).sum();
    let norm: f64 = exact.iter().map(|y| y * y).sum();
    (error / norm).sqrt()
}

/// [`relative_rms`] of each of the `m` interleaved columns.
fn each_relative_rms(a: &[f64], exact: &[f64], m: usize) -> Vec<f64> {
    (0..m)
        .map(|i| {
            let column = |v: &[f64]| v.iter().skip(i).step_by(m).copied().collect::<Vec<_>>();
            relative_rms(&column(a), &column(exact))
        })
        .collect()
}

/// A `GRID x GRID` grid over the box `[low, high]` of two states.
fn grid(low: &[f64], high: &[f64]) -> Vec<Vec<f64>> {
    let axis = |i: usize| -> Vec<f64> {
        (0..GRID)
            .map(|k| low[i] + (high[i] - low[i]) * k as f64 / (GRID - 1) as f64)
            .collect()
    };
    let (a, b) = (axis(0), axis(1));
    a.iter()
        .flat_map(|&x1| b.iter().map(move |&x2| vec![x1, x2]))
        .collect()
}

/// The networks against a plant's exact answer: `nonlinear-exact` on the
/// grid over `[-1, 1]^2`; a formula plant's `[plant.solution]` on a grid over
/// the initial box (two states, a uniform initial distribution; mean +- 2
/// std for a normal one, inside the bounds) or at states drawn from the
/// initial distribution.
pub fn compare(
    exact: &Exact,
    space: &StateSpace,
    nets: (&Value, &Law, Option<&Policy>),
    linearised: Option<LinearisedLaw>,
    compute: &Compute,
) -> ExactComparison {
    let (points, over) = match (exact, space.lower().len()) {
        (Exact::NonlinearExact(_), _) => (
            grid(&[-1.0, -1.0], &[1.0, 1.0]),
            format!("on a {GRID} x {GRID} grid over [-1, 1]^2"),
        ),
        (_, 2) => {
            let (low, high) = space.initial_box();
            (
                grid(&low, &high),
                format!(
                    "on a {GRID} x {GRID} grid over [{:.3}, {:.3}] x [{:.3}, {:.3}]",
                    low[0], high[0], low[1], high[1]
                ),
            )
        }
        _ => {
            let mut rng = ChaCha8Rng::seed_from_u64(0);
            let points = (0..SAMPLES).map(|_| space.sample(&mut rng)).collect();
            (points, format!("at {SAMPLES} initial states"))
        }
    };
    let answers: Vec<_> = points
        .iter()
        .map(|x| {
            let a = exact.at(x);
            (a.value, a.control, a.disturbance)
        })
        .collect();
    compare_at(&points, &answers, over, nets, linearised, compute)
}

/// The networks, and the linearisation where given, against `(V*, u*, w*)`
/// at `points`.
fn compare_at(
    points: &[Vec<f64>],
    exact: &[(f64, Vec<f64>, Vec<f64>)],
    over: String,
    (value, policy, disturbance): (&Value, &Law, Option<&Policy>),
    linearised: Option<LinearisedLaw>,
    compute: &Compute,
) -> ExactComparison {
    let n = points[0].len();
    let m = exact[0].1.len();
    let x = compute.tensor(points.concat(), points.len(), n);
    let of = |f: &dyn Approximator| to_vec(f.forward(x.clone()));
    let v: Vec<f64> = exact.iter().map(|e| e.0).collect();
    let u: Vec<f64> = exact.iter().flat_map(|e| e.1.clone()).collect();
    let w: Vec<f64> = exact.iter().flat_map(|e| e.2.clone()).collect();
    let control = to_vec(policy.control(x.clone()));
    let linearised = linearised.map(|l| {
        let (riccati, q): (Vec<Vec<f64>>, Vec<f64>) = points.iter().map(|x| l.at(x)).unzip();
        let riccati = riccati.concat();
        Linearised {
            u_relative_rms: relative_rms(&riccati, &u),
            u_each_relative_rms: each_relative_rms(&riccati, &u, m),
            v_relative_rms: relative_rms(&q, &v),
        }
    });
    ExactComparison {
        over,
        u_relative_rms: relative_rms(&control, &u),
        u_each_relative_rms: each_relative_rms(&control, &u, m),
        v_relative_rms: relative_rms(&of(value), &v),
        w_relative_rms: disturbance.map(|d| relative_rms(&of(d), &w)),
        linearised,
    }
}
