//! The exact twins of the vehicle's failure (`experiments/floor-twin.toml`):
//! games built so that `H* = 0` with a value below its Riccati quadratic.
//! Their answer is checked against the formula plant by central
//! differences, and the failure is reproduced: the one-plus prior's value
//! sits at its floor and its law is the clipped Riccati law's, while the
//! default value, which can go below the prior, learns the answer.

use crate::common::s;
use crate::common::{f64_compute, ok, random, rng, scratch};
use tpi::approximator::PolicyConfig;
use tpi::experiment::Experiment;
use tpi::foundation::compute::to_vec;
use tpi::problem::plant::{self, PlantConfig};

/// `H(x, u, w) = l + dV*/dx . F` with `dV*/dx` by central differences of
/// the `V*` formula: zero at `u*` and `w*`, each `u*_i` the minimum over
/// its bound (the others held), `w*` stationary; for every twin.
#[test]
fn the_twins_answers_solve_the_hji_equation_by_central_differences() {
    for name in ["floor-twin", "floor-twin-4", "floor-twin-5"] {
        let experiment = Experiment::load(name).unwrap();
        let PlantConfig::Expression(config) = &experiment.plant else {
            panic!("{name}: a formula plant")
        };
        let PolicyConfig::Greedy(greedy) = &experiment.policy else {
            panic!("{name}: the greedy law")
        };
        let bounds = greedy.bound.clone().expect("bounded controls");
        let solution = config.solution().expect("a twin has a solution");
        let compute = f64_compute();
        let plant = plant::build(&experiment.plant, &compute);
        let dims = plant.dims();
        let x_e = plant.operating_point().state;
        let quadratic = hessian_quadratic(&|x: &[f64]| solution.at_state(x).0, &x_e);
        let mut rng = rng(3);
        let (_, offsets) = random(&compute, &mut rng, 64, dims.n, 2.0);
        let (mut saturated, mut below) = (0, 0);
        for offset in offsets.chunks(dims.n) {
            let x: Vec<f64> = x_e.iter().zip(offset).map(|(a, b)| a + b).collect();
            let x = x.as_slice();
            let (v, u, w) = solution.at_state(x);
            let e = 1e-5;
            let gradient: Vec<f64> = (0..dims.n)
                .map(|i| {
                    let mut up = x.to_vec();
                    let mut down = x.to_vec();
                    up[i] += e;
                    down[i] -= e;
                    (solution.at_state(&up).0 - solution.at_state(&down).0) / (2.0 * e)
                })
                .collect();
            let h = |u: &[f64], w: &[f64]| -> f64 {
                let (xdot, l) = plant.terms(
                    compute.tensor(x.to_vec(), 1, dims.n),
                    compute.tensor(u.to_vec(), 1, dims.m),
                    compute.tensor(w.to_vec(), 1, dims.q),
                );
                let xdot = to_vec(xdot);
                to_vec(l)[0] + gradient.iter().zip(&xdot).map(|(g, f)| g * f).sum::<f64>()
            };
            let h_star = h(&u, &w);
            assert!(h_star.abs() < 1e-8, "{name}: H* = {h_star} at {x:?}");
            for (i, bound) in bounds.iter().enumerate() {
                for k in 0..=40 {
                    let mut other = u.clone();
                    other[i] = -bound + 2.0 * bound * k as f64 / 40.0;
                    assert!(
                        h(&other, &w) >= h_star - 1e-9,
                        "{name}: u = {other:?} beats u* at {x:?}"
                    );
                }
                saturated += usize::from(u[i].abs() >= bound - 1e-12);
            }
            for j in 0..dims.q {
                let d = 1e-4;
                let (mut up, mut down) = (w.clone(), w.clone());
                up[j] += d;
                down[j] -= d;
                let dh_dw = (h(&u, &up) - h(&u, &down)) / (2.0 * d);
                assert!(dh_dw.abs() < 1e-7, "{name}: dH/dw = {dh_dw} at {x:?}");
            }
            below += usize::from(v < quadratic(x) - 1e-9);
        }
        // A twin's point: a saturated law, and a value below the quadratic.
        assert!(saturated > 16, "{name}: {saturated} saturated controls");
        assert!(below > 48, "{name}: V* below q at {below} of 64 states");
    }
}

/// `q(x) = e' H e / 2`, `e = x - x_e`, with `H` the Hessian of `v` at `x_e`
/// by central differences: the quadratic a twin's value dips below.
fn hessian_quadratic<'a>(v: &dyn Fn(&[f64]) -> f64, x_e: &'a [f64]) -> impl Fn(&[f64]) -> f64 + 'a {
    let n = x_e.len();
    let h = 1e-3;
    let at = |i: usize, si: f64, j: usize, sj: f64| {
        let mut x = x_e.to_vec();
        x[i] += si * h;
        x[j] += sj * h;
        v(&x)
    };
    let hessian: Vec<f64> = (0..n * n)
        .map(|k| {
            let (i, j) = (k / n, k % n);
            (at(i, 1.0, j, 1.0) - at(i, 1.0, j, -1.0) - at(i, -1.0, j, 1.0) + at(i, -1.0, j, -1.0))
                / (4.0 * h * h)
        })
        .collect();
    move |x: &[f64]| {
        let e: Vec<f64> = x.iter().zip(x_e).map(|(a, b)| a - b).collect();
        (0..n * n)
            .map(|k| e[k / n] * hessian[k] * e[k % n])
            .sum::<f64>()
            / 2.0
    }
}

/// `summary.json`'s relative errors `(u, V)` and the verdict's floor share.
fn trained(dir: &std::path::Path, file: &std::path::Path, name: &str) -> (f64, f64, f64) {
    let run = dir.join(name);
    ok(&[
        "train",
        "-e",
        s(file),
        "--iterations",
        "1500",
        "--quiet",
        "--out",
        s(&run),
    ]);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    let exact = &summary["exact"];
    (
        exact["u_relative_rms"].as_f64().unwrap(),
        exact["v_relative_rms"].as_f64().unwrap(),
        summary["verdict"]["at_floor"].as_f64().unwrap_or(f64::NAN),
    )
}

#[test]
fn the_one_plus_prior_sits_at_its_floor_on_the_twin_and_the_default_value_learns_it() {
    let dir = scratch("floor-twin");
    let one_plus = dir.join("one-plus.toml");
    std::fs::write(
        &one_plus,
        include_str!("../../../experiments/study/floor-twin-one-plus.toml"),
    )
    .unwrap();
    let (u, v, floor) = trained(&dir, &one_plus, "one-plus");
    // The clipped Riccati law's error and q's over the same grid are 34.20%
    // and 16.32%: at its floor the value learns nothing of V* below q.
    assert!(floor > 0.9, "floor share {floor}");
    assert!((u - 0.3420).abs() < 0.005, "u {u}");
    assert!((v - 0.1632).abs() < 0.005, "V {v}");
    let default = dir.join("default.toml");
    std::fs::write(
        &default,
        include_str!("../../../experiments/floor-twin.toml"),
    )
    .unwrap();
    let (u, v, floor) = trained(&dir, &default, "default");
    assert!(u < 0.07 && v < 0.03, "the default value: u {u}, V {v}");
    assert!(floor < 0.1, "floor share {floor}");
}

/// `summary.json` of five iterations of the built-in `name`.
fn five_iterations(name: &str) -> serde_json::Value {
    let run = scratch(&format!("{name}-five")).join("run");
    ok(&[
        "train",
        "-e",
        name,
        "--iterations",
        "5",
        "--quiet",
        "--out",
        s(&run),
    ]);
    serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap()
}

/// The linearisation's reference errors in `summary.json` against the same
/// errors computed here from the twin's formulas: on `floor-twin`, `P = I`,
/// so the clipped Riccati law is `clip(-(x1 + x2), 1/2)` and `q = x1^2 +
/// x2^2`, over the 41 x 41 grid of the initial box.
#[test]
fn the_exact_check_states_the_linearisations_errors_beside_the_runs() {
    let summary = five_iterations("floor-twin");
    let linearised = &summary["exact"]["linearised"];
    let (mut du, mut nu, mut dv, mut nv) = (0.0, 0.0, 0.0, 0.0);
    for i in 0..41 {
        for j in 0..41 {
            let (x1, x2) = (-1.0 + i as f64 / 20.0, -1.0 + j as f64 / 20.0);
            let u_star = (-(x1 / (1.0 + x1 * x1) + x2)).clamp(-0.5, 0.5);
            let v_star = (1.0 + x1 * x1).ln() + x2 * x2;
            let u = (-(x1 + x2)).clamp(-0.5, 0.5);
            du += (u - u_star) * (u - u_star);
            nu += u_star * u_star;
            dv += (x1 * x1 + x2 * x2 - v_star).powi(2);
            nv += v_star * v_star;
        }
    }
    let (u, v) = ((du / nu).sqrt(), (dv / nv).sqrt());
    let read = |key: &str| linearised[key].as_f64().unwrap();
    assert!(
        (read("u_relative_rms") - u).abs() < 1e-6,
        "{linearised} against u {u}"
    );
    assert!(
        (read("v_relative_rms") - v).abs() < 1e-6,
        "{linearised} against V {v}"
    );
    // One control: its own error is the whole error.
    assert_eq!(
        summary["exact"]["u_each_relative_rms"][0],
        summary["exact"]["u_relative_rms"]
    );
}

/// With two controls each has its own error, and the whole lies between
/// them (it is their mean weighted by each `u*_i`'s size).
#[test]
fn each_control_has_its_own_error_and_the_whole_lies_between() {
    let summary = five_iterations("floor-twin-4");
    for entry in [&summary["exact"], &summary["exact"]["linearised"]] {
        let each: Vec<f64> = entry["u_each_relative_rms"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e.as_f64().unwrap())
            .collect();
        let whole = entry["u_relative_rms"].as_f64().unwrap();
        assert_eq!(each.len(), 2, "{entry}");
        let (low, high) = (each[0].min(each[1]), each[0].max(each[1]));
        assert!(low < high && (low..=high).contains(&whole), "{entry}");
    }
}

/// The 5-state twin is a well-posed game: its `u*` attains `V*` against
/// the audit's worst disturbance (the saddle point, found without any
/// training) and keeps every path in the twin's state set, where with the
/// vehicle's bounds on `v_y` and `omega` every path leaves it (the twin's
/// weak tyres: docs/results.md, "The floor twin").
#[test]
fn the_five_state_twins_exact_law_attains_v_star_inside_its_state_set() {
    use tpi::evaluation::audit::{AuditPlant, AuditSettings, Starts, StepRule};
    use tpi::foundation::compute::{BackendKind, Compute};
    let experiment = Experiment::load("floor-twin-5").unwrap();
    let PlantConfig::Expression(config) = &experiment.plant else {
        panic!("a formula plant")
    };
    let u_star = format!(
        "formula:{}",
        config.solution.as_ref().unwrap().control.join(";")
    );
    let mut vehicles = experiment.clone();
    vehicles.state_set.lower[1..3].copy_from_slice(&[-3.0, -2.0]);
    vehicles.state_set.upper[1..3].copy_from_slice(&[3.0, 2.0]);
    for (experiment, inside) in [(experiment, true), (vehicles, false)] {
        let compute = Compute::new(BackendKind::Flex, experiment.precision);
        let target = AuditPlant::new(experiment, compute);
        let mut settings = AuditSettings::defaults(&target.experiment, 10.0);
        settings.starts = Starts::Drawn { count: 4, seed: 0 };
        settings.ascent.steps = 2;
        // Within RK4's stability for the loop's fastest mode (-57 per second:
        // the default T/200 = 0.05 s is just outside it).
        settings.dt = 0.01;
        settings.step = StepRule::Given;
        let audits = crate::evaluation::audit::start_audits(&target, &u_star, &settings);
        for s in &audits {
            let v = s.v_star.unwrap();
            assert!(
                (s.j_worst - v).abs() <= 0.01 * v,
                "sup J {} against V* {v}",
                s.j_worst
            );
            assert_eq!(s.left_state_set, !inside, "{:?}", s.state);
        }
    }
}
