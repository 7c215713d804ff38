//! Whether a run settled and whether its value is calibrated, read from its
//! `metrics.csv` (so a resumed run is judged whole): the line `tpi train` ends
//! with and `summary.json`'s `verdict` (docs/design.md, "What a run shows:
//! diagnostics and the value check"), and whether the trained controller beats
//! its start by the value check's worst-case estimate (docs/design.md, "The
//! best iterate and the start").

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::foundation::json::nan_if_null;

use super::learning::Metrics;
use super::significant;
use crate::foundation::error::Result;
use crate::iteration::value_check::ValueCheck;

/// The median `J / V` of a calibrated value lies in this range.
pub const CALIBRATED: [f64; 2] = [0.8, 1.25];

/// `mean|H| / mean l` below which a run's `H` has vanished.
pub const CONVERGED: f64 = 0.01;

/// How the end of a run stands.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Verdict {
    /// Iterations per block (a twentieth of the run).
    pub block: usize,
    /// The window judged: the last fifth of the run.
    pub window: usize,
    /// `mean|H|` over the window.
    #[serde(deserialize_with = "nan_if_null")]
    pub mean_abs_h: f64,
    /// `mean H / mean|H|` over the window (`H` one-signed: 1).
    #[serde(deserialize_with = "nan_if_null")]
    pub mean_h_share: f64,
    /// `mean|H| / mean l` over the window.
    #[serde(deserialize_with = "nan_if_null")]
    pub abs_h_over_l: f64,
    /// The lowest block mean of `mean|H|`.
    #[serde(deserialize_with = "nan_if_null")]
    pub best_block: f64,
    /// The largest rise: a block after the first fifth over the lowest
    /// block before it (a run that only falls: at most 1).
    #[serde(deserialize_with = "nan_if_null")]
    pub worst_rise: f64,
    /// No block after the first fifth above twice the lowest before it,
    /// and over the window `|mean H|` at most half of `mean|H|`, or
    /// `mean|H|` at most [`CONVERGED`] of `mean l` (the sign of a vanishing
    /// `H` says nothing).
    pub settled: bool,
    /// The end's value check: median `J / V` and quartiles.
    #[serde(deserialize_with = "nan_if_null")]
    pub check: [f64; 3],
    /// That median within [`CALIBRATED`].
    pub calibrated: bool,
    /// The worst-case estimate at the end and of the fresh networks
    /// (docs/design.md, "The best iterate and the start"), where both were made.
    #[serde(deserialize_with = "nan_if_null")]
    pub worst_estimate: Option<[f64; 2]>,
    /// The share of the state set's agents where the value's form is at
    /// its floor, over the window (a prior of form `one-plus` or `unit`).
    pub at_floor: Option<f64>,
}

/// The share of the state set at the floor above which the verdict says
/// the value is pressed against it.
pub const PRESSED: f64 = 0.5;

impl Verdict {
    /// The verdict on the run folder `run`, with the value check at its end
    /// and the one of the fresh networks.
    pub fn of(run: &Path, last: &ValueCheck, start: Option<&ValueCheck>) -> Result<Self> {
        let metrics = Metrics::read(run)?;
        let column = |name: &str| -> Vec<f64> {
            let i = metrics.column(name);
            metrics
                .rows
                .iter()
                .map(|r| i.and_then(|i| r.get(i).copied()).unwrap_or(f64::NAN))
                .collect()
        };
        let (abs, mean, utility) = (column("mean_abs_h"), column("mean_h"), column("mean_l"));
        let total = abs.len();
        let block = (total / 20).max(1);
        let window = (total / 5).max(1);
        let average = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let blocks: Vec<f64> = abs.chunks(block).map(average).collect();
        let best_block = blocks.iter().copied().fold(f64::INFINITY, f64::min);
        let mut lowest = f64::INFINITY;
        let mut worst_rise: f64 = 0.0;
        for (k, b) in blocks.iter().enumerate() {
            if k >= (blocks.len() / 5).max(1) {
                worst_rise = worst_rise.max(b / lowest);
            }
            lowest = lowest.min(*b);
        }
        let floor = column("floor_share");
        let at_floor = Some(average(&floor[total - window..])).filter(|v| v.is_finite());
        let mean_abs_h = average(&abs[total - window..]);
        let mean_h_share = average(&mean[total - window..]) / mean_abs_h;
        // `|mean l|`: a game's utility, `c - gamma^2 |w|^2`, can be negative on average.
        let abs_h_over_l = mean_abs_h / average(&utility[total - window..]).abs();
        let median = last.median_ratio;
        let check = [median, last.quartiles[0], last.quartiles[1]];
        Ok(Self {
            block,
            window,
            mean_abs_h,
            mean_h_share,
            best_block,
            worst_rise,
            abs_h_over_l,
            settled: worst_rise <= 2.0 && (mean_h_share.abs() <= 0.5 || abs_h_over_l <= CONVERGED),
            calibrated: (CALIBRATED[0]..=CALIBRATED[1]).contains(&median),
            check,
            worst_estimate: last
                .worst_estimate
                .zip(start.and_then(|s| s.worst_estimate))
                .map(|(end, start)| [end, start]),
            at_floor,
        })
    }

    /// One line for the end of `tpi train`.
    pub fn line(&self) -> String {
        let settled = format!(
            "{}: mean|H| {:.3e} over the last {} iterations ({:.3} of mean l), mean H {:+.2} of it; worst rise of a block of {} after the first fifth {:.2}x (best block {:.3e})",
            if self.settled {
                "settled"
            } else {
                "not settled"
            },
            self.mean_abs_h,
            self.window,
            self.abs_h_over_l,
            self.mean_h_share,
            self.block,
            self.worst_rise,
            self.best_block
        );
        let [median, low, high] = self.check;
        let worst = self.worst_estimate.map_or(String::new(), |[end, start]| {
            // A NaN end is a closed loop that diverged from some start.
            format!(
                "; worst-case estimate {} against {} at the start{}",
                significant(end, 5),
                significant(start, 5),
                if end.is_nan() {
                    ": the trained controller's loop DIVERGES from the check's starts and LOSES TO ITS START"
                } else if end > start {
                    ": the trained controller LOSES TO ITS START"
                } else {
                    ""
                }
            )
        });
        let floor = self.at_floor.map_or(String::new(), |share| {
            format!(", at its floor on {:.0}% of the state set", 100.0 * share)
        });
        let line = format!(
            "{settled}; value {}{floor}: median J/V {median:.2} (quartiles {low:.2}-{high:.2}) at the end{worst}",
            if self.calibrated {
                "calibrated"
            } else {
                "not calibrated"
            }
        );
        match self.advice() {
            Some(advice) => format!(
                "{line}
next: {advice}"
            ),
            None => line,
        }
    }

    /// What to change, where a part of the verdict fails, most pressing first.
    pub fn advice(&self) -> Option<String> {
        let loses = self
            .worst_estimate
            .is_some_and(|[end, start]| end.is_nan() || end > start);
        let mut advice = Vec::new();
        if loses {
            advice.push(
                "the start's controller is better than the trained one; audit both (`tpi audit -c RUN -c riccati`) and see docs/usage.md, \"When a run fails\"".to_string(),
            );
        }
        // A floor that holds where the residual already vanishes is the
        // answer (`nonlinear-exact`'s `V*` is its quadratic), not a press.
        let pressed = self
            .at_floor
            .filter(|share| *share > PRESSED && self.abs_h_over_l > CONVERGED);
        if let Some(share) = pressed {
            advice.push(format!(
                "the value sits at its form's floor (V = g(0) q: the network's output below 1e-3) on {:.0}% of the state set, so it learns nothing there; a lower floor lets it go lower: the default, `[value.prior] form = \"unit\"` with `floor = 0`, in place of `one-plus` (V >= c q) or a `unit` floor above 0 (docs/usage.md, \"When a run fails\")",
                100.0 * share
            ));
        }
        if self.worst_rise > 2.0 {
            advice.push(format!(
                "the value loss rose to {}x its best after the first fifth (learning.png shows where): lower `[optimizer] lr_value` (`--lr-value`), or keep the best iterate (`tpi export --weights best`)",
                significant(self.worst_rise, 3)
            ));
        } else if !self.settled && self.mean_h_share < 0.0 {
            // At the floor, the floor's advice above says it.
            if pressed.is_none() {
                advice.push(
                    "H stays below zero over the last fifth: the value cannot come down to the cost it is fitted to; a form with a floor keeps it up (`one-plus`: V >= c q; `unit`: V >= floor q), and the default, `[value.prior] form = \"unit\"` with `floor = 0`, lets it go lower (docs/usage.md, \"When a run fails\")".to_string(),
                );
            }
        } else if !self.settled {
            advice.push(
                "H stays above zero over the last fifth: the policies have not met at the saddle point; train longer (`--resume RUN --iterations N`) or lower the rates (`--lr-policy`, `--lr-disturbance`)".to_string(),
            );
        }
        if !self.calibrated && self.check[0].is_finite() {
            advice.push(format!(
                "V is not the cost the controller pays (median J/V {} outside 0.8-1.25): judge the controller by the cost (`tpi simulate`, `tpi audit`), not by V (docs/usage.md, \"When a run fails\")",
                significant(self.check[0], 3)
            ));
        }
        (!advice.is_empty()).then(|| advice.join("; "))
    }
}

#[cfg(test)]
mod tests {
    use super::Verdict;

    /// A run that passes every part of the verdict.
    fn passing() -> Verdict {
        Verdict {
            block: 100,
            window: 400,
            mean_abs_h: 1.0,
            mean_h_share: 0.0,
            abs_h_over_l: 0.1,
            best_block: 1.0,
            worst_rise: 1.0,
            settled: true,
            check: [1.0, 0.9, 1.1],
            calibrated: true,
            worst_estimate: Some([1.0, 2.0]),
            at_floor: Some(0.1),
        }
    }

    fn with_estimate(end: f64, start: f64) -> String {
        Verdict {
            check: [f64::NAN; 3],
            calibrated: false,
            worst_estimate: Some([end, start]),
            at_floor: None,
            ..passing()
        }
        .line()
    }

    /// Each failing part of the verdict says what to change; a run that
    /// passes says nothing more.
    #[test]
    fn a_failing_verdict_says_what_to_change() {
        let base = passing();
        assert_eq!(base.advice(), None);
        assert!(!base.line().contains("next:"));
        let below = Verdict {
            settled: false,
            mean_h_share: -0.84,
            ..base.clone()
        };
        assert!(below.advice().unwrap().contains("form = \"unit\""));
        let above = Verdict {
            settled: false,
            mean_h_share: 0.9,
            ..base.clone()
        };
        assert!(above.advice().unwrap().contains("--iterations N"));
        let rose = Verdict {
            settled: false,
            worst_rise: 3.9,
            ..base.clone()
        };
        assert!(rose.advice().unwrap().contains("lr_value"));
        let off = Verdict {
            calibrated: false,
            check: [2.0, 1.5, 2.5],
            ..base.clone()
        };
        assert!(off.advice().unwrap().contains("not the cost"));
        let floored = Verdict {
            settled: false,
            mean_h_share: -0.9,
            at_floor: Some(0.97),
            ..base.clone()
        };
        let advice = floored.advice().unwrap();
        assert!(
            advice.contains("floor") && advice.contains("97%"),
            "{advice}"
        );
        assert_eq!(advice.matches("form = \"unit\"").count(), 1, "{advice}");
        assert!(!advice.contains("above zero"), "{advice}");
        assert!(
            floored
                .line()
                .contains("at its floor on 97% of the state set")
        );
        // At the floor with a vanishing residual: the floor is the answer.
        let answered = Verdict {
            abs_h_over_l: 1e-4,
            settled: true,
            ..floored
        };
        assert!(
            !answered.advice().is_some_and(|a| a.contains("floor")),
            "{:?}",
            answered.advice()
        );
        let loses = Verdict {
            worst_estimate: Some([3.0, 2.0]),
            ..base
        };
        assert!(
            loses
                .line()
                .contains("next: the start's controller is better")
        );
    }

    /// A trained controller worse than its start, or whose loop diverged
    /// (a NaN estimate, which compares false with anything), says so.
    #[test]
    fn a_controller_that_loses_to_its_start_says_so() {
        assert!(!with_estimate(15.0, 15.5).contains("LOSES"));
        assert!(with_estimate(16.0, 15.5).contains("LOSES TO ITS START"));
        let diverged = with_estimate(f64::NAN, 15.5);
        assert!(
            diverged.contains("DIVERGES") && diverged.contains("LOSES"),
            "{diverged}"
        );
    }
}
