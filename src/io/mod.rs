//! Files a run writes besides its checkpoints: its folder, the per-iteration
//! metrics, exports and figures.

pub mod audit;
pub mod evaluation;
pub mod export;
pub mod figures;
pub mod onnx;
mod learning;
mod metrics;
mod run_dir;
mod verdict;

pub use learning::learning_curves;
pub use metrics::MetricsWriter;
pub use run_dir::{CHECKPOINTS, RunDir, read_json, write_atomic};
pub use verdict::Verdict;
