//! Whole runs, each a library call under a command: a training run in its
//! folder (`run`), the benchmarks (`bench`), sweeps of many runs
//! (`sweep`), and the paper's comparisons (`reproduce`).

pub mod bench;
pub mod reproduce;
pub mod run;
pub mod sweep;
