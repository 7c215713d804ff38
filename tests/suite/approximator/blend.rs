//! The blended value `V = c q + s (m - c q)` (docs/design.md, "The blended value")
//! against its definition: `c q` at the start, the Hessian `2 c P` at the
//! operating point whatever `M`, the learnt quadratic far away, its
//! gradient and tangent against central differences, its mirror; and its
//! checks of a bad file.

use std::sync::Arc;

use burn::module::Module;

use tpi::approximator::{
    Approximator, BlendValue, BlendValues, GreedyConfig, InputMatrix, PriorForm, PriorValues,
    Saturation, Value, ValueFunction, default_newton_steps,
};
use tpi::foundation::compute::Compute;
use tpi::iteration::closed_loop::{GreedyLaw, Law};
use tpi::problem::plant::{Plant, VehicleModel, linearise};

use crate::approximator::greedy::{hessian, vehicle_states, vehicle_value_on};
use crate::common::{
    assert_close, assert_input_error, assert_training_refused, central_difference, f64_compute,
    host, ok, random, rng, scratch, tpi,
};

const MIRROR: [f64; 5] = [1.0, -1.0, -1.0, -1.0, -1.0];
const SCALE: f64 = 2.5;

/// The vehicle's plant and its game Riccati `P` as a prior at scale `c = 2.5`.
fn vehicle(compute: &Compute) -> (Box<dyn Plant>, PriorValues) {
    let (plant, _, values) =
        vehicle_value_on(VehicleModel::SmallAngle, compute, PriorForm::OnePlus);
    let values = PriorValues {
        scale: SCALE,
        ..values
    };
    (plant, values)
}

/// A random symmetric positive definite `M = A A' + I` (row-major), with
/// products of `v_x` and the lateral states that the mirror removes.
fn random_m(seed: u64) -> Vec<f64> {
    let (_, a) = random(&f64_compute(), &mut rng(seed), 5, 5, 3.0);
    (0..25)
        .map(|k| {
            let (i, j) = (k / 5, k % 5);
            (0..5).map(|l| a[i * 5 + l] * a[j * 5 + l]).sum::<f64>() + f64::from(u8::from(i == j))
        })
        .collect()
}

/// The blend on `values` (`q0 = 0.1`) with `M`, or at its start (`M = c P`).
fn blend(values: &PriorValues, m: Option<&[f64]>, mirror: bool, compute: &Compute) -> Value {
    let mut blend = BlendValues::start(values, 0.1);
    if let Some(m) = m {
        blend.m = m.to_vec();
    }
    let mirror = mirror.then_some(&MIRROR[..]);
    Value::Blend(BlendValue::new(&blend, mirror, compute).unwrap()).valid()
}

/// `e'Ae` per row of `x`, `e = x - x_e`.
fn quadratic(a: &[f64], state: &[f64], x: &[f64]) -> Vec<f64> {
    x.chunks(5)
        .map(|x| {
            let e: Vec<f64> = x.iter().zip(state).map(|(a, b)| a - b).collect();
            (0..25).map(|k| e[k / 5] * a[k] * e[k % 5]).sum()
        })
        .collect()
}

#[test]
fn the_blend_starts_at_c_q_keeps_2cp_at_x_e_and_is_the_learnt_quadratic_far_away() {
    let compute = f64_compute();
    let (plant, values) = vehicle(&compute);
    let states = vehicle_states(8, 3);
    let x = || compute.tensor(states.clone(), 8, 5);
    let cq: Vec<f64> = quadratic(&values.p, &values.state, &states)
        .iter()
        .map(|q| SCALE * q)
        .collect();
    let start = blend(&values, None, true, &compute);
    assert_close(
        "V at the start against c q",
        &host(start.forward(x())),
        &cq,
        1e-12,
    );
    // Any M: the Hessian at x_e stays 2 c P, and the test would see 2 M.
    let m = random_m(5);
    let value = blend(&values, Some(&m), false, &compute);
    let two_cp: Vec<f64> = values.p.iter().map(|p| 2.0 * SCALE * p).collect();
    let at_x_e = hessian(&value, &values.state, &compute);
    assert_close("Hessian at x_e against 2 c P", &at_x_e, &two_cp, 1e-5);
    assert!(
        (at_x_e[0] - 2.0 * m[0]).abs() > 0.1 * m[0],
        "M happens to match c P: the test would not see a blend that ignores it"
    );
    // Far away (q >> q0) the value is m to within q0 / q: the far half of
    // the states, forty times as far from x_e.
    let far: Vec<f64> = states[..20]
        .iter()
        .zip(values.state.iter().cycle())
        .map(|(x, s)| s + 40.0 * (x - s))
        .collect();
    let v = host(value.forward(compute.tensor(far.clone(), 4, 5)));
    for (v, m) in v.iter().zip(quadratic(&m, &values.state, &far)) {
        assert!((v - m).abs() < 1e-3 * m, "far away V = {v} against m = {m}");
    }
    // The greedy law at x_e: the Riccati controller's gain times c.
    let model: Arc<dyn Plant> = Arc::from(plant);
    let theta = linearise(model.as_ref(), &compute)
        .riccati(true)
        .unwrap()
        .theta_star;
    let config = GreedyConfig {
        bound: None,
        saturation: Saturation::Clip,
        input: InputMatrix::OperatingPoint,
        newton_steps: default_newton_steps(),
    };
    let law = Law::Greedy(GreedyLaw::new(model, &config, value, &compute).unwrap());
    // Central differences at a step of 1e-5: the blend's term is cubic in e
    // in the law, so its share of the difference falls as the step squared.
    let h = 1e-5;
    let rows: Vec<f64> = (0..10)
        .flat_map(|r| {
            let mut x = values.state.clone();
            x[r / 2] += if r % 2 == 0 { h } else { -h };
            x
        })
        .collect();
    let u = host(law.control(compute.tensor(rows, 10, 5)));
    for i in 0..2 {
        let got: Vec<f64> = (0..5)
            .map(|j| (u[4 * j + i] - u[4 * j + 2 + i]) / (2.0 * h))
            .collect();
        let want: Vec<f64> = (0..5).map(|j| SCALE * theta[(i, j)]).collect();
        assert_close(
            &format!("du_{i}/dx at x_e against c theta*"),
            &got,
            &want,
            1e-4,
        );
    }
}

#[test]
fn the_blends_gradient_and_tangent_are_its_central_differences_and_it_keeps_the_mirror() {
    let compute = f64_compute();
    let (_, values) = vehicle(&compute);
    let m = random_m(6);
    let value = blend(&values, Some(&m), true, &compute);
    let states = vehicle_states(6, 4);
    let (_, xdot) = random(&compute, &mut rng(8), 6, 5, 1.0);
    let v = |x: Vec<f64>| host(value.forward(compute.tensor(x, 6, 5)));
    let gradient = host(value.input_gradient(compute.tensor(states.clone(), 6, 5)));
    for i in 0..5 {
        let direction: Vec<f64> = (0..30).map(|k| f64::from(u8::from(k % 5 == i))).collect();
        let fd = central_difference(v, &states, &direction, 1e-6);
        let got: Vec<f64> = gradient.iter().skip(i).step_by(5).copied().collect();
        let scale = fd.iter().fold(1e-3_f64, |a, b| a.max(b.abs()));
        for (g, d) in got.iter().zip(&fd) {
            assert!(
                (g - d).abs() < 1e-5 * scale,
                "dV/dx_{i}: {g} against the central difference {d}"
            );
        }
    }
    let (_, vdot) = value.forward_tangent(
        compute.tensor(states.clone(), 6, 5),
        compute.tensor(xdot.clone(), 6, 5),
    );
    let along = central_difference(v, &states, &xdot, 1e-6);
    assert_close(
        "the tangent against dV along xdot",
        &host(vdot),
        &along,
        1e-5,
    );
    // V(Rx) = V(x) though M has products the mirror flips.
    assert!(m[1].abs() > 1e-3, "M has no v_x v_y product to remove");
    let mirrored: Vec<f64> = states
        .chunks(5)
        .flat_map(|x| {
            x.iter()
                .zip(&MIRROR)
                .zip(&values.state)
                .map(|((x, r), s)| s + r * (x - s))
        })
        .collect();
    assert_close(
        "V(Rx) against V(x)",
        &v(mirrored.clone()),
        &v(states.clone()),
        1e-12,
    );
    let free = blend(&values, Some(&m), false, &compute);
    let free = |x: Vec<f64>| host(free.forward(compute.tensor(x, 6, 5)));
    let (a, b) = (free(mirrored), free(states));
    assert!(
        a.iter()
            .zip(&b)
            .any(|(a, b)| (a - b).abs() > 1e-6 * b.abs()),
        "without the mirror V(Rx) = V(x) too: the test would not see it"
    );
}

/// The vehicle's file with its `[value]` (and `[value.prior]`) tables
/// replaced by `value`.
pub(crate) fn vehicle_with_value(value: &str) -> String {
    let vehicle = include_str!("../../../experiments/vehicle.toml");
    let start = vehicle.find("\n[value]\n").unwrap() + 1;
    let end = start + vehicle[start..].find("\n[policy]").unwrap();
    format!("{}{value}\n{}", &vehicle[..start], &vehicle[end..])
}

/// A blended value, calibrated, as a `[value]` table.
pub(crate) const BLEND: &str = "[value]\nkind = \"blend\"\nwidth = 0.1\nscale = \"calibrated\"\n";

#[test]
fn a_blend_with_a_bad_width_or_p_or_no_prior_is_refused_naming_the_field() {
    let dir = scratch("blend-refusals");
    let with = vehicle_with_value;
    let cases = [
        (
            "width",
            "[value]\nkind = \"blend\"\nwidth = 0.0\n",
            vec!["value.width", "positive"],
        ),
        (
            "p",
            "[value]\nkind = \"blend\"\nP = [[1.0, 0.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.0, 1.0]]\n",
            vec!["value.P", "positive definite"],
        ),
        (
            "unknown",
            "[value]\nkind = \"blend\"\nhidden = [8]\n",
            vec!["hidden"],
        ),
    ];
    for (name, value, needles) in cases {
        let file = dir.join(format!("{name}.toml"));
        std::fs::write(&file, with(value)).unwrap();
        assert_training_refused(&file, &dir.join(name), &needles);
    }
    // `--no-prior` would leave a blend as it is: refused, no run folder.
    let run = dir.join("no-prior");
    let args = [
        "train",
        "-e",
        "vehicle-blend",
        "--no-prior",
        "--quiet",
        "--out",
    ];
    let out = tpi(&[&args[..], &[run.to_str().unwrap()]].concat());
    assert_input_error(&out, &["--no-prior", "value.kind", "blend"]);
    assert!(!run.exists(), "no run folder for a refused run");
}

/// The audit's worst case is never below what the run's own disturbance
/// pays (and the run's export acts as its checkpoint does): the blend's greedy law is saturated almost everywhere, and an
/// ascent from the linearisation's worst disturbance alone stopped below
/// the trained one's cost (here at the third start, by 0.3%). The audit's
/// signals are held over each step and the trained feedback is not, so
/// its signal may pay a little less than the feedback (up to 0.3% on the
/// five-seed audits); here the two agree to 1e-4.
#[test]
fn the_audits_sup_j_is_at_least_the_trained_disturbances_cost_and_the_export_acts_alike() {
    let dir = scratch("blend-audit");
    let text = format!(
        "{}\n[value_targets]\nevery = 10\nstarts = 16\nhorizon = 2.0\nweight = 10.0\n",
        vehicle_with_value(BLEND)
            .replace("hidden = [256, 256, 256]", "hidden = [8, 8]")
            .replace("agents = 512 ", "agents = 16 ")
            .replace("lr_value = 1e-4", "lr_value = 5e-2")
    );
    let file = dir.join("blend.toml");
    std::fs::write(&file, text).unwrap();
    let (run, out) = (dir.join("run"), dir.join("audit"));
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    ok(&[
        "train",
        "-e",
        &s(&file),
        "--iterations",
        "40",
        "--quiet",
        "--out",
        &s(&run),
    ]);
    ok(&[
        "audit",
        "-c",
        &s(&run),
        "--starts",
        "8",
        "--steps",
        "3",
        "--horizon",
        "3",
        "--amplitudes",
        "0.1",
        "--dt",
        "0.005",
        "--out",
        &s(&out),
        "--json",
    ]);
    // The export of its greedy law reads back as the checkpoint's law.
    let export = dir.join("policy.safetensors");
    ok(&["export", "--checkpoint", &s(&run), "--out", &s(&export)]);
    let act = |policy: &str| {
        let text = ok(&[
            "act",
            "--policy",
            policy,
            "--state",
            "10.5,0.1,-0.2,0.05,0.5",
            "--json",
        ]);
        serde_json::from_str::<serde_json::Value>(&text).unwrap()["control"].clone()
    };
    assert_eq!(act(&s(&export)), act(&s(&run)), "the export's law differs");
    let audit: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("audit.json")).unwrap()).unwrap();
    for (k, start) in audit["controllers"][0]["starts"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        let (worst, trained) = (
            start["j_worst"].as_f64().unwrap(),
            start["j_trained_disturbance"].as_f64().unwrap(),
        );
        assert!(
            worst >= trained * (1.0 - 1e-4),
            "start {k}: sup J {worst} below the trained disturbance's {trained}"
        );
    }
}
