//! The value targets from the cost paid (docs/design.md, "Value targets from the cost paid") against
//! the Bellman identity of a linear game, and their costates against central
//! differences of the targets and the exact game's `dV/dx`.

use std::sync::Arc;

use burn::module::Module;

use tpi::approximator::{GreedyConfig, InputMatrix, Saturation, Value, default_newton_steps};
use tpi::evaluation::solve_gare;
use tpi::experiment::Experiment;
use tpi::foundation::compute::to_vec;
use tpi::iteration::closed_loop::{GreedyLaw, Law, LinearFeedback};
use tpi::problem::plant::{self, Plant};

use crate::approximator::greedy::riccati_value;
use crate::common::{assert_close, f64_compute, random, rng};

#[test]
fn value_targets_of_the_saddle_pair_are_the_riccati_value() {
    use tpi::approximator::{LinearMap, Policy};
    use tpi::iteration::value_targets::{TargetPair, Targets, TargetsConfig};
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
    let value = riccati_value(&solution.p, &compute).valid();
    let (agents, xs) = random(&compute, &mut rng(8), 6, n, 1.0);
    let space = tpi::iteration::state_set::StateSpace::new(&experiment.state_set);
    let config = TargetsConfig {
        every: 1,
        starts: 6,
        horizon: 2.0,
        weight: 1.0,
        costate: 1.0,
        dt: None,
    };
    let mut targets = Targets::new(config, &space, &compute);
    let pair = TargetPair {
        plant: plant.as_ref(),
        value: &value,
        law: &law,
        disturbance: Some(&disturbance),
        space: &space,
        dt: 1e-3,
    };
    // The agents again as the check's starts: twice the same targets.
    targets.refresh(&pair, &agents, &agents, &compute);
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
    use tpi::iteration::value_targets::{TargetPair, Targets, TargetsConfig};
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
        newton_steps: default_newton_steps(),
    };
    let law = Law::Greedy(GreedyLaw::new(model.clone(), &config, value.clone(), &compute).unwrap());
    let disturbance = Policy::Linear(LinearMap::from_gains(&[0.0, 0.25], 2, 1, &compute)).valid();
    let space = tpi::iteration::state_set::StateSpace::new(&experiment.state_set);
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
                dt: None,
            },
            &space,
            &compute,
        );
        // The starts again as the check's (the rows after the first `rows`).
        let x = compute.tensor(xs, rows, 2);
        let pair = TargetPair {
            plant: model.as_ref(),
            value: &value,
            law: &law,
            disturbance: Some(&disturbance),
            space: &space,
            dt,
        };
        targets.refresh(&pair, &x, &x, &compute);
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
