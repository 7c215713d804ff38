//! The control laws that are not a network as ONNX graphs, each as the
//! library's law (`src/iteration/closed_loop/law.rs`) computes it: the linear
//! feedback `u = sat(u_e + K (x - x_e))`, a formula law, and the greedy law
//! `u = sat(u_e - R^-1 B(x)' dV/dx / 2)` of a value.

use crate::approximator::{GreedyConfig, InputMatrix, Saturation, Value};
use crate::foundation::compute::Precision;
use crate::foundation::error::Result;
use crate::iteration::closed_loop::LinearFeedback;
use crate::problem::plant::{FormulaLaw, OperatingPoint, PlantConfig};

use super::approximator::value_gradient;
use super::formula::{Column, lower};
use super::graph::Graph;
use super::plant::{fixed_directions, input_directions};

/// `s tanh(v / s)` with `s` `[m]`.
fn soft_saturation(g: &mut Graph, v: &str, s: &str) -> String {
    let ratio = g.div(v, s);
    let t = g.unary("Tanh", &ratio);
    g.mul(&t, s)
}

/// `u = sat(u_e + (x - x_e) K')`, `sat(v) = s tanh(v / s)` where the
/// feedback saturates.
pub fn riccati(g: &mut Graph, feedback: &LinearFeedback, x: &str) -> String {
    let (m, n) = feedback.gain.shape();
    // nalgebra stores K column by column: that is K' [n, m] row by row.
    let k_t = g.constant("riccati.gain_t", feedback.gain.as_slice(), &[n, m]);
    let x_e = g.constant("riccati.state", &feedback.state, &[1, n]);
    let u_e = g.constant("riccati.control", &feedback.control, &[1, m]);
    let e = g.sub(x, &x_e);
    let product = g.matmul(&e, &k_t);
    let v = g.add(&product, &u_e);
    match &feedback.saturation {
        Some(s) => {
            let s = g.constant("riccati.saturation", s, &[m]);
            soft_saturation(g, &v, &s)
        }
        None => v,
    }
}

/// The formula law's controls side by side, `[batch, m]`.
pub fn formula(g: &mut Graph, law: &FormulaLaw, x: &str) -> String {
    let (tape, roots) = law.tape();
    let columns: Vec<String> = lower(g, tape, roots, x)
        .iter()
        .map(|c| c.full(g, x))
        .collect();
    g.concat_columns(&columns)
}

/// The greedy law of `value` on `plant`'s model, as
/// `crate::approximator::Greedy` computes it: `b_j = B_j' dV/dx` (`B(x)`,
/// or the constant `B(x_e)` with `input = "operating-point"`), `v = u_e + b
/// G` with `G = -R^-1 / 2`, then the bound (a clip, or `s tanh(v / s)`); an
/// error where the plant's `B(x)` cannot be written.
pub fn greedy(
    g: &mut Graph,
    config: &GreedyConfig,
    (plant, precision): (&PlantConfig, Precision),
    point: &OperatingPoint,
    value: &Value,
    x: &str,
) -> Result<String> {
    let n = point.state.len();
    let m = point.control.len();
    let directions = match config.input {
        InputMatrix::State => input_directions(g, plant, x)?,
        InputMatrix::OperatingPoint => fixed_directions(config, plant, precision)?,
    };
    let lambda = value_gradient(g, value, x, n);
    let costates: Vec<String> = (0..n).map(|i| g.column(&lambda, i)).collect();
    let columns: Vec<String> = directions
        .iter()
        .map(|column| {
            let terms: Vec<String> = column
                .iter()
                .zip(&costates)
                .filter(|(b, _)| **b != Column::Number(0.0))
                .map(|(b, l)| match b {
                    Column::Number(c) => g.mul_scalar(l, *c),
                    Column::Tensor(t) => g.mul(t, l),
                })
                .collect();
            let mut terms = terms.into_iter();
            match terms.next() {
                Some(first) => terms.fold(first, |sum, t| g.add(&sum, &t)),
                None => g.full_column(x, 0.0),
            }
        })
        .collect();
    let b = g.concat_columns(&columns);
    let r = nalgebra::DMatrix::from_fn(m, m, |i, j| point.r[i][j]);
    let inverse = r.try_inverse().expect("R is positive definite (validated)");
    let gain: Vec<f64> = (0..m * m)
        .map(|ij| -0.5 * inverse[(ij / m, ij % m)])
        .collect();
    let gain = g.constant("greedy.gain", &gain, &[m, m]);
    let u_e = g.constant("greedy.control", &point.control, &[1, m]);
    let product = g.matmul(&b, &gain);
    let v = g.add(&u_e, &product);
    Ok(match &config.bound {
        None => v,
        Some(bound) => {
            let upper = g.constant("greedy.bound", bound, &[m]);
            match config.saturation {
                Saturation::Tanh => soft_saturation(g, &v, &upper),
                Saturation::Clip => {
                    let negated: Vec<f64> = bound.iter().map(|b| -b).collect();
                    let lower = g.constant("greedy.lower", &negated, &[m]);
                    let floor = g.op("Max", &[&v, &lower]);
                    g.op("Min", &[&floor, &upper])
                }
            }
        }
    })
}
