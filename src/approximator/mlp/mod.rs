//! A fully connected network `y = scale * head(z_L)`, `z_l = h_{l-1} W_l +
//! b_l`, `h_l = s(z_l)`, with the forward-mode tangent of docs/design.md, "The
//! tangent: `dV/dx . xdot` without a double backward" and an explicit reverse
//! pass for `dV/dx`.
//!
//! Zero initialisation (docs/design.md, "Approximators"): the last layer is zero, so the
//! initial output is `scale * head(0)` (`u = 0`, `w = 0`); the hidden layers take
//! LeCun normal weights (SELU's natural scale) from the run's seed, since a
//! network with every weight zero never moves.
//!
//! With a [`Mirror`] the head takes `(z(x) + S z(Rx)) / 2`, computed as one
//! pass over the rows `[x; Rx]` (docs/design.md, "Symmetry"); with an
//! [`Anchor`] it takes that plus the linear law's term (`anchor.rs`); with
//! an [`InputMap`] the first layer reads the state mapped onto the state
//! set's box (`input.rs`).

mod anchor;
mod config;
mod input;
mod mirror;

use anchor::Anchor;
pub use anchor::AnchorValues;
pub use config::{AnchorKind, MlpConfig, PolicyMlpConfig, ValueMlpConfig};
pub use input::{InputMap, InputScale};
pub use mirror::Mirror;

use burn::module::{Module, Param};
use burn::tensor::Tensor;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::{Activation, Approximator, Head, ValueFunction, fused};
use crate::foundation::compute::{Compute, to_vec};

/// One affine layer `z = h W + b`.
#[derive(Module, Debug)]
pub struct Dense {
    /// `W` `[inputs, outputs]`.
    pub weight: Param<Tensor<2>>,
    /// `b` `[1, outputs]`.
    pub bias: Param<Tensor<2>>,
}

impl Dense {
    fn forward(&self, h: Tensor<2>) -> Tensor<2> {
        h.matmul(self.weight.val()) + self.bias.val()
    }
}

/// The network: hidden layers, output layer, head and scale.
#[derive(Module, Debug)]
pub struct Mlp {
    /// Hidden layers then the output layer.
    pub layers: Vec<Dense>,
    /// Per-output scale `[1, outputs]` (a constant).
    scale: Tensor<2>,
    #[module(skip)]
    activation: Activation,
    #[module(skip)]
    head: Head,
    /// Layers through the fused backend operation, else plain tensor ops.
    #[module(skip)]
    fused: bool,
    /// The symmetry the network keeps, if any.
    #[module(skip)]
    mirror: Option<Mirror>,
    /// The linear law the network is anchored at, if any.
    #[module(skip)]
    anchor: Option<Anchor>,
    /// The map of the inputs onto the state set's box, if any.
    #[module(skip)]
    input: Option<InputMap>,
}

/// What a forward pass keeps for the reverse pass of [`Mlp::input_gradient`].
enum Kept {
    /// The fused layers' outputs.
    Fused(Vec<Tensor<2>>),
    /// The plain layers' pre-activations and outputs.
    Plain(Vec<Layer>),
}

/// One layer's values on the host: `W` row-major `[inputs, outputs]` and `b`.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerValues {
    /// Inputs of the layer.
    pub inputs: usize,
    /// Outputs of the layer.
    pub outputs: usize,
    /// `W`, row-major.
    pub weight: Vec<f64>,
    /// `b`.
    pub bias: Vec<f64>,
}

/// Values a layer keeps for its derivative: the pre-activation and the output.
struct Layer {
    z: Tensor<2>,
    a: Tensor<2>,
}

impl Mlp {
    /// Zero-initialised (last layer zero, hidden layers LeCun normal from
    /// `rng`). The input map `config.input_scale` asks for needs the state
    /// set's bounds and comes by [`Mlp::with_input`].
    pub fn new(
        config: &MlpConfig,
        inputs: usize,
        outputs: usize,
        compute: &Compute,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let mut widths = vec![inputs];
        widths.extend(&config.hidden);
        widths.push(outputs);
        let last = widths.len() - 2;
        let layers = widths
            .windows(2)
            .enumerate()
            .map(|(l, pair)| {
                let (fan_in, fan_out) = (pair[0], pair[1]);
                let weights: Vec<f64> = if l == last {
                    vec![0.0; fan_in * fan_out]
                } else {
                    let normal =
                        Normal::new(0.0, (1.0 / fan_in as f64).sqrt()).expect("positive std");
                    (0..fan_in * fan_out).map(|_| normal.sample(rng)).collect()
                };
                LayerValues {
                    inputs: fan_in,
                    outputs: fan_out,
                    weight: weights,
                    bias: vec![0.0; fan_out],
                }
            })
            .collect();
        let scale = config.scale.clone().unwrap_or_else(|| vec![1.0; outputs]);
        Self::from_values(layers, scale, config.activation, config.head, compute)
    }

    /// A network with given layer values (row-major `W` `[inputs, outputs]`, `b`).
    pub fn from_values(
        layers: Vec<LayerValues>,
        scale: Vec<f64>,
        activation: Activation,
        head: Head,
        compute: &Compute,
    ) -> Self {
        let device = compute.autodiff_device();
        let outputs = scale.len();
        let layers = layers
            .into_iter()
            .map(|l| Dense {
                weight: Param::from_tensor(
                    compute.tensor_on(l.weight, l.inputs, l.outputs, &device),
                ),
                bias: Param::from_tensor(compute.tensor_on(l.bias, 1, l.outputs, &device)),
            })
            .collect();
        Self {
            layers,
            scale: compute.tensor(scale, 1, outputs),
            activation,
            head,
            fused: compute.fused_ops(),
            mirror: None,
            anchor: None,
            input: None,
        }
    }

    /// The same network with every output bias set to `bias` (the value
    /// prior's shift, at initialisation).
    pub fn with_output_bias(mut self, bias: f64, compute: &Compute) -> Self {
        let last = self.layers.last_mut().expect("at least one layer");
        let [_, outputs] = last.bias.val().dims();
        let device = compute.autodiff_device();
        last.bias = Param::from_tensor(compute.tensor_on(vec![bias; outputs], 1, outputs, &device));
        self
    }

    /// The same network, keeping a mirror symmetry.
    pub fn with_mirror(mut self, mirror: Option<Mirror>) -> Self {
        self.mirror = mirror;
        self
    }

    /// The same network, reading its inputs through `input`.
    pub fn with_input(mut self, input: Option<InputMap>) -> Self {
        self.input = input;
        self
    }

    /// The inputs the first layer reads: `x`, or `x` mapped.
    fn first_inputs(&self, x: Tensor<2>) -> Tensor<2> {
        match &self.input {
            Some(map) => map.states(x),
            None => x,
        }
    }

    /// A tangent `xdot` as the first layer reads it.
    fn tangent_in(&self, t: Tensor<2>) -> Tensor<2> {
        match &self.input {
            Some(map) => map.tangent(t),
            None => t,
        }
    }

    /// A gradient by the first layer's inputs, by `x`.
    fn gradient_out(&self, g: Tensor<2>) -> Tensor<2> {
        match &self.input {
            Some(map) => map.gradient(g),
            None => g,
        }
    }

    /// The mirror it keeps, if any.
    pub fn mirror(&self) -> Option<&Mirror> {
        self.mirror.as_ref()
    }

    /// The layers' values, the scale, the activation and the head (for
    /// export), the input map folded into the first layer.
    pub fn values(&self) -> (Vec<LayerValues>, Vec<f64>, Activation, Head) {
        let mut layers: Vec<LayerValues> = self
            .layers
            .iter()
            .map(|l| {
                let [inputs, outputs] = l.weight.val().dims();
                LayerValues {
                    inputs,
                    outputs,
                    weight: to_vec(l.weight.val()),
                    bias: to_vec(l.bias.val()),
                }
            })
            .collect();
        if let Some(map) = &self.input {
            map.fold(&mut layers[0]);
        }
        (
            layers,
            to_vec(self.scale.clone()),
            self.activation,
            self.head,
        )
    }

    /// `scale * head(z)` and `scale * head'(z)`.
    fn output(&self, z: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let y = self.head.value(z.clone());
        let slope = self.head.slope(z, Some(y.clone()));
        (y * self.scale.clone(), slope * self.scale.clone())
    }

    /// `scale * head'(z)` alone, for `dV/dx` and `dV/dx . xdot`, which need no `head(z)`.
    fn output_slope(&self, z: Tensor<2>) -> Tensor<2> {
        self.head.slope(z, None) * self.scale.clone()
    }

    /// One layer through the fused operation (`tangent`: stacked `[h; hdot]`);
    /// the output layer (`activation` `None`) is affine.
    fn fused_layer(
        &self,
        layer: &Dense,
        stacked: Tensor<2>,
        activation: Option<Activation>,
        tangent: bool,
    ) -> Tensor<2> {
        fused::dense(
            stacked,
            layer.weight.val(),
            layer.bias.val(),
            activation,
            tangent,
        )
    }

    /// Every layer through the fused operation: the hidden layers' outputs,
    /// and the output layer's pre-activation (stacked with its tangent when
    /// `tangent`).
    fn fused_forward(&self, x: Tensor<2>, tangent: bool) -> (Vec<Tensor<2>>, Tensor<2>) {
        let (last, hidden) = self.layers.split_last().expect("at least one layer");
        let mut outputs = Vec::with_capacity(hidden.len());
        let h = hidden.iter().fold(x, |h, layer| {
            let a = self.fused_layer(layer, h, Some(self.activation), tangent);
            outputs.push(a.clone());
            a
        });
        (outputs, self.fused_layer(last, h, None, tangent))
    }

    /// The head's input `z` and its tangent `zdot` (symmetrised with a
    /// mirror, with the anchor's term).
    fn tangent(&self, x: Tensor<2>, xdot: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let Some(correction) = self.correction() else {
            return self.symmetric_tangent(x, xdot);
        };
        let (z, zdot) = self.symmetric_tangent(x.clone(), xdot.clone());
        (
            self.anchored(x, z, Some(&correction)),
            zdot + xdot.matmul(correction.0),
        )
    }

    /// The last layer's `z` and its tangent `zdot`, symmetrised with a mirror.
    fn symmetric_tangent(&self, x: Tensor<2>, xdot: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        match &self.mirror {
            Some(m) => {
                let (z, zdot) = self.raw_tangent(m.rows(x), m.rows(xdot));
                (m.symmetrise(z), m.symmetrise(zdot))
            }
            None => self.raw_tangent(x, xdot),
        }
    }

    /// The head's input `z(x)` (symmetrised with a mirror, with the
    /// anchor's term).
    fn pre_head(&self, x: Tensor<2>) -> Tensor<2> {
        let z = match &self.mirror {
            Some(m) => m.symmetrise(self.raw_pre_head(m.rows(x.clone()))),
            None => self.raw_pre_head(x.clone()),
        };
        self.anchored(x, z, self.correction().as_ref())
    }

    /// The output layer's pre-activation, without the mirror.
    fn raw_pre_head(&self, x: Tensor<2>) -> Tensor<2> {
        let x = self.first_inputs(x);
        if self.fused {
            return self.fused_forward(x, false).1;
        }
        let (last, hidden) = self.layers.split_last().expect("at least one layer");
        let h = hidden
            .iter()
            .fold(x, |h, layer| self.activation.apply(layer.forward(h)));
        last.forward(h)
    }

    /// The output layer's pre-activation `z` and its tangent `zdot`, without
    /// the mirror: with the fused layers, the rows `[h; hdot]` stacked
    /// through every layer.
    fn raw_tangent(&self, x: Tensor<2>, xdot: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let (x, xdot) = (self.first_inputs(x), self.tangent_in(xdot));
        if self.fused {
            let n = x.dims()[0];
            let (_, stacked) = self.fused_forward(Tensor::cat(vec![x, xdot], 0), true);
            return (stacked.clone().narrow(0, 0, n), stacked.narrow(0, n, n));
        }
        let (last, hidden) = self.layers.split_last().expect("at least one layer");
        let (mut h, mut hdot) = (x, xdot);
        for layer in hidden {
            let z = layer.forward(h);
            let zdot = hdot.matmul(layer.weight.val());
            let a = self.activation.apply(z.clone());
            hdot = self.activation.slope(&z, &a) * zdot;
            h = a;
        }
        (last.forward(h), hdot.matmul(last.weight.val()))
    }

    /// The layers' values forward (what the reverse pass reads), then the
    /// output layer's pre-activation, without the mirror.
    fn kept_forward(&self, x: Tensor<2>) -> (Kept, Tensor<2>) {
        let x = self.first_inputs(x);
        if self.fused {
            let (outputs, z) = self.fused_forward(x, false);
            return (Kept::Fused(outputs), z);
        }
        let (last, hidden) = self.layers.split_last().expect("at least one layer");
        let mut h = x;
        let mut kept = Vec::with_capacity(hidden.len());
        for layer in hidden {
            let z = layer.forward(h);
            let a = self.activation.apply(z.clone());
            h = a.clone();
            kept.push(Layer { z, a });
        }
        (Kept::Plain(kept), last.forward(h))
    }

    /// The reverse pass from a seed `g` at the output layer's pre-activation
    /// `z`: `(... (g W_L') * s'(z) ...) W_1'`; with the fused layers one fused
    /// step `(g s') W'` per layer; by `x` through the input map.
    fn reverse(&self, kept: Kept, z: Tensor<2>, g: Tensor<2>) -> Tensor<2> {
        let (last, hidden) = self.layers.split_last().expect("at least one layer");
        let by_inputs = match kept {
            Kept::Fused(outputs) => {
                let g = fused::dense_input_gradient(z, last.weight.val(), g, None);
                hidden.iter().zip(outputs).rev().fold(g, |g, (layer, a)| {
                    fused::dense_input_gradient(a, layer.weight.val(), g, Some(self.activation))
                })
            }
            Kept::Plain(kept) => {
                let g = g.matmul(last.weight.val().transpose());
                hidden
                    .iter()
                    .zip(&kept)
                    .rev()
                    .fold(g, |g, (layer, values)| {
                        (g * self.activation.slope(&values.z, &values.a))
                            .matmul(layer.weight.val().transpose())
                    })
            }
        };
        self.gradient_out(by_inputs)
    }

    /// The reverse pass from the head: `head(z)` returns what the caller
    /// keeps and the seed `scale head'(z)` at the head's input `z`
    /// (symmetrised with a mirror, with the anchor's term, whose slope `M`
    /// adds `seed M'`); gives that and `dy/dx` `[N, n]`.
    fn through_head<T>(
        &self,
        x: Tensor<2>,
        head: impl FnOnce(Tensor<2>) -> (T, Tensor<2>),
    ) -> (T, Tensor<2>) {
        let correction = self.correction();
        let (value, slope, gradient) = match &self.mirror {
            Some(m) => {
                let (kept, z) = self.kept_forward(m.rows(x.clone()));
                let z_head = self.anchored(x, m.symmetrise(z.clone()), correction.as_ref());
                let (value, slope) = head(z_head);
                let gradient = m.gather(self.reverse(kept, z, m.seed(slope.clone())));
                (value, slope, gradient)
            }
            None => {
                let (kept, z) = self.kept_forward(x.clone());
                let (value, slope) = head(self.anchored(x, z.clone(), correction.as_ref()));
                let gradient = self.reverse(kept, z, slope.clone());
                (value, slope, gradient)
            }
        };
        match correction {
            Some((m, _)) => (value, gradient + slope.matmul(m.transpose())),
            None => (value, gradient),
        }
    }

    /// `y(x)` and `dy/dx` `[N, n]` of a scalar network in one forward and one
    /// reverse pass (the value prior needs both).
    pub fn value_and_input_gradient(&self, x: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        self.through_head(x, |z| self.output(z))
    }
}

impl Approximator for Mlp {
    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.head.value(self.pre_head(x)) * self.scale.clone()
    }

    fn forward_tangent(&self, x: Tensor<2>, xdot: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let (z, zdot) = self.tangent(x, xdot);
        let (y, slope) = self.output(z);
        (y, slope * zdot)
    }

    fn linear_weights(&self) -> Option<Vec<f64>> {
        None
    }
}

impl ValueFunction for Mlp {
    fn time_derivative(&self, x: Tensor<2>, xdot: Tensor<2>) -> Tensor<2> {
        let (z, zdot) = self.tangent(x, xdot);
        self.output_slope(z) * zdot
    }

    /// Reverse pass of the scalar output: `dV/dx = (... (head' W_L') * s'(z) ...) W_1'`.
    fn input_gradient(&self, x: Tensor<2>) -> Tensor<2> {
        self.through_head(x, |z| ((), self.output_slope(z))).1
    }
}
