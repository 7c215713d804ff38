//! The share of states where a prior's form is at its floor: the network's
//! output below `AT_FLOOR`, where `V = g(0) q` and the head's slope is
//! below 1e-3 too; reported for the forms with a floor and none other.

use tpi::approximator::{
    AT_FLOOR, Activation, LayerValues, Mlp, PriorForm, PriorValue, PriorValues, Value,
};
use tpi::foundation::compute::to_vec;

use crate::common::f64_compute;

/// `V = q g(s)` on two states whose network's output is `softplus(bias +
/// slope x1)`: at its floor where `bias + slope x1` is very negative.
fn value(form: PriorForm, bias: f64, slope: f64) -> Value {
    let compute = f64_compute();
    let head = form.head();
    let layers = vec![
        LayerValues {
            inputs: 2,
            outputs: 1,
            weight: vec![1.0, 0.0],
            bias: vec![0.0],
        },
        LayerValues {
            inputs: 1,
            outputs: 1,
            weight: vec![slope],
            bias: vec![bias],
        },
    ];
    // One hidden unit, `selu(x1)`: linear in x1 > 0.
    let network = Mlp::from_values(layers, vec![1.0], Activation::Selu, head, &compute);
    let values = PriorValues {
        p: vec![1.0, 0.0, 0.0, 1.0],
        state: vec![0.0, 0.0],
        scale: 2.0,
        form,
        floor: 0.5,
    };
    Value::Prior(PriorValue::new(network, values, &compute))
}

fn floor_share(value: &Value, xs: &[f64]) -> Option<f64> {
    let compute = f64_compute();
    let x = compute.tensor_on(xs.to_vec(), xs.len() / 2, 2, &compute.autodiff_device());
    let (_, levels) = value.gradient_and_levels(x);
    levels
        .expect("a prior has levels")
        .floor
        .map(|t| to_vec(t.reshape([1, 1]))[0])
}

#[test]
fn the_floor_share_counts_the_states_where_the_form_binds() {
    // Four states with x1 = 0.5, 1, 2, 4: s = softplus(b + k x1).
    let xs = [0.5, 0.3, 1.0, -0.2, 2.0, 0.7, 4.0, -1.0];
    for form in [PriorForm::OnePlus, PriorForm::Unit] {
        // Far below zero everywhere: at the floor everywhere.
        assert_eq!(floor_share(&value(form, -20.0, 0.0), &xs), Some(1.0));
        // At zero: softplus(0) = 0.69, nowhere at the floor.
        assert_eq!(floor_share(&value(form, 0.0, 0.0), &xs), Some(0.0));
        // b + 3 selu(x1) with b = -12 (selu(x) = 1.0507 x for x > 0): -10.4,
        // -8.8 (softplus below 1e-3) and -5.7, 0.6 (above).
        let half = floor_share(&value(form, -12.0, 3.0), &xs);
        assert_eq!(half, Some(0.5), "{form:?}");
        let s = |z: f64| z.exp().ln_1p();
        assert!(s(-8.8) < AT_FLOOR && s(-5.7) > AT_FLOOR);
    }
    // The exp form has no floor to report.
    assert_eq!(floor_share(&value(PriorForm::Exp, -20.0, 0.0), &xs), None);
}

#[test]
fn a_run_reports_its_floor_share_in_the_metrics_and_the_verdict() {
    let dir = crate::common::scratch("floor-run");
    let run = dir.join("run");
    let out = crate::common::ok(&[
        "train",
        "-e",
        "pendulum",
        "--agents",
        "16",
        "--iterations",
        "20",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let header: Vec<&str> = metrics.lines().next().unwrap().split(',').collect();
    let column = header
        .iter()
        .position(|c| *c == "floor_share")
        .expect("a floor_share column");
    let last: Vec<&str> = metrics.lines().last().unwrap().split(',').collect();
    let share: f64 = last[column].parse().unwrap();
    assert!((0.0..=1.0).contains(&share), "{share}");
    assert!(out.contains("of the state set"), "{out}");
}
