//! A small builder of ONNX graphs over the `onnx-protobuf` messages: float
//! constants become initializers, each operation one node with a fresh
//! output name, and the finished graph one model with one float32 input
//! `[batch, n]` and one float32 output `[batch, k]`, the batch a named
//! (dynamic) dimension. Between them a graph computes in float32 or in
//! float64 (its [`Arithmetic`]).

use onnx_protobuf::attribute_proto::AttributeType;
use onnx_protobuf::tensor_proto::DataType;
use onnx_protobuf::tensor_shape_proto::{Dimension, dimension};
use onnx_protobuf::type_proto;
use onnx_protobuf::{
    AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto, StringStringEntryProto,
    TensorProto, TensorShapeProto, TypeProto, ValueInfoProto,
};

/// The operator set the models are written against (ONNX 1.8, which every
/// current runtime reads).
pub const OPSET: i64 = 13;

/// The IR version of opset 13 (ONNX 1.8).
pub const IR_VERSION: i64 = 7;

/// The name of the batch dimension of the input and the output.
pub const BATCH: &str = "batch";

/// The float type a graph computes in between its float32 input and output.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Arithmetic {
    /// float32 throughout: the networks, the linear feedback and the
    /// formulas, which a runtime's float32 kernels evaluate to within 1e-6
    /// of the output's scale.
    #[default]
    Single,
    /// float64 between a cast of the input and one of the output: the
    /// greedy law, whose `B' dV/dx` (the value's reverse pass, then a sum
    /// with cancellation) float32 rounds by 2e-6 of the output's scale.
    Double,
}

impl Arithmetic {
    /// The ONNX element type of the graph's values.
    fn data_type(self) -> DataType {
        match self {
            Arithmetic::Single => DataType::FLOAT,
            Arithmetic::Double => DataType::DOUBLE,
        }
    }

    /// The name in the model's metadata.
    pub fn name(self) -> &'static str {
        match self {
            Arithmetic::Single => "float32",
            Arithmetic::Double => "float64",
        }
    }
}

/// A graph under construction. Every value is named; the builder hands out
/// the names.
#[derive(Debug, Default)]
pub struct Graph {
    nodes: Vec<NodeProto>,
    initializers: Vec<TensorProto>,
    count: usize,
    arithmetic: Arithmetic,
    /// The dotted names given to constants as they are (a network's
    /// `policy.layers.0.weight`), so a reader finds them by the export's
    /// names.
    named: std::collections::HashSet<String>,
}

/// An attribute of a node.
pub enum Attribute {
    /// A float.
    Float(f32),
    /// An integer.
    Int(i64),
}

impl Graph {
    /// An empty graph computing in `arithmetic`.
    pub fn new(arithmetic: Arithmetic) -> Self {
        Graph {
            arithmetic,
            ..Default::default()
        }
    }

    /// The float type the graph computes in.
    pub fn arithmetic(&self) -> Arithmetic {
        self.arithmetic
    }

    /// The graph's working copy of the model's float32 input `name`: the
    /// input itself, or its cast to float64.
    pub fn input(&mut self, name: &str) -> String {
        match self.arithmetic {
            Arithmetic::Single => name.to_string(),
            Arithmetic::Double => self.cast(name, DataType::DOUBLE),
        }
    }

    fn cast(&mut self, a: &str, to: DataType) -> String {
        self.node("Cast", &[a], &[("to", Attribute::Int(to as i64))])
    }

    fn fresh(&mut self, stem: &str) -> String {
        self.count += 1;
        format!("{stem}_{}", self.count)
    }

    /// A float constant of `shape` (row-major `values`), stored in the
    /// graph's arithmetic. A dotted `stem` (`value.layers.0.bias`) is its
    /// name where it is the first of that name; any other gets a number.
    pub fn constant(&mut self, stem: &str, values: &[f64], shape: &[usize]) -> String {
        debug_assert_eq!(values.len(), shape.iter().product::<usize>());
        let name = match stem.contains('.') && self.named.insert(stem.to_string()) {
            true => stem.to_string(),
            false => self.fresh(stem),
        };
        let (float_data, double_data) = match self.arithmetic {
            Arithmetic::Single => (values.iter().map(|&v| v as f32).collect(), vec![]),
            Arithmetic::Double => (vec![], values.to_vec()),
        };
        self.initializers.push(TensorProto {
            name: name.clone(),
            dims: shape.iter().map(|&d| d as i64).collect(),
            data_type: self.arithmetic.data_type() as i32,
            float_data,
            double_data,
            ..Default::default()
        });
        name
    }

    /// A float scalar (rank 0), broadcast against any tensor.
    pub fn scalar(&mut self, value: f64) -> String {
        self.constant("c", &[value], &[])
    }

    /// A one-dimensional int64 constant (indices, axes, shapes).
    pub fn ints(&mut self, values: &[i64]) -> String {
        let name = self.fresh("i");
        self.initializers.push(TensorProto {
            name: name.clone(),
            dims: vec![values.len() as i64],
            data_type: DataType::INT64 as i32,
            int64_data: values.to_vec(),
            ..Default::default()
        });
        name
    }

    /// A node `op(inputs)` with `attributes`; the name of its output.
    pub fn node(&mut self, op: &str, inputs: &[&str], attributes: &[(&str, Attribute)]) -> String {
        let output = self.fresh(&op.to_lowercase());
        self.nodes.push(NodeProto {
            op_type: op.to_string(),
            name: format!("{output}_node"),
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![output.clone()],
            attribute: attributes
                .iter()
                .map(|(name, value)| attribute(name, value))
                .collect(),
            ..Default::default()
        });
        output
    }

    /// `op(inputs)` without attributes.
    pub fn op(&mut self, op: &str, inputs: &[&str]) -> String {
        self.node(op, inputs, &[])
    }

    /// `a + b` (broadcast).
    pub fn add(&mut self, a: &str, b: &str) -> String {
        self.op("Add", &[a, b])
    }

    /// `a - b` (broadcast).
    pub fn sub(&mut self, a: &str, b: &str) -> String {
        self.op("Sub", &[a, b])
    }

    /// `a * b` (broadcast).
    pub fn mul(&mut self, a: &str, b: &str) -> String {
        self.op("Mul", &[a, b])
    }

    /// `a / b` (broadcast).
    pub fn div(&mut self, a: &str, b: &str) -> String {
        self.op("Div", &[a, b])
    }

    /// `a * c` for a constant `c`.
    pub fn mul_scalar(&mut self, a: &str, c: f64) -> String {
        let c = self.scalar(c);
        self.mul(a, &c)
    }

    /// `a + c` for a constant `c`.
    pub fn add_scalar(&mut self, a: &str, c: f64) -> String {
        let c = self.scalar(c);
        self.add(a, &c)
    }

    /// `a @ b`.
    pub fn matmul(&mut self, a: &str, b: &str) -> String {
        self.op("MatMul", &[a, b])
    }

    /// `f(a)` for a one-input operator (`Tanh`, `Exp`, ...).
    pub fn unary(&mut self, op: &str, a: &str) -> String {
        self.op(op, &[a])
    }

    /// Column `i` of a `[batch, n]` tensor, `[batch, 1]`.
    pub fn column(&mut self, x: &str, i: usize) -> String {
        let index = self.ints(&[i as i64]);
        self.node("Gather", &[x, &index], &[("axis", Attribute::Int(1))])
    }

    /// The sum over the columns of `[batch, n]`, `[batch, 1]`.
    pub fn row_sum(&mut self, a: &str) -> String {
        let axes = self.ints(&[1]);
        self.node("ReduceSum", &[a, &axes], &[("keepdims", Attribute::Int(1))])
    }

    /// `[batch, k]` tensors side by side.
    pub fn concat_columns(&mut self, columns: &[String]) -> String {
        if columns.len() == 1 {
            return columns[0].clone();
        }
        let inputs: Vec<&str> = columns.iter().map(String::as_str).collect();
        self.node("Concat", &inputs, &[("axis", Attribute::Int(1))])
    }

    /// A `[batch, 1]` column of the constant `c`, the batch that of `x`.
    pub fn full_column(&mut self, x: &str, c: f64) -> String {
        let shape = self.op("Shape", &[x]);
        let (start, end) = (self.ints(&[0]), self.ints(&[1]));
        let batch = self.op("Slice", &[&shape, &start, &end]);
        let one = self.ints(&[1]);
        let target = self.node("Concat", &[&batch, &one], &[("axis", Attribute::Int(0))]);
        let c = self.constant("c", &[c], &[1, 1]);
        self.op("Expand", &[&c, &target])
    }

    /// The finished model: `input` `[batch, n]` to `output` (the name of a
    /// value of this graph) `[batch, k]`, renamed `output_name`, with
    /// `metadata` as its metadata_props.
    pub fn model(
        mut self,
        input: (&str, usize),
        output: (&str, &str, usize),
        doc: String,
        metadata: Vec<(String, String)>,
    ) -> ModelProto {
        let (from, output_name, k) = output;
        let from = match self.arithmetic {
            Arithmetic::Single => from.to_string(),
            Arithmetic::Double => self.cast(from, DataType::FLOAT),
        };
        self.nodes.push(NodeProto {
            op_type: "Identity".into(),
            name: format!("{output_name}_node"),
            input: vec![from],
            output: vec![output_name.to_string()],
            ..Default::default()
        });
        // Constants no node reads (a network's `W'` where no reverse pass
        // is written) are left out: runtimes warn of each.
        let read: std::collections::HashSet<&str> = self
            .nodes
            .iter()
            .flat_map(|n| n.input.iter().map(String::as_str))
            .collect();
        let initializer = self
            .initializers
            .into_iter()
            .filter(|t| read.contains(t.name.as_str()))
            .collect();
        let graph = GraphProto {
            name: "tpi".into(),
            node: self.nodes,
            initializer,
            input: vec![value_info(input.0, input.1)],
            output: vec![value_info(output_name, k)],
            doc_string: doc.clone(),
            ..Default::default()
        };
        ModelProto {
            ir_version: IR_VERSION,
            opset_import: vec![OperatorSetIdProto {
                domain: String::new(),
                version: OPSET,
                ..Default::default()
            }],
            producer_name: "tpi".into(),
            producer_version: env!("CARGO_PKG_VERSION").into(),
            doc_string: doc,
            graph: Some(graph).into(),
            metadata_props: metadata
                .into_iter()
                .map(|(key, value)| StringStringEntryProto {
                    key,
                    value,
                    ..Default::default()
                })
                .collect(),
            ..Default::default()
        }
    }
}

fn attribute(name: &str, value: &Attribute) -> AttributeProto {
    let mut a = AttributeProto {
        name: name.to_string(),
        ..Default::default()
    };
    match value {
        Attribute::Float(f) => {
            a.type_ = AttributeType::FLOAT.into();
            a.f = *f;
        }
        Attribute::Int(i) => {
            a.type_ = AttributeType::INT.into();
            a.i = *i;
        }
    }
    a
}

/// A float tensor `[batch, k]`.
fn value_info(name: &str, k: usize) -> ValueInfoProto {
    let dim = |value| Dimension {
        value: Some(value),
        ..Default::default()
    };
    let shape = TensorShapeProto {
        dim: vec![
            dim(dimension::Value::DimParam(BATCH.into())),
            dim(dimension::Value::DimValue(k as i64)),
        ],
        ..Default::default()
    };
    ValueInfoProto {
        name: name.to_string(),
        type_: Some(TypeProto {
            value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                elem_type: DataType::FLOAT as i32,
                shape: Some(shape).into(),
                ..Default::default()
            })),
            ..Default::default()
        })
        .into(),
        ..Default::default()
    }
}
