//! ONNX export (`tpi export --format onnx`) checked by a runtime tpi did not
//! write: every model is loaded and run by tract at 100 random states of
//! the state set, and its output held to the library's own evaluation of
//! the same law (in f64, from the same weights) within 1e-6 relative, and
//! to `tpi act`; every model is read back with the protobuf crate for its
//! opset, its input and output and its metadata.

use crate::common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::module::Module;

use common::{f64_compute, ok, rng, s, scratch};
use onnx_protobuf::tensor_shape_proto::dimension;
use onnx_protobuf::{Message, ModelProto, type_proto};
use rand::Rng;
use tract_onnx::prelude::*;

use tpi::approximator::{
    Approximator, BlendValue, LinearMap, Mirror, Mlp, Policy, PriorValue, QuadraticValue, Value,
};
use tpi::evaluation::law::greedy_law;
use tpi::experiment::Experiment;
use tpi::foundation::compute::{Compute, to_vec};
use tpi::io::export::read_policy;
use tpi::iteration::closed_loop::Law;
use tpi::problem::plant;
use tpi::trainer::networks::{self, Weights};

/// States each model is evaluated at.
pub(crate) const ROWS: usize = 100;

/// The largest error allowed, relative to the reference's magnitude.
const TOLERANCE: f64 = 1e-6;

/// `ROWS` states drawn uniformly from the experiment's state set bounds.
pub(crate) fn states(experiment: &Experiment, seed: u64) -> Vec<f64> {
    let (lower, upper) = (&experiment.state_set.lower, &experiment.state_set.upper);
    let mut rng = rng(seed);
    (0..ROWS)
        .flat_map(|_| {
            lower
                .iter()
                .zip(upper)
                // At float32 values: the model's input is float32, so a
                // reference at other states would measure the input's rounding.
                .map(|(l, u)| f64::from(rng.random_range(*l..*u) as f32))
                .collect::<Vec<_>>()
        })
        .collect()
}

/// The model run by tract on `xs` (`rows x n`, row-major): its output,
/// row-major, and its column count.
pub(crate) fn run(path: &Path, xs: &[f64], n: usize) -> (Vec<f64>, usize) {
    let rows = xs.len() / n;
    let model = tract_onnx::onnx()
        .model_for_path(path)
        .unwrap_or_else(|e| panic!("{}: tract does not load it: {e:?}", path.display()))
        .into_optimized()
        .unwrap_or_else(|e| panic!("{}: tract does not type it: {e:?}", path.display()))
        .into_runnable()
        .unwrap();
    let input: Vec<f32> = xs.iter().map(|v| *v as f32).collect();
    let input = Tensor::from_shape(&[rows, n], &input).unwrap();
    let outputs = model.run(tvec!(input.into())).unwrap();
    let output = outputs[0].to_plain_array_view::<f32>().unwrap();
    assert_eq!(output.shape()[0], rows, "{}: rows", path.display());
    let k = output.shape()[1];
    (output.iter().map(|v| *v as f64).collect(), k)
}

/// The model's protobuf, read back: opset 13, one input `x` `[batch, n]`
/// with a named batch dimension, one output `output` `[batch, k]`; its
/// metadata.
pub(crate) fn read_back(path: &Path, n: usize, output: &str, k: usize) -> BTreeMap<String, String> {
    let model = ModelProto::parse_from_bytes(&std::fs::read(path).unwrap()).unwrap();
    let opsets: Vec<(&str, i64)> = model
        .opset_import
        .iter()
        .map(|o| (o.domain.as_str(), o.version))
        .collect();
    assert_eq!(opsets, [("", 13)], "{}: opset", path.display());
    let graph = model.graph.as_ref().unwrap();
    let shape = |v: &onnx_protobuf::ValueInfoProto| -> Vec<String> {
        let Some(type_proto::Value::TensorType(t)) = &v.type_.value else {
            panic!("a tensor")
        };
        assert_eq!(t.elem_type, 1, "float32");
        t.shape
            .dim
            .iter()
            .map(|d| match &d.value {
                Some(dimension::Value::DimParam(p)) => p.clone(),
                Some(dimension::Value::DimValue(v)) => v.to_string(),
                other => panic!("{other:?}"),
            })
            .collect()
    };
    // Every constant is read by a node: runtimes warn of each that is not.
    let read: std::collections::HashSet<&str> = graph
        .node
        .iter()
        .flat_map(|n| n.input.iter().map(String::as_str))
        .collect();
    for t in &graph.initializer {
        assert!(
            read.contains(t.name.as_str()),
            "{}: initializer `{}` is read by no node",
            path.display(),
            t.name
        );
    }
    assert_eq!(graph.input.len(), 1);
    assert_eq!(graph.input[0].name, "x");
    assert_eq!(shape(&graph.input[0]), ["batch".to_string(), n.to_string()]);
    assert_eq!(graph.output.len(), 1);
    assert_eq!(graph.output[0].name, output);
    assert_eq!(
        shape(&graph.output[0]),
        ["batch".to_string(), k.to_string()]
    );
    model
        .metadata_props
        .iter()
        .map(|p| (p.key.clone(), p.value.clone()))
        .collect()
}

/// `onnx` within [`TOLERANCE`] of `reference` relative to the reference's
/// largest magnitude in each column (a column that is zero at one state
/// is held to its scale, not to zero).
pub(crate) fn assert_matches(what: &str, onnx: &[f64], reference: &[f64], k: usize) {
    assert_eq!(onnx.len(), reference.len(), "{what}: sizes");
    for j in 0..k {
        let column = |v: &[f64]| v.iter().skip(j).step_by(k).copied().collect::<Vec<_>>();
        let (a, b) = (column(onnx), column(reference));
        let scale = b.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        assert!(scale > 0.0, "{what}: column {j} is zero at every state");
        let worst = a
            .iter()
            .zip(&b)
            .map(|(a, b)| (a - b).abs() / scale)
            .fold(0.0, f64::max);
        eprintln!("{what}[{j}]: largest error {worst:.2e} of the scale {scale:.3e}");
        for (row, (a, b)) in a.iter().zip(&b).enumerate() {
            assert!(
                (a - b).abs() <= TOLERANCE * scale,
                "{what}[{row}, {j}]: ONNX {a} vs tpi {b} (scale {scale})"
            );
        }
    }
}

/// The same network in `compute` (the reference runs in f64).
pub(crate) fn mlp_in(mlp: &Mlp, compute: &Compute) -> Mlp {
    let (layers, scale, activation, head) = mlp.values();
    let mirror = mlp.mirror().map(|m| {
        let (r, s) = m.signs();
        Mirror::new(&r, &s, compute)
    });
    Mlp::from_values(layers, scale, activation, head, compute)
        .with_mirror(mirror)
        .with_anchor(mlp.anchor().cloned(), compute)
}

pub(crate) fn policy_in(policy: &Policy, compute: &Compute) -> Policy {
    match policy {
        Policy::Linear(map) => {
            let [n, k] = map.weight.val().dims();
            let w = to_vec(map.weight.val());
            let gains: Vec<f64> = (0..k)
                .flat_map(|j| (0..n).map(move |i| (i, j)))
                .map(|(i, j)| w[i * k + j])
                .collect();
            Policy::Linear(LinearMap::from_gains(&gains, n, k, compute))
        }
        Policy::Mlp(mlp) => Policy::Mlp(mlp_in(mlp, compute)),
    }
}

pub(crate) fn value_in(value: &Value, n: usize, compute: &Compute) -> Value {
    match value {
        Value::Quadratic(q) => Value::Quadratic(QuadraticValue::from_weights(
            &to_vec(q.omega.val()),
            n,
            compute,
        )),
        Value::Mlp(mlp) => Value::Mlp(mlp_in(mlp, compute)),
        Value::Blend(b) => Value::Blend(BlendValue::new(&b.values(), None, compute).unwrap()),
        Value::Prior(p) => Value::Prior(PriorValue::new(
            mlp_in(&p.network, compute),
            p.values(),
            compute,
        )),
    }
}

/// A small run of the experiment text `text` (hidden layers `[8, 8]`, 16
/// agents) for `iterations`, in `dir/<name>`: the experiment and the run.
pub(crate) fn train(
    dir: &Path,
    text: &str,
    name: &str,
    iterations: usize,
) -> (Experiment, PathBuf) {
    let text = text
        .replace("hidden = [256, 256, 256]", "hidden = [8, 8]")
        .replace("hidden = [64, 64]", "hidden = [8, 8]")
        .replace("agents = 512 ", "agents = 16 ")
        .replace("agents = 256", "agents = 16");
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, text).unwrap();
    let run = dir.join(name);
    ok(&[
        "train",
        "-e",
        s(&file),
        "--iterations",
        &iterations.to_string(),
        "--quiet",
        "--out",
        s(&run),
    ]);
    (Experiment::load(s(&file)).unwrap(), run)
}

/// The names of a metadata entry `[{name, unit}, ...]`.
pub(crate) fn names(metadata: &BTreeMap<String, String>, key: &str) -> Vec<String> {
    let list: serde_json::Value = serde_json::from_str(&metadata[key]).unwrap();
    list.as_array()
        .unwrap()
        .iter()
        .map(|v| v["name"].as_str().unwrap().to_string())
        .collect()
}

/// The metadata every model carries, and what it says of its source.
pub(crate) fn assert_metadata(
    metadata: &BTreeMap<String, String>,
    experiment: &Experiment,
    role: &str,
) {
    for key in [
        "format",
        "tpi_version",
        "experiment",
        "role",
        "law",
        "inputs",
        "outputs",
        "operating_point",
        "precision",
        "arithmetic",
    ] {
        assert!(
            metadata.contains_key(key),
            "metadata lacks `{key}`: {metadata:?}"
        );
    }
    assert_eq!(metadata["experiment"], experiment.name);
    assert_eq!(metadata["role"], role);
    assert_eq!(metadata["tpi_version"], env!("CARGO_PKG_VERSION"));
    let labels = plant::build(&experiment.plant, &f64_compute())
        .labels()
        .clone();
    let states: Vec<String> = labels.states.iter().map(|(n, _)| n.clone()).collect();
    assert_eq!(names(metadata, "inputs"), states);
    let point: serde_json::Value = serde_json::from_str(&metadata["operating_point"]).unwrap();
    let x_e: Vec<f64> = serde_json::from_value(point["state"].clone()).unwrap();
    assert_eq!(
        x_e,
        plant::build(&experiment.plant, &f64_compute())
            .operating_point()
            .state
    );
}

/// Export every network of `run` as ONNX and hold each model to the
/// library in f64 at `ROWS` states, and the policy to `tpi act` at three.
fn check_run(dir: &Path, experiment: &Experiment, folder: &Path) {
    let out = dir.join("model.onnx");
    ok(&[
        "export",
        "--checkpoint",
        s(folder),
        "--what",
        "all",
        "--format",
        "onnx",
        "--out",
        s(&out),
    ]);
    let loaded = networks::load_checkpoint(folder, Weights::Last).unwrap();
    let compute = f64_compute();
    let plant = plant::build(&experiment.plant, &compute);
    let dims = plant.dims();
    let xs = states(experiment, 7);
    let x = || compute.tensor(xs.clone(), ROWS, dims.n);
    let value = value_in(&loaded.networks.value, dims.n, &compute);
    let control = match &loaded.networks.policy {
        Some(p) => Law::Policy(policy_in(p, &compute)),
        None => greedy_law(experiment, value.clone(), &compute).unwrap(),
    };
    let mut expected = vec![
        ("policy", "u", to_vec(control.valid().control(x()))),
        ("value", "V", to_vec(value.valid().forward(x()))),
    ];
    if let Some(d) = &loaded.networks.disturbance {
        let d = policy_in(d, &compute);
        expected.push(("disturbance", "w", to_vec(d.valid().forward(x()))));
    }
    for (role, output, reference) in &expected {
        let path = dir.join(format!("model.{role}.onnx"));
        let k = reference.len() / ROWS;
        let metadata = read_back(&path, dims.n, output, k);
        assert_metadata(&metadata, experiment, role);
        assert_eq!(metadata["iteration"], loaded.state.iteration.to_string());
        assert_eq!(metadata["weights"], "last");
        let (onnx, columns) = run(&path, &xs, dims.n);
        assert_eq!(columns, k);
        assert_matches(&format!("{} {role}", experiment.name), &onnx, reference, k);
        if *role == "policy" {
            // tpi reads its own model back as the law it is.
            let law = read_policy(&path, |_| compute.clone()).unwrap().law;
            let again = to_vec(law.valid().control(x()));
            assert_matches(
                &format!("{} {role} read back", experiment.name),
                &again,
                reference,
                k,
            );
        }
    }
    // The policy as `tpi act` prints it (the run's precision), at three states.
    let policy = dir.join("model.policy.onnx");
    let (onnx, m) = run(&policy, &xs[..3 * dims.n], dims.n);
    let mut acted = Vec::new();
    for row in xs.chunks(dims.n).take(3) {
        let state: Vec<String> = row.iter().map(|v| format!("{:e}", *v as f32)).collect();
        let act = ok(&[
            "act",
            "--policy",
            s(folder),
            "--state",
            &state.join(","),
            "--json",
        ]);
        let act: serde_json::Value = serde_json::from_str(&act).unwrap();
        acted.extend(serde_json::from_value::<Vec<f64>>(act["control"].clone()).unwrap());
    }
    // `tpi act` on the ONNX model gives the control it gives from the run.
    let mut acted_onnx = Vec::new();
    for row in xs.chunks(dims.n).take(3) {
        let state: Vec<String> = row.iter().map(|v| format!("{:e}", *v as f32)).collect();
        let act = ok(&[
            "act",
            "--policy",
            s(&policy),
            "--state",
            &state.join(","),
            "--json",
        ]);
        let act: serde_json::Value = serde_json::from_str(&act).unwrap();
        acted_onnx.extend(serde_json::from_value::<Vec<f64>>(act["control"].clone()).unwrap());
    }
    assert_matches(
        &format!("{} act on the ONNX model", experiment.name),
        &acted_onnx,
        &acted,
        m,
    );
    for (i, (a, b)) in onnx.iter().zip(&acted).enumerate() {
        assert!(
            (a - b).abs() <= 1e-5 * b.abs().max(1e-3),
            "{} policy [{}, {}]: ONNX {a} vs tpi act {b}",
            experiment.name,
            i / m,
            i % m
        );
    }
}

#[test]
fn an_anchored_vehicle_network_run_exports_as_onnx_equal_to_tpi() {
    let dir = scratch("onnx-vehicle-anchored");
    let (experiment, run) = train(
        &dir,
        &crate::approximator::anchor::anchored_vehicle_network(),
        "vehicle-anchored",
        40,
    );
    check_run(&dir, &experiment, &run);
}

#[test]
fn an_aircraft_run_exports_as_onnx_equal_to_tpi() {
    let dir = scratch("onnx-aircraft");
    let (experiment, run) = train(
        &dir,
        include_str!("../../../experiments/aircraft.toml"),
        "aircraft",
        300,
    );
    check_run(&dir, &experiment, &run);
}

#[test]
fn a_vehicle_network_run_exports_as_onnx_with_its_mirror_and_prior() {
    let dir = scratch("onnx-vehicle-network");
    let (experiment, run) = train(
        &dir,
        include_str!("../../../experiments/vehicle-network.toml"),
        "vehicle-network",
        40,
    );
    assert!(experiment.network_mirror().is_some(), "the mirror is on");
    check_run(&dir, &experiment, &run);
}

#[test]
fn a_nonlinear_exact_run_exports_as_onnx_equal_to_tpi() {
    let dir = scratch("onnx-nonlinear-exact");
    let (experiment, run) = train(
        &dir,
        include_str!("../../../experiments/nonlinear-exact.toml"),
        "nonlinear-exact",
        60,
    );
    check_run(&dir, &experiment, &run);
}

#[test]
fn a_pendulum_run_exports_as_onnx_equal_to_tpi() {
    let dir = scratch("onnx-pendulum");
    let (experiment, run) = train(
        &dir,
        include_str!("../../../experiments/pendulum.toml"),
        "pendulum",
        60,
    );
    check_run(&dir, &experiment, &run);
}

/// The blended value's export: `M` moved from `c P` by a value rate of
/// 0.05, so a graph that read `c P` in its place would not match.
#[test]
fn a_blended_vehicle_run_exports_as_onnx_equal_to_tpi() {
    let dir = scratch("onnx-vehicle-blend");
    let text = crate::approximator::blend::vehicle_with_value(crate::approximator::blend::BLEND)
        .replace("lr_value = 1e-4", "lr_value = 5e-2");
    let (experiment, run) = train(&dir, &text, "vehicle-blend", 30);
    check_run(&dir, &experiment, &run);
}

/// The `[policy]` table of an experiment's text replaced by the greedy law's.
fn greedy_policy(text: &str, bound: &str, saturation: &str) -> String {
    let start = text.find("[policy]").unwrap();
    let end = start + text[start..].find("\n[disturbance]").unwrap();
    format!(
        "{}[policy]\nkind = \"greedy\"\nbound = {bound}\nsaturation = \"{saturation}\"\n{}",
        &text[..start],
        &text[end..]
    )
}

#[test]
fn greedy_runs_export_their_law_as_onnx_equal_to_tpi() {
    let dir = scratch("onnx-greedy");
    // The built-in vehicle's (small-angle, clipped) and a formula plant's (tanh).
    let (vehicle, run) = train(
        &dir,
        include_str!("../../../experiments/vehicle.toml"),
        "vehicle",
        30,
    );
    check_run(&dir, &vehicle, &run);
    let pendulum = greedy_policy(
        include_str!("../../../experiments/pendulum.toml"),
        "[15.0]",
        "tanh",
    );
    let (pendulum, run) = train(&dir, &pendulum, "pendulum-greedy", 40);
    check_run(&dir, &pendulum, &run);
}
