//! The `tpi` binary as a user runs it: a small training run's outputs, the
//! GARE command, DGPI, the tracking evaluation and the robustness sweep,
//! `tpi reproduce`. Bad input's one-line errors are `refusals.rs`.

use crate::common;

use common::{VEHICLE, assert_input_error, ok, scratch, tpi};

#[test]
fn train_writes_the_run_folder() {
    let dir = scratch("train");
    let out = dir.join("run");
    let stdout = ok(&[
        "train",
        "-e",
        "aircraft",
        "--iterations",
        "40",
        "--seed",
        "3",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        stdout.contains("theta*") && stdout.contains("relative error"),
        "{stdout}"
    );
    let metrics = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let header = metrics.lines().next().unwrap();
    assert!(
        header.starts_with("iteration,mean_abs_h,mean_h,resets,iteration_ms,omega_alpha_alpha"),
        "{header}"
    );
    assert!(
        header.contains("theta_u_delta_e") && header.contains("eta_w1_alpha"),
        "{header}"
    );
    assert_eq!(metrics.lines().count(), 41);
    let columns = header.split(',').count();
    assert!(
        metrics.lines().all(|l| l.split(',').count() == columns),
        "ragged metrics rows"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in [
        "theta",
        "theta_star",
        "theta_rel_error",
        "eta",
        "eta_star",
        "eta_rel_error",
        "iterations",
        "seed",
        "wall_seconds",
    ] {
        assert!(summary.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(summary["iterations"], 40);
    assert_eq!(summary["seed"], 3);
    let resolved = std::fs::read_to_string(out.join("experiment.toml")).unwrap();
    assert!(
        resolved.contains("iterations = 40") && resolved.contains("seed = 3"),
        "{resolved}"
    );
    for file in ["value.bpk", "policy.bpk", "disturbance.bpk"] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
}

#[test]
fn gare_json_has_the_exact_answer() {
    let stdout = ok(&["gare", "--experiment", "aircraft", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let p11 = v["P"][0][0].as_f64().unwrap();
    assert!((p11 - 1.657267).abs() < 5e-7, "P11 = {p11}");
    let theta: Vec<f64> = v["theta_star"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    for (a, b) in theta.iter().zip([0.166065, 0.180362, -0.437060]) {
        assert!((a - b).abs() < 5e-7, "theta* {theta:?}");
    }
    assert_eq!(v["eta_star"].as_array().unwrap().len(), 3);
    assert!(v["residual"].as_f64().unwrap() < 1e-9);
}

#[test]
fn dgpi_trains_without_a_disturbance_network() {
    let dir = scratch("dgpi");
    let small = VEHICLE
        .replace("hidden = [256, 256, 256]", "hidden = [8]")
        .replace("agents = 512 ", "agents = 16 ");
    let path = dir.join("small.toml");
    std::fs::write(&path, small).unwrap();
    let out = dir.join("run");
    ok(&[
        "train",
        "-e",
        path.to_str().unwrap(),
        "--algorithm",
        "dgpi",
        "--iterations",
        "5",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(out.join("policy.bpk").is_file() && out.join("value.bpk").is_file());
    assert!(
        !out.join("disturbance.bpk").exists(),
        "DGPI saved a disturbance network"
    );
    let resolved = std::fs::read_to_string(out.join("experiment.toml")).unwrap();
    assert!(resolved.contains("algorithm = \"dgpi\""), "{resolved}");
    let metrics = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    assert!(metrics.lines().next().unwrap().contains("iteration_ms"));
    // With the greedy law (the vehicle's default) there is no policy network either.
    let greedy = include_str!("../../experiments/vehicle.toml")
        .replace("hidden = [256, 256, 256]", "hidden = [8]")
        .replace("agents = 512 ", "agents = 16 ");
    let path = dir.join("greedy.toml");
    std::fs::write(&path, greedy).unwrap();
    let out = dir.join("greedy-run");
    ok(&[
        "train",
        "-e",
        path.to_str().unwrap(),
        "--algorithm",
        "dgpi",
        "--iterations",
        "5",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(out.join("value.bpk").is_file());
    assert!(!out.join("policy.bpk").exists() && !out.join("disturbance.bpk").exists());
}

#[test]
fn eval_rejects_a_non_vehicle_checkpoint_and_a_slope_out_of_range() {
    let dir = scratch("eval");
    let run = dir.join("run");
    ok(&[
        "train",
        "-e",
        "aircraft",
        "--iterations",
        "3",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert_input_error(
        &tpi(&["eval", "--checkpoint", run.to_str().unwrap()]),
        &["vehicle", "aircraft"],
    );
    assert_input_error(
        &tpi(&[
            "eval",
            "--checkpoint",
            run.to_str().unwrap(),
            "--slope-deg",
            "120",
        ]),
        &["120"],
    );
}

/// Width and height of a PNG file, decoding it entirely.
fn png_size(path: &std::path::Path) -> (u32, u32) {
    let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buffer = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buffer).unwrap();
    (info.width, info.height)
}

#[test]
fn eval_and_robustness_write_tables_and_figures() {
    let dir = scratch("sweep");
    let small = VEHICLE
        .replace("hidden = [256, 256, 256]", "hidden = [8]")
        .replace("agents = 512 ", "agents = 16 ");
    let path = dir.join("small.toml");
    std::fs::write(&path, small).unwrap();
    let (tpi_run, dgpi_run) = (dir.join("tpi"), dir.join("dgpi"));
    for (run, algorithm) in [(&tpi_run, "tpi"), (&dgpi_run, "dgpi")] {
        ok(&[
            "train",
            "-e",
            path.to_str().unwrap(),
            "--algorithm",
            algorithm,
            "--iterations",
            "5",
            "--quiet",
            "--out",
            run.to_str().unwrap(),
        ]);
    }
    let stdout = ok(&[
        "eval",
        "--checkpoint",
        tpi_run.to_str().unwrap(),
        "--slope-deg",
        "1",
    ]);
    assert!(stdout.contains("I_phi ="), "{stdout}");
    assert_eq!(png_size(&tpi_run.join("eval-slope-1deg.png")), (1200, 900));
    let csv = std::fs::read_to_string(tpi_run.join("eval-slope-1deg.csv")).unwrap();
    assert!(csv.starts_with(
        "time_s,x_m,y_m,psi_rad,y_ref_m,phi_ref_rad,e_y_m,e_phi_rad,delta_rad,a_x_m_s2"
    ));

    let out = dir.join("sweep");
    let stdout = ok(&[
        "robustness",
        "--tpi",
        tpi_run.to_str().unwrap(),
        "--dgpi",
        dgpi_run.to_str().unwrap(),
        "--slopes-deg",
        "-2:2:1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        stdout.contains("| range (max - min) |") && stdout.contains("paper DGPI"),
        "{stdout}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("robustness.csv"))
            .unwrap()
            .lines()
            .count(),
        6
    );
    assert_eq!(png_size(&out.join("robustness.png")), (1200, 900));

    let (t, d) = (tpi_run.to_str().unwrap(), dgpi_run.to_str().unwrap());
    assert_input_error(
        &tpi(&[
            "robustness",
            "--tpi",
            t,
            "--dgpi",
            d,
            "--slopes-deg",
            "-10:10:0",
        ]),
        &["-10:10:0", "step"],
    );
    assert_input_error(
        &tpi(&[
            "robustness",
            "--tpi",
            t,
            "--dgpi",
            d,
            "--slopes-deg",
            "a:b:c",
        ]),
        &["a:b:c", "`a`"],
    );
    assert_input_error(
        &tpi(&[
            "robustness",
            "--tpi",
            t,
            "--dgpi",
            d,
            "--slopes-deg",
            "10:-10:1",
        ]),
        &["step"],
    );
    assert_input_error(
        &tpi(&[
            "robustness",
            "--tpi",
            t,
            "--dgpi",
            d,
            "--slopes-deg",
            "-60:0:10",
        ]),
        &["-60"],
    );
}

#[test]
fn reproduce_aircraft_writes_a_report_and_keeps_a_finished_run() {
    let dir = scratch("reproduce");
    let out = dir.join("report");
    let o = out.to_str().unwrap();
    ok(&["reproduce", "aircraft", "--iterations", "200", "--out", o]);
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        report.contains("relative error") && report.contains("aircraft/learning.png"),
        "{report}"
    );
    assert_eq!(png_size(&out.join("aircraft/learning.png")), (1200, 900));
    // A second call finds the finished run and does not train again.
    let metrics = std::fs::read_to_string(out.join("aircraft/metrics.csv")).unwrap();
    ok(&["reproduce", "aircraft", "--iterations", "200", "--out", o]);
    assert_eq!(
        metrics,
        std::fs::read_to_string(out.join("aircraft/metrics.csv")).unwrap()
    );
}

#[test]
fn reproduce_vehicle_over_seeds_reports_each_seed_and_their_spread() {
    let dir = scratch("reproduce-seeds");
    let out = dir.join("report");
    let o = out.to_str().unwrap();
    ok(&[
        "reproduce",
        "vehicle",
        "--seeds",
        "0,1",
        "--iterations",
        "3",
        "--audit-starts",
        "2",
        "--audit-steps",
        "2",
        // Two slopes, a 1 s audit and one step for every evaluation: the
        // machinery, not its length, is what is tested. At the faithful
        // steps (0.0011 s for the tracking of a 3-iteration greedy law,
        // halved again by the check) this test took 425 s of the suite's 458.
        "--audit-horizon",
        "1",
        "--dt",
        "0.005",
        "--slopes-deg",
        "0:1:1",
        "--out",
        o,
    ]);
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "--dt 0.005",
        "seed0/report.md",
        "seed1/report.md",
        "mean +- std",
        "paper",
        "Audit per seed",
        "riccati",
    ] {
        assert!(report.contains(needle), "`{needle}` missing: {report}");
    }
    for seed in ["seed0", "seed1"] {
        let audit = std::fs::read_to_string(out.join(seed).join("audit/audit.md")).unwrap();
        assert!(audit.contains("dt = 0.005 s"), "the audit's step: {audit}");
        assert!(out.join(seed).join("robustness.csv").is_file());
        assert!(out.join(seed).join("tpi/summary.json").is_file());
        assert!(out.join(seed).join("audit/audit.json").is_file());
    }
}
