//! The attained L2 gain from the operating point: `g_T(r)` per amplitude
//! at `T` and `T / 2`, extrapolated in `T`.

use std::sync::{Mutex, PoisonError};

use super::plant::{AuditPlant, problem};
use super::results::{GainAudit, end_name};
use super::search::{Objective, RowEnd, ascend, clip, noise};
use super::{AuditSettings, Controller, Progress};
use crate::foundation::error::Result;
use crate::foundation::parallel::join;
use crate::iteration::closed_loop::Horizon;

/// The signals a gain search starts from, for restart `k` of `restarts`: a
/// constant, one period of a sine over the horizon, the linearised loop's
/// worst input where there is one, then noise.
fn gain_start(
    k: usize,
    steps: usize,
    q: usize,
    dt: f64,
    linear: Option<&[f64]>,
    seed: u64,
) -> Vec<f64> {
    let period = steps as f64 * dt;
    match (k, linear) {
        (0, _) => vec![1.0; steps * q],
        (1, _) => (0..steps * q)
            .map(|i| (2.0 * std::f64::consts::PI * (i / q) as f64 * dt / period).sin() + 0.5)
            .collect(),
        (2, Some(linear)) => linear.to_vec(),
        _ => noise(1, steps * q, 1.0, seed + k as u64),
    }
}

/// `g_T(r)` per amplitude at `horizon` (the best restart): `(gain, energy,
/// end, signal)`.
fn search_gain(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    horizon: Horizon,
    progress: &mut Progress,
    what: &str,
) -> Vec<(f64, f64, RowEnd, Vec<f64>)> {
    let amplitudes = &settings.amplitudes;
    let restarts = settings.restarts.max(3);
    let rows = amplitudes.len() * restarts;
    let x_e = target.plant.operating_point().state;
    let x0: Vec<f64> = (0..rows).flat_map(|_| x_e.clone()).collect();
    let p = problem(target, controller, x0, rows, horizon);
    let q = p.q();
    let dt = horizon.dt;
    let linear = target.linear_worst_input(&controller.law, horizon);
    let w: Vec<f64> = (0..rows)
        .flat_map(|row| gain_start(row % restarts, horizon.steps, q, dt, linear.as_deref(), 7))
        .collect();
    let project = |row: usize, s: &mut [f64]| {
        let r = amplitudes[row / restarts];
        let norm = (dt * s.iter().map(|v| v * v).sum::<f64>()).sqrt();
        if norm > 0.0 {
            s.iter_mut().for_each(|v| *v *= r / norm);
        }
        clip(&settings.w_max, s);
    };
    let ascent = ascend(
        &p,
        Objective::Gain,
        w,
        &project,
        settings.ascent,
        &mut |k, best| progress(what, k, best),
    );
    let per_row = horizon.steps * q;
    (0..amplitudes.len())
        .map(|a| {
            (0..restarts)
                .map(|k| {
                    let row = a * restarts + k;
                    let gain = match ascent.end[row] {
                        RowEnd::Unbounded => f64::INFINITY,
                        _ => (ascent.value[row] / ascent.energy[row]).max(0.0).sqrt(),
                    };
                    (gain, ascent.energy[row], ascent.end[row], row)
                })
                .max_by(|x, y| x.0.total_cmp(&y.0))
                .map(|(gain, energy, end, row)| {
                    let signal = ascent.w[row * per_row..(row + 1) * per_row].to_vec();
                    (gain, energy, end, signal)
                })
                .expect("three restarts")
        })
        .collect()
}

/// The attained gain at every amplitude, at `T` and `T / 2`, extrapolated,
/// and each amplitude's worst signal at `T`, `[amplitudes][steps][q]`.
pub fn gains(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    notes: &mut Vec<String>,
    progress: &mut Progress,
) -> Result<(Vec<GainAudit>, Vec<f64>)> {
    if settings.amplitudes.is_empty() {
        return Ok((Vec::new(), Vec::new()));
    }
    let horizon = settings.horizon();
    let gamma = target.gamma();
    // The two horizons' searches are independent: side by side on the
    // pool's threads (each batch is one task of 15 rows by default), both
    // reporting to `progress`.
    let progress = Mutex::new(progress);
    let report = |what: &str, k: usize, best: f64| {
        (*progress.lock().unwrap_or_else(PoisonError::into_inner))(what, k, best)
    };
    let search = |horizon: Horizon, what: &str| {
        search_gain(
            target,
            controller,
            settings,
            horizon,
            &mut |w, k, b| report(w, k, b),
            &format!("{}: {what}", controller.label),
        )
    };
    let half = Horizon {
        steps: horizon.steps / 2,
        ..horizon
    };
    let (full, half) = join(
        || search(horizon, "gain"),
        || (horizon.steps >= 2).then(|| search(half, "gain at T/2")),
    );
    let mut out = Vec::new();
    let mut signals = Vec::new();
    // One note per kind, listing its amplitudes.
    let (mut horizon_sensitive, mut budget) = (Vec::new(), Vec::new());
    for (a, (gain, energy, end, signal)) in full.into_iter().enumerate() {
        signals.extend(signal);
        let gain_half = half.as_ref().map(|h| h[a].0);
        let extrapolated = gain_half.map(|gh| {
            let g2 = (4.0 * gain * gain - gh * gh) / 3.0;
            g2.max(gain * gain).sqrt()
        });
        let r = format!("{:.4}", settings.amplitudes[a]);
        if let Some(gh) = gain_half
            && gain.is_finite()
            && (gain - gh).abs() > 0.01 * gain
        {
            horizon_sensitive.push(format!("{r} ({gain:.4} against {gh:.4})"));
        }
        if end == RowEnd::Budget {
            budget.push(r);
        }
        let best = extrapolated.unwrap_or(gain);
        out.push(GainAudit {
            amplitude: settings.amplitudes[a],
            gain,
            gain_half_horizon: gain_half,
            gain_extrapolated: extrapolated,
            energy,
            search: end_name(end),
            below_gamma: best < gamma,
        });
    }
    if !horizon_sensitive.is_empty() {
        notes.push(format!(
            "gain: at r = {} the gain at T = {} s differs from T/2's by more than 1%, so the extrapolation in T is the better estimate",
            horizon_sensitive.join(", "),
            horizon.time()
        ));
    }
    if !budget.is_empty() {
        notes.push(format!(
            "gain: the ascent had not converged in {} evaluations at r = {} (raise --steps)",
            settings.ascent.steps,
            budget.join(", ")
        ));
    }
    Ok((out, signals))
}
