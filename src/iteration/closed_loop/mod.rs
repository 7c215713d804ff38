//! The closed loop `xdot = F(x, u(x), w)` as a primitive below the trainer and
//! the evaluation (docs/design.md, "The closed loop"): the control laws, the
//! rollout (Euler or RK4, with
//! or without a graph), the disturbance sources, and the step a rollout can
//! trust. The trainer's value check and calibration, the audit and the tracking
//! evaluation all run it.

mod law;
mod regulate;
mod rollout;
mod step;

pub use law::{GreedyLaw, Law, LinearFeedback};
pub use regulate::regulate;
pub use rollout::{Disturbance, Horizon, Integrator, Totals, rollout, step, zero_disturbance};
pub use step::{STEP_TOLERANCE, StepCheck, StepChoice, faithful_step, stable_step};
