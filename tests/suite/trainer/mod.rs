//! The trainer: the structure it builds from an experiment, whole runs, their
//! diagnostics, checkpoints and exact resume.

pub(crate) mod checkpoint;
mod diagnostics;
mod resume;
mod structure;
mod training;
