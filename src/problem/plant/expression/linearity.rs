//! Linearity and input-affinity, decided on the formulas' trees: a plant whose
//! formulas have degree at most 1 (the cost at most 2) at the origin *is* a
//! linear plant (docs/design.md, "Plants of your own: formulas and Rust"); one
//! of degree at most 1 in its inputs, with a quadratic control cost, has an
//! explicit greedy law (docs/design.md, "The greedy law").

use super::ExpressionPlantConfig;
use super::check::{Compiled, Cost, compile};
use super::expr::{Point, Symbol};
use super::tape::Tape;
use crate::problem::plant::Dims;
use crate::problem::plant::linear::LinearPlantConfig;

impl Compiled {
    /// Affine in the inputs with a quadratic control cost ([`Plant::input_affine`]):
    /// every formula of `xdot` of degree at most 1 in the controls and
    /// disturbances together, and the cost's derivative in each control a
    /// polynomial of degree at most 1 in the controls alone (no state in it),
    /// so that the cost is `c(x)` plus a quadratic in `u` whose weight is `R`.
    pub(super) fn input_affine(&self) -> bool {
        let inputs = |s: Symbol| matches!(s, Symbol::Control(_) | Symbol::Disturbance(_));
        let affine = self
            .dynamics
            .iter()
            .all(|f| f.degree_in(&inputs).is_some_and(|d| d <= 1));
        let quadratic = match &self.cost {
            Cost::Quadratic => true,
            Cost::Formula(l) => (0..self.dims.m).all(|j| {
                let slope = l.derivative(Symbol::Control(j));
                let controls = |s: Symbol| matches!(s, Symbol::Control(_));
                let states = |s: Symbol| matches!(s, Symbol::State(_));
                slope.degree_in(&controls).is_some_and(|d| d <= 1)
                    && slope.degree_in(&states) == Some(0)
            }),
        };
        affine && quadratic
    }
}

impl ExpressionPlantConfig {
    /// `B(x) = dF/du` as formulas on one tape, the root of `dF_i/du_j` at
    /// `j n + i`, where the plant is affine in its inputs (then they read
    /// the states alone): the greedy law's input directions for the ONNX
    /// export, exact where the library's differences of `F` round.
    pub fn input_directions(&self) -> Option<(Tape, Vec<usize>)> {
        let c = compile(self).ok().filter(Compiled::input_affine)?;
        let mut tape = Tape::default();
        let mut roots = Vec::with_capacity(c.dims.m * c.dims.n);
        for j in 0..c.dims.m {
            for f in &c.dynamics {
                roots.push(tape.push(&f.derivative(Symbol::Control(j))));
            }
        }
        Some((tape, roots))
    }

    /// The same plant as matrices, when it is one: every formula of `xdot`
    /// linear in x, u, w, the cost a quadratic form, the operating point the
    /// origin. Then the game Riccati equation is its exact answer.
    pub fn as_linear(&self) -> Option<LinearPlantConfig> {
        let c = compile(self).ok()?;
        let at_origin = c
            .point
            .state
            .iter()
            .chain(&c.point.control)
            .all(|v| *v == 0.0);
        let linear = c
            .dynamics
            .iter()
            .all(|f| f.degree().is_some_and(|d| d <= 1));
        let quadratic = match &c.cost {
            Cost::Quadratic => true,
            Cost::Formula(l) => l.degree().is_some_and(|d| d <= 2),
        };
        if !(at_origin && linear && quadratic) {
            return None;
        }
        let Dims { n, m, q } = c.dims;
        let zero = (vec![0.0; n], vec![0.0; m], vec![0.0; q]);
        let at = Point {
            x: &zero.0,
            u: &zero.1,
            w: &zero.2,
        };
        let jacobian = |k: usize, of: fn(usize) -> Symbol| -> Vec<Vec<f64>> {
            c.dynamics
                .iter()
                .map(|f| (0..k).map(|j| f.derivative(of(j)).at(&at)).collect())
                .collect()
        };
        Some(LinearPlantConfig {
            a: jacobian(n, Symbol::State),
            b: jacobian(m, Symbol::Control),
            d: jacobian(q, Symbol::Disturbance),
            q: c.point.q,
            r: c.point.r,
            gamma: self.gamma,
            state_names: self.states.clone(),
            control_names: self.controls.clone(),
            state_units: self.state_units.clone(),
            control_units: self.control_units.clone(),
        })
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::super::parse::parse_xy;

    /// The structural degree decides linearity.
    #[test]
    fn degrees() {
        let parameters = BTreeMap::from([("k".to_string(), 2.0)]);
        for (text, degree) in [
            ("3*x - k*y/4 + u - w", Some(1)),
            ("sin(k)*x", Some(1)),
            ("x*y + u^2", Some(2)),
            ("(x + y)^3", Some(3)),
            ("x/y", None),
            ("sin(x)", None),
            ("x^0.5", None),
            ("2^x", None),
        ] {
            assert_eq!(parse_xy(text, &parameters).degree(), degree, "{text}");
        }
    }
}
