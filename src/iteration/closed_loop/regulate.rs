//! The closed loop `xdot = F(x, u(x), 0)` of a trained policy on the training
//! model, simulated for a batch of initial states by explicit Euler: how well
//! the controller regulates, without the disturbance.

use burn::tensor::Tensor;

use crate::approximator::Approximator;
use crate::foundation::compute::{Compute, to_vec};
use crate::problem::plant::Plant;

/// States along the closed loop: `steps + 1` snapshots of the batch, each row-major `[N, n]`.
pub fn regulate(
    plant: &dyn Plant,
    policy: &impl Approximator,
    initial: &[Vec<f64>],
    steps: usize,
    dt: f64,
    compute: &Compute,
) -> Vec<Vec<f64>> {
    let n = plant.dims().n;
    let mut x: Tensor<2> = compute.tensor(initial.concat(), initial.len(), n);
    let w = compute.zeros(initial.len(), plant.dims().q);
    let mut trajectory = vec![to_vec(x.clone())];
    for _ in 0..steps {
        let u = policy.forward(x.clone());
        x = x.clone() + plant.dynamics(x, u, w.clone()) * dt;
        trajectory.push(to_vec(x.clone()));
    }
    trajectory
}
