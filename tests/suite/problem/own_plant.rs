//! A plant of one's own, as the README has a user write it: a copy of
//! `pendulum.toml` with another `[plant]` is one error naming every field
//! sized for the old plant; left out, those fields follow the new plant;
//! `tpi gare` reads the plant alone; and a gamma below the plant's bound
//! says how far to raise it.

use crate::common::s;
use crate::common::{assert_input_error, ok, scratch, tpi};

/// `experiments/pendulum.toml` with its `[plant]` a 4-state cart-pole.
fn cart_pole() -> String {
    let pendulum = include_str!("../../../experiments/pendulum.toml");
    let (start, end) = (
        pendulum.find("[plant]").unwrap(),
        pendulum.find("[state_set]").unwrap(),
    );
    let plant = r#"[plant]
kind = "expression"
states = ["x", "v", "theta", "omega"]
state_units = ["m", "m/s", "rad", "rad/s"]
controls = ["F"]
control_units = ["N"]
disturbances = ["w"]
disturbance_units = ["N"]
dynamics = [
    "v",
    "(F + w + mp*sin(theta)*(l*omega^2 - g*cos(theta))) / (mc + mp*sin(theta)^2)",
    "omega",
    "(-(F + w)*cos(theta) - mp*l*omega^2*cos(theta)*sin(theta) + (mc + mp)*g*sin(theta)) / (l*(mc + mp*sin(theta)^2))",
]
cost = "x^2 + 0.1*v^2 + 10*theta^2 + 0.1*omega^2 + 0.1*F^2"
gamma = 5.0

[plant.parameters]
mc = 1.0
mp = 0.1
l = 0.5
g = 9.81

"#;
    format!("{}{plant}{}", &pendulum[..start], &pendulum[end..])
}

#[test]
fn a_plant_of_another_size_is_one_error_and_its_settings_follow_it() {
    let dir = scratch("own-plant");
    let file = dir.join("cart-pole.toml");
    let text = cart_pole();
    std::fs::write(&file, &text).unwrap();
    let run = dir.join("run");
    assert_input_error(
        &tpi(&["train", "-e", s(&file), "--out", s(&run)]),
        &[
            "5 fields are sized for another plant",
            "4 states, 1 control, 1 disturbance",
            "`state_set.lower` (2 values, expected 4)",
            "`state_set.upper`",
            "`state_set.initial.low`",
            "`state_set.initial.high`",
            "`symmetry.states`",
        ],
    );
    assert!(!run.exists(), "a refused run leaves no folder");
    // `tpi gare` needs the plant alone.
    let gare = ok(&["gare", "-e", s(&file), "--json"]);
    let gare: serde_json::Value = serde_json::from_str(&gare).unwrap();
    assert_eq!(gare["theta_star"].as_array().unwrap().len(), 4, "{gare}");

    // Left out, the bounds and the initial box follow the plant (x_e = 0).
    let mut lines: Vec<&str> = text
        .lines()
        .filter(|l| !l.starts_with("lower") && !l.starts_with("upper"))
        .collect();
    let initial = lines
        .iter()
        .position(|l| *l == "[state_set.initial]")
        .unwrap();
    lines.drain(initial..initial + 4);
    let followed = lines
        .join("\n")
        .replace("states = [-1, -1]", "states = [-1, -1, -1, -1]");
    let file = dir.join("cart-pole-followed.toml");
    std::fs::write(&file, followed).unwrap();
    ok(&[
        "train",
        "-e",
        s(&file),
        "--agents",
        "16",
        "--iterations",
        "3",
        "--quiet",
        "--out",
        s(&run),
    ]);
    let recorded = std::fs::read_to_string(run.join("experiment.toml")).unwrap();
    let recorded: toml::Table = toml::from_str(&recorded).unwrap();
    let set = &recorded["state_set"];
    assert_eq!(set["lower"].as_array().unwrap().len(), 4);
    assert_eq!(set["lower"][0].as_float(), Some(-3.0));
    assert_eq!(set["upper"][3].as_float(), Some(3.0));
    assert_eq!(set["initial"]["low"][2].as_float(), Some(-1.0));
    assert_eq!(set["initial"]["high"][1].as_float(), Some(1.0));
}

#[test]
fn a_gamma_below_the_bound_says_how_far_to_raise_it() {
    let out = tpi(&["gare", "-e", "aircraft", "--gamma", "0.5"]);
    assert_input_error(&out, &["raise gamma", "--gamma"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let bound: f64 = stderr
        .split("above ")
        .last()
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no bound in: {stderr}"));
    // The bound is where the equation starts to have its answer.
    let at = |gamma: f64| tpi(&["gare", "-e", "aircraft", "--gamma", &gamma.to_string()]);
    assert!(
        at(bound * 1.002).status.success(),
        "no answer just above {bound}"
    );
    assert_eq!(
        at(bound * 0.99).status.code(),
        Some(2),
        "an answer below {bound}"
    );
}
