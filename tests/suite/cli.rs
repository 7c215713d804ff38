//! The `tpi` binary as a user runs it: a small training run's outputs, the
//! GARE command, and one-line errors (exit code 2, no panic) for bad input.

use crate::common;

use common::{assert_input_error, ok, scratch, tpi};

const AIRCRAFT: &str = include_str!("../../experiments/aircraft.toml");

/// Write `base` with one textual replacement and return its path.
fn variant_of(base: &str, dir: &std::path::Path, name: &str, from: &str, to: &str) -> String {
    assert!(
        base.contains(from),
        "pattern {from:?} not in the experiment"
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, base.replacen(from, to, 1)).unwrap();
    path.display().to_string()
}

/// The aircraft file with one replacement.
fn variant(dir: &std::path::Path, name: &str, from: &str, to: &str) -> String {
    variant_of(AIRCRAFT, dir, name, from, to)
}

/// `tpi train` on each (name, from, to, field) variant of `base` fails naming the file and field.
fn assert_variants(base: &str, dir: &std::path::Path, cases: &[(&str, &str, &str, &str)]) {
    for &(name, from, to, field) in cases {
        let path = variant_of(base, dir, name, from, to);
        assert_input_error(
            &tpi(&["train", "-e", &path]),
            &[&format!("{name}.toml"), field],
        );
    }
}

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
fn unknown_experiment_and_missing_file() {
    assert_input_error(&tpi(&["train", "-e", "boeing"]), &["boeing", "aircraft"]);
    assert_input_error(
        &tpi(&["train", "-e", "/nonexistent/x.toml"]),
        &["/nonexistent/x.toml"],
    );
}

#[test]
fn malformed_toml_names_the_file_and_line() {
    let dir = scratch("malformed");
    let path = variant(&dir, "syntax", "gamma = 5.0", "gamma = = 5.0");
    assert_input_error(&tpi(&["train", "-e", &path]), &["syntax.toml", "line"]);
    let path = variant(&dir, "type", "agents = 64", "agents = \"many\"");
    assert_input_error(
        &tpi(&["train", "-e", &path]),
        &["type.toml", "state_set.agents"],
    );
    let path = variant(&dir, "missing", "gamma = 5.0", "");
    assert_input_error(&tpi(&["train", "-e", &path]), &["missing.toml", "gamma"]);
}

#[test]
fn matrices_of_the_wrong_shape() {
    let dir = scratch("shapes");
    let cases = [
        (
            "a",
            "[ 0.0,      0.0,     -1.0    ]]",
            "[ 0.0, 0.0, -1.0 ], [1.0, 2.0, 3.0]]",
            "plant.A",
        ),
        (
            "a-cols",
            "[-1.01887,  0.90506, -0.00215],",
            "[-1.01887,  0.90506],",
            "plant.A",
        ),
        (
            "b",
            "B = [[0.0], [0.0], [1.0]]",
            "B = [[0.0], [1.0]]",
            "plant.B",
        ),
        (
            "d",
            "D = [[1.0], [0.0], [0.0]]",
            "D = [[1.0], [0.0], [0.0], [0.0]]",
            "plant.D",
        ),
        ("q", "[0.0, 0.0, 1.0]]", "[0.0, 0.0]]", "plant.Q"),
        (
            "r",
            "R = [[1.0]]",
            "R = [[1.0, 0.0], [0.0, 1.0]]",
            "plant.R",
        ),
    ];
    assert_variants(AIRCRAFT, &dir, &cases);
    let path = variant(&dir, "gare-r", "R = [[1.0]]", "R = [[1.0, 0.0]]");
    assert_input_error(&tpi(&["gare", "-e", &path]), &["gare-r.toml", "plant.R"]);
}

#[test]
fn non_positive_settings() {
    let dir = scratch("values");
    let cases = [
        (
            "lr",
            "lr_value = 0.5",
            "lr_value = 0.0",
            "optimizer.lr_value",
        ),
        (
            "lr-neg",
            "lr_policy = 1.0",
            "lr_policy = -1.0",
            "optimizer.lr_policy",
        ),
        ("agents", "agents = 64", "agents = 0", "state_set.agents"),
        ("dt", "dt = 0.005", "dt = 0.0", "state_set.dt"),
        ("dt-neg", "dt = 0.005", "dt = -0.005", "state_set.dt"),
        ("gamma", "gamma = 5.0", "gamma = 0.0", "plant.gamma"),
        ("gamma-neg", "gamma = 5.0", "gamma = -5.0", "plant.gamma"),
    ];
    assert_variants(AIRCRAFT, &dir, &cases);
    assert_input_error(
        &tpi(&["train", "-e", "aircraft", "--agents", "0"]),
        &["state_set.agents", "command-line"],
    );
    assert_input_error(
        &tpi(&["train", "-e", "aircraft", "--lr-disturbance", "0"]),
        &["optimizer.lr_disturbance"],
    );
}

#[test]
fn gamma_below_the_h_infinity_bound_has_no_solution() {
    let dir = scratch("bound");
    let path = variant(&dir, "low-gamma", "gamma = 5.0", "gamma = 0.1");
    assert_input_error(
        &tpi(&["gare", "-e", &path]),
        &["low-gamma.toml", "gamma = 0.1"],
    );
}

const VEHICLE: &str = include_str!("../../experiments/vehicle-network.toml");

#[test]
fn bad_networks_and_optimisers() {
    let dir = scratch("networks");
    let cases = [
        (
            "empty-hidden",
            "hidden = [256, 256, 256]",
            "hidden = []",
            "value.hidden",
        ),
        (
            "zero-width",
            "hidden = [256, 256, 256]",
            "hidden = [256, 0, 256]",
            "value.hidden",
        ),
        (
            "activation",
            "activation = \"selu\"",
            "activation = \"swish\"",
            "value.activation",
        ),
        (
            "head",
            "head = \"softplus\"",
            "head = \"sigmoid\"",
            "value.head",
        ),
        (
            "scale",
            "scale = [0.3490658503988659, 5.0]",
            "scale = [0.35, 5.0, 1.0]",
            "policy.scale",
        ),
        (
            "optimizer",
            "kind = \"adam\"",
            "kind = \"rmsprop\"",
            "optimizer.kind",
        ),
        (
            "model",
            "model = \"small-angle\"",
            "model = \"kinematic\"",
            "plant.model",
        ),
        ("mass", "m = 1412.0", "m = -1412.0", "plant.m"),
    ];
    assert_variants(VEHICLE, &dir, &cases);
    // A nonlinear plant is linearised at its operating point first.
    let out = ok(&["gare", "-e", "vehicle"]);
    assert!(
        out.contains("linearised at x_e = [10.000000, 0.000000"),
        "{out}"
    );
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
        "--out",
        o,
    ]);
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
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
        assert!(out.join(seed).join("robustness.csv").is_file());
        assert!(out.join(seed).join("tpi/summary.json").is_file());
        assert!(out.join(seed).join("audit/audit.json").is_file());
    }
}

#[test]
fn an_empty_experiment_file_is_a_one_line_error() {
    let dir = scratch("empty");
    for (name, text) in [
        ("empty.toml", ""),
        ("blank.toml", "\n  \n# only a comment\n"),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        assert_input_error(
            &tpi(&["train", "-e", path.to_str().unwrap()]),
            &[name, "empty"],
        );
    }
}

#[test]
fn a_symmetry_the_plant_lacks_is_refused_before_any_run_folder() {
    let dir = scratch("bad-mirror");
    let path = dir.join("bad-mirror.toml");
    let text = VEHICLE.replace(
        "states = [1, -1, -1, -1, -1]",
        "states = [1, -1, -1, 1, -1]",
    );
    assert_ne!(text, VEHICLE);
    std::fs::write(&path, text).unwrap();
    let out = dir.join("run");
    assert_input_error(
        &tpi(&[
            "train",
            "-e",
            path.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]),
        &["symmetry", "not invariant"],
    );
    assert!(!out.exists(), "a failed start left {}", out.display());
}

#[test]
fn a_linear_plant_without_an_answer_is_refused_before_training() {
    let dir = scratch("no-answer");
    // R must be positive definite and Q positive semidefinite: checked on load.
    assert_variants(
        AIRCRAFT,
        &dir,
        &[
            ("r-zero", "R = [[1.0]]", "R = [[0.0]]", "plant.R"),
            (
                "q-indefinite",
                "[0.0, 1.0, 0.0],\n     [0.0, 0.0, 1.0]]",
                "[0.0, -1.0, 0.0],\n     [0.0, 0.0, 1.0]]",
                "plant.Q",
            ),
        ],
    );
    // gamma below the H-infinity bound: refused before any run folder exists ...
    let path = variant(&dir, "gamma-low", "gamma = 5.0", "gamma = 0.01");
    let out = dir.join("run");
    let o = out.to_str().unwrap();
    assert_input_error(
        &tpi(&["train", "-e", &path, "--out", o]),
        &["gamma-low.toml", "gamma = 0.01", "--no-check"],
    );
    assert!(!out.exists(), "a refused start left {o}");
    // ... unless asked to train anyway.
    ok(&[
        "train",
        "-e",
        &path,
        "--out",
        o,
        "--no-check",
        "--iterations",
        "50",
        "--quiet",
    ]);
    assert!(out.join("summary.json").is_file());
}

#[test]
fn an_impossible_number_of_agents_is_refused_at_once() {
    let dir = scratch("agents");
    let out = dir.join("run");
    let o = out.to_str().unwrap();
    let start = std::time::Instant::now();
    assert_input_error(
        &tpi(&[
            "train",
            "-e",
            "vehicle",
            "--agents",
            "100000000000",
            "--out",
            o,
        ]),
        &[
            "--agents",
            "100000000000",
            "memory",
            "per agent",
            "available",
        ],
    );
    assert!(
        start.elapsed().as_secs() < 10,
        "refusing took {:?}",
        start.elapsed()
    );
    assert!(!out.exists(), "a refused start left {o}");
}

#[test]
fn iterate_averaging_settings_and_exports_are_checked() {
    let dir = scratch("average");
    assert_variants(
        AIRCRAFT,
        &dir,
        &[
            (
                "last-zero",
                "last = 1000",
                "last = 0",
                "optimizer.average.last",
            ),
            (
                "ema-one",
                "kind = \"tail\"              # or",
                "kind = \"ema\"\ndecay = 1.0 # or",
                "optimizer.average",
            ),
        ],
    );
    // A run without an average cannot export one; with one, the export says which.
    let block = "[optimizer.average]\nkind = \"tail\"              # or kind = \"ema\" with decay = 0.999\nlast = 1000\n";
    assert!(AIRCRAFT.contains(block));
    let path = dir.join("without.toml");
    std::fs::write(&path, AIRCRAFT.replace(block, "")).unwrap();
    for (name, file) in [("plain", path.to_str().unwrap()), ("averaged", "aircraft")] {
        let run = dir.join(name);
        let r = run.to_str().unwrap();
        ok(&[
            "train",
            "-e",
            file,
            "--iterations",
            "50",
            "--quiet",
            "--out",
            r,
        ]);
        let out = dir.join(format!("{name}.safetensors"));
        let args = [
            "export",
            "--checkpoint",
            r,
            "--out",
            out.to_str().unwrap(),
            "--weights",
            "average",
        ];
        if name == "plain" {
            assert_input_error(&tpi(&args), &["no iterate average", "[optimizer.average]"]);
            assert!(!out.exists());
        } else {
            assert!(ok(&args).contains("(weights: average of iterations 1..50 (tail))"));
        }
    }
}

#[test]
fn an_experiment_extends_another_key_by_key() {
    use tpi::experiment::Experiment;
    // aircraft-decay states only what differs from aircraft.
    let decay = Experiment::load("aircraft-decay").unwrap();
    let mut expected = Experiment::load("aircraft").unwrap();
    expected.name = "aircraft-decay".into();
    expected.iterations = 8000;
    expected.optimizer.schedule = decay.optimizer.schedule.clone();
    assert!(decay.optimizer.schedule.is_some());
    assert_eq!(decay, expected);
    // A file extends a file beside it; a key inside a table overrides only itself.
    let dir = scratch("extends");
    std::fs::write(dir.join("base.toml"), AIRCRAFT).unwrap();
    let child = dir.join("child.toml");
    std::fs::write(
        &child,
        "extends = \"base.toml\"\nname = \"child\"\n[plant]\ngamma = 2.0\n",
    )
    .unwrap();
    let e = Experiment::load(child.to_str().unwrap()).unwrap();
    let tpi::plant::PlantConfig::Linear(p) = &e.plant else {
        panic!("a linear plant")
    };
    assert_eq!((e.name.as_str(), p.gamma), ("child", 2.0));
    assert_eq!(p.a, {
        let tpi::plant::PlantConfig::Linear(b) = Experiment::load("aircraft").unwrap().plant else {
            unreachable!()
        };
        b.a
    });
    // Bad bases and bad keys are one-line errors naming the field.
    for (name, text, needles) in [
        (
            "unknown",
            "extends = \"nosuch\"\n",
            vec!["field `extends`", "nosuch"],
        ),
        (
            "not-a-name",
            "extends = 3\n",
            vec!["field `extends`", "expected the name"],
        ),
        (
            "cycle",
            "extends = \"cycle.toml\"\n",
            vec!["field `extends`", "levels"],
        ),
        (
            "bad-key",
            "extends = \"aircraft\"\n[plant]\ngama = 1.0\n",
            vec!["field `plant`", "gama"],
        ),
    ] {
        let path = dir.join(format!("{name}.toml"));
        std::fs::write(&path, text).unwrap();
        assert_input_error(&tpi(&["train", "-e", path.to_str().unwrap()]), &needles);
    }
}
