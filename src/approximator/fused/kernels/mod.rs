//! The fused dense layer on host slices: the products of a block of rows,
//! then one pass over them that adds the bias, applies the activation and, for
//! the tangent rows, multiplies by the activation's slope; and the matching
//! backward. Matrices are row-major. The two passes are `forward.rs` and
//! `backward.rs`; this file holds what they share: the activations, the
//! products and the split of the rows into tasks.
//!
//! A *stacked* input holds `R` rows: the `N` batch rows `h`, then, for a
//! tangent layer, the `N` tangent rows `hdot` (`R = 2N`); both halves go
//! through the same weight.
//!
//! Work is split by rows: each task takes a fixed block of batch rows (and
//! their tangent rows) and runs everything for them on one core, the products
//! on the `gemm` crate (AVX-512 where the CPU has it) and the element-wise
//! pass while the block is in cache, compiled for the best instruction set
//! found at run time (`pulp`). A layer with few inputs (the first, on the
//! state) goes row by row in one pass instead, and one with few outputs (the
//! output layer) runs its products through `W'` and direct loops. The weight
//! and bias gradients are sums over rows: each task gives a partial sum and
//! they are added in block order, so results do not depend on the number of
//! threads.

use std::mem::MaybeUninit;

use gemm::Parallelism;

use crate::approximator::Activation;
use crate::approximator::{SELU_ALPHA, SELU_LAMBDA};
use crate::foundation::host::Real;
use crate::foundation::parallel::map_tasks;

/// Batch rows per task: a task runs the products and the element-wise pass
/// of its rows (and their tangent rows) on one core, while they are in cache.
/// Fixed, so the sums over tasks do not depend on the number of threads.
const BLOCK_ROWS: usize = 512;

/// Below this many inputs or outputs (the first layer sees the state, `n` of
/// them) a direct loop beats `gemm`'s packing.
const SMALL: usize = 16;

/// `s(z)`; no activation (the output layer) is the identity.
#[inline(always)]
fn activate<T: Real>(activation: Option<Activation>, z: T) -> T {
    let Some(activation) = activation else {
        return z;
    };
    match activation {
        // lambda (z - min(z, 0) + alpha (e^min(z, 0) - 1)): e^x only for x <= 0.
        Activation::Selu => {
            let negative = z.min_zero();
            T::of(SELU_LAMBDA)
                * (z - negative + T::of(SELU_ALPHA) * (negative.exp_nonpositive() - T::ONE))
        }
        // sign(z) (1 - e^-2|z|) / (1 + e^-2|z|).
        Activation::Tanh => {
            let e = (T::of(-2.0) * z.abs()).exp_nonpositive();
            let t = (T::ONE - e) / (T::ONE + e);
            if z < T::ZERO { T::ZERO - t } else { t }
        }
    }
}

/// `s'(z)` from the output `a = s(z)` (SELU: `a > 0` exactly when `z > 0`,
/// and `s' = a + lambda alpha` below zero).
#[inline(always)]
fn slope<T: Real>(activation: Option<Activation>, a: T) -> T {
    let Some(activation) = activation else {
        return T::ONE;
    };
    match activation {
        Activation::Selu => {
            if a > T::ZERO {
                T::of(SELU_LAMBDA)
            } else {
                a + T::of(SELU_LAMBDA * SELU_ALPHA)
            }
        }
        Activation::Tanh => T::ONE - a * a,
    }
}

/// `s''(z) / s'(z)` from the output `a = s(z)`, so that the backward's
/// `zdot s''(z)` is the forward's tangent output `adot = s'(z) zdot` times
/// it, and `zdot` need not be kept: SELU 1 below zero (where `s'' = s'`),
/// 0 above; tanh `-2 a`; no activation 0.
#[inline(always)]
fn relative_curvature<T: Real>(activation: Option<Activation>, a: T) -> T {
    match activation {
        None => T::ZERO,
        Some(Activation::Selu) => {
            if a > T::ZERO {
                T::ZERO
            } else {
                T::ONE
            }
        }
        Some(Activation::Tanh) => T::of(-2.0) * a,
    }
}

/// A function whose body is compiled for each instruction set `pulp` knows
/// and run in the best one found at run time. The body is the `with_simd` of
/// a struct of the arguments: a closure handed to `pulp` is compiled once,
/// for the baseline, and its nested loops then do not vectorise
/// (docs/performance.md, "Measurements behind the code's choices").
macro_rules! vectorized {
    ($(#[$doc:meta])* fn $name:ident<$lt:lifetime, $t:ident>($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$doc])*
        fn $name<$lt, $t: Real>($($arg: $ty),*) $(-> $ret)? {
            struct Args<$lt, $t> {
                $($arg: $ty,)*
                _real: std::marker::PhantomData<&$lt $t>,
            }
            impl<$lt, $t: Real> pulp::WithSimd for Args<$lt, $t> {
                type Output = vectorized!(@output $($ret)?);
                #[inline(always)]
                fn with_simd<S: pulp::Simd>(self, _: S) -> Self::Output {
                    let Args { $($arg,)* .. } = self;
                    $body
                }
            }
            pulp::Arch::new().dispatch(Args { $($arg,)* _real: std::marker::PhantomData })
        }
    };
    (@output $ret:ty) => { $ret };
    (@output) => { () };
}

/// Shape of a dense layer call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DenseShape {
    /// Batch rows `N`.
    pub batch: usize,
    /// Whether the input also holds `N` tangent rows after the batch rows.
    pub tangent: bool,
    /// Inputs of the layer.
    pub inputs: usize,
    /// Outputs of the layer.
    pub outputs: usize,
}

impl DenseShape {
    /// Rows of the stacked input and output.
    pub fn rows(&self) -> usize {
        if self.tangent {
            2 * self.batch
        } else {
            self.batch
        }
    }
}

/// A row-major matrix operand: its values and whether it is used transposed
/// (stored `[cols, rows]` of the product's view).
#[derive(Clone, Copy)]
struct Operand<'a, T> {
    values: &'a [T],
    transposed: bool,
}

fn plain<T>(values: &[T]) -> Operand<'_, T> {
    Operand {
        values,
        transposed: false,
    }
}

fn transposed<T>(values: &[T]) -> Operand<'_, T> {
    Operand {
        values,
        transposed: true,
    }
}

/// `c [m, n] = a [m, k] b [k, n]` on this thread, every element of `c`
/// written (it may start uninitialised); returns `c` initialised.
fn product_into<'c, T: Real>(
    dims: (usize, usize, usize),
    a: Operand<'_, T>,
    b: Operand<'_, T>,
    c: &'c mut [MaybeUninit<T>],
) -> &'c mut [T] {
    let (m, _, n) = dims;
    let c = &mut c[..m * n];
    let small = uses_small_loop(dims, a, b);
    if small {
        c.fill(MaybeUninit::new(T::ZERO));
        // SAFETY: filled just above.
        let c = unsafe { assume_init(c) };
        product_add(dims, a, b, c);
        c
    } else {
        // SAFETY: gemm with `read_dst = false` writes all m n elements of `c`
        // without reading them.
        unsafe {
            gemm_raw(dims, a, b, c.as_mut_ptr().cast(), false);
            assume_init(c)
        }
    }
}

/// Whether the product has a direct loop for its small dimension.
fn uses_small_loop<T>(
    (m, k, n): (usize, usize, usize),
    a: Operand<'_, T>,
    b: Operand<'_, T>,
) -> bool {
    match (a.transposed, b.transposed) {
        (false, false) => k <= SMALL,
        (true, false) => m <= SMALL,
        (false, true) => n <= SMALL,
        (true, true) => false,
    }
}

/// `c [m, n] += a [m, k] b [k, n]` on this thread.
fn product_add<T: Real>(
    (m, k, n): (usize, usize, usize),
    a: Operand<'_, T>,
    b: Operand<'_, T>,
    c: &mut [T],
) {
    let c = &mut c[..m * n];
    let dims = (m, k, n);
    match (uses_small_loop(dims, a, b), a.transposed) {
        (true, false) if !b.transposed => product_small_inner(dims, a.values, b.values, c),
        (true, true) => product_small_outer(dims, a.values, b.values, c),
        (true, false) => product_small_dots(dims, a.values, b.values, c),
        // SAFETY: `c` is initialised and holds m n elements.
        (false, _) => unsafe { gemm_raw(dims, a, b, c.as_mut_ptr(), true) },
    }
}

/// gemm on this thread: `c = a b`, or `c += a b` when `accumulate`.
///
/// # Safety
/// `c` must be valid for `m n` writes (and reads when `accumulate`).
unsafe fn gemm_raw<T: Real>(
    (m, k, n): (usize, usize, usize),
    a: Operand<'_, T>,
    b: Operand<'_, T>,
    c: *mut T,
    accumulate: bool,
) {
    assert!(a.values.len() >= m * k && b.values.len() >= k * n);
    // gemm's strides: (column, row) of each operand as the product sees it.
    let strides = |o: Operand<'_, T>, rows: usize, cols: usize| {
        if o.transposed {
            (rows as isize, 1)
        } else {
            (1, cols as isize)
        }
    };
    let (a_cs, a_rs) = strides(a, m, k);
    let (b_cs, b_rs) = strides(b, k, n);
    // SAFETY: the assert keeps the operands' indices in bounds; the caller
    // vouches for `c`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c,
            1,
            n as isize,
            accumulate,
            a.values.as_ptr(),
            a_cs,
            a_rs,
            b.values.as_ptr(),
            b_cs,
            b_rs,
            if accumulate { T::ONE } else { T::ZERO },
            T::ONE,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

/// `row += sum_k x_k w_k`, `w_k` the rows of `w` (as wide as `row`).
#[inline(always)]
fn add_scaled_rows<T: Real>(row: &mut [T], x: &[T], w: &[T]) {
    for (&x, w) in x.iter().zip(w.chunks_exact(row.len())) {
        for (o, &w) in row.iter_mut().zip(w) {
            *o += x * w;
        }
    }
}

vectorized! {
    /// `c += a b` for small `k`: each row of `c` gains `k` scaled rows of `b`.
    fn product_small_inner<'a, T>(dims: (usize, usize, usize), a: &'a [T], b: &'a [T], c: &'a mut [T]) {
        let (m, k, n) = dims;
        for (c, a) in c[..m * n].chunks_exact_mut(n).zip(a.chunks_exact(k)) {
            add_scaled_rows(c, a, b);
        }
    }
}

vectorized! {
    /// `c += a' b` (`a` stored `[k, m]`) for small `m`: scaled rows of `b`
    /// added into the rows of `c`.
    fn product_small_outer<'a, T>(dims: (usize, usize, usize), a: &'a [T], b: &'a [T], c: &'a mut [T]) {
        let (m, k, n) = dims;
        let c = &mut c[..m * n];
        for (a, b) in a[..k * m].chunks_exact(m).zip(b.chunks_exact(n)) {
            for (&a, c) in a.iter().zip(c.chunks_exact_mut(n)) {
                for (c, &b) in c.iter_mut().zip(b) {
                    *c += a * b;
                }
            }
        }
    }
}

/// Lanes of the register groups of [`product_small_dots`] and [`affine_row`]:
/// sixteen f32, one AVX-512 register.
const LANES: usize = 16;

vectorized! {
    /// `c += a b'` (`b` stored `[n, k]`) for small `n`: dot products over 16
    /// lanes, so the loop vectorises without reassociating.
    fn product_small_dots<'a, T>(dims: (usize, usize, usize), a: &'a [T], b: &'a [T], c: &'a mut [T]) {
        let (m, k, n) = dims;
        let body = k - k % LANES;
        for (c, a) in c[..m * n].chunks_exact_mut(n).zip(a.chunks_exact(k)) {
            for (c, b) in c.iter_mut().zip(b.chunks_exact(k)) {
                let mut lanes = [T::ZERO; LANES];
                for (a, b) in a[..body]
                    .chunks_exact(LANES)
                    .zip(b[..body].chunks_exact(LANES))
                {
                    for l in 0..LANES {
                        lanes[l] += a[l] * b[l];
                    }
                }
                let mut sum = T::ZERO;
                for l in lanes {
                    sum += l;
                }
                for (&a, &b) in a[body..].iter().zip(&b[body..]) {
                    sum += a * b;
                }
                *c += sum;
            }
        }
    }
}

/// The slice as initialised values.
///
/// # Safety
/// Every element of `s` must have been written.
unsafe fn assume_init<T>(s: &mut [MaybeUninit<T>]) -> &mut [T] {
    // SAFETY: MaybeUninit<T> has T's layout; the caller vouches for the values.
    unsafe { &mut *(s as *mut [MaybeUninit<T>] as *mut [T]) }
}

/// Elements per task of [`add_in_order`]'s additions.
const ADD_CHUNK: usize = 1 << 14;

/// `out = sum of parts` (at least one), added in the parts' order, the
/// elements split over the threads.
fn add_in_order<T: Real>(parts: impl IntoIterator<Item = Vec<T>>) -> Vec<T> {
    let mut parts = parts.into_iter();
    let mut out = parts.next().expect("at least one task");
    for part in parts {
        let chunks = out.chunks_mut(ADD_CHUNK).zip(part.chunks(ADD_CHUNK));
        map_tasks(chunks.collect(), |_, (o, p)| add_assign(o, p));
    }
    out
}

vectorized! {
    /// `out += part`.
    fn add_assign<'a, T>(out: &'a mut [T], part: &'a [T]) {
        add_row(out, part);
    }
}

/// One task's rows of a buffer of `rows` rows that may stack tangent rows
/// after `batch` batch rows: the task's batch rows and, if stacked, its
/// tangent rows.
fn split_tasks<T>(
    buffer: &mut [T],
    batch: usize,
    cols: usize,
    tangent: bool,
) -> Vec<(&mut [T], &mut [T])> {
    let (values, tangents) = buffer.split_at_mut(batch * cols);
    let block = BLOCK_ROWS * cols;
    let mut tangent_blocks = tangents.chunks_mut(block);
    values
        .chunks_mut(block)
        .map(|v| {
            let t = if tangent {
                tangent_blocks
                    .next()
                    .expect("as many tangent rows as batch rows")
            } else {
                &mut []
            };
            (v, t)
        })
        .collect()
}

/// Whether the layer has few outputs (the output layer): its products then go
/// through `W'` and the direct loops, which beat `gemm` on a skinny matrix.
fn skinny(shape: DenseShape) -> bool {
    shape.outputs <= SMALL
}

/// Whether the layer has few inputs and many outputs (the first layer, on the
/// state): it then goes row by row in one pass, with no product to hand to `gemm`.
fn few_inputs(shape: DenseShape) -> bool {
    shape.inputs <= SMALL && !skinny(shape)
}

/// `a'` row-major `[cols, rows]` of a row-major `[rows, cols]` matrix.
fn transpose<T: Real>(a: &[T], rows: usize, cols: usize) -> Vec<T> {
    (0..cols)
        .flat_map(|j| (0..rows).map(move |i| a[i * cols + j]))
        .collect()
}

/// `sums += row`, element by element (the bias gradient's column sums, row
/// by row while the row is in L1, and the partial sums of [`add_in_order`]);
/// nothing when `sums` is empty, the bias not wanted.
#[inline(always)]
fn add_row<T: Real>(sums: &mut [T], row: &[T]) {
    for (s, &v) in sums.iter_mut().zip(row) {
        *s += v;
    }
}

// Declared after `vectorized!`, which both use (a macro is in scope below its definition).
mod backward;
mod forward;

pub use backward::{DenseGradients, DenseSaved, Wanted, dense_backward, dense_input_gradient};
pub use forward::dense_forward;
