//! The linear plant `xdot = A x + B u + D w` with utility
//! `x'Qx + u'Ru - gamma^2 |w|^2`, all read from the experiment file: the case
//! with an exact answer (the game Riccati equation), so users can check TPI on
//! their own system.

use burn::tensor::Tensor;

use super::{Dims, Labels, OperatingPoint, Plant};
use crate::compute::Compute;
use crate::experiment::LinearPlantConfig;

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
fn units(given: &[String], k: usize) -> Vec<String> {
    if given.is_empty() {
        vec![String::new(); k]
    } else {
        given.to_vec()
    }
}

/// Row-wise quadratic form `z' M z` of a batch `z` `[N, k]`, as `[N, 1]`.
fn quadratic_form(z: Tensor<2>, m: &Tensor<2>) -> Tensor<2> {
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
}
