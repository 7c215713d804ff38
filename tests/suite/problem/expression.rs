//! The expression plant (`kind = "expression"`) against independent truth:
//! the built-in linear plant and vehicle it rewrites, Rust's f64 functions
//! and central differences (bad input: `expression_errors.rs`).

use crate::common;

use std::collections::BTreeMap;

use burn::module::Module;
use burn::tensor::Tensor;
use common::{assert_close, f64_compute, host, ok, random, rng, scratch};
use rand::Rng;
use tpi::approximator::Approximator;
use tpi::evaluation::compare_with_gare;
use tpi::experiment::Experiment;
use tpi::foundation::compute::{BackendKind, Compute, Precision};
use tpi::iteration::closed_loop::regulate;
use tpi::problem::plant::{self, ExpressionPlantConfig, Plant, PlantConfig, linearise};
use tpi::trainer::Trainer;

pub(crate) const PENDULUM: &str = include_str!("../../../experiments/pendulum.toml");

/// `[rows, cols]` of uniform values in `[low_j, high_j]` per column, and the host copy.
fn uniform_in(
    compute: &Compute,
    rng: &mut rand_chacha::ChaCha8Rng,
    rows: usize,
    bounds: &[(f64, f64)],
) -> (Tensor<2>, Vec<f64>) {
    let v: Vec<f64> = (0..rows)
        .flat_map(|_| {
            bounds
                .iter()
                .map(|&(a, b)| rng.random_range(a..b))
                .collect::<Vec<_>>()
        })
        .collect();
    (compute.tensor(v.clone(), rows, bounds.len()), v)
}

pub(crate) fn terms(
    plant: &dyn Plant,
    x: &Tensor<2>,
    u: &Tensor<2>,
    w: &Tensor<2>,
) -> (Vec<f64>, Vec<f64>) {
    let (f, l) = plant.terms(x.clone(), u.clone(), w.clone());
    (host(f), host(l))
}

#[test]
fn aircraft_expression_is_the_linear_aircraft() {
    let compute = f64_compute();
    let linear = Experiment::load("aircraft").unwrap();
    let written = Experiment::load("aircraft-expression").unwrap();
    // Detected linear: the same matrices, to the bit.
    let (PlantConfig::Linear(matrices), Some(detected)) =
        (&linear.plant, written.plant.as_linear())
    else {
        panic!("aircraft is linear and aircraft-expression is detected so")
    };
    assert_eq!(
        (
            &detected.a,
            &detected.b,
            &detected.d,
            &detected.q,
            &detected.r
        ),
        (
            &matrices.a,
            &matrices.b,
            &matrices.d,
            &matrices.q,
            &matrices.r
        )
    );
    let (a, b) = (
        plant::build(&linear.plant, &compute),
        plant::build(&written.plant, &compute),
    );
    let mut g = rng(1);
    let (x, _) = random(&compute, &mut g, 64, 3, 2.0);
    let (u, _) = random(&compute, &mut g, 64, 1, 2.0);
    let (w, _) = random(&compute, &mut g, 64, 1, 2.0);
    let (fa, la) = terms(a.as_ref(), &x, &u, &w);
    let (fb, lb) = terms(b.as_ref(), &x, &u, &w);
    assert_close("F", &fb, &fa, 1e-12);
    assert_close("l", &lb, &la, 1e-12);
    let (fd, ld) = (
        host(b.dynamics(x.clone(), u.clone(), w.clone())),
        host(b.utility(x, u, w)),
    );
    assert_eq!(
        (fd, ld),
        (fb, lb),
        "dynamics and utility alone are terms' values"
    );
}

/// The last iterate's and the average's theta errors of a whole run.
fn theta_errors(experiment: &Experiment) -> (f64, f64) {
    let mut trainer = Trainer::new(experiment).unwrap();
    trainer
        .run(experiment.iterations, None, None, &mut ())
        .unwrap();
    let plant = experiment.plant.as_linear().expect("a linear plant");
    let error = |policy: &tpi::approximator::Policy, disturbance: &tpi::approximator::Policy| {
        compare_with_gare(
            &plant,
            &policy.linear_weights().unwrap(),
            &disturbance.linear_weights().unwrap(),
        )
        .unwrap()
        .theta_rel_error
    };
    let last = error(
        trainer.policy().expect("a policy network"),
        trainer.disturbance().unwrap(),
    );
    let average = trainer
        .averages()
        .expect("aircraft averages")
        .networks
        .clone();
    (
        last,
        error(
            average.policy.as_ref().unwrap(),
            average.disturbance.as_ref().unwrap(),
        ),
    )
}

#[test]
fn aircraft_expression_trains_to_the_aircraft_s_theta_error() {
    for precision in [Precision::F64, Precision::F32] {
        let [mut linear, mut written] =
            ["aircraft", "aircraft-expression"].map(|e| Experiment::load(e).unwrap());
        linear.precision = precision;
        written.precision = precision;
        let (a, b) = (theta_errors(&linear), theta_errors(&written));
        match precision {
            // Sums of products in another order: the runs agree to rounding.
            Precision::F64 => {
                for (x, y) in [(a.0, b.0), (a.1, b.1)] {
                    assert!((x - y).abs() <= 1e-9 * y, "{a:?} vs {b:?}");
                }
            }
            // f32 rounding makes two runs of the same noise level.
            Precision::F32 => {
                assert!(a.1 < 1e-3 && b.1 < 1e-3, "averaged errors {a:?} vs {b:?}");
                assert!((a.0 - b.0).abs() < 1e-3, "last iterates {a:?} vs {b:?}");
            }
        }
    }
}

/// Random states in the vehicle's state set, controls and slopes.
pub(crate) fn vehicle_batch(compute: &Compute, seed: u64) -> [Tensor<2>; 3] {
    let mut g = rng(seed);
    let x = uniform_in(
        compute,
        &mut g,
        128,
        &[
            (5.0, 15.0),
            (-3.0, 3.0),
            (-2.0, 2.0),
            (-1.0, 1.0),
            (-4.0, 4.0),
        ],
    );
    let u = uniform_in(compute, &mut g, 128, &[(-0.35, 0.35), (-5.0, 5.0)]);
    let w = uniform_in(compute, &mut g, 128, &[(-0.2, 0.2)]);
    [x.0, u.0, w.0]
}

/// `vehicle-expression` with its cost as `Q` and `R` about `x_e`.
const VEHICLE_QR: &str = "Q = [[0.5, 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0.1, 0, 0], [0, 0, 0, 36, 0], [0, 0, 0, 0, 20]]\nR = [[0.1, 0], [0, 0.3]]";

#[test]
fn vehicle_expression_gives_the_built_in_vehicle_s_terms_in_both_precisions() {
    let built_in = Experiment::load("vehicle").unwrap();
    let text = include_str!("../../../experiments/vehicle-expression.toml");
    let cost = text.lines().find(|l| l.starts_with("cost = ")).unwrap();
    let written = [
        Experiment::load("vehicle-expression").unwrap(),
        Experiment::from_toml(&text.replacen(cost, VEHICLE_QR, 1), "qr.toml").unwrap(),
    ];
    for ((precision, tol), written) in [(Precision::F64, 1e-9), (Precision::F32, 2e-5)]
        .into_iter()
        .flat_map(|p| written.iter().map(move |w| (p, w)))
    {
        let compute = Compute::new(BackendKind::Flex, precision);
        let [x, u, w] = vehicle_batch(&compute, 2);
        let b = plant::build(&written.plant, &compute);
        let (fb, lb) = terms(b.as_ref(), &x, &u, &w);
        // Against the fused kernel and the built-in's plain tensor expressions.
        for reference in [compute.clone(), compute.clone().plain_ops()] {
            let a = plant::build(&built_in.plant, &reference);
            let (fa, la) = terms(a.as_ref(), &x, &u, &w);
            assert_close(&format!("F {precision:?}"), &fb, &fa, tol);
            assert_close(&format!("l {precision:?}"), &lb, &la, tol);
        }
    }
}

/// Gradients of `sum(F .* c) + sum(l .* d)` in `u` and `w`, random `c`, `d`.
fn input_gradients(plant: &dyn Plant, compute: &Compute, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let [x, u, w] = vehicle_batch(compute, seed).map(|t| t.autodiff());
    let (u, w) = (u.require_grad(), w.require_grad());
    let mut g = rng(seed + 1);
    let (c, _) = random(compute, &mut g, 128, 5, 1.0);
    let (d, _) = random(compute, &mut g, 128, 1, 1.0);
    let (f, l) = plant.terms(x, u.clone(), w.clone());
    let grads = ((f * c.autodiff()).sum() + (l * d.autodiff()).sum()).backward();
    (host(u.grad(&grads).unwrap()), host(w.grad(&grads).unwrap()))
}

#[test]
fn vehicle_expression_gradients_in_u_and_w_are_the_built_in_s() {
    let compute = f64_compute();
    let written = plant::build(
        &Experiment::load("vehicle-expression").unwrap().plant,
        &compute,
    );
    let (du, dw) = input_gradients(written.as_ref(), &compute, 3);
    for reference in [compute.clone(), compute.clone().plain_ops()] {
        let built_in = plant::build(&Experiment::load("vehicle").unwrap().plant, &reference);
        let (eu, ew) = input_gradients(built_in.as_ref(), &reference, 3);
        assert_close("dL/du", &du, &eu, 1e-9);
        assert_close("dL/dw", &dw, &ew, 1e-9);
    }
}

#[test]
fn vehicle_expression_linearises_as_the_built_in_vehicle() {
    let compute = f64_compute();
    let [a, b] = ["vehicle", "vehicle-expression"]
        .map(|e| plant::build(&Experiment::load(e).unwrap().plant, &compute));
    // Q and R from the cost formula's second derivatives: exactly the weights.
    assert_eq!(a.operating_point(), b.operating_point());
    let (la, lb) = (
        linearise(a.as_ref(), &compute),
        linearise(b.as_ref(), &compute),
    );
    for (m, n) in [(&la.a, &lb.a), (&la.b, &lb.b), (&la.d, &lb.d)] {
        assert!((m - n).norm() <= 1e-12 * m.norm(), "{m} vs {n}");
    }
    assert!(
        Experiment::load("vehicle-expression")
            .unwrap()
            .plant
            .as_linear()
            .is_none()
    );
}

/// A two-state plant whose first formula is `formula`.
fn plant_with(formula: &str) -> PlantConfig {
    PlantConfig::Expression(ExpressionPlantConfig {
        states: vec!["x".into(), "y".into()],
        state_units: vec![],
        controls: vec!["u".into()],
        control_units: vec![],
        disturbances: vec!["w".into()],
        disturbance_units: vec![],
        dynamics: vec![formula.into(), "u + w".into()],
        cost: Some("x^2 + y^2 + u^2".into()),
        q: None,
        r: None,
        gamma: 1.0,
        parameters: BTreeMap::new(),
        definitions: BTreeMap::new(),
        operating_point: None,
        solution: None,
    })
}

/// A formula and the same function in Rust.
type Case = (&'static str, fn(f64, f64) -> f64);

#[test]
fn every_function_and_operator_matches_f64_and_central_differences() {
    let cases: &[Case] = &[
        ("sin(x)", |x, _| x.sin()),
        ("cos(x) - 1", |x, _| x.cos() - 1.0),
        ("tan(x)", |x, _| x.tan()),
        ("asin(x)", |x, _| x.asin()),
        ("acos(x) - pi/2", |x, _| {
            x.acos() - std::f64::consts::FRAC_PI_2
        }),
        ("atan(x)", |x, _| x.atan()),
        ("atan2(y, x + 2)", |x, y| y.atan2(x + 2.0)),
        ("atan2(y, 2)", |_, y| y.atan2(2.0)),
        ("sinh(x)", |x, _| x.sinh()),
        ("cosh(x) - 1", |x, _| x.cosh() - 1.0),
        ("tanh(x)", |x, _| x.tanh()),
        ("exp(x) - 1", |x, _| x.exp() - 1.0),
        ("log(x + 2) - log(2)", |x, _| (x + 2.0).ln() - 2f64.ln()),
        ("sqrt(x + 1) - 1", |x, _| (x + 1.0).sqrt() - 1.0),
        ("abs(x)*y", |x, y| x.abs() * y),
        ("sign(x)*y", |x, y| x.signum() * y),
        ("min(x, y)", |x, y| x.min(y)),
        ("max(x, y)", |x, y| x.max(y)),
        ("min(x, 0.1)", |x, _| x.min(0.1)),
        ("max(-0.1, x)", |x, _| x.max(-0.1)),
        ("x^3", |x, _| x * x * x),
        ("(x + 2)^-2 - 0.25", |x, _| {
            1.0 / ((x + 2.0) * (x + 2.0)) - 0.25
        }),
        ("(x + 2)^0.5 - sqrt(2)", |x, _| {
            (x + 2.0).sqrt() - 2f64.sqrt()
        }),
        ("2^x - 1", |x, _| 2f64.powf(x) - 1.0),
        ("(x + 2)^(y + 1) - 2", |x, y| (x + 2.0).powf(y + 1.0) - 2.0),
        ("1/(y + 2) - 0.5", |_, y| 1.0 / (y + 2.0) - 0.5),
        ("3 - (x + 3)", |x, _| -x),
        ("x/(y + 2)/2", |x, y| x / (y + 2.0) / 2.0),
        // Precedence: `^` above unary minus above `* /` above `+ -`.
        ("-x^2", |x, _| -(x * x)),
        ("2^-1*x", |x, _| 0.5 * x),
        ("2^3^2*x", |x, _| 512.0 * x),
        ("x**2 - -y", |x, y| x * x + y),
        ("1e-3*x + 2.5E+1*y", |x, y| 1e-3 * x + 25.0 * y),
        ("x - y - x", |_, y| -y),
        ("(x - 2*y)*-3", |x, y| -3.0 * (x - 2.0 * y)),
    ];
    for backend in [BackendKind::Flex, BackendKind::Ndarray] {
        check_cases(cases, &Compute::new(backend, Precision::F64));
    }
}

/// Each formula's values and gradients on `compute` against its closure.
fn check_cases(cases: &[Case], compute: &Compute) {
    let (x, xs) = random(compute, &mut rng(4), 16, 2, 0.5);
    let u = compute.zeros(16, 1);
    for &(formula, f) in cases {
        let config = plant_with(formula);
        config
            .validate()
            .unwrap_or_else(|e| panic!("{formula}: {e:?}"));
        let plant = plant::build(&config, compute);
        let x = x.clone().autodiff().require_grad();
        let xdot = plant
            .dynamics(x.clone(), u.clone(), u.clone())
            .narrow(1, 0, 1);
        let grads = xdot.clone().sum().backward();
        let (values, gradient) = (host(xdot), host(x.grad(&grads).unwrap()));
        let h = 1e-6;
        for (i, p) in xs.chunks(2).enumerate() {
            let (a, b) = (p[0], p[1]);
            assert_close(formula, &[values[i]], &[f(a, b)], 1e-13);
            let fd = [
                (f(a + h, b) - f(a - h, b)) / (2.0 * h),
                (f(a, b + h) - f(a, b - h)) / (2.0 * h),
            ];
            assert_close(
                &format!("d({formula})"),
                &gradient[2 * i..2 * i + 2],
                &fd,
                1e-6,
            );
        }
    }
}

#[test]
fn a_short_pendulum_run_learns_to_hold_it_up() {
    // From 1 rad (57 deg) off upright, released at rest, the closed loop
    // without disturbance comes back within 0.05 rad in 5 s; zero torque
    // lets it fall (|theta| leaves 1.5 rad).
    let mut experiment = Experiment::load("pendulum").unwrap();
    experiment.iterations = 1000;
    let mut trainer = Trainer::new(&experiment).unwrap();
    trainer
        .run(experiment.iterations, None, None, &mut ())
        .unwrap();
    let compute = Compute::new(experiment.backend, experiment.precision);
    let initial = vec![vec![1.0, 0.0], vec![-1.0, 0.0]];
    let path = regulate(
        trainer.plant(),
        &trainer.policy().expect("a policy network").valid(),
        &initial,
        500,
        0.01,
        &compute,
    );
    let last = path.last().unwrap();
    assert!(
        last[0].abs() < 0.05 && last[2].abs() < 0.05,
        "angles after 5 s: {} and {} rad",
        last[0],
        last[2]
    );
}

#[test]
fn the_readme_shows_the_pendulum_s_plant_as_it_is_shipped() {
    let readme = include_str!("../../../README.md");
    let (start, end) = (
        PENDULUM.find("[plant]").unwrap(),
        PENDULUM.find("[state_set]").unwrap(),
    );
    assert!(
        readme.contains(PENDULUM[start..end].trim_end()),
        "README.md's pendulum differs from experiments/pendulum.toml"
    );
}

#[test]
fn a_formula_plant_goes_through_every_command() {
    let dir = scratch("expression-commands");
    let (run, export) = (dir.join("run"), dir.join("policy.safetensors"));
    let (run_s, export_s) = (run.to_str().unwrap(), export.to_str().unwrap());
    let file = dir.join("pendulum.toml");
    std::fs::write(&file, PENDULUM).unwrap();
    let file_s = file.to_str().unwrap();
    ok(&[
        "train",
        "-e",
        file_s,
        "--iterations",
        "20",
        "--quiet",
        "--out",
        run_s,
    ]);
    ok(&["train", "--resume", run_s, "--iterations", "30", "--quiet"]);
    let exported = ok(&[
        "export",
        "--checkpoint",
        run_s,
        "--what",
        "all",
        "--out",
        export_s,
    ]);
    assert!(exported.contains("at iteration 30"), "{exported}");
    let meta = std::fs::read(&export).unwrap();
    let text = String::from_utf8_lossy(&meta);
    assert!(
        text.contains("theta") && text.contains("N m"),
        "names and units in the metadata"
    );
    let act = ok(&["act", "--policy", export_s, "--state", "0.3,0"]);
    assert!(act.starts_with("u = ") && act.contains("N m"), "{act}");
    ok(&["plot", run_s]);
    assert!(run.join("learning.png").exists());
    let bench = ok(&[
        "bench",
        "-e",
        file_s,
        "--iterations",
        "2",
        "--warmup",
        "1",
        "--json",
    ]);
    let bench: serde_json::Value = serde_json::from_str(&bench).unwrap();
    assert!(bench["plant_ms"].as_f64().unwrap() > 0.0);
    let gare = ok(&["gare", "-e", file_s, "--json"]);
    let gare: serde_json::Value = serde_json::from_str(&gare).unwrap();
    assert_eq!(gare["linearised"]["A"][1][0], 9.81, "g/l, linearised");
    let gare = ok(&["gare", "-e", "aircraft-expression"]);
    assert!(
        gare.contains("exact answer") && !gare.contains("linearised"),
        "{gare}"
    );
}
