//! Checks of a trained controller against independent truth.

mod closed_loop;
pub mod exact;
mod riccati;
pub mod robustness;
pub mod tracking;

pub use closed_loop::simulate;
pub use riccati::{RiccatiComparison, compare_with_gare, relative_error, row_major, solve_gare};
