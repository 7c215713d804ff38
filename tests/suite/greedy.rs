//! The greedy law of a value (docs/design.md section 20) against a brute-force
//! argmin of the Hamiltonian and the game Riccati gain; the anchored value
//! form against its Hessian at the operating point; the value targets against
//! the Bellman identity of a linear game.

use std::sync::Arc;

use burn::module::Module;

use tpi::approximator::{
    Approximator, GreedyConfig, Head, InputMatrix, Mirror, MlpConfig, PriorForm, PriorValue,
    PriorValues, Saturation, Value, ValueFunction,
};
use tpi::closed_loop::{GreedyLaw, Law, LinearFeedback};
use tpi::compute::{Compute, to_vec};
use tpi::evaluation::solve_gare;
use tpi::experiment::Experiment;
use tpi::plant::{self, Plant, linearise};

use super::common::{assert_close, f64_compute, host, network, random, rng};

const R: [f64; 5] = [1.0, -1.0, -1.0, -1.0, -1.0];

fn config() -> MlpConfig {
    let mut c: MlpConfig =
        toml::from_str("hidden = [16, 16]\nactivation = \"selu\"\nhead = \"linear\"\n").unwrap();
    c.head = Head::Linear;
    c
}

/// The vehicle's (small-angle) plant and a value on its game Riccati
/// quadratic with a random network, `form` `exp` or `anchored`.
fn vehicle_value(compute: &Compute, form: PriorForm) -> (Box<dyn Plant>, Value, PriorValues) {
    let experiment = Experiment::load("vehicle").unwrap();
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
fn vehicle_states(rows: usize, seed: u64) -> Vec<f64> {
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
    // H(x, u, 0) on a 201 x 201 grid over the box, per state.
    let grid = 201;
    let axis = |i: usize, k: usize| -bound[i] + 2.0 * bound[i] * k as f64 / (grid - 1) as f64;
    for s in 0..6 {
        let row = &states[s * 5..s * 5 + 5];
        let xs: Vec<f64> = (0..grid * grid).flat_map(|_| row.to_vec()).collect();
        let us: Vec<f64> = (0..grid * grid)
            .flat_map(|k| [axis(0, k % grid), axis(1, k / grid)])
            .collect();
        let n = grid * grid;
        let (f, l) = model.terms(
            compute.tensor(xs, n, 5),
            compute.tensor(us.clone(), n, 2),
            compute.zeros(n, 1),
        );
        let (f, l) = (to_vec(f), to_vec(l));
        let h = |k: usize| {
            l[k] + (0..5)
                .map(|i| lambda[s * 5 + i] * f[k * 5 + i])
                .sum::<f64>()
        };
        let best = (0..n).min_by(|a, b| h(*a).total_cmp(&h(*b))).unwrap();
        let spacing = [
            2.0 * bound[0] / (grid - 1) as f64,
            2.0 * bound[1] / (grid - 1) as f64,
        ];
        for i in 0..2 {
            assert!(
                (u[s * 2 + i] - us[best * 2 + i]).abs() <= spacing[i],
                "state {s}, control {i}: greedy {} against the grid's argmin {}",
                u[s * 2 + i],
                us[best * 2 + i]
            );
        }
        // And H at the greedy law is no higher than anywhere on the grid.
        let at = {
            let (f, l) = model.terms(
                compute.tensor(row.to_vec(), 1, 5),
                compute.tensor(u[s * 2..s * 2 + 2].to_vec(), 1, 2),
                compute.zeros(1, 1),
            );
            let (f, l) = (to_vec(f), to_vec(l));
            l[0] + (0..5).map(|i| lambda[s * 5 + i] * f[i]).sum::<f64>()
        };
        assert!(
            at <= h(best) + 1e-9 * h(best).abs().max(1.0),
            "state {s}: H {at} above the grid's {}",
            h(best)
        );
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
    // V = x' P x as the quadratic value's monomial weights.
    let omega: Vec<f64> = tpi::approximator::monomials(n)
        .iter()
        .map(|&(i, j)| {
            if i == j {
                solution.p[(i, i)]
            } else {
                2.0 * solution.p[(i, j)]
            }
        })
        .collect();
    let value = Value::Quadratic(tpi::approximator::QuadraticValue::from_weights(
        &omega, n, &compute,
    ));
    let model: Arc<dyn Plant> = Arc::from(plant::build(&experiment.plant, &compute));
    let config = GreedyConfig {
        bound: None,
        saturation: Saturation::Clip,
        input: InputMatrix::State,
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
fn hessian(value: &Value, x: &[f64], compute: &Compute) -> Vec<f64> {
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

#[test]
fn value_targets_of_the_saddle_pair_are_the_riccati_value() {
    use tpi::approximator::{LinearMap, Policy, QuadraticValue};
    use tpi::value_targets::{Targets, TargetsConfig};
    let compute = f64_compute();
    let experiment = Experiment::load("aircraft").unwrap();
    let linear = experiment.plant.as_linear().unwrap();
    let solution = solve_gare(&linear).unwrap();
    let plant = plant::build(&experiment.plant, &compute);
    let n = 3;
    let law = Law::Riccati(LinearFeedback::new(
        solution.theta_star.clone(),
        &[0.0; 3],
        vec![0.0],
        None,
        &compute,
    ));
    let eta: Vec<f64> = solution.eta_star.iter().copied().collect();
    let disturbance = Policy::Linear(LinearMap::from_gains(&eta, n, 1, &compute)).valid();
    // The tail: V = x' P x (the saddle point's value), so y = x0' P x0 exactly
    // in continuous time; Euler at 1 ms leaves a little.
    let omega: Vec<f64> = tpi::approximator::monomials(n)
        .iter()
        .map(|&(i, j)| {
            if i == j {
                solution.p[(i, i)]
            } else {
                2.0 * solution.p[(i, j)]
            }
        })
        .collect();
    let value = Value::Quadratic(QuadraticValue::from_weights(&omega, n, &compute)).valid();
    let (agents, xs) = random(&compute, &mut rng(8), 6, n, 1.0);
    let space = tpi::state_set::StateSpace::new(&experiment.state_set);
    let config = TargetsConfig {
        every: 1,
        starts: 6,
        horizon: 2.0,
        weight: 1.0,
        costate: 1.0,
    };
    let mut targets = Targets::new(config, &space, &compute);
    // The agents again as the check's starts: twice the same targets.
    let starts = (&agents, &agents);
    targets.refresh(
        plant.as_ref(),
        &value,
        &law,
        Some(&disturbance),
        &space,
        starts,
        1e-3,
        &compute,
    );
    let y = targets.snapshot().unwrap().values;
    assert_eq!(y[..6], y[6..]);
    let y = y[..6].to_vec();
    let v_star: Vec<f64> = xs
        .chunks(n)
        .map(|x| {
            (0..n * n)
                .map(|k| x[k / n] * solution.p[(k / n, k % n)] * x[k % n])
                .sum()
        })
        .collect();
    assert_close("targets against x0' P x0", &y, &v_star, 2e-3);
    // Their costates: 2 P x0, the saddle value's gradient.
    let lambda: Vec<f64> = targets.costates().unwrap()[..6 * n]
        .iter()
        .map(|l| l.expect("a finite costate"))
        .collect();
    let gradient: Vec<f64> = xs
        .chunks(n)
        .flat_map(|x| (0..n).map(|i| (0..n).map(|j| 2.0 * solution.p[(i, j)] * x[j]).sum()))
        .collect();
    assert_close("costates against 2 P x0", &lambda, &gradient, 2e-3);
    // The exact value's residuals against its own targets are those errors.
    let terms = targets.loss(&value).unwrap();
    let read = |t: Option<burn::tensor::Tensor<1>>| to_vec(t.unwrap().reshape([1]))[0];
    let (level, slope) = (read(terms.level), read(terms.slope));
    assert!(level < 4e-3, "mean|V - y| = {level}");
    assert!(slope < 4e-3, "mean|dV/dx - lambda| r = {slope}");
}

/// The costate targets are `dy/dx0` of the rollout they come from, on
/// `nonlinear-exact`'s saddle pair: the greedy law of `V*` (through the
/// value's reverse pass and the plant's `B(x)`, which is `u*`) against
/// `w* = x2 / gamma^2`, 1.3 s by Euler steps, `V*` the tail. Against
/// central differences of the level targets in f64 (the discrete rollout's
/// own derivative; 10 ms steps, three segments of the replay), and against
/// `dV*/dx = (x1, 2 x2)` (the continuous game's; 1 ms steps).
#[test]
fn costate_targets_are_the_central_differences_of_the_targets() {
    use tpi::approximator::{LinearMap, Policy, QuadraticValue};
    use tpi::value_targets::{Targets, TargetsConfig};
    let compute = f64_compute();
    let experiment = Experiment::load("nonlinear-exact").unwrap();
    let model: Arc<dyn Plant> = Arc::from(plant::build(&experiment.plant, &compute));
    // x1^2 / 2 + x2^2 on the monomials x1^2, x1 x2, x2^2.
    let value =
        Value::Quadratic(QuadraticValue::from_weights(&[0.5, 0.0, 1.0], 2, &compute)).valid();
    let config = GreedyConfig {
        bound: None,
        saturation: Saturation::Clip,
        input: InputMatrix::State,
    };
    let law = Law::Greedy(GreedyLaw::new(model.clone(), &config, value.clone(), &compute).unwrap());
    let disturbance = Policy::Linear(LinearMap::from_gains(&[0.0, 0.25], 2, 1, &compute)).valid();
    let space = tpi::state_set::StateSpace::new(&experiment.state_set);
    let rows = 6;
    let (_, x0) = random(&compute, &mut rng(12), rows, 2, 1.0);
    let targets_at = |xs: Vec<f64>, costate: f64, dt: f64| {
        let mut targets = Targets::new(
            TargetsConfig {
                every: 1,
                starts: rows,
                horizon: 1.3,
                weight: 1.0,
                costate,
            },
            &space,
            &compute,
        );
        // The starts again as the check's (the rows after the first `rows`).
        let x = compute.tensor(xs, rows, 2);
        targets.refresh(
            model.as_ref(),
            &value,
            &law,
            Some(&disturbance),
            &space,
            (&x, &x),
            dt,
            &compute,
        );
        targets
    };
    let costates = |dt| -> Vec<f64> {
        targets_at(x0.clone(), 1.0, dt).costates().unwrap()[..2 * rows]
            .iter()
            .map(|l| l.expect("a finite costate"))
            .collect()
    };
    let lambda = costates(0.01);
    let h = 1e-6;
    let mut differences = Vec::new();
    for i in 0..2 {
        let moved = |sign: f64| {
            let mut xs = x0.clone();
            for r in 0..rows {
                xs[r * 2 + i] += sign * h;
            }
            targets_at(xs, 0.0, 0.01).snapshot().unwrap().values
        };
        let (up, down) = (moved(1.0), moved(-1.0));
        differences.push(
            (0..rows)
                .map(|r| (up[r] - down[r]) / (2.0 * h))
                .collect::<Vec<_>>(),
        );
    }
    let fd: Vec<f64> = (0..2 * rows).map(|k| differences[k % 2][k / 2]).collect();
    assert_close("costates against central differences", &lambda, &fd, 1e-7);
    let exact: Vec<f64> = x0.chunks(2).flat_map(|x| [x[0], 2.0 * x[1]]).collect();
    // At 1 ms (1300 steps, 26 segments) Euler's error is a tenth of 10 ms's
    // 2.2%.
    assert_close("costates against dV*/dx", &costates(0.001), &exact, 5e-3);
}

/// The audit differentiates its rollouts through the greedy law: through
/// the plant's input directions and the value's reverse pass. Against
/// central differences in f64, RK4, the smooth (tanh) bound.
#[test]
fn a_rollouts_gradient_through_the_greedy_law_is_the_central_difference() {
    use tpi::closed_loop::{Horizon, Integrator};
    use tpi::evaluation::audit::search::{Objective, Problem};
    let compute = f64_compute();
    let (plant, value, _) = vehicle_value(&compute, PriorForm::Exp);
    let model: Arc<dyn Plant> = Arc::from(plant);
    let config = GreedyConfig {
        bound: Some(vec![std::f64::consts::PI / 9.0, 5.0]),
        saturation: Saturation::Tanh,
        input: InputMatrix::State,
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
    let e = problem.evaluate(&w, Objective::Cost);
    for i in [0, 17, k - 1, k + 5, 2 * k - 1] {
        let h = 1e-6;
        let at = |sign: f64| {
            let mut v = w.clone();
            v[i] += sign * h;
            problem.evaluate(&v, Objective::Cost).j[i / k]
        };
        let fd = (at(1.0) - at(-1.0)) / (2.0 * h);
        assert!(
            (e.gradient[i] - fd).abs() <= 1e-6 * (1.0 + fd.abs()),
            "step {i}: {} against {fd}",
            e.gradient[i]
        );
        assert!(fd.abs() > 1e-8, "step {i}: no sensitivity to test");
    }
}
