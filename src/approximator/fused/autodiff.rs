//! The fused layer as one node of burn's autodiff graph, with a hand-written
//! backward: the forward keeps its input, weight and output; the backward
//! computes only the gradients of the parents that are tracked.

use burn::backend::autodiff::Autodiff;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::{Backend, tensor::FloatTensor};

use super::kernels::Wanted;
use super::{DenseKernels, DenseOps};
use crate::approximator::Activation;
use crate::foundation::host::register_gradients;

/// What the backward of one layer call reads.
#[derive(Debug, Clone)]
struct DenseState<B: Backend> {
    stacked: FloatTensor<B>,
    weight: FloatTensor<B>,
    output: FloatTensor<B>,
    activation: Option<Activation>,
    tangent: bool,
}

#[derive(Debug)]
struct DenseBackward;

impl<B: Backend + DenseKernels> Backward<B, 3> for DenseBackward {
    type State = DenseState<B>;

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let ids = ops.parents.each_ref().map(|p| p.as_ref().map(|p| p.id));
        let [stacked, weight, bias] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let s = ops.state;
        let wanted = Wanted {
            input: stacked.is_some(),
            weight: weight.is_some(),
            bias: bias.is_some(),
        };
        let gradients = B::dense_backward(
            s.stacked,
            s.weight,
            s.output,
            grad,
            s.activation,
            s.tangent,
            wanted,
        );
        register_gradients::<B, 3>(grads, ids, gradients);
    }
}

impl<B: Backend + DenseKernels, C: CheckpointStrategy> DenseOps for Autodiff<B, C> {
    fn dense(
        stacked: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        activation: Option<Activation>,
        tangent: bool,
    ) -> FloatTensor<Self> {
        let guards = [stacked.node(), weight.node(), bias.node()];
        let (stacked, weight, bias) = (
            stacked.into_primitive(),
            weight.into_primitive(),
            bias.into_primitive(),
        );
        match DenseBackward
            .prepare::<C>(guards)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let output = B::dense(stacked.clone(), weight.clone(), bias, activation, tangent);
                let state = DenseState {
                    stacked,
                    weight,
                    output: output.clone(),
                    activation,
                    tangent,
                };
                prep.finish(state, output)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(B::dense(stacked, weight, bias, activation, tangent))
            }
        }
    }
}
