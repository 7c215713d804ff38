//! The plant an audit runs on, with what it knows exactly: `gamma`, `V*`
//! where it is known, the starts, the loop's H-infinity norm.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::Starts;
use super::controller::{Controller, jacobian};
use super::results::LoopNorm;
use super::search::Problem;
use crate::closed_loop::{Horizon, Law};
use crate::compute::Compute;
use crate::error::{Error, Result};
use crate::evaluation::hinf::{hinf_norm, output_weight};
use crate::experiment::Experiment;
use crate::gare::dmatrix;
use crate::plant::{self, NonlinearExactPlant, Plant, PlantConfig, linearise};
use crate::state_set::StateSpace;

/// `V*(x)`, where it is known.
pub type ExactValue = Box<dyn Fn(&[f64]) -> f64>;

/// The plant an audit runs on, with what it knows exactly.
pub struct AuditPlant {
    /// The experiment.
    pub experiment: Experiment,
    /// Its plant, in the audit's compute.
    pub plant: Box<dyn Plant>,
    /// Where tensors live.
    pub compute: Compute,
}

impl AuditPlant {
    /// Build the experiment's plant in `compute`.
    pub fn new(experiment: Experiment, compute: Compute) -> Self {
        let plant = plant::build(&experiment.plant, &compute);
        Self {
            experiment,
            plant,
            compute,
        }
    }

    /// `gamma`.
    pub fn gamma(&self) -> f64 {
        self.plant.operating_point().gamma
    }

    /// The exact value at `x`, where known: `x'Px` for a linear plant, the
    /// formula for `nonlinear-exact`.
    pub fn v_star(&self) -> Option<ExactValue> {
        if let Some(linear) = self.experiment.plant.as_linear() {
            let solution = crate::evaluation::solve_gare(&linear).ok()?;
            let p = solution.p;
            return Some(Box::new(move |x: &[f64]| {
                let x = nalgebra::DVector::from_column_slice(x);
                (x.transpose() * &p * &x)[(0, 0)]
            }));
        }
        if let PlantConfig::NonlinearExact(config) = &self.experiment.plant {
            let exact = NonlinearExactPlant::new(config);
            return Some(Box::new(move |x: &[f64]| exact.solution([x[0], x[1]]).0));
        }
        None
    }

    /// The starts the settings name, checked against the plant.
    pub fn starts(&self, starts: &Starts) -> Result<Vec<Vec<f64>>> {
        let n = self.plant.dims().n;
        match starts {
            Starts::Drawn { count, seed } => {
                let space = StateSpace::new(&self.experiment.state_set);
                let mut rng = ChaCha8Rng::seed_from_u64(*seed);
                Ok((0..*count).map(|_| space.sample(&mut rng)).collect())
            }
            Starts::Given(states) => {
                if let Some((i, s)) = states.iter().enumerate().find(|(_, s)| s.len() != n) {
                    return Err(Error::input(format!(
                        "--starts: state {} has {} values, the plant has {n} states",
                        i + 1,
                        s.len()
                    )));
                }
                Ok(states.clone())
            }
        }
    }

    /// The loop's H-infinity norm at the operating point under `law`.
    pub fn loop_norm(&self, law: &Law) -> Option<LoopNorm> {
        let exact_compute = Compute::exact();
        let exact_plant = plant::build(&self.experiment.plant, &exact_compute);
        let lin = linearise(exact_plant.as_ref(), &exact_compute);
        let k = jacobian(law, &lin.point.state, lin.b.ncols(), &self.compute)?;
        let a = &lin.a + &lin.b * &k;
        let m = output_weight(&dmatrix(&lin.point.q), &dmatrix(&lin.point.r), &k);
        let linear_law = match law {
            Law::Policy(crate::approximator::Policy::Linear(_)) => true,
            Law::Riccati(f) => f.saturation.is_none(),
            _ => false,
        };
        let value = hinf_norm(&a, &lin.d, &m);
        value.is_finite().then_some(LoopNorm {
            value,
            exact: linear_law && self.experiment.plant.as_linear().is_some(),
        })
    }
}

/// The problem of `rows` starts `x0` over `horizon`.
pub(super) fn problem<'a>(
    target: &'a AuditPlant,
    controller: &'a Controller,
    x0: Vec<f64>,
    rows: usize,
    horizon: Horizon,
) -> Problem<'a> {
    let gamma = target.gamma();
    Problem {
        plant: target.plant.as_ref(),
        law: &controller.law,
        compute: &target.compute,
        x0,
        rows,
        horizon,
        gamma_sq: gamma * gamma,
    }
}
