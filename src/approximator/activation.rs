//! The networks' pointwise functions, shared by the plain layers and the
//! fused ones: the hidden layers' activation, the output head, SELU's
//! constants.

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

impl Head {
    /// The name as written in the file.
    pub fn name(self) -> &'static str {
        match self {
            Head::Softplus => "softplus",
            Head::Tanh => "tanh",
            Head::Linear => "linear",
        }
    }
}
