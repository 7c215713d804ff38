//! The worst-case cost: `sup_w J_T(x0; w)` from every start, by the
//! ascent, its first restart from the linearisation's worst disturbance,
//! and no less than what a run's trained disturbance pays.

use burn::module::Module;

use super::controller::{self, Controller};
use super::plant::{AuditPlant, problem};
use super::results::{StartAudit, WorstCase, end_name};
use super::search::{Ascent, Objective, Problem, RowEnd, ascend, clip, noise};
use super::{AuditSettings, Progress};
use crate::approximator::Approximator;
use crate::foundation::compute::to_vec;
use crate::foundation::error::{Error, Result};
use crate::iteration::closed_loop::{Disturbance, Horizon, LinearFeedback};
use crate::iteration::state_set::StateSpace;

/// The states of every row at every step, `[B][steps + 1][n]`.
fn host_states(states: Vec<burn::tensor::Tensor<2>>, rows: usize) -> Vec<Vec<Vec<f64>>> {
    let n = states[0].dims()[1];
    let all = to_vec(burn::tensor::Tensor::cat(states, 1));
    let per_row = all.len() / rows.max(1);
    (0..rows)
        .map(|r| {
            all[r * per_row..(r + 1) * per_row]
                .chunks(n)
                .map(<[f64]>::to_vec)
                .collect()
        })
        .collect()
}

/// `sup J` from every start (restart-major rows), its ascent; `trained`:
/// the signal a run's trained disturbance plays from each start over
/// `horizon`, which like `w = 0` bounds `sup J` from below ([`keep_known`]).
fn search_cost(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    (starts, trained): (&[Vec<f64>], Option<&[f64]>),
    horizon: Horizon,
    progress: &mut Progress,
    what: &str,
) -> (Ascent, Vec<Vec<Vec<f64>>>) {
    let restarts = settings.restarts.max(1);
    let rows = starts.len() * restarts;
    let x0: Vec<f64> = (0..restarts).flat_map(|_| starts.concat()).collect();
    let p = problem(target, controller, x0, rows, horizon);
    let per_row = horizon.steps * p.q();
    let sigma = settings
        .w_max
        .as_ref()
        .map_or(0.1, |b| 0.1 * b.iter().copied().fold(0.0, f64::max));
    let mut w = noise(rows, per_row, sigma, 1);
    let first = problem(target, controller, starts.concat(), starts.len(), horizon);
    w[..starts.len() * per_row].copy_from_slice(&linear_worst_case(target, &first, settings));
    let mut ascent = ascend(
        &p,
        Objective::Cost,
        w,
        &|_, s| clip(&settings.w_max, s),
        settings.ascent,
        &mut |k, best| progress(what, k, best),
    );
    if let Some(signal) = trained {
        keep_known(&mut ascent, signal, &first);
    }
    keep_known(&mut ascent, &vec![0.0; starts.len() * per_row], &first);
    let states = host_states(p.states_under(&ascent.w), rows);
    (ascent, states)
}

/// Where a known bounded signal pays more than every restart's search found
/// from a start, that signal takes the first restart's place: `sup J` is at
/// least the largest cost a bounded signal is known to reach. The signals
/// known are the run's trained disturbance, played along its own loop, and
/// `w = 0`. A saturated law gives the ascent little slope: on the blended
/// value's greedy law the search alone stopped below the trained
/// disturbance's cost at 54 of 64 starts (docs/results.md, "The blended
/// value"), and a search cut short can end below `J(w = 0)`. Searching from
/// the trained signal instead found less than the search from `w*` at
/// other starts of the default's law.
fn keep_known(ascent: &mut Ascent, signal: &[f64], first: &Problem) {
    let (count, per_row) = (first.rows, first.horizon.steps * first.q());
    for (s, j) in first.cost_under(signal).into_iter().enumerate() {
        let best = best_restart(&ascent.value, count, s);
        if j.is_finite() && j > ascent.j[best] {
            let row = s * per_row..(s + 1) * per_row;
            let energy = first.horizon.dt * signal[row.clone()].iter().map(|v| v * v).sum::<f64>();
            ascent.w[row.clone()].copy_from_slice(&signal[row]);
            (ascent.value[s], ascent.j[s], ascent.energy[s]) = (j, j, energy);
            ascent.end[s] = ascent.end[best];
        }
    }
}

/// The first restart's signals: the linearisation's worst disturbance `w* =
/// L (x - x_e)` along the closed loop it drives, within the bound (a start
/// near the answer for a controller near the linearisation's); zero where
/// the linearisation has no game Riccati solution.
fn linear_worst_case(target: &AuditPlant, p: &Problem, settings: &AuditSettings) -> Vec<f64> {
    let (b, k, q) = (p.rows, p.horizon.steps, p.q());
    let Ok(parts) = controller::riccati_gain(&target.experiment) else {
        return vec![0.0; b * k * q];
    };
    let feedback = LinearFeedback::new(
        parts.disturbance_gain,
        &parts.state,
        vec![0.0; q],
        None,
        &target.compute,
    );
    let states = p.rollout(&Disturbance::Linear(&feedback)).1;
    signal_along(&states, k, |x| feedback.forward(x), settings)
        .unwrap_or_else(|| vec![0.0; b * k * q])
}

/// The signal a feedback disturbance `w(x)` plays along the `states` of
/// the closed loop it drove (`steps + 1` of them), within the bound,
/// row-major `[B][steps][q]`; `None` where it is not finite.
fn signal_along(
    states: &[burn::tensor::Tensor<2>],
    steps: usize,
    forward: impl Fn(burn::tensor::Tensor<2>) -> burn::tensor::Tensor<2>,
    settings: &AuditSettings,
) -> Option<Vec<f64>> {
    // The feedback at every step but the last, `[B, steps * q]`: the signal's layout.
    let per_step: Vec<_> = states[..steps].iter().map(|x| forward(x.clone())).collect();
    let mut w = to_vec(burn::tensor::Tensor::cat(per_step, 1));
    if w.iter().any(|v| !v.is_finite()) {
        return None;
    }
    clip(&settings.w_max, &mut w);
    Some(w)
}

/// The first `steps` steps of each of the `rows` rows of `signal`
/// (`[rows][..][q]`).
fn first_steps(signal: &[f64], rows: usize, steps: usize, q: usize) -> Vec<f64> {
    let per_row = signal.len() / rows.max(1);
    signal
        .chunks(per_row)
        .flat_map(|row| row[..steps * q].iter().copied())
        .collect()
}

/// The best restart of start `s` among `starts` rows per restart.
fn best_restart(values: &[f64], count: usize, s: usize) -> usize {
    (0..values.len() / count.max(1))
        .map(|r| r * count + s)
        .max_by(|a, b| values[*a].total_cmp(&values[*b]))
        .expect("one restart at least")
}

/// The first sample where a rollout of `rows` rows is not finite: `(row, step)`.
fn first_failure(states: &[Vec<Vec<f64>>]) -> Option<(usize, usize)> {
    let steps = states.first()?.len();
    (0..steps).find_map(|k| {
        states
            .iter()
            .position(|row| row[k].iter().any(|v| !v.is_finite()))
            .map(|r| (r, k))
    })
}

/// What the search for the worst-case cost found from every start.
pub struct WorstFound {
    /// Each start's audit.
    pub starts: Vec<StartAudit>,
    /// The worst start's trajectory, where a start's sup J is finite.
    pub worst: Option<WorstCase>,
    /// Each start's worst signal (its best restart's), `[starts][steps][q]`.
    pub signals: Vec<f64>,
    /// What the search could not settle.
    pub notes: Vec<String>,
}

/// The worst-case cost from every start, and the worst start's trajectory.
pub fn worst_cost(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    starts: &[Vec<f64>],
    progress: &mut Progress,
) -> Result<WorstFound> {
    let j_zero = cost_without_disturbance(target, controller, settings, starts)?;
    Ok(worst_cost_from(
        target, controller, settings, starts, &j_zero, progress,
    ))
}

/// `J` from every start with `w = 0`; an error naming the first start
/// whose closed loop is not finite (nothing else is worth searching then).
pub(super) fn cost_without_disturbance(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    starts: &[Vec<f64>],
) -> Result<Vec<f64>> {
    let horizon = settings.horizon();
    let count = starts.len();
    let p = problem(target, controller, starts.concat(), count, horizon);
    let (j, states) = p.rollout(&Disturbance::Zero);
    if j.iter().all(|v| v.is_finite()) {
        return Ok(j);
    }
    let states = host_states(states, count);
    let (row, step) = first_failure(&states).unwrap_or((0, horizon.steps));
    Err(Error::input(format!(
        "`{}` under {}: the closed loop is not finite from start {} (x0 = {:?}) at t = {:.3} s with w = 0: the plant's formulas overflow there",
        target.experiment.name,
        controller.label,
        row + 1,
        starts[row],
        step as f64 * horizon.dt
    )))
}

/// [`worst_cost`] given `J` with `w = 0` from each start (finite).
pub(super) fn worst_cost_from(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    starts: &[Vec<f64>],
    j_zero: &[f64],
    progress: &mut Progress,
) -> WorstFound {
    let horizon = settings.horizon();
    let count = starts.len();
    let n = target.plant.dims().n;
    let p = problem(target, controller, starts.concat(), count, horizon);
    // One rollout of the trained disturbance: its J, and the signal it plays.
    let disturbance = controller.disturbance.as_ref().map(|d| d.valid());
    let (trained, signal) = match &disturbance {
        Some(d) => {
            let (j, states) = p.rollout(&Disturbance::Feedback(d));
            let signal = signal_along(&states, horizon.steps, |x| d.forward(x), settings);
            (Some(j), signal)
        }
        None => (None, None),
    };
    let values = controller.value.as_ref().map(|v| {
        let x =
            target
                .compute
                .tensor_on(starts.concat(), count, n, &target.compute.autodiff_device());
        to_vec(v.forward(x))
    });
    let (ascent, states) = search_cost(
        target,
        controller,
        settings,
        (starts, signal.as_deref()),
        horizon,
        progress,
        &format!("{}: sup J", controller.label),
    );
    let half = settings.horizon_check.then(|| {
        let half = Horizon {
            steps: (horizon.steps / 2).max(1),
            ..horizon
        };
        let signal = signal
            .as_ref()
            .map(|w| first_steps(w, count, half.steps, target.plant.dims().q));
        search_cost(
            target,
            controller,
            settings,
            (starts, signal.as_deref()),
            half,
            progress,
            &format!("{}: sup J at T/2", controller.label),
        )
        .0
    });
    let v_star = target.v_star();
    let space = StateSpace::new(&target.experiment.state_set);
    let mut audits = Vec::with_capacity(count);
    let (mut budget, mut horizon_sensitive) = (0, 0);
    for s in 0..count {
        let best = best_restart(&ascent.value, count, s);
        let end = ascent.end[best];
        let j_worst = match end {
            RowEnd::Unbounded => f64::INFINITY,
            _ => ascent.j[best],
        };
        let j_half = half.as_ref().map(|h| h.j[best_restart(&h.value, count, s)]);
        if let Some(jh) = j_half
            && j_worst.is_finite()
            && (j_worst - jh).abs() > 0.01 * j_worst.abs()
        {
            horizon_sensitive += 1;
        }
        budget += usize::from(end == RowEnd::Budget);
        audits.push(StartAudit {
            state: starts[s].clone(),
            j_zero: j_zero[s],
            j_trained_disturbance: trained.as_ref().map(|t| t[s]),
            j_worst,
            j_worst_half_horizon: j_half,
            v_trained: values.as_ref().map(|v| v[s]),
            v_star: v_star.as_ref().map(|f| f(&starts[s])),
            search: end_name(end),
            left_state_set: !states[best].iter().all(|x| space.contains(x)),
        });
    }
    let mut notes = Vec::new();
    if budget > 0 {
        notes.push(format!(
            "sup J: the ascent had not converged in {} evaluations at {budget} of {count} starts (raise --steps)",
            settings.ascent.steps
        ));
    }
    if horizon_sensitive > 0 {
        notes.push(format!(
            "sup J: at {horizon_sensitive} of {count} starts the value at T = {} s differs from T/2's by more than 1%: a longer --horizon may change it",
            horizon.time()
        ));
    }
    let q = target.plant.dims().q;
    let per_row = horizon.steps * q;
    let best_signal = |s: usize| {
        let best = best_restart(&ascent.value, count, s);
        &ascent.w[best * per_row..(best + 1) * per_row]
    };
    let signals: Vec<f64> = (0..count).flat_map(|s| best_signal(s).to_vec()).collect();
    let worst = (0..count)
        .filter(|s| audits[*s].j_worst.is_finite())
        .max_by(|a, b| audits[*a].j_worst.total_cmp(&audits[*b].j_worst))
        .map(|s| WorstCase {
            start: s,
            time: (0..=horizon.steps).map(|k| k as f64 * horizon.dt).collect(),
            disturbance: best_signal(s).chunks(q).map(<[f64]>::to_vec).collect(),
            states: states[best_restart(&ascent.value, count, s)].clone(),
        });
    WorstFound {
        starts: audits,
        worst,
        signals,
        notes,
    }
}
