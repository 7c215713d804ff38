//! What a plant knows of its game's answer, in one place for every
//! consumer (the training's end check, the audit's `V*` column and excess,
//! its maps): the game Riccati quadratic of a linear plant, the closed form
//! of `nonlinear-exact`, a formula plant's `[plant.solution]`.

use nalgebra::DVector;

use super::{NonlinearExactPlant, PlantConfig, Solution};
use crate::problem::gare::{self, dmatrix};

/// `(V*, u*, w*)` at a state.
pub struct Answer {
    /// `V*(x)`.
    pub value: f64,
    /// `u*(x)`.
    pub control: Vec<f64>,
    /// `w*(x)`.
    pub disturbance: Vec<f64>,
}

/// A plant's exact answer.
pub enum Exact {
    /// `V* = x' P x`, `u* = theta* x`, `w* = eta* x` (a linear plant, its
    /// controls unbounded).
    Riccati(gare::GareSolution),
    /// `nonlinear-exact`'s closed form.
    NonlinearExact(NonlinearExactPlant),
    /// A formula plant's `[plant.solution]`.
    Solution(Solution),
}

impl Exact {
    /// The answer at `x`.
    pub fn at(&self, x: &[f64]) -> Answer {
        match self {
            Exact::Riccati(solution) => {
                let x = DVector::from_column_slice(x);
                Answer {
                    value: (x.transpose() * &solution.p * &x)[(0, 0)],
                    control: (&solution.theta_star * &x).as_slice().to_vec(),
                    disturbance: (&solution.eta_star * &x).as_slice().to_vec(),
                }
            }
            Exact::NonlinearExact(plant) => {
                let (value, u, w) = plant.solution([x[0], x[1]]);
                Answer {
                    value,
                    control: vec![u],
                    disturbance: vec![w],
                }
            }
            Exact::Solution(solution) => {
                let (value, control, disturbance) = solution.at_state(x);
                Answer {
                    value,
                    control,
                    disturbance,
                }
            }
        }
    }

    /// `V*(x)`.
    pub fn value(&self, x: &[f64]) -> f64 {
        self.at(x).value
    }
}

impl PlantConfig {
    /// The plant's exact answer, where it knows one (a linear plant whose
    /// game Riccati equation has a stabilising solution, `nonlinear-exact`,
    /// a formula plant with `[plant.solution]`).
    pub fn exact(&self) -> Option<Exact> {
        let solution = match self {
            PlantConfig::NonlinearExact(config) => {
                return Some(Exact::NonlinearExact(NonlinearExactPlant::new(config)));
            }
            PlantConfig::Expression(config) => config.solution(),
            _ => None,
        };
        if let Some(solution) = solution {
            return Some(Exact::Solution(solution));
        }
        // A plant that is linear, however written.
        let linear = self.as_linear()?;
        let [a, b, d, q, r] =
            [&linear.a, &linear.b, &linear.d, &linear.q, &linear.r].map(|m| dmatrix(m));
        gare::solve(&a, &b, &d, &q, &r, linear.gamma)
            .ok()
            .map(Exact::Riccati)
    }
}
