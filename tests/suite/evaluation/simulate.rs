//! `tpi simulate`: the closed loop of any controller from a state, in the
//! plant's names; its cost with `w = 0` is the audit's `J(w = 0)` from the
//! same start (the audit's step, plant and law, an independent command),
//! for a run, its ONNX export and the Riccati controller; and its
//! refusals are one line that writes nothing.

use std::path::Path;

use crate::common::s;
use crate::common::{assert_input_error, ok, scratch, tpi};

use tpi::io::simulation::{SimulationReport, titles};

/// `tpi simulate ... --json --out out`, parsed.
fn simulate(args: &[&str], out: &Path) -> SimulationReport {
    let mut all = vec!["simulate", "--json", "--out", s(out)];
    all.extend_from_slice(args);
    serde_json::from_str(&ok(&all)).unwrap()
}

/// The audit's `J(w = 0)` per controller label from the one start in `starts`.
fn audit_j_zero(args: &[&str], starts: &Path) -> Vec<(String, f64)> {
    let mut all = vec!["audit", "--starts", s(starts), "--steps", "1", "--json"];
    all.extend_from_slice(args);
    let out = ok(&all);
    let audit: serde_json::Value = serde_json::from_str(&out).unwrap();
    audit["controllers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["label"].as_str().unwrap().to_string(),
                c["starts"][0]["j_zero"].as_f64().unwrap(),
            )
        })
        .collect()
}

fn assert_costs_match(report: &SimulationReport, audit: &[(String, f64)]) {
    assert_eq!(report.runs.len(), audit.len());
    for (run, (label, j)) in report.runs.iter().zip(audit) {
        assert_eq!(&run.controller, label);
        assert!(
            (run.cost - j).abs() <= 1e-3 * j.abs(),
            "{label}: simulate's J {} vs the audit's J(w = 0) {j}",
            run.cost
        );
    }
}

#[test]
fn a_simulated_loop_pays_the_audits_cost_without_disturbance() {
    let dir = scratch("simulate");
    let run = dir.join("run");
    ok(&[
        "train",
        "-e",
        "pendulum",
        "--agents",
        "32",
        "--iterations",
        "40",
        "--quiet",
        "--out",
        s(&run),
    ]);
    let onnx = dir.join("policy.onnx");
    ok(&["export", "--checkpoint", s(&run), "--out", s(&onnx)]);
    let starts = dir.join("start.txt");
    std::fs::write(&starts, "0.5,0\n").unwrap();
    let out = dir.join("sim");
    let report = simulate(
        &[
            "-e",
            "pendulum",
            "-c",
            s(&run),
            "-c",
            "riccati",
            "-c",
            s(&onnx),
            "--state",
            "0.5,0",
        ],
        &out,
    );
    let audit = audit_j_zero(
        &[
            "-e",
            "pendulum",
            "-c",
            s(&run),
            "-c",
            "riccati",
            "-c",
            s(&onnx),
        ],
        &starts,
    );
    assert_costs_match(&report, &audit);
    // The run and its ONNX export are one law.
    assert!((report.runs[0].cost - report.runs[2].cost).abs() <= 1e-6 * report.runs[0].cost);
    // A CSV per controller in the plant's names, a row per step.
    for run in &report.runs {
        let text = std::fs::read_to_string(out.join(&run.csv)).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some("t,theta,omega,u,w"), "{}", run.csv);
        let first: Vec<f64> = lines
            .next()
            .unwrap()
            .split(',')
            .map(|v| v.parse().unwrap())
            .collect();
        assert_eq!(
            &first[..3],
            &[0.0, 0.5, 0.0],
            "{}: starts at t = 0, x0",
            run.csv
        );
        let steps = (report.horizon / report.dt).round() as usize;
        assert_eq!(
            text.lines().count(),
            steps + 2,
            "{}: header and T / dt + 1 rows",
            run.csv
        );
    }
    assert!(out.join("simulate.png").is_file());
    let labels = tpi::problem::plant::build(
        &tpi::experiment::Experiment::load("pendulum").unwrap().plant,
        &tpi::foundation::compute::Compute::exact(),
    )
    .labels()
    .clone();
    assert_eq!(
        titles(&labels, 1),
        ["theta [rad]", "omega [rad/s]", "u [N m]", "w [N m]"],
        "the figure's panels carry the plant's names and units"
    );
    // The trained disturbance costs what the audit's J(trained w) says.
    let trained = simulate(&["-c", s(&run), "--state", "0.5,0", "-d", "trained"], &out);
    let audit: serde_json::Value = serde_json::from_str(&ok(&[
        "audit",
        "-c",
        s(&run),
        "--starts",
        s(&starts),
        "--steps",
        "1",
        "--json",
    ]))
    .unwrap();
    let j = audit["controllers"][0]["starts"][0]["j_trained_disturbance"]
        .as_f64()
        .unwrap();
    assert!(
        (trained.runs[0].cost - j).abs() <= 1e-3 * j.abs(),
        "{} vs {j}",
        trained.runs[0].cost
    );
    // A signal of time lowers the cost by what it pays: J < J(w = 0).
    let signal = simulate(
        &[
            "-c",
            "riccati",
            "-e",
            "pendulum",
            "--state",
            "0.5,0",
            "-d",
            "formula:0.5",
        ],
        &out,
    );
    assert!(
        signal.runs[0].cost < report.runs[1].cost - 1.0,
        "{}",
        signal.runs[0].cost
    );
}

#[test]
fn a_vehicle_run_simulates_at_the_audits_cost() {
    let dir = scratch("simulate-vehicle");
    let experiment = crate::trainer::checkpoint::small_vehicle(&dir);
    let run = dir.join("run");
    ok(&[
        "train",
        "-e",
        s(&experiment),
        "--iterations",
        "10",
        "--quiet",
        "--out",
        s(&run),
    ]);
    let state = "10.5,0.1,0.05,0.02,0.5";
    let starts = dir.join("start.txt");
    std::fs::write(&starts, format!("{state}\n")).unwrap();
    let report = simulate(
        &["-c", s(&run), "-c", "riccati", "--state", state],
        &dir.join("sim"),
    );
    let audit = audit_j_zero(&["-c", s(&run), "-c", "riccati"], &starts);
    assert_costs_match(&report, &audit);
}

#[test]
fn simulate_refuses_in_one_line_and_writes_nothing() {
    let dir = scratch("simulate-refusals");
    let out = dir.join("sim");
    let refused = |args: &[&str], needles: &[&str]| {
        let mut all = vec!["simulate", "-e", "pendulum", "--out", s(&out)];
        all.extend_from_slice(args);
        assert_input_error(&tpi(&all), needles);
        assert!(
            !out.exists(),
            "a refused simulation wrote {}",
            out.display()
        );
    };
    refused(
        &["-c", "riccati", "--state", "0.5"],
        &["--state", "2 states", "theta, omega"],
    );
    refused(
        &["-c", "riccati", "-d", "trained"],
        &["trained", "riccati", "no trained disturbance"],
    );
    // A formula's error is its line, the formula and a caret under the column.
    let bad = tpi(&[
        "simulate",
        "-e",
        "pendulum",
        "--out",
        s(&out),
        "-c",
        "riccati",
        "-d",
        "formula:sin(q)",
    ]);
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.starts_with("error: --disturbance formula:sin(q)") && stderr.contains('^'),
        "{stderr}"
    );
    assert!(!out.exists());
    refused(
        &["-c", "riccati", "-d", "nowhere.csv"],
        &["nowhere.csv", "formula:EXPR"],
    );
    let bad = dir.join("w.csv");
    std::fs::write(&bad, "t,a,b\n0,1,2\n").unwrap();
    refused(
        &["-c", "riccati", "-d", s(&bad)],
        &["w.csv", "columns t, then 1 (w)"],
    );
    refused(&["-c", "riccati", "--starts", "0"], &["--starts 0"]);
    refused(&["-c", "riccati", "--dt", "0"], &["--dt 0", "positive"]);
}

/// The audit's figures name the plant's states and disturbances with their
/// units, as the simulation's do.
#[test]
fn the_audits_figures_carry_the_plants_names_and_units() {
    let experiment = tpi::experiment::Experiment::load("pendulum").unwrap();
    let target = tpi::evaluation::audit::AuditPlant::new(
        experiment.clone(),
        tpi::evaluation::audit::controller::compute_for(&experiment),
    );
    let settings = tpi::evaluation::audit::AuditSettings::defaults(&experiment, 10.0);
    let header = tpi::io::audit::AuditHeader::new(&target, &settings, 1);
    assert_eq!(header.states, ["theta [rad]", "omega [rad/s]"]);
    assert_eq!(header.disturbances, ["w [N m]"]);
    assert!(header.summary.contains(", rk4,"), "{}", header.summary);
}
