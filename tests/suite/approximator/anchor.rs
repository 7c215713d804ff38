//! Policy networks anchored at a linear law (docs/design.md, "A policy network anchored at a linear law"):
//! the saturated linear law in value and slope at `x_e` for any weights,
//! the law itself at the start, and, in a run, the linearised greedy pair of
//! the value prior (`c theta*`, `c eta*` from the game Riccati equation).

use crate::common;

use common::{
    assert_close, assert_training_refused, central_difference, f64_compute, host, network, ok,
    random, rng, scratch,
};
use nalgebra::DMatrix;
use tpi::approximator::{
    Activation, AnchorValues, Approximator, Head, Mirror, Mlp, MlpConfig, PriorValue, Value,
    ValueFunction,
};
use tpi::experiment::Experiment;
use tpi::foundation::compute::Compute;
use tpi::iteration::closed_loop::LinearFeedback;
use tpi::problem::plant::{self, linearise};
use tpi::trainer::Trainer;

const N: usize = 5;
const X_E: [f64; N] = [10.0, 0.0, 0.0, 0.0, 0.0];
/// The vehicle's mirror: `R` on the states, `S` on the controls.
const R: [f64; N] = [1.0, -1.0, -1.0, -1.0, -1.0];
const S: [f64; 2] = [-1.0, 1.0];

/// `experiments/vehicle-network.toml` with both policy networks anchored.
pub(crate) fn anchored_vehicle_network() -> String {
    let text = include_str!("../../../experiments/vehicle-network.toml");
    let anchored = text
        .replace(
            "scale = [0.3490658503988659, 5.0]   # [pi/9 rad, 5 m/s^2]\n",
            "scale = [0.3490658503988659, 5.0]   # [pi/9 rad, 5 m/s^2]\nanchor = \"riccati\"\n",
        )
        .replace(
            "head = \"tanh\"                        # |w| = |sin(beta)| <= 1\n",
            "head = \"tanh\"                        # |w| = |sin(beta)| <= 1\nanchor = \"riccati\"\n",
        );
    assert_eq!(anchored.matches("anchor = \"riccati\"").count(), 2);
    anchored
}

fn config(head: Head, scale: Vec<f64>) -> MlpConfig {
    MlpConfig {
        scale: Some(scale),
        ..common::mlp_config(&[12, 9], Activation::Selu, head)
    }
}

/// A random gain `K` `[k, n]` (equivariant under the mirror where `mirror`)
/// and `u_e` (zero where `S` flips the control).
fn law(seed: u64, k: usize, mirror: bool) -> AnchorValues {
    let (_, mut gain) = random(&f64_compute(), &mut rng(seed), k, N, 2.0);
    if mirror {
        for (idx, g) in gain.iter_mut().enumerate() {
            *g *= 0.5 * (1.0 + S[idx / N] * R[idx % N]);
        }
    }
    AnchorValues {
        gain,
        state: X_E.to_vec(),
        control: vec![0.0, 0.3][..k].to_vec(),
    }
}

fn feedback(values: &AnchorValues, scale: Option<Vec<f64>>, compute: &Compute) -> LinearFeedback {
    let k = values.control.len();
    LinearFeedback::new(
        DMatrix::from_row_slice(k, N, &values.gain),
        &values.state,
        values.control.clone(),
        scale,
        compute,
    )
}

/// States around `x_e`.
fn states(seed: u64, rows: usize) -> Vec<f64> {
    let (_, mut xs) = random(&f64_compute(), &mut rng(seed), rows, N, 0.8);
    for row in xs.chunks_mut(N) {
        row[0] += 10.0;
    }
    xs
}

/// `dy/dx` at `x` `[n, k]` (row `i` along `x_i`) by central differences.
fn jacobian(f: impl Fn(Vec<f64>) -> Vec<f64>, x: &[f64]) -> Vec<f64> {
    (0..N)
        .flat_map(|i| {
            let mut d = vec![0.0; N];
            d[i] = 1.0;
            central_difference(&f, x, &d, 1e-6)
        })
        .collect()
}

#[test]
fn an_anchored_network_is_its_linear_law_in_value_and_slope_at_x_e_for_any_weights() {
    let compute = f64_compute();
    let scale = vec![0.35, 5.0];
    for (seed, mirror) in [(0, false), (1, true), (2, true)] {
        let values = law(seed + 10, 2, mirror);
        let mlp = network(&config(Head::Tanh, scale.clone()), 2, seed, &compute)
            .with_mirror(mirror.then(|| Mirror::new(&R, &S, &compute)))
            .with_anchor(Some(values.clone()), &compute);
        let linear = feedback(&values, Some(scale.clone()), &compute);
        let at = |f: &dyn Fn(burn::tensor::Tensor<2>) -> burn::tensor::Tensor<2>, xs: Vec<f64>| {
            let rows = xs.len() / N;
            host(f(compute.tensor(xs, rows, N)))
        };
        let net = |xs: Vec<f64>| at(&|x| mlp.forward(x), xs);
        let lin = |xs: Vec<f64>| at(&|x| linear.forward(x), xs);
        let what = format!("seed {seed}, mirror {mirror}");
        // Fixed weights take the anchor's terms once, to the same numbers.
        let fixed = mlp.clone().with_fixed_anchor();
        let xs = compute.tensor(states(seed + 40, 8), 8, N);
        assert_eq!(
            host(fixed.forward(xs.clone())),
            host(mlp.forward(xs)),
            "{what}: fixed anchor"
        );
        assert_close(
            &format!("u(x_e), {what}"),
            &net(X_E.to_vec()),
            &lin(X_E.to_vec()),
            1e-12,
        );
        // The network's own tangent at x_e along each state, and both laws'
        // central differences.
        let rows = compute.tensor(X_E.repeat(N), N, N);
        let identity: Vec<f64> = (0..N * N).map(|i| f64::from(i / N == i % N)).collect();
        let (_, tangent) = mlp.forward_tangent(rows, compute.tensor(identity, N, N));
        let truth = jacobian(lin, &X_E);
        assert_close(
            &format!("du/dx(x_e) tangent, {what}"),
            &host(tangent),
            &truth,
            1e-8,
        );
        assert_close(
            &format!("du/dx(x_e) differences, {what}"),
            &jacobian(net, &X_E),
            &truth,
            1e-7,
        );
        // Away from x_e the network is not the linear law, and its tangent
        // is its own central difference (the anchor's term included).
        let xs = states(seed + 20, 8);
        let far = net(xs.clone());
        assert!(
            far.iter()
                .zip(lin(xs.clone()))
                .any(|(a, b)| (a - b).abs() > 1e-3),
            "{what}: a random last layer moves the law away from x_e"
        );
        let xdots = states(seed + 30, 8);
        let (_, tangent) = mlp.forward_tangent(
            compute.tensor(xs.clone(), 8, N),
            compute.tensor(xdots.clone(), 8, N),
        );
        assert_close(
            &format!("tangent at random states, {what}"),
            &host(tangent),
            &central_difference(net, &xs, &xdots, 1e-6),
            1e-7,
        );
        if mirror {
            let reflected: Vec<f64> = xs.iter().enumerate().map(|(i, v)| v * R[i % N]).collect();
            let expected: Vec<f64> = far.iter().enumerate().map(|(j, u)| u * S[j % 2]).collect();
            assert_close(
                &format!("u(Rx) = S u(x), {what}"),
                &net(reflected),
                &expected,
                1e-12,
            );
        }
    }
}

#[test]
fn an_anchored_network_starts_as_its_linear_law_and_its_input_gradient_is_exact() {
    let compute = f64_compute();
    // Zero-initialised (last layer zero): the linear law everywhere.
    let values = law(3, 2, true);
    let mlp = Mlp::new(
        &config(Head::Tanh, vec![0.35, 5.0]),
        N,
        2,
        &compute,
        &mut rng(4),
    )
    .with_mirror(Some(Mirror::new(&R, &S, &compute)))
    .with_anchor(Some(values.clone()), &compute);
    let linear = feedback(&values, Some(vec![0.35, 5.0]), &compute);
    let xs = states(5, 16);
    let x = || compute.tensor(xs.clone(), 16, N);
    assert_close(
        "zero-initialised anchored network vs its law",
        &host(mlp.forward(x())),
        &host(linear.forward(x())),
        1e-12,
    );
    // One output through a linear head: the reverse pass (through the
    // anchor's slope) against central differences.
    let values = AnchorValues {
        control: vec![0.3],
        ..law(6, 1, false)
    };
    let scalar = network(&config(Head::Linear, vec![2.0]), 1, 7, &compute)
        .with_anchor(Some(values), &compute);
    let gradient = host(scalar.input_gradient(x()));
    let f = |moved: Vec<f64>| host(scalar.forward(compute.tensor(moved, 16, N)));
    let fd: Vec<Vec<f64>> = (0..N)
        .map(|i| {
            let d: Vec<f64> = (0..16 * N).map(|k| f64::from(k % N == i)).collect();
            central_difference(f, &xs, &d, 1e-6)
        })
        .collect();
    let fd: Vec<f64> = (0..16 * N).map(|k| fd[k % N][k / N]).collect();
    assert_close("dy/dx of an anchored network", &gradient, &fd, 1e-7);
}

/// The run's prior scale `c` and the game Riccati solution of the vehicle's
/// linearisation.
fn greedy_gains(experiment: &Experiment, trainer: &Trainer) -> (DMatrix<f64>, DMatrix<f64>) {
    let exact = f64_compute();
    let plant = plant::build(&experiment.plant, &exact);
    let solution = linearise(plant.as_ref(), &exact).riccati(true).unwrap();
    let Value::Prior(prior): &Value = trainer.value() else {
        panic!("the vehicle's value has its prior")
    };
    let c = PriorValue::values(prior).scale;
    (solution.theta_star * c, solution.eta_star * c)
}

#[test]
fn an_anchored_run_keeps_the_value_priors_greedy_pair_at_x_e() {
    let file = scratch("anchor-run").join("anchored.toml");
    std::fs::write(&file, anchored_vehicle_network()).unwrap();
    let mut experiment = common::small_experiment(file.to_str().unwrap());
    experiment.optimizer.lr_disturbance = 1e-2;
    let mut trainer = Trainer::new(&experiment).unwrap();
    let (theta, eta) = greedy_gains(&experiment, &trainer);
    let compute = Compute::new(experiment.backend, experiment.precision);
    let bounds = [experiment.policy_bound(), experiment.disturbance_bound()];
    for iterations in [0, 40] {
        for _ in 0..iterations {
            trainer.iterate().unwrap();
        }
        let networks = trainer.networks();
        let players = [
            networks.policy.as_ref().unwrap(),
            networks.disturbance.as_ref().unwrap(),
        ];
        for ((player, gain), bound) in players.into_iter().zip([&theta, &eta]).zip(&bounds) {
            let k = gain.nrows();
            let values = AnchorValues {
                gain: gain.transpose().as_slice().to_vec(),
                state: X_E.to_vec(),
                control: vec![0.0; k],
            };
            let linear = feedback(&values, bound.clone(), &compute);
            let at = |f: &dyn Fn(burn::tensor::Tensor<2>) -> burn::tensor::Tensor<2>,
                      x: Vec<f64>| { host(f(compute.tensor(x, 1, N))) };
            let net = |x: Vec<f64>| at(&|x| player.forward(x), x);
            // The law's slope in f64 (f32 differences at v_x = 10 are rounding).
            let exact = f64_compute();
            let reference = feedback(&values, bound.clone(), &exact);
            let truth = jacobian(|x| host(reference.forward(exact.tensor(x, 1, N))), &X_E);
            // f32 run: differences of f32 outputs at h = 1e-6 would be noise,
            // so the slope is the network's own tangent.
            let rows = compute.tensor(X_E.repeat(N), N, N);
            let identity: Vec<f64> = (0..N * N).map(|i| f64::from(i / N == i % N)).collect();
            let (_, tangent) = player.forward_tangent(rows, compute.tensor(identity, N, N));
            let scale = truth.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for (a, b) in host(tangent).iter().zip(&truth) {
                assert!(
                    (a - b).abs() <= 1e-5 * scale,
                    "after {iterations} iterations: du/dx(x_e) {a} vs the greedy pair's {b}"
                );
            }
            assert_eq!(
                net(X_E.to_vec()),
                vec![0.0; k],
                "u(x_e) after {iterations} iterations"
            );
            if iterations == 0 {
                let xs = states(8, 4);
                let rows = xs.len() / N;
                let x = || compute.tensor(xs.clone(), rows, N);
                assert_close(
                    "the anchored start is the saturated greedy pair",
                    &host(player.forward(x())),
                    &host(linear.forward(x())),
                    1e-5,
                );
            }
        }
    }
}

#[test]
fn an_anchor_on_the_value_or_through_a_softplus_head_is_refused() {
    let dir = scratch("anchor-refused");
    let text = anchored_vehicle_network();
    let cases = [
        (
            text.replacen(
                "head = \"softplus\"\n",
                "head = \"softplus\"\nanchor = \"riccati\"\n",
                1,
            ),
            vec!["field `value`", "`anchor` belongs to the policies"],
        ),
        (
            text.replacen(
                "head = \"tanh\"                        # |w|",
                "head = \"softplus\"                        # |w|",
                1,
            ),
            vec!["disturbance.head", "\"tanh\" or \"linear\""],
        ),
    ];
    for (i, (case, needles)) in cases.iter().enumerate() {
        assert_ne!(case, &text, "case {i} changed the file");
        let file = dir.join(format!("case-{i}.toml"));
        std::fs::write(&file, case).unwrap();
        assert_training_refused(&file, &dir.join(format!("run-{i}")), needles);
    }
    // A well-formed anchored file trains.
    let file = dir.join("anchored.toml");
    std::fs::write(
        &file,
        text.replace("hidden = [256, 256, 256]", "hidden = [8, 8]")
            .replace("agents = 512 ", "agents = 16 "),
    )
    .unwrap();
    ok(&[
        "train",
        "-e",
        file.to_str().unwrap(),
        "--iterations",
        "3",
        "--quiet",
        "--out",
        dir.join("run").to_str().unwrap(),
    ]);
}

#[test]
fn the_built_in_vehicle_anchored_is_vehicle_network_with_both_anchors() {
    let file = scratch("anchor-built-in").join("anchored.toml");
    std::fs::write(
        &file,
        anchored_vehicle_network()
            .replace("name = \"vehicle-network\"", "name = \"vehicle-anchored\""),
    )
    .unwrap();
    assert_eq!(
        Experiment::load("vehicle-anchored").unwrap(),
        Experiment::load(file.to_str().unwrap()).unwrap()
    );
}
