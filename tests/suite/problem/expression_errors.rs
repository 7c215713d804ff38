//! The expression plant's bad input: one clear error for each kind of bad
//! formula, naming the file, the field and the column, and definitions
//! substituted or refused.

use crate::common;
use crate::problem::expression::{PENDULUM, terms, vehicle_batch};

use common::{f64_compute, scratch, tpi};
use tpi::experiment::Experiment;
use tpi::foundation::error::Error;
use tpi::problem::plant;

/// The input error of loading `text` as `bad.toml`.
fn load_error(text: &str) -> String {
    match Experiment::from_toml(text, "bad.toml") {
        Err(Error::Input(message)) => message,
        other => panic!("expected an input error, got {:?}", other.map(|e| e.name)),
    }
}

#[test]
fn bad_formulas_name_the_file_the_field_and_the_column() {
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "g/l*sin(theta)",
            "g/l*sin(thta)",
            &[
                "`plant.dynamics[1]`",
                "column 9",
                "unknown name `thta`",
                "theta, omega",
            ],
        ),
        (
            "g/l*sin(theta)",
            "g/l*sin(theta",
            &["`plant.dynamics[1]`", "column 8", "`(` is never closed"],
        ),
        (
            "g/l*sin(theta)",
            "g/l*sin(theta))",
            &["column 15", "`)` without a `(`"],
        ),
        (
            "g/l*sin(theta)",
            "g/l**/sin(theta)",
            &["`plant.dynamics[1]`", "column 6", "syntax error"],
        ),
        (
            "\"omega\",\n",
            "",
            &[
                "`plant.dynamics`",
                "expected 2 formulas, one per state (theta, omega)",
                "got 1",
            ],
        ),
        (
            "0.1*u^2\"",
            "0.1*u^2 + w^2\"",
            &[
                "`plant.cost`",
                "column 35",
                "may not use the disturbance `w`",
            ],
        ),
        (
            "c = 0.1",
            "c = 0.1\ntheta = 1.0",
            &["`plant.parameters.theta`", "shadows the state `theta`"],
        ),
        ("\"omega\",", "\" \",", &["`plant.dynamics[0]`", "empty"]),
        (
            "c = 0.1",
            "c = inf",
            &["`plant.parameters.c`", "expected a finite number, got inf"],
        ),
        (
            "\"omega\",",
            "\"omega + 1/0\",",
            &["`plant.dynamics[0]`", "column 9", "`1/0` is inf"],
        ),
        (
            "sin(theta)",
            "sin(theta, omega)",
            &[
                "`plant.dynamics[1]`",
                "column 5",
                "`sin` takes 1 argument, got 2",
            ],
        ),
        (
            "sin(theta)",
            "min(theta)",
            &["`min` takes 2 arguments, got 1"],
        ),
        ("sin(theta)", "sine(theta)", &["unknown function `sine`"]),
        ("sin(theta)", "sin", &["`sin` is a function"]),
        (
            "\"omega\",",
            "\"omega + 1\",",
            &["`plant.operating_point`", "dtheta/dt = 1"],
        ),
        (
            "0.1*u^2\"",
            "0.1*u^2 + u\"",
            &["`plant.cost`", "zero and smallest", "`u`"],
        ),
        (
            "0.1*u^2\"",
            "0.1*u^2 + theta*u\"",
            &["`plant.cost`", "cross term"],
        ),
        (
            "0.1*u^2\"",
            "0.1*omega^2\"",
            &["`plant.cost`", "positive definite"],
        ),
        (
            "gamma = 2.0",
            "gamma = 2.0\nR = [[1.0]]",
            &["`plant.cost`", "not both"],
        ),
        (
            "\"omega\"]",
            "\"omega dot\"]",
            &["`plant.states`", "`omega dot` is not a name"],
        ),
        (
            "controls = [\"u\"]",
            "controls = [\"theta\"]",
            &["`plant.controls`", "already one of the states"],
        ),
        (
            "[\"N m\"]\ndisturbances",
            "[\"N m\", \"s\"]\ndisturbances",
            &["`plant.control_units`", "expected 1 units"],
        ),
        (
            "states = [\"theta\"",
            "states = [\"pi\"",
            &["`plant.states`", "`pi` is the constant"],
        ),
        (
            "\"omega\",",
            "\"omega + (-2)^theta\",",
            &["column 10", "positive base"],
        ),
    ];
    for &(from, to, needles) in cases {
        assert!(PENDULUM.contains(from), "{from:?} not in pendulum.toml");
        let message = load_error(&PENDULUM.replacen(from, to, 1));
        let first = message.lines().next().unwrap();
        assert!(first.starts_with("bad.toml: field "), "{message}");
        for needle in needles {
            assert!(first.contains(needle), "`{needle}` missing from: {message}");
        }
    }
}

#[test]
fn a_bad_formula_is_one_line_with_a_caret_and_leaves_no_run_folder() {
    let dir = scratch("expression");
    let path = dir.join("bad.toml");
    std::fs::write(&path, PENDULUM.replacen("sin(theta)", "sin(thta)", 1)).unwrap();
    let out = dir.join("run");
    let output = tpi(&[
        "train",
        "-e",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(
        lines.len(),
        3,
        "the message, the formula, the caret: {stderr}"
    );
    assert!(
        lines[0].starts_with("error: ")
            && lines[0]
                .contains("bad.toml: field `plant.dynamics[1]`: column 9: unknown name `thta`"),
        "{stderr}"
    );
    let column = lines[2].find('^').unwrap();
    assert_eq!(&lines[1][column..column + 4], "thta", "{stderr}");
    assert!(!out.exists(), "no run folder for a bad experiment");
}

#[test]
fn definitions_are_substituted_and_bad_ones_named() {
    let text = include_str!("../../../experiments/vehicle-expression.toml");
    let forces = "F_yr = \"k_r*(v_y - b*omega_r)/v_x\"";
    let cost = "20*y^2";
    let with = |extra: &str, cost_term: &str| {
        text.replacen(forces, &format!("{forces}\n{extra}"), 1)
            .replacen(cost, cost_term, 1)
    };
    // A definition in the cost is the formula itself.
    let lane = Experiment::from_toml(&with("lane = \"20*y^2\"", "lane"), "lane.toml").unwrap();
    let original = Experiment::load("vehicle-expression").unwrap();
    let compute = f64_compute();
    let [x, u, w] = vehicle_batch(&compute, 5);
    let (a, b) = (
        plant::build(&original.plant, &compute),
        plant::build(&lane.plant, &compute),
    );
    assert_eq!(terms(a.as_ref(), &x, &u, &w), terms(b.as_ref(), &x, &u, &w));
    let cases: &[(String, &[&str])] = &[
        (
            text.replacen("k_f*(slip_f - delta)", "k_f*(slip_f - dleta)", 1),
            &[
                "`plant.definitions.F_yf`",
                "column 15",
                "unknown name `dleta`",
            ],
        ),
        (
            text.replacen(
                "(v_y + a*omega_r)/v_x\"",
                "(v_y + a*omega_r)/v_x + F_yf\"",
                1,
            ),
            &["`plant.definitions.", "in a cycle: F_yf -> slip_f -> F_yf"],
        ),
        (
            with("y = \"2\"", cost),
            &["`plant.definitions.y`", "already a signal"],
        ),
        (
            with("g = \"2\"", cost),
            &["`plant.definitions.g`", "or a parameter"],
        ),
        (
            with("sin = \"2\"", cost),
            &["`plant.definitions.sin`", "is a function"],
        ),
        (
            with("slope = \"g*w\"", "20*y^2 + 0*slope"),
            &[
                "`plant.cost`",
                "may not use `slope`: it reads a disturbance",
            ],
        ),
    ];
    for (bad, needles) in cases {
        let message = load_error(bad);
        let first = message.lines().next().unwrap();
        for needle in needles.iter() {
            assert!(first.contains(needle), "`{needle}` missing from: {message}");
        }
    }
}
