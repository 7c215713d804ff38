//! The trained networks against a known nonlinear answer (`nonlinear-exact`):
//! relative RMS errors of `u`, `w` and `V` on a grid, the way the aircraft's
//! gains are held against the Riccati solution.

use serde::Serialize;

use crate::approximator::{Approximator, Policy, Value};
use crate::compute::{Compute, to_vec};
use crate::plant::NonlinearExactPlant;

/// Points per axis of the grid over `[-1, 1]^2`.
pub const GRID: usize = 41;

/// Relative RMS errors `sqrt(sum (a - a*)^2 / sum a*^2)` on the grid.
#[derive(Debug, Clone, Serialize)]
pub struct ExactComparison {
    /// Points per axis of the grid over `[-1, 1]^2`.
    pub grid: usize,
    /// Of the control against `u* = -(cos(2 x1) + 2) x2`.
    pub u_relative_rms: f64,
    /// Of the value against `V* = x1^2/2 + x2^2`.
    pub v_relative_rms: f64,
    /// Of the disturbance against `w* = x2 / gamma^2` (TPI only).
    pub w_relative_rms: Option<f64>,
}

fn relative_rms(a: &[f64], exact: &[f64]) -> f64 {
    let error: f64 = a.iter().zip(exact).map(|(x, y)| (x - y) * (x - y)).sum();
    let norm: f64 = exact.iter().map(|y| y * y).sum();
    (error / norm).sqrt()
}

/// Compare on the grid.
pub fn compare(
    plant: &NonlinearExactPlant,
    value: &Value,
    policy: &Policy,
    disturbance: Option<&Policy>,
    compute: &Compute,
) -> ExactComparison {
    let axis: Vec<f64> = (0..GRID)
        .map(|i| -1.0 + 2.0 * i as f64 / (GRID - 1) as f64)
        .collect();
    let points: Vec<[f64; 2]> = axis
        .iter()
        .flat_map(|&x1| axis.iter().map(move |&x2| [x1, x2]))
        .collect();
    let x = compute.tensor(points.concat(), points.len(), 2);
    let exact: Vec<(f64, f64, f64)> = points.iter().map(|&p| plant.solution(p)).collect();
    let column = |k: usize| -> Vec<f64> { exact.iter().map(|&(v, u, w)| [v, u, w][k]).collect() };
    let of = |f: &dyn Approximator| to_vec(f.forward(x.clone()));
    ExactComparison {
        grid: GRID,
        u_relative_rms: relative_rms(&of(policy), &column(1)),
        v_relative_rms: relative_rms(&of(value), &column(0)),
        w_relative_rms: disturbance.map(|d| relative_rms(&of(d), &column(2))),
    }
}
