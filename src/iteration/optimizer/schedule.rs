//! Learning-rate schedules (`[optimizer.schedule]`): a factor on the rates of
//! some networks at each iteration.

use serde::{Deserialize, Serialize};

use super::{Network, all_networks};

/// Learning-rate schedule: a factor on the rates of some networks (default all
/// three) at iteration k.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Schedule {
    /// `decay^(k - start)` after iteration `start`, 1 before.
    Exponential {
        /// Per-iteration factor in (0, 1].
        decay: f64,
        /// First iteration that decays.
        #[serde(default)]
        start: usize,
        /// Networks whose rate decays.
        #[serde(default = "all_networks")]
        networks: Vec<Network>,
    },
    /// `factor^floor(k / every)`.
    Step {
        /// Iterations between steps.
        every: usize,
        /// Factor per step in (0, 1].
        factor: f64,
        /// Networks whose rate decays.
        #[serde(default = "all_networks")]
        networks: Vec<Network>,
    },
}

impl Schedule {
    /// The learning-rate factor of `network` at (0-based) iteration `k`.
    pub fn factor(&self, network: Network, k: usize) -> f64 {
        match self {
            Schedule::Exponential { networks, .. } | Schedule::Step { networks, .. }
                if !networks.contains(&network) =>
            {
                1.0
            }
            Schedule::Exponential { decay, start, .. } => {
                decay.powf(k.saturating_sub(*start) as f64)
            }
            Schedule::Step { every, factor, .. } => factor.powf((k / every) as f64),
        }
    }
}

/// The schedule's factor for `network` at (0-based) iteration `k`: 1 without a schedule.
pub fn lr_factor(schedule: Option<&Schedule>, network: Network, k: usize) -> f64 {
    schedule.map_or(1.0, |s| s.factor(network, k))
}
