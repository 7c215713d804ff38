//! A plant implemented in Rust outside the crate (`PlantConfig::Library`):
//! it trains exactly as the same plant built from a file, the pendulum of
//! `examples/pendulum.rs` (written against the `Plant` trait alone) is the
//! file's pendulum, and a file that only names one is a clear error.

use crate::common;

use burn::tensor::Tensor;
use common::{assert_close, assert_input_error, scratch, tpi};
use tpi::approximator::Approximator;
use tpi::experiment::Experiment;
use tpi::foundation::compute::{Compute, to_vec};
use tpi::foundation::error::Error;
use tpi::problem::plant::{self, LibraryPlantConfig, Plant, PlantConfig, linearise};
use tpi::trainer::Trainer;

/// The example itself: its `Pendulum` is the independent plant (its `main`
/// is the example's, unused here).
#[allow(dead_code)]
#[path = "../../../examples/pendulum.rs"]
mod example;

/// The linear weights after a run.
fn trained(experiment: &Experiment) -> (Vec<f64>, Vec<f64>) {
    let mut trainer = Trainer::new(experiment).unwrap();
    trainer
        .run(experiment.iterations, None, None, &mut ())
        .unwrap();
    (
        trainer
            .policy()
            .expect("a policy network")
            .linear_weights()
            .unwrap(),
        trainer.disturbance().unwrap().linear_weights().unwrap(),
    )
}

#[test]
fn a_library_plant_trains_as_the_same_plant_from_a_file() {
    let mut file = Experiment::load("aircraft").unwrap();
    file.iterations = 1000;
    let mut library = file.clone();
    let config = file.plant.clone();
    library.plant = PlantConfig::Library(LibraryPlantConfig::new(move |compute| {
        plant::build(&config, compute)
    }));
    library.check("test").unwrap();
    let PlantConfig::Library(attached) = &library.plant else {
        unreachable!()
    };
    assert_eq!(attached.states, ["alpha", "q", "delta_e"]);
    assert_eq!(trained(&library), trained(&file), "the same bits");
    // Run folders record it by name.
    assert!(library.to_toml().contains("kind = \"library\""));
}

#[test]
fn a_library_plant_named_in_a_file_is_a_clear_error() {
    let text = include_str!("../../../experiments/aircraft.toml");
    let start = text.find("[plant]").unwrap();
    let end = text.find("[state_set]").unwrap();
    let library = format!(
        "{}[plant]\nkind = \"library\"\nstates = [\"a\", \"b\", \"c\"]\ncontrols = [\"u\"]\ndisturbances = [\"w\"]\n\n{}",
        &text[..start],
        &text[end..]
    );
    match Experiment::from_toml(&library, "library.toml") {
        Err(Error::Input(m)) => assert!(
            m.contains("library.toml: field `plant.kind`")
                && m.contains("cannot build it from a file"),
            "{m}"
        ),
        other => panic!("expected an input error, got {:?}", other.map(|e| e.name)),
    }
    let dir = scratch("library");
    let path = dir.join("library.toml");
    std::fs::write(&path, &library).unwrap();
    let out = dir.join("run");
    assert_input_error(
        &tpi(&[
            "train",
            "-e",
            path.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]),
        &["library.toml", "plant.kind", "examples/pendulum.rs"],
    );
    assert!(!out.exists());
}

/// `(F, l)` of `plant` at the rows `x`, `u`, `w` (`[theta, omega]`, `[u]`, `[w]`), on the host.
fn terms(plant: &dyn Plant, x: &[[f64; 2]], u: &[f64], w: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let compute = Compute::exact();
    let rows = x.len();
    let x = compute.tensor(x.iter().flatten().copied().collect(), rows, 2);
    let (u, w): (Tensor<2>, Tensor<2>) = (
        compute.tensor(u.to_vec(), rows, 1),
        compute.tensor(w.to_vec(), rows, 1),
    );
    let (f, l) = plant.terms(x, u, w);
    (to_vec(f), to_vec(l))
}

/// The pendulum of `experiments/pendulum.toml` (formulas) and of
/// `examples/pendulum.rs` (Rust on tensors) are one plant: the same
/// dimensions, dynamics, utility, input and disturbance directions and
/// linearisation at states across the state set, and both are the
/// textbook pendulum written here on the host.
#[test]
fn the_files_pendulum_is_the_examples_rust_pendulum() {
    let compute = Compute::exact();
    let file = plant::build(&Experiment::load("pendulum").unwrap().plant, &compute);
    let rust = example::Pendulum::new();
    assert_eq!(file.dims(), rust.dims());
    assert_eq!(file.operating_point(), rust.operating_point());
    assert_eq!(file.labels(), rust.labels());
    // States, controls and disturbances across and beyond the state set's box.
    let x = [
        [0.0, 0.0],
        [0.3, -0.7],
        [-1.4, 5.5],
        [1.5, -6.0],
        [2.9, 0.4],
        [-0.05, 3.0],
    ];
    let u = [0.0, 1.5, -12.0, 15.0, -0.3, 4.0];
    let w = [0.0, -2.0, 0.7, 2.0, 1.1, -0.4];
    let (f_file, l_file) = terms(file.as_ref(), &x, &u, &w);
    let (f_rust, l_rust) = terms(&rust, &x, &u, &w);
    assert_close("F: file against the example", &f_file, &f_rust, 1e-12);
    assert_close("l: file against the example", &l_file, &l_rust, 1e-12);
    // The textbook: theta'' = g/l sin theta - c/(m l^2) omega + (u + w)/(m l^2),
    // l = theta^2 + 0.1 omega^2 + 0.1 u^2 - gamma^2 w^2, m = l = 1, g = 9.81, c = 0.1, gamma = 2.
    let f_host: Vec<f64> = (0..x.len())
        .flat_map(|i| {
            let [theta, omega] = x[i];
            [omega, 9.81 * theta.sin() - 0.1 * omega + u[i] + w[i]]
        })
        .collect();
    let l_host: Vec<f64> = (0..x.len())
        .map(|i| {
            let [theta, omega] = x[i];
            theta * theta + 0.1 * omega * omega + 0.1 * u[i] * u[i] - 4.0 * w[i] * w[i]
        })
        .collect();
    assert_close(
        "F: the example against the textbook",
        &f_rust,
        &f_host,
        1e-12,
    );
    assert_close(
        "l: the example against the textbook",
        &l_rust,
        &l_host,
        1e-12,
    );
    // The input and disturbance directions: F(x, 1, 0) - F(x, 0, 0) and F(x, 0, 1) - F(x, 0, 0).
    let (zero, one) = (vec![0.0; x.len()], vec![1.0; x.len()]);
    let direction = |plant: &dyn Plant, u: &[f64], w: &[f64]| -> Vec<f64> {
        let (at, _) = terms(plant, &x, u, w);
        let (base, _) = terms(plant, &x, &zero, &zero);
        at.iter().zip(base).map(|(a, b)| a - b).collect()
    };
    for (what, u, w) in [("input", &one, &zero), ("disturbance", &zero, &one)] {
        let (a, b) = (direction(file.as_ref(), u, w), direction(&rust, u, w));
        assert_close(&format!("the {what} direction"), &a, &b, 1e-12);
        let unit: Vec<f64> = (0..x.len()).flat_map(|_| [0.0, 1.0]).collect();
        assert_close(&format!("the {what} direction is (0, 1)"), &b, &unit, 1e-12);
    }
    let (a, b) = (
        linearise(file.as_ref(), &compute),
        linearise(&rust, &compute),
    );
    for (what, p, q) in [("A", &a.a, &b.a), ("B", &a.b, &b.b), ("D", &a.d, &b.d)] {
        assert_close(what, p.as_slice(), q.as_slice(), 1e-12);
    }
    assert_close("A", a.a.as_slice(), &[0.0, 9.81, 1.0, -0.1], 1e-12);
}

/// The example's Rust pendulum trained through the library is the file's
/// pendulum trained: the same policy, to the bit, after 200 iterations.
#[test]
fn the_examples_rust_pendulum_trains_as_the_files_to_the_bit() {
    let mut file = Experiment::load("pendulum").unwrap();
    file.iterations = 200;
    let mut library = file.clone();
    library.plant = PlantConfig::Library(LibraryPlantConfig::new(|_| {
        Box::new(example::Pendulum::new())
    }));
    library.check("examples/pendulum.rs").unwrap();
    let policy = |experiment: &Experiment| {
        let mut trainer = Trainer::new(experiment).unwrap();
        trainer
            .run(experiment.iterations, None, None, &mut ())
            .unwrap();
        let compute = Compute::new(experiment.backend, experiment.precision);
        let states = vec![1.0, 0.0, -0.5, 2.0, 0.2, -3.0, 0.0, 0.0];
        let policy = trainer.policy().expect("a policy network");
        to_vec(policy.forward(compute.tensor(states, 4, 2)))
    };
    let (a, b) = (policy(&file), policy(&library));
    assert!(
        a.iter().any(|u| u.abs() > 1e-3),
        "a policy that acts: {a:?}"
    );
    assert_eq!(
        b, a,
        "u after 200 iterations: the example's pendulum against the file's"
    );
}
