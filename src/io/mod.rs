//! Files a run writes: its folder, the per-iteration metrics, checkpoints.

pub mod checkpoint;
pub mod export;
pub mod figures;
mod metrics;
mod run_dir;

pub use metrics::{IterationReport, MetricsWriter};
pub use run_dir::{RunDir, write_atomic};
