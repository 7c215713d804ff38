//! ONNX export (`tpi export --format onnx`): every controller as a
//! self-contained model of the state, one float input `x` `[batch, n]` to
//! one output `u`, `V` or `w` `[batch, k]`, the batch dynamic. The mirror,
//! the head and its scale, the Riccati prior, the linear feedback, a
//! formula law and the greedy law (with `dV/dx` and `B(x)` as nodes) are
//! all in the graph, so any ONNX runtime evaluates what `tpi act` does.
//! Opset 13, float32 in and out; every graph computes in float32 (an f64
//! run's weights are rounded, and the metadata says so) but the greedy
//! law's, in float64 inside; the names and units, the experiment, the
//! iteration and the operating point are in the model's metadata_props,
//! with a trained law's export document (`tpi`, as in the safetensors
//! header, its tensors the model's initializers) so that tpi reads the model
//! back. The protobuf is written by the `onnx-protobuf` crate
//! (docs/export.md).

mod approximator;
mod description;
mod formula;
mod graph;
mod law;
mod plant;
mod read;

pub use description::LawDescription;
pub use graph::{BATCH, IR_VERSION, OPSET};
pub use read::{OnnxFile, looks_like_onnx, read};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use onnx_protobuf::{Message, ModelProto};

use crate::approximator::{GreedyConfig, Mlp, Policy, Value};
use crate::foundation::compute::Precision;
use crate::foundation::error::{Error, Result};
use crate::foundation::json::sorted;
use crate::io::export::{
    ExportContext, METADATA_KEY, NetworkExport, greedy_export, metadata as export_metadata, named,
    policy_export, value_export,
};
use crate::io::write_atomic;
use crate::iteration::closed_loop::LinearFeedback;
use crate::iteration::optimizer::Network as Role;
use crate::problem::plant::{FormulaLaw, OperatingPoint, PlantConfig};

use self::description::{
    AnchorSummary, BlendSummary, FormulaSummary, GreedySummary, MlpSummary, OperatingPointSummary,
    PriorSummary, RiccatiSummary, Signs,
};
use self::graph::{Arithmetic, Graph};

/// The name of every model's input.
pub const INPUT: &str = "x";

/// Where a model comes from, for its metadata.
#[derive(Debug, Clone)]
pub struct Source {
    /// The experiment's name.
    pub experiment: String,
    /// The iteration and the weights (`last`, `best`, an average) of a
    /// trained law; `None` for the Riccati controller and formulas.
    pub trained: Option<(usize, String)>,
    /// The precision the law was trained or built in.
    pub precision: Precision,
    /// `(name, unit)` per state: the input's columns.
    pub states: Vec<(String, String)>,
    /// The plant's operating point `(x_e, u_e)`.
    pub point: OperatingPoint,
}

/// One ONNX model, ready to write.
#[derive(Debug, Clone)]
pub struct Model {
    /// Which network's law it is.
    pub role: Role,
    proto: ModelProto,
}

impl Model {
    /// The model's protobuf bytes.
    pub fn bytes(&self) -> Result<Vec<u8>> {
        self.proto
            .write_to_bytes()
            .map_err(|e| Error::Io(format!("encoding the ONNX model: {e}")))
    }

    /// Write the model to `path` (atomically).
    pub fn write(&self, path: &Path) -> Result<()> {
        write_atomic(path, &self.bytes()?)
    }
}

/// The files of `roles` for `--out out`: `out` itself for one model, else
/// `<stem>.<role>.onnx` beside it.
pub fn paths(out: &Path, roles: &[&str]) -> Vec<PathBuf> {
    if roles.len() == 1 {
        return vec![out.to_path_buf()];
    }
    let stem = out
        .file_stem()
        .map_or_else(|| "export".into(), |s| s.to_string_lossy().into_owned());
    roles
        .iter()
        .map(|role| out.with_file_name(format!("{stem}.{role}.onnx")))
        .collect()
}

/// `name [unit]` per entry, for the model's description.
fn listed(names: &[(String, String)]) -> String {
    names
        .iter()
        .map(|(n, u)| {
            if u.is_empty() {
                n.clone()
            } else {
                format!("{n} [{u}]")
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The network's kind, layers, head, scale and mirror.
fn mlp_description(mlp: &Mlp) -> MlpSummary {
    let (layers, scale, activation, head) = mlp.values();
    let hidden: Vec<usize> = layers[..layers.len() - 1]
        .iter()
        .map(|l| l.outputs)
        .collect();
    MlpSummary {
        hidden,
        activation,
        head,
        scale,
        mirror: mlp.mirror().map(|m| {
            let (inputs, outputs) = m.signs();
            Signs { inputs, outputs }
        }),
        anchor: mlp.anchor().map(|a| AnchorSummary {
            gain: rows(&a.gain, a.state.len()),
            state: a.state.clone(),
            control: a.control.clone(),
        }),
        prior: None,
    }
}

/// A row-major matrix of `n` columns as its rows.
fn rows(values: &[f64], n: usize) -> Vec<Vec<f64>> {
    values.chunks(n).map(<[f64]>::to_vec).collect()
}

fn policy_description(policy: &Policy) -> LawDescription {
    match policy {
        Policy::Linear(_) => LawDescription::Linear,
        Policy::Mlp(mlp) => LawDescription::Mlp(mlp_description(mlp)),
    }
}

fn value_description(value: &Value) -> LawDescription {
    match value {
        Value::Quadratic(_) => LawDescription::Quadratic,
        Value::Mlp(mlp) => LawDescription::Mlp(mlp_description(mlp)),
        Value::Blend(blend) => {
            let values = blend.values();
            let n = values.state.len();
            LawDescription::Blend(BlendSummary {
                p: rows(&values.p, n),
                m: rows(&values.m, n),
                state: values.state,
                scale: values.scale,
                width: values.width,
            })
        }
        Value::Prior(prior) => {
            let values = prior.values();
            let n = values.state.len();
            LawDescription::Mlp(MlpSummary {
                prior: Some(PriorSummary {
                    form: values.form.name().into(),
                    scale: values.scale,
                    floor: values.floor,
                    p: rows(&values.p, n),
                    state: values.state,
                }),
                ..mlp_description(&prior.network)
            })
        }
    }
}

/// The finished model of `role` with its metadata: `output` (a value of
/// `g`) named `output_name`, its columns `outputs`.
fn finish(
    g: Graph,
    source: &Source,
    role: Role,
    (law, networks): (LawDescription, &[NetworkExport]),
    (output, output_name, outputs): (&str, &str, &[(String, String)]),
) -> Model {
    let n = source.states.len();
    let origin = match &source.trained {
        Some((iteration, weights)) => format!(" at iteration {iteration} ({weights} weights)"),
        None => String::new(),
    };
    let doc = format!(
        "tpi {} of `{}`{origin}: {INPUT} [{BATCH}, {n}] ({}) -> {output_name} [{BATCH}, {}] ({})",
        role.name(),
        source.experiment,
        listed(&source.states),
        outputs.len(),
        listed(outputs)
    );
    let precision = match source.precision {
        Precision::F32 => "f32",
        Precision::F64 => "f64 (rounded to float32 here)",
    };
    let mut metadata = vec![
        ("format", "tpi-onnx-1".to_string()),
        ("tpi_version", env!("CARGO_PKG_VERSION").to_string()),
        ("experiment", source.experiment.clone()),
        ("role", role.name().to_string()),
        ("law", sorted(&law).to_string()),
        ("input", INPUT.to_string()),
        ("inputs", sorted(&named(&source.states)).to_string()),
        ("output", output_name.to_string()),
        ("outputs", sorted(&named(outputs)).to_string()),
        (
            "operating_point",
            sorted(&OperatingPointSummary {
                state: source.point.state.clone(),
                control: source.point.control.clone(),
            })
            .to_string(),
        ),
        ("precision", "float32".to_string()),
        ("arithmetic", g.arithmetic().name().to_string()),
        ("trained_precision", precision.to_string()),
    ];
    if let Some((iteration, weights)) = &source.trained {
        metadata.push(("iteration", iteration.to_string()));
        metadata.push(("weights", weights.clone()));
        let context = ExportContext {
            experiment: source.experiment.clone(),
            iteration: *iteration,
            tpi_version: env!("CARGO_PKG_VERSION").to_string(),
            precision: source.precision,
            inputs: source.states.clone(),
            weights: weights.clone(),
        };
        metadata.push((
            METADATA_KEY,
            sorted(&export_metadata(&context, networks)).to_string(),
        ));
    }
    let metadata = metadata
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
    Model {
        role,
        proto: g.model(
            (INPUT, n),
            (output, output_name, outputs.len()),
            doc,
            metadata,
        ),
    }
}

/// A control (`role` `policy`, output `u`) or disturbance (`disturbance`,
/// `w`) policy with `outputs` columns.
pub fn policy(source: &Source, role: Role, policy: &Policy, outputs: &[(String, String)]) -> Model {
    let mut g = Graph::new(Arithmetic::Single);
    let y = approximator::policy(&mut g, role.name(), policy, INPUT);
    let name = if role == Role::Disturbance { "w" } else { "u" };
    let networks = [policy_export(role, policy, outputs)];
    finish(
        g,
        source,
        role,
        (policy_description(policy), &networks),
        (&y, name, outputs),
    )
}

/// The value `V(x)`, its prior folded in.
pub fn value(source: &Source, value: &Value) -> Model {
    let mut g = Graph::new(Arithmetic::Single);
    let v = approximator::value(&mut g, value, INPUT, source.states.len());
    let outputs = [("V".to_string(), String::new())];
    finish(
        g,
        source,
        Role::Value,
        (value_description(value), &[value_export(value)]),
        (&v, "V", &outputs),
    )
}

/// The greedy law of `value` on `plant`'s model (`u = sat(u_e - R^-1 B'
/// dV/dx / 2)`, `B` at the state or the operating point); an error where
/// the plant's `B(x)` cannot be written.
pub fn greedy(
    source: &Source,
    config: &GreedyConfig,
    plant: &PlantConfig,
    value: &Value,
    outputs: &[(String, String)],
) -> Result<Model> {
    let mut g = Graph::new(Arithmetic::Double);
    let x = g.input(INPUT);
    let u = law::greedy(
        &mut g,
        config,
        (plant, source.precision),
        &source.point,
        value,
        &x,
    )?;
    let description = LawDescription::Greedy(GreedySummary {
        evaluation: "u = sat(control - R^-1 B' dV/dx / 2), B = dF/du of the plant at x (`input` = state) or at the operating point (`operating-point`), dV/dx of the value; sat: clip to +-bound, or bound * tanh(v / bound)".into(),
        r: source.point.r.clone(),
        control: source.point.control.clone(),
        bound: config.bound.clone(),
        saturation: config.saturation,
        input: config.input,
        plant: plant_kind(plant).into(),
        value: Box::new(value_description(value)),
    });
    let networks = [
        greedy_export(config, plant, &source.point, outputs),
        value_export(value),
    ];
    Ok(finish(
        g,
        source,
        Role::Policy,
        (description, &networks),
        (&u, "u", outputs),
    ))
}

/// The plant's kind as written in `[plant]`.
fn plant_kind(plant: &PlantConfig) -> &'static str {
    match plant {
        PlantConfig::Linear(_) => "linear",
        PlantConfig::Vehicle(_) => "vehicle",
        PlantConfig::NonlinearExact(_) => "nonlinear-exact",
        PlantConfig::Expression(_) => "expression",
        PlantConfig::Library(_) => "library",
    }
}

/// The linearisation's game controller `u = sat(u_e + K (x - x_e))`.
pub fn riccati(source: &Source, feedback: &LinearFeedback, outputs: &[(String, String)]) -> Model {
    let mut g = Graph::new(Arithmetic::Single);
    let u = law::riccati(&mut g, feedback, INPUT);
    let description = LawDescription::Riccati(RiccatiSummary {
        evaluation: "u = sat(control + K (x - state)), sat(v) = saturation * tanh(v / saturation) where saturation is given".into(),
        k: feedback
            .gain
            .row_iter()
            .map(|r| r.iter().copied().collect())
            .collect(),
        state: feedback.state.clone(),
        control: feedback.control.clone(),
        saturation: feedback.saturation.clone(),
    });
    finish(
        g,
        source,
        Role::Policy,
        (description, &[]),
        (&u, "u", outputs),
    )
}

/// A control law written as formulas (`text`, as given to `--controller`).
pub fn formula(
    source: &Source,
    law: &FormulaLaw,
    (text, parameters): (&str, &BTreeMap<String, f64>),
    outputs: &[(String, String)],
) -> Model {
    let mut g = Graph::new(Arithmetic::Single);
    let u = law::formula(&mut g, law, INPUT);
    let description = LawDescription::Formula(FormulaSummary {
        formulas: text.to_string(),
        parameters: parameters.clone(),
    });
    finish(
        g,
        source,
        Role::Policy,
        (description, &[]),
        (&u, "u", outputs),
    )
}
