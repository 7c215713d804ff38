//! Any plant's linearisation at its operating point, by autodiff through its
//! own tensor expressions (docs/design.md section 8), and the check
//! that a declared mirror symmetry is one of the plant's.

use burn::tensor::Tensor;
use nalgebra::DMatrix;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::Plant;
use crate::compute::{Compute, to_vec};
use crate::experiment::MirrorSigns;
use crate::gare::{self, GareError, GareSolution, dmatrix};
use crate::state_set::StateSpace;

/// Where a plant is linearised: `x_e`, `u_e` (with `w = 0`), and the
/// utility's quadratic weights there, `l ~ e'Qe + v'Rv - gamma^2 |w|^2` with
/// `e = x - x_e`, `v = u - u_e`.
#[derive(Debug, Clone, PartialEq)]
pub struct OperatingPoint {
    /// `x_e`.
    pub state: Vec<f64>,
    /// `u_e`.
    pub control: Vec<f64>,
    /// `Q`, n x n.
    pub q: Vec<Vec<f64>>,
    /// `R`, m x m.
    pub r: Vec<Vec<f64>>,
    /// The disturbance's attenuation level.
    pub gamma: f64,
}

/// `edot = A e + B v + D w` around an operating point.
#[derive(Debug, Clone, PartialEq)]
pub struct Linearisation {
    /// Where.
    pub point: OperatingPoint,
    /// `dF/dx`, n x n.
    pub a: DMatrix<f64>,
    /// `dF/du`, n x m.
    pub b: DMatrix<f64>,
    /// `dF/dw`, n x q.
    pub d: DMatrix<f64>,
}

impl Linearisation {
    /// The stabilising Riccati solution: of the game (with `D` and `gamma`),
    /// or without the disturbance, the plain Riccati equation (DGPI's).
    pub fn riccati(&self, game: bool) -> Result<GareSolution, GareError> {
        let d = if game {
            self.d.clone()
        } else {
            DMatrix::zeros(self.a.nrows(), 0)
        };
        gare::solve(
            &self.a,
            &self.b,
            &d,
            &dmatrix(&self.point.q),
            &dmatrix(&self.point.r),
            self.point.gamma,
        )
    }
}

/// The Jacobians of `F` at the plant's operating point, by one backward: the
/// batch holds n copies of the point, and the backward of the sum of row
/// `i`'s `F_i` gives row `i` of each Jacobian. Use an f64 `compute`.
pub fn linearise(plant: &dyn Plant, compute: &Compute) -> Linearisation {
    let point = plant.operating_point();
    let dims = plant.dims();
    let n = dims.n;
    let device = compute.autodiff_device();
    let copies = |v: &[f64]| {
        compute
            .tensor_on(v.repeat(n), n, v.len(), &device)
            .require_grad()
    };
    let (x, u, w) = (
        copies(&point.state),
        copies(&point.control),
        copies(&vec![0.0; dims.q]),
    );
    let eye: Vec<f64> = (0..n * n)
        .map(|k| if k / n == k % n { 1.0 } else { 0.0 })
        .collect();
    let selected =
        plant.dynamics(x.clone(), u.clone(), w.clone()) * compute.tensor_on(eye, n, n, &device);
    let grads = selected.sum().backward();
    let jacobian = |t: Tensor<2>, cols: usize| {
        let values = t.grad(&grads).map_or_else(|| vec![0.0; n * cols], to_vec);
        DMatrix::from_row_slice(n, cols, &values)
    };
    Linearisation {
        a: jacobian(x, n),
        b: jacobian(u, dims.m),
        d: jacobian(w, dims.q),
        point,
    }
}

/// Whether `F(Rx, S_u u, S_w w) = R F(x, u, w)` and `l(Rx, S_u u, S_w w) =
/// l(x, u, w)` at `samples` random states inside the bounds with random
/// controls and disturbances (standard normal); the first violation, said
/// in words, otherwise. Use an f64 `compute`.
pub fn check_mirror(
    plant: &dyn Plant,
    mirror: &MirrorSigns,
    space: &StateSpace,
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
            space
                .lower()
                .iter()
                .zip(space.upper())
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
            "the dynamics are not invariant: at x = {:?}, F_{} of the mirrored point is {:.6e}, expected {:.6e}",
            &x[row * dims.n..(row + 1) * dims.n],
            state + 1,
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
