//! The gain search's start from the linearised loop against the dense
//! operator of the audit's own rollout.

use nalgebra::DMatrix;
use tpi::evaluation::audit::AuditPlant;
use tpi::evaluation::audit::search::{Objective, Problem};
use tpi::experiment::Experiment;
use tpi::foundation::compute::{BackendKind, Compute, Precision};
use tpi::io::controller::{self, ControllerSpec};
use tpi::iteration::closed_loop::{Horizon, Integrator};

/// `aircraft` in f64: a linear loop under its game controller.
fn aircraft() -> AuditPlant {
    let mut experiment = Experiment::load("aircraft").unwrap();
    experiment.precision = Precision::F64;
    let compute = Compute::new(BackendKind::Flex, experiment.precision);
    AuditPlant::new(experiment, compute)
}

/// The gain search's start from the linearised loop: on a linear loop it is
/// the top eigenvector of the operator `w -> d/dw int c dt / 2` of the
/// audit's own rollout (RK4), built column by column from the rollout's
/// gradients at unit signals and decomposed densely; a constant signal,
/// the start the search had alone before, is well below it.
#[test]
fn the_gain_starts_from_the_linear_loops_worst_input() {
    let target = aircraft();
    let spec = ControllerSpec::parse("riccati").unwrap();
    let riccati = controller::load(&spec, &target.experiment, &target.compute).unwrap();
    let horizon = Horizon {
        dt: 0.2,
        steps: 100,
        integrator: Integrator::Rk4,
    };
    let k = horizon.steps;
    let problem = Problem {
        plant: target.plant.as_ref(),
        law: &riccati.law,
        compute: &target.compute,
        x0: vec![0.0; 3 * k],
        rows: k,
        horizon,
        gamma_sq: 25.0,
    };
    // Row i holds the unit signal e_i; its gradient of int c dt is 2 A e_i.
    let mut unit = vec![0.0; k * k];
    (0..k).for_each(|i| unit[i * k + i] = 1.0);
    let gradient = problem.evaluate(&unit, Objective::Gain).gradient;
    let a = DMatrix::from_fn(k, k, |i, j| gradient[j * k + i] / 2.0);
    assert!(
        (&a - a.transpose()).abs().max() <= 1e-9 * a.abs().max(),
        "A is symmetric"
    );
    let top = a.clone().symmetric_eigen().eigenvalues.max();
    let rayleigh = |w: &[f64]| {
        let w = nalgebra::DVector::from_column_slice(w);
        (w.transpose() * &a * &w)[(0, 0)] / w.norm_squared()
    };
    let start = target.linear_worst_input(&riccati.law, horizon).unwrap();
    let energy = horizon.dt * start.iter().map(|v| v * v).sum::<f64>();
    assert!((energy - 1.0).abs() < 1e-9, "unit energy: {energy}");
    let found = rayleigh(&start);
    assert!(
        found >= top * (1.0 - 1e-4),
        "the start's Rayleigh quotient {found} against the top eigenvalue {top}"
    );
    let constant = rayleigh(&vec![1.0; k]);
    assert!(
        constant < 0.95 * top,
        "a constant signal reaches {constant} of {top}: the test cannot tell"
    );
}
