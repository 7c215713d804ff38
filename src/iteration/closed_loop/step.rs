//! The step a rollout can trust (docs/design.md, "A faithful step"). A stiff
//! law (a greedy law's steering switches within millimetres of the lane)
//! makes an explicit integrator's step decide the answer, as it did for the
//! vehicle's greedy laws at RK4's 0.05 s. The step is chosen from the closed
//! loop's linearisations, `d/dx F(x, u(x), 0)` by central differences at a
//! few states, so that `h lambda` lies well inside the integrator's
//! stability region for every eigenvalue, and then checked: the figures at
//! `h / 2` must agree with those at `h` to 1%.

use nalgebra::{Complex, DMatrix};
use serde::Serialize;

use super::law::Law;
use super::rollout::Integrator;
use crate::foundation::compute::{Compute, to_vec};
use crate::problem::plant::Plant;

/// The share of the stability limit a first step uses: `h |lambda|` at 90%
/// of the distance to the region's edge along `lambda`'s ray; the caller's
/// check at half the step then halves it while the figures move.
const MARGIN: f64 = 0.9;

/// How much the figures may move when the step is halved.
pub const STEP_TOLERANCE: f64 = 0.01;

/// `|R(z)|`, the integrator's amplification of `z = h lambda`.
fn amplification(integrator: Integrator, z: Complex<f64>) -> f64 {
    let one = Complex::new(1.0, 0.0);
    match integrator {
        Integrator::Euler => (one + z).norm(),
        Integrator::Rk4 => {
            let z2 = z * z;
            (one + z + z2 / 2.0 + z2 * z / 6.0 + z2 * z2 / 24.0).norm()
        }
    }
}

/// The largest `t` with `|R(t lambda / |lambda|)| <= 1` on `[0, t]` (the
/// stability region's edge along the ray), or, for a mode that grows in
/// continuous time too, the reach of the integrator's accuracy there
/// (`|h lambda| <= 1`): such a mode is followed, not damped.
fn reach(integrator: Integrator, direction: Complex<f64>) -> f64 {
    if direction.re >= -1e-9 {
        return 1.0;
    }
    // Scan out to the first amplification above 1, then bisect.
    let (mut low, mut high) = (0.0, 0.0);
    let mut t = 0.05;
    while t < 10.0 {
        if amplification(integrator, direction * t) > 1.0 {
            high = t;
            break;
        }
        low = t;
        t += 0.05;
    }
    if high == 0.0 {
        return 10.0;
    }
    for _ in 0..40 {
        let mid = 0.5 * (low + high);
        if amplification(integrator, direction * mid) > 1.0 {
            high = mid;
        } else {
            low = mid;
        }
    }
    low
}

/// The largest step that keeps `h lambda` within [`MARGIN`] of the
/// stability region for every eigenvalue (infinite with none).
pub fn stable_step(integrator: Integrator, eigenvalues: &[Complex<f64>]) -> f64 {
    eigenvalues
        .iter()
        .filter(|l| l.norm() > 1e-12)
        .map(|l| MARGIN * reach(integrator, l / l.norm()) / l.norm())
        .fold(f64::INFINITY, f64::min)
}

/// `d/dx F(x, u(x), 0)` at each of `states` by central differences of
/// relative size `1e-4`, in one batch of `2 n` rows per state (no autodiff).
fn loop_jacobians(
    plant: &dyn Plant,
    law: &Law,
    states: &[Vec<f64>],
    compute: &Compute,
) -> Vec<DMatrix<f64>> {
    let n = plant.dims().n;
    let q = plant.dims().q;
    let size = |v: f64| 1e-4 * v.abs().max(1.0);
    let rows: Vec<f64> = states
        .iter()
        .flat_map(|x| {
            (0..2 * n).flat_map(move |r| {
                let mut y = x.clone();
                let h = size(x[r / 2]);
                y[r / 2] += if r % 2 == 0 { h } else { -h };
                y
            })
        })
        .collect();
    let count = states.len() * 2 * n;
    let x = compute.tensor(rows, count, n);
    let u = law.valid().control(x.clone());
    let f = to_vec(plant.dynamics(x, u, compute.zeros(count, q)));
    states
        .iter()
        .enumerate()
        .map(|(s, x)| {
            DMatrix::from_fn(n, n, |i, j| {
                let plus = f[(s * 2 * n + 2 * j) * n + i];
                let minus = f[(s * 2 * n + 2 * j + 1) * n + i];
                (plus - minus) / (2.0 * size(x[j]))
            })
        })
        .collect()
}

/// What the step choice saw.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepChoice {
    /// The step (s).
    pub dt: f64,
    /// The largest `|lambda|` of the closed loop's linearisations (1/s).
    pub stiffest: f64,
    /// The stable step alone, before any cap (s).
    pub stable: f64,
}

/// The step for rolling `law` out on `plant` from around `states` with
/// `integrator`: [`stable_step`] over the loop's linearisations at
/// `states`, never above `cap`. A Jacobian that is not finite (a law that
/// overflows there) is left out.
pub fn faithful_step(
    plant: &dyn Plant,
    law: &Law,
    states: &[Vec<f64>],
    integrator: Integrator,
    cap: f64,
    compute: &Compute,
) -> StepChoice {
    let eigenvalues: Vec<Complex<f64>> = loop_jacobians(plant, law, states, compute)
        .into_iter()
        .filter(|a| a.iter().all(|v| v.is_finite()))
        .flat_map(|a| a.complex_eigenvalues().iter().copied().collect::<Vec<_>>())
        .collect();
    let stable = stable_step(integrator, &eigenvalues);
    StepChoice {
        dt: stable.min(cap),
        stiffest: eigenvalues.iter().map(|l| l.norm()).fold(0.0, f64::max),
        stable,
    }
}

/// The figures of a rollout at its step and at half of it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepCheck {
    /// The step (s).
    pub dt: f64,
    /// `(what, at dt, at dt / 2)`.
    pub figures: Vec<(String, f64, f64)>,
}

impl StepCheck {
    /// The largest relative change of a figure (0 with none; infinite
    /// where one is finite and the other not).
    pub fn change(&self) -> f64 {
        self.figures
            .iter()
            .map(|(_, a, b)| relative_change(*a, *b))
            .fold(0.0, f64::max)
    }

    /// A note where halving the step moves a figure by more than 1%.
    pub fn note(&self) -> Option<String> {
        let (what, a, b) = self
            .figures
            .iter()
            .max_by(|x, y| relative_change(x.1, x.2).total_cmp(&relative_change(y.1, y.2)))?;
        let change = relative_change(*a, *b);
        (change > STEP_TOLERANCE).then(|| {
            format!(
                "step: halving dt = {} s moves {what} from {a:.4} to {b:.4} ({:.1}%, more than {:.0}%): the step is too coarse for this loop (lower `[state_set] dt` for the training's check, `--dt` for the audit's)",
                self.dt,
                100.0 * change,
                100.0 * STEP_TOLERANCE
            )
        })
    }
}

/// `|a - b| / max(|a|, |b|)`, 0 where both are 0.
fn relative_change(a: f64, b: f64) -> f64 {
    if a == b {
        return 0.0;
    }
    if !(a.is_finite() && b.is_finite()) {
        return f64::INFINITY;
    }
    (a - b).abs() / a.abs().max(b.abs())
}
