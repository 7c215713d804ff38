//! The step an audit runs at (docs/design.md, "A faithful step"): each
//! controller's faithful step, halved
//! while the loop's costs move at half of it, and the check of every figure at
//! half the chosen step.

use super::plant::{AuditPlant, problem};
use super::results::{GainAudit, StartAudit};
use super::{AuditSettings, Controller, StepRule, controller};
use crate::foundation::parallel::join;
use crate::iteration::closed_loop::{
    Disturbance, Horizon, LinearFeedback, STEP_TOLERANCE, StepCheck, StepChoice, faithful_step,
};

impl AuditSettings {
    /// The settings for `controller`: its faithful step where the rule is
    /// [`StepRule::Faithful`], with what the choice saw.
    pub(super) fn for_controller(
        &self,
        target: &AuditPlant,
        controller: &Controller,
        starts: &[Vec<f64>],
    ) -> (Self, Option<StepChoice>) {
        if self.step == StepRule::Given {
            return (self.clone(), None);
        }
        let mut states = vec![target.plant.operating_point().state];
        states.extend(starts.iter().take(STEP_STATES).cloned());
        let cap = controller
            .trained_step
            .map_or(self.dt, |trained| self.dt.min(trained));
        let choice = faithful_step(
            target.plant.as_ref(),
            &controller.law,
            &states,
            self.integrator,
            cap,
            &target.compute,
        );
        // A whole number of steps over the horizon, none longer than the
        // choice; halved while the loop's costs from the starts, with `w =
        // 0` and under the linearisation's worst disturbance, move by more
        // than half the tolerance at half the step.
        let mut settings = self.clone();
        let mut dt = choice.dt;
        for _ in 0..=MAX_HALVINGS {
            let steps = (self.horizon / dt).ceil().max(1.0);
            settings.dt = self.horizon / steps;
            let horizon = settings.horizon();
            let half = Horizon {
                dt: horizon.dt / 2.0,
                steps: 2 * horizon.steps,
                ..horizon
            };
            // Side by side on the pool's threads.
            let (at, halved) = join(
                || step_figures(target, controller, starts, horizon),
                || step_figures(target, controller, starts, half),
            );
            let check = StepCheck {
                dt: horizon.dt,
                figures: at
                    .into_iter()
                    .zip(halved)
                    .map(|((what, a), (_, b))| (what, a, b))
                    .collect(),
            };
            if check.change() <= STEP_TOLERANCE / 2.0 {
                break;
            }
            dt = settings.dt / 2.0;
        }
        (settings, Some(choice))
    }
}

/// Halvings of the step the audit's pre-check may make.
const MAX_HALVINGS: usize = 3;

/// What the step's choice compares at a step and at half of it: the mean
/// `J` from `starts` with `w = 0` and under the linearisation's worst
/// disturbance `L (x - x_e)` (zero where it has none), and, where `w` is
/// bounded, the largest `J` under that disturbance driven into its bound,
/// `w_max tanh(SHARP L (x - x_e) / w_max)`: the bang-bang signal that a
/// worst case against a saturated law tends to be, which excites the loop's
/// fast modes as the mean under the linear one does not (docs/performance.md,
/// "At a step it can defend"). Forward rollouts only.
fn step_figures(
    target: &AuditPlant,
    controller: &Controller,
    starts: &[Vec<f64>],
    horizon: Horizon,
) -> Vec<(String, f64)> {
    let p = problem(target, controller, starts.concat(), starts.len(), horizon);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let zero = mean(&p.rollout(&Disturbance::Zero).0);
    let mut figures = vec![("J(w=0) mean".to_string(), zero)];
    let Ok(parts) = controller::riccati_gain(&target.experiment) else {
        figures.push(("J(linear worst w) mean".into(), zero));
        return figures;
    };
    let q = target.plant.dims().q;
    let bound = target.experiment.disturbance_bound();
    let feedback = |scale: f64| {
        LinearFeedback::new(
            &parts.disturbance_gain * scale,
            &parts.state,
            vec![0.0; q],
            bound.clone(),
            &target.compute,
        )
    };
    let linear = p.rollout(&Disturbance::Linear(&feedback(1.0))).0;
    figures.push(("J(linear worst w) mean".into(), mean(&linear)));
    if bound.is_some() {
        let sharp = p.rollout(&Disturbance::Linear(&feedback(SHARP))).0;
        let max = sharp.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        figures.push(("J(bang-bang linear worst w) max".into(), max));
    }
    figures
}

/// The gain that drives the linearisation's worst disturbance into its
/// bound for the step's choice.
const SHARP: f64 = 100.0;

/// Starts (beside `x_e`) whose loop linearisations choose the step.
const STEP_STATES: usize = 8;

/// Each step's value held over two half steps: `[B][steps][q]` to `[B][2 steps][q]`.
fn upsample(w: &[f64], q: usize) -> Vec<f64> {
    w.chunks(q)
        .flat_map(|s| [s, s])
        .flatten()
        .copied()
        .collect()
}

/// The figures again at half the step (forward rollouts only): `J` with `w
/// = 0` and under each start's worst signal, and each amplitude's gain
/// under its worst signal, each held over two half steps.
pub(super) fn check_step(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    starts: &[Vec<f64>],
    (audits, worst): (&[StartAudit], &[f64]),
    (gains, gain_signals): (&[GainAudit], &[f64]),
) -> StepCheck {
    let horizon = settings.horizon();
    let half = Horizon {
        dt: horizon.dt / 2.0,
        steps: 2 * horizon.steps,
        ..horizon
    };
    let q = target.plant.dims().q;
    let count = starts.len();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let p = problem(target, controller, starts.concat(), count, half);
    let zero = p.rollout(&Disturbance::Zero).0;
    let mut figures = vec![(
        "J(w=0) mean".to_string(),
        mean(&audits.iter().map(|s| s.j_zero).collect::<Vec<_>>()),
        mean(&zero),
    )];
    let finite: Vec<usize> = (0..count)
        .filter(|s| audits[*s].j_worst.is_finite())
        .collect();
    if !finite.is_empty() {
        let j_half = p.cost_under(&upsample(worst, q));
        let pick = |v: &dyn Fn(usize) -> f64| finite.iter().map(|s| v(*s)).collect::<Vec<_>>();
        let at = pick(&|s| audits[s].j_worst);
        let halved = pick(&|s| j_half[s]);
        let max = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        figures.push(("sup J mean".into(), mean(&at), mean(&halved)));
        figures.push(("sup J max".into(), max(&at), max(&halved)));
    }
    let finite_gains: Vec<usize> = (0..gains.len())
        .filter(|a| gains[*a].gain.is_finite())
        .collect();
    if !finite_gains.is_empty() {
        let x_e = target.plant.operating_point().state;
        let rows = gains.len();
        let x0: Vec<f64> = (0..rows).flat_map(|_| x_e.clone()).collect();
        let j_half =
            problem(target, controller, x0, rows, half).cost_under(&upsample(gain_signals, q));
        let gamma_sq = target.gamma().powi(2);
        for a in finite_gains {
            let g = &gains[a];
            let halved = ((j_half[a] + gamma_sq * g.energy) / g.energy)
                .max(0.0)
                .sqrt();
            figures.push((format!("g(r = {:.4})", g.amplitude), g.gain, halved));
        }
    }
    StepCheck {
        dt: horizon.dt,
        figures,
    }
}
