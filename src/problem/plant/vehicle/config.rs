//! The vehicle's settings (`[plant]` with `kind = "vehicle"`): its
//! parameters, the model variant and the utility's weights, and their
//! checks; the fused kernels read them as the plant does.

use serde::{Deserialize, Serialize};

use crate::foundation::validate::{Check, positive};
use crate::problem::plant::Dims;

/// The vehicle of docs/design.md, "The vehicle (`vehicle`) and its evaluation":
/// parameters, model variant, utility.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehiclePlantConfig {
    /// `small-angle` (the paper's training model) or `full` (eq. 31 as written).
    #[serde(default)]
    pub model: VehicleModel,
    /// Mass (kg).
    pub m: f64,
    /// Yaw moment of inertia (kg m^2).
    #[serde(rename = "I_zz")]
    pub i_zz: f64,
    /// Distance from the centre of gravity to the front axle (m).
    pub a: f64,
    /// Distance from the centre of gravity to the rear axle (m).
    pub b: f64,
    /// Front cornering stiffness (N/rad) (negative in the paper's convention).
    pub k_f: f64,
    /// Rear cornering stiffness (N/rad).
    pub k_r: f64,
    /// Gravity (m/s^2).
    pub g: f64,
    /// Weights of the utility.
    pub utility: VehicleUtility,
}

/// Vehicle model variants.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum VehicleModel {
    /// `sin delta ~ delta`, `cos delta ~ 1`, the `delta^2 / m` term dropped (input-affine).
    #[default]
    SmallAngle,
    /// Eq. 31 as written (non-affine in `delta`).
    Full,
}

/// `w_vx (v_x - v_ref)^2 + w_omega omega_r^2 + w_phi phi^2 + w_y y^2
/// + w_delta delta^2 + w_ax a_x^2 - gamma^2 w^2`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleUtility {
    /// Desired longitudinal speed (m/s).
    pub v_ref: f64,
    /// Weight of `(v_x - v_ref)^2`.
    pub w_vx: f64,
    /// Weight of `omega_r^2`.
    pub w_omega: f64,
    /// Weight of `phi^2`.
    pub w_phi: f64,
    /// Weight of `y^2`.
    pub w_y: f64,
    /// Weight of `delta^2`.
    pub w_delta: f64,
    /// Weight of `a_x^2`.
    pub w_ax: f64,
    /// Disturbance attenuation: the utility charges `gamma^2 w^2`.
    pub gamma: f64,
}

pub(crate) fn validate(p: &VehiclePlantConfig) -> Check<Dims> {
    for (field, value) in [
        ("plant.m", p.m),
        ("plant.I_zz", p.i_zz),
        ("plant.a", p.a),
        ("plant.b", p.b),
        ("plant.g", p.g),
    ] {
        positive(field, value)?;
    }
    for (field, value) in [("plant.k_f", p.k_f), ("plant.k_r", p.k_r)] {
        if !(value.is_finite() && value != 0.0) {
            return Err((
                field.into(),
                format!("expected a finite non-zero stiffness, got {value}"),
            ));
        }
    }
    let u = &p.utility;
    if !u.v_ref.is_finite() {
        return Err((
            "plant.utility.v_ref".into(),
            format!("expected a finite speed, got {}", u.v_ref),
        ));
    }
    for (field, value) in [
        ("plant.utility.w_vx", u.w_vx),
        ("plant.utility.w_omega", u.w_omega),
        ("plant.utility.w_phi", u.w_phi),
        ("plant.utility.w_y", u.w_y),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            return Err((
                field.into(),
                format!("expected a non-negative weight, got {value}"),
            ));
        }
    }
    for (field, value) in [
        ("plant.utility.w_delta", u.w_delta),
        ("plant.utility.w_ax", u.w_ax),
        ("plant.utility.gamma", u.gamma),
    ] {
        positive(field, value)?;
    }
    Ok(VEHICLE_DIMS)
}

/// States, controls, disturbances of the vehicle.
pub const VEHICLE_DIMS: Dims = Dims { n: 5, m: 2, q: 1 };
