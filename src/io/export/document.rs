//! The export's metadata document as types: the `tpi` entry of a
//! safetensors header or an ONNX model, and the `.json` beside a
//! safetensors file (the same document with its tensors). One type writes
//! it and reads it back, so the reader names fields, not keys, and a
//! malformed file is refused by serde with the field it lacks
//! (docs/export.md describes the keys for other readers).

use std::collections::BTreeMap;

use crate::approximator::{Activation, Head, InputMatrix, Saturation, default_newton_steps};
use crate::foundation::compute::Precision;
use crate::problem::plant::PlantConfig;
use serde::{Deserialize, Serialize};

/// A name and its unit: an input (state) or an output column.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Named {
    /// The name, e.g. `v_x`.
    pub name: String,
    /// Its unit, e.g. `m/s` (empty where none).
    pub unit: String,
}

/// `(name, unit)` pairs as [`Named`] entries.
pub(crate) fn named(names: &[(String, String)]) -> Vec<Named> {
    names
        .iter()
        .map(|(name, unit)| Named {
            name: name.clone(),
            unit: unit.clone(),
        })
        .collect()
}

/// [`Named`] entries as `(name, unit)` pairs.
pub(crate) fn pairs(list: Vec<Named>) -> Vec<(String, String)> {
    list.into_iter().map(|n| (n.name, n.unit)).collect()
}

/// The metadata document of an export.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExportDocument {
    /// `tpi-export-1`.
    #[serde(default)]
    pub format: String,
    /// The tpi that wrote it.
    #[serde(default)]
    pub tpi_version: String,
    /// The experiment's name.
    #[serde(default)]
    pub experiment: String,
    /// Iterations trained.
    #[serde(default)]
    pub iteration: usize,
    /// Which weights (`last`, `best`, an average).
    #[serde(default)]
    pub weights: String,
    /// The precision of the stored tensors.
    pub precision: Precision,
    /// The input (state) names and units, in order.
    pub inputs: Vec<Named>,
    /// The networks, by role.
    pub networks: Networks,
    /// The activations and heads the descriptions name, as formulas.
    #[serde(default)]
    pub definitions: Definitions,
    /// The tensors by name, in the `.json` file only (the safetensors file
    /// and the ONNX model hold them as tensors).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tensors: Option<BTreeMap<String, TensorValues>>,
}

/// A tensor in the `.json` file.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TensorValues {
    /// Its shape.
    pub shape: Vec<usize>,
    /// Its values, row-major.
    pub values: Vec<f64>,
}

/// An export's networks by role; each is there when exported.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Networks {
    /// The control policy: a network, or the greedy law of `value`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy: Option<Network>,
    /// The value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<Network>,
    /// The disturbance policy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disturbance: Option<Network>,
}

/// The formulas of the activations and heads.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Definitions {
    /// SELU with its constants.
    pub selu: String,
    /// `tanh`.
    pub tanh: String,
    /// `softplus`.
    pub softplus: String,
    /// The identity.
    pub linear: String,
}

impl Default for Definitions {
    /// The definitions tpi writes.
    fn default() -> Self {
        Self {
            selu: "1.0507009873554805 * (z if z > 0 else 1.6732632423543772 * (exp(z) - 1))".into(),
            tanh: "tanh(z)".into(),
            softplus: "log(1 + exp(z))".into(),
            linear: "z".into(),
        }
    }
}

/// One network's description: its kind and its output columns.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Network {
    /// How to evaluate it.
    #[serde(flatten)]
    pub kind: NetworkKind,
    /// The output names and units.
    pub outputs: Vec<Named>,
}

/// How a network is evaluated, by `kind`; each says it in `evaluation`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum NetworkKind {
    /// `y = x @ weight`.
    Linear {
        /// The tensor `[inputs, outputs]`.
        weight: String,
        /// The formula.
        #[serde(default)]
        evaluation: String,
    },
    /// Layers, a head and a scale; a mirror, an anchor or a prior.
    Mlp(MlpEntry),
    /// The greedy law of the `value` network on a plant.
    Greedy(GreedyEntry),
    /// `V = sum omega[k] x[i_k] x[j_k]`.
    Quadratic {
        /// The tensor of the weights.
        omega: String,
        /// `(i_k, j_k)` per weight.
        monomials: Vec<(usize, usize)>,
        /// The formula.
        #[serde(default)]
        evaluation: String,
    },
    /// The blended value.
    Blend(BlendEntry),
}

/// A network of layers.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MlpEntry {
    /// The layers in order.
    pub layers: Vec<LayerEntry>,
    /// The head on the last layer.
    pub head: Head,
    /// The output scale, one per output.
    pub scale: Vec<f64>,
    /// The formula.
    #[serde(default)]
    pub evaluation: String,
    /// The plant's symmetry, where the network keeps it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mirror: Option<MirrorEntry>,
    /// The linear law the network is anchored at.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub anchor: Option<AnchorEntry>,
    /// A value's Riccati prior.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior: Option<PriorEntry>,
}

/// One layer: `z = h @ weight + bias`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LayerEntry {
    /// The weight tensor `[inputs, outputs]`.
    pub weight: String,
    /// The bias tensor `[outputs]`.
    pub bias: String,
    /// Its inputs.
    pub inputs: usize,
    /// Its outputs.
    pub outputs: usize,
    /// The activation (`null` for the last layer).
    pub activation: Option<Activation>,
}

/// A mirror's signs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MirrorEntry {
    /// One sign per input.
    pub inputs: Vec<f64>,
    /// One sign per output.
    pub outputs: Vec<f64>,
    /// The formula.
    #[serde(default)]
    pub evaluation: String,
}

/// An anchored network's law and its two tensors.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AnchorEntry {
    /// `K`, one row per output.
    pub gain: Vec<Vec<f64>>,
    /// `x_e`.
    pub state: Vec<f64>,
    /// `u_e`.
    pub control: Vec<f64>,
    /// The tensor `[inputs, outputs]` of the law's linear term.
    pub linear: String,
    /// The tensor `[outputs]` of its offset.
    pub offset: String,
    /// The formula.
    #[serde(default)]
    pub evaluation: String,
}

/// A value network's Riccati prior, `V = q g(s)`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PriorEntry {
    /// `riccati`.
    #[serde(default)]
    pub kind: String,
    /// `P`, one row per state.
    #[serde(rename = "P")]
    pub p: Vec<Vec<f64>>,
    /// `x_e`.
    pub state: Vec<f64>,
    /// The form `g` (`PriorForm::name`).
    pub form: String,
    /// `c`.
    pub scale: f64,
    /// The unit form's floor.
    pub floor: f64,
    /// The formula.
    #[serde(default)]
    pub evaluation: String,
}

/// The greedy law's constants and its plant.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GreedyEntry {
    /// The role of its value network, `value`.
    pub value: String,
    /// `R`.
    #[serde(rename = "R")]
    pub r: Vec<Vec<f64>>,
    /// `u_e`.
    pub control: Vec<f64>,
    /// `|u_i| <= bound_i` (`null`: unbounded).
    pub bound: Option<Vec<f64>>,
    /// How the bound is met.
    pub saturation: Saturation,
    /// Where `B` is read.
    pub input: InputMatrix,
    /// Sweeps of Newton steps (absent from exports written before them).
    #[serde(default = "default_newton_steps")]
    pub newton_steps: usize,
    /// The experiment's `[plant]`, from which `B(x)` comes.
    pub plant: PlantConfig,
    /// The formula.
    #[serde(default)]
    pub evaluation: String,
}

/// A blended value's constants and its tensor `M`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BlendEntry {
    /// `P`, one row per state.
    #[serde(rename = "P")]
    pub p: Vec<Vec<f64>>,
    /// `x_e`.
    pub state: Vec<f64>,
    /// `c`.
    pub scale: f64,
    /// `q0`.
    pub width: f64,
    /// The tensor `[n, n]`.
    #[serde(rename = "M")]
    pub m: String,
    /// The formula.
    #[serde(default)]
    pub evaluation: String,
}
