//! The evaluation: the audit and its search, the simulation of a controller,
//! the tracking evaluation.

mod ascent;
pub(crate) mod audit;
mod audit_gain;
mod audit_options;
mod audit_step;
mod simulate;
mod tracking;
