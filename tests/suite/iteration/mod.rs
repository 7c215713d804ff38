//! The parts of one iteration: the Hamiltonian and its gradients, the value
//! targets.

mod hamiltonian;
mod value_targets;
