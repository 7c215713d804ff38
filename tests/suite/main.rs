//! The integration tests, one binary: each module is what was a test file
//! of its own, and they share `common`. One binary links the library once
//! (fifteen took about two minutes of CI's build) and runs every test on one
//! pool of test threads.

mod common;

mod anchor;
mod approximators;
mod ascent;
mod audit;
mod audit_gain;
mod audit_options;
mod audit_step;
mod blend;
mod checkpoint;
mod cli;
mod diagnostics;
mod expression;
mod expression_errors;
mod forms;
mod fused;
mod gare;
mod greedy;
mod hamiltonian;
mod layers;
mod library;
mod mlp;
mod newton;
mod onnx;
mod onnx_laws;
mod own_plant;
mod refusals;
mod resume;
mod run_folder;
mod simulate;
mod structure;
mod sweep;
mod tracking;
mod train_options;
mod training;
mod twins;
mod value_floor;
mod value_targets;
mod vehicle;
