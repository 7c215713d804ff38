//! Tracking evaluation (docs/design.md, "The vehicle (`vehicle`) and its
//! evaluation", paper Figs. 4 and 5): the trained policy drives the `full`
//! vehicle model in the global frame along a periodic double lane change on a
//! road with a constant side slope `beta`.
//!
//! The body states follow eq. 31 with the heading `psi` in place of `phi`
//! (the road runs along X, so the slope acts relative to `psi`), plus
//! `X' = v_x cos psi - v_y sin psi`; `Y' = v_x sin psi + v_y cos psi` is the
//! plant's own `y'`. The policy sees `[v_x, v_y, omega_r, psi - phi_ref(X),
//! Y - y_ref(X)]`; its control is held over each step (sample and hold) and
//! the plant is integrated by classical RK4.

use crate::experiment::Experiment;
use crate::foundation::compute::{BackendKind, Compute, to_vec};
use crate::foundation::error::{Error, Result};
use crate::iteration::closed_loop::{Integrator, Law, STEP_TOLERANCE, StepCheck, faithful_step};
use crate::problem::plant::{self, Plant, PlantConfig, VehicleModel};

/// Length of one period of the reference path (m).
pub const PERIOD: f64 = 200.0;

/// The reference at longitudinal position `x`: `(y_ref, phi_ref)`, a double
/// lane change of 3.5 m repeated every 200 m: 0 until s = 50, up to 3.5 at
/// s = 90, 3.5 until 140, down to 0 at 180, 0 to the end (s = X mod 200).
pub fn reference(x: f64) -> (f64, f64) {
    let s = x.rem_euclid(PERIOD);
    let slope = 3.5 / 40.0;
    if (50.0..90.0).contains(&s) {
        (slope * (s - 50.0), slope.atan())
    } else if (90.0..140.0).contains(&s) {
        (3.5, 0.0)
    } else if (140.0..180.0).contains(&s) {
        (3.5 - slope * (s - 140.0), (-slope).atan())
    } else {
        (0.0, 0.0)
    }
}

/// Duration, step and initial speed of the closed loop.
#[derive(Debug, Clone, Copy)]
pub struct TrackingSettings {
    /// Simulated time (s).
    pub duration: f64,
    /// Step (s).
    pub dt: f64,
    /// Initial longitudinal speed (m/s).
    pub speed: f64,
}

impl Default for TrackingSettings {
    /// docs/design.md, "The vehicle (`vehicle`) and its evaluation": 40 s at 0.01
    /// s, starting on the reference at 10 m/s.
    fn default() -> Self {
        Self {
            duration: 40.0,
            dt: 0.01,
            speed: 10.0,
        }
    }
}

/// One closed-loop run, sampled at every step.
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    /// Road side slope (rad).
    pub slope: f64,
    /// Time (s).
    pub time: Vec<f64>,
    /// Global position X (m).
    pub x: Vec<f64>,
    /// Global position Y (m).
    pub y: Vec<f64>,
    /// Heading psi (rad).
    pub psi: Vec<f64>,
    /// Reference lateral position (m).
    pub y_ref: Vec<f64>,
    /// Reference heading (rad).
    pub phi_ref: Vec<f64>,
    /// Steering angle (rad) and longitudinal acceleration (m/s^2) applied from each sample.
    pub controls: Vec<[f64; 2]>,
    /// When the run left the model's range (`v_x` below [`MIN_SPEED`] or a
    /// non-finite state) and was stopped; the samples end there.
    pub stopped_at: Option<f64>,
}

/// Below this speed (m/s) the linear-tyre model (slip `~ 1 / v_x`) is not valid.
pub const MIN_SPEED: f64 = 1.0;

impl Trajectory {
    /// `I_phi = RMS(psi - phi_ref)` in degrees (paper eq. 32).
    pub fn i_phi_degrees(&self) -> f64 {
        rms(self.psi.iter().zip(&self.phi_ref).map(|(a, b)| a - b)).to_degrees()
    }

    /// `I_y = RMS(Y - y_ref)` in metres.
    pub fn i_y(&self) -> f64 {
        rms(self.y.iter().zip(&self.y_ref).map(|(a, b)| a - b))
    }
}

/// Root mean square.
pub fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, count) = values.fold((0.0, 0usize), |(s, c), v| (s + v * v, c + 1));
    (sum / count.max(1) as f64).sqrt()
}

/// Global-frame state of a batch: `[v_x, v_y, omega_r, psi, Y, X]` per vehicle.
type State = Vec<[f64; 6]>;

/// Derivatives of the batch under controls `u` and slopes.
fn derivative(
    plant: &dyn Plant,
    state: &State,
    u: &[[f64; 2]],
    slopes: &[f64],
    compute: &Compute,
) -> State {
    let b = state.len();
    let body: Vec<f64> = state.iter().flat_map(|s| s[..5].to_vec()).collect();
    let controls: Vec<f64> = u.iter().flatten().copied().collect();
    let w: Vec<f64> = slopes.iter().map(|beta| beta.sin()).collect();
    let xdot = to_vec(plant.dynamics(
        compute.tensor(body, b, 5),
        compute.tensor(controls, b, 2),
        compute.tensor(w, b, 1),
    ));
    state
        .iter()
        .zip(xdot.chunks(5))
        .map(|(s, d)| {
            [
                d[0],
                d[1],
                d[2],
                d[3],
                d[4],
                s[0] * s[3].cos() - s[1] * s[3].sin(),
            ]
        })
        .collect()
}

fn add(state: &State, rate: &State, h: f64) -> State {
    state
        .iter()
        .zip(rate)
        .map(|(s, r)| std::array::from_fn(|i| s[i] + h * r[i]))
        .collect()
}

/// Simulate the closed loop once per slope (radians), all as one batch;
/// `plant` must be the `full` vehicle.
pub fn simulate(
    plant: &dyn Plant,
    law: &Law,
    slopes: &[f64],
    settings: TrackingSettings,
    compute: &Compute,
) -> Vec<Trajectory> {
    let b = slopes.len();
    let (y0, psi0) = reference(0.0);
    let mut state: State = vec![[settings.speed, 0.0, 0.0, psi0, y0, 0.0]; b];
    let mut out: Vec<Trajectory> = slopes
        .iter()
        .map(|&slope| Trajectory {
            slope,
            ..Default::default()
        })
        .collect();
    let steps = (settings.duration / settings.dt).round() as usize;
    for k in 0..=steps {
        let observation: Vec<f64> = state
            .iter()
            .flat_map(|s| {
                let (y_ref, phi_ref) = reference(s[5]);
                [s[0], s[1], s[2], s[3] - phi_ref, s[4] - y_ref]
            })
            .collect();
        let u: Vec<f64> = to_vec(law.control(compute.tensor(observation, b, 5)));
        let u: Vec<[f64; 2]> = u.chunks(2).map(|c| [c[0], c[1]]).collect();
        for (trajectory, (s, u)) in out.iter_mut().zip(state.iter().zip(&u)) {
            if trajectory.stopped_at.is_some() {
                continue;
            }
            if s[0] < MIN_SPEED || s.iter().any(|v| !v.is_finite()) {
                trajectory.stopped_at = Some(k as f64 * settings.dt);
                continue;
            }
            let (y_ref, phi_ref) = reference(s[5]);
            trajectory.time.push(k as f64 * settings.dt);
            trajectory.x.push(s[5]);
            trajectory.y.push(s[4]);
            trajectory.psi.push(s[3]);
            trajectory.y_ref.push(y_ref);
            trajectory.phi_ref.push(phi_ref);
            trajectory.controls.push(*u);
        }
        if k == steps || out.iter().all(|t| t.stopped_at.is_some()) {
            break;
        }
        let h = settings.dt;
        let k1 = derivative(plant, &state, &u, slopes, compute);
        let k2 = derivative(plant, &add(&state, &k1, h / 2.0), &u, slopes, compute);
        let k3 = derivative(plant, &add(&state, &k2, h / 2.0), &u, slopes, compute);
        let k4 = derivative(plant, &add(&state, &k3, h), &u, slopes, compute);
        state = state
            .iter()
            .enumerate()
            .map(|(i, s)| {
                std::array::from_fn(|j| {
                    s[j] + h / 6.0 * (k1[i][j] + 2.0 * k2[i][j] + 2.0 * k3[i][j] + k4[i][j])
                })
            })
            .collect();
    }
    out
}

/// The step of a tracking run faithful to the continuous loop (docs/design.md,
/// "A faithful step"): the stable
/// step of the control's sample and hold (explicit Euler's region, for the loop
/// `d/dx F(x, u(x), 0)` linearised at `x_e` on `model`, the law's own plant),
/// at most `settings.dt`; halved (at most three times) while `I_phi` or `I_y`
/// at the slopes move by more than 1% at half the step. The runs at that step
/// and its check (which notes a step still too coarse).
pub fn faithful(
    plant: &dyn Plant,
    model: &dyn Plant,
    law: &Law,
    slopes: &[f64],
    settings: TrackingSettings,
    compute: &Compute,
) -> (Vec<Trajectory>, StepCheck) {
    let x_e = model.operating_point().state;
    let choice = faithful_step(model, law, &[x_e], Integrator::Euler, settings.dt, compute);
    let at = |dt: f64| TrackingSettings { dt, ..settings };
    // A whole number of steps over the run.
    let mut dt = settings.duration / (settings.duration / choice.dt).ceil();
    let mut runs = simulate(plant, law, slopes, at(dt), compute);
    for halvings in 0.. {
        let halved = simulate(plant, law, slopes, at(dt / 2.0), compute);
        let check = StepCheck {
            dt,
            figures: step_figures(&runs, &halved),
        };
        if check.change() <= STEP_TOLERANCE || halvings == MAX_HALVINGS {
            return (runs, check);
        }
        // The half step's runs are the next candidate's.
        (dt, runs) = (dt / 2.0, halved);
    }
    unreachable!("the loop returns")
}

/// Halvings of the step [`faithful`] may make.
const MAX_HALVINGS: usize = 3;

/// Largest slope accepted, in degrees: `w = sin(beta)` must stay a side slope.
pub const MAX_SLOPE_DEG: f64 = 45.0;

/// Check a slope in degrees.
pub fn check_slope(degrees: f64) -> Result<f64> {
    if degrees.is_finite() && degrees.abs() <= MAX_SLOPE_DEG {
        Ok(degrees.to_radians())
    } else {
        Err(Error::input(format!(
            "slope {degrees} deg: expected a side slope within +-{MAX_SLOPE_DEG} deg"
        )))
    }
}

/// The full vehicle model of a vehicle experiment (the experiment with
/// `model = "full"`, its plant), or an error naming `source`.
pub fn full_model(experiment: &Experiment, source: &str) -> Result<(Experiment, Box<dyn Plant>)> {
    let mut full = experiment.clone();
    let PlantConfig::Vehicle(vehicle) = &mut full.plant else {
        return Err(Error::input(format!(
            "{source}: the tracking evaluation needs a vehicle experiment, this is `{}`",
            experiment.name
        )));
    };
    vehicle.model = VehicleModel::Full;
    let compute = Compute::new(BackendKind::default(), full.precision);
    let plant = plant::build(&full.plant, &compute);
    Ok((full, plant))
}

/// `law` (a trained policy, the greedy law of a value, which reads the
/// training's model, `riccati`, formulas) on the full model of the vehicle
/// `experiment` at each slope (radians), off the autodiff device, at `dt`
/// or the faithful step ([`faithful`]): the trajectories and the step's check.
pub fn evaluate(
    law: &Law,
    experiment: &Experiment,
    slopes: &[f64],
    dt: Option<f64>,
) -> Result<(Vec<Trajectory>, StepCheck)> {
    let (full, plant) = full_model(experiment, &experiment.name)?;
    let compute = Compute::new(BackendKind::default(), full.precision);
    let model = plant::build(&experiment.plant, &compute);
    Ok(run_at(
        plant.as_ref(),
        model.as_ref(),
        &law.valid(),
        slopes,
        dt,
        &compute,
    ))
}

/// The runs at `dt`, or at the faithful step, and the step's check.
fn run_at(
    plant: &dyn Plant,
    model: &dyn Plant,
    law: &Law,
    slopes: &[f64],
    dt: Option<f64>,
    compute: &Compute,
) -> (Vec<Trajectory>, StepCheck) {
    let defaults = TrackingSettings::default();
    let Some(dt) = dt else {
        return faithful(plant, model, law, slopes, defaults, compute);
    };
    let at = |dt: f64| TrackingSettings { dt, ..defaults };
    let runs = simulate(plant, law, slopes, at(dt), compute);
    let halved = simulate(plant, law, slopes, at(dt / 2.0), compute);
    let figures = step_figures(&runs, &halved);
    (runs, StepCheck { dt, figures })
}

/// `I_phi` and `I_y` at each slope, at a step and at half of it.
fn step_figures(runs: &[Trajectory], halved: &[Trajectory]) -> Vec<(String, f64, f64)> {
    runs.iter()
        .zip(halved)
        .flat_map(|(a, b)| {
            let deg = a.slope.to_degrees();
            [
                (
                    format!("I_phi at {deg} deg"),
                    a.i_phi_degrees(),
                    b.i_phi_degrees(),
                ),
                (format!("I_y at {deg} deg"), a.i_y(), b.i_y()),
            ]
        })
        .collect()
}
