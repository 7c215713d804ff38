//! The `tpi` binary as a user runs it: a small training run's outputs, the
//! GARE command, DGPI, the tracking evaluation and the robustness sweep,
//! `tpi reproduce`. Bad input's one-line errors are `experiment/refusals.rs`.

use std::path::Path;

use crate::common;

use common::{VEHICLE, assert_close, assert_input_error, ok, scratch, tpi};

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
    let greedy = include_str!("../../../experiments/vehicle.toml")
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
fn png_size(path: &Path) -> (u32, u32) {
    let (width, height, _) = png_pixels(path);
    (width, height)
}

/// Width, height and RGB pixels (row by row) of a PNG tpi wrote.
fn png_pixels(path: &Path) -> (u32, u32, Vec<[u8; 3]>) {
    let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buffer = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buffer).unwrap();
    assert_eq!(
        (info.color_type, info.bit_depth),
        (png::ColorType::Rgb, png::BitDepth::Eight),
        "{}",
        path.display()
    );
    let pixels = buffer[..info.buffer_size()]
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    (info.width, info.height, pixels)
}

/// The lines' colours of tpi's figures (plotters' `BLUE` and `RED`).
const BLUE: [u8; 3] = [0, 0, 255];
const RED: [u8; 3] = [255, 0, 0];

/// A plotted line of `colours[i]` in panel `i` of a figure (panels stacked
/// evenly): pixels of exactly that colour, spread over most of the panel's
/// width. A legend's sample stroke alone (24 pixels wide) is not one.
fn assert_lines(path: &Path, colours: &[[u8; 3]], what: &str) {
    let (width, height, pixels) = png_pixels(path);
    let band = height as usize / colours.len();
    for (panel, &colour) in colours.iter().enumerate() {
        let columns: Vec<usize> = (panel * band..(panel + 1) * band)
            .flat_map(|row| (0..width as usize).map(move |column| (row, column)))
            .filter(|(row, column)| pixels[row * width as usize + column] == colour)
            .map(|(_, column)| column)
            .collect();
        let (first, last) = (columns.iter().min(), columns.iter().max());
        let span = last.zip(first).map_or(0, |(b, a)| b - a);
        assert!(
            columns.len() >= 300 && span >= width as usize / 2,
            "{}: panel {panel} has no {what} line ({} pixels of {colour:?} over {span} columns)",
            path.display(),
            columns.len()
        );
    }
}

/// `RMS(column)` of a trajectory CSV, the column by its header name.
fn csv_rms(csv: &str, column: &str) -> f64 {
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let i = header.iter().position(|h| *h == column).unwrap();
    let values: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(i).unwrap().parse().unwrap())
        .collect();
    (values.iter().map(|v| v * v).sum::<f64>() / values.len() as f64).sqrt()
}

/// `tpi eval --json` of `run` at `slope` degrees into `out`: I_phi and I_y.
fn eval_json(run: &Path, slope: &str, extra: &[&str], out: &Path) -> (f64, f64) {
    let mut args = vec![
        "eval",
        "--checkpoint",
        run.to_str().unwrap(),
        "--slope-deg",
        slope,
        "--json",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let eval: serde_json::Value = serde_json::from_str(&ok(&args)).unwrap();
    (
        eval["i_phi_deg"].as_f64().unwrap(),
        eval["i_y_m"].as_f64().unwrap(),
    )
}

#[test]
fn eval_and_robustness_tables_are_the_trajectories_rms_and_their_figures_plot_lines() {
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
    let figure = tpi_run.join("eval-slope-1deg.png");
    assert_eq!(png_size(&figure), (1200, 900));
    // The path (blue over the black reference), the yaw and the lateral error (red).
    assert_lines(&figure, &[BLUE, RED, RED], "trajectory");
    let csv = std::fs::read_to_string(tpi_run.join("eval-slope-1deg.csv")).unwrap();
    assert!(csv.starts_with(
        "time_s,x_m,y_m,psi_rad,y_ref_m,phi_ref_rad,e_y_m,e_phi_rad,delta_rad,a_x_m_s2"
    ));
    // I_phi and I_y are the RMS of the trajectory's errors: printed to four
    // decimals, and in full in the JSON.
    let (i_phi, i_y) = (
        csv_rms(&csv, "e_phi_rad").to_degrees(),
        csv_rms(&csv, "e_y_m"),
    );
    assert!(i_phi > 0.0 && i_y > 0.0, "{i_phi} {i_y}");
    let printed = format!("I_phi = {i_phi:.4} deg   I_y = {i_y:.4} m");
    assert!(stdout.contains(&printed), "`{printed}` missing: {stdout}");
    let json = eval_json(&tpi_run, "1", &[], &dir.join("eval-json"));
    assert_close(
        "eval --json against the CSV",
        &[json.0, json.1],
        &[i_phi, i_y],
        1e-12,
    );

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
    let csv = std::fs::read_to_string(out.join("robustness.csv")).unwrap();
    assert_eq!(csv.lines().count(), 6);
    // Each slope's figures are what `tpi eval` measures there, in the CSV in
    // full and in the table to four decimals.
    let table = std::fs::read_to_string(out.join("robustness.md")).unwrap();
    for (row, slope) in csv.lines().skip(1).zip(["-2", "-1", "0", "1", "2"]) {
        let cells: Vec<&str> = row.split(',').collect();
        assert_eq!(cells[0], slope, "{row}");
        let (tpi, dgpi) = (
            eval_json(&tpi_run, slope, &[], &dir.join("eval-tpi")),
            eval_json(&dgpi_run, slope, &[], &dir.join("eval-dgpi")),
        );
        let figures = [tpi.0, tpi.1, dgpi.0, dgpi.1];
        let written: Vec<f64> = cells[1..5].iter().map(|c| c.parse().unwrap()).collect();
        assert_close(
            &format!("robustness.csv at {slope} deg against tpi eval"),
            &written,
            &figures,
            1e-9,
        );
        let line = format!(
            "| {slope} | {:.4} | {:.4} | {:.4} | {:.4} |",
            figures[0], figures[1], figures[2], figures[3]
        );
        assert!(
            table.contains(&line) && stdout.contains(&line),
            "`{line}` missing from the table: {table}"
        );
    }
    let figure = out.join("robustness.png");
    assert_eq!(png_size(&figure), (1200, 900));
    // TPI solid blue and DGPI dashed red in both panels.
    assert_lines(&figure, &[BLUE, BLUE], "TPI");
    assert_lines(&figure, &[RED, RED], "DGPI");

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
