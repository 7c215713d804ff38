//! One point of a sweep (`tpi sweep point FILE i`): train it in its folder
//! (fresh, resumed from its newest checkpoint, or kept if its training is
//! done), run the sweep's evaluations on it, and write `point.json` last,
//! atomically: a point is finished exactly when that file exists, so a point
//! stopped anywhere is resumed, and a finished one is never run again.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};

use super::{After, Point, Sweep, value_text};
use crate::app::run::{Run, SUMMARY_FILE};
use crate::evaluation::audit::AuditSettings;
use crate::evaluation::robustness::parse_range;
use crate::evaluation::tracking;
use crate::foundation::error::{Error, Result};
use crate::io::controller::{ControllerSpec, audit_specs, vehicle_run};
use crate::io::write_atomic;
use crate::trainer::{Observer, checkpoint};

/// The file that marks a finished point, with its settings and evaluations.
pub const POINT_FILE: &str = "point.json";

/// What a finished point's evaluations measured.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Evaluations {
    /// Per slope of `eval`: `(slope in degrees, I_phi in degrees, I_y in m)`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub eval: Vec<(f64, f64, f64)>,
    /// Over the `robustness` range: the worst `I_phi`, `I_y`, and the
    /// slopes where the car left the model's range.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robustness: Option<RobustnessResult>,
    /// The audit: mean `J` with `w = 0`, mean and largest `sup J`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub audit: Option<AuditResult>,
}

/// The tracking over a slope range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobustnessResult {
    /// The worst `I_phi` (degrees).
    pub max_i_phi: f64,
    /// The worst `I_y` (m).
    pub max_i_y: f64,
    /// Slopes at which the car left the model's range.
    pub off_road: usize,
    /// The tracking's step (s): faithful to the loop (docs/design.md, "A faithful step").
    #[serde(default)]
    pub dt: f64,
    /// How far the figures moved at half the step.
    #[serde(default)]
    pub step_change: f64,
}

/// The audit's figures of the point's controller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AuditResult {
    /// Mean `J` over the starts with `w = 0`.
    pub j_zero: f64,
    /// Mean finite `sup J` over the starts.
    pub j_worst_mean: f64,
    /// Largest finite `sup J`.
    pub j_worst_max: f64,
    /// Starts with an unbounded `sup J`.
    pub unbounded: usize,
}

/// `point.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PointRecord {
    /// Its index in the sweep.
    pub index: usize,
    /// Its folder's name.
    pub name: String,
    /// `(setting, value)` per axis, as text.
    pub settings: Vec<(String, String)>,
    /// The evaluations.
    pub evaluations: Evaluations,
}

/// How a point call ended.
#[derive(Debug, Clone, PartialEq)]
pub enum PointOutcome {
    /// Finished before this call: nothing ran.
    AlreadyDone(PathBuf),
    /// Trained (or resumed) and evaluated now.
    Done(PathBuf),
}

/// The folder of a point in the sweep folder `out`.
pub fn folder(out: &Path, point: &Point) -> PathBuf {
    out.join(point.name())
}

/// Whether a point's folder holds a finished point.
pub fn finished(folder: &Path) -> bool {
    folder.join(POINT_FILE).is_file()
}

/// Run point `index` of `sweep` into the sweep folder `out`. `stop` and
/// `observer` as for [`Run::train`]; an interrupted point keeps its
/// checkpoint and the next call resumes it.
pub fn run(
    sweep: &Sweep,
    index: usize,
    out: &Path,
    stop: Option<&AtomicBool>,
    observer: &mut dyn Observer,
) -> Result<PointOutcome> {
    let point = sweep.point(index)?;
    let folder = folder(out, point);
    if finished(&folder) {
        return Ok(PointOutcome::AlreadyDone(folder));
    }
    train(point, &folder, stop, observer)?;
    let evaluations = evaluate(&sweep.after, &folder)?;
    let record = PointRecord {
        index,
        name: point.name().to_string(),
        settings: point
            .settings
            .iter()
            .map(|(k, v)| (k.clone(), value_text(v)))
            .collect(),
        evaluations,
    };
    let text = serde_json::to_string_pretty(&record).expect("a point record serialises");
    write_atomic(&folder.join(POINT_FILE), text.as_bytes())?;
    Ok(PointOutcome::Done(folder))
}

/// Train the point into `folder`: kept when its training is done (the
/// evaluations were what stopped), resumed from its newest checkpoint short
/// of the end (a final checkpoint without its summary, a stop between the
/// two, is run again from the one before), or fresh (a folder without a
/// checkpoint holds nothing worth keeping).
fn train(
    point: &Point,
    folder: &Path,
    stop: Option<&AtomicBool>,
    observer: &mut dyn Observer,
) -> Result<()> {
    let experiment = point.experiment.clone();
    let checkpoints = match folder.is_dir() {
        true => checkpoint::list(folder)?,
        false => Vec::new(),
    };
    let trained = checkpoints
        .last()
        .is_some_and(|(i, _)| *i >= experiment.iterations);
    if trained && folder.join(SUMMARY_FILE).is_file() {
        return Ok(());
    }
    let newest = checkpoints
        .into_iter()
        .rev()
        .find(|(i, _)| *i < experiment.iterations);
    let run = match newest {
        Some((_, checkpoint)) => {
            let saved = checkpoint::read_state(&checkpoint)?;
            Run::resume(&checkpoint, &saved, experiment, Some(folder), true, false)?
        }
        None => {
            if folder.exists() {
                std::fs::remove_dir_all(folder).map_err(|e| Error::io(folder, e))?;
            }
            let source = format!("point {} ({})", point.index, point.name());
            Run::start(experiment, &source, Some(folder), true, false)?
        }
    };
    run.train(stop, observer).map(|_| ())
}

/// The sweep's evaluations of the trained point in `folder`.
fn evaluate(after: &After, folder: &Path) -> Result<Evaluations> {
    let mut out = Evaluations::default();
    if !after.eval.is_empty() {
        let radians: Vec<f64> = after.eval.iter().map(|d| d.to_radians()).collect();
        let (run, _, law) = vehicle_run(folder)?;
        let (trajectories, _) = tracking::evaluate(&law, &run, &radians, None)?;
        out.eval = after
            .eval
            .iter()
            .zip(&trajectories)
            .map(|(d, t)| (*d, t.i_phi_degrees(), t.i_y()))
            .collect();
    }
    if let Some(range) = &after.robustness {
        let slopes = parse_range(range, "[after] `robustness`")?;
        let radians: Vec<f64> = slopes.iter().map(|d| d.to_radians()).collect();
        let (run, _, law) = vehicle_run(folder)?;
        let (trajectories, check) = tracking::evaluate(&law, &run, &radians, None)?;
        let worst = |f: &dyn Fn(&tracking::Trajectory) -> f64| {
            trajectories.iter().map(f).fold(0.0, f64::max)
        };
        out.robustness = Some(RobustnessResult {
            max_i_phi: worst(&|t| t.i_phi_degrees()),
            max_i_y: worst(&|t| t.i_y()),
            off_road: trajectories
                .iter()
                .filter(|t| t.stopped_at.is_some())
                .count(),
            dt: check.dt,
            step_change: check.change(),
        });
    }
    if let Some(audit) = &after.audit {
        let experiment = checkpoint::read_state(&checkpoint::resolve(folder)?)?.experiment;
        let settings = AuditSettings::chosen(&experiment, audit);
        let specs = [ControllerSpec::Trained(folder.to_path_buf())];
        let audits = audit_specs(&specs, experiment, &settings, &mut |_, _, _| {})?.audits;
        let a = &audits[0];
        let (j_worst_mean, j_worst_max, unbounded) = a.worst_cost();
        let j_zero = a.starts.iter().map(|s| s.j_zero).sum::<f64>() / a.starts.len().max(1) as f64;
        out.audit = Some(AuditResult {
            j_zero,
            j_worst_mean,
            j_worst_max,
            unbounded,
        });
    }
    Ok(out)
}
