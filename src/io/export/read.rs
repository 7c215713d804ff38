//! Reading an export back (`tpi act`, `tpi simulate`, `--controller FILE`):
//! the policy as the law it was, from the file alone: a safetensors export,
//! or an ONNX model tpi wrote (its export document and initializers, or the
//! Riccati controller's and a formula's own description).

use std::path::Path;
use std::sync::Arc;

use safetensors::tensor::Dtype;
use serde_json::Value as Json;

use super::METADATA_KEY;
use crate::approximator::{
    Activation, AnchorValues, Head, LayerValues, LinearMap, Mirror, Mlp, Policy,
};
use crate::approximator::{
    BlendValue, BlendValues, GreedyConfig, PriorForm, PriorValue, PriorValues, Value,
    default_newton_steps,
};
use crate::foundation::compute::{Compute, Precision};
use crate::foundation::error::{Error, Result};
use crate::io::onnx::{self, OnnxFile, looks_like_onnx};
use crate::iteration::closed_loop::{GreedyLaw, Law};
use crate::problem::plant::{Plant, PlantConfig};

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

pub(super) fn bad(path: &Path, what: impl std::fmt::Display) -> Error {
    Error::input(format!("{}: {what}", path.display()))
}

pub(super) fn pairs(list: &Json) -> Option<Vec<(String, String)>> {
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

/// Where an export's tensors are.
enum Tensors<'a> {
    /// A safetensors file.
    Safetensors(safetensors::SafeTensors<'a>),
    /// An ONNX model's initializers.
    Onnx(OnnxFile),
}

/// An export file, read: its tensors and its metadata.
struct ExportFile<'a> {
    path: &'a Path,
    file: Tensors<'a>,
    meta: Json,
}

/// A file `tpi export` wrote, of either format.
enum Read<'a> {
    /// A trained law's export (safetensors, or an ONNX model with its document).
    Export(ExportFile<'a>),
    /// An ONNX model of a law that is not a network: its metadata.
    Law(OnnxFile),
}

impl<'a> Read<'a> {
    fn of(path: &'a Path, bytes: &'a [u8]) -> Result<Self> {
        let onnx = path.extension().is_some_and(|e| e == "onnx") || looks_like_onnx(bytes);
        if !onnx {
            return ExportFile::read(path, bytes).map(Read::Export);
        }
        let model = onnx::read(bytes).map_err(|e| bad(path, e))?;
        if model.metadata.get("format").map(String::as_str) != Some("tpi-onnx-1") {
            return Err(bad(
                path,
                "an ONNX model tpi did not write (no `format = tpi-onnx-1` in its metadata); tpi reads its own exports: .safetensors, or .onnx from `tpi export`",
            ));
        }
        match model.metadata.get(METADATA_KEY) {
            Some(text) => {
                let meta = serde_json::from_str(text)
                    .map_err(|e| bad(path, format!("metadata `{METADATA_KEY}`: {e}")))?;
                Ok(Read::Export(ExportFile {
                    path,
                    file: Tensors::Onnx(model),
                    meta,
                }))
            }
            None => Ok(Read::Law(model)),
        }
    }

    /// The experiment the file names.
    fn experiment(&self) -> String {
        match self {
            Read::Export(e) => e.meta["experiment"].as_str().unwrap_or_default().into(),
            Read::Law(m) => m.metadata.get("experiment").cloned().unwrap_or_default(),
        }
    }
}

impl<'a> ExportFile<'a> {
    fn read(path: &'a Path, bytes: &'a [u8]) -> Result<Self> {
        let (_, header) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| {
            bad(
                path,
                format!("not a safetensors file ({e}); tpi reads .safetensors and .onnx exports"),
            )
        })?;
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
        Ok(Self {
            path,
            file: Tensors::Safetensors(file),
            meta,
        })
    }

    /// The tensor the metadata entry `name` names, checked to be `shape`.
    fn tensor(&self, name: &Json, shape: &[usize]) -> Result<Vec<f64>> {
        let path = self.path;
        let name = name
            .as_str()
            .ok_or_else(|| bad(path, "a tensor name is missing"))?;
        let (found, values) = match &self.file {
            Tensors::Safetensors(file) => {
                let view = file
                    .tensor(name)
                    .map_err(|e| bad(path, format!("tensor `{name}`: {e}")))?;
                (view.shape().to_vec(), values_of(path, name, &view)?)
            }
            Tensors::Onnx(model) => model
                .initializers
                .get(name)
                .cloned()
                .ok_or_else(|| bad(path, format!("tensor `{name}` is not in the model")))?,
        };
        if found != shape {
            return Err(bad(
                path,
                format!("tensor `{name}` has shape {found:?}, the metadata says {shape:?}"),
            ));
        }
        Ok(values)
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
        let anchor = self.anchor(&net["anchor"], n, k)?;
        Ok(Policy::Mlp(
            Mlp::from_values(values, scale, activation, head, compute)
                .with_mirror(mirror)
                .with_anchor(anchor, compute),
        ))
    }

    /// A network's anchor (`null`: none): its gain, `x_e` and `u_e`; the
    /// file's `linear` and `offset` follow from them and the weights.
    fn anchor(&self, anchor: &Json, n: usize, k: usize) -> Result<Option<AnchorValues>> {
        if anchor.is_null() {
            return Ok(None);
        }
        let path = self.path;
        fn read<T: serde::de::DeserializeOwned>(
            path: &Path,
            anchor: &Json,
            key: &str,
        ) -> Result<T> {
            serde_json::from_value(anchor[key].clone())
                .map_err(|e| bad(path, format!("metadata `anchor.{key}`: {e}")))
        }
        let gain: Vec<Vec<f64>> = read(path, anchor, "gain")?;
        let state: Vec<f64> = read(path, anchor, "state")?;
        let control: Vec<f64> = read(path, anchor, "control")?;
        if state.len() != n
            || control.len() != k
            || gain.len() != k
            || gain.iter().any(|r| r.len() != n)
        {
            return Err(bad(
                self.path,
                format!(
                    "metadata `anchor`: expected a {k} x {n} gain, {n} states and {k} controls"
                ),
            ));
        }
        Ok(Some(AnchorValues {
            gain: gain.concat(),
            state,
            control,
        }))
    }

    /// The value network `networks.value` for `n` states, its prior included.
    fn value(&self, n: usize, compute: &Compute) -> Result<Value> {
        let net = &self.meta["networks"]["value"];
        if net["kind"].as_str() == Some("blend") {
            return self.blend(net, n, compute);
        }
        if net["kind"].as_str() != Some("mlp") {
            return Err(bad(
                self.path,
                "the greedy law needs the value (`networks.value`, an MLP or a blend)",
            ));
        }
        let Policy::Mlp(network) = self.mlp(net, n, 1, compute)? else {
            unreachable!("an MLP entry reads as an MLP")
        };
        let prior = &net["prior"];
        if prior.is_null() {
            return Ok(Value::Mlp(network));
        }
        let form = prior["form"]
            .as_str()
            .and_then(PriorForm::named)
            .ok_or_else(|| {
                let names: Vec<&str> = PriorForm::ALL.iter().map(|f| f.name()).collect();
                bad(
                    self.path,
                    format!(
                        "metadata `prior.form`: expected one of {}, got {}",
                        names.join(", "),
                        prior["form"]
                    ),
                )
            })?;
        let (p, state) = self.quadratic(prior, "prior", n)?;
        let values = PriorValues {
            p,
            state,
            scale: self.number(prior, "prior", "scale")?,
            form,
            floor: self.number(prior, "prior", "floor")?,
        };
        Ok(Value::Prior(PriorValue::new(network, values, compute)))
    }

    /// The number `key` of the metadata entry `entry` (named `what` in errors).
    fn number(&self, entry: &Json, what: &str, key: &str) -> Result<f64> {
        entry[key]
            .as_f64()
            .ok_or_else(|| bad(self.path, format!("metadata `{what}.{key}` malformed")))
    }

    /// `P` (row-major) and `x_e` of the metadata entry `entry` (named `what`
    /// in errors), checked to fit `n` states.
    fn quadratic(&self, entry: &Json, what: &str, n: usize) -> Result<(Vec<f64>, Vec<f64>)> {
        let p: Vec<Vec<f64>> = serde_json::from_value(entry["P"].clone())
            .map_err(|e| bad(self.path, format!("metadata `{what}.P`: {e}")))?;
        let state: Vec<f64> = serde_json::from_value(entry["state"].clone())
            .map_err(|e| bad(self.path, format!("metadata `{what}.state`: {e}")))?;
        if state.len() != n || p.len() != n || p.iter().any(|r| r.len() != n) {
            return Err(bad(
                self.path,
                format!("metadata `{what}`: P and state do not fit the inputs"),
            ));
        }
        Ok((p.concat(), state))
    }

    /// The blended value `net` for `n` states: `P`, `x_e`, `c`, `q0` and `M`.
    fn blend(&self, net: &Json, n: usize, compute: &Compute) -> Result<Value> {
        let (p, state) = self.quadratic(net, "value", n)?;
        let values = BlendValues {
            p,
            state,
            scale: self.number(net, "value", "scale")?,
            width: self.number(net, "value", "width")?,
            m: self.tensor(&net["M"], &[n, n])?,
        };
        BlendValue::new(&values, None, compute)
            .map(Value::Blend)
            .ok_or_else(|| bad(self.path, "tensor `value.M` is not positive definite"))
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
            // Absent from the exports written before the Newton steps.
            newton_steps: match &net["newton_steps"] {
                Json::Null => default_newton_steps(),
                steps => serde_json::from_value(steps.clone())
                    .map_err(|e| bad(self.path, format!("metadata `newton_steps`: {e}")))?,
            },
        };
        let plant: PlantConfig = serde_json::from_value(net["plant"].clone())
            .map_err(|e| bad(self.path, format!("metadata `plant`: {e}")))?;
        plant
            .validate()
            .map_err(|(field, what)| bad(self.path, format!("metadata `{field}`: {what}")))?;
        let model: Arc<dyn Plant> = Arc::from(crate::problem::plant::build(&plant, compute));
        let value = self.value(n, compute)?;
        GreedyLaw::new(model, &config, value, compute)
            .map(Law::Greedy)
            .map_err(|e| bad(self.path, e.to_string()))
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

/// A safetensors view's values as f64.
fn values_of(path: &Path, name: &str, view: &safetensors::tensor::TensorView) -> Result<Vec<f64>> {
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

/// The name of the experiment an export file records.
pub fn read_experiment_name(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| bad(path, e))?;
    Ok(Read::of(path, &bytes)?.experiment())
}

/// Read the control policy of an export file.
pub fn read_policy(
    path: &Path,
    compute_for: impl Fn(Precision) -> Compute,
) -> Result<ImportedPolicy> {
    let bytes = std::fs::read(path).map_err(|e| bad(path, e))?;
    let export = match Read::of(path, &bytes)? {
        Read::Export(export) => export,
        Read::Law(model) => return super::onnx_law::law_of(path, &model, compute_for),
    };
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
