//! What the host kernels (the fused layers, the vehicle's terms) share: the
//! float types they run in, burn-flex tensors read and made as host slices,
//! in place, and the registration of their gradients in autodiff's graph.

use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::flex::FlexTensor;
use burn::backend::{Backend, tensor::FloatTensor};
use burn::tensor::{Element, TensorData};

/// The float types the host kernels run in.
pub trait Real:
    Copy
    + Send
    + Sync
    + PartialOrd
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::AddAssign
    + 'static
{
    /// `0`.
    const ZERO: Self;
    /// `1`.
    const ONE: Self;
    /// From an f64 constant.
    fn of(value: f64) -> Self;
    /// `e^x` for `x <= 0` (where SELU and tanh need it), written so that
    /// the element-wise loops vectorise.
    fn exp_nonpositive(self) -> Self;
    /// `sin x`, the standard library's (as burn-flex's tensors use).
    fn sin(self) -> Self;
    /// `cos x`, the standard library's.
    fn cos(self) -> Self;
    /// `min(self, 0)`, as a select (vectorises).
    #[inline(always)]
    fn min_zero(self) -> Self {
        if self < Self::ZERO { self } else { Self::ZERO }
    }
    /// `|self|`, as a select (vectorises).
    #[inline(always)]
    fn abs(self) -> Self {
        if self < Self::ZERO {
            Self::ZERO - self
        } else {
            self
        }
    }
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    fn of(value: f64) -> Self {
        value as f32
    }
    fn sin(self) -> Self {
        f32::sin(self)
    }
    fn cos(self) -> Self {
        f32::cos(self)
    }
    /// Cephes `expf`: `x = k ln 2 + r` with `k` rounded by adding
    /// `1.5 * 2^23` (its bits then hold `k`), a degree-7 polynomial in `r`,
    /// and `2^k` built in the exponent bits; all selects, fused multiply-adds
    /// (one instruction each where the CPU has FMA, as every x86-v3 and v4
    /// one does) and integer arithmetic, so the loops vectorise. Within 1 ulp
    /// of `exp` on [-87, 0].
    #[inline(always)]
    fn exp_nonpositive(self) -> Self {
        const ROUND: f32 = 12_582_912.0;
        let x = if self < -87.0 { -87.0 } else { self };
        let t = x.mul_add(std::f32::consts::LOG2_E, ROUND);
        let k = t - ROUND;
        let r = k.mul_add(2.121_944_4e-4, k.mul_add(-0.693_359_4, x));
        let p = [
            1.398_2e-3,
            8.333_452e-3,
            4.166_579_6e-2,
            1.666_666_5e-1,
            0.5,
        ]
        .into_iter()
        .fold(1.987_569_1e-4_f32, |p, c| p.mul_add(r, c));
        let y = p.mul_add(r * r, r) + 1.0;
        y * f32::from_bits(
            t.to_bits()
                .wrapping_add(127u32.wrapping_sub(ROUND.to_bits()))
                << 23,
        )
    }
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    fn of(value: f64) -> Self {
        value
    }
    fn sin(self) -> Self {
        f64::sin(self)
    }
    fn cos(self) -> Self {
        f64::cos(self)
    }
    /// The standard library's `exp`, so f64 runs keep full precision.
    #[inline(always)]
    fn exp_nonpositive(self) -> Self {
        self.exp()
    }
}

/// A float type both the kernels and burn-flex's storage know.
pub trait Float: Real + Element + bytemuck::Pod {}
impl Float for f32 {}
impl Float for f64 {}

/// Row-major storage of a tensor (made contiguous first if it is a view).
pub fn contiguous(tensor: FlexTensor) -> FlexTensor {
    if tensor.is_contiguous() && tensor.layout().start_offset() == 0 {
        tensor
    } else {
        tensor.to_contiguous()
    }
}

/// The values of a contiguous tensor, in place.
pub fn values<T: Float>(tensor: &FlexTensor) -> &[T] {
    tensor
        .as_slice::<T>()
        .expect("a contiguous tensor of the kernel's float type")
}

/// A `[rows, cols]` tensor that takes `values` as its storage (no copy).
pub fn tensor<T: Float>(values: Vec<T>, rows: usize, cols: usize) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, [rows, cols]))
}

/// Run `$f::<T>` for the tensor's float type.
macro_rules! by_dtype_impl {
    ($tensor:expr, $f:ident($($arg:expr),*)) => {
        match $tensor.dtype() {
            burn::tensor::DType::F32 => $f::<f32>($($arg),*),
            burn::tensor::DType::F64 => $f::<f64>($($arg),*),
            other => panic!("the host kernels run in f32 or f64, not {other:?}"),
        }
    };
}
pub(crate) use by_dtype_impl as by_dtype;

/// Give each tracked parent of a fused operation's autodiff node its
/// gradient (`ids`: the parents' node ids, `None` where not tracked).
pub fn register_gradients<B: Backend, const N: usize>(
    grads: &mut Gradients,
    ids: [Option<NodeId>; N],
    gradients: [Option<FloatTensor<B>>; N],
) {
    for (id, gradient) in ids.into_iter().zip(gradients) {
        if let (Some(id), Some(gradient)) = (id, gradient) {
            grads.register::<B>(id, gradient);
        }
    }
}
