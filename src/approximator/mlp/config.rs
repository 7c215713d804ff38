//! A network's settings as written (`kind = "mlp"`), with their checks.

use serde::{Deserialize, Serialize};

use crate::approximator::integral::IntegralConfig;
use crate::approximator::{Activation, Head, PriorConfig};
use crate::foundation::validate::Check;

/// A fully connected network: hidden layers, their activation, an output head
/// and a fixed per-output scale after it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlpConfig {
    /// Widths of the hidden layers (paper: `[256, 256, 256]`).
    pub hidden: Vec<usize>,
    /// Activation of every hidden layer.
    #[serde(default)]
    pub activation: Activation,
    /// Output head.
    pub head: Head,
    /// Per-output scale after the head (default 1 for every output).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<Vec<f64>>,
    /// The value's Riccati prior (value networks only; default `riccati`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior: Option<PriorConfig>,
    /// The value's integral Bellman residual (value networks only; default off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integral: Option<IntegralConfig>,
    /// The linear law a policy network is anchored at (policies only;
    /// default none, the paper's network).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub anchor: Option<AnchorKind>,
}

/// What a policy network is anchored at (docs/design.md, "A policy network
/// anchored at a linear law").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AnchorKind {
    /// The greedy law of the value's Riccati prior linearised at `x_e`:
    /// `u = sat(u_e - R^-1 B' c P e)`, `w = sat(gamma^-2 D' c P e)` (with no
    /// prior, `c = 1` and the game's `P`: the saddle pair `theta*`, `eta*`).
    Riccati,
}

pub(crate) fn validate(role: &str, mlp: &MlpConfig, outputs: usize, what: &str) -> Check {
    if mlp.hidden.is_empty() || mlp.hidden.contains(&0) {
        return Err((
            format!("{role}.hidden"),
            format!(
                "expected one or more positive layer widths, got {:?}",
                mlp.hidden
            ),
        ));
    }
    if let Some(scale) = &mlp.scale {
        if scale.len() != outputs {
            return Err((
                format!("{role}.scale"),
                format!("expected {outputs} values ({what}), got {}", scale.len()),
            ));
        }
        if scale.iter().any(|s| !s.is_finite() || *s == 0.0) {
            return Err((
                format!("{role}.scale"),
                "expected finite non-zero scales".into(),
            ));
        }
    }
    Ok(())
}
