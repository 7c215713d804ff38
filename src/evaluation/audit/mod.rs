//! The audit (docs/design.md, "The audit: the controller against its worst
//! disturbance"): how robust a controller is, measured against the worst
//! disturbance a gradient search through the differentiable closed loop finds.
//!
//! - **Worst-case cost** from starts `x0`: `sup_w J_T(x0; w)`, `J_T = int_0^T
//!   [c(x, u(x)) - gamma^2 |w|^2] dt`, beside `J` with `w = 0`, with TPI's
//!   trained disturbance, the trained value `V(x0)` and the exact `V*(x0)`
//!   where it is known. The saddle point's controller has `sup J = V*`; the
//!   excess is what a controller's imperfection costs.
//! - **Attained L2 gain** from the operating point: `g(r) = sqrt(sup int c dt
//!   / int |w|^2 dt)` over signals of energy `r^2`, beside `gamma`, and the
//!   closed loop's H-infinity norm (exact for a linear loop, of the
//!   linearisation otherwise), which `g` approaches as `T` grows.
//!
//! Its rooms: the settings (`settings.rs`), the plant it runs on
//! (`plant.rs`), the step (`step.rs`), the worst-case cost (`worst.rs`),
//! the gain (`gain.rs`), the ascent through the differentiable rollout
//! (`search.rs`), what it found (`results.rs`), the maps of a 2-state plant
//! (`maps.rs`) and the controllers it drives (`controller.rs`).

pub mod controller;
mod gain;
mod maps;
mod plant;
mod results;
pub mod search;
mod settings;
mod step;
mod worst;

pub use controller::Controller;
pub use gain::gains;
pub use maps::{StateMap, state_maps};
pub use plant::{AuditPlant, ExactValue};
pub use results::{ControllerAudit, GainAudit, LoopNorm, StartAudit, WorstCase};
pub use settings::{AuditChoices, AuditSettings, DEFAULT_HORIZON, Starts, StepRule};
pub use worst::{WorstFound, worst_cost};

use std::sync::{Mutex, PoisonError};

use self::plant::problem;
use crate::experiment::Experiment;
use crate::foundation::compute::{BackendKind, Compute};
use crate::foundation::error::Result;
use crate::foundation::parallel::{in_pool, join};
use crate::iteration::closed_loop::{Disturbance, STEP_TOLERANCE, StepChoice};

/// What [`audit_all`] gives.
pub struct Audits {
    /// The plant audited on.
    pub target: AuditPlant,
    /// The starts, shared by every controller.
    pub starts: Vec<Vec<f64>>,
    /// The controllers, in order.
    pub controllers: Vec<Controller>,
    /// Their audits, in the same order.
    pub audits: Vec<ControllerAudit>,
}

/// Audit every controller on `experiment`, in `compute` (the controllers'
/// own: [`controller::compute_for`]). `progress` sees every ascent step.
pub fn audit_all(
    experiment: Experiment,
    controllers: Vec<Controller>,
    compute: Compute,
    settings: &AuditSettings,
    progress: &mut Progress,
) -> Result<Audits> {
    let target = AuditPlant::new(experiment, compute);
    let starts = target.starts(&settings.starts)?;
    // On a pool of the machine's threads: the searches and the tasks of a
    // batch run side by side on it, and the fused layers split their
    // products over it.
    let audits = in_pool(BackendKind::Flex, || {
        let (mut common, chosen) = common_step(&target, &controllers, settings, &starts);
        let faithful = settings.step == StepRule::Faithful;
        at_a_step_it_stands_behind(&mut common, faithful, |common| {
            controllers
                .iter()
                .zip(&chosen)
                .map(|(c, choice)| audit_at(&target, c, common, *choice, &starts, progress))
                .collect()
        })
    })?;
    Ok(Audits {
        target,
        starts,
        controllers,
        audits,
    })
}

/// `settings` at one step for all `controllers`, the finest any of them
/// needs (the given step where it is given), with what each one's choice
/// saw. A finer step is also a finer disturbance signal, which finds a
/// larger sup J, so controllers compare only at a common step.
pub fn common_step(
    target: &AuditPlant,
    controllers: &[Controller],
    settings: &AuditSettings,
    starts: &[Vec<f64>],
) -> (AuditSettings, Vec<Option<StepChoice>>) {
    let chosen: Vec<_> = controllers
        .iter()
        .map(|c| settings.for_controller(target, c, starts))
        .collect();
    let common = AuditSettings {
        dt: chosen
            .iter()
            .map(|(s, _)| s.dt)
            .fold(f64::INFINITY, f64::min),
        step: StepRule::Given,
        ..settings.clone()
    };
    (common, chosen.into_iter().map(|(_, c)| c).collect())
}

/// Halvings of the chosen step after the search, where the check at half
/// of it moved a figure by more than its tolerance.
const MAX_REFINEMENTS: usize = 2;

/// The audits `run` makes at `settings.dt`, where `faithful` made again at
/// half the step while their step check moves a figure by more than
/// [`STEP_TOLERANCE`], at most [`MAX_REFINEMENTS`] times; each halving is
/// a note of every audit.
fn at_a_step_it_stands_behind(
    settings: &mut AuditSettings,
    faithful: bool,
    mut run: impl FnMut(&AuditSettings) -> Result<Vec<ControllerAudit>>,
) -> Result<Vec<ControllerAudit>> {
    let mut halvings: Vec<String> = Vec::new();
    loop {
        let mut audits = run(settings)?;
        let worst = audits
            .iter()
            .max_by(|a, b| a.step_check.change().total_cmp(&b.step_check.change()));
        let change = worst.map_or(0.0, |a| a.step_check.change());
        if faithful && change > STEP_TOLERANCE && halvings.len() < MAX_REFINEMENTS {
            halvings.push(format!(
                "step: at dt = {} s halving it moved {}'s figures by {:.1}%, so the audit ran again at {} s",
                settings.dt,
                worst.map_or("", |a| a.label.as_str()),
                100.0 * change,
                settings.dt / 2.0
            ));
            settings.dt /= 2.0;
            continue;
        }
        for audit in &mut audits {
            audit.notes.splice(0..0, halvings.iter().cloned());
        }
        return Ok(audits);
    }
}

/// A progress callback: `(what, evaluations done, best value so far)`.
pub type Progress<'a> = dyn FnMut(&str, usize, f64) + Send + 'a;

/// Audit one controller, at its own step where the step is faithful
/// (halved after the search where its check asks).
pub fn audit(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    starts: &[Vec<f64>],
    progress: &mut Progress,
) -> Result<ControllerAudit> {
    let (mut settings, step_choice) = settings.for_controller(target, controller, starts);
    let faithful = settings.step == StepRule::Faithful;
    let audits = at_a_step_it_stands_behind(&mut settings, faithful, |settings| {
        Ok(vec![audit_at(
            target,
            controller,
            settings,
            step_choice,
            starts,
            progress,
        )?])
    })?;
    Ok(audits
        .into_iter()
        .next()
        .expect("one controller, one audit"))
}

/// Audit one controller at the step `settings` gives; `step_choice`: what
/// the faithful step's choice saw, where it made one.
fn audit_at(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    step_choice: Option<StepChoice>,
    starts: &[Vec<f64>],
    progress: &mut Progress,
) -> Result<ControllerAudit> {
    let start = std::time::Instant::now();
    let mut notes = Vec::new();
    let mut evaluations = 0;
    // A loop that is not finite at w = 0 is an error before any search.
    let j_zero = worst::cost_without_disturbance(target, controller, settings, starts)?;
    // The worst-case cost and the gain are independent searches: side by
    // side on the pool's threads (as the worst-case cost's rows end, its
    // batch shrinks to one task and the gain's searches fill the other
    // threads), both reporting to `progress`.
    let counted = Mutex::new(|what: &str, k: usize, best: f64| {
        evaluations += 1;
        progress(what, k, best);
    });
    let report = |what: &str, k: usize, best: f64| {
        (*counted.lock().unwrap_or_else(PoisonError::into_inner))(what, k, best)
    };
    let (worst_found, (gain_found, gain_notes)) = join(
        || {
            worst::worst_cost_from(
                target,
                controller,
                settings,
                starts,
                &j_zero,
                &mut |w, k, b| report(w, k, b),
            )
        },
        || {
            let mut notes = Vec::new();
            let found = gains(target, controller, settings, &mut notes, &mut |w, k, b| {
                report(w, k, b)
            });
            (found, notes)
        },
    );
    let WorstFound {
        starts: starts_audit,
        worst,
        signals: worst_signals,
        notes: worst_notes,
    } = worst_found;
    let (gains, gain_signals) = gain_found?;
    notes.extend(worst_notes);
    notes.extend(gain_notes);
    let x_e = target.plant.operating_point().state;
    let cost_at_rest = problem(target, controller, x_e, 1, settings.horizon())
        .rollout(&Disturbance::Zero)
        .0[0];
    let step_check = step::check_step(
        target,
        controller,
        settings,
        starts,
        (&starts_audit, &worst_signals),
        (&gains, &gain_signals),
    );
    notes.extend(step_check.note());
    Ok(ControllerAudit {
        label: controller.label.clone(),
        starts: starts_audit,
        gains,
        cost_at_rest,
        norm: target.loop_norm(&controller.law),
        worst,
        dt: settings.dt,
        step_choice,
        step_check,
        notes,
        evaluations,
        seconds: start.elapsed().as_secs_f64(),
    })
}
