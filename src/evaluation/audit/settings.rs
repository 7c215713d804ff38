//! Every setting of an audit and its defaults.

use serde::{Deserialize, Serialize};

use super::search::AscentSettings;
use crate::experiment::Experiment;
use crate::iteration::closed_loop::{Horizon, Integrator};

/// What a caller (a sweep's `[after] audit`, `tpi reproduce`'s `--audit-*`)
/// changes from the defaults; each left out keeps its default.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AuditChoices {
    /// Starts of the worst-case cost (64).
    pub starts: Option<usize>,
    /// Evaluations per ascent (30).
    pub steps: Option<usize>,
    /// Horizon in seconds (10).
    pub horizon: Option<f64>,
    /// The step (s) instead of the faithful one.
    pub dt: Option<f64>,
}

/// Where the worst-case cost is searched from.
#[derive(Debug, Clone, PartialEq)]
pub enum Starts {
    /// Draws from the experiment's initial distribution with a seed.
    Drawn {
        /// How many.
        count: usize,
        /// The generator's seed.
        seed: u64,
    },
    /// Given states.
    Given(Vec<Vec<f64>>),
}

/// How the audit's step is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepRule {
    /// `dt` as given (`--dt`).
    Given,
    /// Per controller, the step faithful to its continuous loop
    /// ([`faithful_step`](crate::iteration::closed_loop::faithful_step)), at most `dt` and, for a controller from a run,
    /// the run's training step.
    Faithful,
}

/// Every setting of an audit.
#[derive(Debug, Clone, PartialEq)]
pub struct AuditSettings {
    /// Horizon `T` (s).
    pub horizon: f64,
    /// Step (s), the disturbance constant over each: the step itself
    /// (`StepRule::Given`) or the largest one allowed (`Faithful`).
    pub dt: f64,
    /// How the step is chosen.
    pub step: StepRule,
    /// Integrator.
    pub integrator: Integrator,
    /// Starts of the worst-case cost.
    pub starts: Starts,
    /// Signals searched per start and per amplitude (the first from `w = 0`
    /// or a constant, the rest random).
    pub restarts: usize,
    /// `|w_i| <= w_max_i`, where bounded.
    pub w_max: Option<Vec<f64>>,
    /// Amplitudes `r` of the gain search, `int |w|^2 dt = r^2`.
    pub amplitudes: Vec<f64>,
    /// Step budget and tolerance of each ascent.
    pub ascent: AscentSettings,
    /// Search the worst-case cost at `T / 2` too, for the note when the
    /// horizon changes it (the gain is always searched at `T / 2` too).
    pub horizon_check: bool,
}

/// Default horizon (s), starts, ascent steps and tolerance.
pub const DEFAULT_HORIZON: f64 = 10.0;
const DEFAULT_STARTS: usize = 64;
const DEFAULT_STEPS: usize = 30;
const DEFAULT_TOLERANCE: f64 = 1e-4;

impl AuditSettings {
    /// The defaults for `experiment` at horizon `horizon`: 64 starts drawn
    /// with seed 0; RK4 at each controller's faithful step, at most `T /
    /// 200` (and a run's training step); one restart; `w` bounded by the
    /// disturbance network's scale where it has one; amplitudes 1, 3, 10, 30
    /// and 100% of `w_max sqrt(T)` (a constant `w` at the bound), else 0.1
    /// and 1; 30 evaluations per ascent.
    pub fn defaults(experiment: &Experiment, horizon: f64) -> Self {
        let mut settings = Self {
            horizon,
            dt: horizon / 200.0,
            step: StepRule::Faithful,
            integrator: Integrator::Rk4,
            starts: Starts::Drawn {
                count: DEFAULT_STARTS,
                seed: 0,
            },
            restarts: 1,
            w_max: experiment.disturbance_bound(),
            amplitudes: Vec::new(),
            ascent: AscentSettings {
                steps: DEFAULT_STEPS,
                tolerance: DEFAULT_TOLERANCE,
            },
            horizon_check: false,
        };
        settings.amplitudes = settings.default_amplitudes();
        settings
    }

    /// The defaults with `choices` where given (a count of 0 keeps the default).
    pub fn chosen(experiment: &Experiment, choices: &AuditChoices) -> Self {
        let mut settings = Self::defaults(experiment, choices.horizon.unwrap_or(DEFAULT_HORIZON));
        if let Some(count) = choices.starts.filter(|c| *c > 0) {
            settings.starts = Starts::Drawn { count, seed: 0 };
        }
        if let Some(steps) = choices.steps.filter(|s| *s > 0) {
            settings.ascent.steps = steps;
        }
        if let Some(dt) = choices.dt {
            settings.dt = dt;
            settings.step = StepRule::Given;
        }
        settings
    }

    /// 1, 3, 10, 30 and 100% of `w_max sqrt(T)` where `w` is bounded, else 0.1 and 1.
    pub fn default_amplitudes(&self) -> Vec<f64> {
        match &self.w_max {
            Some(b) => {
                let top = b.iter().copied().fold(0.0, f64::max) * self.horizon.sqrt();
                [0.01, 0.03, 0.1, 0.3, 1.0]
                    .iter()
                    .map(|f| f * top)
                    .collect()
            }
            None => vec![0.1, 1.0],
        }
    }

    /// The rollout's horizon at the step `dt` (of a controller's audit, the
    /// step it chose).
    pub fn horizon(&self) -> Horizon {
        Horizon {
            dt: self.dt,
            steps: (self.horizon / self.dt).round().max(1.0) as usize,
            integrator: self.integrator,
        }
    }
}
