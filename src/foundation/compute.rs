//! Where tensors live and in which precision: the backend and float type chosen
//! at run time (`--backend`, `--precision`), and the few helpers that create
//! tensors on it. Every tensor is created with an explicit dtype, so f32 and f64
//! runs can share one process (burn's device defaults are global and set once).

use burn::tensor::{DType, Device, FloatDType, Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// CPU backend that runs the tensors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum BackendKind {
    /// burn-ndarray (deprecated upstream in burn 0.22; slower, kept selectable).
    Ndarray,
    /// burn-flex, burn-ndarray's maintained successor, with tpi's fused MLP layers: the fast one.
    #[default]
    Flex,
}

/// Floating-point precision of every tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Precision {
    /// 32-bit floats.
    #[default]
    F32,
    /// 64-bit floats.
    F64,
}

/// A device without autodiff and the float dtype; autodiff is switched on per use.
#[derive(Debug, Clone)]
pub struct Compute {
    device: Device,
    dtype: DType,
    fused: bool,
}

impl Compute {
    /// The device and dtype for a backend and precision.
    pub fn new(backend: BackendKind, precision: Precision) -> Self {
        let device = match backend {
            // The user asked for burn-ndarray by name; it still works in burn 0.22.1.
            #[allow(deprecated)]
            BackendKind::Ndarray => Device::ndarray(),
            BackendKind::Flex => Device::flex(),
        };
        let (dtype, float) = match precision {
            Precision::F32 => (DType::F32, FloatDType::F32),
            Precision::F64 => (DType::F64, FloatDType::F64),
        };
        // burn restores optimiser state (Adam's moments) on `Device::default()`
        // in that device's default float type, so make it the run's precision.
        // This only takes before the device's first tensor: a process keeps the
        // precision of its first run for that (the CLI runs one per process).
        for mut d in [Device::default(), device.clone()] {
            let _ = d.configure(float);
        }
        Self {
            device,
            dtype,
            fused: backend == BackendKind::Flex,
        }
    }

    /// burn-flex in f64, for side computations that must not depend on the
    /// run's backend or precision (the linearisation behind the value prior:
    /// burn's autodiff of a division by a scalar rounds its reciprocal to
    /// f32, the fused plants' hand-written backward does not). Leaves the
    /// devices' defaults as they are.
    pub fn exact() -> Self {
        Self {
            device: Device::flex(),
            dtype: DType::F64,
            fused: true,
        }
    }

    /// The same, with networks and plants built on the plain tensor-op path
    /// instead of the fused operations (to check one against the other, or
    /// time them).
    pub fn plain_ops(mut self) -> Self {
        self.fused = false;
        self
    }

    /// Whether networks and plants use the fused operations: the layers of
    /// [`crate::approximator::fused`], the vehicle's terms of
    /// [`crate::problem::plant::fused`] (burn-flex has them).
    pub fn fused_ops(&self) -> bool {
        self.fused
    }

    /// The plain device (no gradient tracking).
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The same device with autodiff, for the parameters being trained.
    pub fn autodiff_device(&self) -> Device {
        self.device.clone().autodiff()
    }

    /// The float dtype of every tensor.
    pub fn dtype(&self) -> DType {
        self.dtype
    }

    /// A `[rows, cols]` tensor from row-major values.
    pub fn tensor(&self, values: Vec<f64>, rows: usize, cols: usize) -> Tensor<2> {
        self.tensor_on(values, rows, cols, &self.device)
    }

    /// A `[rows, cols]` tensor from row-major values on a given device.
    pub fn tensor_on(
        &self,
        values: Vec<f64>,
        rows: usize,
        cols: usize,
        device: &Device,
    ) -> Tensor<2> {
        Tensor::from_data(TensorData::new(values, [rows, cols]), (device, self.dtype))
    }

    /// A matrix given as rows.
    pub fn matrix(&self, rows: &[Vec<f64>]) -> Tensor<2> {
        let cols = rows.first().map_or(0, Vec::len);
        self.tensor(rows.concat(), rows.len(), cols)
    }

    /// A `[rows, cols]` tensor of zeros.
    pub fn zeros(&self, rows: usize, cols: usize) -> Tensor<2> {
        Tensor::zeros([rows, cols], (&self.device, self.dtype))
    }
}

/// The values of a tensor as f64, row-major (a host copy: keep it off the hot path).
pub fn to_vec<const D: usize>(tensor: Tensor<D>) -> Vec<f64> {
    tensor
        .into_data()
        .try_into_vec_as::<f64>()
        .expect("float tensors convert to f64")
}

/// The single value of a one-element tensor.
pub fn scalar(tensor: Tensor<1>) -> f64 {
    tensor.into_scalar::<f64>()
}
