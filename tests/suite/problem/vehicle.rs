//! The vehicle plant against hand-computed values, and a small TPI run that
//! learns to regulate it (the paper's nonlinear case at test scale).

use crate::common;

use burn::module::Module;
use burn::tensor::Tensor;
use common::{assert_close, f64_compute, host, rng, set_hidden};
use rand::Rng;
use tpi::approximator::Approximator;
use tpi::experiment::{Algorithm, Experiment};
use tpi::foundation::compute::{BackendKind, Compute, Precision};
use tpi::foundation::parallel::in_pool;
use tpi::iteration::closed_loop::regulate;
use tpi::problem::plant::fused::TERMS;
use tpi::problem::plant::{self, Plant};
use tpi::problem::plant::{PlantConfig, VehicleModel};
use tpi::trainer::Trainer;

fn vehicle(model: VehicleModel, compute: &Compute) -> Box<dyn Plant> {
    let mut experiment = Experiment::load("vehicle").unwrap();
    let PlantConfig::Vehicle(p) = &mut experiment.plant else {
        unreachable!()
    };
    p.model = model;
    plant::build(&experiment.plant, compute)
}

/// Two fixed states; the expected values were computed by hand from eq. 31
/// (docs/design.md, "The vehicle (`vehicle`) and its evaluation") with the default parameters, in double precision.
const STATES: [[f64; 5]; 2] = [[10.5, 0.3, -0.2, 0.1, 0.5], [8.0, -0.4, 0.6, -0.25, -1.5]];
const CONTROLS: [[f64; 2]; 2] = [[0.05, 1.2], [-0.3, -2.0]];
const SLOPES: [f64; 2] = [0.1, -0.17];

#[test]
fn dynamics_match_hand_computed_values_for_both_models() {
    let compute = f64_compute();
    let x = compute.tensor(STATES.concat(), 2, 5);
    let u = compute.tensor(CONTROLS.concat(), 2, 2);
    let w = compute.tensor(SLOPES.to_vec(), 2, 1);
    let full = [
        [
            1.1390824369604584,
            2.8628945856614623,
            5.644457206103057,
            -0.2,
            1.3467521243751035,
        ],
        [
            -6.455009749163225,
            -14.901600446105254,
            -25.575659981694702,
            0.6,
            -2.366796642720441,
        ],
    ];
    let small = [
        [
            1.257851434017062,
            2.8653664542748003,
            5.646864764631694,
            -0.2,
            1.3467521243751035,
        ],
        [
            -2.247992519134235,
            -15.600994587046616,
            -26.256858132686926,
            0.6,
            -2.366796642720441,
        ],
    ];
    let got = host(vehicle(VehicleModel::Full, &compute).dynamics(x.clone(), u.clone(), w.clone()));
    assert_close("full model", &got, &full.concat(), 1e-12);
    let got = host(vehicle(VehicleModel::SmallAngle, &compute).dynamics(x, u, w));
    assert_close("small-angle model", &got, &small.concat(), 1e-12);
}

#[test]
fn utility_matches_hand_computed_values() {
    let compute = f64_compute();
    let x = compute.tensor(STATES.concat(), 2, 5);
    let u = compute.tensor(CONTROLS.concat(), 2, 2);
    let w = compute.tensor(SLOPES.to_vec(), 2, 1);
    for model in [VehicleModel::Full, VehicleModel::SmallAngle] {
        let got = host(vehicle(model, &compute).utility(x.clone(), u.clone(), w.clone()));
        // 0.5 (v_x - 10)^2 + 0.1 omega^2 + 36 phi^2 + 20 y^2 + 0.1 delta^2 + 0.3 a_x^2 - 25 w^2
        assert_close(
            "utility",
            &got,
            &[5.671250000000001, 49.77250000000001],
            1e-12,
        );
    }
}

/// Agents in the fused terms' tests.
const AGENTS: usize = 257;

/// `AGENTS` agents spread over the state bounds (`v_x` in 5..15 m/s), with
/// controls and slopes beyond their usual ranges.
fn agents(compute: &Compute, seed: u64) -> [Tensor<2>; 3] {
    let mut rng = rng(seed);
    let n = AGENTS;
    let mut draw = |ranges: &[(f64, f64)]| {
        let v: Vec<f64> = (0..n)
            .flat_map(|_| {
                ranges
                    .iter()
                    .map(|&r| rng.random_range(r.0..r.1))
                    .collect::<Vec<_>>()
            })
            .collect();
        compute.tensor(v, n, ranges.len())
    };
    let x = draw(&[
        (5.0, 15.0),
        (-3.0, 3.0),
        (-2.0, 2.0),
        (-1.05, 1.05),
        (-4.0, 4.0),
    ]);
    let u = draw(&[(-0.4, 0.4), (-6.0, 6.0)]);
    let w = draw(&[(-0.5, 0.5)]);
    [x, u, w]
}

fn models_and_precisions() -> Vec<(VehicleModel, Precision)> {
    let models = [VehicleModel::Full, VehicleModel::SmallAngle];
    models
        .into_iter()
        .flat_map(|m| [(m, Precision::F32), (m, Precision::F64)])
        .collect()
}

/// The fused `[F | l]` of burn-flex makes the tensor expressions' operations
/// in their order: the same values, to the bit, in f32 and f64.
#[test]
fn fused_terms_are_the_tensor_expressions_to_the_bit() {
    for (model, precision) in models_and_precisions() {
        let fused = Compute::new(BackendKind::Flex, precision);
        let [x, u, w] = agents(&fused, 7);
        let (f, l) = vehicle(model, &fused).terms(x.clone(), u.clone(), w.clone());
        let plain = vehicle(model, &fused.plain_ops());
        let (f_plain, l_plain) = (
            plain.dynamics(x.clone(), u.clone(), w.clone()),
            plain.utility(x, u, w),
        );
        let what = format!("{model:?} {precision:?}");
        assert_eq!(host(f), host(f_plain), "{what}: F");
        assert_eq!(host(l), host(l_plain), "{what}: l");
    }
}

/// The loss the gradient tests differentiate, `sum(g . [F | l])` for a fixed
/// `g` `[N, 6]`: its gradient in an agent's inputs is that agent's
/// vector-Jacobian product.
fn loss(plant: &dyn Plant, [x, u, w]: [Tensor<2>; 3], g: Tensor<2>) -> Tensor<1> {
    let (f, l) = plant.terms(x, u, w);
    (Tensor::cat(vec![f, l], 1) * g).sum()
}

/// `g` of [`loss`].
fn terms_gradient(compute: &Compute) -> Tensor<2> {
    common::random(compute, &mut rng(12), AGENTS, TERMS, 1.0).0
}

/// The gradients of the states, the controls and the disturbances, through
/// the fused terms (burn-flex) or autodiff of the tensor expressions.
fn gradients(compute: &Compute, model: VehicleModel) -> [Vec<f64>; 3] {
    let inputs = agents(compute, 11).map(|t| t.autodiff().require_grad());
    let g = terms_gradient(compute).autodiff();
    let grads = loss(vehicle(model, compute).as_ref(), inputs.clone(), g).backward();
    inputs.map(|t| host(t.grad(&grads).expect("a gradient")))
}

/// The fused terms' hand-written backward gives autodiff's gradients of the
/// tensor expressions. To 1e-4 in f32 (it adds a dozen products in another
/// order), and to 1e-12 in f64. (This was 2e-6 while the expressions divided
/// by `m` and `I_zz`: burn-autodiff 0.22.1's backward of a division by a
/// scalar takes the reciprocal in f32, `float_div_scalar`; both forms now
/// multiply by the reciprocals.)
#[test]
fn fused_terms_give_autodiffs_gradients_of_the_tensor_expressions() {
    for (model, precision) in models_and_precisions() {
        let fused = Compute::new(BackendKind::Flex, precision);
        let got = gradients(&fused, model);
        let want = gradients(&fused.plain_ops(), model);
        let tol = match precision {
            Precision::F64 => 1e-12,
            Precision::F32 => 1e-4,
        };
        for (name, (got, want)) in ["x", "u", "w"].iter().zip(got.iter().zip(&want)) {
            assert_close(
                &format!("{model:?} {precision:?} d/d{name}"),
                got,
                want,
                tol,
            );
        }
    }
}

/// The fused gradients in f64 against central finite differences: for each
/// input and a random direction `d` of it, each agent's `grad . d` against
/// `g . ([F | l](input + h d) - [F | l](input - h d)) / 2h`.
#[test]
fn fused_terms_gradients_match_finite_differences() {
    let compute = f64_compute();
    let g = host(terms_gradient(&compute));
    let h = 1e-5;
    for model in [VehicleModel::Full, VehicleModel::SmallAngle] {
        let plant = vehicle(model, &compute);
        let inputs = agents(&compute, 11);
        let grads = gradients(&compute, model);
        for (i, (input, grad)) in inputs.iter().zip(&grads).enumerate() {
            let [rows, cols] = input.dims();
            let (d, dv) = common::random(&compute, &mut rng(20 + i as u64), rows, cols, 1.0);
            let terms_at = |sign: f64| {
                let mut moved = inputs.clone();
                moved[i] = input.clone() + d.clone() * (sign * h);
                let [x, u, w] = moved;
                let (f, l) = plant.terms(x, u, w);
                host(Tensor::cat(vec![f, l], 1))
            };
            let (plus, minus) = (terms_at(1.0), terms_at(-1.0));
            let per_agent = |r: usize| {
                let cells = r * TERMS..(r + 1) * TERMS;
                let difference: f64 = cells.map(|k| g[k] * (plus[k] - minus[k]) / (2.0 * h)).sum();
                let product: f64 = (0..cols)
                    .map(|j| grad[r * cols + j] * dv[r * cols + j])
                    .sum();
                (product, difference)
            };
            let (got, want): (Vec<f64>, Vec<f64>) = (0..rows).map(per_agent).unzip();
            assert_close(&format!("{model:?} input {i}"), &got, &want, 1e-8);
        }
    }
}

/// The vehicle at test scale: 64 agents, two hidden layers of 32, Adam 1e-3.
fn small_vehicle() -> Experiment {
    small("vehicle")
}

/// The built-in experiment `name`, small: 64 agents, 32x32 networks.
fn small(name: &str) -> Experiment {
    let mut e = Experiment::load(name).unwrap();
    e.iterations = 800;
    e.state_set.agents = 64;
    set_hidden(&mut e, &[32, 32]);
    e.optimizer.lr_value = 3e-3;
    e.optimizer.lr_policy = 3e-3;
    e.optimizer.lr_disturbance = 3e-3;
    e.check("small vehicle").unwrap();
    e
}

#[test]
fn a_small_run_lowers_the_value_loss_from_its_start_and_below_a_held_values() {
    let experiment = small_vehicle();
    let run = |experiment: &Experiment| -> Vec<f64> {
        let mut trainer = Trainer::new(experiment).expect("a valid experiment");
        (0..experiment.iterations)
            .map(|_| trainer.iterate().unwrap().mean_abs_h)
            .collect()
    };
    let losses = run(&experiment);
    let mut frozen = experiment.clone();
    frozen.optimizer.lr_value = 0.0;
    let frozen = run(&frozen);
    let mean = |l: &[f64]| l.iter().sum::<f64>() / l.len() as f64;
    let (first, last) = (mean(&losses[..20]), mean(&losses[losses.len() - 20..]));
    let held = mean(&frozen[frozen.len() - 20..]);
    assert!(
        last < 0.5 * first,
        "mean|H| over the last 20 iterations {last} against the first 20's {first}"
    );
    // The value's own learning counts: with it held the loss ends higher
    // (measured: 3.34 learnt, 5.77 held).
    assert!(
        last < 0.75 * held,
        "mean|H| {last} learnt against {held} held"
    );
}

/// A run in the training loop's own pool (its other threads spinning, each
/// layer split over three row blocks) gives the same numbers as a run on
/// rayon's global pool, and a panic inside the pool comes out instead of
/// leaving the spinners waiting for the loop's end.
#[test]
fn the_training_pool_changes_no_number_and_lets_a_panic_out() {
    let mut experiment = small_vehicle();
    experiment.state_set.agents = 1100;
    experiment.check("small vehicle, 1100 agents").unwrap();
    let losses = |pooled: bool| {
        let mut trainer = Trainer::new(&experiment).expect("a valid experiment");
        let mut run = || {
            (0..5)
                .map(|_| {
                    let r = trainer.iterate().unwrap();
                    (r.mean_abs_h, r.mean_h)
                })
                .collect::<Vec<_>>()
        };
        if pooled {
            in_pool(BackendKind::Flex, run)
        } else {
            run()
        }
    };
    assert_eq!(losses(true), losses(false));
    // On a thread of its own, so that a pool that never returns fails the
    // test instead of hanging it.
    let (sender, receiver) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let outcome =
            std::panic::catch_unwind(|| in_pool(BackendKind::Flex, || panic!("in the loop")));
        sender.send(outcome.is_err()).unwrap();
    });
    let panicked = receiver
        .recv_timeout(std::time::Duration::from_secs(60))
        .expect("the pool returns within a minute of a panic in the loop");
    assert!(panicked, "the panic comes out of the pool");
}

#[test]
fn the_closed_loop_of_the_zero_policy_drifts_as_the_dynamics_say() {
    // No control, no slope, yaw angle 0.1 rad: v_x stays, y grows by about v_x sin(phi) per second.
    let compute = f64_compute();
    let experiment = small("vehicle-network");
    let trainer = Trainer::new(&experiment).expect("a valid experiment");
    let zero = trainer.policy().expect("a policy network").valid();
    let initial = vec![vec![10.0, 0.0, 0.0, 0.1, 0.0]];
    let plant = vehicle(VehicleModel::SmallAngle, &compute);
    let policy = tpi::approximator::LinearMap::zeros(5, 2, &compute);
    let trajectory = regulate(plant.as_ref(), &policy, &initial, 100, 0.01, &compute);
    let end = trajectory.last().unwrap();
    assert!((end[0] - 10.0).abs() < 1e-9, "v_x {}", end[0]);
    assert!((end[4] - 10.0 * 0.1f64.sin()).abs() < 1e-6, "y {}", end[4]);
    let f32_compute = Compute::new(experiment.backend, experiment.precision);
    assert!(
        host(zero.forward(f32_compute.tensor(initial.concat(), 1, 5)))
            .iter()
            .all(|u| *u == 0.0)
    );
}

#[test]
fn dgpi_never_builds_a_disturbance_network() {
    let mut experiment = small_vehicle();
    experiment.algorithm = Algorithm::Dgpi;
    experiment.iterations = 20;
    let mut trainer = Trainer::new(&experiment).expect("a valid experiment");
    assert!(trainer.disturbance().is_none());
    for _ in 0..experiment.iterations {
        trainer.iterate().unwrap();
    }
    assert!(trainer.disturbance().is_none());
}
