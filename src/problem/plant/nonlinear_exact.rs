//! A nonlinear game with a known answer, built by the converse HJI
//! construction (docs/design.md, "`nonlinear-exact`"): `x1' = -x1 + x2`,
//! `x2' = -x1/2 - (x2/2)(1 + gamma^-2 - c^2) + c u + w`, `c = cos(2 x1) + 2`,
//! utility `x1^2 + x2^2 + u^2 - gamma^2 w^2`. Its value is
//! `V* = x1^2/2 + x2^2` with `u* = -c x2`, `w* = x2 / gamma^2` (`H* = 0`
//! everywhere); its open loop is unstable at the origin, so zero control is
//! not admissible.

use burn::tensor::Tensor;

use super::{Dims, Labels, OperatingPoint, Plant};
use serde::{Deserialize, Serialize};

use crate::foundation::validate::{Check, positive};

/// `x1' = -x1 + x2`, `x2' = -x1/2 - (x2/2)(1 + gamma^-2 - c^2) + c u + w`,
/// `c = cos(2 x1) + 2`, utility `x1^2 + x2^2 + u^2 - gamma^2 w^2`: its exact
/// solution is `V* = x1^2/2 + x2^2`, `u* = -c x2`, `w* = x2 / gamma^2`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NonlinearExactConfig {
    /// Disturbance attenuation level (the construction holds for any gamma > 0).
    pub gamma: f64,
}

/// Check the settings; the plant's dimensions.
pub(crate) fn validate(p: &NonlinearExactConfig) -> Check<Dims> {
    positive("plant.gamma", p.gamma)?;
    Ok(NONLINEAR_EXACT_DIMS)
}

/// States, controls, disturbances.
pub const NONLINEAR_EXACT_DIMS: Dims = Dims { n: 2, m: 1, q: 1 };

/// The plant with its attenuation level.
pub struct NonlinearExactPlant {
    gamma: f64,
    labels: Labels,
}

impl NonlinearExactPlant {
    /// From validated settings.
    pub fn new(config: &NonlinearExactConfig) -> Self {
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        Self {
            gamma: config.gamma,
            labels: Labels::new(
                &names(&["x1", "x2"]),
                &names(&["", ""]),
                &names(&["u"]),
                &names(&[""]),
            ),
        }
    }

    /// The exact solution at a state: `(V*, u*, w*)`.
    pub fn solution(&self, x: [f64; 2]) -> (f64, f64, f64) {
        let c = (2.0 * x[0]).cos() + 2.0;
        (
            0.5 * x[0] * x[0] + x[1] * x[1],
            -c * x[1],
            x[1] / (self.gamma * self.gamma),
        )
    }
}

impl Plant for NonlinearExactPlant {
    fn dims(&self) -> Dims {
        NONLINEAR_EXACT_DIMS
    }

    fn dynamics(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> Tensor<2> {
        let (x1, x2) = (x.clone().narrow(1, 0, 1), x.narrow(1, 1, 1));
        let c = (x1.clone() * 2.0).cos() + 2.0;
        let damping = (c.clone().square().neg() + (1.0 + self.gamma.powi(-2))) * 0.5;
        let dx1 = x2.clone() - x1.clone();
        let dx2 = x1 * -0.5 - x2 * damping + c * u + w;
        Tensor::cat(vec![dx1, dx2], 1)
    }

    fn utility(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> Tensor<2> {
        x.square().sum_dim(1) + u.square() - w.square() * (self.gamma * self.gamma)
    }

    fn operating_point(&self) -> OperatingPoint {
        OperatingPoint {
            state: vec![0.0; 2],
            control: vec![0.0],
            q: vec![vec![1.0, 0.0], vec![0.0, 1.0]],
            r: vec![vec![1.0]],
            gamma: self.gamma,
        }
    }

    fn labels(&self) -> &Labels {
        &self.labels
    }

    fn input_affine(&self) -> bool {
        true
    }
}
