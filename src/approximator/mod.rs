//! Function approximators for the three roles of TPI: value `V(x; omega)`,
//! control policy `u(x; theta)`, disturbance policy `w(x; eta)`.
//!
//! Each offers a forward and a forward-with-tangent (docs/design.md, "The
//! tangent: `dV/dx . xdot` without a double backward"): fed `xdot` at the
//! input, the tangent gives `dV/dx . xdot` as ordinary tensor ops, so the
//! Hamiltonian needs no double backward. A value approximator also gives
//! `dV/dx` itself, used as a constant in the policy phase where omega is fixed.

mod activation;
mod blend;
pub mod fused;
mod greedy;
pub mod integral;
mod linear;
mod mlp;
mod networks;
mod prior;
mod quadratic;

pub use activation::{Activation, Head};
pub(crate) use activation::{SELU_ALPHA, SELU_LAMBDA};
pub use blend::{BlendConfig, BlendValue, BlendValues, cholesky};
pub use greedy::{Greedy, GreedyConfig, InputMatrix, NotAffine, Saturation, default_newton_steps};
pub use linear::LinearMap;
pub use mlp::{
    AnchorKind, AnchorValues, Dense, InputMap, InputScale, LayerValues, Mirror, Mlp, MlpConfig,
    PolicyMlpConfig, ValueMlpConfig,
};
pub use networks::Networks;
pub use prior::{
    AT_FLOOR, Algebra, CALIBRATED, Constants, PriorConfig, PriorForm, PriorScale, PriorSettings,
    PriorValue, PriorValues, Scale, Slope, symmetrised,
};
pub use quadratic::{QuadraticValue, monomials};

use burn::module::Module;
use burn::tensor::Tensor;

use rand_chacha::ChaCha8Rng;

use serde::{Deserialize, Serialize};

use crate::foundation::compute::Compute;
use crate::foundation::validate::{Check, invalid};

/// Value approximator kinds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ValueConfig {
    /// `V = omega' sigma(x)`, sigma the degree-2 monomials (paper eq. 30).
    Quadratic,
    /// A fully connected network.
    Mlp(ValueMlpConfig),
    /// `c q` near the operating point, a learnt quadratic away from it.
    Blend(BlendConfig),
}

/// Policy (control or disturbance) approximator kinds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum PolicyConfig {
    /// `u = theta' x`.
    Linear,
    /// A fully connected network.
    Mlp(PolicyMlpConfig),
    /// No network: the greedy law of the value (the control only; docs/design.md,
    /// "The greedy law").
    Greedy(GreedyConfig),
}

/// Disturbance approximator kinds: a policy's, less the greedy law, which
/// minimises `H` over the control and means nothing for the maximiser.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum DisturbanceConfig {
    /// `w = eta' x`.
    Linear,
    /// A fully connected network.
    Mlp(PolicyMlpConfig),
}

impl DisturbanceConfig {
    /// The same approximator as a policy's settings, which build it.
    pub fn as_policy(&self) -> PolicyConfig {
        match self {
            DisturbanceConfig::Linear => PolicyConfig::Linear,
            DisturbanceConfig::Mlp(m) => PolicyConfig::Mlp(m.clone()),
        }
    }

    /// The network's settings, where it is one.
    pub fn mlp(&self) -> Option<&PolicyMlpConfig> {
        match self {
            DisturbanceConfig::Mlp(m) => Some(m),
            DisturbanceConfig::Linear => None,
        }
    }
}

impl ValueConfig {
    /// Check the settings for a plant of `n` states.
    pub fn validate(&self, n: usize) -> Check {
        match self {
            ValueConfig::Blend(blend) => blend.validate(n),
            ValueConfig::Mlp(mlp) => {
                mlp.layers.validate("value", 1, "the value")?;
                if mlp.layers.input_scale == InputScale::Prior
                    && PriorConfig::settings(mlp.prior.as_ref()).is_none()
                {
                    return invalid(
                        "value.input_scale",
                        "\"prior\" reads the Riccati prior's P, and `[value.prior] kind = \"none\"` has none: expected \"none\" or \"state-set\", or a Riccati prior",
                    );
                }
                if let Some(integral) = &mlp.integral {
                    integral.validate()?;
                }
                match &mlp.prior {
                    Some(prior) => prior.validate(n, mlp.layers.head),
                    None => Ok(()),
                }
            }
            ValueConfig::Quadratic => Ok(()),
        }
    }

    /// The value's prior as the run uses it (`None`: no prior): an MLP value
    /// has the Riccati prior unless its file says `kind = "none"`; the blend
    /// is built on the one-plus form's `c q`.
    pub fn prior(&self) -> Option<PriorSettings<'_>> {
        match self {
            ValueConfig::Mlp(mlp) => PriorConfig::settings(mlp.prior.as_ref()),
            ValueConfig::Blend(blend) => Some(PriorSettings {
                form: PriorForm::OnePlus,
                p: blend.p.as_ref(),
                scale: PriorScale::resolve(blend.scale.as_ref()),
                floor: 0.0,
            }),
            ValueConfig::Quadratic => None,
        }
    }
}

impl PolicyConfig {
    /// Check the settings of the `role` network with `outputs` outputs
    /// (`what` says what they are).
    pub fn validate(&self, role: &str, outputs: usize, what: &str) -> Check {
        if let PolicyConfig::Greedy(greedy) = self {
            return greedy.validate(role, outputs);
        }
        if let PolicyConfig::Mlp(mlp) = self {
            let head = mlp.layers.head;
            mlp.layers.validate(role, outputs, what)?;
            if mlp.layers.input_scale == InputScale::Prior {
                return invalid(
                    &format!("{role}.input_scale"),
                    "\"prior\" is the value's (it reads the value prior's P): expected \"none\" or \"state-set\"",
                );
            }
            if mlp.anchor.is_some() && !matches!(head, Head::Tanh | Head::Linear) {
                return invalid(
                    &format!("{role}.head"),
                    format!(
                        "expected \"tanh\" or \"linear\" with `{role}.anchor` (the anchored law is `scale head(z)`), got \"{}\"",
                        head.name()
                    ),
                );
            }
        }
        Ok(())
    }
}

/// A batch function `x [N, n] -> y [N, k]` with its tangent map.
pub trait Approximator {
    /// `y(x)`.
    fn forward(&self, x: Tensor<2>) -> Tensor<2>;
    /// `(y(x), dy/dx . xdot)` in one pass.
    fn forward_tangent(&self, x: Tensor<2>, xdot: Tensor<2>) -> (Tensor<2>, Tensor<2>);
    /// The parameters flattened, for approximators linear in few parameters
    /// (written to the metrics every iteration); `None` for networks.
    fn linear_weights(&self) -> Option<Vec<f64>>;
}

/// A scalar approximator (the value) that also gives its input gradient.
pub trait ValueFunction: Approximator {
    /// `dV/dx` as `[N, n]`.
    fn input_gradient(&self, x: Tensor<2>) -> Tensor<2>;
    /// `dV/dx . xdot` `[N, 1]` alone, the value phase's part of `H`, which
    /// needs no `V` (the MLP then skips its head's value).
    fn time_derivative(&self, x: Tensor<2>, xdot: Tensor<2>) -> Tensor<2> {
        self.forward_tangent(x, xdot).1
    }
}

/// The value approximator chosen by the experiment.
// Three of these exist per run, so the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum Value {
    /// Quadratic polynomial, paper eq. 30.
    Quadratic(QuadraticValue),
    /// Fully connected network.
    Mlp(Mlp),
    /// A network on the Riccati quadratic, `V = q (offset + s)`.
    Prior(PriorValue),
    /// `c q` near `x_e`, a learnt quadratic away from it.
    Blend(BlendValue),
}

/// A policy approximator (control or disturbance) chosen by the experiment.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum Policy {
    /// Linear state feedback.
    Linear(LinearMap),
    /// Fully connected network.
    Mlp(Mlp),
}

impl Value {
    /// Zero-initialised value approximator on the autodiff device for the
    /// state set's `bounds` (lower, upper); `rng` draws the hidden weights
    /// of a network. A network keeps the mirror `R` (the states' signs) and
    /// sits on the prior, where they are given.
    pub fn new(
        config: &ValueConfig,
        bounds: [&[f64]; 2],
        compute: &Compute,
        rng: &mut ChaCha8Rng,
        prior: Option<(PriorValues, f64)>,
        mirror: Option<&[f64]>,
    ) -> Self {
        let n = bounds[0].len();
        match config {
            ValueConfig::Quadratic => Value::Quadratic(QuadraticValue::zeros(n, compute)),
            ValueConfig::Blend(blend) => {
                let (values, _) = prior.expect("a blend's prior is resolved with its structure");
                Value::Blend(
                    BlendValue::new(&BlendValues::start(&values, blend.width), mirror, compute)
                        .expect("the structure checks that c P is positive definite"),
                )
            }
            ValueConfig::Mlp(mlp) => {
                let input = InputMap::of(
                    mlp.layers.input_scale,
                    bounds,
                    prior.as_ref().map(|(values, _)| values),
                    compute,
                );
                let network = Mlp::new(&mlp.layers, n, 1, compute, rng)
                    .with_mirror_at_start(mirror.map(|r| (r, &[1.0][..])), compute, rng)
                    .with_input(input);
                match prior {
                    // The shift starts in the output bias: softplus(z + shift).
                    Some((values, shift)) => Value::Prior(PriorValue::new(
                        network.with_output_bias(shift, compute),
                        values,
                        compute,
                    )),
                    None => Value::Mlp(network),
                }
            }
        }
    }
}

impl Policy {
    /// Zero-initialised policy with `outputs` outputs on the autodiff device
    /// for the state set's `bounds` (lower, upper); a network keeps the
    /// mirror `(R, S)` and the anchor where they are given. `None` for the
    /// greedy law, which has no approximator of its own.
    pub fn new(
        config: &PolicyConfig,
        bounds: [&[f64]; 2],
        outputs: usize,
        compute: &Compute,
        rng: &mut ChaCha8Rng,
        mirror: Option<(&[f64], &[f64])>,
        anchor: Option<AnchorValues>,
    ) -> Option<Self> {
        let n = bounds[0].len();
        match config {
            PolicyConfig::Linear => Some(Policy::Linear(LinearMap::zeros(n, outputs, compute))),
            PolicyConfig::Mlp(mlp) => Some(Policy::Mlp(
                Mlp::new(&mlp.layers, n, outputs, compute, rng)
                    .with_mirror_at_start(mirror, compute, rng)
                    .with_anchor(anchor, compute)
                    .with_input(InputMap::of(mlp.layers.input_scale, bounds, None, compute)),
            )),
            PolicyConfig::Greedy(_) => None,
        }
    }

    /// The same policy for fixed weights: an anchored network takes its
    /// anchor's terms once ([`Mlp::with_fixed_anchor`]).
    pub fn with_fixed_weights(self) -> Self {
        match self {
            Policy::Mlp(mlp) => Policy::Mlp(mlp.with_fixed_anchor()),
            other => other,
        }
    }
}

impl PolicyConfig {
    /// The network's settings, where it is one.
    pub fn mlp(&self) -> Option<&PolicyMlpConfig> {
        match self {
            PolicyConfig::Mlp(m) => Some(m),
            _ => None,
        }
    }

    /// The bound `s` of the outputs: a network's `s tanh(z)` head (1 where
    /// unscaled) or a greedy law's bound; none for a linear policy.
    pub fn bound(&self, outputs: usize) -> Option<Vec<f64>> {
        match self {
            PolicyConfig::Mlp(mlp) if mlp.layers.head == Head::Tanh => Some(
                mlp.layers
                    .scale
                    .clone()
                    .unwrap_or_else(|| vec![1.0; outputs]),
            ),
            PolicyConfig::Greedy(g) => g.bound.clone(),
            _ => None,
        }
    }
}

impl Approximator for Value {
    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        match self {
            Value::Quadratic(v) => v.forward(x),
            Value::Mlp(v) => v.forward(x),
            Value::Prior(v) => v.forward(x),
            Value::Blend(v) => v.forward(x),
        }
    }

    fn forward_tangent(&self, x: Tensor<2>, xdot: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        match self {
            Value::Quadratic(v) => v.forward_tangent(x, xdot),
            Value::Mlp(v) => v.forward_tangent(x, xdot),
            Value::Prior(v) => v.forward_tangent(x, xdot),
            Value::Blend(v) => v.forward_tangent(x, xdot),
        }
    }

    fn linear_weights(&self) -> Option<Vec<f64>> {
        match self {
            Value::Quadratic(v) => v.linear_weights(),
            Value::Mlp(v) => v.linear_weights(),
            Value::Prior(v) => v.linear_weights(),
            Value::Blend(v) => v.linear_weights(),
        }
    }
}

impl ValueFunction for Value {
    fn input_gradient(&self, x: Tensor<2>) -> Tensor<2> {
        match self {
            Value::Quadratic(v) => v.input_gradient(x),
            Value::Mlp(v) => v.input_gradient(x),
            Value::Prior(v) => v.input_gradient(x),
            Value::Blend(v) => v.input_gradient(x),
        }
    }

    fn time_derivative(&self, x: Tensor<2>, xdot: Tensor<2>) -> Tensor<2> {
        match self {
            Value::Quadratic(v) => v.time_derivative(x, xdot),
            Value::Mlp(v) => v.time_derivative(x, xdot),
            Value::Prior(v) => v.time_derivative(x, xdot),
            Value::Blend(v) => v.time_derivative(x, xdot),
        }
    }
}

/// A value's diagnostics of its level over a batch (docs/design.md, "What a
/// run shows: diagnostics and the value check").
pub struct Levels {
    /// The mean of the network's output `s` (the blend's `sum (m - c q) /
    /// sum c q`).
    pub level: Tensor<1>,
    /// `sum c q / sum V`.
    pub share: Tensor<1>,
    /// The share of rows at the form's floor, for a form that has one.
    pub floor: Option<Tensor<1>>,
}

impl Levels {
    /// `(level, share, floor)` on the host, in one read.
    pub fn read(self) -> (f64, f64, Option<f64>) {
        let has_floor = self.floor.is_some();
        let mut parts = vec![self.level, self.share];
        parts.extend(self.floor);
        // One dtype for the `cat`: a bool's `float()` (the floor's) is f32
        // in an f64 run.
        let parts = parts
            .into_iter()
            .map(|t| t.cast(burn::tensor::FloatDType::F64))
            .collect();
        let values = crate::foundation::compute::to_vec(Tensor::cat(parts, 0));
        (values[0], values[1], has_floor.then(|| values[2]))
    }
}

impl Value {
    /// `dV/dx` `[N, n]` and, on the prior, the diagnostics of its level
    /// ([`PriorValue::gradient_and_levels`]).
    pub fn gradient_and_levels(&self, x: Tensor<2>) -> (Tensor<2>, Option<Levels>) {
        match self {
            Value::Prior(v) => {
                let (gradient, levels) = v.gradient_and_levels(x);
                (gradient, Some(levels))
            }
            Value::Blend(v) => {
                let (gradient, levels) = v.gradient_and_levels(x);
                (gradient, Some(levels))
            }
            other => (other.input_gradient(x), None),
        }
    }
}

impl Approximator for Policy {
    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        match self {
            Policy::Linear(p) => p.forward(x),
            Policy::Mlp(p) => p.forward(x),
        }
    }

    fn forward_tangent(&self, x: Tensor<2>, xdot: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        match self {
            Policy::Linear(p) => p.forward_tangent(x, xdot),
            Policy::Mlp(p) => p.forward_tangent(x, xdot),
        }
    }

    fn linear_weights(&self) -> Option<Vec<f64>> {
        match self {
            Policy::Linear(p) => p.linear_weights(),
            Policy::Mlp(p) => p.linear_weights(),
        }
    }
}
