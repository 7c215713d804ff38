//! The approximators against independent truth: the paper's monomials (eq. 30)
//! and central finite differences of the forward pass (docs/design.md, "The tangent: `dV/dx . xdot` without a double backward").

use crate::common;

use common::{assert_close, central_difference, f64_compute, host, random, rng};
use tpi::approximator::{Approximator, LinearMap, QuadraticValue, ValueFunction, monomials};

#[test]
fn quadratic_value_is_omega_dot_sigma_in_eq30_order() {
    let compute = f64_compute();
    let mut rng = rng(1);
    let omega: Vec<f64> = (0..6).map(|k| 0.3 + k as f64).collect();
    let value = QuadraticValue::from_weights(&omega, 3, &compute);
    let (x, xs) = random(&compute, &mut rng, 7, 3, 1.0);
    let v = host(value.forward(x));
    for (b, row) in xs.chunks(3).enumerate() {
        let (a, q, d) = (row[0], row[1], row[2]);
        // sigma = [a^2, a q, a d, q^2, q d, d^2]
        let sigma = [a * a, a * q, a * d, q * q, q * d, d * d];
        let expected: f64 = omega.iter().zip(sigma).map(|(w, s)| w * s).sum();
        assert!((v[b] - expected).abs() < 1e-12, "V {} vs {expected}", v[b]);
    }
    assert_eq!(
        monomials(3),
        vec![(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
    );
}

#[test]
fn quadratic_tangent_and_gradient_match_central_differences() {
    let compute = f64_compute();
    let mut rng = rng(2);
    for n in [1, 3, 5] {
        let p = n * (n + 1) / 2;
        let omega: Vec<f64> = (0..p)
            .map(|_| rand::Rng::random_range(&mut rng, -2.0..2.0))
            .collect();
        let value = QuadraticValue::from_weights(&omega, n, &compute);
        let (x, xs) = random(&compute, &mut rng, 16, n, 1.5);
        let (xdot, xdots) = random(&compute, &mut rng, 16, n, 1.0);
        let (v, vdot) = value.forward_tangent(x.clone(), xdot.clone());
        let h = 1e-5;
        let fd = central_difference(
            |moved| host(value.forward(compute.tensor(moved, 16, n))),
            &xs,
            &xdots,
            h,
        );
        assert_close(
            "tangent vs finite difference",
            &host(vdot.clone()),
            &fd,
            1e-7,
        );
        assert_close(
            "forward of forward_tangent",
            &host(v),
            &host(value.forward(x.clone())),
            1e-12,
        );
        let g_dot_xdot = host((value.input_gradient(x) * xdot).sum_dim(1));
        assert_close("dV/dx . xdot vs tangent", &g_dot_xdot, &host(vdot), 1e-10);
    }
}

#[test]
fn linear_map_is_k_x_and_its_tangent_is_k_xdot() {
    let compute = f64_compute();
    let mut rng = rng(3);
    let gains = [0.5, -1.0, 2.0, 0.25, 0.0, -3.0]; // K is 2 x 3
    let map = LinearMap::from_gains(&gains, 3, 2, &compute);
    let (x, xs) = random(&compute, &mut rng, 5, 3, 1.0);
    let (xdot, xdots) = random(&compute, &mut rng, 5, 3, 1.0);
    let (y, ydot) = map.forward_tangent(x, xdot);
    let apply = |v: &[f64]| -> Vec<f64> {
        v.chunks(3)
            .flat_map(|r| {
                gains
                    .chunks(3)
                    .map(|k| k.iter().zip(r).map(|(a, b)| a * b).sum::<f64>())
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    assert_close("y = K x", &host(y), &apply(&xs), 1e-12);
    assert_close("ydot = K xdot", &host(ydot), &apply(&xdots), 1e-12);
    assert_eq!(map.linear_weights().unwrap(), gains.to_vec());
}

#[test]
fn zero_initialisation_gives_zero_outputs() {
    let compute = f64_compute();
    let mut rng = rng(4);
    let (x, _) = random(&compute, &mut rng, 4, 3, 1.0);
    assert!(
        host(QuadraticValue::zeros(3, &compute).forward(x.clone()))
            .iter()
            .all(|v| *v == 0.0)
    );
    assert!(
        host(LinearMap::zeros(3, 1, &compute).forward(x))
            .iter()
            .all(|v| *v == 0.0)
    );
}
