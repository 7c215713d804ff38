//! Whole runs as one: sweeps through the binary.

mod sweep;
