//! The Rust route to a plant of your own: the inverted pendulum of
//! `experiments/pendulum.toml` implemented against tpi's `Plant` trait
//! outside the crate, checked against those formulas, and trained through
//! the library with that file's settings.
//!
//! ```text
//! cargo run --release --example pendulum
//! ```
//!
//! A plant evaluates `F(x, u, w)` and `l(x, u, w)` on a batch of rows as
//! burn tensor operations, so autodiff reaches the policies through them.
//! Anything Rust can compute on tensors will do: tables, loops, sub-models.

use burn::tensor::Tensor;
use rand::{Rng, SeedableRng};
use tpi::approximator::Approximator;
use tpi::experiment::Experiment;
use tpi::foundation::compute::{Compute, to_vec};
use tpi::foundation::error::Result;
use tpi::iteration::closed_loop::regulate;
use tpi::problem::plant::{
    self, Dims, Labels, LibraryPlantConfig, OperatingPoint, Plant, PlantConfig,
};
use tpi::trainer::{IterationReport, Observer, Trainer};

/// `theta' = omega`, `omega' = g/l sin(theta) - c/(m l^2) omega + (u + w)/(m l^2)`,
/// cost `theta^2 + 0.1 omega^2 + 0.1 u^2 - gamma^2 w^2`: theta from upright,
/// `u` and `w` torques at the pivot. Crate-visible: the tests
/// (`tests/suite/library.rs`) include this file and hold the file's
/// pendulum to it.
pub(crate) struct Pendulum {
    mass: f64,
    length: f64,
    gravity: f64,
    friction: f64,
    gamma: f64,
    labels: Labels,
}

impl Pendulum {
    /// The pendulum of `experiments/pendulum.toml`: 1 kg, 1 m, friction 0.1.
    pub(crate) fn new() -> Self {
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        Self {
            mass: 1.0,
            length: 1.0,
            gravity: 9.81,
            friction: 0.1,
            gamma: 2.0,
            labels: Labels::new(
                &names(&["theta", "omega"]),
                &names(&["rad", "rad/s"]),
                &names(&["u"]),
                &names(&["N m"]),
            )
            .with_disturbances(&names(&["w"]), &names(&["N m"])),
        }
    }
}

impl Plant for Pendulum {
    fn dims(&self) -> Dims {
        Dims { n: 2, m: 1, q: 1 }
    }

    fn dynamics(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> Tensor<2> {
        let (theta, omega) = (x.clone().narrow(1, 0, 1), x.narrow(1, 1, 1));
        let inertia = self.mass * self.length * self.length;
        let alpha = theta.sin() * (self.gravity / self.length)
            - omega.clone() * (self.friction / inertia)
            + (u + w) * (1.0 / inertia);
        Tensor::cat(vec![omega, alpha], 1)
    }

    fn utility(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> Tensor<2> {
        let (theta, omega) = (x.clone().narrow(1, 0, 1), x.narrow(1, 1, 1));
        theta.square() + omega.square() * 0.1 + u.square() * 0.1
            - w.square() * (self.gamma * self.gamma)
    }

    /// Upright at rest, with the cost's quadratic weights there: where the
    /// value prior and `tpi gare` linearise.
    fn operating_point(&self) -> OperatingPoint {
        OperatingPoint {
            state: vec![0.0, 0.0],
            control: vec![0.0],
            q: vec![vec![1.0, 0.0], vec![0.0, 0.1]],
            r: vec![vec![0.1]],
            gamma: self.gamma,
        }
    }

    fn labels(&self) -> &Labels {
        &self.labels
    }
}

/// Prints the training's progress every 500 iterations.
struct Progress;

impl Observer for Progress {
    fn iteration(&mut self, _: &Trainer, report: &IterationReport) -> Result<()> {
        if report.iteration.is_multiple_of(500) {
            println!(
                "  iteration {:>5}: mean|H| {:.3e}",
                report.iteration, report.mean_abs_h
            );
        }
        Ok(())
    }
}

fn main() -> Result<()> {
    // The settings of the built-in pendulum: state set, networks, optimiser.
    let mut experiment = Experiment::load("pendulum")?;

    // 1. The Rust plant against the formulas of `pendulum.toml`, in f64.
    let compute = Compute::exact();
    let formulas = plant::build(&experiment.plant, &compute);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut batch = |cols: usize| {
        let v: Vec<f64> = (0..256 * cols)
            .map(|_| rng.random_range(-2.0..2.0))
            .collect();
        compute.tensor(v, 256, cols)
    };
    let (x, u, w) = (batch(2), batch(1), batch(1));
    let rust = Pendulum::new();
    let difference =
        |a: Tensor<2>, b: Tensor<2>| to_vec(a - b).iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    println!(
        "Rust plant against the formulas: max |dF| {:.1e}, max |dl| {:.1e}",
        difference(
            rust.dynamics(x.clone(), u.clone(), w.clone()),
            formulas.dynamics(x.clone(), u.clone(), w.clone())
        ),
        difference(
            rust.utility(x.clone(), u.clone(), w.clone()),
            formulas.utility(x, u, w)
        )
    );

    // 2. Train it: the experiment's plant is the Rust code.
    experiment.name = "pendulum-rust".into();
    experiment.plant = PlantConfig::Library(LibraryPlantConfig::new(|_| Box::new(Pendulum::new())));
    experiment.check("examples/pendulum.rs")?;
    println!(
        "training `{}`, {} iterations:",
        experiment.name, experiment.iterations
    );
    let mut trainer = Trainer::new(&experiment)?;
    trainer.run(experiment.iterations, None, None, &mut Progress)?;

    // 3. The closed loop without disturbance, released at rest from 1 rad.
    let compute = Compute::new(experiment.backend, experiment.precision);
    let policy = trainer.policy().expect("a policy network").clone();
    let path = regulate(
        trainer.plant(),
        &policy,
        &[vec![1.0, 0.0]],
        500,
        0.01,
        &compute,
    );
    for second in [0, 1, 2, 5] {
        let x = &path[second * 100];
        println!(
            "  t = {second} s: theta = {:+.4} rad, omega = {:+.4} rad/s",
            x[0], x[1]
        );
    }
    let u = to_vec(policy.forward(compute.tensor(vec![1.0, 0.0], 1, 2)));
    println!("  u(theta = 1 rad, omega = 0) = {:.3} N m", u[0]);
    Ok(())
}
