//! The approximators as ONNX graphs: a linear policy, the quadratic value,
//! the MLP (its mirror, head and scale folded in) and the Riccati prior
//! `V = q g(s)`, each written with the operations and in the order the
//! library evaluates them (`src/approximator/`), so the model rounds as
//! `tpi act` does; and `dV/dx` by the MLP's reverse pass written out as
//! nodes, for the greedy law.

use crate::approximator::{
    Activation, Algebra, Constants, Head, Mlp, Policy, PriorForm, SELU_ALPHA, SELU_LAMBDA, Slope,
    Value,
};
use crate::foundation::compute::to_vec;

use super::graph::{Arithmetic, Attribute, Graph};

/// An MLP's constants on the graph.
pub struct Network {
    /// `(W, b, W')` per layer; `W'` for the reverse pass.
    layers: Vec<(String, String, String)>,
    activation: Activation,
    head: Head,
    /// The per-output scale, `[k]`.
    scale: String,
    /// The mirror's `(R, S)`, `[n]` and `[k]`.
    mirror: Option<(String, String)>,
    /// The anchor's `x_e` `[1, n]`, `M` `[n, k]` and `o` `[k]` at these
    /// weights: the head's input is `z + (x - x_e) M + o` (policies only).
    anchor: Option<(String, String, String)>,
}

/// A layer's pre-activation and output, what the reverse pass reads.
struct Kept {
    z: String,
    a: String,
}

impl Network {
    /// `mlp`'s weights as initializers named after `role`.
    pub fn new(g: &mut Graph, role: &str, mlp: &Mlp) -> Self {
        let (layers, scale, activation, head) = mlp.values();
        let layers = layers
            .iter()
            .enumerate()
            .map(|(i, l)| {
                let (rows, cols) = (l.inputs, l.outputs);
                let transposed: Vec<f64> = (0..cols * rows)
                    .map(|k| l.weight[(k % rows) * cols + k / rows])
                    .collect();
                (
                    g.constant(
                        &format!("{role}.layers.{i}.weight"),
                        &l.weight,
                        &[rows, cols],
                    ),
                    g.constant(&format!("{role}.layers.{i}.bias"), &l.bias, &[cols]),
                    g.constant(
                        &format!("{role}.layers.{i}.weight_t"),
                        &transposed,
                        &[cols, rows],
                    ),
                )
            })
            .collect();
        let mirror = mlp.mirror().map(|m| {
            let (r, s) = m.signs();
            (
                g.constant(&format!("{role}.mirror.inputs"), &r, &[r.len()]),
                g.constant(&format!("{role}.mirror.outputs"), &s, &[s.len()]),
            )
        });
        let anchor = mlp.anchor().zip(mlp.anchor_terms()).map(|(a, (m, o))| {
            let (n, k) = (a.state.len(), o.len());
            (
                g.constant(&format!("{role}.anchor.state"), &a.state, &[1, n]),
                g.constant(&format!("{role}.anchor.linear"), &m, &[n, k]),
                g.constant(&format!("{role}.anchor.offset"), &o, &[k]),
            )
        });
        Self {
            scale: g.constant(&format!("{role}.scale"), &scale, &[scale.len()]),
            layers,
            activation,
            head,
            mirror,
            anchor,
        }
    }

    /// The last layer's output `z(x)` without the mirror, with what the
    /// reverse pass reads.
    fn raw_pre_head(&self, g: &mut Graph, x: &str) -> (String, Vec<Kept>) {
        let (last, hidden) = self.layers.split_last().expect("at least one layer");
        let mut h = x.to_string();
        let mut kept = Vec::with_capacity(hidden.len());
        for (w, b, _) in hidden {
            let product = g.matmul(&h, w);
            let z = g.add(&product, b);
            let a = match self.activation {
                Activation::Selu => selu(g, &z),
                Activation::Tanh => g.unary("Tanh", &z),
            };
            h = a.clone();
            kept.push(Kept { z, a });
        }
        let product = g.matmul(&h, &last.0);
        (g.add(&product, &last.1), kept)
    }

    /// `x R` for the mirrored pass.
    fn mirrored(&self, g: &mut Graph, x: &str) -> Option<String> {
        self.mirror.as_ref().map(|(r, _)| g.mul(x, r))
    }

    /// `(z_top + S z_bottom) / 2`.
    fn symmetrise(&self, g: &mut Graph, top: &str, bottom: &str) -> String {
        let (_, s) = self.mirror.as_ref().expect("a mirror");
        let flipped = g.mul(bottom, s);
        let sum = g.add(top, &flipped);
        g.mul_scalar(&sum, 0.5)
    }

    /// The head's input `z` (symmetrised with a mirror: two passes over the
    /// same weights, `x` and `x R`, as the library's one pass over `[x; Rx]`).
    fn pre_head(&self, g: &mut Graph, x: &str) -> String {
        let (z, _) = self.raw_pre_head(g, x);
        let z = match self.mirrored(g, x) {
            Some(rx) => {
                let (zr, _) = self.raw_pre_head(g, &rx);
                self.symmetrise(g, &z, &zr)
            }
            None => z,
        };
        match &self.anchor {
            Some((state, linear, offset)) => {
                let e = g.sub(x, state);
                let term = g.matmul(&e, linear);
                let sum = g.add(&z, &term);
                g.add(&sum, offset)
            }
            None => z,
        }
    }

    /// `head(z)`; softplus as `relu(z) + log(1 + exp(-|z|))`, finite for any `z`.
    fn head_value(&self, g: &mut Graph, z: &str) -> String {
        match self.head {
            Head::Softplus => {
                let positive = g.unary("Relu", z);
                let magnitude = g.unary("Abs", z);
                let negative = g.unary("Neg", &magnitude);
                let e = g.unary("Exp", &negative);
                let one_plus = g.add_scalar(&e, 1.0);
                let tail = g.unary("Log", &one_plus);
                g.add(&positive, &tail)
            }
            Head::Tanh => g.unary("Tanh", z),
            Head::Linear => z.to_string(),
        }
    }

    /// `scale head'(z)`, `[batch, k]`.
    fn output_slope(&self, g: &mut Graph, z: &str) -> String {
        let slope = match self.head {
            Head::Softplus => {
                let half = g.mul_scalar(z, 0.5);
                let t = g.unary("Tanh", &half);
                let scaled = g.mul_scalar(&t, 0.5);
                g.add_scalar(&scaled, 0.5)
            }
            Head::Tanh => {
                let t = g.unary("Tanh", z);
                let square = g.mul(&t, &t);
                let one = g.scalar(1.0);
                g.sub(&one, &square)
            }
            // Ones of z's shape (z * 0 + 1), so the seed has the batch's rows.
            Head::Linear => {
                let zero = g.mul_scalar(z, 0.0);
                g.add_scalar(&zero, 1.0)
            }
        };
        g.mul(&slope, &self.scale)
    }

    /// `y = scale head(z(x))`.
    pub fn forward(&self, g: &mut Graph, x: &str) -> String {
        let z = self.pre_head(g, x);
        let y = self.head_value(g, &z);
        g.mul(&y, &self.scale)
    }

    /// `s'(z)` of a hidden layer from its `z` and `a = s(z)`: SELU's
    /// `lambda` for `z > 0`, else `a + lambda alpha`; tanh's `1 - a^2`.
    fn activation_slope(&self, g: &mut Graph, kept: &Kept) -> String {
        match self.activation {
            Activation::Selu => {
                let zero = g.scalar(0.0);
                let positive = g.op("Greater", &[&kept.z, &zero]);
                let lambda = g.scalar(SELU_LAMBDA);
                let negative = g.add_scalar(&kept.a, SELU_LAMBDA * SELU_ALPHA);
                g.op("Where", &[&positive, &lambda, &negative])
            }
            Activation::Tanh => {
                let square = g.mul(&kept.a, &kept.a);
                let one = g.scalar(1.0);
                g.sub(&one, &square)
            }
        }
    }

    /// The reverse pass from a seed at the last layer's output:
    /// `(... (seed W_L') * s'(z) ...) W_1'`.
    fn reverse(&self, g: &mut Graph, kept: &[Kept], seed: &str) -> String {
        let (last, hidden) = self.layers.split_last().expect("at least one layer");
        let mut grad = g.matmul(seed, &last.2);
        for ((_, _, wt), values) in hidden.iter().zip(kept).rev() {
            let slope = self.activation_slope(g, values);
            let scaled = g.mul(&grad, &slope);
            grad = g.matmul(&scaled, wt);
        }
        grad
    }

    /// `y(x)` and `dy/dx` `[batch, n]` of a scalar network (the library's
    /// `value_and_input_gradient`; a value, so never anchored): with a mirror the seed `scale head'(z) / 2`
    /// goes back through both passes, and `dy/dx = g(x) + g(Rx) R`.
    pub fn value_and_gradient(&self, g: &mut Graph, x: &str) -> (String, String) {
        let (z, kept) = self.raw_pre_head(g, x);
        let Some(rx) = self.mirrored(g, x) else {
            let y = self.head_value(g, &z);
            let y = g.mul(&y, &self.scale);
            let slope = self.output_slope(g, &z);
            let grad = self.reverse(g, &kept, &slope);
            return (y, grad);
        };
        let (zr, kept_r) = self.raw_pre_head(g, &rx);
        let symmetric = self.symmetrise(g, &z, &zr);
        let y = self.head_value(g, &symmetric);
        let y = g.mul(&y, &self.scale);
        let slope = self.output_slope(g, &symmetric);
        let half = g.mul_scalar(&slope, 0.5);
        let (r, s) = self.mirror.clone().expect("a mirror");
        let half_flipped = g.mul(&half, &s);
        let top = self.reverse(g, &kept, &half);
        let bottom = self.reverse(g, &kept_r, &half_flipped);
        let bottom = g.mul(&bottom, &r);
        (y, g.add(&top, &bottom))
    }
}

/// SELU: the `Selu` operator in float32; in float64, which onnxruntime's
/// `Selu` does not take, `lambda where(z > 0, z, alpha (exp(z) - 1))`.
fn selu(g: &mut Graph, z: &str) -> String {
    match g.arithmetic() {
        Arithmetic::Single => g.node(
            "Selu",
            &[z],
            &[
                ("alpha", Attribute::Float(SELU_ALPHA as f32)),
                ("gamma", Attribute::Float(SELU_LAMBDA as f32)),
            ],
        ),
        Arithmetic::Double => {
            let zero = g.scalar(0.0);
            let positive = g.op("Greater", &[z, &zero]);
            let e = g.unary("Exp", z);
            let scaled = g.mul_scalar(&e, SELU_ALPHA);
            let negative = g.add_scalar(&scaled, -SELU_ALPHA);
            let a = g.op("Where", &[&positive, z, &negative]);
            g.mul_scalar(&a, SELU_LAMBDA)
        }
    }
}

/// `u(x)` of a control or disturbance policy named `role`.
pub fn policy(g: &mut Graph, role: &str, policy: &Policy, x: &str) -> String {
    match policy {
        Policy::Linear(map) => {
            let [n, k] = map.weight.val().dims();
            let w = g.constant(
                &format!("{role}.weight"),
                &to_vec(map.weight.val()),
                &[n, k],
            );
            g.matmul(x, &w)
        }
        Policy::Mlp(mlp) => Network::new(g, role, mlp).forward(g, x),
    }
}

/// The Riccati prior's constants and the level `g(s)` of its form.
struct Prior {
    p: String,
    state: String,
    scale: f64,
    form: PriorForm,
    floor: f64,
}

impl Prior {
    /// `e = x - x_e`, `P e` and `q = e' P e`.
    fn quadratic(&self, g: &mut Graph, x: &str) -> (String, String) {
        let e = g.sub(x, &self.state);
        let pe = g.matmul(&e, &self.p);
        let product = g.mul(&e, &pe);
        (g.row_sum(&product), pe)
    }

    /// The network's output `s` the level reads: `s(x) - s(x_e)` on an
    /// anchored form, `s(x)` on the others.
    fn anchor(&self, g: &mut Graph, network: &Network, s: String) -> String {
        if self.form.anchored() {
            let at_point = network.forward(g, &self.state);
            g.sub(&s, &at_point)
        } else {
            s
        }
    }

    /// `g(s)` of the form and its slope `g'(s)`.
    fn level(&self, g: &mut Graph, s: &String) -> (String, Slope<String>) {
        let constants = Constants {
            scale: self.scale,
            floor: self.floor,
        };
        self.form.level(g, s, constants)
    }
}

/// A form's level on the graph.
impl Algebra for Graph {
    type Rows = String;
    fn scaled(&mut self, a: &String, c: f64) -> String {
        self.mul_scalar(a, c)
    }
    fn shifted(&mut self, a: &String, c: f64) -> String {
        self.add_scalar(a, c)
    }
    fn exp(&mut self, a: &String) -> String {
        self.unary("Exp", a)
    }
}

/// The prior's constants and its network on the graph.
fn prior_parts(g: &mut Graph, value: &crate::approximator::PriorValue) -> (Prior, Network) {
    let values = value.values();
    let n = values.state.len();
    let prior = Prior {
        p: g.constant("value.prior.P", &values.p, &[n, n]),
        state: g.constant("value.prior.state", &values.state, &[1, n]),
        scale: values.scale,
        form: values.form,
        floor: values.floor,
    };
    (prior, Network::new(g, "value", &value.network))
}

/// The blended value's parts on the graph, as the library computes them
/// (`approximator/blend.rs`): `2 c P e`, `2 M e`, `c q`, `m - c q`, `s` and
/// the slope of `s`.
fn blend_parts(g: &mut Graph, value: &crate::approximator::BlendValue, x: &str) -> [String; 6] {
    let values = value.values();
    let n = values.state.len();
    let p = g.constant("value.P", &values.p, &[n, n]);
    let m = g.constant("value.M", &values.m, &[n, n]);
    let state = g.constant("value.state", &values.state, &[1, n]);
    let e = g.sub(x, &state);
    let pe = g.matmul(&e, &p);
    let me = g.matmul(&e, &m);
    let epe = g.mul(&e, &pe);
    let q = g.row_sum(&epe);
    let cq = g.mul_scalar(&q, values.scale);
    let eme = g.mul(&e, &me);
    let m = g.row_sum(&eme);
    let difference = g.sub(&m, &cq);
    let cq0 = values.width * values.scale;
    let denominator = g.add_scalar(&cq, cq0);
    let s = g.div(&cq, &denominator);
    let squared = g.mul(&denominator, &denominator);
    let inverse = g.unary("Reciprocal", &squared);
    let slope = g.mul_scalar(&inverse, cq0);
    let cpe = g.mul_scalar(&pe, 2.0 * values.scale);
    let me = g.mul_scalar(&me, 2.0);
    [cpe, me, cq, difference, s, slope]
}

/// The quadratic value's symmetric matrix `P` (`V = x'Px`) from its
/// monomial weights, as the library assembles it.
fn quadratic_matrix(omega: &[f64], n: usize) -> Vec<f64> {
    let mut p = vec![0.0; n * n];
    for (k, (i, j)) in crate::approximator::monomials(n).into_iter().enumerate() {
        p[i * n + j] += 0.5 * omega[k];
        p[j * n + i] += 0.5 * omega[k];
    }
    p
}

/// `V(x)` `[batch, 1]`.
pub fn value(g: &mut Graph, value: &Value, x: &str, n: usize) -> String {
    match value {
        Value::Quadratic(q) => {
            let p = quadratic_matrix(&to_vec(q.omega.val()), n);
            let p = g.constant("value.P", &p, &[n, n]);
            let xp = g.matmul(x, &p);
            let product = g.mul(&xp, x);
            g.row_sum(&product)
        }
        Value::Mlp(mlp) => Network::new(g, "value", mlp).forward(g, x),
        Value::Blend(v) => {
            let [_, _, cq, difference, s, _] = blend_parts(g, v, x);
            let moved = g.mul(&s, &difference);
            g.add(&cq, &moved)
        }
        Value::Prior(v) => {
            let (prior, network) = prior_parts(g, v);
            let (q, _) = prior.quadratic(g, x);
            let s = network.forward(g, x);
            let s = prior.anchor(g, &network, s);
            let (level, _) = prior.level(g, &s);
            g.mul(&q, &level)
        }
    }
}

/// `dV/dx` `[batch, n]`: the library's `input_gradient`, `2 x P` for the
/// quadratic value and `q g'(s) ds/dx + 2 g P e` on the prior.
pub fn value_gradient(g: &mut Graph, value: &Value, x: &str, n: usize) -> String {
    match value {
        Value::Quadratic(q) => {
            let p = quadratic_matrix(&to_vec(q.omega.val()), n);
            let p = g.constant("value.P", &p, &[n, n]);
            let xp = g.matmul(x, &p);
            g.mul_scalar(&xp, 2.0)
        }
        Value::Mlp(mlp) => Network::new(g, "value", mlp).value_and_gradient(g, x).1,
        Value::Blend(v) => {
            // 2 c P e (1 - s) + 2 M e s + (m - c q) slope 2 c P e.
            let [cpe, me, _, difference, s, slope] = blend_parts(g, v, x);
            let from_me = g.mul(&me, &s);
            let from_cpe = g.mul(&cpe, &s);
            let kept = g.sub(&cpe, &from_cpe);
            let ds = g.mul(&difference, &slope);
            let from_slope = g.mul(&cpe, &ds);
            let blend = g.add(&kept, &from_me);
            g.add(&blend, &from_slope)
        }
        Value::Prior(v) => {
            let (prior, network) = prior_parts(g, v);
            let (q, pe) = prior.quadratic(g, x);
            let (s, ds) = network.value_and_gradient(g, x);
            let s = prior.anchor(g, &network, s);
            let (level, slope) = prior.level(g, &s);
            let slope = match slope {
                Slope::Constant(c) => g.mul_scalar(&q, c),
                Slope::Rows(rows) => g.mul(&q, &rows),
            };
            let first = g.mul(&ds, &slope);
            let twice = g.mul_scalar(&level, 2.0);
            let second = g.mul(&pe, &twice);
            g.add(&first, &second)
        }
    }
}
