//! Checking a formula plant when the experiment loads, in the order a
//! reader of the file would: the names, the formulas, the operating point
//! (an equilibrium, where the cost is zero and stationary) and the cost's
//! weights there; the result is the compiled plant the other rooms read.

use super::ExpressionPlantConfig;
use super::expr::{Expr, Point, Symbol};
use super::parse::{Scope, parse};
use super::scope::{definitions, names, parameters, scope};
use super::solution::{Solution, solution};
use crate::foundation::validate::{Check, invalid, matrix, positive};
use crate::problem::plant::linear::cost_weights;
use crate::problem::plant::{Dims, OperatingPoint};

/// The cost's form once checked.
#[derive(Debug, Clone)]
pub(super) enum Cost {
    /// `e'Qe + v'Rv` with the operating point's `Q`, `R`.
    Quadratic,
    /// A formula in the states and controls.
    Formula(Expr),
}

/// A checked plant: the formulas parsed, the operating point's weights found.
#[derive(Debug, Clone)]
pub(super) struct Compiled {
    pub(super) dims: Dims,
    pub(super) dynamics: Vec<Expr>,
    pub(super) cost: Cost,
    pub(super) point: OperatingPoint,
    pub(super) solution: Option<Solution>,
}

pub(crate) fn validate(p: &ExpressionPlantConfig) -> Check<Dims> {
    compile(p).map(|c| c.dims)
}

impl ExpressionPlantConfig {
    /// The plant's dimensions from its names.
    pub fn dims(&self) -> Dims {
        Dims {
            n: self.states.len(),
            m: self.controls.len(),
            q: self.disturbances.len(),
        }
    }

    /// The known answer of `[plant.solution]`, if given (the file is checked).
    pub fn solution(&self) -> Option<Solution> {
        compile(self).ok()?.solution
    }
}

/// Parse and check everything, in the order a reader of the file would.
pub(super) fn compile(p: &ExpressionPlantConfig) -> Check<Compiled> {
    let dims = p.dims();
    names(p)?;
    parameters(p)?;
    let definitions = definitions(p)?;
    positive("plant.gamma", p.gamma)?;
    if p.dynamics.len() != dims.n {
        return invalid(
            "plant.dynamics",
            format!(
                "expected {} formulas, one per state ({}) in order, got {}",
                dims.n,
                p.states.join(", "),
                p.dynamics.len()
            ),
        );
    }
    let scope = scope(p, &definitions);
    let dynamics = p
        .dynamics
        .iter()
        .enumerate()
        .map(|(i, text)| {
            parse(text, &scope).map_err(|e| (format!("plant.dynamics[{i}]"), e.describe(text)))
        })
        .collect::<Check<Vec<_>>>()?;
    let (x_e, u_e) = operating_point(p, dims)?;
    let cost = match (&p.cost, &p.q, &p.r) {
        (Some(text), None, None) => {
            let scope = Scope {
                disturbances_allowed: false,
                ..scope
            };
            Cost::Formula(parse(text, &scope).map_err(|e| ("plant.cost".into(), e.describe(text)))?)
        }
        (None, Some(q), Some(r)) => {
            matrix(
                "plant.Q",
                q,
                dims.n,
                Some(dims.n),
                "n x n, n = the number of states",
            )?;
            matrix(
                "plant.R",
                r,
                dims.m,
                Some(dims.m),
                "m x m, m = the number of controls",
            )?;
            cost_weights(q, r, ["plant.Q", "plant.R"])?;
            Cost::Quadratic
        }
        (Some(_), _, _) => {
            return invalid("plant.cost", "give either `cost` or `Q` and `R`, not both");
        }
        (None, Some(_), None) => return invalid("plant.R", "expected `R` beside `Q`"),
        (None, None, Some(_)) => return invalid("plant.Q", "expected `Q` beside `R`"),
        (None, None, None) => {
            return invalid(
                "plant.cost",
                "expected the cost: `cost = \"...\"` in the states and controls, or the matrices `Q` and `R`",
            );
        }
    };
    equilibrium(p, &dynamics, &x_e, &u_e)?;
    let (q, r) = match (&cost, &p.q, &p.r) {
        (Cost::Formula(l), _, _) => weights(p, l, &x_e, &u_e)?,
        (Cost::Quadratic, Some(q), Some(r)) => (q.clone(), r.clone()),
        _ => unreachable!("the cost's form was checked above"),
    };
    let solution = p.solution.as_ref().map(|s| solution(p, s)).transpose()?;
    Ok(Compiled {
        dims,
        dynamics,
        cost,
        solution,
        point: OperatingPoint {
            state: x_e,
            control: u_e,
            q,
            r,
            gamma: p.gamma,
        },
    })
}

/// `x_e` and `u_e`: the file's, else the origin.
fn operating_point(p: &ExpressionPlantConfig, dims: Dims) -> Check<(Vec<f64>, Vec<f64>)> {
    let Some(point) = &p.operating_point else {
        return Ok((vec![0.0; dims.n], vec![0.0; dims.m]));
    };
    let control = if point.control.is_empty() {
        vec![0.0; dims.m]
    } else {
        point.control.clone()
    };
    for (field, v, k, what) in [
        ("plant.operating_point.state", &point.state, dims.n, "state"),
        ("plant.operating_point.control", &control, dims.m, "control"),
    ] {
        if v.len() != k {
            return invalid(
                field,
                format!("expected {k} values, one per {what}, got {}", v.len()),
            );
        }
        if v.iter().any(|x| !x.is_finite()) {
            return invalid(field, "expected finite values");
        }
    }
    Ok((point.state.clone(), control))
}

/// How far from zero a value at the operating point may be and count as zero.
fn tolerance(x_e: &[f64], u_e: &[f64]) -> f64 {
    1e-9 * x_e.iter().chain(u_e).fold(1.0_f64, |m, v| m.max(v.abs()))
}

/// `|v| <= tol`, false for NaN.
fn near_zero(v: f64, tol: f64) -> bool {
    v.abs() <= tol
}

/// `F(x_e, u_e, 0) = 0`: the linearisation is of an equilibrium.
fn equilibrium(p: &ExpressionPlantConfig, dynamics: &[Expr], x_e: &[f64], u_e: &[f64]) -> Check {
    let w = vec![0.0; p.disturbances.len()];
    let at = Point {
        x: x_e,
        u: u_e,
        w: &w,
    };
    for (i, f) in dynamics.iter().enumerate() {
        let v = f.at(&at);
        if !near_zero(v, tolerance(x_e, u_e)) {
            return invalid(
                "plant.operating_point",
                format!(
                    "d{}/dt = {v:.6e} at x_e = {x_e:?}, u_e = {u_e:?}, w = 0: expected an equilibrium (tpi linearises there; default the origin)",
                    p.states[i]
                ),
            );
        }
    }
    Ok(())
}

/// `Q` and `R`, as rows.
type Weights = (Vec<Vec<f64>>, Vec<Vec<f64>>);

/// A cost formula's quadratic weights at the operating point, `Q = 1/2
/// d2l/dx2`, `R = 1/2 d2l/du2`, after checking that the cost is zero and
/// stationary there and has no `x`-`u` cross term.
fn weights(p: &ExpressionPlantConfig, l: &Expr, x_e: &[f64], u_e: &[f64]) -> Check<Weights> {
    let w = vec![0.0; p.disturbances.len()];
    let at = Point {
        x: x_e,
        u: u_e,
        w: &w,
    };
    let tol = tolerance(x_e, u_e);
    let signals: Vec<(Symbol, &str)> = (0..x_e.len())
        .map(|i| (Symbol::State(i), p.states[i].as_str()))
        .chain((0..u_e.len()).map(|i| (Symbol::Control(i), p.controls[i].as_str())))
        .collect();
    let value = l.at(&at);
    let slope = signals
        .iter()
        .map(|(s, name)| (l.derivative(*s).at(&at), *name))
        .find(|(d, _)| !near_zero(*d, tol));
    if !near_zero(value, tol) || slope.is_some() {
        let found = match slope {
            Some((d, name)) => format!("its derivative in `{name}` is {d:.6e}"),
            None => format!("it is {value:.6e}"),
        };
        return invalid(
            "plant.cost",
            format!(
                "expected the cost to be zero and smallest at the operating point x_e = {x_e:?}, u_e = {u_e:?}; {found}"
            ),
        );
    }
    let hessian = |rows: &[(Symbol, &str)], cols: &[(Symbol, &str)]| -> Vec<Vec<f64>> {
        rows.iter()
            .map(|(a, _)| {
                let da = l.derivative(*a);
                cols.iter()
                    .map(|(b, _)| 0.5 * da.derivative(*b).at(&at))
                    .collect()
            })
            .collect()
    };
    let (xs, us) = signals.split_at(x_e.len());
    let (q, r, cross) = (hessian(xs, xs), hessian(us, us), hessian(xs, us));
    if let Some(v) = cross.iter().flatten().find(|v| !near_zero(**v, tol)) {
        return invalid(
            "plant.cost",
            format!(
                "its second derivative in a state and a control at the operating point is {:.6e}; expected none (tpi's quadratic form e'Qe + v'Rv has no cross term)",
                2.0 * v
            ),
        );
    }
    if q.iter().chain(&r).flatten().any(|v| !v.is_finite()) {
        return invalid(
            "plant.cost",
            "its second derivatives at the operating point are not finite",
        );
    }
    cost_weights(&q, &r, ["plant.cost", "plant.cost"]).map_err(|(field, what)| {
        (
            field,
            format!(
                "its weights at the operating point, Q = d2l/dx2 / 2 and R = d2l/du2 / 2: {what}"
            ),
        )
    })?;
    Ok((q, r))
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::super::expr::{Expr, Point, Symbol};
    use super::super::parse::parse_xy;

    /// The symbolic first and second derivatives (what the operating point's
    /// checks, `Q`, `R` and the linear matrices come from) against central
    /// differences of the host evaluation, for every function and operator.
    #[test]
    fn symbolic_derivatives_match_central_differences() {
        let formulas = [
            "sin(x*y)",
            "cos(x) * y",
            "tan(x)",
            "asin(x)",
            "acos(x)",
            "atan(x*y)",
            "atan2(y, x + 2)",
            "sinh(x) * y",
            "cosh(x*y)",
            "tanh(x - y)",
            "exp(x*y)",
            "log(x + 2)",
            "sqrt(x + y + 2)",
            "abs(x) * y^2",
            "sign(x) * y^3",
            "min(x^2, y)",
            "max(x, y)^2",
            "x^3 * y",
            "(x + 2)^-2",
            "(x + 2)^0.5",
            "2^(x*y)",
            "(x + 2)^(y + 1)",
            "1/(y + 2)",
            "x/(y + 2)",
            "-x^2 * y",
        ];
        let symbols = [Symbol::State(0), Symbol::State(1)];
        let at = |e: &Expr, x: f64, y: f64| {
            e.at(&Point {
                x: &[x, y],
                u: &[0.0],
                w: &[0.0],
            })
        };
        let h = 1e-4;
        for text in formulas {
            let f = parse_xy(text, &BTreeMap::new());
            for (x, y) in [(0.3, -0.2), (-0.4, 0.35)] {
                let shifted = |i: usize, d: f64| if i == 0 { (x + d, y) } else { (x, y + d) };
                for (i, a) in symbols.iter().enumerate() {
                    let (p, m) = (shifted(i, h), shifted(i, -h));
                    let fd = (at(&f, p.0, p.1) - at(&f, m.0, m.1)) / (2.0 * h);
                    let da = f.derivative(*a);
                    let got = at(&da, x, y);
                    assert!(
                        (got - fd).abs() < 1e-6 * fd.abs().max(1.0),
                        "d{text}/d{i}: {got} vs {fd}"
                    );
                    for (j, b) in symbols.iter().enumerate() {
                        let dab = da.derivative(*b);
                        let (p, m) = (shifted(j, h), shifted(j, -h));
                        let fd = (at(&da, p.0, p.1) - at(&da, m.0, m.1)) / (2.0 * h);
                        let got = at(&dab, x, y);
                        assert!(
                            (got - fd).abs() < 1e-6 * fd.abs().max(1.0),
                            "d2{text}/d{i}d{j}: {got} vs {fd}"
                        );
                    }
                }
            }
        }
    }
}
