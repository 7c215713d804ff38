//! Writing an export: each network's layers as named tensors and its
//! description (an [`ExportDocument`]'s entry), then the safetensors file
//! with the metadata.

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::{Dtype, TensorView};

use super::METADATA_KEY;
use super::document::{
    AnchorEntry, BlendEntry, Definitions, ExportDocument, GreedyEntry, LayerEntry, MirrorEntry,
    MlpEntry, Network, NetworkKind, Networks, PriorEntry, TensorValues, named,
};
use crate::approximator::{GreedyConfig, Mlp, Policy, Value, monomials};
use crate::foundation::compute::{Precision, to_vec};
use crate::foundation::error::{Error, Result};
use crate::foundation::json::sorted;
use crate::io::write_atomic;
use crate::iteration::optimizer::Network as Role;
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
    /// Which network it is.
    pub role: Role,
    /// The network's description (kind, layers, head, scale, outputs).
    pub description: Network,
    /// Its tensors.
    pub tensors: Vec<NamedTensor>,
}

/// What every export says about names, units and definitions.
#[derive(Debug, Clone)]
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

fn mlp_export(role: &str, mlp: &Mlp) -> (MlpEntry, Vec<NamedTensor>) {
    let (layers, scale, activation, head) = mlp.values();
    let last = layers.len() - 1;
    let mut tensors = Vec::new();
    let mut described = Vec::new();
    for (i, l) in layers.into_iter().enumerate() {
        let name = format!("{role}.layers.{i}");
        described.push(LayerEntry {
            weight: format!("{name}.weight"),
            bias: format!("{name}.bias"),
            inputs: l.inputs,
            outputs: l.outputs,
            activation: (i != last).then_some(activation),
        });
        tensors.push(tensor(
            format!("{name}.weight"),
            vec![l.inputs, l.outputs],
            l.weight,
        ));
        tensors.push(tensor(format!("{name}.bias"), vec![l.outputs], l.bias));
    }
    let mirror = mlp.mirror().map(|mirror| {
        let (inputs, outputs) = mirror.signs();
        MirrorEntry {
            inputs,
            outputs,
            evaluation: "z = (z(x) + outputs * z(inputs * x)) / 2, with z(.) the last layer's output as above, before the head; then y = scale * head(z)".into(),
        }
    });
    let anchor = match (mlp.anchor(), mlp.anchor_terms()) {
        (Some(anchor), Some((linear, offset))) => {
            let (n, k) = (anchor.state.len(), anchor.control.len());
            tensors.push(tensor(format!("{role}.anchor.linear"), vec![n, k], linear));
            tensors.push(tensor(format!("{role}.anchor.offset"), vec![k], offset));
            Some(AnchorEntry {
                gain: anchor.gain.chunks(n).map(<[f64]>::to_vec).collect(),
                state: anchor.state.clone(),
                control: anchor.control.clone(),
                linear: format!("{role}.anchor.linear"),
                offset: format!("{role}.anchor.offset"),
                evaluation: "z = z(x) + (x - state) @ linear + offset, with z(x) the last layer's output as above (after the mirror), before the head; then y = scale * head(z). linear and offset hold (u_e + gain (x - x_e)) / scale less the network's value and slope at x_e, so y = sat(control + gain (x - state)) in value and slope at state".into(),
            })
        }
        _ => None,
    };
    let entry = MlpEntry {
        layers: described,
        head,
        scale,
        evaluation: "h = x; for each layer in order: z = h @ weight + bias (x a row vector, weight [inputs, outputs]); h = activation(z) for every layer but the last; y = scale * head(z) for the last".into(),
        mirror,
        anchor,
        prior: None,
    };
    (entry, tensors)
}

/// Describe a control or disturbance policy.
pub fn policy_export(role: Role, policy: &Policy, outputs: &[(String, String)]) -> NetworkExport {
    let name = role.name();
    let (kind, tensors) = match policy {
        Policy::Linear(map) => {
            let gains = to_vec(map.weight.val());
            let [n, k] = map.weight.val().dims();
            (
                NetworkKind::Linear {
                    weight: format!("{name}.weight"),
                    evaluation: "y = x @ weight (x a row vector, weight [inputs, outputs])".into(),
                },
                vec![tensor(format!("{name}.weight"), vec![n, k], gains)],
            )
        }
        Policy::Mlp(mlp) => {
            let (entry, tensors) = mlp_export(name, mlp);
            (NetworkKind::Mlp(entry), tensors)
        }
    };
    NetworkExport {
        role,
        description: Network {
            kind,
            outputs: named(outputs),
        },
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
    let entry = GreedyEntry {
        value: "value".into(),
        r: point.r.clone(),
        control: point.control.clone(),
        bound: config.bound.clone(),
        saturation: config.saturation,
        input: config.input,
        newton_steps: config.newton_steps,
        plant: plant.clone(),
        evaluation: "u = sat(control - R^-1 B' dV/dx / 2), B = dF/du of `plant` (constant in u) at x (`input` = state) or at the operating point (`operating-point`), dV/dx of the `value` network; sat: clip to +-bound, or bound * tanh(v / bound); for a plant not affine in u with `input` = state, B at `control` and then `newton_steps` sweeps of projected Newton steps on H per control (docs/export.md)".into(),
    };
    NetworkExport {
        role: Role::Policy,
        description: Network {
            kind: NetworkKind::Greedy(entry),
            outputs: named(outputs),
        },
        tensors: Vec::new(),
    }
}

/// Describe the value approximator.
pub fn value_export(value: &Value) -> NetworkExport {
    let (kind, tensors) = match value {
        Value::Quadratic(q) => {
            let omega = to_vec(q.omega.val());
            let n = (((8 * omega.len() + 1) as f64).sqrt() as usize - 1) / 2;
            (
                NetworkKind::Quadratic {
                    omega: "value.omega".into(),
                    monomials: monomials(n),
                    evaluation:
                        "V = sum over k of omega[k] * x[i_k] * x[j_k], (i_k, j_k) = monomials[k]"
                            .into(),
                },
                vec![tensor("value.omega".into(), vec![omega.len()], omega)],
            )
        }
        Value::Mlp(mlp) => {
            let (entry, tensors) = mlp_export("value", mlp);
            (NetworkKind::Mlp(entry), tensors)
        }
        Value::Blend(blend) => {
            let values = blend.values();
            let n = values.state.len();
            let entry = BlendEntry {
                p: values.p.chunks(n).map(<[f64]>::to_vec).collect(),
                state: values.state,
                scale: values.scale,
                width: values.width,
                m: "value.M".into(),
                evaluation: "V = scale * q + s * (m - scale * q), q = (x - state) @ P @ (x - state), m = (x - state) @ M @ (x - state), s = q / (q + width)".into(),
            };
            (
                NetworkKind::Blend(entry),
                vec![tensor("value.M".into(), vec![n, n], values.m)],
            )
        }
        Value::Prior(prior) => {
            let (mut entry, tensors) = mlp_export("value", &prior.network);
            let values = prior.values();
            let n = values.state.len();
            entry.prior = Some(PriorEntry {
                kind: "riccati".into(),
                p: values.p.chunks(n).map(<[f64]>::to_vec).collect(),
                state: values.state,
                form: values.form.name().into(),
                scale: values.scale,
                floor: values.floor,
                evaluation: values.form.evaluation().into(),
            });
            (NetworkKind::Mlp(entry), tensors)
        }
    };
    NetworkExport {
        role: Role::Value,
        description: Network {
            kind,
            outputs: named(&[("V".to_string(), String::new())]),
        },
        tensors,
    }
}

/// The metadata document of an export.
pub fn metadata(context: &ExportContext, networks: &[NetworkExport]) -> ExportDocument {
    let mut described = Networks::default();
    for network in networks {
        let slot = match network.role {
            Role::Policy => &mut described.policy,
            Role::Value => &mut described.value,
            Role::Disturbance => &mut described.disturbance,
        };
        *slot = Some(network.description.clone());
    }
    ExportDocument {
        format: "tpi-export-1".into(),
        tpi_version: context.tpi_version.clone(),
        experiment: context.experiment.clone(),
        iteration: context.iteration,
        weights: context.weights.clone(),
        precision: context.precision,
        inputs: named(&context.inputs),
        networks: described,
        definitions: Definitions::default(),
        tensors: None,
    }
}

/// Write the safetensors file (and, with `json`, the same as `<stem>.json`).
pub fn write(
    path: &Path,
    context: &ExportContext,
    networks: &[NetworkExport],
    json: bool,
) -> Result<()> {
    let mut document = metadata(context, networks);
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
    let header = HashMap::from([(METADATA_KEY.to_string(), sorted(&document).to_string())]);
    let bytes = safetensors::serialize(views, Some(header)).map_err(|e| Error::io(path, e))?;
    write_atomic(path, &bytes)?;
    if json {
        let weights = networks
            .iter()
            .flat_map(|n| &n.tensors)
            .map(|t| {
                let values = TensorValues {
                    shape: t.shape.clone(),
                    values: t.values.clone(),
                };
                (t.name.clone(), values)
            })
            .collect();
        document.tensors = Some(weights);
        let text = serde_json::to_string_pretty(&sorted(&document)).expect("JSON serialises");
        write_atomic(&path.with_extension("json"), text.as_bytes())?;
    }
    Ok(())
}
