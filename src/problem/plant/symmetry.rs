//! Mirror symmetries of a plant (docs/design.md, "Symmetry"): the signs that
//! leave the dynamics and the utility unchanged, and the check that they do.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{Dims, Plant};
use crate::foundation::compute::{Compute, to_vec};
use crate::foundation::validate::{Check, invalid};

/// A mirror `x -> R x`, `u -> S_u u`, `w -> S_w w` (diagonal signs) under which
/// the plant and the utility are invariant: `F(Rx, S_u u, S_w w) = R F(x, u, w)`
/// and `l(Rx, S_u u, S_w w) = l(x, u, w)`. The networks then satisfy
/// `V(Rx) = V(x)`, `u(Rx) = S_u u(x)`, `w(Rx) = S_w w(x)` exactly, so a
/// control component whose sign flips is zero wherever `Rx = x` (docs/design.md,
/// "Symmetry").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum SymmetryConfig {
    /// No symmetry: the networks are used as they are.
    None,
    /// A mirror with the given signs (each 1 or -1).
    Mirror {
        /// `R`, one sign per state.
        states: Vec<f64>,
        /// `S_u`, one sign per control.
        controls: Vec<f64>,
        /// `S_w`, one sign per disturbance.
        disturbances: Vec<f64>,
    },
}

impl SymmetryConfig {
    /// Check the signs against a plant of `dims`.
    pub fn validate(&self, dims: Dims) -> Check {
        if let SymmetryConfig::Mirror {
            states,
            controls,
            disturbances,
        } = self
        {
            for (field, signs, len) in [
                ("symmetry.states", states, dims.n),
                ("symmetry.controls", controls, dims.m),
                ("symmetry.disturbances", disturbances, dims.q),
            ] {
                if signs.len() != len || signs.iter().any(|s| *s != 1.0 && *s != -1.0) {
                    return invalid(
                        field,
                        format!("expected {len} signs, each 1 or -1, got {signs:?}"),
                    );
                }
            }
        }
        Ok(())
    }
}

/// The mirror's signs, resolved from the experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct MirrorSigns {
    /// `R`.
    pub states: Vec<f64>,
    /// `S_u`.
    pub controls: Vec<f64>,
    /// `S_w`.
    pub disturbances: Vec<f64>,
}

/// Whether `F(Rx, S_u u, S_w w) = R F(x, u, w)` and `l(Rx, S_u u, S_w w) =
/// l(x, u, w)` at `samples` random states inside `[lower, upper]` with random
/// controls and disturbances (standard normal); the first violation, said
/// in words, otherwise. Use an f64 `compute`.
pub fn check_mirror(
    plant: &dyn Plant,
    mirror: &MirrorSigns,
    [lower, upper]: [&[f64]; 2],
    compute: &Compute,
    rng: &mut ChaCha8Rng,
    samples: usize,
) -> Result<(), String> {
    let dims = plant.dims();
    let draw = |rng: &mut ChaCha8Rng, k: usize| -> Vec<f64> {
        (0..samples * k)
            .map(|_| rng.sample::<f64, _>(rand_distr::StandardNormal))
            .collect()
    };
    let x: Vec<f64> = (0..samples)
        .flat_map(|_| {
            lower
                .iter()
                .zip(upper)
                .map(|(lo, hi)| rng.random_range(*lo..=*hi))
                .collect::<Vec<_>>()
        })
        .collect();
    let (u, w) = (draw(rng, dims.m), draw(rng, dims.q));
    let flip = |v: &[f64], signs: &[f64]| -> Vec<f64> {
        v.chunks(signs.len())
            .flat_map(|row| row.iter().zip(signs).map(|(a, s)| a * s))
            .collect()
    };
    let evaluate = |x: &[f64], u: &[f64], w: &[f64]| {
        let t = |v: &[f64], k| compute.tensor(v.to_vec(), samples, k);
        let (f, l) = plant.terms(t(x, dims.n), t(u, dims.m), t(w, dims.q));
        (to_vec(f), to_vec(l))
    };
    let (f, l) = evaluate(&x, &u, &w);
    let (f_mirrored, l_mirrored) = evaluate(
        &flip(&x, &mirror.states),
        &flip(&u, &mirror.controls),
        &flip(&w, &mirror.disturbances),
    );
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()));
    let expected = flip(&f, &mirror.states);
    if let Some(k) = (0..expected.len()).find(|&k| !close(expected[k], f_mirrored[k])) {
        let (row, state) = (k / dims.n, k % dims.n);
        return Err(format!(
            "the dynamics are not invariant: at x = {:?}, d({})/dt of the mirrored point is {:.6e}, expected {:.6e}",
            &x[row * dims.n..(row + 1) * dims.n],
            plant
                .labels()
                .states
                .get(state)
                .map_or_else(|| format!("x{}", state + 1), |(name, _)| name.clone()),
            f_mirrored[k],
            expected[k]
        ));
    }
    if let Some(row) = (0..samples).find(|&i| !close(l[i], l_mirrored[i])) {
        return Err(format!(
            "the utility is not invariant: at x = {:?}, l of the mirrored point is {:.6e}, expected {:.6e}",
            &x[row * dims.n..(row + 1) * dims.n],
            l_mirrored[row],
            l[row]
        ));
    }
    Ok(())
}
