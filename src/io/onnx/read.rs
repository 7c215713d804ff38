//! Reading back an ONNX model tpi wrote: its metadata_props and its float
//! initializers by name, which is all `tpi act`, `tpi simulate` and the
//! audit need to rebuild the law (the graph itself is for other runtimes).

use std::collections::{BTreeMap, HashMap};

use onnx_protobuf::tensor_proto::DataType;
use onnx_protobuf::{Message, ModelProto, TensorProto};

/// An ONNX model's metadata and float constants.
#[derive(Debug, Clone, Default)]
pub struct OnnxFile {
    /// metadata_props, key to value.
    pub metadata: BTreeMap<String, String>,
    /// The float initializers: name to `(shape, row-major values)`.
    pub initializers: HashMap<String, (Vec<usize>, Vec<f64>)>,
}

/// Whether `bytes` look like an ONNX model rather than a safetensors file
/// (whose first eight bytes are its header's length, then `{`).
pub fn looks_like_onnx(bytes: &[u8]) -> bool {
    bytes.len() > 8 && bytes[8] != b'{' && ModelProto::parse_from_bytes(bytes).is_ok()
}

/// Parse `bytes`; the error says what is wrong, for the caller to prefix
/// with the path.
pub fn read(bytes: &[u8]) -> Result<OnnxFile, String> {
    let model =
        ModelProto::parse_from_bytes(bytes).map_err(|e| format!("not an ONNX model: {e}"))?;
    let metadata = model
        .metadata_props
        .iter()
        .map(|p| (p.key.clone(), p.value.clone()))
        .collect();
    let initializers = model
        .graph
        .iter()
        .flat_map(|g| &g.initializer)
        .filter_map(|t| floats(t).map(|v| (t.name.clone(), v)))
        .collect();
    Ok(OnnxFile {
        metadata,
        initializers,
    })
}

/// A float or double initializer's shape and values; `None` for others.
fn floats(t: &TensorProto) -> Option<(Vec<usize>, Vec<f64>)> {
    let shape: Vec<usize> = t.dims.iter().map(|&d| d as usize).collect();
    let values: Vec<f64> = if t.data_type == DataType::FLOAT as i32 {
        match t.raw_data.is_empty() {
            true => t.float_data.iter().map(|&v| v as f64).collect(),
            false => t
                .raw_data
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")) as f64)
                .collect(),
        }
    } else if t.data_type == DataType::DOUBLE as i32 {
        match t.raw_data.is_empty() {
            true => t.double_data.clone(),
            false => t
                .raw_data
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
                .collect(),
        }
    } else {
        return None;
    };
    Some((shape, values))
}
