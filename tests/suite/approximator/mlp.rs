//! The MLP approximator: zero initialisation, its tangent against central
//! finite differences through every head, its input gradient, and the
//! gradients of the TPI losses in one weight of each network (f64).

use crate::common;

use burn::module::{Module, Param};
use common::{assert_close, central_difference, f64_compute, host, network, random, rng};
use tpi::approximator::{Activation, Head, MlpConfig};
use tpi::approximator::{Approximator, Mlp, ValueFunction};
use tpi::experiment::Experiment;
use tpi::foundation::compute::{BackendKind, Compute, Precision, scalar, to_vec};
use tpi::iteration::hamiltonian::{
    PlayerGradients, Players, reverse_gradient, with_gradient, with_tangent,
};
use tpi::problem::plant;

fn config(head: Head, activation: Activation, scale: Option<Vec<f64>>) -> MlpConfig {
    MlpConfig {
        scale,
        ..common::mlp_config(&[12, 9], activation, head)
    }
}

/// The same network with one weight moved by `h`.
fn bumped(mlp: &Mlp, layer: usize, index: usize, h: f64, compute: &Compute) -> Mlp {
    let mut mlp = mlp.clone();
    let [rows, cols] = mlp.layers[layer].weight.val().dims();
    let mut values = to_vec(mlp.layers[layer].weight.val());
    values[index] += h;
    mlp.layers[layer].weight =
        Param::from_tensor(compute.tensor_on(values, rows, cols, &compute.autodiff_device()));
    mlp
}

/// A batch of vehicle-like states, away from v_x = 0.
fn states(compute: &Compute, seed: u64, rows: usize) -> (burn::tensor::Tensor<2>, Vec<f64>) {
    let (x, mut xs) = random(compute, &mut rng(seed), rows, 5, 1.0);
    for row in xs.chunks_mut(5) {
        row[0] += 10.0;
    }
    drop(x);
    (compute.tensor(xs.clone(), rows, 5), xs)
}

#[test]
fn zero_initialisation_gives_u_and_w_zero_and_v_softplus_zero() {
    let compute = f64_compute();
    let (x, _) = states(&compute, 1, 8);
    let policy = Mlp::new(
        &config(Head::Tanh, Activation::Selu, Some(vec![0.349, 5.0])),
        5,
        2,
        &compute,
        &mut rng(1),
    );
    assert!(
        host(policy.forward(x.clone())).iter().all(|u| *u == 0.0),
        "u must be exactly 0"
    );
    let value = Mlp::new(
        &config(Head::Softplus, Activation::Selu, None),
        5,
        1,
        &compute,
        &mut rng(2),
    );
    for v in host(value.forward(x.clone())) {
        assert!((v - std::f64::consts::LN_2).abs() < 1e-15, "V = {v}");
    }
    // The hidden layers are not zero (a network with every weight zero never moves).
    assert!(
        to_vec(policy.layers[0].weight.val())
            .iter()
            .any(|w| *w != 0.0)
    );
    assert!(host(value.input_gradient(x)).iter().all(|g| *g == 0.0));
}

#[test]
fn tangent_matches_central_differences_through_every_head() {
    let compute = f64_compute();
    let cases = [
        (config(Head::Softplus, Activation::Selu, None), 1),
        (
            config(
                Head::Tanh,
                Activation::Selu,
                Some(vec![std::f64::consts::PI / 9.0, 5.0]),
            ),
            2,
        ),
        (config(Head::Tanh, Activation::Selu, None), 1),
        (
            config(Head::Linear, Activation::Tanh, Some(vec![2.0, -0.5, 1.5])),
            3,
        ),
    ];
    for (seed, (config, outputs)) in cases.iter().enumerate() {
        let mlp = network(config, *outputs, seed as u64, &compute);
        let (x, xs) = states(&compute, 10 + seed as u64, 20);
        let (xdot, xdots) = random(&compute, &mut rng(20 + seed as u64), 20, 5, 1.0);
        let (y, ydot) = mlp.forward_tangent(x.clone(), xdot.clone());
        assert_close(
            "forward_tangent's forward",
            &host(y),
            &host(mlp.forward(x.clone())),
            1e-13,
        );
        let h = 1e-6;
        let fd = central_difference(
            |moved| host(mlp.forward(compute.tensor(moved, 20, 5))),
            &xs,
            &xdots,
            h,
        );
        assert_close(
            &format!("tangent, head {:?}", config.head),
            &host(ydot.clone()),
            &fd,
            1e-6,
        );
        if *outputs == 1 {
            let g = host((mlp.input_gradient(x) * xdot).sum_dim(1));
            assert_close("dV/dx . xdot vs tangent", &g, &host(ydot), 1e-12);
        }
    }
}

/// Value, policy and disturbance networks with the vehicle's heads, scales
/// and numbers of outputs, random weights.
fn vehicle_networks(compute: &Compute) -> [Mlp; 3] {
    let value = network(
        &config(Head::Softplus, Activation::Selu, None),
        1,
        1,
        compute,
    );
    let policy = network(
        &config(Head::Tanh, Activation::Selu, Some(vec![0.349, 5.0])),
        2,
        2,
        compute,
    );
    let disturbance = network(&config(Head::Tanh, Activation::Selu, None), 1, 3, compute);
    [value, policy, disturbance]
}

#[test]
fn loss_gradients_match_finite_differences_in_one_weight_of_each_network() {
    let compute = f64_compute();
    let experiment = Experiment::load("vehicle").unwrap();
    let plant = plant::build(&experiment.plant, &compute);
    let plant = plant.as_ref();
    let [value, policy, disturbance] = vehicle_networks(&compute);
    let (x, _) = states(&compute, 4, 32);

    let value_loss = |v: &Mlp| {
        let (u, w) = (
            policy.forward(x.clone()).detach(),
            disturbance.forward(x.clone()).detach(),
        );
        with_tangent(plant, v, x.clone(), u, w).abs().mean()
    };
    let policy_loss = |v: &Mlp, p: &Mlp, d: &Mlp, reverse: bool| {
        let w = d.forward(x.clone());
        let w = if reverse { reverse_gradient(w) } else { w };
        with_gradient(
            plant,
            v.valid().input_gradient(x.clone()),
            x.clone(),
            p.forward(x.clone()),
            w,
        )
        .mean()
    };
    let h = 1e-6;
    // Value phase: a weight of the first hidden layer (reached through the tangent's SELU') and of the last.
    let grads = value_loss(&value).backward();
    for (layer, index) in [(0, 7), (2, 3)] {
        let g = to_vec(value.layers[layer].weight.val().grad(&grads).unwrap())[index];
        let fd = (scalar(value_loss(&bumped(&value, layer, index, h, &compute)))
            - scalar(value_loss(&bumped(&value, layer, index, -h, &compute))))
            / (2.0 * h);
        assert!(
            (g - fd).abs() < 1e-6 * fd.abs().max(1.0),
            "value layer {layer}[{index}]: {g} vs {fd}"
        );
    }
    // Policy phase: one backward gives the policy's gradient and minus the disturbance's.
    let grads = policy_loss(&value, &policy, &disturbance, true).backward();
    let g_policy = to_vec(policy.layers[1].weight.val().grad(&grads).unwrap())[5];
    let g_disturbance = to_vec(disturbance.layers[0].weight.val().grad(&grads).unwrap())[2];
    let fd_policy = (scalar(policy_loss(
        &value,
        &bumped(&policy, 1, 5, h, &compute),
        &disturbance,
        false,
    )) - scalar(policy_loss(
        &value,
        &bumped(&policy, 1, 5, -h, &compute),
        &disturbance,
        false,
    ))) / (2.0 * h);
    let fd_disturbance = (scalar(policy_loss(
        &value,
        &policy,
        &bumped(&disturbance, 0, 2, h, &compute),
        false,
    )) - scalar(policy_loss(
        &value,
        &policy,
        &bumped(&disturbance, 0, 2, -h, &compute),
        false,
    ))) / (2.0 * h);
    assert!(
        (g_policy - fd_policy).abs() < 1e-6 * fd_policy.abs().max(1.0),
        "policy: {g_policy} vs {fd_policy}"
    );
    assert!(
        (g_disturbance + fd_disturbance).abs() < 1e-6 * fd_disturbance.abs().max(1.0),
        "disturbance ascends: {g_disturbance} vs -{fd_disturbance}"
    );
}

/// Every parameter's gradient in `grads`, flattened.
fn parameter_gradients(mlp: &Mlp, grads: &burn::tensor::Gradients) -> Vec<f64> {
    (mlp.layers.iter())
        .flat_map(|l| [l.weight.val(), l.bias.val()])
        .flat_map(|p| host(p.grad(grads).expect("a parameter's gradient")))
        .collect()
}

/// The policy phase's backward per network (as the trainer runs them, side
/// by side) gives the one backward's gradients through both networks, to
/// the bit, on the fused layers in f32 and f64 and on the plain path.
#[test]
fn a_backward_per_network_gives_the_joined_backwards_gradients() {
    let experiment = Experiment::load("vehicle").unwrap();
    for compute in [
        Compute::new(BackendKind::Flex, Precision::F32),
        f64_compute(),
        Compute::new(BackendKind::Ndarray, Precision::F32),
    ] {
        let plant = plant::build(&experiment.plant, &compute);
        let [value, policy, disturbance] = vehicle_networks(&compute);
        let (x, _) = states(&compute, 5, 64);
        let gradients = |players: fn(_, _) -> Players| {
            let players = players(policy.forward(x.clone()), disturbance.forward(x.clone()));
            let (u, w) = players.inputs();
            let value_gradient = value.valid().input_gradient(x.clone());
            let loss = with_gradient(plant.as_ref(), value_gradient, x.clone(), u, w).mean();
            let (of_policy, of_disturbance) = match players.gradients(loss.backward()) {
                PlayerGradients::Joined(grads) => (
                    parameter_gradients(&policy, &grads),
                    parameter_gradients(&disturbance, &grads),
                ),
                PlayerGradients::Seeded(control, against) => (
                    parameter_gradients(&policy, &control.backward()),
                    parameter_gradients(&disturbance, &against.backward()),
                ),
            };
            assert!(of_policy.iter().chain(&of_disturbance).any(|g| *g != 0.0));
            (of_policy, of_disturbance)
        };
        assert_eq!(
            gradients(Players::joined),
            gradients(Players::seeded),
            "{compute:?}"
        );
    }
}

/// Under a mirror that flips every input, a tanh network with zero biases
/// is odd, and an output whose sign the mirror keeps is its bias whatever
/// the weights: there its hidden biases start drawn. An output the mirror
/// flips, or a network of SELU (not odd), keeps zero biases.
#[test]
fn a_full_mirror_draws_the_hidden_biases_where_an_output_keeps_its_sign() {
    let compute = f64_compute();
    let drawn = |activation: Activation, s: &[f64]| -> bool {
        let config = common::mlp_config(&[6, 6], activation, Head::Linear);
        let mut rng = rng(0);
        let net = Mlp::new(&config, 2, s.len(), &compute, &mut rng).with_mirror_at_start(
            Some((&[-1.0, -1.0], s)),
            &compute,
            &mut rng,
        );
        let (layers, ..) = net.values();
        layers[..layers.len() - 1]
            .iter()
            .any(|l| l.bias.iter().any(|b| *b != 0.0))
    };
    assert!(drawn(Activation::Tanh, &[1.0]));
    assert!(drawn(Activation::Tanh, &[-1.0, 1.0]));
    assert!(!drawn(Activation::Tanh, &[-1.0]));
    assert!(!drawn(Activation::Selu, &[1.0]));
}
