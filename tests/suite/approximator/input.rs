//! The network's input map (`input_scale = "state-set"`): the mapped
//! network is the plain one at `(x - m) / r`, its tangent and input
//! gradient match central differences (plain and fused layers, with a
//! mirror), and the map folds into the first layer for export.

use crate::common;

use common::{assert_close, central_difference, f64_compute, host, network, random, rng};
use tpi::approximator::{Activation, Approximator, Head, InputMap, InputScale, Mirror, Mlp};
use tpi::approximator::{MlpConfig, ValueFunction};
use tpi::foundation::compute::Compute;

/// A vehicle-like state set: `v_x` about 10, the other states about 0.
const LOWER: [f64; 5] = [5.0, -3.0, -2.0, -1.0, -4.0];
const UPPER: [f64; 5] = [15.0, 3.0, 2.0, 1.0, 4.0];

fn config(head: Head) -> MlpConfig {
    MlpConfig {
        input_scale: InputScale::StateSet,
        ..common::mlp_config(&[12, 9], Activation::Selu, head)
    }
}

fn mapped(plain: &Mlp, compute: &Compute) -> Mlp {
    plain.clone().with_input(InputMap::of(
        InputScale::StateSet,
        [&LOWER, &UPPER],
        compute,
    ))
}

/// Rows inside the state set.
fn states(compute: &Compute, seed: u64, rows: usize) -> Vec<f64> {
    let (_, unit) = random(compute, &mut rng(seed), rows, 5, 1.0);
    unit.chunks(5)
        .flat_map(|row| {
            row.iter()
                .zip(LOWER.iter().zip(&UPPER))
                .map(|(z, (l, u))| 0.5 * (l + u) + 0.5 * (u - l) * z)
                .collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn the_mapped_network_is_the_plain_one_at_the_mapped_state() {
    let compute = f64_compute();
    let plain = network(&config(Head::Softplus), 1, 3, &compute);
    let net = mapped(&plain, &compute);
    let xs = states(&compute, 4, 16);
    let moved: Vec<f64> = xs
        .chunks(5)
        .flat_map(|row| {
            row.iter()
                .zip(LOWER.iter().zip(&UPPER))
                .map(|(x, (l, u))| (x - 0.5 * (l + u)) * 2.0 / (u - l))
                .collect::<Vec<_>>()
        })
        .collect();
    let at = |v: &[f64]| compute.tensor(v.to_vec(), 16, 5);
    let (a, b) = (host(net.forward(at(&xs))), host(plain.forward(at(&moved))));
    assert_close("V(x) against V_plain((x - m) / r)", &a, &b, 1e-14);
    assert!(
        host(plain.forward(at(&xs)))
            .iter()
            .zip(&a)
            .any(|(p, m)| (p - m).abs() > 1e-3),
        "the map must change the function"
    );
}

#[test]
fn the_mapped_tangent_and_gradient_match_central_differences() {
    for fused in [true, false] {
        let compute = match fused {
            true => f64_compute(),
            false => f64_compute().plain_ops(),
        };
        for (seed, mirror) in [(5, false), (6, true)] {
            let plain = network(&config(Head::Softplus), 1, seed, &compute);
            let net = mapped(&plain, &compute).with_mirror(
                mirror.then(|| Mirror::new(&[1.0, -1.0, -1.0, -1.0, -1.0], &[1.0], &compute)),
            );
            let xs = states(&compute, 10 + seed, 12);
            let (xdot, xdots) = random(&compute, &mut rng(20 + seed), 12, 5, 1.0);
            let x = compute.tensor(xs.clone(), 12, 5);
            let f = |moved: Vec<f64>| host(net.forward(compute.tensor(moved, 12, 5)));
            let fd = central_difference(f, &xs, &xdots, 1e-6);
            let (_, ydot) = net.forward_tangent(x.clone(), xdot.clone());
            let what = format!("tangent (fused {fused}, mirror {mirror})");
            assert_close(&what, &host(ydot), &fd, 1e-7);
            let gradient = host(net.input_gradient(x));
            let along: Vec<f64> = gradient
                .chunks(5)
                .zip(xdots.chunks(5))
                .map(|(g, d)| g.iter().zip(d).map(|(a, b)| a * b).sum())
                .collect();
            let what = format!("dV/dx . xdot (fused {fused}, mirror {mirror})");
            assert_close(&what, &along, &fd, 1e-7);
        }
    }
}

#[test]
fn an_export_folds_the_map_into_the_first_layer() {
    let compute = f64_compute();
    for (head, outputs) in [(Head::Softplus, 1), (Head::Tanh, 2)] {
        let net = mapped(&network(&config(head), outputs, 7, &compute), &compute);
        let (layers, scale, activation, head) = net.values();
        let folded = Mlp::from_values(layers, scale, activation, head, &compute);
        let x = compute.tensor(states(&compute, 8, 16), 16, 5);
        assert_close(
            "the folded network against the mapped one",
            &host(folded.forward(x.clone())),
            &host(net.forward(x)),
            1e-12,
        );
    }
}
