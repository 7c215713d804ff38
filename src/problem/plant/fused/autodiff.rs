//! The fused vehicle terms as one node of burn's autodiff graph: the forward
//! keeps its three inputs, the backward computes the gradients of the
//! tracked ones.

use burn::backend::autodiff::Autodiff;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::{Backend, tensor::FloatTensor};

use super::{VehicleKernels, VehicleOps};
use crate::foundation::host::register_gradients;
use crate::problem::plant::VehiclePlantConfig;

/// What the backward of one call reads.
#[derive(Debug, Clone)]
struct TermsState<B: Backend> {
    inputs: [FloatTensor<B>; 3],
    plant: VehiclePlantConfig,
}

#[derive(Debug)]
struct TermsBackward;

impl<B: Backend + VehicleKernels> Backward<B, 3> for TermsBackward {
    type State = TermsState<B>;

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<B>(&ops.node);
        let wanted = ops.parents.each_ref().map(Option::is_some);
        let s = ops.state;
        let gradients = B::vehicle_terms_backward(s.inputs, grad, s.plant, wanted);
        let ids = ops.parents.each_ref().map(|p| p.as_ref().map(|p| p.id));
        register_gradients::<B, 3>(grads, ids, gradients);
    }
}

impl<B: Backend + VehicleKernels, C: CheckpointStrategy> VehicleOps for Autodiff<B, C> {
    fn vehicle_terms(
        x: FloatTensor<Self>,
        u: FloatTensor<Self>,
        w: FloatTensor<Self>,
        plant: VehiclePlantConfig,
    ) -> FloatTensor<Self> {
        let guards = [x.node(), u.node(), w.node()];
        let inputs = [x.into_primitive(), u.into_primitive(), w.into_primitive()];
        match TermsBackward
            .prepare::<C>(guards)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let [x, u, w] = inputs.clone();
                let output = B::vehicle_terms(x, u, w, plant.clone());
                prep.finish(TermsState { inputs, plant }, output)
            }
            OpsKind::UnTracked(prep) => {
                let [x, u, w] = inputs;
                prep.finish(B::vehicle_terms(x, u, w, plant))
            }
        }
    }
}
