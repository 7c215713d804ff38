//! The plant an audit runs on, with what it knows exactly: `gamma`, `V*`
//! where it is known, the starts, the loop's H-infinity norm.

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::Starts;
use super::controller::{Controller, jacobian};
use super::results::LoopNorm;
use super::search::Problem;
use crate::evaluation::hinf::{hinf_norm, output_weight, spectral_abscissa};
use crate::experiment::Experiment;
use crate::foundation::compute::Compute;
use crate::foundation::error::{Error, Result};
use crate::iteration::closed_loop::{Horizon, Law};
use crate::iteration::state_set::StateSpace;
use crate::problem::gare::dmatrix;
use crate::problem::plant::{self, Plant, linearise};

/// `V*(x)`, where it is known.
pub type ExactValue = Box<dyn Fn(&[f64]) -> f64>;

/// The plant an audit runs on, with what it knows exactly.
pub struct AuditPlant {
    /// The experiment.
    pub experiment: Experiment,
    /// Its plant, in the audit's compute.
    pub plant: Box<dyn Plant>,
    /// Where tensors live.
    pub compute: Compute,
}

impl AuditPlant {
    /// Build the experiment's plant in `compute`.
    pub fn new(experiment: Experiment, compute: Compute) -> Self {
        let plant = plant::build(&experiment.plant, &compute);
        Self {
            experiment,
            plant,
            compute,
        }
    }

    /// `gamma`.
    pub fn gamma(&self) -> f64 {
        self.plant.operating_point().gamma
    }

    /// The exact value at `x`, where the plant knows it
    /// ([`PlantConfig::exact`]).
    ///
    /// [`PlantConfig::exact`]: crate::problem::plant::PlantConfig::exact
    pub fn v_star(&self) -> Option<ExactValue> {
        let exact = self.experiment.plant.exact()?;
        Some(Box::new(move |x: &[f64]| exact.value(x)))
    }

    /// The starts the settings name, checked against the plant.
    pub fn starts(&self, starts: &Starts) -> Result<Vec<Vec<f64>>> {
        let n = self.plant.dims().n;
        match starts {
            Starts::Drawn { count, seed } => {
                let space = StateSpace::new(&self.experiment.state_set);
                let mut rng = ChaCha8Rng::seed_from_u64(*seed);
                Ok((0..*count).map(|_| space.sample(&mut rng)).collect())
            }
            Starts::Given(states) => {
                if let Some((i, s)) = states.iter().enumerate().find(|(_, s)| s.len() != n) {
                    return Err(Error::input(format!(
                        "--starts: state {} has {} values, the plant has {n} states",
                        i + 1,
                        s.len()
                    )));
                }
                Ok(states.clone())
            }
        }
    }

    /// The loop under `law` linearised at the operating point, `edot = A e
    /// + D w` with the cost `e' M e`: `(A, D, M)`, `A = A_x + B K` with `K`
    /// the law's Jacobian there; `None` where the law has none.
    fn linear_loop(&self, law: &Law) -> Option<[DMatrix<f64>; 3]> {
        let exact_compute = Compute::exact();
        let exact_plant = plant::build(&self.experiment.plant, &exact_compute);
        let lin = linearise(exact_plant.as_ref(), &exact_compute);
        let k = jacobian(law, &lin.point.state, lin.b.ncols(), &self.compute)?;
        let a = &lin.a + &lin.b * &k;
        let m = output_weight(&dmatrix(&lin.point.q), &dmatrix(&lin.point.r), &k);
        Some([a, lin.d, m])
    }

    /// The loop's H-infinity norm at the operating point under `law`.
    pub fn loop_norm(&self, law: &Law) -> Option<LoopNorm> {
        let [a, d, m] = self.linear_loop(law)?;
        let linear_law = match law {
            Law::Policy(crate::approximator::Policy::Linear(_)) => true,
            Law::Riccati(f) => f.saturation.is_none(),
            _ => false,
        };
        let value = hinf_norm(&a, &d, &m);
        value.is_finite().then_some(LoopNorm {
            value,
            exact: linear_law && self.experiment.plant.as_linear().is_some(),
        })
    }

    /// The linearised loop's worst input over `horizon` from `x_e`: the
    /// signal of unit energy (`int |w|^2 dt = 1`, `[steps][q]`) that
    /// maximises `int c dt` for `x' = (A + B K) x + D w`, `c = x' M x`, the
    /// disturbance held over each step, by Lanczos on the discretised
    /// loop's operator (its state is small: cheap beside one rollout of the
    /// nonlinear loop). A start for the gain's search, near the answer at
    /// small amplitudes, where the loop is nearly linear and the search's
    /// own power-like steps crawl (the top singular values of a finite
    /// horizon lie close together). `None` where the linearised loop is not
    /// stable (its worst input over a finite horizon is the growth of the
    /// unstable mode, no start for a loop that holds) or not finite.
    pub fn linear_worst_input(&self, law: &Law, horizon: Horizon) -> Option<Vec<f64>> {
        let [a, d, m] = self.linear_loop(law)?;
        let abscissa = spectral_abscissa(&a);
        if abscissa.is_nan() || abscissa >= 0.0 {
            return None;
        }
        let (n, q, dt, steps) = (a.nrows(), d.ncols(), horizon.dt, horizon.steps);
        // The zero-order hold: exp([[A, D], [0, 0]] dt) = [[Phi, Gamma], [0, I]].
        let mut augmented = DMatrix::zeros(n + q, n + q);
        augmented.view_mut((0, 0), (n, n)).copy_from(&(&a * dt));
        augmented.view_mut((0, n), (n, q)).copy_from(&(&d * dt));
        let hold = augmented.exp();
        let phi = hold.view((0, 0), (n, n)).into_owned();
        let gamma = hold.view((0, n), (n, q)).into_owned();
        if !(phi.iter().chain(gamma.iter()).all(|v| v.is_finite())) {
            return None;
        }
        // The operator w -> A w, A = G' M G dt-weighted, its quadratic form
        // int c dt: a forward pass for the states, a backward one for the
        // costate of sum dt x' M x, whose product with Gamma is the gradient
        // per step (A w is half of it).
        let apply = |w: &[f64]| -> Vec<f64> {
            let mut x = vec![DVector::zeros(n)];
            for s in 0..steps {
                let ws = DVector::from_column_slice(&w[s * q..(s + 1) * q]);
                x.push(&phi * &x[s] + &gamma * ws);
            }
            let mut lambda = DVector::zeros(n);
            let mut out = vec![0.0; steps * q];
            for s in (0..steps).rev() {
                lambda = phi.transpose() * lambda + &m * &x[s + 1] * dt;
                let g = gamma.transpose() * &lambda;
                out[s * q..(s + 1) * q].copy_from_slice(g.as_slice());
            }
            out
        };
        let w = top_eigenvector(apply, steps * q)?;
        let energy = dt * w.iter().map(|v| v * v).sum::<f64>();
        Some(w.iter().map(|v| v / energy.sqrt()).collect())
    }
}

/// The eigenvector of the largest eigenvalue of the symmetric operator
/// `apply` on vectors of `size`, by Lanczos with full reorthogonalisation
/// from a constant vector: it converges in tens of products where a power
/// iteration crawls between close eigenvalues. `None` where a product is
/// not finite.
fn top_eigenvector(apply: impl Fn(&[f64]) -> Vec<f64>, size: usize) -> Option<Vec<f64>> {
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut basis: Vec<Vec<f64>> = vec![vec![1.0 / (size as f64).sqrt(); size]];
    let (mut alpha, mut beta) = (Vec::new(), Vec::new());
    for k in 0..LANCZOS_STEPS.min(size) {
        let mut v = apply(&basis[k]);
        if !v.iter().all(|x| x.is_finite()) {
            return None;
        }
        alpha.push(dot(&v, &basis[k]));
        // Full reorthogonalisation, twice (classical Gram-Schmidt).
        for _ in 0..2 {
            for b in &basis {
                let c = dot(&v, b);
                v.iter_mut().zip(b).for_each(|(x, y)| *x -= c * y);
            }
        }
        let norm = dot(&v, &v).sqrt();
        if norm <= 1e-12 * alpha[k].abs().max(f64::MIN_POSITIVE) || k + 1 == LANCZOS_STEPS.min(size)
        {
            break;
        }
        beta.push(norm);
        basis.push(v.into_iter().map(|x| x / norm).collect());
    }
    let k = alpha.len();
    let tridiagonal = DMatrix::from_fn(k, k, |i, j| match i.abs_diff(j) {
        0 => alpha[i],
        1 => beta[i.min(j)],
        _ => 0.0,
    });
    let eigen = tridiagonal.symmetric_eigen();
    let top = eigen.eigenvalues.imax();
    let y = eigen.eigenvectors.column(top);
    let mut w = vec![0.0; size];
    for (b, c) in basis.iter().zip(y.iter()) {
        w.iter_mut().zip(b).for_each(|(x, v)| *x += c * v);
    }
    // The sign that pushes the way a constant start does.
    if w.iter().sum::<f64>() < 0.0 {
        w.iter_mut().for_each(|x| *x = -*x);
    }
    Some(w)
}

/// Lanczos steps of the linearised loop's worst input.
const LANCZOS_STEPS: usize = 60;

/// The problem of `rows` starts `x0` over `horizon`.
pub(super) fn problem<'a>(
    target: &'a AuditPlant,
    controller: &'a Controller,
    x0: Vec<f64>,
    rows: usize,
    horizon: Horizon,
) -> Problem<'a> {
    let gamma = target.gamma();
    Problem {
        plant: target.plant.as_ref(),
        law: &controller.law,
        compute: &target.compute,
        x0,
        rows,
        horizon,
        gamma_sq: gamma * gamma,
    }
}
