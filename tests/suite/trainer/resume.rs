//! Exact resume through the binary: a run stopped and resumed, an f64 run,
//! a run with value checks, an integral residual and value targets, one
//! that rolls back, and one stopped by Ctrl-C (which saves a checkpoint and
//! exits 130), each ends bit-identical to the uninterrupted run, weights and
//! metrics.

use std::path::Path;
use std::process::Command;

use crate::common::s;
use crate::common::{interrupt, ok, scratch, wait_for};
use crate::trainer::checkpoint::{kept_checkpoints, small, small_vehicle};

fn assert_resume_is_exact(experiment: &str, n: usize, precision: &str, dir: &Path) {
    let (straight, split) = (dir.join("straight"), dir.join("split"));
    let (n, two_n) = (n.to_string(), (2 * n).to_string());
    let train = |iterations: &str, out: &Path| {
        ok(&[
            "train",
            "-e",
            experiment,
            "--precision",
            precision,
            "--iterations",
            iterations,
            "--quiet",
            "--out",
            s(out),
        ])
    };
    train(&two_n, &straight);
    train(&n, &split);
    ok(&[
        "train",
        "--resume",
        s(&split),
        "--iterations",
        &two_n,
        "--quiet",
    ]);
    let (a, b) = (
        weights(&straight, dir, "straight"),
        weights(&split, dir, "split"),
    );
    assert!(a.as_object().is_some_and(|o| !o.is_empty()));
    assert_eq!(
        a, b,
        "the resumed run's weights differ from the uninterrupted run's"
    );
    assert_eq!(metrics(&straight), metrics(&split), "metrics rows differ");
    // The aircraft keeps an iterate average: it resumes exactly too.
    if experiment == "aircraft" {
        let (a, b) = (
            weights_of(&straight, dir, "straight", "average"),
            weights_of(&split, dir, "split", "average"),
        );
        assert_ne!(a, weights(&straight, dir, "straight"));
        assert_eq!(a, b, "the resumed run's average differs");
    }
}

#[test]
fn a_resumed_aircraft_run_is_bit_identical() {
    let dir = scratch("aircraft");
    assert_resume_is_exact("aircraft", 300, "f32", &dir);
}

#[test]
fn a_resumed_vehicle_run_is_bit_identical() {
    let dir = scratch("vehicle");
    let experiment = small_vehicle(&dir);
    assert_resume_is_exact(s(&experiment), 20, "f32", &dir);
    // The same with the plant written as formulas.
    let dir = scratch("vehicle-expression");
    let text = include_str!("../../../experiments/vehicle-expression.toml");
    let experiment = small(&dir, text, "small-vehicle-expression");
    assert_resume_is_exact(s(&experiment), 20, "f32", &dir);
}

/// The value check (every 10 iterations, so one falls before the split and
/// one after), the best iterate it keeps, the integral residual's window
/// and the value targets with their costates (refreshed every 7) all come
/// back from a checkpoint: the resumed run is the straight one.
#[test]
fn a_resumed_run_with_value_checks_an_integral_residual_and_targets_is_bit_identical() {
    let dir = scratch("vehicle-checked");
    let text = format!(
        "{}\n[value.integral]\nwindow = 5\n\n[value_check]\nevery = 10\nstarts = 4\nhorizon = 0.3\n\n\
         [value_targets]\nevery = 7\nstarts = 8\nhorizon = 0.6\ncostate = 1.0\n",
        include_str!("../../../experiments/vehicle.toml")
    );
    let experiment = small(&dir, &text, "small-vehicle-checked");
    assert_resume_is_exact(s(&experiment), 20, "f32", &dir);
    let (straight, split) = (dir.join("straight"), dir.join("split"));
    let (a, b) = (
        weights_of(&straight, &dir, "straight", "best"),
        weights_of(&split, &dir, "split", "best"),
    );
    assert_eq!(a, b, "the resumed run's best iterate differs");
    let metrics = std::fs::read_to_string(straight.join("metrics.csv")).unwrap();
    let header: Vec<&str> = metrics.lines().next().unwrap().split(',').collect();
    let i = header
        .iter()
        .position(|h| *h == "integral_residual")
        .unwrap();
    let filled = metrics
        .lines()
        .skip(1)
        .filter(|l| !l.split(',').nth(i).unwrap().is_empty());
    assert!(
        filled.count() >= 30,
        "the residual is recorded once the window is full"
    );
}

/// The 5-state floor twin with the value reading the prior's whitened
/// coordinates (`input_scale = "prior"`, written out though it is the
/// default), the disturbance the state set's box (`"state-set"`), and the
/// unit form at a floor of 0.1: the resumed run is the straight one.
#[test]
fn a_resumed_run_with_mapped_inputs_is_bit_identical() {
    let dir = scratch("floor-twin-5-mapped");
    let file = include_str!("../../../experiments/floor-twin-5.toml");
    let text = file
        .replace(
            "head = \"softplus\"\n",
            "head = \"softplus\"\ninput_scale = \"prior\"\n\n[value.prior]\nkind = \"riccati\"\nform = \"unit\"\nfloor = 0.1\n",
        )
        .replace(
            "head = \"tanh\"\n",
            "head = \"tanh\"\ninput_scale = \"state-set\"\n",
        );
    assert_eq!(text.matches("input_scale").count(), 2);
    assert_eq!(text.matches("floor = 0.1").count(), 1);
    let experiment = small(&dir, &text, "small-floor-twin-5-mapped");
    assert_resume_is_exact(s(&experiment), 20, "f32", &dir);
}

/// The blended value with its targets rolled out at their own step
/// (refreshed every 7): the resumed run is the straight one.
#[test]
fn a_resumed_blend_run_with_targets_at_their_own_step_is_bit_identical() {
    let dir = scratch("vehicle-blend");
    let text = format!(
        "{}\n[value_targets]\nevery = 7\nstarts = 8\nhorizon = 0.6\nweight = 10.0\ndt = 0.005\n",
        crate::approximator::blend::vehicle_with_value(crate::approximator::blend::BLEND)
    );
    let experiment = small(&dir, &text, "small-vehicle-blend");
    assert_resume_is_exact(s(&experiment), 20, "f32", &dir);
}

/// The safety net at a hair trigger (a 2% rise over 3 iterations is a
/// blow-up, every checkpoint healthy): the rollbacks happen, each goes back
/// to a checkpoint and halves the policy and disturbance rates, metrics.csv
/// keeps one row per iteration of the path that was kept, and a run split
/// across them ends bit-identical to the straight one.
#[test]
fn a_run_that_rolls_back_resumes_bit_identical() {
    let dir = scratch("rollback");
    let text = format!(
        "{}\n[rollback]\nwindow = 3\nfactor = 1.02\nrelative = 0.0\nhealthy = 100.0\nmax = 3\n",
        include_str!("../../../experiments/vehicle-network.toml")
    );
    let experiment = small(&dir, &text, "small-vehicle-rollback");
    let (straight, split) = (dir.join("straight"), dir.join("split"));
    let train = |iterations: &str, out: &Path| {
        ok(&[
            "train",
            "-e",
            s(&experiment),
            "--iterations",
            iterations,
            "--checkpoint-every",
            "5",
            "--quiet",
            "--out",
            s(out),
        ])
    };
    train("40", &straight);
    train("20", &split);
    ok(&[
        "train",
        "--resume",
        s(&split),
        "--iterations",
        "40",
        "--quiet",
    ]);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(straight.join("summary.json")).unwrap())
            .unwrap();
    let events = summary["rollbacks"].as_array().unwrap();
    assert_eq!(events.len(), 3, "{events:?}");
    for (i, e) in events.iter().enumerate() {
        assert!(e["to"].as_u64() < e["detected"].as_u64(), "{e}");
        assert_eq!(e["rate_scale"].as_f64(), Some(0.5f64.powi(i as i32 + 1)));
    }
    let rows = metrics(&straight);
    let header: Vec<&str> = rows[0].split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let iterations: Vec<String> = rows[1..]
        .iter()
        .map(|r| r.split(',').next().unwrap().to_string())
        .collect();
    let expected: Vec<String> = (1..=40).map(|k| k.to_string()).collect();
    assert_eq!(iterations, expected, "one row per iteration kept");
    let last: Vec<&str> = rows.last().unwrap().split(',').collect();
    assert_eq!(last[column("rollbacks")], "3");
    assert_eq!(last[column("rate_scale")], "1.25e-1");
    assert_eq!(
        weights(&straight, &dir, "straight"),
        weights(&split, &dir, "split"),
        "the resumed run's weights differ from the uninterrupted run's"
    );
    assert_eq!(metrics(&straight), metrics(&split), "metrics rows differ");
}

/// In f64 the agents' states survive `state.json` only with serde_json's
/// exact float parsing (`float_roundtrip`); without it a state can come back
/// one unit in the last place off and the resumed run drifts from there.
#[test]
fn a_resumed_f64_run_is_bit_identical() {
    let dir = scratch("aircraft-f64");
    assert_resume_is_exact("aircraft", 300, "f64", &dir);
    let dir = scratch("vehicle-f64");
    let experiment = small_vehicle(&dir);
    assert_resume_is_exact(s(&experiment), 20, "f64", &dir);
}

/// Ctrl-C mid-run saves a checkpoint at the iteration it stopped and exits
/// 130; resumed from there to 300 iterations more, the run is the straight
/// run of that length.
#[test]
fn ctrl_c_saves_a_checkpoint_exits_130_and_resumes_to_the_uninterrupted_run() {
    let dir = scratch("sigint");
    let run = dir.join("run");
    let child = Command::new(env!("CARGO_BIN_EXE_tpi"))
        .args([
            "train",
            "-e",
            "aircraft",
            "--iterations",
            "10000000",
            "--quiet",
            "--out",
            s(&run),
        ])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until training is past the first episode ends (from 200 steps;
    // a row is about 400 bytes), whose resets move the random generator
    // away from a fresh one's, then interrupt.
    let rows_file = run.join("metrics.csv");
    wait_for("300 rows in metrics.csv", || {
        std::fs::metadata(&rows_file).is_ok_and(|m| m.len() > 120_000)
    });
    interrupt(&child);
    let output = child.wait_with_output().unwrap();
    assert_eq!(
        output.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("--resume"), "{stderr}");
    let kept = kept_checkpoints(&run);
    let newest = kept.last().expect("a checkpoint after Ctrl-C");
    let at: usize = newest["checkpoint-".len()..].parse().unwrap();
    // Resumed from it, the run is the one never interrupted: the same
    // metrics rows (but their timing) and the same weights, with resets
    // before and after the checkpoint drawn from its random generator.
    let end = (at + 300).to_string();
    ok(&[
        "train",
        "--resume",
        s(&run),
        "--iterations",
        &end,
        "--quiet",
    ]);
    let straight = dir.join("straight");
    ok(&[
        "train",
        "-e",
        "aircraft",
        "--iterations",
        &end,
        "--quiet",
        "--out",
        s(&straight),
    ]);
    let rows = metrics(&straight);
    assert_eq!(rows.len(), at + 301, "a header and a row per iteration");
    let resets = |rows: &[String]| -> usize {
        rows.iter()
            .map(|r| r.split(',').nth(3).unwrap().parse::<usize>().unwrap())
            .sum()
    };
    assert!(resets(&rows[1..=at]) > 0, "no reset before the checkpoint");
    assert!(resets(&rows[at + 1..]) > 0, "no reset after the checkpoint");
    let resumed = metrics(&run);
    assert_eq!(resumed.len(), rows.len(), "rows of the resumed run");
    if let Some(i) = (0..rows.len()).find(|&i| resumed[i] != rows[i]) {
        panic!(
            "the run resumed after Ctrl-C at iteration {at} leaves the straight run at metrics row {i}:\n{}\nagainst\n{}",
            resumed[i], rows[i]
        );
    }
    assert_eq!(
        weights(&run, &dir, "resumed"),
        weights(&straight, &dir, "straight"),
        "the run resumed after Ctrl-C ends with other weights than the straight one"
    );
}

/// Every tensor of a run's newest checkpoint, via `tpi export --what all --format json`.
pub(crate) fn weights(run: &Path, dir: &Path, name: &str) -> serde_json::Value {
    weights_of(run, dir, name, "last")
}

/// The `which` weights (`last` or `average`) of a run, exported as JSON.
fn weights_of(run: &Path, dir: &Path, name: &str, which: &str) -> serde_json::Value {
    let out = dir.join(format!("{name}-{which}.safetensors"));
    ok(&[
        "export",
        "--checkpoint",
        s(run),
        "--out",
        s(&out),
        "--what",
        "all",
        "--format",
        "json",
        "--weights",
        which,
    ]);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    json["tensors"].clone()
}

/// metrics.csv rows without the timing column.
pub(crate) fn metrics(run: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    text.lines()
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| *i != 4)
                .map(|(_, v)| v)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}
