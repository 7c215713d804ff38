//! The network's input maps (`input_scale = "state-set"` and `"prior"`):
//! the mapped network is the plain one at `(x - m) / r`, the prior's map
//! gives `q` as the squared length with unit RMS per coordinate over the
//! box, the tangent and input gradient match central differences (plain
//! and fused layers, with a mirror; the prior's `W` is not symmetric, so
//! a gradient taken through `W` in place of `W'` fails), and the maps fold
//! into the first layer for export; `"prior"` is refused where there is no
//! Riccati prior to read.

use crate::common;

use common::{assert_close, central_difference, f64_compute, host, network, random, rng};
use tpi::approximator::{Activation, Approximator, Head, InputMap, InputScale, Mirror, Mlp};
use tpi::approximator::{MlpConfig, PriorForm, PriorValues, ValueFunction};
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

/// A positive definite `P` with every entry non-zero, about
/// `x_e = [10, 0, 0, 0, 0]`, as the prior's.
fn prior() -> PriorValues {
    let a: Vec<f64> = (0..25).map(|k| ((k * 7 % 11) as f64 - 5.0) / 5.0).collect();
    let p = (0..25)
        .map(|k| {
            let (i, j) = (k / 5, k % 5);
            let aa: f64 = (0..5).map(|m| a[i * 5 + m] * a[j * 5 + m]).sum();
            aa + if i == j { 0.5 } else { 0.0 }
        })
        .collect();
    PriorValues {
        p,
        state: vec![10.0, 0.0, 0.0, 0.0, 0.0],
        scale: 1.0,
        form: PriorForm::Unit,
        floor: 0.0,
    }
}

fn map(scale: InputScale, compute: &Compute) -> Option<InputMap> {
    InputMap::of(scale, [&LOWER, &UPPER], Some(&prior()), compute)
}

fn mapped(plain: &Mlp, scale: InputScale, compute: &Compute) -> Mlp {
    plain.clone().with_input(map(scale, compute))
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
    let net = mapped(&plain, InputScale::StateSet, &compute);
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
fn the_prior_map_gives_q_as_the_squared_length_with_unit_rms_over_the_box() {
    let compute = f64_compute();
    let map = map(InputScale::Prior, &compute).expect("a map");
    let values = prior();
    let q = |x: &[f64]| -> f64 {
        let e: Vec<f64> = x.iter().zip(&values.state).map(|(a, b)| a - b).collect();
        (0..25).map(|k| e[k / 5] * values.p[k] * e[k % 5]).sum()
    };
    // sigma^2 = tr(P S) / n, S = diag(r^2 / 3) for a box centred on x_e.
    let sigma2: f64 = (0..5)
        .map(|i| values.p[i * 6] * (0.5 * (UPPER[i] - LOWER[i])).powi(2) / 3.0)
        .sum::<f64>()
        / 5.0;
    let rows = 4000;
    let xs = states(&compute, 9, rows);
    let z = host(map.states(compute.tensor(xs.clone(), rows, 5)));
    let lengths: Vec<f64> = z.chunks(5).map(|r| r.iter().map(|v| v * v).sum()).collect();
    let scaled: Vec<f64> = xs.chunks(5).map(|x| q(x) / sigma2).collect();
    assert_close("|z|^2 against q / sigma^2", &lengths, &scaled, 1e-10);
    let mean = lengths.iter().sum::<f64>() / rows as f64;
    assert!(
        (mean / 5.0 - 1.0).abs() < 0.05,
        "mean |z|^2 over the box {mean}, expected 5 (unit RMS per coordinate)"
    );
}

#[test]
fn the_mapped_tangent_and_gradient_match_central_differences() {
    for fused in [true, false] {
        let compute = match fused {
            true => f64_compute(),
            false => f64_compute().plain_ops(),
        };
        for (seed, mirror, scale) in [
            (5, false, InputScale::StateSet),
            (6, true, InputScale::StateSet),
            (5, false, InputScale::Prior),
            (6, true, InputScale::Prior),
        ] {
            let plain = network(&config(Head::Softplus), 1, seed, &compute);
            let net = mapped(&plain, scale, &compute).with_mirror(
                mirror.then(|| Mirror::new(&[1.0, -1.0, -1.0, -1.0, -1.0], &[1.0], &compute)),
            );
            let xs = states(&compute, 10 + seed, 12);
            let (xdot, xdots) = random(&compute, &mut rng(20 + seed), 12, 5, 1.0);
            let x = compute.tensor(xs.clone(), 12, 5);
            let f = |moved: Vec<f64>| host(net.forward(compute.tensor(moved, 12, 5)));
            let fd = central_difference(f, &xs, &xdots, 1e-6);
            let (_, ydot) = net.forward_tangent(x.clone(), xdot.clone());
            let what = format!("tangent ({scale:?}, fused {fused}, mirror {mirror})");
            assert_close(&what, &host(ydot), &fd, 1e-7);
            let gradient = host(net.input_gradient(x));
            let along: Vec<f64> = gradient
                .chunks(5)
                .zip(xdots.chunks(5))
                .map(|(g, d)| g.iter().zip(d).map(|(a, b)| a * b).sum())
                .collect();
            let what = format!("dV/dx . xdot ({scale:?}, fused {fused}, mirror {mirror})");
            assert_close(&what, &along, &fd, 1e-7);
        }
    }
}

#[test]
fn an_export_folds_the_map_into_the_first_layer() {
    let compute = f64_compute();
    for (head, outputs, scale) in [
        (Head::Softplus, 1, InputScale::StateSet),
        (Head::Tanh, 2, InputScale::StateSet),
        (Head::Softplus, 1, InputScale::Prior),
    ] {
        let net = mapped(
            &network(&config(head), outputs, 7, &compute),
            scale,
            &compute,
        );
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

#[test]
fn the_prior_input_map_needs_the_values_riccati_prior() {
    // `input_scale = "prior"` reads the value prior's `P`: a value without
    // one, and the policies, which have none, are refused before any run
    // folder.
    let dir = common::scratch("input-prior");
    for (name, text, needles) in [
        (
            "no-prior",
            "extends = \"vehicle\"\n[value]\ninput_scale = \"prior\"\n[value.prior]\nkind = \"none\"\n",
            vec!["value.input_scale", "kind = \"none\""],
        ),
        (
            "disturbance",
            "extends = \"vehicle\"\n[disturbance]\ninput_scale = \"prior\"\n",
            vec!["disturbance.input_scale", "the value's"],
        ),
    ] {
        let file = dir.join(format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        common::assert_training_refused(&file, &dir.join(name), &needles);
    }
}
