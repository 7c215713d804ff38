//! The vehicle's dynamics and utility, `[F | l]`, as one fused backend
//! operation with a hand-written backward, registered through burn's backend
//! extension mechanism like the MLP layers ([`crate::approximator::fused`]).
//! The tensor expressions of [`super::VehiclePlant`] are some sixty small
//! operations on `[N, 1]` columns, each with its allocation and, on the
//! autodiff backend, its graph node; this is one pass over the agents.
//! burn-flex has it; other backends use the tensor expressions, which the
//! tests hold this against.

mod autodiff;
mod flex;
pub mod kernels;

use burn::backend::tensor::FloatTensor;
use burn::backend::{Backend, Dispatch, backend_extension};
use burn::tensor::Tensor;

pub use kernels::TERMS;

use crate::problem::plant::VehiclePlantConfig;

/// The vehicle's terms on a backend.
#[backend_extension(Flex, Autodiff)]
pub trait VehicleOps: Backend {
    /// `[F | l]` `[N, 6]` for states `x` `[N, 5]`, controls `u` `[N, 2]` and
    /// disturbances `w` `[N, 1]`.
    fn vehicle_terms(
        x: FloatTensor<Self>,
        u: FloatTensor<Self>,
        w: FloatTensor<Self>,
        plant: VehiclePlantConfig,
    ) -> FloatTensor<Self>;
}

/// The fused terms' backward (what the autodiff node calls).
pub trait VehicleKernels: VehicleOps {
    /// Gradients of `x`, `u` and `w` for the terms' gradient `grad`, as `wanted`.
    fn vehicle_terms_backward(
        inputs: [FloatTensor<Self>; 3],
        grad: FloatTensor<Self>,
        plant: VehiclePlantConfig,
        wanted: [bool; 3],
    ) -> [Option<FloatTensor<Self>>; 3];
}

/// [`VehicleOps::vehicle_terms`] on tensors of any backend that has it.
pub fn vehicle_terms(
    x: Tensor<2>,
    u: Tensor<2>,
    w: Tensor<2>,
    plant: VehiclePlantConfig,
) -> Tensor<2> {
    Tensor::from_dispatch(<Dispatch as VehicleOps>::vehicle_terms(
        x.into_dispatch(),
        u.into_dispatch(),
        w.into_dispatch(),
        plant,
    ))
}
