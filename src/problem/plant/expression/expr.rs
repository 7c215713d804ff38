//! An expression of the states, controls and disturbances, with parameters
//! already replaced by their values and constant parts folded: what the parser
//! produces, what the host evaluates at single points (the checks, the
//! operating point's weights, the linearity test), and what the tape
//! (`tape.rs`) turns into tensor operations (docs/design.md, "Plants of your
//! own: formulas and Rust").

/// A plant signal an expression reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Symbol {
    /// State `i`.
    State(usize),
    /// Control `i`.
    Control(usize),
    /// Disturbance `i`.
    Disturbance(usize),
}

/// The binary operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Binary {
    /// `+`
    Add,
    /// `-`
    Sub,
    /// `*`
    Mul,
    /// `/`
    Div,
    /// `^` (or `**`)
    Pow,
}

/// The functions an expression may call.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Function {
    Sin,
    Cos,
    Tan,
    Asin,
    Acos,
    Atan,
    Atan2,
    Sinh,
    Cosh,
    Tanh,
    Exp,
    Log,
    Sqrt,
    Abs,
    Sign,
    Min,
    Max,
}

impl Function {
    /// Every function with its name and number of arguments.
    pub const ALL: [(Function, &'static str, usize); 17] = [
        (Function::Sin, "sin", 1),
        (Function::Cos, "cos", 1),
        (Function::Tan, "tan", 1),
        (Function::Asin, "asin", 1),
        (Function::Acos, "acos", 1),
        (Function::Atan, "atan", 1),
        (Function::Atan2, "atan2", 2),
        (Function::Sinh, "sinh", 1),
        (Function::Cosh, "cosh", 1),
        (Function::Tanh, "tanh", 1),
        (Function::Exp, "exp", 1),
        (Function::Log, "log", 1),
        (Function::Sqrt, "sqrt", 1),
        (Function::Abs, "abs", 1),
        (Function::Sign, "sign", 1),
        (Function::Min, "min", 2),
        (Function::Max, "max", 2),
    ];

    /// The function called `name`, with its number of arguments.
    pub fn named(name: &str) -> Option<(Function, usize)> {
        Self::ALL
            .iter()
            .find(|(_, n, _)| *n == name)
            .map(|(f, _, arity)| (*f, *arity))
    }

    /// The value at host numbers (`args` has the function's arity).
    pub fn apply(self, args: &[f64]) -> f64 {
        let a = args[0];
        match self {
            Function::Sin => a.sin(),
            Function::Cos => a.cos(),
            Function::Tan => a.tan(),
            Function::Asin => a.asin(),
            Function::Acos => a.acos(),
            Function::Atan => a.atan(),
            Function::Atan2 => a.atan2(args[1]),
            Function::Sinh => a.sinh(),
            Function::Cosh => a.cosh(),
            Function::Tanh => a.tanh(),
            Function::Exp => a.exp(),
            Function::Log => a.ln(),
            Function::Sqrt => a.sqrt(),
            Function::Abs => a.abs(),
            // As burn's `sign`: 0 at 0 (f64::signum gives 1).
            Function::Sign => {
                if a > 0.0 {
                    1.0
                } else if a < 0.0 {
                    -1.0
                } else {
                    a
                }
            }
            Function::Min => a.min(args[1]),
            Function::Max => a.max(args[1]),
        }
    }
}

/// An expression tree. Build it with [`Expr::neg`], [`Expr::binary`] and
/// [`Expr::call`], which fold constant parts into numbers.
#[derive(Debug, Clone, PartialEq)]
pub enum Expr {
    /// A constant.
    Number(f64),
    /// A state, control or disturbance.
    Symbol(Symbol),
    /// `-a`.
    Neg(Box<Expr>),
    /// `a op b`.
    Binary(Binary, Box<Expr>, Box<Expr>),
    /// `f(a, ...)`.
    Call(Function, Vec<Expr>),
}

/// Values of the signals at one point, for host evaluation.
#[derive(Debug, Clone, Copy)]
pub struct Point<'a> {
    /// States.
    pub x: &'a [f64],
    /// Controls.
    pub u: &'a [f64],
    /// Disturbances.
    pub w: &'a [f64],
}

impl Point<'_> {
    fn value(&self, s: Symbol) -> f64 {
        match s {
            Symbol::State(i) => self.x[i],
            Symbol::Control(i) => self.u[i],
            Symbol::Disturbance(i) => self.w[i],
        }
    }
}

use Expr::Number;

impl Expr {
    /// `-a`, folded.
    pub fn neg(a: Expr) -> Expr {
        match a {
            Number(v) => Number(-v),
            Expr::Neg(inner) => *inner,
            a => Expr::Neg(Box::new(a)),
        }
    }

    /// `a op b`, folded: constants computed, and the identities that are
    /// exact in floating point (`a + 0`, `a * 1`, `a / 1`, `a ^ 1`) dropped.
    pub fn binary(op: Binary, a: Expr, b: Expr) -> Expr {
        match (op, &a, &b) {
            (_, Number(x), Number(y)) => Number(op.apply(*x, *y)),
            (Binary::Add, Number(z), _) if *z == 0.0 => b,
            (Binary::Add | Binary::Sub, _, Number(z)) if *z == 0.0 => a,
            (Binary::Sub, Number(z), _) if *z == 0.0 => Expr::neg(b),
            (Binary::Mul, Number(one), _) if *one == 1.0 => b,
            (Binary::Mul | Binary::Div | Binary::Pow, _, Number(one)) if *one == 1.0 => a,
            _ => Expr::Binary(op, Box::new(a), Box::new(b)),
        }
    }

    /// `f(args)`, folded when every argument is a constant.
    pub fn call(f: Function, args: Vec<Expr>) -> Expr {
        let numbers: Option<Vec<f64>> = args
            .iter()
            .map(|a| match a {
                Number(v) => Some(*v),
                _ => None,
            })
            .collect();
        match numbers {
            Some(values) => Number(f.apply(&values)),
            None => Expr::Call(f, args),
        }
    }

    /// The value at a point, in f64 on the host (load-time checks only).
    pub fn at(&self, p: &Point) -> f64 {
        match self {
            Number(v) => *v,
            Expr::Symbol(s) => p.value(*s),
            Expr::Neg(a) => -a.at(p),
            Expr::Binary(op, a, b) => op.apply(a.at(p), b.at(p)),
            Expr::Call(f, args) => f.apply(&args.iter().map(|a| a.at(p)).collect::<Vec<_>>()),
        }
    }

    /// Whether it reads a disturbance anywhere.
    pub fn reads_disturbance(&self) -> bool {
        match self {
            Number(_) => false,
            Expr::Symbol(s) => matches!(s, Symbol::Disturbance(_)),
            Expr::Neg(a) => a.reads_disturbance(),
            Expr::Binary(_, a, b) => a.reads_disturbance() || b.reads_disturbance(),
            Expr::Call(_, args) => args.iter().any(Expr::reads_disturbance),
        }
    }

    /// Its degree as a polynomial in the signals, `None` where it is not one
    /// (a function of a signal, a division by one, a non-integer power).
    pub fn degree(&self) -> Option<u32> {
        match self {
            Number(_) => Some(0),
            Expr::Symbol(_) => Some(1),
            Expr::Neg(a) => a.degree(),
            Expr::Binary(Binary::Add | Binary::Sub, a, b) => Some(a.degree()?.max(b.degree()?)),
            Expr::Binary(Binary::Mul, a, b) => Some(a.degree()? + b.degree()?),
            Expr::Binary(Binary::Div, a, b) if matches!(**b, Number(_)) => a.degree(),
            Expr::Binary(Binary::Pow, a, b) => match **b {
                Number(k) if k.fract() == 0.0 && (0.0..=64.0).contains(&k) => {
                    Some(a.degree()? * k as u32)
                }
                _ => None,
            },
            Expr::Binary(..) | Expr::Call(..) => None,
        }
    }

    /// Its degree as a polynomial in the signals `inputs` selects, every
    /// other part a coefficient (a function of the states is degree 0);
    /// `None` where it is not one (a function of an input, a division by
    /// one, a non-integer power of one).
    pub fn degree_in(&self, inputs: &impl Fn(Symbol) -> bool) -> Option<u32> {
        match self {
            Number(_) => Some(0),
            Expr::Symbol(s) => Some(u32::from(inputs(*s))),
            Expr::Neg(a) => a.degree_in(inputs),
            Expr::Binary(Binary::Add | Binary::Sub, a, b) => {
                Some(a.degree_in(inputs)?.max(b.degree_in(inputs)?))
            }
            Expr::Binary(Binary::Mul, a, b) => Some(a.degree_in(inputs)? + b.degree_in(inputs)?),
            Expr::Binary(Binary::Div, a, b) if b.degree_in(inputs)? == 0 => a.degree_in(inputs),
            Expr::Binary(Binary::Pow, a, b) => match (a.degree_in(inputs)?, &**b) {
                (0, b) if b.degree_in(inputs)? == 0 => Some(0),
                (d, Number(k)) if k.fract() == 0.0 && (0.0..=64.0).contains(k) => {
                    Some(d * *k as u32)
                }
                _ => None,
            },
            Expr::Binary(..) => None,
            Expr::Call(_, args) => {
                for a in args {
                    if a.degree_in(inputs)? != 0 {
                        return None;
                    }
                }
                Some(0)
            }
        }
    }

    /// `d self / d s`, symbolically (folded as it is built).
    pub fn derivative(&self, s: Symbol) -> Expr {
        use Binary::{Add, Div, Mul, Pow, Sub};
        let bin = Expr::binary;
        match self {
            Number(_) => Number(0.0),
            Expr::Symbol(t) => Number(if *t == s { 1.0 } else { 0.0 }),
            Expr::Neg(a) => Expr::neg(a.derivative(s)),
            Expr::Binary(op, a, b) => {
                let (da, db) = (a.derivative(s), b.derivative(s));
                let (a, b) = (a.as_ref().clone(), b.as_ref().clone());
                match op {
                    Add | Sub => bin(*op, da, db),
                    Mul => bin(Add, times(da, b.clone()), times(a, db)),
                    // (a/b)' = a'/b - a b' / b^2
                    Div => bin(
                        Sub,
                        over(da, b.clone()),
                        over(times(a, db), times(b.clone(), b)),
                    ),
                    Pow => match b {
                        // (a^k)' = k a^(k-1) a'
                        Number(k) => times(times(Number(k), bin(Pow, a, Number(k - 1.0))), da),
                        // (a^b)' = a^b (b' ln a + b a' / a)
                        b => times(
                            bin(Pow, a.clone(), b.clone()),
                            bin(
                                Add,
                                times(db, Expr::call(Function::Log, vec![a.clone()])),
                                over(times(b, da), a),
                            ),
                        ),
                    },
                }
            }
            Expr::Call(f, args) => call_derivative(*f, args, s),
        }
    }
}

/// `a * b`, with products by zero dropped (symbolic derivatives only).
fn times(a: Expr, b: Expr) -> Expr {
    match (&a, &b) {
        (Number(z), _) | (_, Number(z)) if *z == 0.0 => Number(0.0),
        _ => Expr::binary(Binary::Mul, a, b),
    }
}

/// `a / b`, with a zero numerator dropped.
fn over(a: Expr, b: Expr) -> Expr {
    match a {
        Number(0.0) => Number(0.0),
        a => Expr::binary(Binary::Div, a, b),
    }
}

/// The chain rule through a function.
fn call_derivative(f: Function, args: &[Expr], s: Symbol) -> Expr {
    use Binary::{Add, Div, Pow, Sub};
    let a = args[0].clone();
    let da = a.derivative(s);
    let one = || Number(1.0);
    let square = |e: Expr| Expr::binary(Pow, e, Number(2.0));
    let call = |f, e: Expr| Expr::call(f, vec![e]);
    let outer = match f {
        Function::Sin => call(Function::Cos, a),
        Function::Cos => Expr::neg(call(Function::Sin, a)),
        Function::Tan => Expr::binary(Div, one(), square(call(Function::Cos, a))),
        Function::Asin | Function::Acos => {
            let d = Expr::binary(
                Div,
                one(),
                call(Function::Sqrt, Expr::binary(Sub, one(), square(a))),
            );
            if f == Function::Asin { d } else { Expr::neg(d) }
        }
        Function::Atan => Expr::binary(Div, one(), Expr::binary(Add, one(), square(a))),
        Function::Sinh => call(Function::Cosh, a),
        Function::Cosh => call(Function::Sinh, a),
        Function::Tanh => Expr::binary(Sub, one(), square(call(Function::Tanh, a))),
        Function::Exp => call(Function::Exp, a),
        Function::Log => Expr::binary(Div, one(), a),
        Function::Sqrt => Expr::binary(Div, Number(0.5), call(Function::Sqrt, a)),
        Function::Abs => call(Function::Sign, a),
        Function::Sign => Number(0.0),
        Function::Atan2 => {
            // atan2(y, x)' = (x y' - y x') / (x^2 + y^2)
            let (y, x) = (a, args[1].clone());
            let (dy, dx) = (da, x.derivative(s));
            return over(
                Expr::binary(Sub, times(x.clone(), dy), times(y.clone(), dx)),
                Expr::binary(Add, square(x), square(y)),
            );
        }
        Function::Min | Function::Max => {
            // min(a, b) = (a + b - |a - b|) / 2, max with `+ |a - b|`.
            let b = args[1].clone();
            let db = b.derivative(s);
            let sign = call(Function::Sign, Expr::binary(Sub, a, b));
            let kink = times(sign, Expr::binary(Sub, da.clone(), db.clone()));
            let op = if f == Function::Min { Sub } else { Add };
            return times(
                Number(0.5),
                Expr::binary(op, Expr::binary(Add, da, db), kink),
            );
        }
    };
    times(outer, da)
}

impl Binary {
    /// The operator on host numbers.
    pub fn apply(self, a: f64, b: f64) -> f64 {
        match self {
            Binary::Add => a + b,
            Binary::Sub => a - b,
            Binary::Mul => a * b,
            Binary::Div => a / b,
            Binary::Pow => a.powf(b),
        }
    }
}
