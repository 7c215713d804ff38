//! Every form of the value prior, with random weights: `V` and `dV/dx` are
//! zero at `x_e`, `V = q g(s)` with the form's own `g` written out here (not
//! tpi's), its gradient and tangent agree with central differences, and the
//! export states the form.

use burn::module::Module;
use tpi::approximator::{
    Approximator, Head, PriorForm, PriorValue, PriorValues, Value, ValueFunction, ValueMlpConfig,
};
use tpi::foundation::compute::{Compute, to_vec};

use crate::common::{f64_compute, network_of, random, rng};

const N: usize = 3;
const X_E: [f64; N] = [1.0, -0.5, 0.25];
const P: [f64; N * N] = [2.0, 0.3, 0.0, 0.3, 1.0, -0.2, 0.0, -0.2, 0.5];

fn value(form: PriorForm, compute: &Compute) -> (Value, Value) {
    let head = match form.head() {
        Head::Softplus => "softplus",
        Head::Linear => "linear",
        Head::Tanh => "tanh",
    };
    let config: ValueMlpConfig = toml::from_str(&format!(
        "hidden = [8, 8]\nactivation = \"selu\"\nhead = \"{head}\"\n"
    ))
    .unwrap();
    let config = config.layers;
    let net = network_of(&config, N, 1, 7, compute);
    let values = PriorValues {
        p: P.to_vec(),
        state: X_E.to_vec(),
        scale: if form.anchored() { 1.0 } else { 1.7 },
        form,
        floor: if form.takes_floor() { 0.4 } else { 0.0 },
    };
    (
        Value::Prior(PriorValue::new(net.clone(), values, compute)),
        Value::Mlp(net),
    )
}

fn q(x: &[f64]) -> f64 {
    let e: Vec<f64> = x.iter().zip(X_E).map(|(a, b)| a - b).collect();
    (0..N * N).map(|k| e[k / N] * P[k] * e[k % N]).sum()
}

/// The form's `g(s)` as docs/design.md states it, `s` the network's output
/// after its head (`s0` at `x_e`).
fn level(form: PriorForm, s: f64, s0: f64) -> f64 {
    match form {
        PriorForm::OnePlus => 1.7 * (1.0 + s),
        PriorForm::Unit => 0.4 + 1.7 * s,
        PriorForm::Exp => 1.7 * s.exp(),
        PriorForm::Anchored => (s - s0).exp(),
    }
}

#[test]
fn every_form_is_zero_with_zero_gradient_at_x_e_and_its_level_is_the_documented_one() {
    let compute = f64_compute();
    let (_, xs) = random(&compute, &mut rng(11), 16, N, 1.0);
    for form in PriorForm::ALL {
        let (prior, network) = value(form, &compute);
        let (prior, network) = (prior.valid(), network.valid());
        let at = |v: &Value, x: &[f64]| to_vec(v.forward(compute.tensor(x.to_vec(), 1, N)))[0];
        assert_eq!(at(&prior, &X_E), 0.0, "{}: V(x_e)", form.name());
        let g = to_vec(prior.input_gradient(compute.tensor(X_E.to_vec(), 1, N)));
        assert!(
            g.iter().all(|g| g.abs() < 1e-12),
            "{}: dV/dx(x_e) = {g:?}",
            form.name()
        );
        let s0 = at(&network, &X_E);
        for x in xs.chunks(N) {
            let expected = q(x) * level(form, at(&network, x), s0);
            let got = at(&prior, x);
            assert!(
                (got - expected).abs() < 1e-12 * expected.abs().max(1.0),
                "{}: V = {got} against q g(s) = {expected}",
                form.name()
            );
        }
        // The gradient and the tangent against central differences of V.
        let (_, directions) = random(&compute, &mut rng(12), 16, N, 1.0);
        let x = compute.tensor(xs.clone(), 16, N);
        let gradient = to_vec(prior.input_gradient(x.clone()));
        let (_, tangent) = prior.forward_tangent(x, compute.tensor(directions.clone(), 16, N));
        let tangent = to_vec(tangent);
        for (r, (x, d)) in xs.chunks(N).zip(directions.chunks(N)).enumerate() {
            let h = 1e-6;
            let shifted =
                |t: f64| -> Vec<f64> { x.iter().zip(d).map(|(a, b)| a + t * b).collect() };
            let fd = (at(&prior, &shifted(h)) - at(&prior, &shifted(-h))) / (2.0 * h);
            let along: f64 = (0..N).map(|i| gradient[r * N + i] * d[i]).sum();
            let scale = fd.abs().max(1.0);
            assert!(
                (along - fd).abs() < 1e-6 * scale,
                "{}: gradient . d {along} against {fd}",
                form.name()
            );
            assert!(
                (tangent[r] - fd).abs() < 1e-6 * scale,
                "{}: tangent {} against {fd}",
                form.name(),
                tangent[r]
            );
        }
        assert!(form.evaluation().starts_with("V = "), "{}", form.name());
        assert_eq!(PriorForm::named(form.name()), Some(form));
    }
}
