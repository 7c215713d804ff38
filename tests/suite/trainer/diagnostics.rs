//! The run's diagnostics (docs/design.md, "What a run shows: diagnostics
//! and the value check" and "The integral Bellman residual"): `skewed`'s
//! known answer, the calibrated prior against the Riccati cost, the
//! integral Bellman residual against the differential one, and a small
//! run's metrics, value check, verdict and best iterate.

use crate::common;

use std::path::Path;

use common::{f64_compute, ok, random, rng, scratch};
use tpi::approximator::integral::{IntegralConfig, Window};
use tpi::approximator::{Head, Value};
use tpi::experiment::{Algorithm, Experiment};
use tpi::foundation::compute::{Compute, to_vec};
use tpi::iteration::hamiltonian::with_tangent;
use tpi::problem::plant::{self, PlantConfig, linearise};
use tpi::trainer::calibrate;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `H(x, u*, w*) = 0` with `dV*/dx` for `skewed`'s formulas, in f64, and
/// `u*`, `w*` stationary points of `H` (central differences).
#[test]
fn skewed_solution_solves_the_hji_equation() {
    let experiment = Experiment::load("skewed").unwrap();
    let PlantConfig::Expression(config) = &experiment.plant else {
        panic!("skewed is a formula plant")
    };
    let solution = config.solution().expect("skewed has a solution");
    let compute = f64_compute();
    let plant = plant::build(&experiment.plant, &compute);
    let mut rng = rng(5);
    let (_, states) = random(&compute, &mut rng, 32, 2, 2.0);
    for x in states.chunks(2) {
        let (_, u, w) = solution.at_state(x);
        let gradient = solution.value_gradient(x);
        let h = |du: f64, dw: f64| -> f64 {
            let (xdot, l) = plant.terms(
                compute.tensor(x.to_vec(), 1, 2),
                compute.tensor(vec![u[0] + du], 1, 1),
                compute.tensor(vec![w[0] + dw], 1, 1),
            );
            let xdot = to_vec(xdot);
            to_vec(l)[0] + gradient[0] * xdot[0] + gradient[1] * xdot[1]
        };
        assert!(h(0.0, 0.0).abs() < 1e-12, "H* = {} at {x:?}", h(0.0, 0.0));
        let e = 1e-4;
        let dh_du = (h(e, 0.0) - h(-e, 0.0)) / (2.0 * e);
        let dh_dw = (h(0.0, e) - h(0.0, -e)) / (2.0 * e);
        assert!(dh_du.abs() < 1e-8 && dh_dw.abs() < 1e-8, "{dh_du} {dh_dw}");
    }
}

/// For the linear aircraft the Riccati controller's cost from `x0` is
/// `x0' P x0` (against the worst disturbance `w* = L x` for TPI), so the
/// calibrated scale is 1 up to the Euler step and the horizon.
#[test]
fn the_calibrated_scale_of_a_linear_plant_is_one() {
    for algorithm in [Algorithm::Tpi, Algorithm::Dgpi] {
        let mut experiment = Experiment::load("aircraft").unwrap();
        experiment.algorithm = algorithm;
        experiment.value_check.horizon = 20.0;
        experiment.value_check.starts = 16;
        let exact = Compute::exact();
        let plant = plant::build(&experiment.plant, &exact);
        let linearisation = linearise(plant.as_ref(), &exact);
        let solution = linearisation.riccati(algorithm == Algorithm::Tpi).unwrap();
        let p: Vec<f64> = solution.p.transpose().iter().copied().collect();
        let c = calibrate(&experiment, plant.as_ref(), &linearisation, &solution, &p).unwrap();
        assert!((c - 1.0).abs() < 0.01, "{algorithm:?}: c = {c}");
        // A P twice as large halves the scale: c is the cost over sum q.
        let doubled: Vec<f64> = p.iter().map(|v| 2.0 * v).collect();
        let half = calibrate(
            &experiment,
            plant.as_ref(),
            &linearisation,
            &solution,
            &doubled,
        );
        assert!((half.unwrap() - c / 2.0).abs() < 1e-12);
    }
}

/// Over one step, `R / dt = (V(x) - V(x + F dt)) / dt - l` tends to `-H`;
/// over three steps the window's residual is the three one-step ones summed.
#[test]
fn the_integral_residual_tends_to_minus_h_over_one_step() {
    let experiment = Experiment::load("skewed").unwrap();
    let compute = f64_compute();
    let plant = plant::build(&experiment.plant, &compute);
    let config = common::mlp_config(&[16, 16], Default::default(), Head::Softplus);
    let value = Value::Mlp(common::network_of(&config, 2, 1, 3, &compute));
    let mut rng = rng(9);
    let (x, _) = random(&compute, &mut rng, 16, 2, 1.0);
    let (u, _) = random(&compute, &mut rng, 16, 1, 2.0);
    let (w, _) = random(&compute, &mut rng, 16, 1, 0.5);
    let kept = compute.tensor(vec![1.0; 16], 16, 1);
    let residual = |window: &Window| {
        let (first, last, cost) = window.ends().expect("the window is full");
        use tpi::approximator::Approximator;
        to_vec(value.forward(first) - value.forward(last) - cost)
    };
    let dt = 1e-6;
    let (xdot, l) = plant.terms(x.clone(), u.clone(), w.clone());
    let next = x.clone() + xdot * dt;
    let mut window = Window::new(
        IntegralConfig {
            window: 1,
            weight: 1.0,
        },
        dt,
    );
    assert!(window.ends().is_none());
    window.record(x.clone(), next, l, kept.clone());
    let h = to_vec(with_tangent(
        plant.as_ref(),
        &value,
        x.clone(),
        u.clone(),
        w.clone(),
    ));
    let r = residual(&window);
    for (r, h) in r.iter().zip(&h) {
        assert!(
            (r / dt + h).abs() < 1e-4 * h.abs().max(1.0),
            "R/dt {} vs -H {}",
            r / dt,
            -h
        );
    }

    // Three steps of 0.01 s: the window spans them, and only them.
    let dt = 0.01;
    let mut window = Window::new(
        IntegralConfig {
            window: 3,
            weight: 1.0,
        },
        dt,
    );
    let mut one_step = vec![0.0; 16];
    let mut at = x;
    for step in 0..4 {
        let (xdot, l) = plant.terms(at.clone(), u.clone(), w.clone());
        let next = at.clone() + xdot * dt;
        let mut single = Window::new(
            IntegralConfig {
                window: 1,
                weight: 1.0,
            },
            dt,
        );
        single.record(at.clone(), next.clone(), l.clone(), kept.clone());
        if step > 0 {
            for (sum, r) in one_step.iter_mut().zip(residual(&single)) {
                *sum += r;
            }
        }
        window.record(at, next.clone(), l, kept.clone());
        at = next;
    }
    common::assert_close("3-step residual", &residual(&window), &one_step, 1e-12);
}

/// A small `skewed` run: the diagnostic columns, the value check at its
/// cadence, the verdict, and the best iterate's export.
#[test]
fn a_run_records_its_diagnostics_and_value_check() {
    let dir = scratch("diagnostics");
    let file = dir.join("skewed-small.toml");
    let text = format!(
        "{}\n[value_check]\nevery = 200\nstarts = 16\nhorizon = 5.0\n",
        include_str!("../../../experiments/skewed.toml")
            .replace("iterations = 3000", "iterations = 1000")
    );
    std::fs::write(&file, text).unwrap();
    let run = dir.join("run");
    let stdout = ok(&["train", "-e", s(&file), "--quiet", "--out", s(&run)]);
    assert!(stdout.contains("value calibrated"), "{stdout}");
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let mut lines = metrics.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 1000);
    let num = |r: &[&str], name: &str| r[col(name)].parse::<f64>().unwrap();
    let mut best = (f64::INFINITY, 0);
    for r in &rows {
        let k = num(r, "iteration") as usize;
        assert_eq!(
            num(r, "exits") + num(r, "episode_ends"),
            num(r, "resets"),
            "iteration {k}"
        );
        let bounds: f64 = header
            .iter()
            .enumerate()
            .filter(|(_, h)| h.starts_with("exits_"))
            .map(|(i, _)| r[i].parse::<f64>().unwrap())
            .sum();
        assert!(bounds >= num(r, "exits"), "iteration {k}");
        let share = num(r, "positive_h_share");
        assert!((0.0..=1.0).contains(&share));
        let ratio = num(r, "abs_h_over_l") * num(r, "mean_l");
        assert!((ratio - num(r, "mean_abs_h")).abs() <= 1e-9 * num(r, "mean_abs_h"));
        let checked = !r[col("check_median_ratio")].is_empty();
        assert_eq!(checked, k.is_multiple_of(200), "iteration {k}");
        if checked {
            let cost = num(r, "check_cost");
            if cost < best.0 {
                best = (cost, k);
            }
        }
    }
    // Trained, the value is the cost the policy pays, and more so than early on.
    let (first, last) = (&rows[199], &rows[999]);
    let spread = |r: &[&str]| num(r, "check_ratio_q75") - num(r, "check_ratio_q25");
    let median = num(last, "check_median_ratio");
    assert!((median - 1.0).abs() < 0.05, "median J/V {median}");
    assert!(
        spread(last) < spread(first),
        "{} {}",
        spread(last),
        spread(first)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["verdict"]["calibrated"], true);
    assert!(summary["value_check"]["median_ratio"].is_number());
    // Against the exact answer: measured u 7.3% and V 0.97% at 1000
    // iterations, where the linearisation alone gives 14.7% and 6.9%.
    let exact = &summary["exact"];
    let error = |entry: &serde_json::Value, key: &str| entry[key].as_f64().unwrap();
    let (u, v) = (
        error(exact, "u_relative_rms"),
        error(exact, "v_relative_rms"),
    );
    let linearised = &exact["linearised"];
    assert!(u < 0.1 && v < 0.02, "{exact}");
    assert!(
        u < 0.7 * error(linearised, "u_relative_rms")
            && v < 0.3 * error(linearised, "v_relative_rms"),
        "{exact}"
    );

    let export = dir.join("best.safetensors");
    let out = ok(&[
        "export",
        "--checkpoint",
        s(&run),
        "--weights",
        "best",
        "--out",
        s(&export),
    ]);
    assert!(
        out.contains(&format!("iteration {}", best.1)),
        "{out} (best {best:?})"
    );
}

/// The value study's files (docs/results.md) still load.
#[test]
fn the_value_study_files_load() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/study");
    let mut count = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        Experiment::load(s(&path)).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        count += 1;
    }
    assert!(count >= 8);
}

/// The new settings' mistakes are one-line errors naming the field, and
/// leave no run folder.
#[test]
fn bad_value_settings_are_one_line_errors() {
    let dir = scratch("bad-value-settings");
    let cases: [(&str, &[&str]); 10] = [
        (
            "[value.prior]\nkind = \"riccati\"\nscale = \"calibrate\"\n",
            &["value.prior.scale", "\"calibrate\""],
        ),
        (
            "[value.prior]\nkind = \"riccati\"\nscale = -2.0\n",
            &["value.prior.scale", "positive"],
        ),
        (
            "[value.prior]\nkind = \"riccati\"\nscale = true\n",
            &["a positive number or \"calibrated\""],
        ),
        (
            "[value.prior]\nkind = \"riccati\"\nfloor = 0.5\n",
            &["value.prior.floor", "unit"],
        ),
        (
            "[value.prior]\nkind = \"riccati\"\nform = \"unit\"\nfloor = 5.0\nscale = \"calibrated\"\n",
            &["value.prior.floor", "not below the scale"],
        ),
        (
            "[value.prior]\nkind = \"riccati\"\nform = \"exp\"\n",
            &["value.head", "linear"],
        ),
        ("[value_check]\nstarts = 0\n", &["value_check.starts"]),
        ("[value.integral]\nwindow = 0\n", &["value.integral.window"]),
        (
            "[value_targets]\ncostate = -1.0\n",
            &["value_targets.costate", "0 (off) or more"],
        ),
        (
            "[value_targets]\nweight = 0.0\n",
            &["value_targets", "both 0"],
        ),
    ];
    for (i, (text, needles)) in cases.iter().enumerate() {
        let file = dir.join(format!("bad{i}.toml"));
        std::fs::write(&file, format!("extends = \"vehicle-one-plus\"\n{text}")).unwrap();
        let out = dir.join(format!("run{i}"));
        let output = common::tpi(&[
            "train",
            "-e",
            s(&file),
            "--iterations",
            "1",
            "--out",
            s(&out),
        ]);
        common::assert_input_error(&output, needles);
        assert!(!out.exists(), "{text}: a run folder was left");
    }
}
