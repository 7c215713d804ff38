//! What an audit measured: per start, per amplitude, the loop's norm, the
//! worst case found, per controller.

use serde::Serialize;

use super::search::RowEnd;
use crate::iteration::closed_loop::{StepCheck, StepChoice};

/// One start's figures.
#[derive(Debug, Clone, Serialize)]
pub struct StartAudit {
    /// `x0`.
    pub state: Vec<f64>,
    /// `J` with `w = 0`.
    pub j_zero: f64,
    /// `J` with the trained disturbance network (TPI).
    pub j_trained_disturbance: Option<f64>,
    /// `sup J` found (infinite where unbounded).
    pub j_worst: f64,
    /// `sup J` found at `T / 2`.
    pub j_worst_half_horizon: Option<f64>,
    /// The trained value `V(x0)`.
    pub v_trained: Option<f64>,
    /// The exact `V*(x0)`.
    pub v_star: Option<f64>,
    /// How the search ended: `converged`, `budget` or `unbounded`.
    pub search: &'static str,
    /// Whether the worst disturbance drove the state out of the state set.
    pub left_state_set: bool,
}

/// The gain at one amplitude.
#[derive(Debug, Clone, Serialize)]
pub struct GainAudit {
    /// `r`.
    pub amplitude: f64,
    /// `g_T(r)`, the best over the restarts (infinite where unbounded).
    pub gain: f64,
    /// `g_{T/2}(r)`.
    pub gain_half_horizon: Option<f64>,
    /// `g` extrapolated to `T -> inf` (`g^2` linear in `1/T^2`), never below `g_T`.
    pub gain_extrapolated: Option<f64>,
    /// `int |w|^2 dt` of the worst signal (below `r^2` where `w_max` binds).
    pub energy: f64,
    /// How the best restart's search ended.
    pub search: &'static str,
    /// `g < gamma`: the attenuation level holds at this amplitude.
    pub below_gamma: bool,
}

/// The closed loop's H-infinity norm at the operating point.
#[derive(Debug, Clone, Serialize)]
pub struct LoopNorm {
    /// `|G|_inf` from `w` to `z`.
    pub value: f64,
    /// Exact (a linear plant under a linear controller), or the linearisation's.
    pub exact: bool,
}

/// The worst disturbance found from one start and the states it drives.
#[derive(Debug, Clone, Serialize)]
pub struct WorstCase {
    /// Which start (an index into `starts`).
    pub start: usize,
    /// Time of each sample (s).
    pub time: Vec<f64>,
    /// `w` per step, `[steps][q]`.
    pub disturbance: Vec<Vec<f64>>,
    /// `x` per sample, `[steps + 1][n]`.
    pub states: Vec<Vec<f64>>,
}

/// One controller's audit.
#[derive(Debug, Clone, Serialize)]
pub struct ControllerAudit {
    /// Its label.
    pub label: String,
    /// Per start.
    pub starts: Vec<StartAudit>,
    /// Per amplitude.
    pub gains: Vec<GainAudit>,
    /// `int c dt` from the operating point with `w = 0`: zero for a
    /// controller that holds it; otherwise `g(r)` grows like `1 / r` as the
    /// amplitude falls.
    pub cost_at_rest: f64,
    /// The loop's norm, where the loop is stable and linearisable.
    pub norm: Option<LoopNorm>,
    /// The start with the largest `sup J`.
    pub worst: Option<WorstCase>,
    /// The step it was audited at (s), and what chose it (`None`: given).
    pub dt: f64,
    /// What the faithful step's choice saw.
    pub step_choice: Option<StepChoice>,
    /// The figures again at half the step.
    pub step_check: StepCheck,
    /// Notes: a horizon that changes the answer, an unconverged ascent, a
    /// step too coarse.
    pub notes: Vec<String>,
    /// Rollouts with a backward made: each ascent's evaluations.
    pub evaluations: usize,
    /// Wall time of the audit (s).
    pub seconds: f64,
}

impl ControllerAudit {
    /// Mean and largest finite `sup J` over the starts, and how many are unbounded.
    pub fn worst_cost(&self) -> (f64, f64, usize) {
        let finite: Vec<f64> = self
            .starts
            .iter()
            .map(|s| s.j_worst)
            .filter(|v| v.is_finite())
            .collect();
        let mean = finite.iter().sum::<f64>() / finite.len().max(1) as f64;
        let max = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (mean, max, self.starts.len() - finite.len())
    }

    /// Mean and largest `(sup J - V*) / V*` where `V*` is known.
    pub fn excess(&self) -> Option<(f64, f64)> {
        let rel: Vec<f64> = self
            .starts
            .iter()
            .filter_map(|s| Some((s.j_worst - s.v_star?) / s.v_star?))
            .collect();
        (!rel.is_empty()).then(|| {
            (
                rel.iter().sum::<f64>() / rel.len() as f64,
                rel.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            )
        })
    }
}

/// The name of a search's end.
pub(super) fn end_name(end: RowEnd) -> &'static str {
    match end {
        RowEnd::Converged => "converged",
        RowEnd::Budget => "budget",
        RowEnd::Unbounded => "unbounded",
    }
}
