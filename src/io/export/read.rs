//! Reading an export back (`tpi act`, `tpi simulate`, `--controller FILE`):
//! the policy as the law it was, from the file alone: a safetensors export,
//! or an ONNX model tpi wrote (its export document and initializers, or the
//! Riccati controller's and a formula's own description).

use std::path::Path;
use std::sync::Arc;

use safetensors::tensor::Dtype;

use super::METADATA_KEY;
use super::document::{
    AnchorEntry, BlendEntry, ExportDocument, GreedyEntry, MirrorEntry, MlpEntry, NetworkKind,
    PriorEntry, pairs,
};
use crate::approximator::{Activation, AnchorValues, LayerValues, LinearMap, Mirror, Mlp, Policy};
use crate::approximator::{
    BlendValue, BlendValues, GreedyConfig, PriorForm, PriorValue, PriorValues, Value,
};
use crate::foundation::compute::{Compute, Precision};
use crate::foundation::error::{Error, Result};
use crate::io::onnx::{self, OnnxFile, looks_like_onnx};
use crate::iteration::closed_loop::{GreedyLaw, Law};
use crate::problem::plant::Plant;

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
    meta: ExportDocument,
}

/// A file `tpi export` wrote, of either format.
enum Read<'a> {
    /// A trained law's export (safetensors, or an ONNX model with its document).
    Export(Box<ExportFile<'a>>),
    /// An ONNX model of a law that is not a network: its metadata.
    Law(OnnxFile),
}

/// The export document `text` of the metadata entry `tpi`.
fn document(path: &Path, text: &str) -> Result<ExportDocument> {
    serde_json::from_str(text).map_err(|e| bad(path, format!("metadata `{METADATA_KEY}`: {e}")))
}

impl<'a> Read<'a> {
    fn of(path: &'a Path, bytes: &'a [u8]) -> Result<Self> {
        let onnx = path.extension().is_some_and(|e| e == "onnx") || looks_like_onnx(bytes);
        if !onnx {
            return ExportFile::read(path, bytes).map(|e| Read::Export(Box::new(e)));
        }
        let model = onnx::read(bytes).map_err(|e| bad(path, e))?;
        if model.metadata.get("format").map(String::as_str) != Some("tpi-onnx-1") {
            return Err(bad(
                path,
                "an ONNX model tpi did not write (no `format = tpi-onnx-1` in its metadata); tpi reads its own exports: .safetensors, or .onnx from `tpi export`",
            ));
        }
        match model.metadata.get(METADATA_KEY) {
            Some(text) => Ok(Read::Export(Box::new(ExportFile {
                path,
                meta: document(path, text)?,
                file: Tensors::Onnx(model),
            }))),
            None => Ok(Read::Law(model)),
        }
    }

    /// The experiment the file names.
    fn experiment(&self) -> String {
        match self {
            Read::Export(e) => e.meta.experiment.clone(),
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
        let text = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get(METADATA_KEY))
            .ok_or_else(|| {
                bad(
                    path,
                    "no tpi metadata in the header (not a `tpi export` file)",
                )
            })?;
        Ok(Self {
            path,
            meta: document(path, text)?,
            file: Tensors::Safetensors(file),
        })
    }

    /// The tensor `name`, checked to be `shape`.
    fn tensor(&self, name: &str, shape: &[usize]) -> Result<Vec<f64>> {
        let path = self.path;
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

    /// A linear policy of the tensor `weight`, `n` inputs and `k` outputs.
    fn linear(&self, weight: &str, n: usize, k: usize, compute: &Compute) -> Result<Policy> {
        let w = self.tensor(weight, &[n, k])?;
        // The file holds W [n, k]; the gains are K = W'.
        let gains: Vec<f64> = (0..k)
            .flat_map(|j| (0..n).map(move |i| (i, j)))
            .map(|(i, j)| w[i * k + j])
            .collect();
        Ok(Policy::Linear(LinearMap::from_gains(&gains, n, k, compute)))
    }

    /// A network `net` with `n` inputs and `k` outputs.
    fn mlp(&self, net: &MlpEntry, n: usize, k: usize, compute: &Compute) -> Result<Mlp> {
        let path = self.path;
        let mut values = Vec::new();
        let mut activation = Activation::Selu;
        for (i, layer) in net.layers.iter().enumerate() {
            if i + 1 < net.layers.len() {
                activation = layer
                    .activation
                    .ok_or_else(|| bad(path, format!("layer {i} activation: missing")))?;
            }
            values.push(LayerValues {
                inputs: layer.inputs,
                outputs: layer.outputs,
                weight: self.tensor(&layer.weight, &[layer.inputs, layer.outputs])?,
                bias: self.tensor(&layer.bias, &[layer.outputs])?,
            });
        }
        let fits = values.first().is_some_and(|l| l.inputs == n)
            && values.windows(2).all(|w| w[0].outputs == w[1].inputs)
            && values.last().is_some_and(|l| l.outputs == k)
            && net.scale.len() == k;
        if !fits {
            return Err(bad(
                path,
                "the layer sizes do not chain from the inputs to the outputs",
            ));
        }
        let mirror = match &net.mirror {
            Some(mirror) => Some(self.mirror(mirror, n, k, compute)?),
            None => None,
        };
        let anchor = match &net.anchor {
            Some(anchor) => Some(self.anchor(anchor, n, k)?),
            None => None,
        };
        Ok(
            Mlp::from_values(values, net.scale.clone(), activation, net.head, compute)
                .with_mirror(mirror)
                .with_anchor(anchor, compute),
        )
    }

    /// A network's anchor: its gain, `x_e` and `u_e`; the file's `linear`
    /// and `offset` follow from them and the weights.
    fn anchor(&self, anchor: &AnchorEntry, n: usize, k: usize) -> Result<AnchorValues> {
        let AnchorEntry {
            gain,
            state,
            control,
            ..
        } = anchor;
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
        Ok(AnchorValues {
            gain: gain.concat(),
            state: state.clone(),
            control: control.clone(),
        })
    }

    /// The value network `networks.value` for `n` states, its prior included.
    fn value(&self, n: usize, compute: &Compute) -> Result<Value> {
        let net = match self.meta.networks.value.as_ref().map(|v| &v.kind) {
            Some(NetworkKind::Blend(blend)) => return self.blend(blend, n, compute),
            Some(NetworkKind::Mlp(net)) => net,
            _ => {
                return Err(bad(
                    self.path,
                    "the greedy law needs the value (`networks.value`, an MLP or a blend)",
                ));
            }
        };
        let network = self.mlp(net, n, 1, compute)?;
        let Some(prior) = &net.prior else {
            return Ok(Value::Mlp(network));
        };
        Ok(Value::Prior(PriorValue::new(
            network,
            self.prior(prior, n)?,
            compute,
        )))
    }

    /// A value's Riccati prior for `n` states.
    fn prior(&self, prior: &PriorEntry, n: usize) -> Result<PriorValues> {
        let form = PriorForm::named(&prior.form).ok_or_else(|| {
            let names: Vec<&str> = PriorForm::ALL.iter().map(|f| f.name()).collect();
            bad(
                self.path,
                format!(
                    "metadata `prior.form`: expected one of {}, got \"{}\"",
                    names.join(", "),
                    prior.form
                ),
            )
        })?;
        Ok(PriorValues {
            p: self.square(&prior.p, &prior.state, "prior", n)?,
            state: prior.state.clone(),
            scale: prior.scale,
            form,
            floor: prior.floor,
        })
    }

    /// `P` (row-major) of the metadata entry `what`, checked to fit `n`
    /// states as its `state` does.
    fn square(&self, p: &[Vec<f64>], state: &[f64], what: &str, n: usize) -> Result<Vec<f64>> {
        if state.len() != n || p.len() != n || p.iter().any(|r| r.len() != n) {
            return Err(bad(
                self.path,
                format!("metadata `{what}`: P and state do not fit the inputs"),
            ));
        }
        Ok(p.concat())
    }

    /// The blended value `net` for `n` states: `P`, `x_e`, `c`, `q0` and `M`.
    fn blend(&self, net: &BlendEntry, n: usize, compute: &Compute) -> Result<Value> {
        let values = BlendValues {
            p: self.square(&net.p, &net.state, "value", n)?,
            state: net.state.clone(),
            scale: net.scale,
            width: net.width,
            m: self.tensor(&net.m, &[n, n])?,
        };
        BlendValue::new(&values, None, compute)
            .map(Value::Blend)
            .ok_or_else(|| bad(self.path, "tensor `value.M` is not positive definite"))
    }

    /// The greedy law `net` of the file's value on its plant, `n` states.
    fn greedy(&self, net: &GreedyEntry, n: usize, compute: &Compute) -> Result<Law> {
        let config = GreedyConfig {
            bound: net.bound.clone(),
            saturation: net.saturation,
            input: net.input,
            newton_steps: net.newton_steps,
        };
        net.plant
            .validate()
            .map_err(|(field, what)| bad(self.path, format!("metadata `{field}`: {what}")))?;
        let model: Arc<dyn Plant> = Arc::from(crate::problem::plant::build(&net.plant, compute));
        let value = self.value(n, compute)?;
        GreedyLaw::new(model, &config, value, compute)
            .map(Law::Greedy)
            .map_err(|e| bad(self.path, e.to_string()))
    }

    /// The policy's mirror for `n` inputs and `k` outputs.
    fn mirror(
        &self,
        mirror: &MirrorEntry,
        n: usize,
        k: usize,
        compute: &Compute,
    ) -> Result<Mirror> {
        let signs = |key: &str, signs: &[f64], len: usize| -> Result<()> {
            if signs.len() == len {
                return Ok(());
            }
            Err(bad(
                self.path,
                format!("metadata `networks.policy.mirror.{key}`: expected {len} signs"),
            ))
        };
        signs("inputs", &mirror.inputs, n)?;
        signs("outputs", &mirror.outputs, k)?;
        Ok(Mirror::new(&mirror.inputs, &mirror.outputs, compute))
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
    let meta = &export.meta;
    let Some(net) = &meta.networks.policy else {
        return Err(bad(
            path,
            "the export holds no control policy (export it with `--what policy` or `all`)",
        ));
    };
    let compute = compute_for(meta.precision);
    let inputs = pairs(meta.inputs.clone());
    let outputs = pairs(net.outputs.clone());
    let (n, k) = (inputs.len(), outputs.len());
    let law = match &net.kind {
        NetworkKind::Linear { weight, .. } => Law::Policy(export.linear(weight, n, k, &compute)?),
        NetworkKind::Mlp(mlp) => Law::Policy(Policy::Mlp(export.mlp(mlp, n, k, &compute)?)),
        NetworkKind::Greedy(greedy) => export.greedy(greedy, n, &compute)?,
        NetworkKind::Quadratic { .. } | NetworkKind::Blend(_) => {
            return Err(bad(
                path,
                "metadata `networks.policy`: a value's kind, not a policy's",
            ));
        }
    };
    Ok(ImportedPolicy {
        law,
        inputs,
        outputs,
        precision: meta.precision,
    })
}
