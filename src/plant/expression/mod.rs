//! A plant written in the experiment file (`kind = "expression"`): named
//! states, controls and disturbances, constants, one formula per state for
//! `xdot`, and the cost as `Q`, `R` or a formula (docs/design.md section 14).
//! The formulas are parsed and checked when the experiment loads, so a bad
//! one is refused before any run; building the plant compiles the checked
//! text again into a tape (microseconds, once per plant), which evaluates
//! them as burn tensor operations on the batch (`tape.rs`), so autodiff
//! reaches the policies through them as through the built-in plants.

mod expr;
mod law;
mod parse;
mod tape;

pub use expr::{Binary, Function, Symbol};
pub use law::FormulaLaw;
pub use tape::{Step, Tape, product_power};

use std::collections::BTreeMap;

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use self::expr::{Expr, Point};
use self::parse::{Scope, names_in, parse};
use self::tape::Batch;
use super::linear::{LinearPlantConfig, cost_weights, quadratic_form, units};
use super::{Dims, Labels, OperatingPoint, Plant};
use crate::compute::Compute;
use crate::validate::{Check, invalid, matrix, positive};

/// The plant's formulas and names, as written in `[plant]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpressionPlantConfig {
    /// State names, in order (the formulas' names for `x`).
    pub states: Vec<String>,
    /// State units, for outputs (default unknown).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub state_units: Vec<String>,
    /// Control names, in order.
    pub controls: Vec<String>,
    /// Control units.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub control_units: Vec<String>,
    /// Disturbance names, in order.
    pub disturbances: Vec<String>,
    /// Disturbance units.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub disturbance_units: Vec<String>,
    /// `xdot`, one formula per state, in the states' order.
    pub dynamics: Vec<String>,
    /// The cost `l(x, u)` as a formula; or give `Q` and `R`. The game's
    /// `- gamma^2 |w|^2` is added by tpi.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cost: Option<String>,
    /// State weight, n x n: the cost `e'Qe + v'Rv`, `e = x - x_e`, `v = u - u_e`.
    #[serde(rename = "Q", default, skip_serializing_if = "Option::is_none")]
    pub q: Option<Vec<Vec<f64>>>,
    /// Control weight, m x m.
    #[serde(rename = "R", default, skip_serializing_if = "Option::is_none")]
    pub r: Option<Vec<Vec<f64>>>,
    /// Disturbance attenuation level: the utility charges `gamma^2 |w|^2`.
    pub gamma: f64,
    /// Named constants, usable in every formula.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub parameters: BTreeMap<String, f64>,
    /// Named formulas, usable in the dynamics, the cost and each other (in
    /// any order, without cycles); each is computed once per call.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub definitions: BTreeMap<String, String>,
    /// Where `tpi gare` and the value prior linearise (default the origin):
    /// an equilibrium at which the cost is zero and smallest.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub operating_point: Option<OperatingPointConfig>,
    /// A known answer of the game, if there is one: training ends by holding
    /// the networks against it (summary.json, `exact`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solution: Option<SolutionConfig>,
}

/// `V*`, `u*` and `w*` as formulas in the states and the parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolutionConfig {
    /// `V*`.
    pub value: String,
    /// `u*`, one formula per control.
    pub control: Vec<String>,
    /// `w*`, one formula per disturbance.
    pub disturbance: Vec<String>,
}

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

/// `x_e` and `u_e`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatingPointConfig {
    /// `x_e`, one value per state.
    pub state: Vec<f64>,
    /// `u_e`, one value per control (default zeros).
    #[serde(default)]
    pub control: Vec<f64>,
}

/// The cost's form once checked.
#[derive(Debug, Clone)]
enum Cost {
    /// `e'Qe + v'Rv` with the operating point's `Q`, `R`.
    Quadratic,
    /// A formula in the states and controls.
    Formula(Expr),
}

/// A checked plant: the formulas parsed, the operating point's weights found.
#[derive(Debug, Clone)]
struct Compiled {
    dims: Dims,
    dynamics: Vec<Expr>,
    cost: Cost,
    point: OperatingPoint,
    solution: Option<Solution>,
}

impl Compiled {
    /// Affine in the inputs with a quadratic control cost ([`Plant::input_affine`]):
    /// every formula of `xdot` of degree at most 1 in the controls and
    /// disturbances together, and the cost's derivative in each control a
    /// polynomial of degree at most 1 in the controls alone (no state in it),
    /// so that the cost is `c(x)` plus a quadratic in `u` whose weight is `R`.
    fn input_affine(&self) -> bool {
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

/// Parse and check everything, in the order a reader of the file would.
fn compile(p: &ExpressionPlantConfig) -> Check<Compiled> {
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

/// `[plant.solution]` parsed in the states and the parameters.
fn solution(p: &ExpressionPlantConfig, s: &SolutionConfig) -> Check<Solution> {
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

/// The names the plant's formulas may use, disturbances included.
fn scope<'a>(p: &'a ExpressionPlantConfig, definitions: &'a BTreeMap<String, Expr>) -> Scope<'a> {
    Scope {
        states: &p.states,
        controls: &p.controls,
        disturbances: &p.disturbances,
        parameters: &p.parameters,
        definitions,
        disturbances_allowed: true,
    }
}

/// Names are identifiers, unique, not `pi` or a function; units match them.
fn names(p: &ExpressionPlantConfig) -> Check {
    let groups = [
        ("states", &p.states, &p.state_units),
        ("controls", &p.controls, &p.control_units),
        ("disturbances", &p.disturbances, &p.disturbance_units),
    ];
    let mut seen: BTreeMap<&str, &str> = BTreeMap::new();
    for (group, names, units) in groups {
        let field = format!("plant.{group}");
        if names.is_empty() {
            return invalid(&field, "expected at least one name");
        }
        for name in names.iter() {
            identifier(&field, name)?;
            if let Some(other) = seen.insert(name, group) {
                return invalid(&field, format!("`{name}` is already one of the {other}"));
            }
        }
        if !units.is_empty() && units.len() != names.len() {
            let singular = group.trim_end_matches('s');
            return invalid(
                &format!("plant.{singular}_units"),
                format!(
                    "expected {} units, one per name in `{field}`, got {}",
                    names.len(),
                    units.len()
                ),
            );
        }
    }
    Ok(())
}

/// A name the formulas can use: letters, digits and `_`, not a reserved word.
fn identifier(field: &str, name: &str) -> Check {
    let mut chars = name.chars();
    let valid = chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !valid {
        return invalid(
            field,
            format!(
                "`{name}` is not a name: expected letters, digits and `_`, starting with a letter or `_`"
            ),
        );
    }
    if name == "pi" || Function::named(name).is_some() {
        let what = if name == "pi" {
            "the constant"
        } else {
            "a function"
        };
        return invalid(field, format!("`{name}` is {what}: choose another name"));
    }
    Ok(())
}

/// Parameters are finite and shadow no signal.
fn parameters(p: &ExpressionPlantConfig) -> Check {
    for (name, value) in &p.parameters {
        let field = format!("plant.parameters.{name}");
        identifier(&field, name)?;
        for (group, names) in [
            ("state", &p.states),
            ("control", &p.controls),
            ("disturbance", &p.disturbances),
        ] {
            if names.contains(name) {
                return invalid(
                    &field,
                    format!("the parameter `{name}` shadows the {group} `{name}`: rename one"),
                );
            }
        }
        if !value.is_finite() {
            return invalid(&field, format!("expected a finite number, got {value}"));
        }
    }
    Ok(())
}

/// The definitions parsed, each after those it uses; a cycle is an error.
fn definitions(p: &ExpressionPlantConfig) -> Check<BTreeMap<String, Expr>> {
    let field = |name: &str| format!("plant.definitions.{name}");
    let mut uses = BTreeMap::new();
    for (name, text) in &p.definitions {
        identifier(&field(name), name)?;
        let taken = [&p.states, &p.controls, &p.disturbances]
            .iter()
            .any(|names| names.contains(name))
            || p.parameters.contains_key(name);
        if taken {
            return invalid(
                &field(name),
                format!("`{name}` is already a signal or a parameter: rename the definition"),
            );
        }
        let names = names_in(text).map_err(|e| (field(name), e.describe(text)))?;
        uses.insert(name.as_str(), names);
    }
    let mut done: BTreeMap<String, Expr> = BTreeMap::new();
    for name in p.definitions.keys() {
        define(p, name, &uses, &mut Vec::new(), &mut done)?;
    }
    Ok(done)
}

/// Parse definition `name` after the ones it uses (depth first; `path` is
/// the chain being defined, to name a cycle).
fn define<'a>(
    p: &ExpressionPlantConfig,
    name: &'a str,
    uses: &BTreeMap<&'a str, Vec<String>>,
    path: &mut Vec<&'a str>,
    done: &mut BTreeMap<String, Expr>,
) -> Check {
    if done.contains_key(name) {
        return Ok(());
    }
    let field = format!("plant.definitions.{name}");
    if let Some(start) = path.iter().position(|n| *n == name) {
        let cycle: Vec<&str> = path[start..].iter().copied().chain([name]).collect();
        return invalid(
            &field,
            format!(
                "the definitions use each other in a cycle: {}",
                cycle.join(" -> ")
            ),
        );
    }
    path.push(name);
    for used in &uses[name] {
        if let Some((dependency, _)) = uses.get_key_value(used.as_str()) {
            define(p, dependency, uses, path, done)?;
        }
    }
    path.pop();
    let text = &p.definitions[name];
    let formula = parse(text, &scope(p, done)).map_err(|e| (field, e.describe(text)))?;
    done.insert(name.to_string(), formula);
    Ok(())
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

#[cfg(test)]
mod tests {
    use super::*;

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
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let (states, controls, none) = (names(&["x", "y"]), names(&["u"]), names(&["w"]));
        let (parameters, definitions) = (BTreeMap::new(), BTreeMap::new());
        let scope = Scope {
            states: &states,
            controls: &controls,
            disturbances: &none,
            parameters: &parameters,
            definitions: &definitions,
            disturbances_allowed: true,
        };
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
            let f = parse(text, &scope).unwrap();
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

    /// The structural degree decides linearity.
    #[test]
    fn degrees() {
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let (states, controls, none) = (names(&["x", "y"]), names(&["u"]), names(&["w"]));
        let parameters = BTreeMap::from([("k".to_string(), 2.0)]);
        let definitions = BTreeMap::new();
        let scope = Scope {
            states: &states,
            controls: &controls,
            disturbances: &none,
            parameters: &parameters,
            definitions: &definitions,
            disturbances_allowed: true,
        };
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
            assert_eq!(parse(text, &scope).unwrap().degree(), degree, "{text}");
        }
    }
}
