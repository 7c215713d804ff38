//! The greedy law of a value (docs/design.md, "The greedy law") against a brute-force
//! argmin of the Hamiltonian and the game Riccati gain, and a rollout's
//! gradient through it; the anchored value form against its Hessian at the
//! operating point.

use std::sync::Arc;

use burn::module::Module;

use tpi::approximator::{
    Activation, Approximator, GreedyConfig, Head, InputMatrix, Mirror, MlpConfig, PriorForm,
    PriorValue, PriorValues, Saturation, Value, ValueFunction, default_newton_steps,
};
use tpi::evaluation::audit::search::{Objective, Problem};
use tpi::evaluation::solve_gare;
use tpi::experiment::Experiment;
use tpi::foundation::compute::{Compute, to_vec};
use tpi::iteration::closed_loop::{GreedyLaw, Law};
use tpi::problem::plant::{self, Plant, PlantConfig, VehicleModel, linearise};

use crate::common::{assert_close, f64_compute, host, mlp_config, network, random, rng};

const R: [f64; 5] = [1.0, -1.0, -1.0, -1.0, -1.0];

fn config() -> MlpConfig {
    mlp_config(&[16, 16], Activation::Selu, Head::Linear)
}

/// The vehicle's (small-angle) plant and a value on its game Riccati
/// quadratic with a random network, `form` `exp` or `anchored`.
fn vehicle_value(compute: &Compute, form: PriorForm) -> (Box<dyn Plant>, Value, PriorValues) {
    vehicle_value_on(VehicleModel::SmallAngle, compute, form)
}

/// The same on the vehicle's `model` (the linearisation at `x_e`, so `P`, is
/// the same for both).
pub(crate) fn vehicle_value_on(
    model: VehicleModel,
    compute: &Compute,
    form: PriorForm,
) -> (Box<dyn Plant>, Value, PriorValues) {
    let mut experiment = Experiment::load("vehicle").unwrap();
    let PlantConfig::Vehicle(vehicle) = &mut experiment.plant else {
        panic!("the vehicle")
    };
    vehicle.model = model;
    let plant = plant::build(&experiment.plant, compute);
    let lin = linearise(plant.as_ref(), compute);
    let p = lin.riccati(true).unwrap().p;
    let values = PriorValues {
        p: p.transpose().iter().copied().collect(),
        state: lin.point.state.clone(),
        scale: 1.0,
        form,
        floor: 0.0,
    };
    let net = network(&config(), 1, 5, compute).with_mirror(Some(Mirror::new(&R, &[1.0], compute)));
    let value = Value::Prior(PriorValue::new(net, values.clone(), compute));
    (plant, value, values)
}

/// States around the vehicle's operating point, the first half far (the
/// greedy law saturates there), the second within millimetres (where it
/// does not: its linear zone is about 0.005 rad and 0.007 m wide).
pub(crate) fn vehicle_states(rows: usize, seed: u64) -> Vec<f64> {
    let scale = [2.0, 0.5, 0.5, 0.3, 1.5];
    let (_, mut x) = random(&f64_compute(), &mut rng(seed), rows, 5, 1.0);
    for (r, row) in x.chunks_mut(5).enumerate() {
        let near = if 2 * r >= rows { 3e-3 } else { 1.0 };
        for (v, s) in row.iter_mut().zip(scale) {
            *v *= s * near;
        }
        row[0] += 10.0;
    }
    x
}

/// `H(x, u, 0) = lambda . F + l` of the vehicle's `model` at one state for
/// `k` controls `us` `[k, 2]`.
pub(crate) fn hamiltonians(
    model: &dyn Plant,
    row: &[f64],
    lambda: &[f64],
    us: &[f64],
    compute: &Compute,
) -> Vec<f64> {
    let k = us.len() / 2;
    let xs: Vec<f64> = (0..k).flat_map(|_| row.to_vec()).collect();
    let (f, l) = model.terms(
        compute.tensor(xs, k, 5),
        compute.tensor(us.to_vec(), k, 2),
        compute.zeros(k, 1),
    );
    let (f, l) = (to_vec(f), to_vec(l));
    (0..k)
        .map(|c| l[c] + (0..5).map(|i| lambda[i] * f[c * 5 + i]).sum::<f64>())
        .collect()
}

/// The control `u` against the argmin of `H` on a 201 x 201 grid over the
/// box `+-bound`: within one spacing of it, and `H` there no higher. The
/// grid's argmin where the check fails.
pub(crate) fn assert_grid_minimum(
    model: &dyn Plant,
    row: &[f64],
    lambda: &[f64],
    u: &[f64],
    bound: &[f64],
    compute: &Compute,
) -> Result<(), String> {
    let grid = 201;
    let axis = |i: usize, k: usize| -bound[i] + 2.0 * bound[i] * k as f64 / (grid - 1) as f64;
    let us: Vec<f64> = (0..grid * grid)
        .flat_map(|k| [axis(0, k % grid), axis(1, k / grid)])
        .collect();
    let h = hamiltonians(model, row, lambda, &us, compute);
    let best = (0..h.len()).min_by(|a, b| h[*a].total_cmp(&h[*b])).unwrap();
    let at = hamiltonians(model, row, lambda, u, compute)[0];
    let spacing = |i: usize| 2.0 * bound[i] / (grid - 1) as f64;
    let near = (0..2).all(|i| (u[i] - us[best * 2 + i]).abs() <= spacing(i));
    if near && at <= h[best] + 1e-9 * h[best].abs().max(1.0) {
        Ok(())
    } else {
        Err(format!(
            "u {u:?} (H {at}) against the grid's argmin {:?} (H {})",
            &us[best * 2..best * 2 + 2],
            h[best]
        ))
    }
}

#[test]
fn the_greedy_law_is_the_argmin_of_h_over_a_grid_of_controls() {
    let compute = f64_compute();
    let (plant, value, _) = vehicle_value(&compute, PriorForm::Exp);
    let value = value.valid();
    let bound = vec![std::f64::consts::PI / 9.0, 5.0];
    let model: Arc<dyn Plant> = Arc::from(plant);
    let greedy = |saturation| {
        let config = GreedyConfig {
            bound: Some(bound.clone()),
            saturation,
            input: InputMatrix::State,
            newton_steps: default_newton_steps(),
        };
        GreedyLaw::new(model.clone(), &config, value.clone(), &compute).unwrap()
    };
    let states = vehicle_states(6, 1);
    let x = compute.tensor(states.clone(), 6, 5);
    let u = host(greedy(Saturation::Clip).forward(x.clone()));
    let lambda = host(value.input_gradient(x));
    let interior = u
        .iter()
        .enumerate()
        .filter(|(k, u)| u.abs() < bound[k % 2] * 0.999)
        .count();
    assert!(
        interior >= 3,
        "only {interior} of the greedy controls are inside the bound: {u:?}"
    );
    for s in 0..6 {
        let (row, costate) = (&states[s * 5..s * 5 + 5], &lambda[s * 5..s * 5 + 5]);
        assert_grid_minimum(
            model.as_ref(),
            row,
            costate,
            &u[s * 2..s * 2 + 2],
            &bound,
            &compute,
        )
        .unwrap_or_else(|e| panic!("state {s}: {e}"));
    }
    // The tanh form is s tanh(v / s) of the same unsaturated law.
    let t = host(greedy(Saturation::Tanh).forward(compute.tensor(states.clone(), 6, 5)));
    for (k, (t, u)) in t.iter().zip(&u).enumerate() {
        let s = bound[k % 2];
        if u.abs() < s * (1.0 - 1e-9) {
            assert!(
                (t - s * (u / s).tanh()).abs() < 1e-9,
                "tanh form at {k}: {t} against {u}"
            );
        }
    }
}

#[test]
fn the_greedy_law_of_the_riccati_value_is_the_riccati_gain() {
    let compute = f64_compute();
    let experiment = Experiment::load("aircraft").unwrap();
    let linear = experiment.plant.as_linear().unwrap();
    let solution = solve_gare(&linear).unwrap();
    let n = 3;
    let value = riccati_value(&solution.p, &compute);
    let model: Arc<dyn Plant> = Arc::from(plant::build(&experiment.plant, &compute));
    let config = GreedyConfig {
        bound: None,
        saturation: Saturation::Clip,
        input: InputMatrix::State,
        newton_steps: default_newton_steps(),
    };
    let law = GreedyLaw::new(model, &config, value, &compute).unwrap();
    let (x, xs) = random(&compute, &mut rng(4), 8, n, 1.0);
    let u = host(law.forward(x));
    let expected: Vec<f64> = xs
        .chunks(n)
        .map(|x| (0..n).map(|j| solution.theta_star[(0, j)] * x[j]).sum())
        .collect();
    assert_close("greedy u against theta* x", &u, &expected, 1e-10);
}

/// `d^2 V / dx^2` at `x` by central differences of `V` (f64).
pub(crate) fn hessian(value: &Value, x: &[f64], compute: &Compute) -> Vec<f64> {
    let n = x.len();
    let h = 1e-4;
    let at = |d: &[(usize, f64)]| {
        let mut y = x.to_vec();
        for (i, s) in d {
            y[*i] += s * h;
        }
        host(value.forward(compute.tensor(y, 1, n)))[0]
    };
    (0..n * n)
        .map(|k| {
            let (i, j) = (k / n, k % n);
            (at(&[(i, 1.0), (j, 1.0)]) - at(&[(i, 1.0), (j, -1.0)]) - at(&[(i, -1.0), (j, 1.0)])
                + at(&[(i, -1.0), (j, -1.0)]))
                / (4.0 * h * h)
        })
        .collect()
}

#[test]
fn the_anchored_form_keeps_p_and_theta_star_at_the_operating_point_for_any_weights() {
    let compute = f64_compute();
    let (plant, value, values) = vehicle_value(&compute, PriorForm::Anchored);
    let value = value.valid();
    let x_e = values.state.clone();
    assert_eq!(
        host(value.forward(compute.tensor(x_e.clone(), 1, 5))),
        vec![0.0]
    );
    let two_p: Vec<f64> = values.p.iter().map(|p| 2.0 * p).collect();
    assert_close(
        "Hessian at x_e against 2P",
        &hessian(&value, &x_e, &compute),
        &two_p,
        1e-5,
    );
    // The exp form's network is not anchored: its Hessian there is 2P e^z(x_e).
    let (_, free, _) = vehicle_value(&compute, PriorForm::Exp);
    let free = hessian(&free.valid(), &x_e, &compute);
    assert!(
        (free[0] - two_p[0]).abs() > 1e-3 * two_p[0].abs(),
        "the unanchored form's Hessian happens to be 2P: the test would not see a broken anchor"
    );
    // The greedy law of the anchored value: the Riccati gain at x_e.
    let model: Arc<dyn Plant> = Arc::from(plant);
    let lin = linearise(model.as_ref(), &compute);
    let theta = lin.riccati(true).unwrap().theta_star;
    let config = GreedyConfig {
        bound: None,
        saturation: Saturation::Clip,
        input: InputMatrix::State,
        newton_steps: default_newton_steps(),
    };
    let law = Law::Greedy(GreedyLaw::new(model.clone(), &config, value, &compute).unwrap());
    let k = tpi::evaluation::audit::controller::jacobian(&law, &x_e, 2, &compute).unwrap();
    for i in 0..2 {
        let got: Vec<f64> = (0..5).map(|j| k[(i, j)]).collect();
        let want: Vec<f64> = (0..5).map(|j| theta[(i, j)]).collect();
        assert_close(
            &format!("du_{i}/dx at x_e against theta*"),
            &got,
            &want,
            1e-4,
        );
    }
}

/// The audit differentiates its rollouts through the greedy law: through
/// the plant's input directions and the value's reverse pass. Against
/// central differences in f64, RK4, the smooth (tanh) bound.
#[test]
fn a_rollouts_gradient_through_the_greedy_law_is_the_central_difference() {
    use tpi::iteration::closed_loop::{Horizon, Integrator};
    let compute = f64_compute();
    let (plant, value, _) = vehicle_value(&compute, PriorForm::Exp);
    let model: Arc<dyn Plant> = Arc::from(plant);
    let config = GreedyConfig {
        bound: Some(vec![std::f64::consts::PI / 9.0, 5.0]),
        saturation: Saturation::Tanh,
        input: InputMatrix::State,
        newton_steps: default_newton_steps(),
    };
    let law = Law::Greedy(GreedyLaw::new(model.clone(), &config, value, &compute).unwrap());
    let k = 40;
    let problem = Problem {
        plant: model.as_ref(),
        law: &law,
        compute: &compute,
        x0: [vehicle_states(1, 3), vehicle_states(2, 4)[5..].to_vec()].concat(),
        rows: 2,
        horizon: Horizon {
            dt: 0.005,
            steps: k,
            integrator: Integrator::Rk4,
        },
        gamma_sq: 25.0,
    };
    let w: Vec<f64> = (0..2 * k).map(|i| 0.2 * (0.37 * i as f64).sin()).collect();
    assert_rollout_gradient(&problem, &w, k, 1e-6);
}

/// `V = x' P x` as a quadratic value (its monomial weights).
pub(crate) fn riccati_value(p: &nalgebra::DMatrix<f64>, compute: &Compute) -> Value {
    let n = p.nrows();
    let omega: Vec<f64> = tpi::approximator::monomials(n)
        .iter()
        .map(|&(i, j)| if i == j { p[(i, i)] } else { 2.0 * p[(i, j)] })
        .collect();
    Value::Quadratic(tpi::approximator::QuadraticValue::from_weights(
        &omega, n, compute,
    ))
}

/// A rollout's gradient in its disturbance signal `w` (`k` steps per row)
/// against central differences of its cost, to `tolerance`, at a few steps
/// of each of two rows.
pub(crate) fn assert_rollout_gradient(problem: &Problem, w: &[f64], k: usize, tolerance: f64) {
    let e = problem.evaluate(w, Objective::Cost);
    for i in [0, 17, k - 1, k + 5, 2 * k - 1] {
        let h = 1e-6;
        let at = |sign: f64| {
            let mut v = w.to_vec();
            v[i] += sign * h;
            problem.evaluate(&v, Objective::Cost).j[i / k]
        };
        let fd = (at(1.0) - at(-1.0)) / (2.0 * h);
        assert!(
            (e.gradient[i] - fd).abs() <= tolerance * (1.0 + fd.abs()),
            "step {i}: {} against {fd}",
            e.gradient[i]
        );
        assert!(fd.abs() > 1e-8, "step {i}: no sensitivity to test");
    }
}
