//! Expressions as burn tensor operations on a batch. The plant's formulas are
//! interned into one tape when the plant is built, so a subexpression that
//! appears twice (in two dynamics, or in the dynamics and the cost) is one
//! node and is computed once per call; each call then walks the tape once,
//! each node a whole-batch tensor operation that autodiff records like any
//! other (docs/design.md, "Plants of your own: formulas and Rust").

use std::collections::HashMap;

use burn::tensor::Tensor;

use super::expr::{Binary, Expr, Function, Symbol};

/// A node of the tape; children are earlier nodes' indices, constants their bits.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
enum Node {
    Number(u64),
    Symbol(Symbol),
    Neg(usize),
    Binary(Binary, usize, usize),
    Call(Function, Vec<usize>),
}

/// Interned expressions.
#[derive(Debug, Clone, Default)]
pub struct Tape {
    nodes: Vec<Node>,
    index: HashMap<Node, usize>,
}

/// A node's value in one call: a constant stays a host number (it becomes a
/// scalar operand), everything else is an `[N, 1]` tensor.
// One per tape node and call, so the tensor's size is no cost worth a box.
#[allow(clippy::large_enum_variant)]
#[derive(Clone)]
enum Value {
    Number(f64),
    Tensor(Tensor<2>),
}

/// A node as another evaluator reads it (the ONNX export, `src/io/onnx/`):
/// children are indices of earlier nodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step<'a> {
    /// A constant.
    Number(f64),
    /// A state, control or disturbance.
    Symbol(Symbol),
    /// `-a`.
    Neg(usize),
    /// `a op b`.
    Binary(Binary, usize, usize),
    /// `f(args)`.
    Call(Function, &'a [usize]),
}

/// The batch a call evaluates on.
pub struct Batch {
    /// States `[N, n]`.
    pub x: Tensor<2>,
    /// Controls `[N, m]`.
    pub u: Tensor<2>,
    /// Disturbances `[N, q]`.
    pub w: Tensor<2>,
}

impl Tape {
    /// Add an expression; its root's index.
    pub fn push(&mut self, e: &Expr) -> usize {
        let node = match e {
            Expr::Number(v) => Node::Number(v.to_bits()),
            Expr::Symbol(s) => Node::Symbol(*s),
            Expr::Neg(a) => Node::Neg(self.push(a)),
            Expr::Binary(op, a, b) => Node::Binary(*op, self.push(a), self.push(b)),
            Expr::Call(f, args) => Node::Call(*f, args.iter().map(|a| self.push(a)).collect()),
        };
        if let Some(&i) = self.index.get(&node) {
            return i;
        }
        self.nodes.push(node.clone());
        self.index.insert(node, self.nodes.len() - 1);
        self.nodes.len() - 1
    }

    /// The nodes in order, each after its children.
    pub fn steps(&self) -> impl Iterator<Item = Step<'_>> {
        self.nodes.iter().map(|node| match node {
            Node::Number(bits) => Step::Number(f64::from_bits(*bits)),
            Node::Symbol(s) => Step::Symbol(*s),
            Node::Neg(a) => Step::Neg(*a),
            Node::Binary(op, a, b) => Step::Binary(*op, *a, *b),
            Node::Call(f, args) => Step::Call(*f, args),
        })
    }

    /// The `[N, 1]` values of `roots` on a batch, each shared node computed once.
    pub fn evaluate(&self, roots: &[usize], batch: &Batch) -> Vec<Tensor<2>> {
        let mut values: Vec<Option<Value>> = vec![None; self.nodes.len()];
        roots
            .iter()
            .map(|&root| match self.value(root, batch, &mut values) {
                Value::Tensor(t) => t,
                // A constant formula (say `xdot = 0`): a column of it.
                Value::Number(c) => {
                    let x = &batch.x;
                    Tensor::full([x.dims()[0], 1], c, (&x.device(), x.dtype()))
                }
            })
            .collect()
    }

    fn value(&self, i: usize, batch: &Batch, values: &mut [Option<Value>]) -> Value {
        if let Some(v) = &values[i] {
            return v.clone();
        }
        let mut child = |j: usize| self.value(j, batch, values);
        let v = match &self.nodes[i] {
            Node::Number(bits) => Value::Number(f64::from_bits(*bits)),
            Node::Symbol(s) => Value::Tensor(column(batch, *s)),
            Node::Neg(a) => match child(*a) {
                Value::Tensor(t) => Value::Tensor(t.neg()),
                Value::Number(_) => unreachable!("the parser folds constant negations"),
            },
            Node::Binary(op, a, b) => {
                let (a, b) = (child(*a), child(*b));
                Value::Tensor(binary(*op, a, b))
            }
            Node::Call(f, args) => {
                let args: Vec<Value> = args.iter().map(|&j| child(j)).collect();
                Value::Tensor(call(*f, args))
            }
        };
        values[i] = Some(v.clone());
        v
    }
}

/// Column `i` of the batch's states, controls or disturbances, `[N, 1]`.
fn column(batch: &Batch, s: Symbol) -> Tensor<2> {
    let (t, i) = match s {
        Symbol::State(i) => (&batch.x, i),
        Symbol::Control(i) => (&batch.u, i),
        Symbol::Disturbance(i) => (&batch.w, i),
    };
    t.clone().narrow(1, i, 1)
}

/// `a op b` where at least one side is a tensor (the parser folded the rest).
/// A constant side is a scalar operand; divisions by a constant are products
/// with its reciprocal (burn's backward of a division by a scalar rounds the
/// reciprocal to f32, even in f64).
fn binary(op: Binary, a: Value, b: Value) -> Tensor<2> {
    use Value::{Number as N, Tensor as T};
    match (op, a, b) {
        (Binary::Add, T(a), T(b)) => a + b,
        (Binary::Add, T(t), N(c)) | (Binary::Add, N(c), T(t)) => t + c,
        (Binary::Sub, T(a), T(b)) => a - b,
        (Binary::Sub, T(t), N(c)) => t - c,
        (Binary::Sub, N(c), T(t)) => t.neg() + c,
        (Binary::Mul, T(a), T(b)) => a * b,
        (Binary::Mul, T(t), N(c)) | (Binary::Mul, N(c), T(t)) => t * c,
        (Binary::Div, T(a), T(b)) => a / b,
        (Binary::Div, T(t), N(c)) => t * (1.0 / c),
        (Binary::Div, N(c), T(t)) => t.recip() * c,
        (Binary::Pow, T(a), T(b)) => a.powf(b),
        (Binary::Pow, T(t), N(k)) => power(t, k),
        // c^t = exp(t ln c); the plant's check refuses c <= 0.
        (Binary::Pow, N(c), T(t)) => (t * c.ln()).exp(),
        (_, N(_), N(_)) => unreachable!("the parser folds constant operations"),
    }
}

/// `|k|` where `t^k` is computed by products (an integer exponent up to 16
/// in magnitude, then a reciprocal for a negative one), `None` where by
/// `powf`; the ONNX export follows the same choice.
pub fn product_power(k: f64) -> Option<u32> {
    (k.fract() == 0.0 && k.abs() <= 16.0).then_some(k.abs() as u32)
}

/// `t^k` for a constant `k`: small integer powers by products (exact, and
/// defined for negative bases), others by `powf`.
fn power(t: Tensor<2>, k: f64) -> Tensor<2> {
    let Some(n) = product_power(k) else {
        return t.powf_scalar(k);
    };
    let positive = match n {
        0 => t.ones_like(),
        2 => t.square(),
        _ => {
            // Square-and-multiply.
            let (mut result, mut base, mut e) = (None::<Tensor<2>>, t, n);
            while e > 0 {
                if e & 1 == 1 {
                    result = Some(match result {
                        Some(r) => r * base.clone(),
                        None => base.clone(),
                    });
                }
                e >>= 1;
                if e > 0 {
                    base = base.square();
                }
            }
            result.expect("n >= 1")
        }
    };
    if k < 0.0 { positive.recip() } else { positive }
}

/// `f(args)` where at least one argument is a tensor.
fn call(f: Function, args: Vec<Value>) -> Tensor<2> {
    let mut args = args.into_iter();
    let first = args.next().expect("every function takes an argument");
    let second = args.next();
    if let (Value::Tensor(t), None) = (&first, &second) {
        let t = t.clone();
        return match f {
            Function::Sin => t.sin(),
            Function::Cos => t.cos(),
            Function::Tan => t.tan(),
            Function::Asin => t.asin(),
            Function::Acos => t.acos(),
            Function::Atan => t.atan(),
            Function::Sinh => t.sinh(),
            Function::Cosh => t.cosh(),
            Function::Tanh => t.tanh(),
            Function::Exp => t.exp(),
            Function::Log => t.log(),
            Function::Sqrt => t.sqrt(),
            Function::Abs => t.abs(),
            Function::Sign => t.sign(),
            Function::Atan2 | Function::Min | Function::Max => {
                unreachable!("two-argument functions have two arguments")
            }
        };
    }
    let second = second.expect("the parser checks each function's arity");
    // A constant argument of a two-argument function, as a full column.
    let full = |v: Value, like: &Tensor<2>| match v {
        Value::Tensor(t) => t,
        Value::Number(c) => like.full_like(c),
    };
    match (f, first, second) {
        (Function::Min, Value::Tensor(t), Value::Number(c))
        | (Function::Min, Value::Number(c), Value::Tensor(t)) => t.clamp_max(c),
        (Function::Max, Value::Tensor(t), Value::Number(c))
        | (Function::Max, Value::Number(c), Value::Tensor(t)) => t.clamp_min(c),
        (Function::Min, Value::Tensor(a), Value::Tensor(b)) => a.min_pair(b),
        (Function::Max, Value::Tensor(a), Value::Tensor(b)) => a.max_pair(b),
        (Function::Atan2, y, x) => {
            let like = match (&y, &x) {
                (Value::Tensor(t), _) | (_, Value::Tensor(t)) => t.clone(),
                _ => unreachable!("the parser folds constant calls"),
            };
            full(y, &like).atan2(full(x, &like))
        }
        _ => unreachable!("one-argument functions were handled above"),
    }
}
