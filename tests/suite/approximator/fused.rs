//! The fused dense layers (burn-flex) against the plain tensor-op path: the
//! same network values built both ways give the same outputs, tangents,
//! input gradients, parameter gradients and the input gradient's own
//! gradients, through every activation and
//! head, on batches of several row blocks with a partial last one; and a few
//! training iterations on burn-ndarray (plain) and burn-flex (fused) agree.
//! The networks have few inputs and outputs (the kernels' row-by-row first
//! layer and skinny output layer) and wider hidden layers (gemm).
//!
//! f64 agrees to about 1e-15 relative, not bit for bit: the fused layer's
//! products sum in gemm's blocks on one core per row block, the backend's
//! matmul in its own order.

use crate::common;

use burn::module::Module;
use burn::tensor::Tensor;
use common::{assert_close, host, network, random, rng, set_hidden};
use tpi::approximator::{Activation, Head, MlpConfig};
use tpi::approximator::{Approximator, Mlp, ValueFunction};
use tpi::experiment::Experiment;
use tpi::foundation::compute::{BackendKind, Compute, Precision};
use tpi::foundation::host::Real;
use tpi::trainer::Trainer;

/// More rows than two of the kernels' 512-row blocks.
const ROWS: usize = 1100;

/// Hidden widths above the kernels' small-product limit (16), inputs below it.
fn config(activation: Activation, head: Head) -> MlpConfig {
    MlpConfig {
        scale: Some(vec![2.0, 0.5]),
        ..common::mlp_config(&[40, 24], activation, head)
    }
}

/// The same network on the fused path and on the plain path, with a random
/// (non-zero) last layer.
fn networks(config: &MlpConfig, compute: &Compute, seed: u64) -> (Mlp, Mlp) {
    let mlp = network(config, 2, seed, compute);
    let (layers, scale, activation, head) = mlp.values();
    let plain_compute = compute.clone().plain_ops();
    let plain = Mlp::from_values(layers, scale, activation, head, &plain_compute);
    assert!(compute.fused_ops() && !plain_compute.fused_ops());
    (mlp, plain)
}

/// Outputs, tangents (with and without the outputs), input gradient and the
/// gradients of every parameter of `sum(y r) + sum(ydot r')`, flattened in
/// that order.
fn everything(mlp: &Mlp, x: &Tensor<2>, xdot: &Tensor<2>, weights: &[Tensor<2>; 2]) -> Vec<f64> {
    let valid = mlp.valid();
    let mut out = host(valid.forward(x.clone()));
    let (y, ydot) = valid.forward_tangent(x.clone(), xdot.clone());
    out.extend(host(y));
    out.extend(host(ydot));
    out.extend(host(valid.time_derivative(x.clone(), xdot.clone())));
    out.extend(host(valid.input_gradient(x.clone())));
    let (y, ydot) = mlp.forward_tangent(x.clone().autodiff(), xdot.clone().autodiff());
    let [r, r_dot] = weights;
    let loss = (y * r.clone().autodiff()).sum() + (ydot * r_dot.clone().autodiff()).sum();
    let grads = loss.backward();
    for layer in &mlp.layers {
        out.extend(host(
            layer.weight.val().grad(&grads).expect("weight gradient"),
        ));
        out.extend(host(layer.bias.val().grad(&grads).expect("bias gradient")));
    }
    let loss = (mlp.forward(x.clone().autodiff()) * r.clone().autodiff()).sum();
    let grads = loss.backward();
    for layer in &mlp.layers {
        out.extend(host(
            layer.weight.val().grad(&grads).expect("weight gradient"),
        ));
    }
    // The input gradient's own backward (the value phase's, through
    // `dV/dx` in H; the audit's, through the greedy law): in the state and
    // in every parameter.
    let x_ad = x.clone().autodiff().require_grad();
    let loss = (mlp.input_gradient(x_ad.clone()) * xdot.clone().autodiff()).sum();
    let grads = loss.backward();
    out.extend(host(x_ad.grad(&grads).expect("state gradient")));
    for layer in &mlp.layers {
        out.extend(host(
            layer.weight.val().grad(&grads).expect("weight gradient"),
        ));
        // Absent where it does not reach the loss (the last layer's under a
        // linear head): zero.
        let bias = layer.bias.val();
        let zeros = vec![0.0; bias.dims()[1]];
        out.extend(bias.grad(&grads).map_or(zeros, host));
    }
    out
}

fn fused_matches_plain(precision: Precision, tolerance: f64) {
    let compute = Compute::new(BackendKind::Flex, precision);
    for (k, (activation, head)) in [
        (Activation::Selu, Head::Tanh),
        (Activation::Selu, Head::Softplus),
        (Activation::Selu, Head::Linear),
        (Activation::Tanh, Head::Tanh),
        (Activation::Tanh, Head::Softplus),
    ]
    .into_iter()
    .enumerate()
    {
        let seed = 10 * k as u64;
        let (fused, plain) = networks(&config(activation, head), &compute, seed);
        let (x, _) = random(&compute, &mut rng(seed + 3), ROWS, 5, 2.0);
        let (xdot, _) = random(&compute, &mut rng(seed + 4), ROWS, 5, 1.0);
        let weights = [
            random(&compute, &mut rng(seed + 5), ROWS, 2, 1.0).0,
            random(&compute, &mut rng(seed + 6), ROWS, 2, 1.0).0,
        ];
        let expected = everything(&plain, &x, &xdot, &weights);
        let got = everything(&fused, &x, &xdot, &weights);
        assert_close(
            &format!("{activation:?}/{head:?} {precision:?}"),
            &got,
            &expected,
            tolerance,
        );
    }
}

#[test]
fn the_fused_layer_matches_the_plain_path_in_f64() {
    fused_matches_plain(Precision::F64, 1e-11);
}

#[test]
fn the_fused_layer_matches_the_plain_path_in_f32() {
    // f32 rounding of sums over 1100 rows, and the kernel's own e^x.
    fused_matches_plain(Precision::F32, 2e-4);
}

#[test]
fn the_f32_exponential_is_within_an_ulp_of_exp() {
    let worst = (0..=870_000)
        .map(|i| -87.0 + i as f64 * 1e-4)
        .map(|x| {
            let got = f64::from((x as f32).exp_nonpositive());
            let exact = f64::from(x as f32).exp();
            (got - exact).abs() / exact
        })
        .fold(0.0, f64::max);
    assert!(worst < 1.2e-7, "largest relative error {worst:e}");
    assert_eq!(0.0f32.exp_nonpositive(), 1.0);
    assert!((-200.0f32).exp_nonpositive() < 1e-37);
}

/// A vehicle run (`name`: the greedy law, or the policy network) of more
/// agents than one row block, small networks, in f64.
fn vehicle_on(name: &str, backend: BackendKind) -> Experiment {
    let mut e = Experiment::load(name).unwrap();
    e.iterations = 6;
    e.state_set.agents = 600;
    e.backend = backend;
    e.precision = Precision::F64;
    set_hidden(&mut e, &[24, 24]);
    e.check("vehicle on one backend").unwrap();
    e
}

#[test]
fn training_on_flex_fused_follows_ndarray_plain() {
    use tpi::approximator::{Policy, Value};
    let layers = |mlp: &tpi::approximator::Mlp| -> Vec<f64> {
        mlp.values().0.into_iter().flat_map(|l| l.weight).collect()
    };
    let run = |name: &str, backend| {
        let experiment = vehicle_on(name, backend);
        let mut trainer = Trainer::new(&experiment).expect("a valid experiment");
        let losses: Vec<f64> = (0..experiment.iterations)
            .flat_map(|_| {
                let r = trainer.iterate().unwrap();
                [r.mean_abs_h, r.mean_h]
            })
            .collect();
        let mut weights = match trainer.value() {
            Value::Prior(prior) => layers(&prior.network),
            _ => unreachable!("the vehicle's value is a network on the prior"),
        };
        if let Some(Policy::Mlp(mlp)) = trainer.policy() {
            weights.extend(layers(mlp));
        }
        (losses, weights)
    };
    // The greedy law (the default) and the policy network.
    for name in ["vehicle", "vehicle-network"] {
        let (plain_losses, plain_weights) = run(name, BackendKind::Ndarray);
        let (fused_losses, fused_weights) = run(name, BackendKind::Flex);
        assert_close(
            &format!("{name}: losses"),
            &fused_losses,
            &plain_losses,
            1e-9,
        );
        assert_close(
            &format!("{name}: weights"),
            &fused_weights,
            &plain_weights,
            1e-9,
        );
    }
}
