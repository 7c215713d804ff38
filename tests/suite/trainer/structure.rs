//! The networks' structure: the linearisation of a plant, the Riccati value
//! prior, the mirror symmetry, and `nonlinear-exact`'s plant.

use crate::common;

use burn::module::Module;
use common::{assert_close, central_difference, f64_compute, host, network, random, rng, scratch};
use tpi::approximator::{Activation, Head, MlpConfig};
use tpi::approximator::{
    Approximator, Mirror, Policy, PriorValue, PriorValues, Value, ValueFunction,
};
use tpi::experiment::Experiment;
use tpi::foundation::compute::Compute;
use tpi::io::export::{self, ExportContext};
use tpi::iteration::optimizer::Network;
use tpi::problem::plant::{self, NonlinearExactPlant, Plant, linearise};
use tpi::problem::plant::{NonlinearExactConfig, PlantConfig, SymmetryConfig};
use tpi::trainer::Trainer;

fn config(head: Head) -> MlpConfig {
    common::mlp_config(&[12, 9], Activation::Selu, head)
}

/// The vehicle's mirror: `(R, S_u, S_w)`.
const R: [f64; 5] = [1.0, -1.0, -1.0, -1.0, -1.0];
const S_U: [f64; 2] = [-1.0, 1.0];

/// The study's entries of the vehicle's linearisation at v0 = 10 m/s.
#[test]
fn the_vehicle_linearises_to_the_studys_entries() {
    let experiment = Experiment::load("vehicle").unwrap();
    let PlantConfig::Vehicle(p) = &experiment.plant else {
        panic!("the vehicle")
    };
    let compute = f64_compute();
    let l = linearise(plant::build(&experiment.plant, &compute).as_ref(), &compute);
    assert_eq!(l.point.state, vec![10.0, 0.0, 0.0, 0.0, 0.0]);
    let v0 = 10.0;
    let mut a = [[0.0; 5]; 5];
    a[1][1] = (p.k_f + p.k_r) / (p.m * v0);
    a[1][2] = (p.a * p.k_f - p.b * p.k_r) / (p.m * v0) - v0;
    a[2][1] = (p.a * p.k_f - p.b * p.k_r) / (p.i_zz * v0);
    a[2][2] = (p.a * p.a * p.k_f + p.b * p.b * p.k_r) / (p.i_zz * v0);
    a[3][2] = 1.0;
    a[4][1] = 1.0;
    a[4][3] = v0;
    let mut b = [[0.0; 2]; 5];
    b[0][1] = 1.0;
    b[1][0] = -p.k_f / p.m;
    b[2][0] = -p.a * p.k_f / p.i_zz;
    let mut d = [0.0; 5];
    d[1] = p.g;
    for i in 0..5 {
        assert_close(
            &format!("A row {i}"),
            &l.a.row(i).iter().copied().collect::<Vec<_>>(),
            &a[i],
            1e-12,
        );
        assert_close(
            &format!("B row {i}"),
            &l.b.row(i).iter().copied().collect::<Vec<_>>(),
            &b[i],
            1e-12,
        );
        assert_close(&format!("D row {i}"), &[l.d[(i, 0)]], &[d[i]], 1e-12);
    }
    // The study's rounded figures.
    for (got, want) in [
        (l.a[(1, 1)], -8.18237),
        (l.a[(1, 2)], -8.69213),
        (l.a[(2, 1)], 1.20174),
        (l.a[(2, 2)], -15.69292),
        (l.b[(1, 0)], 47.524),
        (l.b[(2, 0)], 46.288),
    ] {
        assert!((got - want).abs() < 1e-3, "{got} vs the study's {want}");
    }
    // Its game Riccati solution stabilises the linearisation.
    let solution = l.riccati(true).unwrap();
    assert!(solution.relative_residual < 1e-9);
}

#[test]
fn a_linear_plant_linearises_to_its_own_matrices() {
    let experiment = Experiment::load("aircraft").unwrap();
    let PlantConfig::Linear(p) = &experiment.plant else {
        panic!("linear")
    };
    let compute = f64_compute();
    let l = linearise(plant::build(&experiment.plant, &compute).as_ref(), &compute);
    for i in 0..3 {
        assert_eq!(l.a.row(i).iter().copied().collect::<Vec<_>>(), p.a[i]);
        assert_eq!(l.b.row(i).iter().copied().collect::<Vec<_>>(), p.b[i]);
    }
}

/// A prior-carrying value with random weights (and the mirror, when given).
fn prior_value(compute: &Compute, mirror: bool) -> (Value, PriorValues) {
    let mut rng = rng(3);
    let (_, p) = random(compute, &mut rng, 5, 5, 1.0);
    // A symmetric positive definite P = M M' + I, invariant under R.
    let mut sym = vec![0.0; 25];
    for i in 0..5 {
        for j in 0..5 {
            sym[i * 5 + j] = (0..5).map(|k| p[i * 5 + k] * p[j * 5 + k]).sum::<f64>()
                + if i == j { 1.0 } else { 0.0 };
        }
    }
    let sym = tpi::approximator::symmetrised(&sym, &R);
    let values = PriorValues {
        p: sym,
        state: vec![10.0, 0.0, 0.0, 0.0, 0.0],
        scale: 1.0,
        form: tpi::approximator::PriorForm::OnePlus,
        floor: 0.0,
    };
    let net = network(&config(Head::Softplus), 1, 7, compute)
        .with_mirror(mirror.then(|| Mirror::new(&R, &[1.0], compute)));
    (
        Value::Prior(PriorValue::new(net, values.clone(), compute)),
        values,
    )
}

fn states(compute: &Compute, seed: u64) -> (burn::tensor::Tensor<2>, Vec<f64>) {
    let (_, mut x) = random(compute, &mut rng(seed), 7, 5, 1.0);
    for row in x.chunks_mut(5) {
        row[0] += 10.0;
    }
    (compute.tensor(x.clone(), 7, 5), x)
}

#[test]
fn the_priors_tangent_and_gradient_match_central_differences() {
    let compute = f64_compute();
    for mirror in [false, true] {
        let (value, _) = prior_value(&compute, mirror);
        let value = value.valid();
        let (x, xs) = states(&compute, 11);
        let (xdot, xdots) = random(&compute, &mut rng(12), 7, 5, 1.0);
        let (_, vdot) = value.forward_tangent(x.clone(), xdot.clone());
        let h = 1e-6;
        let forward = |moved| host(value.forward(compute.tensor(moved, 7, 5)));
        let fd = central_difference(forward, &xs, &xdots, h);
        assert_close(
            &format!("Vdot (mirror {mirror})"),
            &host(vdot.clone()),
            &fd,
            1e-6,
        );
        assert_close(
            &format!("time_derivative (mirror {mirror})"),
            &host(value.time_derivative(x.clone(), xdot.clone())),
            &host(vdot),
            1e-12,
        );
        let gradient = host(value.input_gradient(x));
        for i in 0..5 {
            let unit: Vec<f64> = (0..xs.len()).map(|k| f64::from(k % 5 == i)).collect();
            let fd = central_difference(forward, &xs, &unit, h);
            let got: Vec<f64> = gradient.chunks(5).map(|r| r[i]).collect();
            assert_close(&format!("dV/dx_{i} (mirror {mirror})"), &got, &fd, 1e-6);
        }
    }
}

#[test]
fn the_prior_is_zero_at_the_operating_point_and_above_q() {
    let compute = f64_compute();
    let (value, values) = prior_value(&compute, true);
    let value = value.valid();
    let at = host(value.forward(compute.tensor(values.state.clone(), 1, 5)));
    assert_eq!(at, vec![0.0]);
    let (x, xs) = states(&compute, 5);
    let v = host(value.forward(x));
    for (row, v) in xs.chunks(5).zip(v) {
        let e: Vec<f64> = row.iter().zip(&values.state).map(|(a, b)| a - b).collect();
        let q: f64 = (0..25).map(|k| e[k / 5] * values.p[k] * e[k % 5]).sum();
        assert!(v >= q * (1.0 - 1e-12), "V {v} below q {q}");
    }
}

#[test]
fn the_mirror_gives_zero_steering_at_the_operating_point_to_the_bit() {
    for compute in [
        f64_compute(),
        Compute::new(Default::default(), Default::default()),
    ] {
        let mut c = config(Head::Tanh);
        c.scale = Some(vec![0.35, 5.0]);
        let policy = network(&c, 2, 9, &compute)
            .with_mirror(Some(Mirror::new(&R, &S_U, &compute)))
            .valid();
        let u = host(policy.forward(compute.tensor(vec![10.0, 0.0, 0.0, 0.0, 0.0], 1, 5)));
        assert_eq!(u[0], 0.0, "delta(x_e)");
        assert_ne!(u[1], 0.0, "a_x is not constrained by the mirror");
        // u(Rx) = S_u u(x).
        let (x, xs) = states(&compute, 21);
        let mirrored: Vec<f64> = xs
            .chunks(5)
            .flat_map(|r| r.iter().zip(R).map(|(a, s)| a * s).collect::<Vec<_>>())
            .collect();
        let u = host(policy.forward(x));
        let u_mirrored = host(policy.forward(compute.tensor(mirrored, 7, 5)));
        let expected: Vec<f64> = u.chunks(2).flat_map(|r| [-r[0], r[1]]).collect();
        assert_close("u(Rx)", &u_mirrored, &expected, 1e-6);
    }
}

#[test]
fn the_trained_vehicle_keeps_zero_steering_at_the_operating_point() {
    for name in ["vehicle", "vehicle-network"] {
        zero_steering_after_training(name);
    }
}

/// `name`'s control (the greedy law, or the policy network) at `x_e` after
/// 30 iterations of a small run.
fn zero_steering_after_training(name: &str) {
    let experiment = common::small_experiment(name);
    let mut trainer = Trainer::new(&experiment).unwrap();
    for _ in 0..30 {
        trainer.iterate().unwrap();
    }
    let compute = Compute::new(experiment.backend, experiment.precision);
    let x_e = compute.tensor(vec![10.0, 0.0, 0.0, 0.0, 0.0], 1, 5);
    let u = host(trainer.law().valid().control(x_e.clone()));
    assert_eq!(u[0], 0.0, "{name}: delta(x_e) after 30 iterations");
    assert_eq!(
        host(trainer.value().valid().forward(x_e)),
        vec![0.0],
        "V(x_e)"
    );
}

#[test]
fn a_symmetry_the_plant_does_not_have_is_refused() {
    let mut experiment = Experiment::load("vehicle").unwrap();
    experiment.symmetry = Some(SymmetryConfig::Mirror {
        states: vec![1.0, -1.0, -1.0, 1.0, -1.0],
        controls: vec![-1.0, 1.0],
        disturbances: vec![-1.0],
    });
    let Err(e) = Trainer::new(&experiment) else {
        panic!("a wrong mirror is accepted")
    };
    let message = e.to_string();
    assert!(
        message.contains("symmetry") && message.contains("not invariant"),
        "{message}"
    );
    // Without the flipped control the steering's sign is wrong too.
    experiment.symmetry = Some(SymmetryConfig::Mirror {
        states: R.to_vec(),
        controls: vec![1.0, 1.0],
        disturbances: vec![-1.0],
    });
    assert!(Trainer::new(&experiment).is_err());
}

#[test]
fn nonlinear_exact_is_its_formulas_and_its_answer_solves_the_game() {
    let compute = f64_compute();
    let config = NonlinearExactConfig { gamma: 2.0 };
    let plant = NonlinearExactPlant::new(&config);
    let (x, xs) = random(&compute, &mut rng(1), 9, 2, 2.0);
    let (u, us) = random(&compute, &mut rng(2), 9, 1, 3.0);
    let (w, ws) = random(&compute, &mut rng(3), 9, 1, 1.0);
    let (f, l) = plant.terms(x, u, w);
    let (f, l) = (host(f), host(l));
    let g2 = 4.0;
    for i in 0..9 {
        let (x1, x2, u, w) = (xs[2 * i], xs[2 * i + 1], us[i], ws[i]);
        let c = (2.0 * x1).cos() + 2.0;
        let f1 = -x1 + x2;
        let f2 = -x1 / 2.0 - x2 / 2.0 * (1.0 + 1.0 / g2 - c * c) + c * u + w;
        assert_close("F", &f[2 * i..2 * i + 2], &[f1, f2], 1e-14);
        assert_close(
            "l",
            &[l[i]],
            &[x1 * x1 + x2 * x2 + u * u - g2 * w * w],
            1e-14,
        );
        // H* = l(x, u*, w*) + dV*/dx . F(x, u*, w*) = 0.
        let (_, us, ws) = plant.solution([x1, x2]);
        let f2s = -x1 / 2.0 - x2 / 2.0 * (1.0 + 1.0 / g2 - c * c) + c * us + ws;
        let h = x1 * x1 + x2 * x2 + us * us - g2 * ws * ws + x1 * f1 + 2.0 * x2 * f2s;
        assert!(h.abs() < 1e-12, "H* = {h}");
    }
    // The linearisation's Riccati solution is V*'s quadratic, diag(0.5, 1).
    let p = linearise(&plant, &compute).riccati(true).unwrap().p;
    assert_close("P", p.as_slice(), &[0.5, 0.0, 0.0, 1.0], 1e-9);
}

/// `V(x)` from an export's metadata alone (no tpi code), f64 files.
fn value_from_metadata(meta: &serde_json::Value, tensors: &serde_json::Value, x: &[f64]) -> f64 {
    let value = &meta["networks"]["value"];
    let tensor = |name: &serde_json::Value| -> Vec<f64> {
        serde_json::from_value(tensors[name.as_str().unwrap()]["values"].clone()).unwrap()
    };
    let z = |x: &[f64]| -> f64 { common::last_layer_from_metadata(value, tensor, x)[0] };
    let mirror = &value["mirror"];
    let signs: Vec<f64> = serde_json::from_value(mirror["inputs"].clone()).unwrap();
    let mirrored: Vec<f64> = x.iter().zip(&signs).map(|(a, s)| a * s).collect();
    let z = (z(x) + z(&mirrored)) / 2.0;
    let s = (1.0 + z.exp()).ln();
    let prior = &value["prior"];
    let p: Vec<Vec<f64>> = serde_json::from_value(prior["P"].clone()).unwrap();
    let state: Vec<f64> = serde_json::from_value(prior["state"].clone()).unwrap();
    let e: Vec<f64> = x.iter().zip(&state).map(|(a, b)| a - b).collect();
    let q: f64 = (0..5)
        .flat_map(|i| (0..5).map(move |j| (i, j)))
        .map(|(i, j)| e[i] * p[i][j] * e[j])
        .sum();
    assert_eq!(prior["form"], "one-plus");
    q * prior["scale"].as_f64().unwrap() * (1.0 + s)
}

#[test]
fn an_exported_prior_value_is_read_back_equal() {
    let compute = f64_compute();
    let (value, _) = prior_value(&compute, true);
    let dir = scratch("prior-export");
    let path = dir.join("value.safetensors");
    let context = ExportContext {
        experiment: "test".into(),
        iteration: 0,
        tpi_version: "test".into(),
        precision: tpi::foundation::compute::Precision::F64,
        inputs: (0..5).map(|i| (format!("x{i}"), String::new())).collect(),
        weights: "last".into(),
    };
    export::write(&path, &context, &[export::value_export(&value)], true).unwrap();
    let document: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path.with_extension("json")).unwrap())
            .unwrap();
    let (x, xs) = states(&compute, 31);
    let v = host(value.valid().forward(x));
    for (row, v) in xs.chunks(5).zip(v) {
        let read = value_from_metadata(&document, &document["tensors"], row);
        assert!(
            (read - v).abs() <= 1e-12 * v.abs().max(1.0),
            "{read} vs {v}"
        );
    }
    // A policy with a mirror reads back as the same function.
    let policy = Policy::Mlp(
        network(&config(Head::Tanh), 2, 4, &compute)
            .with_mirror(Some(Mirror::new(&R, &S_U, &compute))),
    );
    let outputs = vec![
        ("delta".to_string(), String::new()),
        ("a_x".to_string(), String::new()),
    ];
    export::write(
        &path,
        &context,
        &[export::policy_export(Network::Policy, &policy, &outputs)],
        false,
    )
    .unwrap();
    let read = export::read_policy(&path, |_| compute.clone()).unwrap();
    let (x, _) = states(&compute, 32);
    assert_eq!(
        host(read.law.control(x.clone())),
        host(policy.valid().forward(x))
    );
}

/// `vehicle` is `vehicle-one-plus` with another value: the unit form at
/// floor 1, reading the prior's coordinates, with tanh hidden layers
/// (docs/results.md, "The prior's coordinates on the vehicle").
#[test]
fn the_vehicle_is_the_one_plus_recipe_with_the_value_that_reads_the_prior() {
    let vehicle = Experiment::load("vehicle").unwrap();
    let mut one_plus = Experiment::load("vehicle-one-plus").unwrap();
    assert_ne!(one_plus.value, vehicle.value);
    let value = serde_json::to_value(&vehicle.value).unwrap();
    let prior = &value["prior"];
    assert_eq!(
        (&value["input_scale"], &value["activation"]),
        (&serde_json::json!("prior"), &serde_json::json!("tanh")),
        "{value}"
    );
    assert_eq!(
        (&prior["form"], &prior["scale"], &prior["floor"]),
        (
            &serde_json::json!("unit"),
            &serde_json::json!("calibrated"),
            &serde_json::json!(1.0)
        ),
        "{value}"
    );
    one_plus.name = vehicle.name.clone();
    one_plus.value = vehicle.value.clone();
    assert_eq!(one_plus, vehicle, "the two files differ beyond the value");
}
