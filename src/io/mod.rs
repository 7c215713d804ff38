//! What tpi reads and writes besides its checkpoints: a run's folder, the
//! per-iteration metrics, exports, the controllers `--controller` names
//! (read into laws), and the reports and figures of the evaluation's
//! results.

pub mod audit;
pub mod controller;
pub mod export;
pub mod figures;
mod learning;
mod metrics;
mod number;
pub mod onnx;
mod run_dir;
pub mod simulation;
pub mod tracking;
mod verdict;

pub use learning::learning_curves;
pub use metrics::MetricsWriter;
pub use number::significant;
pub use run_dir::{CHECKPOINTS, RunDir, read_json, write_atomic};
pub use verdict::Verdict;
