//! Each MLP layer as one fused backend operation (docs/design.md, "The tangent:
//! `dV/dx . xdot` without a double backward", made fast): `s(h W + b)` (the
//! output layer: no `s`), optionally with its tangent `s'(z) (hdot W)`, and a
//! hand-written backward, registered through burn's backend extension
//! mechanism. burn-flex runs it with the kernels of [`kernels`]; on the
//! autodiff backend it is one graph node whose backward calls the matching
//! kernel. Other backends use [`crate::approximator::Mlp`]'s plain tensor-op
//! path, which is also what the tests hold this one against.

mod autodiff;
mod flex;
pub mod kernels;

use burn::backend::tensor::FloatTensor;
use burn::backend::{Backend, BoolStore, Dispatch, backend_extension};
use burn::tensor::Tensor;

use super::{SELU_ALPHA, SELU_LAMBDA};
use crate::approximator::Activation;
use kernels::Wanted;

/// The fused dense layer on a backend.
#[backend_extension(Flex, Autodiff)]
pub trait DenseOps: Backend {
    /// `s(h W + b)` for the stacked input `[h; hdot]` `[2N, inputs]` when
    /// `tangent` (the output stacks `[a; s'(z) (hdot W)]`), or for `h` `[N, inputs]`.
    /// No activation (the output layer): `h W + b`, and `[z; hdot W]` stacked.
    fn dense(
        stacked: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        activation: Option<Activation>,
        tangent: bool,
    ) -> FloatTensor<Self>;

    /// `(g s'(z)) W'` from the layer's output `a = s(z)` (`g W'` with no
    /// activation, `output` then unread): one step of the
    /// reverse pass for `dV/dx`. By default composed of tensor operations
    /// (differentiable wherever those are); burn-flex fuses it.
    fn dense_input_gradient(
        output: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        activation: Option<Activation>,
    ) -> FloatTensor<Self> {
        let Some(activation) = activation else {
            return Self::float_matmul(grad, Self::float_transpose(weight));
        };
        let slope = match activation {
            Activation::Selu => {
                let positive =
                    Self::float_greater_elem(output.clone(), 0.0.into(), BoolStore::Native);
                let negative = Self::float_add_scalar(output, (SELU_LAMBDA * SELU_ALPHA).into());
                Self::float_mask_fill(negative, positive, SELU_LAMBDA.into())
            }
            Activation::Tanh => {
                let square = Self::float_mul(output.clone(), output);
                Self::float_add_scalar(Self::float_neg(square), 1.0.into())
            }
        };
        Self::float_matmul(Self::float_mul(grad, slope), Self::float_transpose(weight))
    }
}

/// The fused layer's backward (what the autodiff node calls).
pub trait DenseKernels: DenseOps {
    /// Gradients of the stacked input, the weight and the bias, as `wanted`.
    #[allow(clippy::too_many_arguments)]
    fn dense_backward(
        stacked: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        output: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        activation: Option<Activation>,
        tangent: bool,
        wanted: Wanted,
    ) -> [Option<FloatTensor<Self>>; 3];
}

/// [`DenseOps::dense`] on tensors of any backend that has it.
pub fn dense(
    stacked: Tensor<2>,
    weight: Tensor<2>,
    bias: Tensor<2>,
    activation: Option<Activation>,
    tangent: bool,
) -> Tensor<2> {
    Tensor::from_dispatch(<Dispatch as DenseOps>::dense(
        stacked.into_dispatch(),
        weight.into_dispatch(),
        bias.into_dispatch(),
        activation,
        tangent,
    ))
}

/// [`DenseOps::dense_input_gradient`] on tensors.
pub fn dense_input_gradient(
    output: Tensor<2>,
    weight: Tensor<2>,
    grad: Tensor<2>,
    activation: Option<Activation>,
) -> Tensor<2> {
    Tensor::from_dispatch(<Dispatch as DenseOps>::dense_input_gradient(
        output.into_dispatch(),
        weight.into_dispatch(),
        grad.into_dispatch(),
        activation,
    ))
}
