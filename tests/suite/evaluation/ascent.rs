//! The audit's ascent on a batch: rows are independent problems, and once a
//! row's search has ended only the rows still open are rolled out; each row
//! must end where it ends when searched alone. A batch larger than a task
//! is split over the threads; it must give what each row gives alone, and
//! the same bits at any thread count.

use tpi::evaluation::audit::AuditPlant;
use tpi::evaluation::audit::search::{AscentSettings, Objective, Problem, ROWS_PER_TASK, ascend};
use tpi::experiment::Experiment;
use tpi::foundation::compute::{BackendKind, Compute, Precision};
use tpi::io::controller::{self, ControllerSpec};
use tpi::iteration::closed_loop::{Horizon, Integrator, Law};

/// `nonlinear-exact` in f64 under a formula law.
fn formula_loop() -> (AuditPlant, Law) {
    let mut experiment = Experiment::load("nonlinear-exact").unwrap();
    experiment.precision = Precision::F64;
    let compute = Compute::new(BackendKind::Flex, experiment.precision);
    let target = AuditPlant::new(experiment, compute);
    let spec = ControllerSpec::parse("formula:-(cos(2*x1) + 2)*x2 + 0.3*x1^2").unwrap();
    let law = controller::load(&spec, &target.experiment, &target.compute)
        .unwrap()
        .law;
    (target, law)
}

/// The search of `rows` starts `x0` on that loop over `horizon`, gamma 2.
fn on_loop<'a>(
    target: &'a AuditPlant,
    law: &'a Law,
    x0: Vec<f64>,
    rows: usize,
    horizon: Horizon,
) -> Problem<'a> {
    Problem {
        plant: target.plant.as_ref(),
        law,
        compute: &target.compute,
        x0,
        rows,
        horizon,
        gamma_sq: 4.0,
    }
}

#[test]
fn each_row_of_a_batched_ascent_ends_where_it_ends_alone() {
    let (target, law) = formula_loop();
    let horizon = Horizon {
        dt: 0.05,
        steps: 60,
        integrator: Integrator::Rk4,
    };
    let starts = [[0.4, -0.3], [-0.9, 0.6], [0.05, 0.02], [1.2, 1.1]];
    let problem = |x0: Vec<f64>, rows| on_loop(&target, &law, x0, rows, horizon);
    let settings = AscentSettings {
        steps: 40,
        tolerance: 1e-4,
    };
    let per_row = horizon.steps;
    let signal = |row: usize| -> Vec<f64> {
        (0..per_row)
            .map(|i| 0.2 * (0.3 * i as f64 + row as f64).sin())
            .collect()
    };
    let clip = |_: usize, s: &mut [f64]| s.iter_mut().for_each(|v| *v = v.clamp(-1.0, 1.0));
    let batch = ascend(
        &problem(starts.concat(), starts.len()),
        Objective::Cost,
        (0..starts.len()).flat_map(signal).collect(),
        &clip,
        settings,
        &mut |_, _| {},
    );
    let mut evaluations = Vec::new();
    for (row, start) in starts.iter().enumerate() {
        let alone = ascend(
            &problem(start.to_vec(), 1),
            Objective::Cost,
            signal(row),
            &clip,
            settings,
            &mut |_, _| {},
        );
        evaluations.push(alone.evaluations);
        assert_eq!(batch.end[row], alone.end[0], "row {row}'s end");
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + b.abs());
        assert!(
            close(batch.value[row], alone.value[0]) && close(batch.j[row], alone.j[0]),
            "row {row}: {} against {} alone",
            batch.value[row],
            alone.value[0]
        );
        let span = row * per_row..(row + 1) * per_row;
        for (a, b) in batch.w[span].iter().zip(&alone.w) {
            assert!(close(*a, *b), "row {row}'s signal: {a} against {b}");
        }
    }
    // The rows end at different evaluations, so the batch dropped some
    // before others (what the test is about).
    evaluations.sort_unstable();
    evaluations.dedup();
    assert!(
        evaluations.len() > 1,
        "every row ended together: {evaluations:?}"
    );
    assert_eq!(batch.evaluations, *evaluations.last().unwrap());
}

#[test]
fn a_batch_split_over_threads_is_each_row_alone_at_any_thread_count() {
    let (target, law) = formula_loop();
    let rows = ROWS_PER_TASK + 5;
    let x0: Vec<f64> = (0..2 * rows).map(|i| (0.7 * i as f64).sin()).collect();
    // 60 steps: one graph; 420: segments.
    for steps in [60, 420] {
        let horizon = Horizon {
            dt: 3.0 / steps as f64,
            steps,
            integrator: Integrator::Rk4,
        };
        let problem = |x0: Vec<f64>, rows| on_loop(&target, &law, x0, rows, horizon);
        let w: Vec<f64> = (0..rows * steps)
            .map(|i| 0.3 * (0.37 * i as f64).sin())
            .collect();
        let batch = problem(x0.clone(), rows);
        let on = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| batch.evaluate(&w, Objective::Cost))
        };
        let (one, two) = (on(1), on(2));
        assert_eq!(one.j, two.j, "{steps} steps: J at one and two threads");
        assert_eq!(one.gradient, two.gradient, "{steps} steps: the gradient");
        for row in [0, ROWS_PER_TASK - 1, ROWS_PER_TASK, rows - 1] {
            let span = row * steps..(row + 1) * steps;
            let alone = problem(x0[2 * row..2 * row + 2].to_vec(), 1)
                .evaluate(&w[span.clone()], Objective::Cost);
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + b.abs());
            assert!(
                close(two.j[row], alone.j[0]),
                "{steps} steps, row {row}: J {} against {} alone",
                two.j[row],
                alone.j[0]
            );
            for (a, b) in two.gradient[span].iter().zip(&alone.gradient) {
                assert!(
                    close(*a, *b),
                    "{steps} steps, row {row}'s gradient: {a} against {b}"
                );
            }
        }
    }
}
