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
    /// What the first layer reads (default the state as it is; a value with
    /// a prior reads the prior's coordinates).
    pub input_scale: InputScale,
}

/// The value's network: its layers, its Riccati prior and its integral
/// Bellman residual. Left out, its activation is tanh and, with a prior, its
/// first layer reads the prior's coordinates: with the prior's default form
/// they make the one value that learns every network-valued game with a
/// known answer (docs/design.md, "The default value").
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
    #[serde(default, skip_serializing_if = "Option::is_none")]
    activation: Option<Activation>,
    head: Head,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    scale: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    input_scale: Option<InputScale>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    prior: Option<PriorConfig>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    integral: Option<IntegralConfig>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    anchor: Option<AnchorKind>,
}

/// The value's activation where its file leaves it out: a gradient without
/// SELU's jump in slope at 0 (docs/design.md, "The default value").
pub const VALUE_ACTIVATION: Activation = Activation::Tanh;

impl MlpTable {
    /// The layers, with `activation` and `input_scale` where the file
    /// leaves them out.
    fn layers(&self, activation: Activation, input_scale: InputScale) -> MlpConfig {
        MlpConfig {
            hidden: self.hidden.clone(),
            activation: self.activation.unwrap_or(activation),
            head: self.head,
            scale: self.scale.clone(),
            input_scale: self.input_scale.unwrap_or(input_scale),
        }
    }

    /// The table of `layers`, every setting written out, so that a run
    /// folder's `experiment.toml` reads the same whatever the defaults.
    fn of(layers: MlpConfig) -> Self {
        Self {
            hidden: layers.hidden,
            activation: Some(layers.activation),
            head: layers.head,
            scale: layers.scale,
            input_scale: Some(layers.input_scale),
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
        // The prior's coordinates where there is a prior to read.
        let input = match PriorConfig::settings(table.prior.as_ref()) {
            Some(_) => InputScale::Prior,
            None => InputScale::None,
        };
        Ok(Self {
            layers: table.layers(VALUE_ACTIVATION, input),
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
            layers: table.layers(Activation::default(), InputScale::None),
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
