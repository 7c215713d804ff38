//! Export of trained networks for use outside tpi: a safetensors file whose
//! header metadata (key `tpi`) says everything needed to evaluate them (layer
//! order and sizes, activations, head, output scale, input and output names
//! with units, the experiment, the iteration, the tpi version), optionally the
//! same as plain JSON. `tpi act` reads it back.
//!
//! The document is `document.rs`, writing `write.rs`, reading back `read.rs`.

mod document;
mod onnx_law;
mod read;
mod write;

pub(crate) use document::named;
pub use document::{
    AnchorEntry, BlendEntry, Definitions, ExportDocument, GreedyEntry, LayerEntry, MirrorEntry,
    MlpEntry, Named, Network, NetworkKind, Networks, PriorEntry, TensorValues,
};
pub use read::{ImportedPolicy, read_experiment_name, read_policy};
pub use write::{
    ExportContext, NamedTensor, NetworkExport, greedy_export, metadata, policy_export,
    value_export, write,
};

/// Key of the metadata entry in the safetensors header.
pub const METADATA_KEY: &str = "tpi";
