//! The parts of the iteration, under the trainer that runs them and the
//! evaluation that reuses the closed loop: the Hamiltonian, the state set,
//! the optimisers, the safety net, the closed loop (laws, rollouts, the
//! step), and what holds the value against the cost paid (the value check,
//! the value targets).

pub mod closed_loop;
pub mod hamiltonian;
pub mod optimizer;
pub mod rollback;
pub mod state_set;
pub mod value_check;
pub mod value_targets;
