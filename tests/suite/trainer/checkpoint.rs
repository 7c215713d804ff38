//! Checkpoints and policy export, through the binary as a user runs them:
//! the newest are kept, an interrupted checkpoint write leaves the previous
//! one usable, an export round-trips, and bad input is a one-line error
//! that touches nothing. The exact resume, and Ctrl-C's, is `resume.rs`.

use crate::common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use common::{assert_input_error, ok, s, scratch, tpi};
use safetensors::SafeTensors;
use safetensors::tensor::Dtype;

/// The vehicle at test scale: 16 agents, one hidden layer of 8 per network.
pub(crate) fn small_vehicle(dir: &Path) -> PathBuf {
    small(
        dir,
        include_str!("../../../experiments/vehicle.toml"),
        "small-vehicle",
    )
}

/// An experiment's text at the small vehicle's scale, written as `name.toml`.
pub(crate) fn small(dir: &Path, text: &str, name: &str) -> PathBuf {
    let text = text
        .replace("hidden = [256, 256, 256]", "hidden = [8, 8]")
        .replace("agents = 512 ", "agents = 16 ");
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

/// The small vehicle with the policy network of `vehicle-network` in place
/// of the greedy law: for the tests of a policy network's checkpoint.
fn small_network_vehicle(dir: &Path) -> PathBuf {
    small(
        dir,
        include_str!("../../../experiments/vehicle-network.toml"),
        "small-vehicle-network",
    )
}

/// A small vehicle run (with a policy network) of `iterations` in
/// `dir/run`: the experiment file and the run folder.
fn train_small_vehicle(dir: &Path, iterations: usize) -> (PathBuf, PathBuf) {
    let run = dir.join("run");
    let experiment = small_network_vehicle(dir);
    let iterations = iterations.to_string();
    ok(&[
        "train",
        "-e",
        s(&experiment),
        "--iterations",
        &iterations,
        "--quiet",
        "--out",
        s(&run),
    ]);
    (experiment, run)
}

#[test]
fn the_newest_checkpoints_are_kept_and_an_interrupted_write_leaves_the_previous_one() {
    let dir = scratch("interrupted");
    let run = dir.join("run");
    ok(&[
        "train",
        "-e",
        "aircraft",
        "--iterations",
        "500",
        "--checkpoint-every",
        "100",
        "--keep-checkpoints",
        "2",
        "--quiet",
        "--out",
        s(&run),
    ]);
    assert_eq!(
        kept_checkpoints(&run),
        ["checkpoint-000400", "checkpoint-000500"],
        "the newest two are kept"
    );
    // A kill during the next write: a half-written temporary folder, a truncated file in it.
    let torn = run.join(".checkpoint-000600.tmp");
    std::fs::create_dir_all(&torn).unwrap();
    std::fs::write(torn.join("value.bpk"), b"BURN\x00trunc").unwrap();
    let out = ok(&[
        "act",
        "--policy",
        s(&run),
        "--state",
        "0.1,0.1,0.1",
        "--json",
    ]);
    assert!(out.contains("\"control\""), "{out}");
    ok(&[
        "train",
        "--resume",
        s(&run),
        "--iterations",
        "700",
        "--quiet",
    ]);
    assert!(run.join("checkpoint-000700").join("state.json").is_file());
    assert!(
        !torn.exists(),
        "the torn temporary folder was not cleaned up"
    );
    assert_eq!(
        kept_checkpoints(&run),
        ["checkpoint-000600", "checkpoint-000700"],
        "the resumed run keeps its newest two"
    );
}

/// The checkpoint folders of a run, by name in iteration order.
pub(crate) fn kept_checkpoints(run: &Path) -> Vec<String> {
    let mut kept: Vec<String> = std::fs::read_dir(run)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.starts_with("checkpoint-"))
        .collect();
    kept.sort();
    kept
}

/// A tensor of an f32 export as f64 values.
fn read_f32(file: &SafeTensors, name: &serde_json::Value) -> Vec<f64> {
    let view = file.tensor(name.as_str().unwrap()).unwrap();
    assert_eq!(view.dtype(), Dtype::F32);
    view.data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64)
        .collect()
}

/// The last layer's output `z(x)` of an exported MLP, from its metadata alone.
fn last_layer(file: &SafeTensors, network: &serde_json::Value, x: &[f64]) -> Vec<f64> {
    common::last_layer_from_metadata(network, |name| read_f32(file, name), x)
}

/// `u(x)` from the export's metadata alone, in f64 (no tpi code), with the
/// mirror where the metadata has one.
fn evaluate(file: &SafeTensors, meta: &serde_json::Value, x: &[f64]) -> Vec<f64> {
    let policy = &meta["networks"]["policy"];
    assert_eq!(policy["kind"], "mlp");
    let mut z = last_layer(file, policy, x);
    let mirror = &policy["mirror"];
    if !mirror.is_null() {
        let signs =
            |key: &str| -> Vec<f64> { serde_json::from_value(mirror[key].clone()).unwrap() };
        let mirrored: Vec<f64> = x.iter().zip(signs("inputs")).map(|(v, r)| v * r).collect();
        let z_mirrored = last_layer(file, policy, &mirrored);
        z = (0..z.len())
            .map(|j| (z[j] + signs("outputs")[j] * z_mirrored[j]) / 2.0)
            .collect();
    }
    let anchor = &policy["anchor"];
    if !anchor.is_null() {
        let state: Vec<f64> = serde_json::from_value(anchor["state"].clone()).unwrap();
        let (linear, offset) = (
            read_f32(file, &anchor["linear"]),
            read_f32(file, &anchor["offset"]),
        );
        let k = offset.len();
        z = (0..k)
            .map(|j| {
                let e = x.iter().zip(&state).map(|(a, b)| a - b);
                z[j] + e
                    .enumerate()
                    .map(|(i, e)| e * linear[i * k + j])
                    .sum::<f64>()
                    + offset[j]
            })
            .collect();
    }
    assert_eq!(policy["head"], "tanh");
    let scale: Vec<f64> = serde_json::from_value(policy["scale"].clone()).unwrap();
    z.iter().zip(scale).map(|(v, s)| s * v.tanh()).collect()
}

#[test]
fn the_export_round_trips_and_can_be_evaluated_from_its_metadata_alone() {
    let dir = scratch("export");
    let (_, run) = train_small_vehicle(&dir, 60);
    export_round_trip(&dir, &run);
}

#[test]
fn an_anchored_export_round_trips_and_can_be_evaluated_from_its_metadata_alone() {
    let dir = scratch("export-anchored");
    let experiment = small(
        &dir,
        &crate::approximator::anchor::anchored_vehicle_network(),
        "small-vehicle-anchored",
    );
    let run = dir.join("run");
    ok(&[
        "train",
        "-e",
        s(&experiment),
        "--iterations",
        "60",
        "--quiet",
        "--out",
        s(&run),
    ]);
    export_round_trip(&dir, &run);
}

/// Export `run`'s policy, act with the export and the checkpoint, and
/// evaluate it from the metadata alone.
fn export_round_trip(dir: &Path, run: &Path) {
    let file = dir.join("policy.safetensors");
    ok(&["export", "--checkpoint", s(run), "--out", s(&file)]);
    let state = "10,0.1,-0.05,0.05,0.5";
    let from_export = ok(&["act", "--policy", s(&file), "--state", state, "--json"]);
    let from_checkpoint = ok(&["act", "--policy", s(run), "--state", state, "--json"]);
    assert_eq!(
        from_export, from_checkpoint,
        "act differs between the export and the checkpoint"
    );

    let bytes = std::fs::read(&file).unwrap();
    let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
    let meta: serde_json::Value =
        serde_json::from_str(&header.metadata().as_ref().unwrap()["tpi"]).unwrap();
    let tensors = SafeTensors::deserialize(&bytes).unwrap();
    for key in [
        "experiment",
        "iteration",
        "tpi_version",
        "inputs",
        "networks",
        "definitions",
    ] {
        assert!(!meta[key].is_null(), "metadata lacks {key}");
    }
    assert_eq!(meta["iteration"], 60);
    let inputs: Vec<(String, String)> = meta["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| {
            (
                v["name"].as_str().unwrap().into(),
                v["unit"].as_str().unwrap().into(),
            )
        })
        .collect();
    assert_eq!(inputs[0], ("v_x".to_string(), "m/s".to_string()));
    assert_eq!(meta["networks"]["policy"]["outputs"][1]["unit"], "m/s^2");
    let x: Vec<f64> = state.split(',').map(|v| v.parse().unwrap()).collect();
    let u = evaluate(&tensors, &meta, &x);
    let act: serde_json::Value = serde_json::from_str(&from_export).unwrap();
    let act: Vec<f64> = serde_json::from_value(act["control"].clone()).unwrap();
    // `tpi act` runs in f32. An anchored network's head input sums the last
    // layer, its value and slope at x_e and the law's term, terms of order
    // one whose f32 rounding does not shrink with a small output (a_x of
    // -0.0034 was 3.6e-8 off): there the bound is 1e-6 of the output's scale,
    // as for the ONNX models.
    let anchored = !meta["networks"]["policy"]["anchor"].is_null();
    let scale: Vec<f64> =
        serde_json::from_value(meta["networks"]["policy"]["scale"].clone()).unwrap();
    for ((a, b), s) in act.iter().zip(&u).zip(scale) {
        let tolerance = if anchored {
            1e-6 * s
        } else {
            1e-5 * b.abs().max(1e-3)
        };
        assert!(
            (a - b).abs() <= tolerance,
            "tpi act {a} vs metadata-only {b}"
        );
    }
}

/// Every file under `dir` with its bytes.
pub(crate) fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                files.insert(path.clone(), std::fs::read(&path).unwrap());
            }
        }
    }
    files
}

#[test]
fn bad_checkpoints_and_states_are_one_line_errors_that_touch_nothing() {
    let dir = scratch("bad");
    let (experiment, run) = train_small_vehicle(&dir, 10);
    let before = snapshot(&run);

    assert_input_error(
        &tpi(&["train", "--resume", "/nonexistent/run"]),
        &["/nonexistent/run"],
    );
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert_input_error(
        &tpi(&["train", "--resume", s(&empty), "--iterations", "20"]),
        &["no checkpoint"],
    );
    assert_input_error(
        &tpi(&[
            "export",
            "--checkpoint",
            s(&empty),
            "--out",
            s(&dir.join("x.safetensors")),
        ]),
        &["no checkpoint"],
    );
    // Another experiment, another architecture, a changed problem field.
    assert_input_error(
        &tpi(&[
            "train",
            "--resume",
            s(&run),
            "-e",
            "aircraft",
            "--iterations",
            "20",
        ]),
        &["`plant", "in the checkpoint"],
    );
    assert_input_error(
        &tpi(&[
            "train",
            "--resume",
            s(&run),
            "-e",
            "vehicle",
            "--iterations",
            "20",
        ]),
        &["in the checkpoint"],
    );
    let other_architecture = dir.join("wider.toml");
    std::fs::write(
        &other_architecture,
        std::fs::read_to_string(&experiment).unwrap().replacen(
            "hidden = [8, 8]",
            "hidden = [8, 16]",
            1,
        ),
    )
    .unwrap();
    assert_input_error(
        &tpi(&[
            "train",
            "--resume",
            s(&run),
            "-e",
            s(&other_architecture),
            "--iterations",
            "20",
        ]),
        &["`value.hidden` is [8,16] here and [8,8] in the checkpoint"],
    );
    assert_input_error(
        &tpi(&[
            "train",
            "--resume",
            s(&run),
            "--agents",
            "32",
            "--iterations",
            "20",
        ]),
        &["`state_set.agents` is 32 here"],
    );
    assert_input_error(
        &tpi(&["train", "--resume", s(&run), "--iterations", "5"]),
        &["iteration 10"],
    );
    // Overrides a resumed run would ignore, named by their field.
    for (flag, value, needle) in [
        ("--seed", "5", "`seed` is 5 here and 0 in the checkpoint"),
        ("--gamma", "3", "`plant.utility.gamma` is 3.0 here and 5.0"),
    ] {
        assert_input_error(
            &tpi(&[
                "train",
                "--resume",
                s(&run),
                flag,
                value,
                "--iterations",
                "20",
            ]),
            &[needle],
        );
    }
    // States of the wrong length or not numbers.
    assert_input_error(
        &tpi(&["act", "--policy", s(&run), "--state", "10,0,0"]),
        &["--state", "5"],
    );
    assert_input_error(
        &tpi(&["act", "--policy", s(&run), "--state", "10,0,zero,0,0"]),
        &["--state", "zero"],
    );
    assert_eq!(
        before,
        snapshot(&run),
        "a failed command changed the run folder"
    );

    // Corrupt and truncated files, in a copy of the checkpoint.
    let checkpoint = std::fs::read_dir(&run)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.join("state.json").is_file())
        .unwrap();
    for (file, contents) in [
        ("state.json", &b"{\"iteration\": 1"[..]),
        ("policy.bpk", &b"BURN"[..]),
        ("value.optim.bpk", &b"xx"[..]),
    ] {
        let copy = dir.join(format!("copy-{file}"));
        std::fs::create_dir_all(&copy).unwrap();
        for entry in std::fs::read_dir(&checkpoint).unwrap() {
            let path = entry.unwrap().path();
            std::fs::copy(&path, copy.join(path.file_name().unwrap())).unwrap();
        }
        std::fs::write(copy.join(file), contents).unwrap();
        assert_input_error(
            &tpi(&["train", "--resume", s(&copy), "--iterations", "20"]),
            &[file],
        );
    }
    let bad_export = dir.join("bad.safetensors");
    std::fs::write(&bad_export, b"\x10\x00\x00\x00\x00\x00\x00\x00{\"a\":").unwrap();
    assert_input_error(
        &tpi(&["act", "--policy", s(&bad_export), "--state", "1"]),
        &["bad.safetensors"],
    );
}
