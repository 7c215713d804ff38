//! The ONNX model's own descriptions as types: its `law` metadata (how the
//! graph was built: a network's kind and constants, the Riccati
//! controller's gain, a formula law's text) and its `operating_point`.
//! One type writes each and reads it back (`tpi act` on a model of the
//! Riccati controller or a formula); a trained law's model carries the
//! export document beside them ([`crate::io::export::ExportDocument`]).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::approximator::{Activation, Head, InputMatrix, Saturation};

/// The law a model computes, by `kind`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum LawDescription {
    /// A linear policy.
    Linear,
    /// A quadratic value.
    Quadratic,
    /// A network: layers, head, scale, mirror, anchor, a value's prior.
    Mlp(MlpSummary),
    /// A blended value.
    Blend(BlendSummary),
    /// The greedy law of a value.
    Greedy(GreedySummary),
    /// The linearisation's game controller.
    Riccati(RiccatiSummary),
    /// A law written as formulas.
    Formula(FormulaSummary),
}

/// A network's shape and constants (its weights are the initializers).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MlpSummary {
    /// The hidden layers' widths.
    pub hidden: Vec<usize>,
    /// The hidden layers' activation.
    pub activation: Activation,
    /// The head.
    pub head: Head,
    /// The output scale.
    pub scale: Vec<f64>,
    /// The mirror's signs (`null`: none).
    pub mirror: Option<Signs>,
    /// The linear law the network is anchored at (`null`: none).
    pub anchor: Option<AnchorSummary>,
    /// A value's Riccati prior.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior: Option<PriorSummary>,
}

/// A mirror's input and output signs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Signs {
    /// One per input.
    pub inputs: Vec<f64>,
    /// One per output.
    pub outputs: Vec<f64>,
}

/// An anchored network's law.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AnchorSummary {
    /// `K`, one row per output.
    pub gain: Vec<Vec<f64>>,
    /// `x_e`.
    pub state: Vec<f64>,
    /// `u_e`.
    pub control: Vec<f64>,
}

/// A value's Riccati prior.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PriorSummary {
    /// The form's name.
    pub form: String,
    /// `c`.
    pub scale: f64,
    /// The unit form's floor.
    pub floor: f64,
    /// `P`, one row per state.
    #[serde(rename = "P")]
    pub p: Vec<Vec<f64>>,
    /// `x_e`.
    pub state: Vec<f64>,
}

/// A blended value's constants, `M` inline.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BlendSummary {
    /// `P`, one row per state.
    #[serde(rename = "P")]
    pub p: Vec<Vec<f64>>,
    /// `x_e`.
    pub state: Vec<f64>,
    /// `c`.
    pub scale: f64,
    /// `q0`.
    pub width: f64,
    /// `M`, one row per state.
    #[serde(rename = "M")]
    pub m: Vec<Vec<f64>>,
}

/// The greedy law's constants, its plant's kind and its value.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GreedySummary {
    /// The formula.
    pub evaluation: String,
    /// `R`.
    #[serde(rename = "R")]
    pub r: Vec<Vec<f64>>,
    /// `u_e`.
    pub control: Vec<f64>,
    /// The bound (`null`: unbounded).
    pub bound: Option<Vec<f64>>,
    /// How the bound is met.
    pub saturation: Saturation,
    /// Where `B` is read.
    pub input: InputMatrix,
    /// The plant's kind as written in `[plant]`.
    pub plant: String,
    /// The value's description.
    pub value: Box<LawDescription>,
}

/// `u = sat(u_e + K (x - x_e))`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RiccatiSummary {
    /// The formula.
    #[serde(default)]
    pub evaluation: String,
    /// `K`, one row per control.
    #[serde(rename = "K")]
    pub k: Vec<Vec<f64>>,
    /// `x_e`.
    pub state: Vec<f64>,
    /// `u_e`.
    pub control: Vec<f64>,
    /// The saturation levels (`null`: none).
    pub saturation: Option<Vec<f64>>,
}

/// A formula law: its text as given to `--controller` and its parameters.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FormulaSummary {
    /// The formulas, one per control, separated by `;`.
    pub formulas: String,
    /// The experiment's parameters the formulas name.
    #[serde(default)]
    pub parameters: BTreeMap<String, f64>,
}

/// The plant's operating point `(x_e, u_e)`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct OperatingPointSummary {
    /// `x_e`.
    pub state: Vec<f64>,
    /// `u_e`.
    pub control: Vec<f64>,
}
