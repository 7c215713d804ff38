//! Writing an export: each network's layers as named tensors and its
//! description as JSON, then the safetensors file with the metadata.

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::{Dtype, TensorView};
use serde::{Deserialize, Serialize};
use serde_json::{Value as Json, json};

use super::METADATA_KEY;
use crate::approximator::{BlendValues, GreedyConfig, Mlp, Policy, Value, monomials};
use crate::foundation::compute::{Precision, to_vec};
use crate::foundation::error::{Error, Result};
use crate::io::write_atomic;
use crate::problem::plant::{OperatingPoint, PlantConfig};

/// A named tensor on the host.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedTensor {
    /// Name in the file, e.g. `policy.layers.0.weight`.
    pub name: String,
    /// Shape.
    pub shape: Vec<usize>,
    /// Values, row-major.
    pub values: Vec<f64>,
}

/// One network of an export: how to evaluate it and its tensors.
#[derive(Debug, Clone)]
pub struct NetworkExport {
    /// `policy`, `value` or `disturbance`.
    pub role: String,
    /// The network's description (kind, layers, head, scale, outputs).
    pub description: Json,
    /// Its tensors.
    pub tensors: Vec<NamedTensor>,
}

/// What every export says about names, units and definitions.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExportContext {
    /// Experiment name.
    pub experiment: String,
    /// Iterations trained.
    pub iteration: usize,
    /// tpi version.
    pub tpi_version: String,
    /// Precision of the stored tensors.
    pub precision: Precision,
    /// Input (state) names and units, in order.
    pub inputs: Vec<(String, String)>,
    /// Which weights: `"last"` (the trained iterate) or the iterate average,
    /// e.g. `"average of iterations 4001..5000 (tail)"`.
    pub weights: String,
}

fn tensor(name: String, shape: Vec<usize>, values: Vec<f64>) -> NamedTensor {
    NamedTensor {
        name,
        shape,
        values,
    }
}

/// `[{name, unit}, ...]`, the description's inputs and outputs.
pub(crate) fn named(names: &[(String, String)]) -> Json {
    Json::Array(
        names
            .iter()
            .map(|(n, u)| json!({ "name": n, "unit": u }))
            .collect(),
    )
}

fn mlp_export(role: &str, mlp: &Mlp) -> (Json, Vec<NamedTensor>) {
    let (layers, scale, activation, head) = mlp.values();
    let last = layers.len() - 1;
    let mut tensors = Vec::new();
    let mut described = Vec::new();
    for (i, l) in layers.into_iter().enumerate() {
        let name = format!("{role}.layers.{i}");
        described.push(json!({
            "weight": format!("{name}.weight"),
            "bias": format!("{name}.bias"),
            "inputs": l.inputs,
            "outputs": l.outputs,
            "activation": if i == last { Json::Null } else { json!(activation) },
        }));
        tensors.push(tensor(
            format!("{name}.weight"),
            vec![l.inputs, l.outputs],
            l.weight,
        ));
        tensors.push(tensor(format!("{name}.bias"), vec![l.outputs], l.bias));
    }
    let mut description = json!({
        "kind": "mlp",
        "layers": described,
        "head": head,
        "scale": scale,
        "evaluation": "h = x; for each layer in order: z = h @ weight + bias (x a row vector, weight [inputs, outputs]); h = activation(z) for every layer but the last; y = scale * head(z) for the last",
    });
    if let Some(mirror) = mlp.mirror() {
        let (inputs, outputs) = mirror.signs();
        description["mirror"] = json!({
            "inputs": inputs,
            "outputs": outputs,
            "evaluation": "z = (z(x) + outputs * z(inputs * x)) / 2, with z(.) the last layer's output as above, before the head; then y = scale * head(z)",
        });
    }
    if let (Some(anchor), Some((linear, offset))) = (mlp.anchor(), mlp.anchor_terms()) {
        let (n, k) = (anchor.state.len(), anchor.control.len());
        tensors.push(tensor(format!("{role}.anchor.linear"), vec![n, k], linear));
        tensors.push(tensor(format!("{role}.anchor.offset"), vec![k], offset));
        description["anchor"] = json!({
            "gain": anchor.gain.chunks(n).collect::<Vec<_>>(),
            "state": anchor.state,
            "control": anchor.control,
            "linear": format!("{role}.anchor.linear"),
            "offset": format!("{role}.anchor.offset"),
            "evaluation": "z = z(x) + (x - state) @ linear + offset, with z(x) the last layer's output as above (after the mirror), before the head; then y = scale * head(z). linear and offset hold (u_e + gain (x - x_e)) / scale less the network's value and slope at x_e, so y = sat(control + gain (x - state)) in value and slope at state",
        });
    }
    (description, tensors)
}

/// Describe a control or disturbance policy.
pub fn policy_export(role: &str, policy: &Policy, outputs: &[(String, String)]) -> NetworkExport {
    let (mut description, tensors) = match policy {
        Policy::Linear(map) => {
            let gains = to_vec(map.weight.val());
            let [n, k] = map.weight.val().dims();
            (
                json!({ "kind": "linear", "weight": format!("{role}.weight"), "evaluation": "y = x @ weight (x a row vector, weight [inputs, outputs])" }),
                vec![tensor(format!("{role}.weight"), vec![n, k], gains)],
            )
        }
        Policy::Mlp(mlp) => mlp_export(role, mlp),
    };
    description["outputs"] = named(outputs);
    NetworkExport {
        role: role.to_string(),
        description,
        tensors,
    }
}

/// Describe the greedy law of the value (the `value` entry beside it) on
/// `plant`'s model: the law's constants and the plant, from which `B(x)` comes
/// (docs/design.md, "The greedy law"; docs/export.md has a reader).
pub fn greedy_export(
    config: &GreedyConfig,
    plant: &PlantConfig,
    point: &OperatingPoint,
    outputs: &[(String, String)],
) -> NetworkExport {
    let mut description = json!({
        "kind": "greedy",
        "value": "value",
        "R": point.r,
        "control": point.control,
        "bound": config.bound,
        "saturation": config.saturation.name(),
        "input": config.input,
        "newton_steps": config.newton_steps,
        "plant": plant,
        "evaluation": "u = sat(control - R^-1 B' dV/dx / 2), B = dF/du of `plant` (constant in u) at x (`input` = state) or at the operating point (`operating-point`), dV/dx of the `value` network; sat: clip to +-bound, or bound * tanh(v / bound); for a plant not affine in u with `input` = state, B at `control` and then `newton_steps` sweeps of projected Newton steps on H per control (docs/export.md)",
    });
    description["outputs"] = named(outputs);
    NetworkExport {
        role: "policy".into(),
        description,
        tensors: Vec::new(),
    }
}

/// A blended value's constants: its kind, `P`, `x_e`, `c` and `q0` (`M`
/// is the caller's: a tensor's name, or inline).
pub fn blend_description(values: &BlendValues) -> Json {
    let n = values.state.len();
    json!({
        "kind": "blend",
        "P": values.p.chunks(n).collect::<Vec<_>>(),
        "state": values.state,
        "scale": values.scale,
        "width": values.width,
    })
}

/// Describe the value approximator.
pub fn value_export(value: &Value) -> NetworkExport {
    let (mut description, tensors) = match value {
        Value::Quadratic(q) => {
            let omega = to_vec(q.omega.val());
            let n = (((8 * omega.len() + 1) as f64).sqrt() as usize - 1) / 2;
            (
                json!({
                    "kind": "quadratic",
                    "omega": "value.omega",
                    "monomials": monomials(n),
                    "evaluation": "V = sum over k of omega[k] * x[i_k] * x[j_k], (i_k, j_k) = monomials[k]",
                }),
                vec![tensor("value.omega".into(), vec![omega.len()], omega)],
            )
        }
        Value::Mlp(mlp) => mlp_export("value", mlp),
        Value::Blend(blend) => {
            let values = blend.values();
            let n = values.state.len();
            let mut description = blend_description(&values);
            description["M"] = json!("value.M");
            description["evaluation"] = json!(
                "V = scale * q + s * (m - scale * q), q = (x - state) @ P @ (x - state), m = (x - state) @ M @ (x - state), s = q / (q + width)"
            );
            (
                description,
                vec![tensor("value.M".into(), vec![n, n], values.m)],
            )
        }
        Value::Prior(prior) => {
            let (mut description, tensors) = mlp_export("value", &prior.network);
            let values = prior.values();
            let n = values.state.len();
            description["prior"] = json!({
                "kind": "riccati",
                "P": values.p.chunks(n).collect::<Vec<_>>(),
                "state": values.state,
                "form": values.form.name(),
                "scale": values.scale,
                "floor": values.floor,
                "evaluation": values.form.evaluation(),
            });
            (description, tensors)
        }
    };
    description["outputs"] = named(&[("V".to_string(), String::new())]);
    NetworkExport {
        role: "value".into(),
        description,
        tensors,
    }
}

/// The metadata document of an export.
pub fn metadata(context: &ExportContext, networks: &[NetworkExport]) -> Json {
    let mut described = serde_json::Map::new();
    for network in networks {
        described.insert(network.role.clone(), network.description.clone());
    }
    json!({
        "format": "tpi-export-1",
        "tpi_version": context.tpi_version,
        "experiment": context.experiment,
        "iteration": context.iteration,
        "weights": context.weights,
        "precision": context.precision,
        "inputs": named(&context.inputs),
        "networks": described,
        "definitions": {
            "selu": "1.0507009873554805 * (z if z > 0 else 1.6732632423543772 * (exp(z) - 1))",
            "tanh": "tanh(z)",
            "softplus": "log(1 + exp(z))",
            "linear": "z",
        },
    })
}

/// Write the safetensors file (and, with `json`, the same as `<stem>.json`).
pub fn write(
    path: &Path,
    context: &ExportContext,
    networks: &[NetworkExport],
    json: bool,
) -> Result<()> {
    let meta = metadata(context, networks);
    let (dtype, width) = match context.precision {
        Precision::F32 => (Dtype::F32, 4),
        Precision::F64 => (Dtype::F64, 8),
    };
    let buffers: Vec<(String, Vec<usize>, Vec<u8>)> = networks
        .iter()
        .flat_map(|n| &n.tensors)
        .map(|t| {
            let bytes = match context.precision {
                Precision::F32 => t
                    .values
                    .iter()
                    .flat_map(|v| (*v as f32).to_le_bytes())
                    .collect(),
                Precision::F64 => t.values.iter().flat_map(|v| v.to_le_bytes()).collect(),
            };
            (t.name.clone(), t.shape.clone(), bytes)
        })
        .collect();
    let views: Vec<(String, TensorView)> = buffers
        .iter()
        .map(|(name, shape, bytes)| {
            debug_assert_eq!(bytes.len(), shape.iter().product::<usize>() * width);
            (
                name.clone(),
                TensorView::new(dtype, shape.clone(), bytes).expect("shape matches the data"),
            )
        })
        .collect();
    let header = HashMap::from([(METADATA_KEY.to_string(), meta.to_string())]);
    let bytes = safetensors::serialize(views, Some(header)).map_err(|e| Error::io(path, e))?;
    write_atomic(path, &bytes)?;
    if json {
        let mut document = meta;
        let mut weights = serde_json::Map::new();
        for t in networks.iter().flat_map(|n| &n.tensors) {
            weights.insert(
                t.name.clone(),
                json!({ "shape": t.shape, "values": t.values }),
            );
        }
        document["tensors"] = Json::Object(weights);
        let text = serde_json::to_string_pretty(&document).expect("JSON serialises");
        write_atomic(&path.with_extension("json"), text.as_bytes())?;
    }
    Ok(())
}
