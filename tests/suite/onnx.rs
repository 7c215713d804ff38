//! ONNX export (`tpi export --format onnx`) checked by a runtime tpi did not
//! write: every model is loaded and run by tract at 100 random states of
//! the state set, and its output held to the library's own evaluation of
//! the same law (in f64, from the same weights) within 1e-6 relative, and
//! to `tpi act`; every model is read back with the protobuf crate for its
//! opset, its input and output and its metadata.

use crate::common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use common::{assert_input_error, f64_compute, network_of, ok, rng, scratch, tpi};
use onnx_protobuf::tensor_shape_proto::dimension;
use onnx_protobuf::{Message, ModelProto, type_proto};
use rand::Rng;
use tract_onnx::prelude::*;

use tpi::approximator::{
    Activation, Approximator, GreedyConfig, Head, LinearMap, Mirror, Mlp, MlpConfig, Policy,
    PriorForm, PriorValue, PriorValues, QuadraticValue, Saturation, Value,
};
use tpi::closed_loop::{GreedyLaw, Law};
use tpi::compute::{Compute, Precision, to_vec};
use tpi::evaluation::audit::controller::{self, ControllerSpec, greedy_law};
use tpi::experiment::Experiment;
use tpi::io::onnx::{self as export, Source};
use tpi::plant::{self, PlantConfig};
use tpi::trainer::networks::{self, Weights};

/// States each model is evaluated at.
const ROWS: usize = 100;

/// The largest error allowed, relative to the reference's magnitude.
const TOLERANCE: f64 = 1e-6;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `ROWS` states drawn uniformly from the experiment's state set bounds.
fn states(experiment: &Experiment, seed: u64) -> Vec<f64> {
    let (lower, upper) = (&experiment.state_set.lower, &experiment.state_set.upper);
    let mut rng = rng(seed);
    (0..ROWS)
        .flat_map(|_| {
            lower
                .iter()
                .zip(upper)
                .map(|(l, u)| rng.random_range(*l..*u))
                .collect::<Vec<_>>()
        })
        .collect()
}

/// The model run by tract on `xs` (`rows x n`, row-major): its output,
/// row-major, and its column count.
fn run(path: &Path, xs: &[f64], n: usize) -> (Vec<f64>, usize) {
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
    let output = outputs[0].to_array_view::<f32>().unwrap();
    assert_eq!(output.shape()[0], rows, "{}: rows", path.display());
    let k = output.shape()[1];
    (output.iter().map(|v| *v as f64).collect(), k)
}

/// The model's protobuf, read back: opset 13, one input `x` `[batch, n]`
/// with a named batch dimension, one output `output` `[batch, k]`; its
/// metadata.
fn read_back(path: &Path, n: usize, output: &str, k: usize) -> BTreeMap<String, String> {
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
    assert_eq!(graph.input.len(), 1);
    assert_eq!(graph.input[0].name, "x");
    assert_eq!(shape(&graph.input[0]), ["batch".to_string(), n.to_string()]);
    assert_eq!(graph.output.len(), 1);
    assert_eq!(graph.output[0].name, output);
    assert_eq!(shape(&graph.output[0]), ["batch".to_string(), k.to_string()]);
    model
        .metadata_props
        .iter()
        .map(|p| (p.key.clone(), p.value.clone()))
        .collect()
}

/// `onnx` within [`TOLERANCE`] of `reference` relative to the reference's
/// largest magnitude in each column (a column that is zero at one state
/// is held to its scale, not to zero).
fn assert_matches(what: &str, onnx: &[f64], reference: &[f64], k: usize) {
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
fn mlp_in(mlp: &Mlp, compute: &Compute) -> Mlp {
    let (layers, scale, activation, head) = mlp.values();
    let mirror = mlp.mirror().map(|m| {
        let (r, s) = m.signs();
        Mirror::new(&r, &s, compute)
    });
    Mlp::from_values(layers, scale, activation, head, compute).with_mirror(mirror)
}

fn policy_in(policy: &Policy, compute: &Compute) -> Policy {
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

fn value_in(value: &Value, n: usize, compute: &Compute) -> Value {
    match value {
        Value::Quadratic(q) => {
            Value::Quadratic(QuadraticValue::from_weights(&to_vec(q.omega.val()), n, compute))
        }
        Value::Mlp(mlp) => Value::Mlp(mlp_in(mlp, compute)),
        Value::Prior(p) => Value::Prior(PriorValue::new(
            mlp_in(&p.network, compute),
            p.values(),
            compute,
        )),
    }
}

/// A small run of the experiment text `text` (hidden layers `[8, 8]`, 16
/// agents) for `iterations`, in `dir/<name>`: the experiment and the run.
fn train(dir: &Path, text: &str, name: &str, iterations: usize) -> (Experiment, PathBuf) {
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
fn names(metadata: &BTreeMap<String, String>, key: &str) -> Vec<String> {
    let list: serde_json::Value = serde_json::from_str(&metadata[key]).unwrap();
    list.as_array()
        .unwrap()
        .iter()
        .map(|v| v["name"].as_str().unwrap().to_string())
        .collect()
}

/// The metadata every model carries, and what it says of its source.
fn assert_metadata(metadata: &BTreeMap<String, String>, experiment: &Experiment, role: &str) {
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
    ] {
        assert!(metadata.contains_key(key), "metadata lacks `{key}`: {metadata:?}");
    }
    assert_eq!(metadata["experiment"], experiment.name);
    assert_eq!(metadata["role"], role);
    assert_eq!(metadata["tpi_version"], env!("CARGO_PKG_VERSION"));
    let labels = plant::build(&experiment.plant, &f64_compute()).labels().clone();
    let states: Vec<String> = labels.states.iter().map(|(n, _)| n.clone()).collect();
    assert_eq!(names(metadata, "inputs"), states);
    let point: serde_json::Value = serde_json::from_str(&metadata["operating_point"]).unwrap();
    let x_e: Vec<f64> = serde_json::from_value(point["state"].clone()).unwrap();
    assert_eq!(
        x_e,
        plant::build(&experiment.plant, &f64_compute()).operating_point().state
    );
}

/// Export every network of `run` as ONNX and hold each model to the
/// library in f64 at `ROWS` states, and the policy to `tpi act` at three.
fn check_run(dir: &Path, experiment: &Experiment, run: &Path) {
    let out = dir.join("model.onnx");
    ok(&[
        "export",
        "--checkpoint",
        s(run),
        "--what",
        "all",
        "--format",
        "onnx",
        "--out",
        s(&out),
    ]);
    let loaded = networks::load_checkpoint(run, Weights::Last).unwrap();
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
    }
    // The policy as `tpi act` prints it (the run's precision), at three states.
    let policy = dir.join("model.policy.onnx");
    let (onnx, m) = run(&policy, &xs[..3 * dims.n], dims.n);
    let mut acted = Vec::new();
    for row in xs.chunks(dims.n).take(3) {
        let state: Vec<String> = row.iter().map(|v| format!("{:e}", *v as f32)).collect();
        let act = ok(&["act", "--policy", s(run), "--state", &state.join(","), "--json"]);
        let act: serde_json::Value = serde_json::from_str(&act).unwrap();
        acted.extend(serde_json::from_value::<Vec<f64>>(act["control"].clone()).unwrap());
    }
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
fn an_aircraft_run_exports_as_onnx_equal_to_tpi() {
    let dir = scratch("onnx-aircraft");
    let (experiment, run) = train(
        &dir,
        include_str!("../../experiments/aircraft.toml"),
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
        include_str!("../../experiments/vehicle-network.toml"),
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
        include_str!("../../experiments/nonlinear-exact.toml"),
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
        include_str!("../../experiments/pendulum.toml"),
        "pendulum",
        60,
    );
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
        include_str!("../../experiments/vehicle.toml"),
        "vehicle",
        30,
    );
    check_run(&dir, &vehicle, &run);
    let pendulum = greedy_policy(
        include_str!("../../experiments/pendulum.toml"),
        "[15.0]",
        "tanh",
    );
    let (pendulum, run) = train(&dir, &pendulum, "pendulum-greedy", 40);
    check_run(&dir, &pendulum, &run);
}

/// The controller `spec` of `experiment` exported as ONNX, held to the
/// library's law in f64 and in the experiment's precision (what the audit
/// drives) at `ROWS` states.
fn check_controller(dir: &Path, experiment: &str, spec: &str, file: &str) {
    let out = dir.join(file);
    ok(&[
        "export",
        "--controller",
        spec,
        "--experiment",
        experiment,
        "--format",
        "onnx",
        "--out",
        s(&out),
    ]);
    let experiment = Experiment::load(experiment).unwrap();
    let dims = experiment.plant.dims();
    let metadata = read_back(&out, dims.n, "u", dims.m);
    assert_metadata(&metadata, &experiment, "policy");
    assert!(!metadata.contains_key("iteration"), "a law has no iteration");
    let xs = states(&experiment, 11);
    let spec = ControllerSpec::parse(spec).unwrap();
    let (onnx, m) = run(&out, &xs, dims.n);
    assert_eq!(m, dims.m);
    for (label, compute) in [
        ("f64", f64_compute()),
        ("the run's precision", controller::compute_for(&experiment)),
    ] {
        let law = controller::load(&spec, &experiment, &compute).unwrap().law;
        let reference = to_vec(law.control(compute.tensor(xs.clone(), ROWS, dims.n)));
        assert_matches(
            &format!("{} {file} ({label})", experiment.name),
            &onnx,
            &reference,
            dims.m,
        );
    }
}

#[test]
fn the_riccati_and_formula_controllers_export_as_onnx_equal_to_tpi() {
    let dir = scratch("onnx-laws");
    // Saturated (the vehicle's policy head is a scaled tanh) and not (the aircraft's).
    check_controller(&dir, "vehicle-network", "riccati", "vehicle-riccati.onnx");
    check_controller(&dir, "aircraft", "riccati", "aircraft-riccati.onnx");
    // Every operator and function of the grammar, the pendulum's parameters,
    // constant folding, and a constant control.
    let pendulum = "formula:-g/l*sin(theta) - 2*omega + 0.3*tanh(theta - omega/2) \
        + atan2(theta, omega) - atan2(-omega, theta) + atan(omega) \
        + min(theta, 0.2) - max(omega, -0.1)*abs(theta)^3/(1 + omega^2) \
        + sign(theta)*sqrt(abs(omega))*exp(-theta^2) + log(1 + theta^2) \
        + cos(omega)*tan(theta/4) + asin(theta/3) + acos(omega/10) \
        + sinh(theta/2) - cosh(omega/5) + 2^theta + (2 + theta)^(omega/6) \
        + 3*omega^0 + abs(omega)^1.5 + 1/(3 + omega) - (1 + theta^2)^-2 + theta^5 \
        + max(theta, omega) - min(1, omega)";
    check_controller(&dir, "pendulum", pendulum, "pendulum-formula.onnx");
    check_controller(
        &dir,
        "vehicle-network",
        "formula:-0.5*phi - 0.1*y;-(v_x - 10)",
        "vehicle-formula.onnx",
    );
}

/// A value on the prior of `form` with random weights and the vehicle's
/// mirror.
fn prior(form: PriorForm, compute: &Compute) -> Value {
    let head = match form {
        PriorForm::OnePlus | PriorForm::Unit => Head::Softplus,
        PriorForm::Exp | PriorForm::Anchored => Head::Linear,
    };
    let config = MlpConfig {
        hidden: vec![9, 7],
        activation: Activation::Selu,
        head,
        scale: None,
        prior: None,
        integral: None,
    };
    let mirror = Mirror::new(&[1.0, -1.0, -1.0, -1.0, -1.0], &[1.0], compute);
    let network = network_of(&config, 5, 1, 4, compute).with_mirror(Some(mirror));
    let p: Vec<f64> = (0..25)
        .map(|k| match (k / 5, k % 5) {
            (i, j) if i == j => 2.0 + i as f64,
            (1, 2) | (2, 1) => 0.4,
            _ => 0.0,
        })
        .collect();
    let values = PriorValues {
        p,
        state: vec![10.0, 0.0, 0.0, 0.0, 0.0],
        scale: if form == PriorForm::Anchored { 1.0 } else { 3.7 },
        form,
        floor: if form == PriorForm::Unit { 0.5 } else { 0.0 },
    };
    Value::Prior(PriorValue::new(network, values, compute))
}

#[test]
fn every_prior_form_and_its_greedy_law_export_as_onnx_equal_to_tpi() {
    let dir = scratch("onnx-forms");
    let compute = f64_compute();
    let experiment = Experiment::load("vehicle").unwrap();
    let model = plant::build(&experiment.plant, &compute);
    let source = Source {
        experiment: "forms".into(),
        trained: None,
        precision: Precision::F64,
        states: model.labels().states.clone(),
        point: model.operating_point(),
    };
    let controls = model.labels().controls.clone();
    let xs = states(&experiment, 5);
    let x = || compute.tensor(xs.clone(), ROWS, 5);
    let model: Arc<dyn plant::Plant> = Arc::from(model);
    for form in [
        PriorForm::OnePlus,
        PriorForm::Unit,
        PriorForm::Exp,
        PriorForm::Anchored,
    ] {
        let value = prior(form, &compute);
        let path = dir.join(format!("{}.onnx", form.name()));
        export::value(&source, &value).write(&path).unwrap();
        read_back(&path, 5, "V", 1);
        let (onnx, _) = run(&path, &xs, 5);
        let reference = to_vec(value.valid().forward(x()));
        assert_matches(&format!("V {}", form.name()), &onnx, &reference, 1);
        for saturation in [Saturation::Clip, Saturation::Tanh] {
            let config = GreedyConfig {
                bound: Some(vec![0.35, 5.0]),
                saturation,
            };
            let law = GreedyLaw::new(model.clone(), &config, value.clone(), &compute).unwrap();
            let path = dir.join(format!("{}-{}.onnx", form.name(), saturation.name()));
            export::greedy(&source, &config, &experiment.plant, &value, &controls)
                .unwrap()
                .write(&path)
                .unwrap();
            read_back(&path, 5, "u", 2);
            let (onnx, _) = run(&path, &xs, 5);
            let reference = to_vec(Law::Greedy(law).valid().control(x()));
            assert_matches(
                &format!("greedy {} {}", form.name(), saturation.name()),
                &onnx,
                &reference,
                2,
            );
        }
    }
    // Unbounded, on the linear aircraft (a constant B) and `nonlinear-exact`.
    for name in ["aircraft", "nonlinear-exact"] {
        let experiment = Experiment::load(name).unwrap();
        let model = plant::build(&experiment.plant, &compute);
        let n = model.dims().n;
        let config = MlpConfig {
            hidden: vec![6],
            activation: Activation::Tanh,
            head: Head::Softplus,
            scale: None,
            prior: None,
            integral: None,
        };
        let value = Value::Mlp(network_of(&config, n, 1, 9, &compute));
        let source = Source {
            experiment: name.into(),
            states: model.labels().states.clone(),
            point: model.operating_point(),
            ..source.clone()
        };
        let config = GreedyConfig {
            bound: None,
            saturation: Saturation::Clip,
        };
        let path = dir.join(format!("{name}-greedy.onnx"));
        export::greedy(&source, &config, &experiment.plant, &value, &model.labels().controls)
            .unwrap()
            .write(&path)
            .unwrap();
        let xs = states(&experiment, 6);
        let (onnx, m) = run(&path, &xs, n);
        let law = GreedyLaw::new(Arc::from(model), &config, value, &compute).unwrap();
        let reference = to_vec(Law::Greedy(law).valid().control(compute.tensor(xs, ROWS, n)));
        assert_matches(&format!("{name} greedy"), &onnx, &reference, m);
    }
}

#[test]
fn a_greedy_law_whose_plant_cannot_be_written_is_a_one_line_error() {
    let compute = f64_compute();
    let mut experiment = Experiment::load("vehicle").unwrap();
    let PlantConfig::Vehicle(vehicle) = &mut experiment.plant else {
        panic!("the vehicle")
    };
    vehicle.model = plant::VehicleModel::Full;
    let model = plant::build(&experiment.plant, &compute);
    let source = Source {
        experiment: "full".into(),
        trained: None,
        precision: Precision::F32,
        states: model.labels().states.clone(),
        point: model.operating_point(),
    };
    let error = export::greedy(
        &source,
        &experiment.greedy_config(),
        &experiment.plant,
        &prior(PriorForm::OnePlus, &compute),
        &model.labels().controls,
    )
    .unwrap_err();
    assert_eq!(error.exit_code(), 2);
    assert!(error.to_string().contains("full vehicle"), "{error}");

    let dir = scratch("onnx-errors");
    let out = dir.join("u.onnx");
    let export = |args: &[&str]| {
        let mut all = vec!["export", "--out", s(&out)];
        all.extend(args);
        tpi(&all)
    };
    assert_input_error(
        &export(&["--controller", "riccati", "-e", "aircraft"]),
        &["--controller `riccati`", "--format onnx"],
    );
    assert_input_error(
        &export(&["--controller", "greedy:nowhere", "-e", "aircraft", "--format", "onnx"]),
        &["expected `riccati` or `formula:EXPR`"],
    );
    assert_input_error(
        &export(&["--controller", "formula:x1 +", "-e", "aircraft", "--format", "onnx"]),
        &["formula"],
    );
    assert_input_error(
        &export(&["--controller", "riccati", "-e", "aircraft", "--format", "onnx", "--what", "all"]),
        &["--what policy"],
    );
    assert!(!out.exists(), "a refused export writes nothing");
    // Without --experiment, clap refuses (exit code 2).
    assert_eq!(export(&["--controller", "riccati"]).status.code(), Some(2));
}
