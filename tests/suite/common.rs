//! Shared helpers of the integration tests.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use burn::module::Param;
use burn::tensor::Tensor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tpi::approximator::Mlp;
use tpi::approximator::MlpConfig;
use tpi::approximator::{Activation, Head};
use tpi::foundation::compute::{BackendKind, Compute, Precision, to_vec};

/// f64 on the default backend: finite differences need the precision.
pub fn f64_compute() -> Compute {
    Compute::new(BackendKind::Flex, Precision::F64)
}

/// `[rows, cols]` of uniform values in `[-scale, scale]` and the same values on the host.
pub fn random(
    compute: &Compute,
    rng: &mut ChaCha8Rng,
    rows: usize,
    cols: usize,
    scale: f64,
) -> (Tensor<2>, Vec<f64>) {
    let v: Vec<f64> = (0..rows * cols)
        .map(|_| rng.random_range(-scale..scale))
        .collect();
    (compute.tensor(v.clone(), rows, cols), v)
}

/// Seeded generator.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Host values of a tensor.
pub fn host(t: Tensor<2>) -> Vec<f64> {
    to_vec(t)
}

/// Assert `|a - b| <= tol * max(1, |b|)` element-wise.
pub fn assert_close(what: &str, a: &[f64], b: &[f64], tol: f64) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * y.abs().max(1.0),
            "{what}[{i}]: {x} vs {y} (tol {tol})"
        );
    }
}

/// Run the `tpi` binary.
pub fn tpi(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tpi"))
        .args(args)
        .output()
        .expect("tpi runs")
}

/// Run the `tpi` binary, assert that it succeeds (showing its stderr if not),
/// and return its stdout.
pub fn ok(args: &[&str]) -> String {
    let output = tpi(args);
    assert!(
        output.status.success(),
        "tpi {args:?}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8_lossy(&output.stdout).into_owned()
}

/// Send a child `tpi` SIGINT, as Ctrl-C would.
pub fn interrupt(child: &std::process::Child) {
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
}

/// Wait until `ready` holds; a failure naming `what` after 300 s. A deadline,
/// not a count of polls: on a loaded machine a run's first steps can take
/// far longer than on a quiet one.
pub fn wait_for(what: &str, ready: impl Fn() -> bool) {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(300);
    while !ready() {
        assert!(std::time::Instant::now() < deadline, "{what}: not in 300 s");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// A fresh scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tpi-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `tpi train -e file` (one iteration, into `run`) is refused with a
/// one-line error naming each needle, and leaves no run folder.
pub fn assert_training_refused(file: &Path, run: &Path, needles: &[&str]) {
    let out = tpi(&[
        "train",
        "-e",
        file.to_str().unwrap(),
        "--iterations",
        "1",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert_input_error(&out, needles);
    assert!(!run.exists(), "no run folder for a refused file");
}

/// One line on stderr starting `error: `, exit code 2, no panic, naming each needle.
pub fn assert_input_error(output: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "exit code; stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "one line expected: {stderr}");
    assert!(lines[0].starts_with("error: "), "{stderr}");
    for needle in needles {
        assert!(
            lines[0].contains(needle),
            "`{needle}` missing from: {stderr}"
        );
    }
}

/// The small networks of the tests: `hidden` layers of `activation`, the
/// `head`, no output scale, the raw state as input.
pub fn mlp_config(hidden: &[usize], activation: Activation, head: Head) -> MlpConfig {
    MlpConfig {
        hidden: hidden.to_vec(),
        activation,
        head,
        scale: None,
        input_scale: Default::default(),
    }
}

/// A network with LeCun hidden layers and a random (non-zero) last layer.
pub fn network(config: &MlpConfig, outputs: usize, seed: u64, compute: &Compute) -> Mlp {
    network_of(config, 5, outputs, seed, compute)
}

/// [`network`] with `inputs` inputs.
pub fn network_of(
    config: &MlpConfig,
    inputs: usize,
    outputs: usize,
    seed: u64,
    compute: &Compute,
) -> Mlp {
    let mut mlp = Mlp::new(config, inputs, outputs, compute, &mut rng(seed));
    let last = mlp.layers.len() - 1;
    let [rows, cols] = mlp.layers[last].weight.val().dims();
    let (w, _) = random(compute, &mut rng(seed + 100), rows, cols, 0.6);
    let (b, _) = random(compute, &mut rng(seed + 200), 1, cols, 0.3);
    mlp.layers[last].weight = Param::from_tensor(w.autodiff());
    mlp.layers[last].bias = Param::from_tensor(b.autodiff());
    mlp
}

/// The last layer's output `z(x)` (before the head) of an exported MLP from its
/// metadata alone, in f64 with SELU written out (no tpi code); `tensor` reads a
/// tensor of the file by its metadata name.
pub fn last_layer_from_metadata(
    network: &serde_json::Value,
    tensor: impl Fn(&serde_json::Value) -> Vec<f64>,
    x: &[f64],
) -> Vec<f64> {
    let layers = network["layers"].as_array().unwrap();
    let mut h = x.to_vec();
    for (i, layer) in layers.iter().enumerate() {
        let (inputs, outputs) = (
            layer["inputs"].as_u64().unwrap() as usize,
            layer["outputs"].as_u64().unwrap() as usize,
        );
        let (w, b) = (tensor(&layer["weight"]), tensor(&layer["bias"]));
        let z: Vec<f64> = (0..outputs)
            .map(|j| b[j] + (0..inputs).map(|k| h[k] * w[k * outputs + j]).sum::<f64>())
            .collect();
        h = if i + 1 < layers.len() {
            assert_eq!(layer["activation"], "selu");
            z.iter()
                .map(|&v| {
                    1.0507009873554805
                        * if v > 0.0 {
                            v
                        } else {
                            1.6732632423543772 * (v.exp() - 1.0)
                        }
                })
                .collect()
        } else {
            z
        };
    }
    h
}

/// The central difference `(f(x + h d) - f(x - h d)) / 2h` of a batch
/// function `f` (host rows in, host values out) along the direction `d`.
pub fn central_difference(
    f: impl Fn(Vec<f64>) -> Vec<f64>,
    x: &[f64],
    direction: &[f64],
    h: f64,
) -> Vec<f64> {
    let at = |sign: f64| {
        f(x.iter()
            .zip(direction)
            .map(|(a, b)| a + sign * h * b)
            .collect())
    };
    at(1.0)
        .iter()
        .zip(at(-1.0))
        .map(|(a, b)| (a - b) / (2.0 * h))
        .collect()
}

/// The vehicle with networks for every player (`vehicle-network`), the
/// base of the tests that vary its networks.
pub const VEHICLE: &str = include_str!("../../experiments/vehicle-network.toml");

/// A path as the command line's argument.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Every network of `experiment` given the hidden layers `hidden`.
pub fn set_hidden(experiment: &mut tpi::experiment::Experiment, hidden: &[usize]) {
    use tpi::approximator::{DisturbanceConfig, PolicyConfig, ValueConfig};
    if let PolicyConfig::Mlp(m) = &mut experiment.policy {
        m.layers.hidden = hidden.to_vec();
    }
    if let DisturbanceConfig::Mlp(m) = &mut experiment.disturbance {
        m.layers.hidden = hidden.to_vec();
    }
    if let ValueConfig::Mlp(m) = &mut experiment.value {
        m.layers.hidden = hidden.to_vec();
    }
}

/// The experiment `name` (a built-in or a path) made small for a trainer
/// in a test: 32 agents, hidden layers of 16 and 16, the policy's rate 1e-2.
pub fn small_experiment(name: &str) -> tpi::experiment::Experiment {
    let mut experiment = tpi::experiment::Experiment::load(name).unwrap();
    experiment.state_set.agents = 32;
    set_hidden(&mut experiment, &[16, 16]);
    experiment.optimizer.lr_policy = 1e-2;
    experiment
}

/// Three iterations of `-e pendulum` on `backend` (`flex`, `ndarray`), in
/// `dir/backend`: the run folder.
pub fn pendulum_on(dir: &Path, backend: &str) -> PathBuf {
    let run = dir.join(backend);
    ok(&[
        "train",
        "-e",
        "pendulum",
        "--iterations",
        "3",
        "--backend",
        backend,
        "--quiet",
        "--out",
        s(&run),
    ]);
    run
}
