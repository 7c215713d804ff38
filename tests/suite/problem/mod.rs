//! The problems a user poses: the game Riccati solver, the plants (formulas and
//! their errors, Rust plants, a plant of one's own, the vehicle) and the exact
//! games.

pub(crate) mod expression;
mod expression_errors;
mod gare;
mod library;
mod own_plant;
mod twins;
mod vehicle;
