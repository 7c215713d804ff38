//! `summary.json`, the end of a run as a file: written once by the run,
//! read back by sweeps (`sweep.csv`, the progress lines) and `tpi
//! reproduce`. One type writes and reads it; its keys are its fields.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::Summary;
use crate::evaluation::RiccatiComparison;
use crate::evaluation::exact::ExactComparison;
use crate::experiment::{Algorithm, Experiment};
use crate::foundation::error::Result;
use crate::foundation::json::{nan_if_null, sorted};
use crate::io::{Verdict, read_json};
use crate::iteration::optimizer::Average;
use crate::iteration::rollback::Event;
use crate::iteration::value_check::ValueCheck;
use crate::trainer::Trainer;

/// The file's name in a run folder.
pub const SUMMARY_FILE: &str = "summary.json";

/// `summary.json`: the run, its final losses, the verdict, and the errors
/// against the exact answer (the average's under `average`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SummaryFile {
    /// The experiment's name.
    pub experiment: String,
    /// TPI or DGPI.
    pub algorithm: Algorithm,
    /// The last iteration.
    pub iterations: usize,
    /// The run's seed.
    pub seed: u64,
    /// Wall time of the iterations of the last invocation.
    #[serde(deserialize_with = "nan_if_null")]
    pub wall_seconds: f64,
    /// Median milliseconds per iteration.
    #[serde(deserialize_with = "nan_if_null")]
    pub median_iteration_ms: f64,
    /// The last iteration's `mean|H|`.
    #[serde(deserialize_with = "nan_if_null")]
    pub final_mean_abs_h: f64,
    /// The last iteration's `mean H`.
    #[serde(deserialize_with = "nan_if_null")]
    pub final_mean_h: f64,
    /// The value check at the end.
    pub value_check: ValueCheck,
    /// Its costs again at half the step.
    pub value_check_step: StepSummary,
    /// Whether the run settled and its value is calibrated.
    pub verdict: Verdict,
    /// The rollbacks of the whole run.
    pub rollbacks: Vec<Event>,
    /// A linear plant's gains against the game Riccati equation's.
    #[serde(flatten)]
    pub riccati: Option<RiccatiComparison>,
    /// The networks against the plant's exact answer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exact: Option<ExactComparison>,
    /// The same errors of the averaged networks, where the run averages.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub average: Option<AverageSummary>,
}

/// The value check's costs at half its step.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StepSummary {
    /// The check's step (s).
    #[serde(deserialize_with = "nan_if_null")]
    pub dt: f64,
    /// The largest relative change of a cost at half the step.
    #[serde(deserialize_with = "nan_if_null")]
    pub change: f64,
    /// What to change where it is more than 1%.
    pub note: Option<String>,
}

/// The averaged networks' errors against the exact answer.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AverageSummary {
    /// The average's settings.
    pub setting: Average,
    /// The first iteration averaged.
    pub first_iteration: usize,
    /// The last.
    pub last_iteration: usize,
    /// Iterates averaged.
    pub iterates: u64,
    /// A linear plant's averaged gains against the game Riccati equation's.
    #[serde(flatten)]
    pub riccati: Option<RiccatiComparison>,
    /// The averaged networks against the exact answer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exact: Option<ExactComparison>,
}

impl SummaryFile {
    /// The file of a run that ended with `s`.
    pub fn of(experiment: &Experiment, trainer: &Trainer, s: &Summary) -> Self {
        let first = &s.answers[0];
        let average = match (trainer.averages(), s.answers.get(1)) {
            (Some(a), Some(answer)) => a.first.map(|first| AverageSummary {
                setting: a.kind,
                first_iteration: first,
                last_iteration: s.last.iteration,
                iterates: a.count,
                riccati: answer.riccati.clone(),
                exact: answer.exact.clone(),
            }),
            _ => None,
        };
        Self {
            experiment: experiment.name.clone(),
            algorithm: experiment.algorithm,
            iterations: s.last.iteration,
            seed: experiment.seed,
            wall_seconds: s.wall_seconds,
            median_iteration_ms: s.median_ms,
            final_mean_abs_h: s.last.mean_abs_h,
            final_mean_h: s.last.mean_h,
            value_check: s.final_check,
            value_check_step: StepSummary {
                dt: s.check_step.dt,
                change: s.check_step.change(),
                note: s.check_step.note(),
            },
            verdict: s.verdict.clone(),
            rollbacks: s.rollbacks.clone(),
            riccati: first.riccati.clone(),
            exact: first.exact.clone(),
            average,
        }
    }

    /// The text written: keys sorted, as `serde_json`'s maps hold them.
    pub fn to_text(&self) -> String {
        serde_json::to_string_pretty(&sorted(self)).expect("a summary serialises")
    }

    /// The summary in the run folder `run`.
    pub fn read(run: &Path) -> Result<Self> {
        read_json(&run.join(SUMMARY_FILE))
    }
}
