//! The Hamiltonian and its gradients: autodiff against finite differences in
//! one weight of each network, and the directions of the two policy steps.

use crate::common;

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::Tensor;
use common::{f64_compute, random, rng};
use tpi::approximator::{Approximator, LinearMap, QuadraticValue, ValueFunction};
use tpi::experiment::Experiment;
use tpi::foundation::compute::{Compute, scalar, to_vec};
use tpi::iteration::hamiltonian::{reverse_gradient, with_gradient, with_tangent};
use tpi::iteration::optimizer::NetworkOptimizer;
use tpi::problem::plant::{self, Plant};

/// The aircraft plant, a random batch and random (non-optimal) weights, f64.
struct Setup {
    compute: Compute,
    plant: Box<dyn Plant>,
    x: Tensor<2>,
    omega: Vec<f64>,
    theta: Vec<f64>,
    eta: Vec<f64>,
}

fn setup() -> Setup {
    let compute = f64_compute();
    let experiment = Experiment::load("aircraft").unwrap();
    let plant = plant::build(&experiment.plant, &compute);
    let mut rng = rng(11);
    let (x, _) = random(&compute, &mut rng, 32, 3, 0.5);
    Setup {
        compute,
        plant,
        x,
        omega: vec![1.2, 2.1, -0.4, 1.4, -0.2, 0.6],
        theta: vec![0.3, 0.1, -0.2],
        eta: vec![0.05, 0.1, -0.02],
    }
}

impl Setup {
    fn value(&self, omega: &[f64]) -> QuadraticValue {
        QuadraticValue::from_weights(omega, 3, &self.compute)
    }
    fn linear(&self, k: &[f64]) -> LinearMap {
        LinearMap::from_gains(k, 3, 1, &self.compute)
    }
    /// Value-phase loss mean|H| at the given weights.
    fn mean_abs_h(&self, omega: &[f64], theta: &[f64], eta: &[f64]) -> f64 {
        let (u, w) = (
            self.linear(theta).forward(self.x.clone()),
            self.linear(eta).forward(self.x.clone()),
        );
        scalar(
            with_tangent(
                self.plant.as_ref(),
                &self.value(omega),
                self.x.clone(),
                u,
                w,
            )
            .abs()
            .mean(),
        )
    }
    /// Policy-phase loss mean(H) at the given weights.
    fn mean_h(&self, omega: &[f64], theta: &[f64], eta: &[f64]) -> f64 {
        let (u, w) = (
            self.linear(theta).forward(self.x.clone()),
            self.linear(eta).forward(self.x.clone()),
        );
        let g = self.value(omega).input_gradient(self.x.clone());
        scalar(with_gradient(self.plant.as_ref(), g, self.x.clone(), u, w).mean())
    }
}

fn bump(v: &[f64], i: usize, h: f64) -> Vec<f64> {
    let mut v = v.to_vec();
    v[i] += h;
    v
}

#[test]
fn both_forms_of_h_agree() {
    let s = setup();
    let (u, w) = (
        s.linear(&s.theta).forward(s.x.clone()),
        s.linear(&s.eta).forward(s.x.clone()),
    );
    let value = s.value(&s.omega);
    let a = to_vec(with_tangent(
        s.plant.as_ref(),
        &value,
        s.x.clone(),
        u.clone(),
        w.clone(),
    ));
    let b = to_vec(with_gradient(
        s.plant.as_ref(),
        value.input_gradient(s.x.clone()),
        s.x.clone(),
        u,
        w,
    ));
    common::assert_close("tangent H vs gradient H", &a, &b, 1e-12);
}

#[test]
fn value_loss_gradient_matches_finite_difference() {
    let s = setup();
    let value = s.value(&s.omega);
    let (u, w) = (
        s.linear(&s.theta).forward(s.x.clone()),
        s.linear(&s.eta).forward(s.x.clone()),
    );
    let loss = with_tangent(
        s.plant.as_ref(),
        &value,
        s.x.clone(),
        u.detach(),
        w.detach(),
    )
    .abs()
    .mean();
    let grads = loss.backward();
    let grad = to_vec(
        value
            .omega
            .val()
            .grad(&grads)
            .expect("omega has a gradient"),
    );
    let h = 1e-6;
    for i in [0, 2, 5] {
        let fd = (s.mean_abs_h(&bump(&s.omega, i, h), &s.theta, &s.eta)
            - s.mean_abs_h(&bump(&s.omega, i, -h), &s.theta, &s.eta))
            / (2.0 * h);
        assert!(
            (grad[i] - fd).abs() < 1e-7 * fd.abs().max(1.0),
            "omega[{i}]: autodiff {} vs fd {fd}",
            grad[i]
        );
    }
}

#[test]
fn policy_loss_gradients_match_finite_differences_and_the_disturbance_ascends() {
    let s = setup();
    let (policy, disturbance) = (s.linear(&s.theta), s.linear(&s.eta));
    let g = s.value(&s.omega).input_gradient(s.x.clone());
    let u = policy.forward(s.x.clone());
    let w = reverse_gradient(disturbance.forward(s.x.clone()));
    let loss = with_gradient(s.plant.as_ref(), g, s.x.clone(), u, w).mean();
    assert!(
        (scalar(loss.clone()) - s.mean_h(&s.omega, &s.theta, &s.eta)).abs() < 1e-15,
        "reversal keeps H"
    );
    let grads = loss.backward();
    let g_theta = to_vec(policy.weight.val().grad(&grads).unwrap());
    let g_eta = to_vec(disturbance.weight.val().grad(&grads).unwrap());
    let h = 1e-6;
    for i in 0..3 {
        let fd_theta = (s.mean_h(&s.omega, &bump(&s.theta, i, h), &s.eta)
            - s.mean_h(&s.omega, &bump(&s.theta, i, -h), &s.eta))
            / (2.0 * h);
        let fd_eta = (s.mean_h(&s.omega, &s.theta, &bump(&s.eta, i, h))
            - s.mean_h(&s.omega, &s.theta, &bump(&s.eta, i, -h)))
            / (2.0 * h);
        assert!(
            (g_theta[i] - fd_theta).abs() < 1e-8,
            "theta[{i}]: {} vs {fd_theta}",
            g_theta[i]
        );
        // The disturbance's gradient is that of mean(-H): it ascends H.
        assert!(
            (g_eta[i] + fd_eta).abs() < 1e-8,
            "eta[{i}]: {} vs -{fd_eta}",
            g_eta[i]
        );
    }
}

#[test]
fn policy_step_lowers_mean_h_and_disturbance_step_raises_it() {
    let s = setup();
    let experiment = Experiment::load("aircraft").unwrap();
    let before = s.mean_h(&s.omega, &s.theta, &s.eta);
    let (policy, disturbance) = (s.linear(&s.theta), s.linear(&s.eta));
    let g = s.value(&s.omega).input_gradient(s.x.clone());
    let u = policy.forward(s.x.clone());
    let w = reverse_gradient(disturbance.forward(s.x.clone()));
    let mut grads = with_gradient(s.plant.as_ref(), g, s.x.clone(), u, w)
        .mean()
        .backward();
    let gp = GradientsParams::from_module(&mut grads, &policy);
    let gd = GradientsParams::from_module(&mut grads, &disturbance);
    let optimizer = &experiment.optimizer;
    let policy = NetworkOptimizer::new(optimizer, 0.1).step(1.0, policy, gp);
    let disturbance = NetworkOptimizer::new(optimizer, 0.1).step(1.0, disturbance, gd);
    let theta = policy.valid().linear_weights().unwrap();
    let eta = disturbance.valid().linear_weights().unwrap();
    let after_policy = s.mean_h(&s.omega, &theta, &s.eta);
    let after_disturbance = s.mean_h(&s.omega, &s.theta, &eta);
    assert!(
        after_policy < before,
        "policy step: {before} -> {after_policy}"
    );
    assert!(
        after_disturbance > before,
        "disturbance step: {before} -> {after_disturbance}"
    );
}
