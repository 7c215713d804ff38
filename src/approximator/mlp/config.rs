//! A network's settings as written (`kind = "mlp"`): the layers every
//! network has, and what only the value (its prior, its integral residual)
//! or only a policy (its anchor) takes. The two are separate types, so a
//! value with an anchor or a policy with a prior cannot be held; the file's
//! one table reaches them through [`MlpTable`], which refuses the other
//! role's fields by name.

use serde::{Deserialize, Serialize};

use super::InputScale;
use crate::approximator::integral::IntegralConfig;
use crate::approximator::{Activation, Head, PriorConfig};
use crate::foundation::validate::Check;

/// A fully connected network's layers: hidden widths, their activation, an
/// output head and a fixed per-output scale after it.
#[derive(Debug, Clone, PartialEq)]
pub struct MlpConfig {
    /// Widths of the hidden layers (paper: `[256, 256, 256]`).
    pub hidden: Vec<usize>,
    /// Activation of every hidden layer.
    pub activation: Activation,
    /// Output head.
    pub head: Head,
    /// Per-output scale after the head (default 1 for every output).
    pub scale: Option<Vec<f64>>,
    /// What the first layer reads (default the state as it is).
    pub input_scale: InputScale,
}

/// The value's network: its layers, its Riccati prior and its integral
/// Bellman residual.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "MlpTable", into = "MlpTable")]
pub struct ValueMlpConfig {
    /// The layers.
    pub layers: MlpConfig,
    /// The Riccati prior (default `riccati`).
    pub prior: Option<PriorConfig>,
    /// The integral Bellman residual (default off).
    pub integral: Option<IntegralConfig>,
}

/// A policy's (control or disturbance) network: its layers and the linear
/// law it is anchored at.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "MlpTable", into = "MlpTable")]
pub struct PolicyMlpConfig {
    /// The layers.
    pub layers: MlpConfig,
    /// The linear law the network is anchored at (default none, the
    /// paper's network).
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

/// An `mlp` table as the file writes it, for either role.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MlpTable {
    hidden: Vec<usize>,
    #[serde(default)]
    activation: Activation,
    head: Head,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    scale: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "InputScale::is_none")]
    input_scale: InputScale,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    prior: Option<PriorConfig>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    integral: Option<IntegralConfig>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    anchor: Option<AnchorKind>,
}

impl MlpTable {
    fn layers(&self) -> MlpConfig {
        MlpConfig {
            hidden: self.hidden.clone(),
            activation: self.activation,
            head: self.head,
            scale: self.scale.clone(),
            input_scale: self.input_scale,
        }
    }

    fn of(layers: MlpConfig) -> Self {
        Self {
            hidden: layers.hidden,
            activation: layers.activation,
            head: layers.head,
            scale: layers.scale,
            input_scale: layers.input_scale,
            prior: None,
            integral: None,
            anchor: None,
        }
    }
}

impl TryFrom<MlpTable> for ValueMlpConfig {
    type Error = String;
    fn try_from(table: MlpTable) -> Result<Self, String> {
        if table.anchor.is_some() {
            return Err(
                "`anchor` belongs to the policies, not the value (the value's is `[value.prior]`)"
                    .into(),
            );
        }
        Ok(Self {
            layers: table.layers(),
            prior: table.prior,
            integral: table.integral,
        })
    }
}

impl From<ValueMlpConfig> for MlpTable {
    fn from(value: ValueMlpConfig) -> Self {
        Self {
            prior: value.prior,
            integral: value.integral,
            ..Self::of(value.layers)
        }
    }
}

impl TryFrom<MlpTable> for PolicyMlpConfig {
    type Error = String;
    fn try_from(table: MlpTable) -> Result<Self, String> {
        let refused = |field: &str| {
            format!("`{field}` belongs to the value, not a policy (`[value.{field}]`)")
        };
        if table.prior.is_some() {
            return Err(refused("prior"));
        }
        if table.integral.is_some() {
            return Err(refused("integral"));
        }
        Ok(Self {
            layers: table.layers(),
            anchor: table.anchor,
        })
    }
}

impl From<PolicyMlpConfig> for MlpTable {
    fn from(policy: PolicyMlpConfig) -> Self {
        Self {
            anchor: policy.anchor,
            ..Self::of(policy.layers)
        }
    }
}

impl MlpConfig {
    /// Check the layers of the `role` network with `outputs` outputs (`what`
    /// says what they are).
    pub(crate) fn validate(&self, role: &str, outputs: usize, what: &str) -> Check {
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err((
                format!("{role}.hidden"),
                format!(
                    "expected one or more positive layer widths, got {:?}",
                    self.hidden
                ),
            ));
        }
        if let Some(scale) = &self.scale {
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
}
