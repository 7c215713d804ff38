//! For a linear plant with linear policies the exact answer is known: the
//! stabilising solution of the game algebraic Riccati equation (paper eq. 19).
//! This compares the trained gains with it.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::foundation::json::nan_if_null;

use crate::foundation::error::{Error, Result};
use crate::problem::gare::{self, GareSolution, dmatrix};
use crate::problem::plant::{LinearPlantConfig, Linearisation};

/// Trained gains beside the exact ones, both row-major `K` (`u = K x`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RiccatiComparison {
    /// Trained control gains theta.
    #[serde(deserialize_with = "nan_if_null")]
    pub theta: Vec<f64>,
    /// Exact control gains `theta* = -R^-1 B'P`.
    #[serde(deserialize_with = "nan_if_null")]
    pub theta_star: Vec<f64>,
    /// `|theta - theta*| / |theta*|` (Euclidean).
    #[serde(deserialize_with = "nan_if_null")]
    pub theta_rel_error: f64,
    /// Trained disturbance gains eta.
    #[serde(deserialize_with = "nan_if_null")]
    pub eta: Vec<f64>,
    /// Exact disturbance gains `eta* = gamma^-2 D'P`.
    #[serde(deserialize_with = "nan_if_null")]
    pub eta_star: Vec<f64>,
    /// `|eta - eta*| / |eta*|`.
    #[serde(deserialize_with = "nan_if_null")]
    pub eta_rel_error: f64,
}

/// Solve the GARE of a linear plant; no stabilising solution is an input error.
pub fn solve_gare(plant: &LinearPlantConfig) -> Result<GareSolution> {
    let [a, b, d, q, r] = [&plant.a, &plant.b, &plant.d, &plant.q, &plant.r].map(|m| dmatrix(m));
    gare::solve(&a, &b, &d, &q, &r, plant.gamma).map_err(|e| {
        let hint = raise_gamma([&a, &b, &d, &q, &r], plant.gamma);
        Error::input(format!("game Riccati equation: {e}{hint}"))
    })
}

/// [`raise_gamma`] for a plant's linearisation.
pub fn raise_gamma_of(linearisation: &Linearisation) -> String {
    let (q, r) = (
        dmatrix(&linearisation.point.q),
        dmatrix(&linearisation.point.r),
    );
    raise_gamma(
        [&linearisation.a, &linearisation.b, &linearisation.d, &q, &r],
        linearisation.point.gamma,
    )
}

/// `"; raise gamma ... above G"` where a larger `gamma` than `gamma` has
/// a stabilising solution (a failure for another reason gets nothing).
fn raise_gamma(matrices: [&DMatrix<f64>; 5], gamma: f64) -> String {
    match smallest_gamma(matrices, gamma) {
        Some(bound) if bound > gamma => format!(
            "; raise gamma (the plant's `gamma`, or --gamma) above {bound:.4} (the smallest that has one, to 0.1%)"
        ),
        _ => String::new(),
    }
}

/// The smallest `gamma` (to 0.1%) above `from` at which the GARE has a
/// stabilising solution, for an error that says how far to raise it;
/// `None` where there is none below `from * 2^40` (the pair is not
/// stabilisable, say).
fn smallest_gamma([a, b, d, q, r]: [&DMatrix<f64>; 5], from: f64) -> Option<f64> {
    let solves = |gamma: f64| gare::solve(a, b, d, q, r, gamma).is_ok();
    let mut low = from.max(f64::MIN_POSITIVE);
    let mut high = 2.0 * low;
    for _ in 0..40 {
        if solves(high) {
            while high - low > 1e-3 * high {
                let mid = 0.5 * (low + high);
                match solves(mid) {
                    true => high = mid,
                    false => low = mid,
                }
            }
            return Some(high);
        }
        low = high;
        high *= 2.0;
    }
    None
}

/// Row-major entries of a matrix.
pub fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
    m.transpose().iter().copied().collect()
}

/// `|a - b| / |b|` (Euclidean norms).
pub fn relative_error(a: &[f64], b: &[f64]) -> f64 {
    let diff: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
    let norm: f64 = b.iter().map(|y| y * y).sum();
    (diff / norm).sqrt()
}

/// Compare trained gains (row-major `K`) with the GARE's.
pub fn compare_with_gare(
    plant: &LinearPlantConfig,
    theta: &[f64],
    eta: &[f64],
) -> Result<RiccatiComparison> {
    let solution = solve_gare(plant)?;
    let theta_star = row_major(&solution.theta_star);
    let eta_star = row_major(&solution.eta_star);
    Ok(RiccatiComparison {
        theta_rel_error: relative_error(theta, &theta_star),
        eta_rel_error: relative_error(eta, &eta_star),
        theta: theta.to_vec(),
        theta_star,
        eta: eta.to_vec(),
        eta_star,
    })
}
