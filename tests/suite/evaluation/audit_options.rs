//! The audit on the exact games (each `u*` attains `V*`, the plant's own
//! answer, a formula plant's from its `[plant.solution]`), and the options
//! that reach its search (`--w-max`, `--restarts`, `--integrator`) and the
//! ones it refuses.

use crate::common::{assert_input_error, ok, scratch, tpi};
use crate::evaluation::audit::{start_audits, target};
use tpi::evaluation::audit::{AuditSettings, Starts};
use tpi::experiment::Experiment;

/// Each exact game's `u*` attains `V*` against its worst disturbance, and
/// a weaker law pays more; `V*` comes from the plant, a formula plant's
/// from its `[plant.solution]` (`skewed`).
#[test]
fn an_exact_games_u_star_attains_v_star() {
    for (name, u_star, weak) in [
        (
            "nonlinear-exact",
            "formula:-(cos(2*x1) + 2)*x2",
            "formula:-x2",
        ),
        ("skewed", "formula:-(2 + x1/2)*x2", "formula:-x2"),
    ] {
        let target = target(Experiment::load(name).unwrap());
        let mut settings = AuditSettings::defaults(&target.experiment, 10.0);
        settings.starts = Starts::Drawn { count: 8, seed: 1 };
        for s in &start_audits(&target, u_star, &settings) {
            let v = s.v_star.unwrap_or_else(|| panic!("{name}: no V*"));
            assert!(
                (s.j_worst - v).abs() <= 0.02 * v,
                "{name}: sup J {} against V* {v} from {:?}",
                s.j_worst,
                s.state
            );
        }
        // A worse controller pays more than V* against its worst disturbance.
        let weak = start_audits(&target, weak, &settings);
        for s in &weak {
            assert!(s.j_worst > 1.02 * s.v_star.unwrap(), "{name}: {s:?}");
        }
    }
}

/// `(J(w=0), sup J)` per start, the worst signal's largest `|w|` and the
/// settings as `audit.json` states them, of the pendulum's Riccati
/// controller from 4 starts with 5 ascent steps and `extra` options.
fn audit(name: &str, extra: &[&str]) -> (Vec<(f64, f64)>, f64, serde_json::Value) {
    let out = scratch(name).join("audit");
    let mut args = vec![
        "audit", "-e", "pendulum", "-c", "riccati", "--starts", "4", "--steps", "5",
    ];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--out", out.to_str().unwrap()]);
    ok(&args);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("audit.json")).unwrap()).unwrap();
    let controller = &json["controllers"][0];
    let starts = controller["starts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["j_zero"].as_f64().unwrap(),
                s["j_worst"].as_f64().unwrap(),
            )
        })
        .collect();
    let largest = controller["worst"]["disturbance"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|w| {
            w.as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap().abs())
        })
        .fold(0.0, f64::max);
    (starts, largest, json["settings"].clone())
}

#[test]
fn the_audits_options_reach_its_search() {
    let (base, largest, settings) = audit("audit-base", &[]);
    assert_eq!(settings["w_max"][0], 2.0);
    assert!(largest < 2.0, "the default bound binds: {largest}");
    // A bound below the worst signal's binds: the signal meets it, the cost
    // without a disturbance is the same, and no start pays more.
    let (bounded, largest, settings) = audit("audit-w-max", &["--w-max", "0.1"]);
    assert_eq!(settings["w_max"][0], 0.1);
    assert!((largest - 0.1).abs() < 1e-9, "largest |w| {largest}");
    for ((j0, sup), (b0, bounded)) in base.iter().zip(&bounded) {
        assert_eq!(j0, b0);
        assert!(bounded <= sup, "{bounded} above {sup}");
    }
    assert!(bounded.iter().zip(&base).any(|(b, s)| b.1 < 0.99 * s.1));
    // Restarts keep the first search's answer and can only raise it.
    let (restarted, _, settings) = audit("audit-restarts", &["--restarts", "3"]);
    assert_eq!(settings["restarts"], 3);
    for (r, b) in restarted.iter().zip(&base) {
        assert!(r.1 >= b.1 - 1e-9 * b.1, "{} below {}", r.1, b.1);
    }
    // Euler at its own (finer) faithful step: the same costs within 2%.
    let (euler, _, settings) = audit("audit-euler", &["--integrator", "euler"]);
    assert_eq!(settings["integrator"], "euler");
    for (e, b) in euler.iter().zip(&base) {
        assert!(
            e.0 != b.0 && (e.0 - b.0).abs() < 0.02 * b.0,
            "{} against {}",
            e.0,
            b.0
        );
    }
}

#[test]
fn the_audit_refuses_an_empty_search_in_one_line_and_writes_nothing() {
    let dir = scratch("audit-refusals");
    let empty = dir.join("empty.csv");
    std::fs::write(&empty, "").unwrap();
    let out = dir.join("audit");
    for (args, needle) in [
        (vec!["--starts", "0"], "--starts 0"),
        (vec!["--starts", empty.to_str().unwrap()], "no states"),
        (vec!["--steps", "0"], "--steps 0"),
    ] {
        let mut all = vec!["audit", "-e", "pendulum", "-c", "riccati"];
        all.extend_from_slice(&args);
        all.extend_from_slice(&["--out", out.to_str().unwrap()]);
        assert_input_error(&tpi(&all), &[needle]);
        assert!(!out.exists(), "{args:?} left {}", out.display());
    }
}

/// Runs trained on different backends are audited side by side, each read
/// onto the audit's backend, and the same weights give the same cost on
/// either (they differ by their backends' rounding only).
#[test]
fn runs_of_both_backends_are_audited_side_by_side() {
    let dir = scratch("audit-backends");
    let runs = ["flex", "ndarray"].map(|backend| crate::common::pendulum_on(&dir, backend));
    let out = dir.join("audit");
    ok(&[
        "audit",
        "-e",
        "pendulum",
        "-c",
        runs[0].to_str().unwrap(),
        "-c",
        runs[1].to_str().unwrap(),
        "--starts",
        "2",
        "--steps",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("audit.json")).unwrap()).unwrap();
    let j = |c: usize| {
        json["controllers"][c]["starts"][0]["j_zero"]
            .as_f64()
            .unwrap()
    };
    assert!(
        (j(0) - j(1)).abs() <= 1e-4 * j(0),
        "{} against {}",
        j(0),
        j(1)
    );
}
