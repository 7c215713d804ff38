//! The integral Bellman residual (docs/design.md, "The integral Bellman residual"; integral
//! reinforcement learning, Vrabie and Lewis 2009): over the last `T` steps
//! of each agent's own path, `R = V(x_{t-T}) - V(x_t) - int l dt`, zero for
//! the value of the policies that moved it. The differential `H` fixes only
//! `dV/dx`; `R` ties `V`'s level to the cost paid along whole stretches of
//! path, not only where agents are reset. The value phase adds
//! `weight * mean|R| / (T dt)` (a rate, like `H`; `-H` as `T -> 1` step) over
//! the agents whose episode is at least `T` steps old.
//!
//! The window keeps the last `T + 1` states and the running cost since each
//! agent's reset, as tensors; a checkpoint keeps them as values.
//!
//! The settings are a field of the value network's (`[value.integral]`)
//! and the window holds tensors only, so both sit below the approximators
//! (docs/design.md, "The layers").

use std::collections::VecDeque;

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use crate::foundation::compute::{Compute, to_vec};
use crate::foundation::validate::{Check, invalid, positive};

/// `[value.integral]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntegralConfig {
    /// `T`, steps of the path each residual spans.
    pub window: usize,
    /// The residual's weight beside `mean|H|`.
    #[serde(default = "one")]
    pub weight: f64,
}

fn one() -> f64 {
    1.0
}

impl IntegralConfig {
    /// Check the settings.
    pub fn validate(&self) -> Check {
        if self.window == 0 {
            return invalid("value.integral.window", "expected at least 1 step");
        }
        positive("value.integral.weight", self.weight)
    }
}

/// The last `T + 1` states of every agent and its running cost.
pub struct Window {
    config: IntegralConfig,
    dt: f64,
    /// `x` at the last `T + 1` steps, oldest first.
    states: VecDeque<Tensor<2>>,
    /// `int l dt` since each agent's reset, at the same steps `[N, 1]`.
    costs: VecDeque<Tensor<2>>,
}

/// A window as plain values, for checkpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WindowSnapshot {
    /// States, oldest first, each row-major `[N, n]`.
    pub states: Vec<Vec<f64>>,
    /// Running costs, oldest first, each `[N]`.
    pub costs: Vec<Vec<f64>>,
}

impl Window {
    /// An empty window (filled as the agents move).
    pub fn new(config: IntegralConfig, dt: f64) -> Self {
        Self {
            config,
            dt,
            states: VecDeque::new(),
            costs: VecDeque::new(),
        }
    }

    /// The settings.
    pub fn config(&self) -> IntegralConfig {
        self.config
    }

    /// Record a step: the agents at `next` after paying `l dt` from `x`,
    /// the window's last states; `kept` `[N, 1]` is 0 where an agent was
    /// re-sampled (its running cost starts again at 0) and 1 elsewhere. The
    /// first call also records where the agents start.
    pub fn record(&mut self, x: Tensor<2>, next: Tensor<2>, cost: Tensor<2>, kept: Tensor<2>) {
        if self.states.is_empty() {
            self.states.push_back(x);
            self.costs.push_back(cost.zeros_like());
        }
        let last = self.costs.back().expect("the window has a first entry");
        self.costs.push_back((last.clone() + cost * self.dt) * kept);
        self.states.push_back(next);
        if self.states.len() > self.config.window + 1 {
            self.states.pop_front();
            self.costs.pop_front();
        }
    }

    /// `(x_{t-T}, x_t, int over the window of l dt)`, once the window is full.
    pub fn ends(&self) -> Option<(Tensor<2>, Tensor<2>, Tensor<2>)> {
        (self.states.len() == self.config.window + 1).then(|| {
            let (first, last) = (0, self.config.window);
            (
                self.states[first].clone(),
                self.states[last].clone(),
                self.costs[last].clone() - self.costs[first].clone(),
            )
        })
    }

    /// `T dt`, the time a residual spans.
    pub fn span(&self) -> f64 {
        self.config.window as f64 * self.dt
    }

    /// The window as values.
    pub fn snapshot(&self) -> WindowSnapshot {
        WindowSnapshot {
            states: self.states.iter().map(|t| to_vec(t.clone())).collect(),
            costs: self.costs.iter().map(|t| to_vec(t.clone())).collect(),
        }
    }

    /// Put a snapshot back (`n` states per agent).
    pub fn restore(&mut self, snapshot: &WindowSnapshot, n: usize, compute: &Compute) {
        let agents = |v: &Vec<f64>, k: usize| v.len() / k;
        self.states = snapshot
            .states
            .iter()
            .map(|v| compute.tensor(v.clone(), agents(v, n), n))
            .collect();
        self.costs = snapshot
            .costs
            .iter()
            .map(|v| compute.tensor(v.clone(), agents(v, 1), 1))
            .collect();
    }
}
