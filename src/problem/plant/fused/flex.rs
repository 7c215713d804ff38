//! burn-flex's fused vehicle terms: the tensors' storage read in place, the
//! kernels' outputs made the new tensors.

use burn::backend::flex::FlexTensor;
use burn::backend::{Flex, TensorMetadata, tensor::FloatTensor};

use super::kernels::{self, TERMS};
use super::{VehicleKernels, VehicleOps};
use crate::foundation::host::{Float, by_dtype, contiguous, tensor, values};
use crate::problem::plant::VehiclePlantConfig;
use crate::problem::plant::{Dims, VEHICLE_DIMS};

fn forward<T: Float>(
    x: FlexTensor,
    u: FlexTensor,
    w: FlexTensor,
    plant: VehiclePlantConfig,
) -> FlexTensor {
    let (x, u, w) = (contiguous(x), contiguous(u), contiguous(w));
    let rows = x.shape()[0];
    let out = kernels::terms(&plant, values::<T>(&x), values(&u), values(&w));
    tensor(out, rows, TERMS)
}

fn backward<T: Float>(
    [x, u, w]: [FlexTensor; 3],
    grad: FlexTensor,
    plant: VehiclePlantConfig,
    wanted: [bool; 3],
) -> [Option<FlexTensor>; 3] {
    let (x, u, w, grad) = (
        contiguous(x),
        contiguous(u),
        contiguous(w),
        contiguous(grad),
    );
    let rows = x.shape()[0];
    let inputs = (values::<T>(&x), values(&u), values(&w));
    let [gx, gu, gw] = kernels::gradients(&plant, inputs, values(&grad), wanted);
    let Dims { n, m, q } = VEHICLE_DIMS;
    [
        gx.map(|v| tensor(v, rows, n)),
        gu.map(|v| tensor(v, rows, m)),
        gw.map(|v| tensor(v, rows, q)),
    ]
}

impl VehicleOps for Flex {
    fn vehicle_terms(
        x: FloatTensor<Self>,
        u: FloatTensor<Self>,
        w: FloatTensor<Self>,
        plant: VehiclePlantConfig,
    ) -> FloatTensor<Self> {
        by_dtype!(x, forward(x, u, w, plant))
    }
}

impl VehicleKernels for Flex {
    fn vehicle_terms_backward(
        inputs: [FloatTensor<Self>; 3],
        grad: FloatTensor<Self>,
        plant: VehiclePlantConfig,
        wanted: [bool; 3],
    ) -> [Option<FloatTensor<Self>>; 3] {
        by_dtype!(inputs[0], backward(inputs, grad, plant, wanted))
    }
}
