//! The linear plant `xdot = A x + B u + D w` with utility
//! `x'Qx + u'Ru - gamma^2 |w|^2`, all read from the experiment file: the case
//! with an exact answer (the game Riccati equation), so users can check TPI on
//! their own system.

use burn::tensor::Tensor;

use super::{Dims, Labels, OperatingPoint, Plant};
use crate::foundation::compute::Compute;
use serde::{Deserialize, Serialize};

use crate::foundation::validate::{Check, matrix, positive};
use crate::problem::gare::dmatrix;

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

pub(crate) fn validate(p: &LinearPlantConfig) -> Check<Dims> {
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
    cost_weights(&p.q, &p.r, ["plant.Q", "plant.R"])?;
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
/// so that the utility is a cost (checked to a relative 1e-10); `fields`
/// name them in errors.
pub(super) fn cost_weights(q: &[Vec<f64>], r: &[Vec<f64>], fields: [&str; 2]) -> Check {
    for (field, m, definite) in [
        (fields[0], dmatrix(q), false),
        (fields[1], dmatrix(r), true),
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

/// A linear plant with its matrices stored transposed for row-batch products.
pub struct LinearPlant {
    dims: Dims,
    a_t: Tensor<2>,
    b_t: Tensor<2>,
    d_t: Tensor<2>,
    q: Tensor<2>,
    r: Tensor<2>,
    gamma_sq: f64,
    labels: Labels,
    /// The origin, with `Q`, `R`, `gamma`.
    origin: OperatingPoint,
}

impl LinearPlant {
    /// From validated settings; the matrices are uploaded once.
    pub fn new(config: &LinearPlantConfig, compute: &Compute) -> Self {
        let n = config.a.len();
        let m = config.b[0].len();
        let q = config.d[0].len();
        let names = |given: &[String], prefix: &str, k: usize| {
            if given.is_empty() {
                (1..=k).map(|i| format!("{prefix}{i}")).collect()
            } else {
                given.to_vec()
            }
        };
        Self {
            dims: Dims { n, m, q },
            a_t: compute.matrix(&config.a).transpose(),
            b_t: compute.matrix(&config.b).transpose(),
            d_t: compute.matrix(&config.d).transpose(),
            q: compute.matrix(&config.q),
            r: compute.matrix(&config.r),
            gamma_sq: config.gamma * config.gamma,
            origin: OperatingPoint {
                state: vec![0.0; n],
                control: vec![0.0; m],
                q: config.q.clone(),
                r: config.r.clone(),
                gamma: config.gamma,
            },
            labels: Labels::new(
                &names(&config.state_names, "x", n),
                &units(&config.state_units, n),
                &names(&config.control_names, "u", m),
                &units(&config.control_units, m),
            ),
        }
    }
}

/// Given units, or empty strings (unknown).
pub(super) fn units(given: &[String], k: usize) -> Vec<String> {
    if given.is_empty() {
        vec![String::new(); k]
    } else {
        given.to_vec()
    }
}

/// Row-wise quadratic form `z' M z` of a batch `z` `[N, k]`, as `[N, 1]`.
pub(super) fn quadratic_form(z: Tensor<2>, m: &Tensor<2>) -> Tensor<2> {
    (z.clone().matmul(m.clone()) * z).sum_dim(1)
}

impl Plant for LinearPlant {
    fn dims(&self) -> Dims {
        self.dims
    }

    fn dynamics(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> Tensor<2> {
        x.matmul(self.a_t.clone()) + u.matmul(self.b_t.clone()) + w.matmul(self.d_t.clone())
    }

    fn utility(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> Tensor<2> {
        quadratic_form(x, &self.q) + quadratic_form(u, &self.r)
            - w.square().sum_dim(1) * self.gamma_sq
    }

    fn operating_point(&self) -> OperatingPoint {
        self.origin.clone()
    }

    fn labels(&self) -> &Labels {
        &self.labels
    }

    fn input_affine(&self) -> bool {
        true
    }
}
