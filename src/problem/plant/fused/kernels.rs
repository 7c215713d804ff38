//! The vehicle's `[F | l]` on host slices, row by row, and the gradient of a
//! loss through it, in reverse mode by hand.
//!
//! The forward makes the same floating-point operations in the same order as
//! [`crate::problem::plant::VehiclePlant`]'s tensor expressions, so the two agree to
//! the bit; the backward is the chain rule of those expressions.

use crate::foundation::host::Real;
use crate::problem::plant::VEHICLE_DIMS;
use crate::problem::plant::{VehicleModel, VehiclePlantConfig};

/// Columns of the terms: the state derivatives, then the utility.
pub const TERMS: usize = VEHICLE_DIMS.n + 1;
const STATES: usize = VEHICLE_DIMS.n;
const CONTROLS: usize = VEHICLE_DIMS.m;

/// The constants in the kernel's float type.
struct Constants<T> {
    full: bool,
    /// `1 / m` and `1 / I_zz`, rounded once from f64 as the tensor
    /// expressions' scalars are.
    inv_m: T,
    inv_i_zz: T,
    a: T,
    b: T,
    k_f: T,
    k_r: T,
    g: T,
    v_ref: T,
    weights: [T; 6],
    gamma_squared: T,
}

impl<T: Real> Constants<T> {
    /// Each parameter converted as the tensor path converts it (`gamma^2`
    /// taken in f64 first, as there).
    fn of(p: &VehiclePlantConfig) -> Self {
        let c = &p.utility;
        Self {
            full: p.model == VehicleModel::Full,
            inv_m: T::of(1.0 / p.m),
            inv_i_zz: T::of(1.0 / p.i_zz),
            a: T::of(p.a),
            b: T::of(p.b),
            k_f: T::of(p.k_f),
            k_r: T::of(p.k_r),
            g: T::of(p.g),
            v_ref: T::of(c.v_ref),
            weights: [c.w_vx, c.w_omega, c.w_phi, c.w_y, c.w_delta, c.w_ax].map(T::of),
            gamma_squared: T::of(c.gamma * c.gamma),
        }
    }
}

/// One agent's state, control and disturbance.
#[derive(Clone, Copy)]
struct Agent<T> {
    vx: T,
    vy: T,
    om: T,
    phi: T,
    y: T,
    delta: T,
    ax: T,
    w: T,
}

impl<T: Real> Agent<T> {
    fn of(x: &[T], u: &[T], w: T) -> Self {
        Self {
            vx: x[0],
            vy: x[1],
            om: x[2],
            phi: x[3],
            y: x[4],
            delta: u[0],
            ax: u[1],
            w,
        }
    }
}

/// The tyre terms both passes need.
struct Tyres<T> {
    inv_vx: T,
    slip_f: T,
    f_yr: T,
    f_yf: T,
}

impl<T: Real> Tyres<T> {
    fn of(c: &Constants<T>, s: &Agent<T>) -> Self {
        let inv_vx = T::ONE / s.vx;
        let slip_f = (s.vy + s.om * c.a) * inv_vx;
        Self {
            inv_vx,
            slip_f,
            f_yr: (s.vy - s.om * c.b) * inv_vx * c.k_r,
            f_yf: (slip_f - s.delta) * c.k_f,
        }
    }
}

fn square<T: Real>(v: T) -> T {
    v * v
}

/// `[F | l]` of one agent.
fn terms_row<T: Real>(c: &Constants<T>, s: Agent<T>) -> [T; TERMS] {
    let Tyres {
        slip_f, f_yr, f_yf, ..
    } = Tyres::of(c, &s);
    let (sin_phi, cos_phi) = (s.phi.sin(), s.phi.cos());
    let slope = s.w * c.g;
    let (longitudinal, lateral, yaw) = if c.full {
        let (sin_d, cos_d) = (s.delta.sin(), s.delta.cos());
        let f_yf_cos = f_yf * cos_d;
        (f_yf * sin_d, f_yf_cos + f_yr, f_yf_cos * c.a - f_yr * c.b)
    } else {
        (
            slip_f * s.delta * c.k_f,
            f_yf + f_yr,
            f_yf * c.a - f_yr * c.b,
        )
    };
    let [w_vx, w_omega, w_phi, w_y, w_delta, w_ax] = c.weights;
    [
        s.ax - longitudinal * c.inv_m + s.vy * s.om + sin_phi * slope,
        lateral * c.inv_m - s.vx * s.om + cos_phi * slope,
        yaw * c.inv_i_zz,
        s.om,
        s.vx * sin_phi + s.vy * cos_phi,
        square(s.vx - c.v_ref) * w_vx
            + square(s.om) * w_omega
            + square(s.phi) * w_phi
            + square(s.y) * w_y
            + square(s.delta) * w_delta
            + square(s.ax) * w_ax
            - square(s.w) * c.gamma_squared,
    ]
}

/// The gradients of one agent's state, control and disturbance for the
/// gradient `g` of its terms.
fn gradient_row<T: Real>(
    c: &Constants<T>,
    s: Agent<T>,
    g: &[T],
) -> ([T; STATES], [T; CONTROLS], T) {
    let Tyres {
        inv_vx,
        slip_f,
        f_yf,
        ..
    } = Tyres::of(c, &s);
    let (sin_phi, cos_phi) = (s.phi.sin(), s.phi.cos());
    let slope = s.w * c.g;
    let two = T::of(2.0);
    let [w_vx, w_omega, w_phi, w_y, w_delta, w_ax] = c.weights;
    // The gradients of the terms: of dv_x, dv_y, domega, dphi, dy and l.
    let (g_dvx, g_dvy, g_dom, g_dphi, g_dy, g_l) = (g[0], g[1], g[2], g[3], g[4], g[5]);
    // Of the forces: longitudinal, lateral, yaw.
    let g_long = T::ZERO - g_dvx * c.inv_m;
    let g_lat = g_dvy * c.inv_m;
    let g_yaw = g_dom * c.inv_i_zz;
    // Of slip_f, delta and F_yf through the forces.
    let (mut g_slip, mut g_delta, g_f_yf) = if c.full {
        let (sin_d, cos_d) = (s.delta.sin(), s.delta.cos());
        let g_cos = g_lat + g_yaw * c.a;
        (
            T::ZERO,
            f_yf * (g_long * cos_d - g_cos * sin_d),
            g_long * sin_d + g_cos * cos_d,
        )
    } else {
        (
            g_long * s.delta * c.k_f,
            g_long * slip_f * c.k_f,
            g_lat + g_yaw * c.a,
        )
    };
    let g_f_yr = g_lat - g_yaw * c.b;
    // F_yf = (slip_f - delta) k_f.
    g_slip += g_f_yf * c.k_f;
    g_delta = g_delta - g_f_yf * c.k_f + two * w_delta * s.delta * g_l;
    // slip_f = (v_y + a omega) / v_x, F_yr = ((v_y - b omega) / v_x) k_r.
    let g_rear = g_f_yr * c.k_r;
    let g_inv = g_slip * (s.vy + s.om * c.a) + g_rear * (s.vy - s.om * c.b);
    let state = [
        T::ZERO - g_inv * inv_vx * inv_vx - g_dvy * s.om
            + g_dy * sin_phi
            + two * w_vx * (s.vx - c.v_ref) * g_l,
        (g_slip + g_rear) * inv_vx + g_dvx * s.om + g_dy * cos_phi,
        (g_slip * c.a - g_rear * c.b) * inv_vx + g_dvx * s.vy - g_dvy * s.vx
            + g_dphi
            + two * w_omega * s.om * g_l,
        (g_dvx * cos_phi - g_dvy * sin_phi) * slope
            + g_dy * (s.vx * cos_phi - s.vy * sin_phi)
            + two * w_phi * s.phi * g_l,
        two * w_y * s.y * g_l,
    ];
    let control = [g_delta, g_dvx + two * w_ax * s.ax * g_l];
    let g_slope = g_dvx * sin_phi + g_dvy * cos_phi;
    let disturbance = g_slope * c.g - two * c.gamma_squared * s.w * g_l;
    (state, control, disturbance)
}

/// `[F | l]` `[N, 6]` for states `x` `[N, 5]`, controls `u` `[N, 2]` and
/// disturbances `w` `[N, 1]` (the vehicle's dimensions), row-major.
pub fn terms<T: Real>(plant: &VehiclePlantConfig, x: &[T], u: &[T], w: &[T]) -> Vec<T> {
    let c = Constants::of(plant);
    let rows = x.chunks_exact(STATES).zip(u.chunks_exact(CONTROLS)).zip(w);
    rows.flat_map(|((x, u), &w)| terms_row(&c, Agent::of(x, u, w)))
        .collect()
}

/// The gradients of `x`, `u` and `w` for the gradient `grad` `[N, 6]` of
/// their terms, each only when asked for.
pub fn gradients<T: Real>(
    plant: &VehiclePlantConfig,
    (x, u, w): (&[T], &[T], &[T]),
    grad: &[T],
    wanted: [bool; 3],
) -> [Option<Vec<T>>; 3] {
    let c = Constants::of(plant);
    let rows = w.len();
    let mut out = wanted.map(|want| want.then(|| Vec::with_capacity(rows)));
    let agents = x.chunks_exact(STATES).zip(u.chunks_exact(CONTROLS)).zip(w);
    for (((x, u), &w), g) in agents.zip(grad.chunks_exact(TERMS)) {
        let (state, control, disturbance) = gradient_row(&c, Agent::of(x, u, w), g);
        let [gx, gu, gw] = &mut out;
        if let Some(gx) = gx {
            gx.extend(state);
        }
        if let Some(gu) = gu {
            gu.extend(control);
        }
        if let Some(gw) = gw {
            gw.push(disturbance);
        }
    }
    out
}
