//! Bad experiments and settings through the binary: one-line errors (exit
//! code 2, no panic) that name the file and the field, refused before any
//! run folder is made.

use crate::common;

use common::{VEHICLE, assert_input_error, ok, scratch, tpi};

const AIRCRAFT: &str = include_str!("../../../experiments/aircraft.toml");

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
            "input-scale",
            "input_scale = \"none\"",
            "input_scale = \"initial\"",
            "value.input_scale",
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
        // The greedy law minimises over the control: the disturbance's
        // type has no such kind.
        (
            "greedy-disturbance",
            "[disturbance]\nkind = \"mlp\"",
            "[disturbance]\nkind = \"greedy\"",
            "disturbance.kind",
        ),
        // A policy's network has no prior or integral residual: the
        // policies' type cannot hold them.
        (
            "prior-on-a-policy",
            "[optimizer]",
            "[disturbance.prior]\nkind = \"none\"\n\n[optimizer]",
            "`prior` belongs to the value",
        ),
        (
            "integral-on-a-policy",
            "[optimizer]",
            "[disturbance.integral]\nwindow = 3\n\n[optimizer]",
            "`integral` belongs to the value",
        ),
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
    // The schedule as the test writes it, not as the file was read.
    expected.optimizer.schedule = Some(
        toml::from_str(
            "kind = \"exponential\"\ndecay = 0.999\nstart = 3000\nnetworks = [\"value\"]\n",
        )
        .unwrap(),
    );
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
    let tpi::problem::plant::PlantConfig::Linear(p) = &e.plant else {
        panic!("a linear plant")
    };
    assert_eq!((e.name.as_str(), p.gamma), ("child", 2.0));
    assert_eq!(p.a, {
        let tpi::problem::plant::PlantConfig::Linear(b) =
            Experiment::load("aircraft").unwrap().plant
        else {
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

#[test]
fn the_tanh_greedy_law_on_a_plant_not_affine_in_its_inputs_is_refused_before_a_run_folder() {
    // The full vehicle is not affine in its steering: its greedy law with
    // B(x) minimises H by Newton steps within a hard bound, and the tanh form
    // of the explicit law has no meaning there, so it must not train.
    let dir = scratch("greedy-full-model");
    let file = dir.join("full.toml");
    std::fs::write(
        &file,
        "extends = \"vehicle\"\n[plant]\nkind = \"vehicle\"\nmodel = \"full\"\n\
         [policy]\nkind = \"greedy\"\nbound = [0.35, 5.0]\nsaturation = \"tanh\"\ninput = \"state\"\n",
    )
    .unwrap();
    common::assert_training_refused(
        &file,
        &dir.join("run"),
        &[
            "policy.saturation",
            "affine in its inputs",
            "saturation = \"clip\"",
        ],
    );
}
