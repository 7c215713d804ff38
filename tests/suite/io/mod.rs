//! What tpi writes: ONNX models run by another runtime, the run folder.

pub(crate) mod onnx;
mod onnx_laws;
mod run_folder;
