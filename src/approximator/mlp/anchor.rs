//! A policy network anchored at a linear controller (docs/design.md,
//! "A policy network anchored at a linear law"): the head takes
//!
//!     z(x) = (u_e + K e) / s + rho(x) - rho(x_e) - rho'(x_e) e,   e = x - x_e,
//!
//! with `rho` the network's last layer (after the mirror) and `s` its scale,
//! so that `y = s head(z)` equals the saturated linear law `sat(u_e + K e)`
//! (`closed_loop::LinearFeedback`) in value and slope at `x_e` whatever the
//! weights, and everywhere while the last layer is zero (at the start).
//! `rho(x_e)` and `rho'(x_e)` are one tangent pass over `n` rows of `x_e`
//! with the identity as the tangent, so the weights' gradient flows through
//! them as through `rho(x)`.

use burn::tensor::Tensor;

use super::Mlp;
use crate::foundation::compute::{Compute, to_vec};

/// The linear law an anchored network starts from, on the host.
#[derive(Debug, Clone, PartialEq)]
pub struct AnchorValues {
    /// `K`, row-major `[k, n]`.
    pub gain: Vec<f64>,
    /// `x_e`.
    pub state: Vec<f64>,
    /// `u_e` (zero for a disturbance).
    pub control: Vec<f64>,
}

/// The anchor on the device: `K' / s`, `x_e`, `u_e / s` and the identity
/// tangent at `x_e`.
#[derive(Debug, Clone)]
pub struct Anchor {
    values: AnchorValues,
    /// `K' / s` `[n, k]`.
    gain: Tensor<2>,
    /// `x_e` `[1, n]`.
    state: Tensor<2>,
    /// `u_e / s` `[1, k]`.
    offset: Tensor<2>,
    /// `n` rows of `x_e` and the identity `[n, n]`, the tangent pass at `x_e`.
    rows: Tensor<2>,
    identity: Tensor<2>,
    /// `(M, o)` taken once, for a network whose weights are fixed
    /// ([`Mlp::with_fixed_anchor`]); `None` while it trains.
    fixed: Option<(Tensor<2>, Tensor<2>)>,
}

impl Anchor {
    /// The anchor of a network whose outputs are scaled by `scale`.
    pub fn new(values: AnchorValues, scale: &[f64], compute: &Compute) -> Self {
        let (n, k) = (values.state.len(), values.control.len());
        let gain: Vec<f64> = (0..n * k)
            .map(|idx| {
                let (i, j) = (idx / k, idx % k);
                values.gain[j * n + i] / scale[j]
            })
            .collect();
        let offset: Vec<f64> = values
            .control
            .iter()
            .zip(scale)
            .map(|(u, s)| u / s)
            .collect();
        let identity: Vec<f64> = (0..n * n)
            .map(|idx| if idx / n == idx % n { 1.0 } else { 0.0 })
            .collect();
        Self {
            gain: compute.tensor(gain, n, k),
            state: compute.tensor(values.state.clone(), 1, n),
            offset: compute.tensor(offset, 1, k),
            rows: compute.tensor(values.state.repeat(n), n, n),
            identity: compute.tensor(identity, n, n),
            fixed: None,
            values,
        }
    }

    /// The constants on the host (for export).
    pub fn values(&self) -> &AnchorValues {
        &self.values
    }

    /// The rows and tangent of the pass at `x_e`.
    fn at_state(&self) -> (Tensor<2>, Tensor<2>) {
        (self.rows.clone(), self.identity.clone())
    }

    /// `M = K'/s - rho'(x_e)'` `[n, k]` and `o = u_e/s - rho(x_e)` `[1, k]`
    /// from the pass at `x_e` (`z` its rows, every one `rho(x_e)`, and
    /// `zdot` whose row `i` is `d rho / dx_i`): the head's input is then
    /// `rho(x) + e M + o`.
    fn correction(&self, z: Tensor<2>, zdot: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        (
            self.gain.clone() - zdot,
            self.offset.clone() - z.narrow(0, 0, 1),
        )
    }

    /// `e = x - x_e`.
    fn deviation(&self, x: Tensor<2>) -> Tensor<2> {
        x - self.state.clone()
    }
}

impl Mlp {
    /// The same network, anchored at a linear law (its outputs scaled as
    /// this network's).
    pub fn with_anchor(mut self, anchor: Option<AnchorValues>, compute: &Compute) -> Self {
        let scale = to_vec(self.scale.clone());
        self.anchor = anchor.map(|values| Anchor::new(values, &scale, compute));
        self
    }

    /// The linear law it is anchored at, if any.
    pub fn anchor(&self) -> Option<&AnchorValues> {
        self.anchor.as_ref().map(Anchor::values)
    }

    /// The anchor's `M` (row-major `[n, k]`) and `o` at the current weights:
    /// the head's input is `rho(x) + (x - x_e) M + o` (for export).
    pub fn anchor_terms(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        self.correction().map(|(m, o)| (to_vec(m), to_vec(o)))
    }

    /// The same network with its anchor's `M` and `o` taken once at these
    /// weights, for a law whose weights are fixed (an evaluation's, an
    /// audit's rollouts), which would otherwise take the pass at `x_e` at
    /// every step. Call it after the weights last move (after `valid()`,
    /// which moves them off the autodiff device).
    pub fn with_fixed_anchor(mut self) -> Self {
        if let Some(anchor) = &self.anchor {
            let fixed = self.correction_pass(anchor);
            self.anchor.as_mut().expect("anchored").fixed = Some(fixed);
        }
        self
    }

    /// The anchor's `M` and `o`: the fixed ones, or one tangent pass at `x_e`.
    pub(super) fn correction(&self) -> Option<(Tensor<2>, Tensor<2>)> {
        self.anchor.as_ref().map(|anchor| match &anchor.fixed {
            Some(fixed) => fixed.clone(),
            None => self.correction_pass(anchor),
        })
    }

    /// `M` and `o` from one tangent pass at `x_e`.
    fn correction_pass(&self, anchor: &Anchor) -> (Tensor<2>, Tensor<2>) {
        let (rows, identity) = anchor.at_state();
        let (z, zdot) = self.symmetric_tangent(rows, identity);
        anchor.correction(z, zdot)
    }

    /// `z + e M + o` where anchored (`correction` the anchor's `(M, o)`).
    pub(super) fn anchored(
        &self,
        x: Tensor<2>,
        z: Tensor<2>,
        correction: Option<&(Tensor<2>, Tensor<2>)>,
    ) -> Tensor<2> {
        match (&self.anchor, correction) {
            (Some(anchor), Some((m, o))) => z + anchor.deviation(x).matmul(m.clone()) + o.clone(),
            _ => z,
        }
    }
}
