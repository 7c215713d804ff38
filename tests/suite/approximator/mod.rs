//! The approximators against independent truth: the tangent and gradients of
//! every kind of network, the prior's forms, the fused kernels, the anchored
//! policy, the blended value, the greedy law.

pub(crate) mod anchor;
mod approximators;
pub(crate) mod blend;
mod forms;
mod fused;
pub(crate) mod greedy;
mod input;
mod mlp;
mod newton;
mod value_floor;
