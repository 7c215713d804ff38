//! A plant's known answer (`[plant.solution]`): `V*`, `u*` and `w*` as
//! formulas in the states and the parameters, parsed and evaluated on the
//! host.

use std::collections::BTreeMap;

use super::expr::{Expr, Point, Symbol};
use super::parse::{Scope, parse};
use super::{ExpressionPlantConfig, SolutionConfig};
use crate::foundation::validate::{Check, invalid};

/// A plant's known answer, compiled for evaluation on the host.
#[derive(Debug, Clone)]
pub struct Solution {
    value: Expr,
    control: Vec<Expr>,
    disturbance: Vec<Expr>,
}

impl Solution {
    fn at(x: &[f64]) -> Point<'_> {
        Point { x, u: &[], w: &[] }
    }

    /// `(V*, u*, w*)` at `x`.
    pub fn at_state(&self, x: &[f64]) -> (f64, Vec<f64>, Vec<f64>) {
        let at = Self::at(x);
        let all = |fs: &[Expr]| fs.iter().map(|f| f.at(&at)).collect();
        (
            self.value.at(&at),
            all(&self.control),
            all(&self.disturbance),
        )
    }

    /// `dV*/dx` at `x`.
    pub fn value_gradient(&self, x: &[f64]) -> Vec<f64> {
        (0..x.len())
            .map(|i| self.value.derivative(Symbol::State(i)).at(&Self::at(x)))
            .collect()
    }
}

/// `[plant.solution]` parsed in the states and the parameters.
pub(super) fn solution(p: &ExpressionPlantConfig, s: &SolutionConfig) -> Check<Solution> {
    let none = BTreeMap::new();
    let scope = Scope {
        states: &p.states,
        controls: &[],
        disturbances: &[],
        parameters: &p.parameters,
        definitions: &none,
        disturbances_allowed: false,
    };
    let one =
        |field: String, text: &str| parse(text, &scope).map_err(|e| (field, e.describe(text)));
    let all = |field: &str, texts: &[String], names: &[String]| -> Check<Vec<Expr>> {
        if texts.len() != names.len() {
            return invalid(
                field,
                format!(
                    "expected {} formulas, one per name in ({}), got {}",
                    names.len(),
                    names.join(", "),
                    texts.len()
                ),
            );
        }
        texts
            .iter()
            .enumerate()
            .map(|(i, t)| one(format!("{field}[{i}]"), t))
            .collect()
    };
    Ok(Solution {
        value: one("plant.solution.value".into(), &s.value)?,
        control: all("plant.solution.control", &s.control, &p.controls)?,
        disturbance: all(
            "plant.solution.disturbance",
            &s.disturbance,
            &p.disturbances,
        )?,
    })
}
