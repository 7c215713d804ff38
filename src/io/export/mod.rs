//! Export of trained networks for use outside tpi: a safetensors file whose
//! header metadata (key `tpi`) says everything needed to evaluate them (layer
//! order and sizes, activations, head, output scale, input and output names
//! with units, the experiment, the iteration, the tpi version), optionally the
//! same as plain JSON. `tpi act` reads it back.
//!
//! Writing is `write.rs`, reading back `read.rs`.

mod onnx_law;
mod read;
mod write;

pub use read::{ImportedPolicy, read_experiment_name, read_policy};
pub(crate) use write::named;
pub use write::{
    ExportContext, NamedTensor, NetworkExport, blend_description, greedy_export, metadata,
    policy_export, value_export, write,
};

/// Key of the metadata entry in the safetensors header.
pub const METADATA_KEY: &str = "tpi";
