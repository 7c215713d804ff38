//! One iteration's steps (docs/design.md, "The iteration"): the agents' step,
//! the value phase with its extra terms (the integral residual, the value
//! targets), the policy phase and the players' steps.

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Gradients, Tensor};

use super::players::{Control, Player};
use super::{Diagnostics, Trainer};
use crate::approximator::{Approximator, Policy};
use crate::foundation::compute::scalar;
use crate::foundation::error::Result;
use crate::foundation::parallel;
use crate::iteration::hamiltonian::{self, PlayerGradients, Players};
use crate::iteration::optimizer::finite;
use crate::iteration::state_set::Resets;

/// `(a(), b())`, side by side on rayon's threads when `side_by_side`.
fn both<A: Send, B: Send>(
    side_by_side: bool,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    if side_by_side {
        parallel::join(a, b)
    } else {
        (a(), b())
    }
}

/// What the value phase gives the policy phase.
pub(super) struct ValuePhase {
    /// `mean|H|` before omega's step.
    pub mean_abs_h: f64,
    /// `u` and `w` as the policy phase's backward takes them.
    pub players: Players,
    /// The policy phase's `F` and `l`, made during the value's step.
    pub policy_terms: hamiltonian::PolicyTerms,
}

/// What the policy phase gives.
pub(super) struct PolicyPhase {
    /// `mean(H)` with omega^{k+1}.
    pub mean_h: f64,
    /// A greedy control's law at the state set under omega^{k+1}, from
    /// the gradient the phase computes anyway: the next agents' step's
    /// control.
    pub next_control: Option<Tensor<2>>,
}

impl Trainer {
    /// Step 0, the agents' step: every agent moves with the current policies
    /// (no autodiff graph); the agents reset.
    pub(super) fn agents_step(&mut self) -> Resets {
        let x = self.state_set.states();
        let (u, w) = match self.next_control.take() {
            Some(u) => (u, self.disturbance_at(&x)),
            None => self.players(&x, false),
        };
        let plant = self.plant.as_ref();
        let Some(window) = &mut self.integral else {
            let xdot = plant.dynamics(x, u, w);
            return self.state_set.step(xdot, &self.compute, &mut self.rng);
        };
        let (xdot, utility) = plant.terms(x.clone(), u, w);
        let resets = self.state_set.step(xdot, &self.compute, &mut self.rng);
        let steps = self.state_set.episode_steps();
        let kept = steps.iter().map(|&k| f64::from(u8::from(k > 0))).collect();
        let kept = self.compute.tensor(kept, steps.len(), 1);
        window.record(x, self.state_set.states(), utility, kept);
        resets
    }

    /// `weight * mean|R| / (T dt)` over the agents whose episode spans the
    /// window (with omega's graph), once the window is full.
    fn integral_loss(&self) -> Option<Tensor<1>> {
        let window = self.integral.as_ref()?;
        let (first, last, cost) = window.ends()?;
        let config = window.config();
        let steps = self.state_set.episode_steps();
        let valid: Vec<f64> = steps
            .iter()
            .map(|&k| f64::from(u8::from(k >= config.window as u64)))
            .collect();
        let count = valid.iter().sum::<f64>().max(1.0);
        let valid = self.compute.tensor(valid, steps.len(), 1);
        let n = steps.len();
        let v = self
            .value
            .network
            .forward(Tensor::cat(vec![first, last], 0));
        let (v_first, v_last) = (v.clone().narrow(0, 0, n), v.narrow(0, n, n));
        let residual = v_first - v_last - cost;
        Some((residual.abs() * valid).sum() * (config.weight / (count * window.span())))
    }

    /// Step 1, the value phase: omega descends `mean|H|` with `u` and `w`
    /// held fixed. The policy phase's `F` and `l` do not need omega^{k+1}
    /// and are computed on the other core during the value's step.
    pub(super) fn value_phase(
        &mut self,
        x: Tensor<2>,
        u: Tensor<2>,
        w: Tensor<2>,
        factor: f64,
        k: usize,
        diagnostics: &mut Diagnostics,
    ) -> Result<ValuePhase> {
        let side_by_side = self.networks_side_by_side();
        let plant = self.plant.as_ref();
        let (h, utility) = hamiltonian::with_tangent_and_utility(
            plant,
            &self.value.network,
            x.clone(),
            u.clone().detach(),
            w.clone().detach(),
        );
        diagnostics.positive_share = scalar(h.clone().detach().greater_elem(0.0).float().mean());
        diagnostics.mean_utility = scalar(utility.detach().mean());
        let mut value_loss = h.abs().mean();
        let mean_abs_h = finite::loss(scalar(value_loss.clone()), k, "value phase", "mean|H|")?;
        if let Some(integral) = self.integral_loss() {
            let residual = scalar(integral.clone());
            let weight = self.integral.as_ref().map_or(1.0, |w| w.config().weight);
            diagnostics.integral_residual = Some(residual / weight);
            value_loss = value_loss + integral;
        }
        if let Some(terms) = self
            .targets
            .as_ref()
            .and_then(|t| t.loss(&self.value.network))
        {
            diagnostics.target_residual = terms.level.map(|l| scalar(l.detach()));
            diagnostics.costate_residual = terms.slope.map(|s| scalar(s.detach()));
            value_loss = value_loss + terms.loss;
        }
        let grads = GradientsParams::from_grads(value_loss.backward(), &self.value.network);
        let greedy = matches!(self.control, Control::Greedy(_));
        let players = match (&self.disturbance, side_by_side && !greedy) {
            (None, _) => Players::control_only(u, w),
            // A backward per network, each on a core with the network's Adam step.
            (Some(_), true) => Players::seeded(u, w),
            // Linear policies: microseconds of work, less than a second
            // backward; a greedy control: a constant, so the one backward
            // reaches the disturbance alone.
            (Some(_), false) => Players::joined(u, w),
        };
        let (u, w) = players.inputs();
        let held = k <= self.experiment.optimizer.value_warmup;
        let value = &mut self.value;
        let (stepped, policy_terms) = both(
            side_by_side,
            || match held {
                true => Ok(()),
                false => value.step(factor, grads, k),
            },
            || hamiltonian::PolicyTerms::new(plant, x, u, w),
        );
        stepped?;
        Ok(ValuePhase {
            mean_abs_h,
            players,
            policy_terms,
        })
    }

    /// Step 2, the policy phase with omega^{k+1}: `dV/dx` is a constant, and one
    /// backward of `mean(H)` steps theta down and eta up.
    pub(super) fn policy_phase(
        &mut self,
        x: Tensor<2>,
        valued: ValuePhase,
        factors: [f64; 2],
        k: usize,
        diagnostics: &mut Diagnostics,
    ) -> Result<PolicyPhase> {
        let ValuePhase {
            players,
            policy_terms,
            ..
        } = valued;
        let (value_gradient, levels) = self.value.network.valid().gradient_and_levels(x.clone());
        let next_control = match &self.control {
            Control::Greedy(greedy) => {
                Some(greedy.law_of_gradient(self.plant.as_ref(), x, value_gradient.clone()))
            }
            Control::Network(_) => None,
        };
        if let Some(levels) = levels {
            let (level, share, floor) = levels.read();
            diagnostics.network_level = Some(level);
            diagnostics.prior_share = Some(share);
            diagnostics.floor_share = floor;
        }
        let policy_loss = policy_terms.with_gradient(value_gradient).mean();
        let mean_h = finite::loss(scalar(policy_loss.clone()), k, "policy phase", "mean H")?;
        let phase = PolicyPhase {
            mean_h,
            next_control,
        };
        if matches!(self.control, Control::Greedy(_)) && self.disturbance.is_none() {
            // DGPI with the greedy law: nothing in the policy phase learns.
            return Ok(phase);
        }
        let gradients = players.gradients(policy_loss.backward());
        self.step_players(gradients, factors, k)?;
        Ok(phase)
    }

    /// The policy phase's steps of theta and eta, from the backward of `mean(H)`.
    fn step_players(
        &mut self,
        gradients: PlayerGradients,
        [policy_factor, disturbance_factor]: [f64; 2],
        k: usize,
    ) -> Result<()> {
        let mut step_policy = |grads: &mut Gradients| match &mut self.control {
            Control::Network(player) => player.step_from(policy_factor, grads, k),
            Control::Greedy(_) => Ok(()),
        };
        let step_disturbance = |d: &mut Player<Policy>, grads: &mut Gradients| {
            d.step_from(disturbance_factor, grads, k)
        };
        match gradients {
            PlayerGradients::Joined(mut grads) => {
                step_policy(&mut grads)?;
                if let Some(d) = &mut self.disturbance {
                    step_disturbance(d, &mut grads)?;
                }
            }
            PlayerGradients::Seeded(control, disturbance) => {
                let d = self.disturbance.as_mut().expect("seeded players are TPI's");
                let (policy, disturbance) = both(
                    true,
                    || step_policy(&mut control.backward()),
                    || step_disturbance(d, &mut disturbance.backward()),
                );
                policy?;
                disturbance?;
            }
        }
        Ok(())
    }

    /// `u(x)` and `w(x)` (`w = 0` for DGPI), with the networks' graphs where
    /// `graph`. A greedy control is the law of the current value, a constant.
    pub(super) fn players(&self, x: &Tensor<2>, graph: bool) -> (Tensor<2>, Tensor<2>) {
        let run = |p: &Policy| match graph {
            true => p.forward(x.clone()),
            false => p.valid().forward(x.clone()),
        };
        let control = || match &self.control {
            Control::Network(player) => run(&player.network),
            Control::Greedy(greedy) => {
                greedy.law(self.plant.as_ref(), &self.value.network.valid(), x.clone())
            }
        };
        match &self.disturbance {
            Some(d) => both(self.networks_side_by_side(), control, || run(&d.network)),
            None => (control(), self.no_disturbance.clone()),
        }
    }

    /// `w(x)` alone, without a graph (`w = 0` for DGPI).
    fn disturbance_at(&self, x: &Tensor<2>) -> Tensor<2> {
        match &self.disturbance {
            Some(d) => d.network.valid().forward(x.clone()),
            None => self.no_disturbance.clone(),
        }
    }

    /// Whether the control and disturbance work runs side by side, each on a
    /// core while the other is busy: for networks and the greedy law (a
    /// linear policy is microseconds of work, less than the hand-off).
    fn networks_side_by_side(&self) -> bool {
        match &self.control {
            Control::Network(player) => matches!(player.network, Policy::Mlp(_)),
            Control::Greedy(_) => true,
        }
    }
}
