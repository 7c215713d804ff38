//! Value targets from the cost paid (docs/design.md section 20): every
//! `every` iterations the current pair is rolled out from states of the
//! state set and the value check's starts for `horizon` seconds, and
//!
//!     y(x0) = int_0^T l dt + V(x_T)
//!
//! (Monte Carlo policy evaluation, with the value as the tail) is kept as
//! a regression target: the value phase adds `weight * mean|V(x0) - y| / T`
//! beside `mean|H|`. `H` fixes `dV/dx` along the flow but not the level
//! of `V` ("The vehicle's value" in docs/results.md); a long horizon runs
//! the loop to `x_e`, where the prior pins `V = 0`, so `y` is the cost to
//! go itself. The targets are part of the checkpoint, so a resumed run
//! repeats the straight one.
//!
//! Like the value check, it needs only the closed loop and the
//! approximators, and sits below `experiment` and the trainer.

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use crate::approximator::{Approximator, Policy, Value};
use crate::closed_loop::{Disturbance, Horizon, Integrator, Law, step, zero_disturbance};
use crate::compute::{Compute, to_vec};
use crate::plant::Plant;
use crate::state_set::StateSpace;
use crate::validate::{Check, invalid, positive};

/// `[value_targets]`: how often and how the targets are made.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TargetsConfig {
    /// Iterations between refreshes (the first at iteration 1).
    pub every: usize,
    /// States of the state set rolled out (the first agents), beside the
    /// value check's starts.
    pub starts: usize,
    /// Seconds rolled out.
    pub horizon: f64,
    /// The term's weight beside `mean|H|`.
    pub weight: f64,
}

impl Default for TargetsConfig {
    fn default() -> Self {
        Self {
            every: 250,
            starts: 64,
            horizon: 10.0,
            weight: 1.0,
        }
    }
}

impl TargetsConfig {
    /// Check the settings against the state set's `agents`.
    pub fn validate(&self, agents: usize) -> Check {
        if self.every == 0 {
            return invalid("value_targets.every", "expected at least 1 iteration");
        }
        if self.starts > agents {
            return invalid(
                "value_targets.starts",
                format!(
                    "expected at most the state set's {agents} agents, got {}",
                    self.starts
                ),
            );
        }
        positive("value_targets.horizon", self.horizon)?;
        positive("value_targets.weight", self.weight)
    }
}

/// The targets of the last refresh: the starts and `y`, as tensors.
#[derive(Debug, Clone)]
pub struct Targets {
    config: TargetsConfig,
    starts: Option<Tensor<2>>,
    values: Option<Tensor<2>>,
}

/// The targets on the host, for a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetsSnapshot {
    /// The starts, row-major `[S, n]`.
    pub starts: Vec<f64>,
    /// `y` per start.
    pub values: Vec<f64>,
}

impl Targets {
    /// None made yet.
    pub fn new(config: TargetsConfig) -> Self {
        Self {
            config,
            starts: None,
            values: None,
        }
    }

    /// The settings.
    pub fn config(&self) -> TargetsConfig {
        self.config
    }

    /// Whether iteration `k` (1-based) refreshes the targets.
    pub fn due(&self, k: usize) -> bool {
        (k - 1).is_multiple_of(self.config.every)
    }

    /// Make the targets anew: `law` and `disturbance` (inner-backend
    /// modules; `None`: `w = 0`) rolled out by Euler steps of `dt` from the
    /// first agents of `agents` and from `check_starts`, `V` of `value` as
    /// the tail. A path that leaves `space` (where the agents would be reset
    /// and the plant's formulas may overflow) stops there: `y = int_0^tau l
    /// dt + V(x_tau)` at its exit time `tau`, the same identity.
    #[allow(clippy::too_many_arguments)]
    pub fn refresh(
        &mut self,
        plant: &dyn Plant,
        value: &Value,
        law: &Law,
        disturbance: Option<&Policy>,
        space: &StateSpace,
        (agents, check_starts): (&Tensor<2>, &Tensor<2>),
        dt: f64,
        compute: &Compute,
    ) {
        let x0 = Tensor::cat(
            vec![
                agents.clone().narrow(0, 0, self.config.starts),
                check_starts.clone(),
            ],
            0,
        );
        let [rows, n] = x0.dims();
        let horizon = Horizon {
            dt,
            steps: (self.config.horizon / dt).round().max(1.0) as usize,
            integrator: Integrator::Euler,
        };
        let w = match disturbance {
            Some(d) => Disturbance::Feedback(d),
            None => Disturbance::Zero,
        };
        let zero = zero_disturbance(plant, &x0);
        let mut x = x0.clone();
        let mut here = to_vec(x0.clone());
        let mut cost = vec![0.0; rows];
        let mut alive = vec![true; rows];
        for k in 0..horizon.steps {
            let (next, dj) = step(plant, law, x, &w, k, horizon, &zero);
            let (mut next_host, dj) = (to_vec(next), to_vec(dj));
            for r in 0..rows {
                let row = &mut next_host[r * n..(r + 1) * n];
                if alive[r] && dj[r].is_finite() && space.contains(row) {
                    cost[r] += dj[r];
                } else {
                    // Stopped: held where it left, outside the sum.
                    alive[r] = false;
                    row.copy_from_slice(&here[r * n..(r + 1) * n]);
                }
            }
            here = next_host;
            x = compute.tensor(here.clone(), rows, n);
            if alive.iter().all(|a| !a) {
                break;
            }
        }
        let y = compute.tensor(cost, rows, 1) + value.forward(x);
        self.starts = Some(x0);
        self.values = Some(y.detach());
    }

    /// `weight * mean|V(x0) - y| / T` with omega's graph, once targets exist.
    pub fn loss(&self, value: &Value) -> Option<Tensor<1>> {
        let (x0, y) = (self.starts.as_ref()?, self.values.as_ref()?);
        let residual = value.forward(x0.clone()) - y.clone();
        Some(residual.abs().mean() * (self.config.weight / self.config.horizon))
    }

    /// The targets on the host.
    pub fn snapshot(&self) -> Option<TargetsSnapshot> {
        Some(TargetsSnapshot {
            starts: to_vec(self.starts.clone()?),
            values: to_vec(self.values.clone()?),
        })
    }

    /// Take the targets of a checkpoint (`n` states per start).
    pub fn restore(&mut self, snapshot: &TargetsSnapshot, n: usize, compute: &Compute) {
        let rows = snapshot.values.len();
        self.starts = Some(compute.tensor(snapshot.starts.clone(), rows, n));
        self.values = Some(compute.tensor(snapshot.values.clone(), rows, 1));
    }
}
