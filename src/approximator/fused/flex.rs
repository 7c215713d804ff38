//! burn-flex's fused dense layer: the tensors' storage is read in place (a
//! strided view is made contiguous first) and the kernels' output buffers
//! become the new tensors, with no copies in between.

use burn::backend::flex::FlexTensor;
use burn::backend::{Flex, TensorMetadata, tensor::FloatTensor};
use burn::tensor::{DType, Element, TensorData};

use super::kernels::{self, DenseSaved, DenseShape, Real, Wanted};
use super::{DenseKernels, DenseOps};
use crate::experiment::Activation;

/// A float type both the kernels and burn-flex's storage know.
trait Float: Real + Element + bytemuck::Pod {}
impl Float for f32 {}
impl Float for f64 {}

/// Row-major storage of a tensor (made contiguous first if it is a view).
fn contiguous(tensor: FlexTensor) -> FlexTensor {
    if tensor.is_contiguous() && tensor.layout().start_offset() == 0 {
        tensor
    } else {
        tensor.to_contiguous()
    }
}

fn values<T: Float>(tensor: &FlexTensor) -> &[T] {
    tensor
        .as_slice::<T>()
        .expect("a contiguous tensor of the kernel's float type")
}

fn tensor<T: Float>(values: Vec<T>, rows: usize, cols: usize) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, [rows, cols]))
}

fn shape(stacked: &FlexTensor, weight: &FlexTensor, tangent: bool) -> DenseShape {
    let (rows, [inputs, outputs]) = (stacked.shape()[0], [weight.shape()[0], weight.shape()[1]]);
    assert_eq!(stacked.shape()[1], inputs, "dense layer: input width");
    assert!(
        !tangent || rows % 2 == 0,
        "dense layer: a tangent input stacks 2N rows"
    );
    DenseShape {
        batch: if tangent { rows / 2 } else { rows },
        tangent,
        inputs,
        outputs,
    }
}

fn forward<T: Float>(
    stacked: FlexTensor,
    weight: FlexTensor,
    bias: FlexTensor,
    activation: Option<Activation>,
    tangent: bool,
) -> FlexTensor {
    let (stacked, weight, bias) = (contiguous(stacked), contiguous(weight), contiguous(bias));
    let shape = shape(&stacked, &weight, tangent);
    let out = kernels::dense_forward(
        shape,
        activation,
        values::<T>(&stacked),
        values(&weight),
        values(&bias),
    );
    tensor(out, shape.rows(), shape.outputs)
}

#[allow(clippy::too_many_arguments)]
fn backward<T: Float>(
    stacked: FlexTensor,
    weight: FlexTensor,
    output: FlexTensor,
    grad: FlexTensor,
    activation: Option<Activation>,
    tangent: bool,
    wanted: Wanted,
) -> [Option<FlexTensor>; 3] {
    let (stacked, weight, output, grad) = (
        contiguous(stacked),
        contiguous(weight),
        contiguous(output),
        contiguous(grad),
    );
    let shape = shape(&stacked, &weight, tangent);
    let g = kernels::dense_backward(
        shape,
        activation,
        DenseSaved {
            stacked: values::<T>(&stacked),
            weight: values(&weight),
            output: values(&output),
        },
        values(&grad),
        wanted,
    );
    [
        g.input.map(|v| tensor(v, shape.rows(), shape.inputs)),
        g.weight.map(|v| tensor(v, shape.inputs, shape.outputs)),
        g.bias.map(|v| tensor(v, 1, shape.outputs)),
    ]
}

fn input_gradient<T: Float>(
    output: FlexTensor,
    weight: FlexTensor,
    grad: FlexTensor,
    activation: Option<Activation>,
) -> FlexTensor {
    let (output, weight, grad) = (contiguous(output), contiguous(weight), contiguous(grad));
    let shape = DenseShape {
        batch: output.shape()[0],
        tangent: false,
        inputs: weight.shape()[0],
        outputs: weight.shape()[1],
    };
    let ds = kernels::dense_input_gradient(
        shape,
        activation,
        values::<T>(&output),
        values(&weight),
        values(&grad),
    );
    tensor(ds, shape.batch, shape.inputs)
}

/// Run `$f::<T>` for the tensor's float type.
macro_rules! by_dtype {
    ($tensor:expr, $f:ident($($arg:expr),*)) => {
        match $tensor.dtype() {
            DType::F32 => $f::<f32>($($arg),*),
            DType::F64 => $f::<f64>($($arg),*),
            other => panic!("the fused dense layer runs in f32 or f64, not {other:?}"),
        }
    };
}

impl DenseOps for Flex {
    fn dense(
        stacked: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        activation: Option<Activation>,
        tangent: bool,
    ) -> FloatTensor<Self> {
        by_dtype!(stacked, forward(stacked, weight, bias, activation, tangent))
    }

    fn dense_input_gradient(
        output: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        activation: Option<Activation>,
    ) -> FloatTensor<Self> {
        by_dtype!(output, input_gradient(output, weight, grad, activation))
    }
}

impl DenseKernels for Flex {
    fn dense_backward(
        stacked: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        output: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        activation: Option<Activation>,
        tangent: bool,
        wanted: Wanted,
    ) -> [Option<FloatTensor<Self>>; 3] {
        by_dtype!(
            stacked,
            backward(stacked, weight, output, grad, activation, tangent, wanted)
        )
    }
}
