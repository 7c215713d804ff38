//! burn-flex's fused dense layer: the tensors' storage is read in place (a
//! strided view is made contiguous first) and the kernels' output buffers
//! become the new tensors, with no copies in between.

use burn::backend::flex::FlexTensor;
use burn::backend::{Flex, TensorMetadata, tensor::FloatTensor};

use super::kernels::{self, DenseSaved, DenseShape, Wanted};
use super::{DenseKernels, DenseOps};
use crate::approximator::Activation;
use crate::foundation::host::{Float, by_dtype, contiguous, tensor, values};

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
