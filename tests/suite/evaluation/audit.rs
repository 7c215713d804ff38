//! The audit against independent truth: the rollout's gradient in `w`
//! against central differences, the H-infinity norm against closed forms
//! and a frequency sweep, the aircraft's exact game controller (and a
//! trained one) against `x0' P x0` and the loop's norm, and the command
//! line's errors (the exact games and the options: `audit_options.rs`).

use crate::common;

use burn::module::Module;
use common::{assert_input_error, ok, scratch, tpi};
use nalgebra::DMatrix;
use tpi::evaluation::audit::controller::Controller;
use tpi::evaluation::audit::search::{Objective, Problem};
use tpi::evaluation::audit::{
    AuditPlant, AuditSettings, ControllerAudit, Starts, gains, worst_cost,
};
use tpi::evaluation::hinf::{gain_at, hinf_norm};
use tpi::experiment::Experiment;
use tpi::foundation::compute::{BackendKind, Compute, Precision};
use tpi::io::controller::{self, ControllerSpec};
use tpi::iteration::closed_loop::{Horizon, Integrator};
use tpi::iteration::closed_loop::{Law, StepCheck};
use tpi::trainer::Trainer;

fn f64_experiment(name: &str) -> Experiment {
    let mut e = Experiment::load(name).unwrap();
    e.precision = Precision::F64;
    e
}

pub(crate) fn target(experiment: Experiment) -> AuditPlant {
    let compute = Compute::new(BackendKind::Flex, experiment.precision);
    AuditPlant::new(experiment, compute)
}

pub(crate) fn spec(text: &str) -> ControllerSpec {
    ControllerSpec::parse(text).unwrap()
}

/// Each start's worst-case audit of the controller `text` names on
/// `target`, under `settings`.
pub(crate) fn start_audits(
    target: &AuditPlant,
    text: &str,
    settings: &AuditSettings,
) -> Vec<tpi::evaluation::audit::StartAudit> {
    let law = controller::load(&spec(text), &target.experiment, &target.compute).unwrap();
    let starts = target.starts(&settings.starts).unwrap();
    worst_cost(target, &law, settings, &starts, &mut |_, _, _| {})
        .unwrap()
        .starts
}

#[test]
fn the_rollouts_gradient_in_w_is_the_central_difference() {
    let target = target(f64_experiment("nonlinear-exact"));
    let law = controller::load(
        &spec("formula:-(cos(2*x1) + 2)*x2 + 0.3*x1^2"),
        &target.experiment,
        &target.compute,
    )
    .unwrap()
    .law;
    // 60 steps: one graph; 420: segments of 25 seeded with the costate.
    for (integrator, k) in [
        (Integrator::Euler, 60),
        (Integrator::Rk4, 60),
        (Integrator::Euler, 420),
    ] {
        let horizon = Horizon {
            dt: 3.0 / k as f64,
            steps: k,
            integrator,
        };
        let problem = Problem {
            plant: target.plant.as_ref(),
            law: &law,
            compute: &target.compute,
            x0: vec![0.4, -0.3, -0.2, 0.5],
            rows: 2,
            horizon,
            gamma_sq: 4.0,
        };
        let w: Vec<f64> = (0..2 * k).map(|i| 0.3 * (0.37 * i as f64).sin()).collect();
        for objective in [Objective::Cost, Objective::Gain] {
            let e = problem.evaluate(&w, objective);
            // Steps spread over both rows and across segment boundaries.
            for i in [0, 24, 25, k - 1, k + 27, 2 * k - 1] {
                let h = 1e-6;
                let at = |sign: f64| {
                    let mut v = w.clone();
                    v[i] += sign * h;
                    let e = problem.evaluate(&v, objective);
                    match objective {
                        Objective::Cost => e.j[i / k],
                        Objective::Gain => e.cost[i / k],
                    }
                };
                let fd = (at(1.0) - at(-1.0)) / (2.0 * h);
                assert!(
                    (e.gradient[i] - fd).abs() <= 1e-7 * (1.0 + fd.abs()),
                    "{integrator:?}, {k} steps, {objective:?}, step {i}: {} against {fd}",
                    e.gradient[i]
                );
            }
        }
    }
}

#[test]
fn the_hinf_norm_matches_closed_forms_and_a_frequency_sweep() {
    // 1 / (s + a): the norm is 1 / a, at zero frequency.
    let a = 0.7;
    let one = DMatrix::from_element(1, 1, 1.0);
    let norm = hinf_norm(&DMatrix::from_element(1, 1, -a), &one, &one);
    assert!((norm - 1.0 / a).abs() < 1e-9, "{norm}");
    // A lightly damped oscillator, z = x1: the peak 1 / (2 zeta w0^2 sqrt(1 - zeta^2)).
    let (w0, zeta) = (2.0_f64, 0.1_f64);
    let osc = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -w0 * w0, -2.0 * zeta * w0]);
    let d = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
    let m = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.0]);
    let exact = 1.0 / (2.0 * zeta * w0 * w0 * (1.0 - zeta * zeta).sqrt());
    let norm = hinf_norm(&osc, &d, &m);
    assert!(
        (norm - exact).abs() < 1e-8 * exact,
        "{norm} against {exact}"
    );
    // Random stable systems: never below a dense sweep, and within 1e-4 of it.
    let mut rng = common::rng(5);
    for case in 0..20 {
        let n = 2 + case % 4;
        let compute = common::f64_compute();
        let r = |rows, cols, rng: &mut _| {
            DMatrix::from_vec(rows, cols, common::random(&compute, rng, rows, cols, 1.0).1)
        };
        let mut a = r(n, n, &mut rng);
        let shift = tpi::evaluation::hinf::spectral_abscissa(&a) + 0.3;
        for i in 0..n {
            a[(i, i)] -= shift;
        }
        let d = r(n, 2, &mut rng);
        let c = r(2, n, &mut rng);
        let m = c.transpose() * &c;
        let norm = hinf_norm(&a, &d, &m);
        let sweep = (0..20_000)
            .map(|k| gain_at(&a, &d, &m, 1e-3 * 1.001f64.powi(k) - 1e-3))
            .fold(0.0, f64::max);
        assert!(
            norm >= sweep * (1.0 - 1e-9),
            "case {case}: {norm} below the sweep's {sweep}"
        );
        assert!(
            norm <= sweep * (1.0 + 1e-4),
            "case {case}: {norm} above the sweep's {sweep}"
        );
    }
}

/// `sup J` of `controller` from 8 aircraft starts (20 s) and its gain at 80 s.
fn audit_aircraft(target: &AuditPlant, controller: &Controller) -> ControllerAudit {
    let mut settings = AuditSettings::defaults(&target.experiment, 20.0);
    settings.starts = Starts::Drawn { count: 8, seed: 0 };
    settings.dt = 0.1;
    let starts = target.starts(&settings.starts).unwrap();
    let found = worst_cost(target, controller, &settings, &starts, &mut |_, _, _| {}).unwrap();
    let (starts, worst, mut notes) = (found.starts, found.worst, found.notes);
    // The loop's gain peaks at zero frequency with a slow pole: the
    // finite-horizon gain approaches the norm slowly (3.02 at 20 s, 3.36 at
    // 40 s, 3.49 at 80 s), so 80 s, extrapolated in T with 40 s.
    let gain_settings = AuditSettings {
        horizon: 80.0,
        dt: 0.2,
        amplitudes: vec![1.0],
        ..settings
    };
    let (gains, _) = gains(
        target,
        controller,
        &gain_settings,
        &mut notes,
        &mut |_, _, _| {},
    )
    .unwrap();
    ControllerAudit {
        label: controller.label.clone(),
        starts,
        gains,
        cost_at_rest: 0.0,
        norm: target.loop_norm(&controller.law),
        worst,
        dt: 0.1,
        step_choice: None,
        step_check: StepCheck {
            dt: 0.1,
            figures: Vec::new(),
        },
        notes,
        evaluations: 0,
        seconds: 0.0,
    }
}

fn assert_attains(audit: &ControllerAudit, tolerance: f64) {
    for s in &audit.starts {
        let v = s.v_star.unwrap();
        assert!(
            (s.j_worst - v).abs() <= tolerance * v,
            "{}: sup J {} against x0'Px0 {v} from {:?}",
            audit.label,
            s.j_worst,
            s.state
        );
        assert!(
            s.j_worst >= s.j_zero,
            "{}: sup J below J(w = 0)",
            audit.label
        );
    }
    let norm = audit.norm.as_ref().unwrap();
    assert!(norm.exact, "a linear loop's norm is exact");
    let g = audit.gains[0].gain_extrapolated.unwrap();
    assert!(
        (g - norm.value).abs() <= tolerance * norm.value,
        "{}: gain {g} (80 s: {}) against the norm {}",
        audit.label,
        audit.gains[0].gain,
        norm.value
    );
    assert!(
        audit.gains[0].gain <= norm.value * (1.0 + 1e-6),
        "a finite horizon's gain is below the norm"
    );
}

#[test]
fn the_aircrafts_game_controller_attains_x0_p_x0_and_the_loops_norm() {
    let target = target(Experiment::load("aircraft").unwrap());
    let riccati = controller::load(
        &ControllerSpec::Riccati,
        &target.experiment,
        &target.compute,
    )
    .unwrap();
    let audit = audit_aircraft(&target, &riccati);
    // The exact norm of this loop, about 3.54 (a frequency sweep agrees).
    assert!((audit.norm.as_ref().unwrap().value - 3.5416).abs() < 1e-3);
    assert_attains(&audit, 0.01);

    // The trained policy (5000 iterations, about a second) within 2%.
    let experiment = Experiment::load("aircraft").unwrap();
    let mut trainer = Trainer::new(&experiment).unwrap();
    trainer
        .run(experiment.iterations, None, None, &mut ())
        .unwrap();
    let trained = Controller {
        label: "trained".into(),
        law: Law::Policy(
            trainer
                .policy()
                .expect("a policy network")
                .clone()
                .no_grad(),
        ),
        disturbance: None,
        value: None,
        trained_step: None,
    };
    assert_attains(&audit_aircraft(&target, &trained), 0.02);
}

#[test]
fn audit_writes_its_files_and_refuses_bad_input() {
    let dir = scratch("audit");
    let out = dir.join("out");
    let stdout = ok(&[
        "audit",
        "-e",
        "pendulum",
        "-c",
        "riccati",
        "--starts",
        "4",
        "--steps",
        "4",
        "--horizon",
        "2",
        "--amplitudes",
        "0.1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        stdout.contains("sup J") && stdout.contains("loop norm"),
        "{stdout}"
    );
    for file in [
        "audit.json",
        "audit.csv",
        "audit.md",
        "audit-gain.png",
        "audit-worst-riccati.png",
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("audit.json")).unwrap()).unwrap();
    assert_eq!(
        json["controllers"][0]["starts"].as_array().unwrap().len(),
        4
    );
    let csv = std::fs::read_to_string(out.join("audit.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 4 + 1);

    let bad = |args: &[&str], needles: &[&str]| assert_input_error(&tpi(args), needles);
    // A formula's error is a line with the column, then the formula and a caret.
    let unknown = tpi(&["audit", "-e", "nonlinear-exact", "-c", "formula:-c*x2"]);
    let stderr = String::from_utf8_lossy(&unknown.stderr);
    assert_eq!(unknown.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.starts_with("error: ") && stderr.contains("unknown name `c`"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    bad(
        &["audit", "-e", "nonlinear-exact", "-c", "formula:x1;x2"],
        &["expected 1 formulas", "got 2"],
    );
    bad(
        &[
            "audit",
            "-e",
            "aircraft",
            "-c",
            "riccati",
            "--amplitudes=-1",
        ],
        &["--amplitudes", "-1"],
    );
    bad(
        &["audit", "-e", "aircraft", "-c", "riccati", "--horizon=-2"],
        &["--horizon", "positive"],
    );
    bad(
        &["audit", "-e", "aircraft", "-c", "no/such/run"],
        &["--controller", "no such path"],
    );
    // A plant whose formulas overflow: x' = x^2 from x = 1 escapes at t = 1.
    let escape = dir.join("escape.toml");
    let pendulum = include_str!("../../../experiments/pendulum.toml");
    let start = pendulum.find("[plant]").unwrap();
    let end = pendulum.find("[state_set]").unwrap();
    let plant = "[plant]\nkind = \"expression\"\nstates = [\"theta\", \"omega\"]\ncontrols = [\"u\"]\ndisturbances = [\"w\"]\ndynamics = [\"theta^2 + omega\", \"u + w\"]\ncost = \"theta^2 + omega^2 + u^2\"\ngamma = 2.0\n\n";
    std::fs::write(
        &escape,
        format!("{}{plant}{}", &pendulum[..start], &pendulum[end..]),
    )
    .unwrap();
    let starts = dir.join("starts.csv");
    std::fs::write(&starts, "0.1, 0\n1.5, 0\n").unwrap();
    bad(
        &[
            "audit",
            "-e",
            escape.to_str().unwrap(),
            "-c",
            "formula:0",
            "--starts",
            starts.to_str().unwrap(),
            "--horizon",
            "5",
        ],
        &["start 2", "t = ", "overflow"],
    );
    // An unstable loop's cost grows without bound: reported, not a crash.
    let unstable = dir.join("unstable.toml");
    let plant = "[plant]\nkind = \"expression\"\nstates = [\"theta\", \"omega\"]\ncontrols = [\"u\"]\ndisturbances = [\"w\"]\ndynamics = [\"theta + omega\", \"u + w\"]\ncost = \"theta^2 + omega^2 + u^2\"\ngamma = 2.0\n\n";
    std::fs::write(
        &unstable,
        format!("{}{plant}{}", &pendulum[..start], &pendulum[end..]),
    )
    .unwrap();
    let one = dir.join("one.csv");
    std::fs::write(&one, "1, 0\n").unwrap();
    let out = dir.join("unstable");
    ok(&[
        "audit",
        "-e",
        unstable.to_str().unwrap(),
        "-c",
        "formula:0",
        "--starts",
        one.to_str().unwrap(),
        "--horizon",
        "15",
        "--steps",
        "3",
        "--amplitudes",
        "0.1",
        "--out",
        out.to_str().unwrap(),
    ]);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("audit.json")).unwrap()).unwrap();
    let start = &json["controllers"][0]["starts"][0];
    assert_eq!(start["search"], "unbounded", "{start}");
    assert!(
        start["j_worst"].is_null(),
        "an infinite sup J is null in JSON: {start}"
    );
    assert_eq!(json["controllers"][0]["gains"][0]["below_gamma"], false);
    // An export without a policy.
    let run = dir.join("run");
    ok(&[
        "train",
        "-e",
        "aircraft",
        "--iterations",
        "20",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    let value = dir.join("value.safetensors");
    ok(&[
        "export",
        "--checkpoint",
        run.to_str().unwrap(),
        "--what",
        "value",
        "--out",
        value.to_str().unwrap(),
    ]);
    bad(
        &["audit", "-e", "aircraft", "-c", value.to_str().unwrap()],
        &["no control policy"],
    );
}

#[test]
fn eval_prints_json_and_train_help_lists_every_built_in() {
    let out = scratch("eval-json");
    let stdout = ok(&[
        "eval",
        "-e",
        "vehicle",
        "-c",
        "riccati",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]);
    let json: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    // I_phi and I_y are the RMS of the errors the trajectory file holds
    // (docs/design.md, "The vehicle (`vehicle`) and its evaluation").
    let csv = std::fs::read_to_string(json["csv"].as_str().unwrap()).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (e_phi, e_y) = (column("e_phi_rad"), column("e_y_m"));
    let (mut phi, mut y, mut rows) = (0.0, 0.0, 0.0);
    for line in lines {
        let values: Vec<f64> = line.split(',').map(|v| v.parse().unwrap()).collect();
        phi += values[e_phi] * values[e_phi];
        y += values[e_y] * values[e_y];
        rows += 1.0;
    }
    let (i_phi, i_y) = ((phi / rows).sqrt().to_degrees(), (y / rows).sqrt());
    for (key, expected) in [("i_phi_deg", i_phi), ("i_y_m", i_y)] {
        let got = json[key].as_f64().unwrap();
        assert!(
            (got - expected).abs() <= 1e-12 * expected,
            "{key} {got} against {expected}"
        );
    }
    // On the road at 1 deg: the Riccati controller tracks within a degree.
    assert!(i_phi < 1.0 && i_y < 0.01, "{json}");
    let help = ok(&["train", "--help"]);
    for name in tpi::experiment::builtin_names() {
        assert!(help.contains(name), "{name} missing from train --help");
    }
}
