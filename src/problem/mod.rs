//! The problem a user poses: the plant (library, formula, vehicle, exact
//! games) with what it knows of its exact answer, and the game algebraic
//! Riccati equation of its linearisation.

pub mod gare;
pub mod plant;
