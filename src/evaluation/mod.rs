//! Checks of a trained controller against independent truth.

pub mod audit;
mod closed_loop;
pub mod exact;
pub mod hinf;
mod riccati;
pub mod robustness;
pub mod tracking;

pub use closed_loop::simulate;
pub use riccati::{RiccatiComparison, compare_with_gare, relative_error, row_major, solve_gare};
