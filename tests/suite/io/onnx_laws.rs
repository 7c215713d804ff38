//! ONNX export of the laws that are not a trained run's networks: the
//! Riccati and formula controllers, every prior form and its greedy law (at
//! the state's and the operating point's `B`), and the one-line errors of
//! what cannot be written.

use std::path::Path;
use std::sync::Arc;

use burn::module::Module;

use crate::common::s;
use crate::common::{assert_input_error, f64_compute, mlp_config, network_of, ok, scratch, tpi};
use crate::io::onnx::{ROWS, assert_matches, assert_metadata, read_back, run, states};

use tpi::approximator::{
    Activation, Approximator, GreedyConfig, Head, InputMatrix, Mirror, PriorForm, PriorValue,
    PriorValues, Saturation, Value, default_newton_steps,
};
use tpi::experiment::Experiment;
use tpi::foundation::compute::{Compute, Precision, to_vec};
use tpi::io::controller::{self, ControllerSpec};
use tpi::io::onnx::{self as export, Source};
use tpi::iteration::closed_loop::{GreedyLaw, Law};
use tpi::problem::plant::{self, PlantConfig};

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
    assert!(
        !metadata.contains_key("iteration"),
        "a law has no iteration"
    );
    assert_eq!(metadata["arithmetic"], "float32");
    let xs = states(&experiment, 11);
    let spec = ControllerSpec::parse(spec).unwrap();
    let (onnx, m) = run(&out, &xs, dims.n);
    assert_eq!(m, dims.m);
    for (label, compute) in [
        ("f64", f64_compute()),
        (
            "the run's precision",
            tpi::evaluation::audit::controller::compute_for(&experiment),
        ),
    ] {
        let law = controller::load(&spec, &experiment, &compute).unwrap().law;
        let reference = to_vec(law.control(compute.tensor(xs.clone(), ROWS, dims.n)));
        assert_matches(
            &format!("{} {file} ({label})", experiment.name),
            &onnx,
            &reference,
            dims.m,
        );
        // tpi reads the model back as the same law.
        let read = tpi::io::export::read_policy(&out, |_| compute.clone())
            .unwrap()
            .law;
        let again = to_vec(read.control(compute.tensor(xs.clone(), ROWS, dims.n)));
        assert_matches(
            &format!("{} {file} read back ({label})", experiment.name),
            &again,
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
    let config = mlp_config(&[9, 7], Activation::Selu, head);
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
        scale: if form == PriorForm::Anchored {
            1.0
        } else {
            3.7
        },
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
        let laws = [Saturation::Clip, Saturation::Tanh]
            .into_iter()
            .flat_map(|s| [InputMatrix::State, InputMatrix::OperatingPoint].map(|i| (s, i)));
        for (saturation, input) in laws {
            let config = GreedyConfig {
                bound: Some(vec![0.35, 5.0]),
                saturation,
                input,
                newton_steps: default_newton_steps(),
            };
            let law = GreedyLaw::new(model.clone(), &config, value.clone(), &compute).unwrap();
            let path = dir.join(format!("{}-{saturation:?}-{input:?}.onnx", form.name()));
            export::greedy(&source, &config, &experiment.plant, &value, &controls)
                .unwrap()
                .write(&path)
                .unwrap();
            // The greedy law's `B' dV/dx` in float64 inside: float32 rounds
            // it by 2e-6 of the scale.
            assert_eq!(read_back(&path, 5, "u", 2)["arithmetic"], "float64");
            let (onnx, _) = run(&path, &xs, 5);
            let reference = to_vec(Law::Greedy(law).valid().control(x()));
            assert_matches(
                &format!("greedy {} {saturation:?} {input:?}", form.name()),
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
        let config = mlp_config(&[6], Activation::Tanh, Head::Softplus);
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
            input: InputMatrix::State,
            newton_steps: default_newton_steps(),
        };
        let path = dir.join(format!("{name}-greedy.onnx"));
        export::greedy(
            &source,
            &config,
            &experiment.plant,
            &value,
            &model.labels().controls,
        )
        .unwrap()
        .write(&path)
        .unwrap();
        let xs = states(&experiment, 6);
        let (onnx, m) = run(&path, &xs, n);
        let law = GreedyLaw::new(Arc::from(model), &config, value, &compute).unwrap();
        let reference = to_vec(
            Law::Greedy(law)
                .valid()
                .control(compute.tensor(xs, ROWS, n)),
        );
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
        // B(x) of the full model cannot be written; B(x_e) could.
        &GreedyConfig {
            input: InputMatrix::State,
            ..experiment.greedy_config()
        },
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
    let safetensors = dir.join("u.safetensors");
    assert_input_error(
        &tpi(&[
            "export",
            "--out",
            s(&safetensors),
            "--controller",
            "riccati",
            "-e",
            "aircraft",
        ]),
        &["--controller `riccati`", "ONNX only"],
    );
    assert!(!safetensors.exists(), "a refused export writes nothing");
    // The extension and --format must agree.
    assert_input_error(
        &export(&[
            "--controller",
            "riccati",
            "-e",
            "aircraft",
            "--format",
            "safetensors",
        ]),
        &["u.onnx", "extension says onnx", "--format says safetensors"],
    );
    assert_input_error(
        &export(&[
            "--controller",
            "greedy:nowhere",
            "-e",
            "aircraft",
            "--format",
            "onnx",
        ]),
        &["expected `riccati` or `formula:EXPR`"],
    );
    // A formula's error is its line with the formula and a caret under the column.
    let bad = export(&[
        "--controller",
        "formula:x1 +",
        "-e",
        "aircraft",
        "--format",
        "onnx",
    ]);
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.starts_with("error: --controller formula:x1 +") && stderr.contains('^'),
        "{stderr}"
    );
    assert_input_error(
        &export(&[
            "--controller",
            "riccati",
            "-e",
            "aircraft",
            "--format",
            "onnx",
            "--what",
            "all",
        ]),
        &["--what policy"],
    );
    assert!(!out.exists(), "a refused export writes nothing");
    // Without --experiment, clap refuses (exit code 2).
    assert_eq!(export(&["--controller", "riccati"]).status.code(), Some(2));
}

/// Formats are named by the extension (or `--format`, which must agree),
/// and a model tpi did not write is refused in one line that names what
/// it reads.
#[test]
fn formats_follow_the_extension_and_a_foreign_model_is_refused() {
    let dir = scratch("formats");
    let controller = ["--controller", "riccati", "-e", "pendulum"];
    let export = |out: &Path, extra: &[&str]| {
        let mut args = vec!["export", "--out", s(out)];
        args.extend(controller);
        args.extend(extra);
        tpi(&args)
    };
    // `.onnx` alone writes ONNX: the model reads back with tract.
    let model = dir.join("r.onnx");
    assert!(export(&model, &[]).status.success());
    let (_, m) = run(&model, &[0.5, 0.0], 2);
    assert_eq!(m, 1);
    // No extension and no --format: refused, nothing written.
    let bare = dir.join("r");
    assert_input_error(
        &export(&bare, &[]),
        &["--out", ".safetensors, .onnx or .json"],
    );
    assert!(!bare.exists());
    // `--format json --out j.json`: the JSON there, the tensors beside it.
    let run_dir = dir.join("run");
    ok(&[
        "train",
        "-e",
        "pendulum",
        "--agents",
        "16",
        "--iterations",
        "5",
        "--quiet",
        "--out",
        s(&run_dir),
    ]);
    let json = dir.join("j.json");
    let said = ok(&[
        "export",
        "--checkpoint",
        s(&run_dir),
        "--format",
        "json",
        "--out",
        s(&json),
    ]);
    assert!(
        said.contains("j.safetensors") && said.contains("j.json"),
        "{said}"
    );
    assert!(json.is_file() && dir.join("j.safetensors").is_file());
    let text = std::fs::read_to_string(&json).unwrap();
    assert!(text.trim_start().starts_with('{'), "j.json holds JSON");
    // An ONNX model of someone else's.
    let foreign = dir.join("foreign.onnx");
    let bytes = onnx_protobuf::Message::write_to_bytes(&onnx_protobuf::ModelProto {
        ir_version: 7,
        producer_name: "elsewhere".into(),
        ..Default::default()
    })
    .unwrap();
    std::fs::write(&foreign, bytes).unwrap();
    assert_input_error(
        &tpi(&["act", "--policy", s(&foreign), "--state", "0.5,0"]),
        &["foreign.onnx", "tpi did not write", ".safetensors", ".onnx"],
    );
    assert_input_error(
        &tpi(&["audit", "-e", "pendulum", "-c", s(&foreign)]),
        &["foreign.onnx", "tpi did not write"],
    );
}
