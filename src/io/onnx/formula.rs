//! A formula tape (`src/problem/plant/expression/tape.rs`) as ONNX nodes, with the
//! tape's own choices so that the model rounds as the library does: a
//! constant stays a scalar operand, a division by a constant is a product
//! with its reciprocal, a small integer power is products, `c^t` is
//! `exp(t ln c)`, and `atan2`, which ONNX lacks, is `atan(y / x)` moved by
//! `pi` into the half plane `x < 0`.

use crate::problem::plant::{Binary, Function, Step, Symbol, Tape, product_power};

use super::graph::Graph;

/// A node's value: a constant (a scalar operand, as on the tape) or a
/// `[batch, 1]` column of the graph.
#[derive(Debug, Clone, PartialEq)]
pub enum Column {
    /// A constant.
    Number(f64),
    /// A named `[batch, 1]` value.
    Tensor(String),
}

impl Column {
    /// The value as a graph input: a constant becomes a scalar initializer.
    pub fn name(&self, g: &mut Graph) -> String {
        match self {
            Column::Number(c) => g.scalar(*c),
            Column::Tensor(t) => t.clone(),
        }
    }

    /// A `[batch, 1]` column, the batch that of `x`.
    pub fn full(&self, g: &mut Graph, x: &str) -> String {
        match self {
            Column::Number(c) => g.full_column(x, *c),
            Column::Tensor(t) => t.clone(),
        }
    }
}

/// The values of `roots` of `tape` on the states `x` `[batch, n]`; the
/// tape reads states only (a control law's, or the input directions of a
/// plant affine in its inputs).
pub fn lower(g: &mut Graph, tape: &Tape, roots: &[usize], x: &str) -> Vec<Column> {
    let steps: Vec<Step> = tape.steps().collect();
    let mut values: Vec<Option<Column>> = vec![None; steps.len()];
    roots
        .iter()
        .map(|&root| value(g, &steps, root, x, &mut values))
        .collect()
}

fn value(
    g: &mut Graph,
    steps: &[Step],
    i: usize,
    x: &str,
    values: &mut [Option<Column>],
) -> Column {
    if let Some(v) = &values[i] {
        return v.clone();
    }
    let v = match steps[i] {
        Step::Number(c) => Column::Number(c),
        Step::Symbol(Symbol::State(k)) => Column::Tensor(g.column(x, k)),
        Step::Symbol(s) => unreachable!("a law's formulas read states only, got {s:?}"),
        Step::Neg(a) => match value(g, steps, a, x, values) {
            Column::Number(c) => Column::Number(-c),
            Column::Tensor(t) => Column::Tensor(g.unary("Neg", &t)),
        },
        Step::Binary(op, a, b) => {
            let a = value(g, steps, a, x, values);
            let b = value(g, steps, b, x, values);
            binary(g, op, a, b)
        }
        Step::Call(f, args) => {
            let args: Vec<Column> = args
                .iter()
                .map(|&j| value(g, steps, j, x, values))
                .collect();
            call(g, f, args)
        }
    };
    values[i] = Some(v.clone());
    v
}

fn binary(g: &mut Graph, op: Binary, a: Column, b: Column) -> Column {
    use Column::{Number as N, Tensor as T};
    let t = match (op, a, b) {
        // Only after `t^0`, which is 1 for any `t`.
        (op, N(a), N(b)) => return N(op.apply(a, b)),
        (Binary::Add, T(a), T(b)) => g.add(&a, &b),
        (Binary::Add, T(t), N(c)) | (Binary::Add, N(c), T(t)) => g.add_scalar(&t, c),
        (Binary::Sub, T(a), T(b)) => g.sub(&a, &b),
        (Binary::Sub, T(t), N(c)) => {
            let c = g.scalar(c);
            g.sub(&t, &c)
        }
        (Binary::Sub, N(c), T(t)) => {
            let negative = g.unary("Neg", &t);
            g.add_scalar(&negative, c)
        }
        (Binary::Mul, T(a), T(b)) => g.mul(&a, &b),
        (Binary::Mul, T(t), N(c)) | (Binary::Mul, N(c), T(t)) => g.mul_scalar(&t, c),
        (Binary::Div, T(a), T(b)) => g.div(&a, &b),
        (Binary::Div, T(t), N(c)) => g.mul_scalar(&t, 1.0 / c),
        (Binary::Div, N(c), T(t)) => {
            let reciprocal = g.unary("Reciprocal", &t);
            g.mul_scalar(&reciprocal, c)
        }
        (Binary::Pow, T(a), T(b)) => g.op("Pow", &[&a, &b]),
        (Binary::Pow, T(t), N(k)) => return power(g, &t, k),
        (Binary::Pow, N(c), T(t)) => {
            let exponent = g.mul_scalar(&t, c.ln());
            g.unary("Exp", &exponent)
        }
    };
    T(t)
}

/// `t^k` as the tape computes it: by products where [`product_power`]
/// says so (square-and-multiply), else ONNX's `Pow`.
fn power(g: &mut Graph, t: &str, k: f64) -> Column {
    let Some(n) = product_power(k) else {
        let k = g.scalar(k);
        return Column::Tensor(g.op("Pow", &[t, &k]));
    };
    let positive = match n {
        0 => return Column::Number(1.0),
        2 => g.mul(t, t),
        _ => {
            let (mut result, mut base, mut e) = (None::<String>, t.to_string(), n);
            while e > 0 {
                if e & 1 == 1 {
                    result = Some(match result {
                        Some(r) => g.mul(&r, &base),
                        None => base.clone(),
                    });
                }
                e >>= 1;
                if e > 0 {
                    base = g.mul(&base, &base);
                }
            }
            result.expect("n >= 1")
        }
    };
    Column::Tensor(if k < 0.0 {
        g.unary("Reciprocal", &positive)
    } else {
        positive
    })
}

/// The ONNX operator of a one-argument function.
fn unary_op(f: Function) -> &'static str {
    match f {
        Function::Sin => "Sin",
        Function::Cos => "Cos",
        Function::Tan => "Tan",
        Function::Asin => "Asin",
        Function::Acos => "Acos",
        Function::Atan => "Atan",
        Function::Sinh => "Sinh",
        Function::Cosh => "Cosh",
        Function::Tanh => "Tanh",
        Function::Exp => "Exp",
        Function::Log => "Log",
        Function::Sqrt => "Sqrt",
        Function::Abs => "Abs",
        Function::Sign => "Sign",
        Function::Atan2 | Function::Min | Function::Max => {
            unreachable!("two-argument functions have two arguments")
        }
    }
}

fn call(g: &mut Graph, f: Function, args: Vec<Column>) -> Column {
    if let Some(numbers) = args
        .iter()
        .map(|a| match a {
            Column::Number(c) => Some(*c),
            Column::Tensor(_) => None,
        })
        .collect::<Option<Vec<f64>>>()
    {
        return Column::Number(f.apply(&numbers));
    }
    let t = match (f, args.as_slice()) {
        (Function::Min, [a, b]) | (Function::Max, [a, b]) => {
            let (a, b) = (a.name(g), b.name(g));
            g.op(if f == Function::Min { "Min" } else { "Max" }, &[&a, &b])
        }
        (Function::Atan2, [y, x]) => {
            let (y, x) = (y.name(g), x.name(g));
            atan2(g, &y, &x)
        }
        (f, [Column::Tensor(t)]) => g.unary(unary_op(f), t),
        _ => unreachable!("the parser checks each function's arity"),
    };
    Column::Tensor(t)
}

/// `atan2(y, x)`: `atan(y / x)`, plus `pi` (`y >= 0`) or minus `pi` (`y <
/// 0`) where `x < 0`, and 0 where both are 0 (burn's and libm's value).
fn atan2(g: &mut Graph, y: &str, x: &str) -> String {
    let ratio = g.div(y, x);
    let base = g.unary("Atan", &ratio);
    let zero = g.scalar(0.0);
    let left = g.op("Less", &[x, &zero]);
    let lower = g.op("Less", &[y, &zero]);
    let (pi, minus_pi) = (
        g.scalar(std::f64::consts::PI),
        g.scalar(-std::f64::consts::PI),
    );
    let turn = g.op("Where", &[&lower, &minus_pi, &pi]);
    let shift = g.op("Where", &[&left, &turn, &zero]);
    let angle = g.add(&base, &shift);
    let (x_zero, y_zero) = (g.op("Equal", &[x, &zero]), g.op("Equal", &[y, &zero]));
    let origin = g.op("And", &[&x_zero, &y_zero]);
    g.op("Where", &[&origin, &zero, &angle])
}
