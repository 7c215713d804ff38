//! The single-track vehicle of the paper (eq. 31, docs/design.md, "The vehicle
//! (`vehicle`) and its evaluation"): state `[v_x, v_y, omega_r, phi, y]`
//! relative to the reference path, control `[delta, a_x]`, disturbance `w =
//! sin(beta)` from the road's side slope. Linear tyres; `full` is eq. 31 as
//! written (non-affine in `delta`), `small-angle` the paper's training model.

mod config;

pub(crate) use config::validate;
pub use config::{VEHICLE_DIMS, VehicleModel, VehiclePlantConfig, VehicleUtility};

use burn::tensor::Tensor;

use super::fused;
use super::{Dims, Labels, OperatingPoint, Plant};
use crate::foundation::compute::Compute;

/// The vehicle with its parameters and utility weights.
pub struct VehiclePlant {
    p: VehiclePlantConfig,
    /// Whether the backend has the fused terms (burn-flex).
    fused: bool,
    labels: Labels,
}

impl VehiclePlant {
    /// From validated settings, for tensors on `compute`.
    pub fn new(config: &VehiclePlantConfig, compute: &Compute) -> Self {
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        Self {
            p: config.clone(),
            fused: compute.fused_ops(),
            labels: Labels::new(
                &names(&["v_x", "v_y", "omega_r", "phi", "y"]),
                &names(&["m/s", "m/s", "rad/s", "rad", "m"]),
                &names(&["delta", "a_x"]),
                &names(&["rad", "m/s^2"]),
            ),
        }
    }
}

/// Column `i` of a batch, `[N, 1]`.
fn col(t: &Tensor<2>, i: usize) -> Tensor<2> {
    t.clone().narrow(1, i, 1)
}

impl VehiclePlant {
    /// `F` as tensor expressions: what every backend runs, and what the
    /// fused operation of burn-flex is tested against.
    fn dynamics_expressions(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> Tensor<2> {
        let p = &self.p;
        let (vx, vy, om, phi) = (col(&x, 0), col(&x, 1), col(&x, 2), col(&x, 3));
        let (delta, ax) = (col(&u, 0), col(&u, 1));
        let inv_vx = vx.clone().recip();
        // Tyre slip terms: front (v_y + a omega) / v_x, rear (v_y - b omega) / v_x.
        let slip_f = (vy.clone() + om.clone() * p.a) * inv_vx.clone();
        let f_yr = (vy.clone() - om.clone() * p.b) * inv_vx * p.k_r;
        let f_yf = (slip_f.clone() - delta.clone()) * p.k_f;
        let (sin_phi, cos_phi) = (phi.clone().sin(), phi.cos());
        let slope = w * p.g;
        let (longitudinal, lateral, yaw) = match p.model {
            VehicleModel::Full => {
                let (sin_d, cos_d) = (delta.clone().sin(), delta.cos());
                let f_yf_cos = f_yf.clone() * cos_d;
                (
                    f_yf * sin_d,
                    f_yf_cos.clone() + f_yr.clone(),
                    f_yf_cos * p.a - f_yr * p.b,
                )
            }
            // sin delta ~ delta, cos delta ~ 1, and F_yf delta ~ k_f slip_f delta
            // (the k_f delta^2 term dropped): affine in delta.
            VehicleModel::SmallAngle => (
                slip_f * delta * p.k_f,
                f_yf.clone() + f_yr.clone(),
                f_yf * p.a - f_yr * p.b,
            ),
        };
        // Products with the reciprocals, not divisions: burn's backward of a
        // division by a scalar rounds the reciprocal to f32, even in f64.
        let (inv_m, inv_i_zz) = (1.0 / p.m, 1.0 / p.i_zz);
        let dvx =
            ax - longitudinal * inv_m + vy.clone() * om.clone() + sin_phi.clone() * slope.clone();
        let dvy = lateral * inv_m - vx.clone() * om.clone() + cos_phi.clone() * slope;
        let dom = yaw * inv_i_zz;
        let dy = vx * sin_phi + vy * cos_phi;
        Tensor::cat(vec![dvx, dvy, dom, om, dy], 1)
    }

    /// `l` as tensor expressions.
    fn utility_expressions(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> Tensor<2> {
        let c = &self.p.utility;
        let sq = |t: Tensor<2>| t.square();
        sq(col(&x, 0) - c.v_ref) * c.w_vx
            + sq(col(&x, 2)) * c.w_omega
            + sq(col(&x, 3)) * c.w_phi
            + sq(col(&x, 4)) * c.w_y
            + sq(col(&u, 0)) * c.w_delta
            + sq(col(&u, 1)) * c.w_ax
            - sq(w) * (c.gamma * c.gamma)
    }
}

impl Plant for VehiclePlant {
    fn dims(&self) -> Dims {
        VEHICLE_DIMS
    }

    fn dynamics(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> Tensor<2> {
        if self.fused {
            self.terms(x, u, w).0
        } else {
            self.dynamics_expressions(x, u, w)
        }
    }

    fn utility(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> Tensor<2> {
        if self.fused {
            self.terms(x, u, w).1
        } else {
            self.utility_expressions(x, u, w)
        }
    }

    /// One fused operation on burn-flex (the same values as the expressions,
    /// to the bit).
    fn terms(&self, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        if !self.fused {
            return (
                self.dynamics_expressions(x.clone(), u.clone(), w.clone()),
                self.utility_expressions(x, u, w),
            );
        }
        let terms = fused::vehicle_terms(x, u, w, self.p.clone());
        let n = VEHICLE_DIMS.n;
        (terms.clone().narrow(1, 0, n), terms.narrow(1, n, 1))
    }

    /// Straight ahead at `v_ref` on the path, no steering, no acceleration.
    fn operating_point(&self) -> OperatingPoint {
        let c = &self.p.utility;
        let diagonal = |d: &[f64]| -> Vec<Vec<f64>> {
            (0..d.len())
                .map(|i| {
                    (0..d.len())
                        .map(|j| if i == j { d[i] } else { 0.0 })
                        .collect()
                })
                .collect()
        };
        OperatingPoint {
            state: vec![c.v_ref, 0.0, 0.0, 0.0, 0.0],
            control: vec![0.0, 0.0],
            q: diagonal(&[c.w_vx, 0.0, c.w_omega, c.w_phi, c.w_y]),
            r: diagonal(&[c.w_delta, c.w_ax]),
            gamma: c.gamma,
        }
    }

    fn labels(&self) -> &Labels {
        &self.labels
    }

    /// The small-angle model is affine in `delta`; `full` is not.
    fn input_affine(&self) -> bool {
        self.p.model == VehicleModel::SmallAngle
    }
}
