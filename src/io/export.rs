//! Export of trained networks for use outside tpi: a safetensors file whose
//! header metadata (key `tpi`) says everything needed to evaluate them (layer
//! order and sizes, activations, head, output scale, input and output names
//! with units, the experiment, the iteration, the tpi version), optionally the
//! same as plain JSON. `tpi act` reads it back.

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::{Dtype, TensorView};
use serde::{Deserialize, Serialize};
use serde_json::{Value as Json, json};

use std::sync::Arc;

use crate::approximator::{Activation, GreedyConfig, Head, PriorForm, PriorValue, PriorValues};
use crate::approximator::{LayerValues, LinearMap, Mirror, Mlp, Policy, Value, monomials};
use crate::closed_loop::{GreedyLaw, Law};
use crate::compute::{Compute, Precision, to_vec};
use crate::error::{Error, Result};
use crate::io::write_atomic;
use crate::plant::{OperatingPoint, Plant, PlantConfig};

/// Key of the metadata entry in the safetensors header.
pub const METADATA_KEY: &str = "tpi";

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

fn named(names: &[(String, String)]) -> Json {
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
/// `plant`'s model: the law's constants and the plant, from which `B(x)`
/// comes (docs/design.md section 20; docs/export.md has a reader).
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
        "plant": plant,
        "evaluation": "u = sat(control - R^-1 B' dV/dx / 2), B = dF/du of `plant` (constant in u) at x (`input` = state) or at the operating point (`operating-point`), dV/dx of the `value` network; sat: clip to +-bound, or bound * tanh(v / bound)",
    });
    description["outputs"] = named(outputs);
    NetworkExport {
        role: "policy".into(),
        description,
        tensors: Vec::new(),
    }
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
                "evaluation": match values.form {
                    PriorForm::OnePlus => "V = scale * q * (1 + s), q = (x - state) @ P @ (x - state), s the network's output y",
                    PriorForm::Unit => "V = q * (floor + scale * s), q = (x - state) @ P @ (x - state), s the network's output y",
                    PriorForm::Exp => "V = scale * q * exp(s), q = (x - state) @ P @ (x - state), s the network's output y",
                    PriorForm::Anchored => "V = q * exp(s - s0), q = (x - state) @ P @ (x - state), s the network's output y, s0 its output at x = state",
                },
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

/// A policy read back from an export: the network, input and output names.
pub struct ImportedPolicy {
    /// The control law: a policy, or the greedy law of the file's value.
    pub law: Law,
    /// Input names and units.
    pub inputs: Vec<(String, String)>,
    /// Output names and units.
    pub outputs: Vec<(String, String)>,
    /// Precision of the file.
    pub precision: Precision,
}

fn bad(path: &Path, what: impl std::fmt::Display) -> Error {
    Error::input(format!("{}: {what}", path.display()))
}

fn pairs(list: &Json) -> Option<Vec<(String, String)>> {
    list.as_array()?
        .iter()
        .map(|e| {
            Some((
                e["name"].as_str()?.to_string(),
                e["unit"].as_str()?.to_string(),
            ))
        })
        .collect()
}

/// An export file, read: its tensors and its metadata.
struct ExportFile<'a> {
    path: &'a Path,
    file: safetensors::SafeTensors<'a>,
    meta: Json,
}

impl<'a> ExportFile<'a> {
    fn read(path: &'a Path, bytes: &'a [u8]) -> Result<Self> {
        let (_, header) = safetensors::SafeTensors::read_metadata(bytes)
            .map_err(|e| bad(path, format!("not a safetensors file: {e}")))?;
        let file = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|e| bad(path, format!("corrupt safetensors file: {e}")))?;
        let meta: Json = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get(METADATA_KEY))
            .and_then(|text| serde_json::from_str(text).ok())
            .ok_or_else(|| {
                bad(
                    path,
                    "no tpi metadata in the header (not a `tpi export` file)",
                )
            })?;
        Ok(Self { path, file, meta })
    }

    /// The tensor the metadata entry `name` names, checked to be `shape`.
    fn tensor(&self, name: &Json, shape: &[usize]) -> Result<Vec<f64>> {
        let path = self.path;
        let name = name
            .as_str()
            .ok_or_else(|| bad(path, "a tensor name is missing"))?;
        let view = self
            .file
            .tensor(name)
            .map_err(|e| bad(path, format!("tensor `{name}`: {e}")))?;
        if view.shape() != shape {
            return Err(bad(
                path,
                format!(
                    "tensor `{name}` has shape {:?}, the metadata says {shape:?}",
                    view.shape()
                ),
            ));
        }
        let data = view.data();
        Ok(match view.dtype() {
            Dtype::F32 => data
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")) as f64)
                .collect(),
            Dtype::F64 => data
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
                .collect(),
            other => {
                return Err(bad(
                    path,
                    format!("tensor `{name}` is {other:?}, expected F32 or F64"),
                ));
            }
        })
    }

    /// A linear policy `net` with `n` inputs and `k` outputs.
    fn linear(&self, net: &Json, n: usize, k: usize, compute: &Compute) -> Result<Policy> {
        let w = self.tensor(&net["weight"], &[n, k])?;
        // The file holds W [n, k]; the gains are K = W'.
        let gains: Vec<f64> = (0..k)
            .flat_map(|j| (0..n).map(move |i| (i, j)))
            .map(|(i, j)| w[i * k + j])
            .collect();
        Ok(Policy::Linear(LinearMap::from_gains(&gains, n, k, compute)))
    }

    /// A network policy `net` with `n` inputs and `k` outputs.
    fn mlp(&self, net: &Json, n: usize, k: usize, compute: &Compute) -> Result<Policy> {
        let path = self.path;
        let layers = net["layers"]
            .as_array()
            .ok_or_else(|| bad(path, "metadata `layers` malformed"))?;
        let mut values = Vec::new();
        let mut activation = Activation::Selu;
        for (i, layer) in layers.iter().enumerate() {
            let (inputs, outputs) = (
                layer["inputs"].as_u64().unwrap_or(0) as usize,
                layer["outputs"].as_u64().unwrap_or(0) as usize,
            );
            if i + 1 < layers.len() {
                activation = serde_json::from_value(layer["activation"].clone())
                    .map_err(|e| bad(path, format!("layer {i} activation: {e}")))?;
            }
            values.push(LayerValues {
                inputs,
                outputs,
                weight: self.tensor(&layer["weight"], &[inputs, outputs])?,
                bias: self.tensor(&layer["bias"], &[outputs])?,
            });
        }
        let head: Head = serde_json::from_value(net["head"].clone())
            .map_err(|e| bad(path, format!("head: {e}")))?;
        let scale: Vec<f64> = serde_json::from_value(net["scale"].clone())
            .map_err(|e| bad(path, format!("scale: {e}")))?;
        let fits = values.first().is_some_and(|l| l.inputs == n)
            && values.windows(2).all(|w| w[0].outputs == w[1].inputs)
            && values.last().is_some_and(|l| l.outputs == k)
            && scale.len() == k;
        if !fits {
            return Err(bad(
                path,
                "the layer sizes do not chain from the inputs to the outputs",
            ));
        }
        let mirror = self.mirror(&net["mirror"], n, k, compute)?;
        Ok(Policy::Mlp(
            Mlp::from_values(values, scale, activation, head, compute).with_mirror(mirror),
        ))
    }

    /// The value network `networks.value` for `n` states, its prior included.
    fn value(&self, n: usize, compute: &Compute) -> Result<Value> {
        let net = &self.meta["networks"]["value"];
        if net["kind"].as_str() != Some("mlp") {
            return Err(bad(
                self.path,
                "the greedy law needs the value network (`networks.value`, an MLP)",
            ));
        }
        let Policy::Mlp(network) = self.mlp(net, n, 1, compute)? else {
            unreachable!("an MLP entry reads as an MLP")
        };
        let prior = &net["prior"];
        if prior.is_null() {
            return Ok(Value::Mlp(network));
        }
        let form = match prior["form"].as_str() {
            Some("anchored") => PriorForm::Anchored,
            _ => serde_json::from_value(prior["form"].clone())
                .map_err(|e| bad(self.path, format!("metadata `prior.form`: {e}")))?,
        };
        let number = |key: &str| {
            prior[key]
                .as_f64()
                .ok_or_else(|| bad(self.path, format!("metadata `prior.{key}` malformed")))
        };
        let p: Vec<Vec<f64>> = serde_json::from_value(prior["P"].clone())
            .map_err(|e| bad(self.path, format!("metadata `prior.P`: {e}")))?;
        let state: Vec<f64> = serde_json::from_value(prior["state"].clone())
            .map_err(|e| bad(self.path, format!("metadata `prior.state`: {e}")))?;
        if state.len() != n || p.len() != n || p.iter().any(|r| r.len() != n) {
            return Err(bad(
                self.path,
                "metadata `prior`: P and state do not fit the inputs",
            ));
        }
        let values = PriorValues {
            p: p.concat(),
            state,
            scale: number("scale")?,
            form,
            floor: number("floor")?,
        };
        Ok(Value::Prior(PriorValue::new(network, values, compute)))
    }

    /// The greedy law `net` of the file's value on its plant, `n` states.
    fn greedy(&self, net: &Json, n: usize, compute: &Compute) -> Result<Law> {
        let config = GreedyConfig {
            bound: serde_json::from_value(net["bound"].clone())
                .map_err(|e| bad(self.path, format!("metadata `bound`: {e}")))?,
            saturation: serde_json::from_value(net["saturation"].clone())
                .map_err(|e| bad(self.path, format!("metadata `saturation`: {e}")))?,
            input: serde_json::from_value(net["input"].clone())
                .map_err(|e| bad(self.path, format!("metadata `input`: {e}")))?,
        };
        let plant: PlantConfig = serde_json::from_value(net["plant"].clone())
            .map_err(|e| bad(self.path, format!("metadata `plant`: {e}")))?;
        plant
            .validate()
            .map_err(|(field, what)| bad(self.path, format!("metadata `{field}`: {what}")))?;
        let model: Arc<dyn Plant> = Arc::from(crate::plant::build(&plant, compute));
        let value = self.value(n, compute)?;
        GreedyLaw::new(model, &config, value, compute)
            .map(Law::Greedy)
            .ok_or_else(|| {
                bad(
                    self.path,
                    "the plant is not affine in its inputs: no greedy law",
                )
            })
    }

    /// The policy's mirror, if the metadata gives one.
    fn mirror(
        &self,
        mirror: &Json,
        n: usize,
        k: usize,
        compute: &Compute,
    ) -> Result<Option<Mirror>> {
        if mirror.is_null() {
            return Ok(None);
        }
        let signs = |key: &str, len: usize| -> Result<Vec<f64>> {
            serde_json::from_value::<Vec<f64>>(mirror[key].clone())
                .ok()
                .filter(|v| v.len() == len)
                .ok_or_else(|| {
                    bad(
                        self.path,
                        format!("metadata `networks.policy.mirror.{key}`: expected {len} signs"),
                    )
                })
        };
        Ok(Some(Mirror::new(
            &signs("inputs", n)?,
            &signs("outputs", k)?,
            compute,
        )))
    }
}

/// The name of the experiment an export file records.
pub fn read_experiment_name(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| bad(path, e))?;
    let export = ExportFile::read(path, &bytes)?;
    Ok(export.meta["experiment"]
        .as_str()
        .unwrap_or_default()
        .to_string())
}

/// Read the control policy of an export file.
pub fn read_policy(
    path: &Path,
    compute_for: impl Fn(Precision) -> Compute,
) -> Result<ImportedPolicy> {
    let bytes = std::fs::read(path).map_err(|e| bad(path, e))?;
    let export = ExportFile::read(path, &bytes)?;
    let (meta, net) = (&export.meta, &export.meta["networks"]["policy"]);
    if net.is_null() {
        return Err(bad(
            path,
            "the export holds no control policy (export it with `--what policy` or `all`)",
        ));
    }
    let precision: Precision = serde_json::from_value(meta["precision"].clone())
        .map_err(|e| bad(path, format!("precision: {e}")))?;
    let compute = compute_for(precision);
    let inputs = pairs(&meta["inputs"]).ok_or_else(|| bad(path, "metadata `inputs` malformed"))?;
    let outputs = pairs(&net["outputs"])
        .ok_or_else(|| bad(path, "metadata `networks.policy.outputs` malformed"))?;
    let (n, k) = (inputs.len(), outputs.len());
    let law = match net["kind"].as_str() {
        Some("linear") => Law::Policy(export.linear(net, n, k, &compute)?),
        Some("mlp") => Law::Policy(export.mlp(net, n, k, &compute)?),
        Some("greedy") => export.greedy(net, n, &compute)?,
        other => return Err(bad(path, format!("unknown policy kind {other:?}"))),
    };
    Ok(ImportedPolicy {
        law,
        inputs,
        outputs,
        precision,
    })
}
