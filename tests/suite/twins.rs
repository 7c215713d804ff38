//! The exact twins of the vehicle's failure (`experiments/floor-twin.toml`):
//! games built so that `H* = 0` with a value below its Riccati quadratic.
//! Their answer is checked against the formula plant by central
//! differences, and the failure is reproduced: the default prior's value
//! sits at its floor and its law is the clipped Riccati law's, while a
//! form that can go below the prior learns the answer.

use crate::checkpoint::s;
use crate::common::{f64_compute, ok, random, rng, scratch};
use tpi::approximator::PolicyConfig;
use tpi::compute::to_vec;
use tpi::experiment::Experiment;
use tpi::plant::{self, PlantConfig};

/// `H(x, u, w) = l + dV*/dx . F` with `dV*/dx` by central differences of
/// the `V*` formula: zero at `u*` and `w*`, each `u*_i` the minimum over
/// its bound (the others held), `w*` stationary; for every twin.
#[test]
fn the_twins_answers_solve_the_hji_equation_by_central_differences() {
    for name in ["floor-twin", "floor-twin-4"] {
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
        let mut rng = rng(3);
        let (_, states) = random(&compute, &mut rng, 64, dims.n, 2.0);
        let (mut saturated, mut below) = (0, 0);
        for x in states.chunks(dims.n) {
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
            below += usize::from(v < x.iter().map(|v| v * v).sum::<f64>() - 1e-9);
        }
        // A twin's point: a saturated law, and a value below the quadratic.
        assert!(saturated > 16, "{name}: {saturated} saturated controls");
        assert!(below > 48, "{name}: V* below q at {below} of 64 states");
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
fn the_default_prior_sits_at_its_floor_on_the_twin_and_the_unit_form_learns_it() {
    let dir = scratch("floor-twin");
    let default = dir.join("default.toml");
    std::fs::write(&default, include_str!("../../experiments/floor-twin.toml")).unwrap();
    let (u, v, floor) = trained(&dir, &default, "default");
    // The clipped Riccati law's error and q's over the same grid are 34.20%
    // and 16.32%: at its floor the value learns nothing of V* below q.
    assert!(floor > 0.9, "floor share {floor}");
    assert!((u - 0.3420).abs() < 0.005, "u {u}");
    assert!((v - 0.1632).abs() < 0.005, "V {v}");
    let unit = dir.join("unit.toml");
    std::fs::write(
        &unit,
        format!(
            "extends = \"{}\"\n[value.prior]\nkind = \"riccati\"\nform = \"unit\"\nfloor = 0.5\n",
            s(&default)
        ),
    )
    .unwrap();
    let (u, v, floor) = trained(&dir, &unit, "unit");
    assert!(u < 0.07 && v < 0.03, "unit form: u {u}, V {v}");
    assert!(floor < 0.1, "floor share {floor}");
}
