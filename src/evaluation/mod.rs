//! Checks of a trained controller against independent truth.

pub mod audit;
pub mod exact;
pub mod hinf;
pub mod law;
mod riccati;
pub mod robustness;
pub mod simulation;
pub mod tracking;

pub use riccati::{
    RiccatiComparison, compare_with_gare, raise_gamma_of, relative_error, row_major, solve_gare,
};
