//! The networks' pointwise functions, shared by the plain layers and the
//! fused ones: the hidden layers' activation, the output head, SELU's
//! constants.
//!
//! SELU is written without masks or clamps: `selu(z) = lambda (relu(z) +
//! alpha (exp(z - relu(z)) - 1))` never evaluates `exp` of a large `z` (burn's
//! own `selu` does, and its gradient turns NaN there), and its derivative is
//! taken from the output: `selu'(z) = lambda` for `z > 0`, `selu(z) + lambda alpha`
//! otherwise. The sigmoid of the softplus head is `0.5 tanh(z / 2) + 0.5`,
//! exact in f64 on every backend.

use burn::tensor::Tensor;
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

/// SELU's `lambda` and `alpha` (Klambauer et al.), for the plain and the
/// fused paths alike.
pub(crate) const SELU_LAMBDA: f64 = 1.050_700_987_355_480_5;
pub(crate) const SELU_ALPHA: f64 = 1.673_263_242_354_377_3;

/// Hidden-layer activations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Activation {
    /// Scaled exponential linear unit (the paper's choice).
    #[default]
    Selu,
    /// Hyperbolic tangent.
    Tanh,
}

/// Output heads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Head {
    /// `log(1 + e^z)`: a positive value (the paper's value head).
    Softplus,
    /// `tanh(z)`: a bounded output (the paper's policy and disturbance heads).
    Tanh,
    /// `z` itself.
    Linear,
}

impl Activation {
    /// Whether `s(-z) = -s(z)`: a network of it with zero biases is odd.
    pub(crate) fn is_odd(self) -> bool {
        self == Activation::Tanh
    }

    /// `s(z)`.
    pub(crate) fn apply(self, z: Tensor<2>) -> Tensor<2> {
        match self {
            Activation::Selu => {
                let positive = relu(z.clone());
                (positive.clone() + ((z - positive).exp() - 1.0) * SELU_ALPHA) * SELU_LAMBDA
            }
            Activation::Tanh => z.tanh(),
        }
    }

    /// `s'(z)` from `z` and `a = s(z)`.
    pub(crate) fn slope(self, z: &Tensor<2>, a: &Tensor<2>) -> Tensor<2> {
        match self {
            Activation::Selu => {
                // 1 for z > 0, else 0; in the tensor's own dtype (a bool's float() is f32).
                let step = relu(z.clone().detach()).sign();
                let negative = a.clone() + SELU_LAMBDA * SELU_ALPHA;
                step.clone() * SELU_LAMBDA + (step.neg() + 1.0) * negative
            }
            Activation::Tanh => a.clone().square().neg() + 1.0,
        }
    }
}

impl Head {
    /// `head(z)`.
    pub(crate) fn value(self, z: Tensor<2>) -> Tensor<2> {
        match self {
            // log(1 + e^z) = relu(z) + log(1 + e^-|z|), finite for any z.
            Head::Softplus => relu(z.clone()) + z.abs().neg().exp().log1p(),
            Head::Tanh => z.tanh(),
            Head::Linear => z,
        }
    }

    /// `head'(z)`, from `y = head(z)` where that is given (tanh's uses it).
    pub(crate) fn slope(self, z: Tensor<2>, y: Option<Tensor<2>>) -> Tensor<2> {
        match self {
            Head::Softplus => (z * 0.5).tanh() * 0.5 + 0.5,
            Head::Tanh => y.unwrap_or_else(|| z.tanh()).square().neg() + 1.0,
            Head::Linear => z.ones_like(),
        }
    }

    /// The name as written in the file.
    pub fn name(self) -> &'static str {
        match self {
            Head::Softplus => "softplus",
            Head::Tanh => "tanh",
            Head::Linear => "linear",
        }
    }
}
