//! A plant written in the experiment file (`kind = "expression"`): named
//! states, controls and disturbances, constants, one formula per state for
//! `xdot`, and the cost as `Q`, `R` or a formula (docs/design.md, "Plants of
//! your own: formulas and Rust"). The formulas are parsed and checked when the
//! experiment loads, so a bad one is refused before any run; building the plant
//! compiles the checked text again into a tape (microseconds, once per plant),
//! which evaluates them as burn tensor operations on the batch (`tape.rs`), so
//! autodiff reaches the policies through them as through the built-in plants.
//!
//! Its rooms: the settings as written (`config.rs`), the names the
//! formulas may use (`scope.rs`), the checks that compile them
//! (`check.rs`), the known answer (`solution.rs`), linearity and
//! input-affinity (`linearity.rs`), and the plant itself (here), which
//! evaluates the tape.

mod check;
mod config;
mod expr;
mod law;
mod linearity;
mod parse;
mod scope;
mod solution;
mod tape;

pub(crate) use check::validate;
pub use config::{ExpressionPlantConfig, OperatingPointConfig, SolutionConfig};
pub use expr::{Binary, Function, Symbol};
pub use law::FormulaLaw;
pub use solution::Solution;
pub use tape::{Step, Tape, product_power};

use burn::tensor::Tensor;

use self::check::{Cost, compile};
use self::tape::Batch;
use super::linear::{quadratic_form, units};
use super::{Dims, Labels, OperatingPoint, Plant};
use crate::foundation::compute::Compute;

/// The plant, its formulas on one tape.
pub struct ExpressionPlant {
    dims: Dims,
    tape: Tape,
    /// Tape roots of `xdot` in the states' order, then the cost formula's
    /// (if the cost is one): what [`Plant::terms`] evaluates.
    roots: Vec<usize>,
    cost: CostTerms,
    gamma_sq: f64,
    point: OperatingPoint,
    labels: Labels,
    input_affine: bool,
}

/// The cost as the plant evaluates it.
enum CostTerms {
    /// `e'Qe + v'Rv`.
    Quadratic(Box<QuadraticCost>),
    /// A tape root.
    Formula(usize),
}

/// `Q`, `R`, and `x_e`, `u_e` as rows where not zero.
struct QuadraticCost {
    q: Tensor<2>,
    r: Tensor<2>,
    x_e: Option<Tensor<2>>,
    u_e: Option<Tensor<2>>,
}

impl ExpressionPlant {
    /// From validated settings; constants are uploaded once.
    pub fn new(config: &ExpressionPlantConfig, compute: &Compute) -> Self {
        let c = compile(config).expect("the experiment was validated");
        let mut tape = Tape::default();
        let mut roots: Vec<usize> = c.dynamics.iter().map(|f| tape.push(f)).collect();
        let row = |v: &[f64]| {
            v.iter()
                .any(|x| *x != 0.0)
                .then(|| compute.tensor(v.to_vec(), 1, v.len()))
        };
        let cost = match &c.cost {
            Cost::Formula(l) => {
                roots.push(tape.push(l));
                CostTerms::Formula(roots[c.dims.n])
            }
            Cost::Quadratic => CostTerms::Quadratic(Box::new(QuadraticCost {
                q: compute.matrix(&c.point.q),
                r: compute.matrix(&c.point.r),
                x_e: row(&c.point.state),
                u_e: row(&c.point.control),
            })),
        };
        let labels = Labels::new(
            &config.states,
            &units(&config.state_units, c.dims.n),
            &config.controls,
            &units(&config.control_units, c.dims.m),
        )
        .with_disturbances(
            &config.disturbances,
            &units(&config.disturbance_units, c.dims.q),
        );
        Self {
            dims: c.dims,
            input_affine: c.input_affine(),
            tape,
            roots,
            cost,
            gamma_sq: config.gamma * config.gamma,
            point: c.point,
            labels,
        }
    }

    /// `l`: the cost, less the game's `gamma^2 |w|^2`.
    fn utility_from(&self, cost: Option<Tensor<2>>, batch: &Batch) -> Tensor<2> {
        let cost = match (&self.cost, cost) {
            (CostTerms::Formula(_), Some(l)) => l,
            (CostTerms::Quadratic(c), _) => {
                let shift = |t: &Tensor<2>, by: &Option<Tensor<2>>| match by {
                    Some(row) => t.clone() - row.clone(),
                    None => t.clone(),
                };
                quadratic_form(shift(&batch.x, &c.x_e), &c.q)
                    + quadratic_form(shift(&batch.u, &c.u_e), &c.r)
            }
            (CostTerms::Formula(_), None) => {
                unreachable!("a formula cost is evaluated with the tape")
            }
        };
        cost - batch.w.clone().square().sum_dim(1) * self.gamma_sq
    }
}

impl Plant for ExpressionPlant {
    fn dims(&self) -> Dims {
        self.dims
    }

    fn dynamics(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> Tensor<2> {
        let batch = Batch { x, u, w };
        let dynamics = &self.roots[..self.dims.n];
        Tensor::cat(self.tape.evaluate(dynamics, &batch), 1)
    }

    fn utility(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> Tensor<2> {
        let batch = Batch { x, u, w };
        let cost = match self.cost {
            CostTerms::Formula(root) => self.tape.evaluate(&[root], &batch).pop(),
            CostTerms::Quadratic(_) => None,
        };
        self.utility_from(cost, &batch)
    }

    /// Both from one walk of the tape, so shared subexpressions run once.
    fn terms(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let batch = Batch { x, u, w };
        let mut values = self.tape.evaluate(&self.roots, &batch);
        let cost = (values.len() > self.dims.n).then(|| values.pop().expect("the cost's root"));
        let utility = self.utility_from(cost, &batch);
        (Tensor::cat(values, 1), utility)
    }

    fn operating_point(&self) -> OperatingPoint {
        self.point.clone()
    }

    fn labels(&self) -> &Labels {
        &self.labels
    }

    fn input_affine(&self) -> bool {
        self.input_affine
    }
}
