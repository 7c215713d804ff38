//! The greedy law on a plant not affine in its inputs (docs/design.md,
//! "The greedy law"): the full vehicle, whose steering enters through `sin` and
//! `cos` and whose `H` is concave in the steering wherever its drag helps.
//! Newton steps from the explicit law against a brute-force argmin of `H`, in
//! f64 and in the training's f32, and a rollout's gradient through them;
//! the operating point's `B(x_e)` against the small-angle model's.

use std::sync::Arc;

use burn::module::Module;

use tpi::approximator::{
    Greedy, GreedyConfig, InputMatrix, PriorForm, Saturation, ValueFunction, default_newton_steps,
};
use tpi::evaluation::audit::search::Problem;
use tpi::foundation::compute::{BackendKind, Compute, Precision, to_vec};
use tpi::iteration::closed_loop::{GreedyLaw, Horizon, Integrator, Law};
use tpi::problem::plant::{Plant, VehicleModel};

use crate::approximator::greedy::{
    assert_grid_minimum, assert_rollout_gradient, hamiltonians, vehicle_states, vehicle_value_on,
};
use crate::common::{assert_close, f64_compute, host, ok, scratch};

const BOUND: [f64; 2] = [std::f64::consts::PI / 9.0, 5.0];

fn config(input: InputMatrix, saturation: Saturation, newton_steps: usize) -> GreedyConfig {
    GreedyConfig {
        bound: Some(BOUND.to_vec()),
        saturation,
        input,
        newton_steps,
    }
}

#[test]
fn on_the_full_vehicle_the_newton_steps_find_the_argmin_of_h_over_a_grid() {
    let compute = f64_compute();
    let (plant, value, _) = vehicle_value_on(VehicleModel::Full, &compute, PriorForm::Exp);
    let model: Arc<dyn Plant> = Arc::from(plant);
    let rows = 16;
    let states = vehicle_states(rows, 7);
    let x = compute.tensor(states.clone(), rows, 5);
    let lambda = host(value.valid().input_gradient(x.clone()));
    let law = |steps: usize| {
        let c = config(InputMatrix::State, Saturation::Clip, steps);
        let law = GreedyLaw::new(model.clone(), &c, value.clone(), &compute).unwrap();
        host(law.forward(x.clone()))
    };
    let (u, explicit) = (law(default_newton_steps()), law(0));
    let mut missed = 0;
    for s in 0..rows {
        let (row, costate) = (&states[s * 5..s * 5 + 5], &lambda[s * 5..s * 5 + 5]);
        let at = |u: &[f64]| {
            hamiltonians(model.as_ref(), row, costate, &u[s * 2..s * 2 + 2], &compute)[0]
        };
        assert!(
            at(&u) <= at(&explicit),
            "state {s}: H above the explicit law's"
        );
        assert_grid_minimum(
            model.as_ref(),
            row,
            costate,
            &u[s * 2..s * 2 + 2],
            &BOUND,
            &compute,
        )
        .unwrap_or_else(|e| panic!("state {s}: {e}"));
        missed += usize::from(
            assert_grid_minimum(
                model.as_ref(),
                row,
                costate,
                &explicit[s * 2..s * 2 + 2],
                &BOUND,
                &compute,
            )
            .is_err(),
        );
    }
    // The explicit law alone (no steps) is not the minimiser here: what the
    // steps are for.
    assert!(
        missed >= rows / 4,
        "the explicit law misses only {missed} of {rows} states"
    );
    let interior = u
        .chunks(2)
        .filter(|u| u[0].abs() < BOUND[0] * 0.999)
        .count();
    assert!(
        interior >= rows / 4,
        "only {interior} steering angles inside the bound: {u:?}"
    );

    // The training's f32, with the same costates: the differences keep
    // enough digits.
    let single = Compute::new(BackendKind::Flex, Precision::F32);
    let (plant32, _, _) = vehicle_value_on(VehicleModel::Full, &single, PriorForm::Exp);
    let c = config(InputMatrix::State, Saturation::Clip, default_newton_steps());
    let greedy = Greedy::new(&c, plant32.as_ref(), &single).unwrap();
    let u32 = to_vec(greedy.law_of_gradient(
        plant32.as_ref(),
        single.tensor(states.clone(), rows, 5),
        single.tensor(lambda.clone(), rows, 5),
    ));
    for (k, (a, b)) in u32.iter().zip(&u).enumerate() {
        assert!(
            (a - b).abs() <= 1e-3 * BOUND[k % 2],
            "control {k}: f32 {a} against f64 {b}"
        );
    }
}

#[test]
fn on_the_full_vehicle_the_operating_points_input_matrix_is_the_linearisations() {
    // B(x_e) = dF/du at (x_e, u_e): the small-angle model's, which is exact
    // there (the two agree to first order in delta).
    let compute = f64_compute();
    let fixed = |model| {
        let (plant, _, _) = vehicle_value_on(model, &compute, PriorForm::Exp);
        let c = config(InputMatrix::OperatingPoint, Saturation::Clip, 0);
        let greedy = Greedy::new(&c, plant.as_ref(), &compute).unwrap();
        to_vec(greedy.fixed_input().unwrap())
    };
    let small = fixed(VehicleModel::SmallAngle);
    assert_close(
        "B(x_e) of the full model",
        &fixed(VehicleModel::Full),
        &small,
        1e-4,
    );
    assert!(
        small.iter().any(|b| b.abs() > 1.0),
        "no input matrix to compare: {small:?}"
    );
}

#[test]
fn the_tanh_form_on_a_plant_not_affine_in_its_inputs_is_refused() {
    let compute = f64_compute();
    let (plant, _, _) = vehicle_value_on(VehicleModel::Full, &compute, PriorForm::Exp);
    let c = config(InputMatrix::State, Saturation::Tanh, default_newton_steps());
    let error = Greedy::new(&c, plant.as_ref(), &compute).unwrap_err();
    assert!(
        error.to_string().contains("saturation = \"clip\""),
        "{error}"
    );
}

/// The audit's backward runs through the Newton steps (the chosen point's
/// differences of `H`): against central differences in f64 from states
/// whose steering stays inside its bound.
#[test]
fn a_rollouts_gradient_through_the_newton_steps_is_the_central_difference() {
    let compute = f64_compute();
    let (plant, value, _) = vehicle_value_on(VehicleModel::Full, &compute, PriorForm::Exp);
    let model: Arc<dyn Plant> = Arc::from(plant);
    let c = config(InputMatrix::State, Saturation::Clip, default_newton_steps());
    let law = Law::Greedy(GreedyLaw::new(model.clone(), &c, value, &compute).unwrap());
    let k = 40;
    let near = vehicle_states(4, 5)[10..].to_vec();
    let problem = Problem {
        plant: model.as_ref(),
        law: &law,
        compute: &compute,
        x0: near,
        rows: 2,
        horizon: Horizon {
            dt: 0.002,
            steps: k,
            integrator: Integrator::Rk4,
        },
        gamma_sq: 25.0,
    };
    let w: Vec<f64> = (0..2 * k).map(|i| 0.01 * (0.37 * i as f64).sin()).collect();
    assert_rollout_gradient(&problem, &w, k, 1e-5);
}

/// Through the binary: the greedy law with `B(x)` trains on the full vehicle
/// (the calibration and the agents under its Newton steps) and its run is
/// audited, where the law used to be refused.
#[test]
fn a_greedy_run_on_the_full_vehicle_trains_and_is_audited() {
    let dir = scratch("greedy-full-run");
    let file = dir.join("full.toml");
    std::fs::write(
        &file,
        "extends = \"vehicle\"\n[plant]\nkind = \"vehicle\"\nmodel = \"full\"\n\
         [policy]\nkind = \"greedy\"\nbound = [0.3490658503988659, 5.0]\ninput = \"state\"\n",
    )
    .unwrap();
    let (run, out) = (dir.join("run"), dir.join("audit"));
    let path = |p: &std::path::Path| p.to_str().unwrap().to_string();
    ok(&[
        "train",
        "-e",
        &path(&file),
        "--iterations",
        "2",
        "--quiet",
        "--out",
        &path(&run),
    ]);
    // Beside a copy of itself: two runs of one algorithm and seed are told
    // apart by their folders' names, in the tables and the figures' files.
    let copy = dir.join("copy");
    let copied = std::process::Command::new("cp")
        .args(["-r", &path(&run), &path(&copy)])
        .status()
        .unwrap();
    assert!(copied.success());
    let audit = ok(&[
        "audit",
        "-c",
        &path(&run),
        "-c",
        &path(&copy),
        "--starts",
        "2",
        "--horizon",
        "0.5",
        "--steps",
        "2",
        "--amplitudes",
        "0.1",
        "--dt",
        "0.005",
        "--json",
        "--out",
        &path(&out),
    ]);
    let json: serde_json::Value = serde_json::from_str(&audit).unwrap();
    let labels: Vec<&str> = (0..2)
        .map(|c| json["controllers"][c]["label"].as_str().unwrap())
        .collect();
    assert_eq!(labels, ["TPI seed 0 (run)", "TPI seed 0 (copy)"]);
    for name in ["run", "copy"] {
        let figure = out.join(format!("audit-worst-tpi-seed-0-{name}.png"));
        assert!(figure.is_file(), "no {}", figure.display());
    }
    for start in json["controllers"][0]["starts"].as_array().unwrap() {
        let (zero, worst) = (start["j_zero"].as_f64(), start["j_worst"].as_f64());
        assert!(
            zero.zip(worst)
                .is_some_and(|(z, w)| z.is_finite() && w >= z),
            "no worst case above J(w = 0): {start}"
        );
    }
}
