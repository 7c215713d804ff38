//! Maps of a 2-state plant's controllers and values over its state bounds,
//! beside the exact answer or the Riccati controller's.

use super::controller::{self, Controller};
use super::plant::AuditPlant;
use crate::approximator::Approximator;
use crate::foundation::compute::to_vec;
use crate::iteration::closed_loop::Law;
use crate::problem::plant::{NonlinearExactPlant, PlantConfig};

/// A map of a function of the state over a 2-state plant's bounds.
pub struct StateMap {
    /// What it shows.
    pub title: String,
    /// A value map (`V`), not a control's.
    pub value: bool,
    /// The grid's axes: `x1` values and `x2` values.
    pub axes: [Vec<f64>; 2],
    /// Values, `[i2][i1]`.
    pub values: Vec<Vec<f64>>,
}

/// For a 2-state plant, maps over its state bounds of each controller's
/// first control and trained value, beside the exact `u*` (`nonlinear-exact`)
/// or the Riccati controller's, and the exact `V*` where it is known.
pub fn state_maps(target: &AuditPlant, controllers: &[Controller]) -> Vec<StateMap> {
    const GRID: usize = 41;
    let set = &target.experiment.state_set;
    if set.lower.len() != 2 {
        return Vec::new();
    }
    let axis = |i: usize| -> Vec<f64> {
        (0..GRID)
            .map(|k| set.lower[i] + (set.upper[i] - set.lower[i]) * k as f64 / (GRID - 1) as f64)
            .collect()
    };
    let axes = [axis(0), axis(1)];
    let points: Vec<f64> = (0..GRID * GRID)
        .flat_map(|k| [axes[0][k % GRID], axes[1][k / GRID]])
        .collect();
    let m = target.plant.dims().m;
    let compute = &target.compute;
    let grid = |values: Vec<f64>| values.chunks(GRID).map(<[f64]>::to_vec).collect();
    let control = |law: &Law| -> Vec<f64> {
        let u = to_vec(
            law.valid()
                .control(compute.tensor(points.clone(), GRID * GRID, 2)),
        );
        u.chunks(m).map(|c| c[0]).collect()
    };
    let mut maps = Vec::new();
    let mut add = |title: String, values: Vec<f64>| {
        maps.push(StateMap {
            value: title.contains(": V"),
            title,
            axes: axes.clone(),
            values: grid(values),
        })
    };
    for c in controllers {
        add(format!("{}: u(x)", c.label), control(&c.law));
        if let Some(v) = &c.value {
            let x = compute.tensor_on(points.clone(), GRID * GRID, 2, &compute.autodiff_device());
            add(format!("{}: V(x)", c.label), to_vec(v.forward(x)));
        }
    }
    let exact = target.v_star();
    if let PlantConfig::NonlinearExact(config) = &target.experiment.plant {
        let plant = NonlinearExactPlant::new(config);
        let at = |k: usize| [points[2 * k], points[2 * k + 1]];
        add(
            "exact: u*(x)".into(),
            (0..GRID * GRID).map(|k| plant.solution(at(k)).1).collect(),
        );
    } else if !controllers.iter().any(|c| c.label == "riccati")
        && let Ok(riccati) = controller::riccati(&target.experiment, compute)
    {
        add("riccati: u(x)".into(), control(&riccati.law));
    }
    if let Some(v) = exact {
        add("exact: V*(x)".into(), points.chunks(2).map(&v).collect());
    }
    maps
}
